"""What the layer concluded about each input candidate, for the hand-off's verdicts."""
from __future__ import annotations

import numpy as np

from cogad.safety.handoff import CandidateVerdict
from cogad.safety.scoring import Scores
from cogad.safety.screening import ScreeningResult
from cogad.safety.types import Candidates
from cogad.safety.validate import ValidatedInputs


def candidate_verdicts(candidates: Candidates, val: ValidatedInputs, screening: ScreeningResult | None,
                       scores: Scores | None, crossing: np.ndarray | None, failures: dict[int, str],
                       selected: int | None = None) -> tuple[CandidateVerdict, ...]:
    """One verdict per input candidate, in input order. failures: refinement or verification
    failure per kept candidate (local index); selected: the kept candidate handed off, if any."""
    out = []
    for index, reason in sorted(val.dropped_candidates.items()):
        out.append(CandidateVerdict(int(index), -1, -1, 0.0, f"dropped:{reason}"))
    c = val.candidates
    for local in range(c.count):
        if screening is None or scores is None:
            verdict, extra = "not_screened", {}
        else:
            if local == selected:
                verdict = "selected"
            elif local in failures:
                verdict = f"refine_failed:{failures[local]}"
            elif screening.collides[local]:
                verdict = "collision"
            elif crossing is not None and np.isfinite(crossing[local]):
                verdict = "off_road"
            else:
                verdict = "passed"
            extra = dict(score=float(scores.score[local]), first_collision_s=float(screening.first_collision_s[local]),
                         hit_agent=int(val.agent_index[screening.hit_agent[local]]) if screening.hit_agent[local] >= 0 else -1,
                         risk=float(screening.risk[local]),
                         min_clearance_m=float(screening.min_clearance_m[local]))
        out.append(CandidateVerdict(int(val.candidate_index[local]), int(c.intent_ids[local]), int(c.mode_ids[local]),
                                    float(c.probabilities[local]), verdict, **extra))
    return tuple(sorted(out, key=lambda v: v.index))
