"""Step 4: score and select, as PDM-Closed does: hard gates multiply a weighted mean of soft terms.

score = no_collision x on_road x (w_p P + w_g G + w_c C + w_f F) / (w_p + w_g + w_c + w_f)
  P: the planner's probability relative to the most likely candidate
  G: progress, relative to the candidate that passes the gates and makes the most: the distance
     made along the route lane's centre line when it is given (PDM-Closed's ego progress along its
     centreline: a candidate that turns off the route or goes round in a curve makes less), else the
     path length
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

def route_progress(xy_end: np.ndarray, lane: np.ndarray | None) -> np.ndarray | None:
    """(N,) [m] the distance each candidate's end point (N, 2) makes along the route lane's centre
    line (K, 2), from where the ego stands projected onto it (negative behind it); None when the lane
    is missing or unusable (fewer than two distinct finite points)."""
    if lane is None:
        return None
    try:
        lane = np.asarray(lane, float)
    except (TypeError, ValueError):  # not an array of numbers: no route to measure along
        return None
    if lane.ndim != 2 or lane.shape[1] != 2 or len(lane) < 2 or not np.isfinite(lane).all():
        return None
    a, seg = lane[:-1], np.diff(lane, axis=0)
    length = np.linalg.norm(seg, axis=1)
    keep = length > 1e-6
    if not keep.any():
        return None
    a, seg, length = a[keep], seg[keep], length[keep]
    start = np.r_[0.0, np.cumsum(length)[:-1]]

    # the line runs on straight past either end, as a path continued along its end segment does (the
    # lane ahead may be shorter than where a candidate at highway speed ends)
    low, high = np.zeros(len(a)), np.ones(len(a))
    low[0], high[-1] = -np.inf, np.inf

    def along(points: np.ndarray) -> np.ndarray:
        rel = points[:, None, :] - a[None]  # (P, K, 2)
        u = np.clip((rel * seg[None]).sum(-1) / length[None] ** 2, low, high)
        k = np.linalg.norm(rel - u[..., None] * seg[None], axis=-1).argmin(1)
        return start[k] + u[np.arange(len(points)), k] * length[k]

    return along(np.asarray(xy_end, float)) - along(np.zeros((1, 2)))[0]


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
                     boundary_crossing_s: np.ndarray, weights: ScoreWeights, comfortable_clearance_m: float,
                     lane: np.ndarray | None = None) -> Scores:
    """lane: (K, 2) the route lane's centre line ahead, which progress is measured along (see above)."""
    n = dense.count
    no_collision = ~screening.collides
    on_road = ~np.isfinite(boundary_crossing_s)
    gated = no_collision & on_road
    p = np.asarray(probabilities, float)
    prob = p / p.max() if n and p.max() > 0 else np.ones(n)
    made = route_progress(dense.xy[:, -1], lane) if n else None
    length = dense.path_length() if made is None else np.maximum(made, 0.0)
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
