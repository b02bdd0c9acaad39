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
    """One verdict per input candidate, in input order, then one per lane twin. failures: refinement or verification
    failure per kept candidate (local index); selected: the kept candidate handed off, if any."""
    out = []
    for index, reason in sorted(val.dropped_candidates.items()):
        out.append(CandidateVerdict(int(index), -1, -1, 0.0, f"dropped:{reason}"))
    c = val.candidates
    # plain Python values once (a verdict per candidate, hundreds a tick: numpy's per-element access
    # would cost more than the verdicts)
    index, intent, mode = val.candidate_index.tolist(), c.intent_ids.tolist(), c.mode_ids.tolist()
    probability = np.asarray(c.probabilities, float).tolist()
    if screening is not None and scores is not None:
        collides, score = screening.collides.tolist(), np.asarray(scores.score, float).tolist()
        first, risk = screening.first_collision_s.tolist(), screening.risk.tolist()
        clearance = screening.min_clearance_m.tolist()
        agent_of = val.agent_index.tolist()
        hit = [agent_of[h] if h >= 0 else -1 for h in screening.hit_agent.tolist()]
        off_road = np.isfinite(crossing).tolist() if crossing is not None else [False] * c.count
    twin_of = val.twin_of
    for local in range(c.count):
        if screening is None or scores is None:
            out.append(CandidateVerdict(index[local], intent[local], mode[local], probability[local], "not_screened",
                                        twin_of=twin_of.get(index[local], -1)))
            continue
        if local == selected:
            verdict = "selected"
        elif local in failures:
            verdict = f"refine_failed:{failures[local]}"
        elif collides[local]:
            verdict = "collision"
        elif off_road[local]:
            verdict = "off_road"
        else:
            verdict = "passed"
        out.append(CandidateVerdict(index[local], intent[local], mode[local], probability[local], verdict, score[local],
                                    first[local], hit[local], risk[local], clearance[local], twin_of.get(index[local], -1)))
    return tuple(sorted(out, key=lambda v: v.index))
