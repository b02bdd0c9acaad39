"""Step 4: score and select, as PDM-Closed does: hard gates multiply a weighted mean of soft terms.

score = no_collision x on_road x (w_p P + w_g G + w_c C + w_f F) / (w_p + w_g + w_c + w_f)
  P: the planner's probability relative to the most likely candidate
  G: progress, path length relative to the longest candidate that passes the gates
  C: clearance, min(1, minimum clearance / comfortable clearance)
  F: comfort, the share of samples within the nuPlan comfort bounds
Deterministic: ties go to the lower candidate index.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cogad.safety.comfort import within_comfort_bounds
from cogad.safety.config import ScoreWeights
from cogad.safety.densify import DenseTrajectories
from cogad.safety.screening import ScreeningResult

def comfort_share(dense: DenseTrajectories) -> np.ndarray:
    """(N,) share of samples (after the present) within the nuPlan comfort bounds."""
    ok = within_comfort_bounds(dense.accel[:, 1:], dense.jerk[:, 1:], dense.lateral_accel[:, 1:],
                               dense.speed[:, 1:] * dense.curvature[:, 1:])
    return ok.mean(1) if ok.shape[1] else np.ones(len(ok))


@dataclass(frozen=True)
class Scores:
    """Per candidate (N,): gates, soft terms, the final score and the ranking (best first)."""

    no_collision: np.ndarray
    on_road: np.ndarray
    probability: np.ndarray
    progress: np.ndarray
    clearance: np.ndarray
    comfort: np.ndarray
    score: np.ndarray
    ranking: np.ndarray


def score_candidates(dense: DenseTrajectories, probabilities: np.ndarray, screening: ScreeningResult,
                     boundary_crossing_s: np.ndarray, weights: ScoreWeights, comfortable_clearance_m: float) -> Scores:
    n = dense.count
    no_collision = ~screening.collides
    on_road = ~np.isfinite(boundary_crossing_s)
    gated = no_collision & on_road
    p = np.asarray(probabilities, float)
    prob = p / p.max() if n and p.max() > 0 else np.ones(n)
    length = dense.path_length()
    longest = length[gated].max() if gated.any() else (length.max() if n else 1.0)
    progress = np.clip(length / longest, 0, 1) if longest > 0 else np.ones(n)
    clearance = np.clip(screening.min_clearance_m / max(comfortable_clearance_m, 1e-6), 0, 1)
    comfort = comfort_share(dense)
    w = weights
    total = max(w.probability + w.progress + w.clearance + w.comfort, 1e-9)
    soft = (w.probability * prob + w.progress * progress + w.clearance * clearance + w.comfort * comfort) / total
    score = gated * soft
    ranking = np.lexsort((np.arange(n), -score))
    return Scores(no_collision, on_road, prob, progress, clearance, comfort, score, ranking)
