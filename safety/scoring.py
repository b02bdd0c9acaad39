"""Step 4: score and select, as PDM-Closed does: hard gates multiply a weighted mean of soft terms.

score = no_collision x on_road x (w_p P + w_g G + w_c C + w_f F + w_r R) / (w_p + w_g + w_c + w_f + w_r)
  P: the planner's probability relative to the most likely candidate
  G: progress, relative to the candidate that passes the gates and makes the most: the distance
     made along the route lane's centre line when it is given (PDM-Closed's ego progress along its
     centreline: a candidate that turns off the route or goes round in a curve makes less), else the
     path length
  C: clearance, min(1, minimum clearance / comfortable clearance): to every screened mode over the
     plan's near term (SafetyConfig.clearance_horizon_s), and over all of it to each agent's
     likeliest mode and to every mode of the cars in the ego's lane ahead (in_lane_ahead); the
     gates screen every mode over all of it
  F: comfort, the share of samples within the nuPlan comfort bounds
  R: route adherence, when the route lane is given: 1 - the farthest the candidate strays from its
     centre line over a lane's width (a learned planner told "left" at a roundabout turned left
     before the entry had turned right, and left the road; candidates along the lane were there,
     less likely); 1 for every candidate without a lane
Deterministic: ties go to the lower candidate index.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cogad.safety.comfort import within_comfort_bounds
from cogad.safety.config import ScoreWeights
from cogad.safety.densify import DenseTrajectories
from cogad.safety.failsafe import followed_rows
from cogad.safety.screening import AgentTracks, ScreeningResult

ROUTE_LANE_WIDTH_M = 4.0  # a lane's width: a candidate this far from the route lane's centre is off it
ADHERENCE_STRIDE = 3  # every third 0.1 s sample: a smooth path's farthest stray, to a few tens of centimetres


@dataclass(frozen=True)
class RouteLine:
    """The route lane's centre line as segments, running on straight past either end (as a path
    continued along its end segment does: the lane ahead may be shorter than where a candidate at
    highway speed ends)."""

    a: np.ndarray  # (K, 2) segment starts
    seg: np.ndarray  # (K, 2)
    length: np.ndarray  # (K,)

    @classmethod
    def of(cls, lane) -> "RouteLine | None":
        """None when the lane is missing or unusable (not numbers, or fewer than two distinct finite
        points)."""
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
        return cls(a[keep], seg[keep], length[keep]) if keep.any() else None

    def nearest(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(distance along the line (P,), distance from it (P,)) [m] of points (P, 2)."""
        low, high = np.zeros(len(self.a)), np.ones(len(self.a))
        low[0], high[-1] = -np.inf, np.inf
        # x and y as (P, K) planes, and squared distances until the nearest segment is known: this
        # runs on every sample of every candidate, where (P, K, 2) temporaries and norms cost 8 ms
        sx, sy = self.seg[:, 0], self.seg[:, 1]
        rx, ry = points[:, :1] - self.a[:, 0], points[:, 1:] - self.a[:, 1]
        u = np.minimum(np.maximum((rx * sx + ry * sy) * (1.0 / self.length ** 2), low), high)
        dx, dy = rx - u * sx, ry - u * sy
        off2 = dx * dx + dy * dy
        k = off2.argmin(1)
        rows = np.arange(len(points))
        start = np.r_[0.0, np.cumsum(self.length)[:-1]]
        return start[k] + u[rows, k] * self.length[k], np.sqrt(off2[rows, k])

    def at(self, along: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(points (P, 2), unit tangents (P, 2)) at distances along (P,) [m] on the line, running on
        straight past either end."""
        along = np.asarray(along, float)
        ends = np.cumsum(self.length)
        k = np.minimum(np.searchsorted(ends, along, side="right"), len(self.length) - 1)
        start = ends[k] - self.length[k]
        tangent = self.seg[k] / self.length[k, None]
        return self.a[k] + tangent * (along - start)[:, None], tangent


def route_progress(xy_end: np.ndarray, lane: np.ndarray | None) -> np.ndarray | None:
    """(N,) [m] the distance each candidate's end point (N, 2) makes along the route lane's centre
    line (K, 2), from where the ego stands projected onto it (negative behind it); None when the lane
    is missing or unusable (fewer than two distinct finite points)."""
    line = RouteLine.of(lane)
    if line is None:
        return None
    return line.nearest(np.asarray(xy_end, float))[0] - line.nearest(np.zeros((1, 2)))[0][0]


def in_lane_ahead(tracks: AgentTracks, lane: np.ndarray | None) -> np.ndarray:
    """(M,) bool: the tracks of the agents in the ego's lane ahead of it now, the ones it follows:
    ahead of it and heading its way (failsafe.followed_rows), their centre within half a lane's
    width of the route lane's centre line (without a usable lane, of the ego's own line ahead)."""
    now = tracks.xy[:, 0] if tracks.count else np.zeros((0, 2))
    ahead = np.zeros(tracks.count, bool)
    ahead[followed_rows(tracks)] = True
    line = RouteLine.of(lane)
    off = np.abs(now[:, 1]) if line is None else line.nearest(now)[1]
    return ahead & (off < 0.5 * ROUTE_LANE_WIDTH_M)


def route_adherence(xy: np.ndarray, lane: np.ndarray | None) -> np.ndarray | None:
    """(N,) in [0, 1]: 1 - the farthest each candidate's points (N, S, 2) stray from the route lane's
    centre line over ROUTE_LANE_WIDTH_M (1 on it, 0.5 at its edge, 0 a lane or more away); None
    when the lane is missing or unusable."""
    line = RouteLine.of(lane)
    if line is None:
        return None
    n, s = xy.shape[:2]
    off = line.nearest(np.asarray(xy, float).reshape(-1, 2))[1].reshape(n, s)
    return np.clip(1.0 - off.max(axis=1) / ROUTE_LANE_WIDTH_M, 0.0, 1.0)


def comfort_share(dense: DenseTrajectories) -> np.ndarray:
    """(N,) share of samples (after the present) within the nuPlan comfort bounds."""
    ok = within_comfort_bounds(dense.accel[:, 1:], dense.jerk[:, 1:], dense.lateral_accel[:, 1:],
                               dense.speed[:, 1:] * dense.curvature[:, 1:])
    return ok.mean(1) if ok.shape[1] else np.ones(len(ok))


@dataclass(frozen=True)
class Scores:
    """Per candidate (N,): gates, soft terms, the final score and the ranking (best first). The terms
    that cost most are measured only where they can count: on_road is True for a colliding candidate
    (the pipeline checks the road only on the others), route is 1 for a gated-out one; either way
    its score is 0."""

    no_collision: np.ndarray
    on_road: np.ndarray
    probability: np.ndarray
    progress: np.ndarray
    clearance: np.ndarray
    comfort: np.ndarray
    route: np.ndarray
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
    clearance = np.clip(screening.score_clearance_m / max(comfortable_clearance_m, 1e-6), 0, 1)
    comfort = comfort_share(dense)
    # adherence only where it can count: the score of a gated-out candidate is 0 whatever its terms
    adherence = route_adherence(dense.xy[gated, ::ADHERENCE_STRIDE], lane) if gated.any() else None
    route = np.ones(n)
    if adherence is not None:
        route[gated] = adherence
    w = weights
    total = max(w.probability + w.progress + w.clearance + w.comfort + w.route, 1e-9)
    soft = (w.probability * prob + w.progress * progress + w.clearance * clearance + w.comfort * comfort
            + w.route * route) / total
    score = gated * soft
    ranking = np.lexsort((np.arange(n), -score))
    return Scores(no_collision, on_road, prob, progress, clearance, comfort, route, score, ranking)
