"""Forecasts along the map's lanes, for the agents read off the sensor's occupancy.

A car on a lane follows it: through a junction turn, round a roundabout, along a curved ramp. A
straight constant-velocity forecast of a car in a turn cuts across the lanes beside its own, and the
safety layer then brakes for a car that will pass (measured in highway-env's junctions: a car
turning into the opposing lane 27 m ahead was forecast across the ego's lane, and the ego stopped
25 m before the junction, again and again). This is the lane-following constant-velocity predictor of
motion-forecasting baselines: a car whose position and direction of travel match a lane's centre is
driven along that lane, and on along each lane that continues it (a junction's straight, left and
right turns are each a mode of their own, up to `max_paths`), at its measured speed. A car that
matches no lane (changing lanes, crossing the road, off the map) keeps its straight forecast.

The map's lanes are directed centrelines in the ego frame (`Observation.lanes`): a lane continues
another where its first point lies within JOIN_M of the other's last, heading the same way.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from cogad.safety.geometry import wrap_angle

JOIN_M = 0.5  # a lane's first point this close to another's last continues it
JOIN_RAD = 0.5  # ... and heading within this of the other's end
MATCH_M = 1.0  # a car's centre within this of a lane's centre is on that lane
MATCH_RAD = 0.45  # ... with its direction of travel within this of the lane's (about 25 degrees)
MIN_PATH_M = 1.0  # a car at a lane's end, with nothing to continue it, has no lane to follow
HANDOVER_S = 2.0  # a car off its lane's centre by less than MATCH_M joins it linearly over this time


@dataclass(frozen=True)
class LaneGraph:
    """Directed lane centrelines (each (P_i >= 2, 2) [m], ego frame), which lanes continue each, and
    each one's right of way (priorities, empty where the map gives none)."""

    lines: tuple[np.ndarray, ...]
    successors: tuple[tuple[int, ...], ...]
    priorities: tuple[int, ...] = ()

    @classmethod
    def from_centrelines(cls, lines, priorities=()) -> "LaneGraph":
        """priorities: one per line (the map's right of way), or empty for none."""
        lines = list(lines)
        priorities = tuple(int(p) for p in priorities)
        if priorities and len(priorities) != len(lines):
            raise ValueError(f"LaneGraph: {len(priorities)} priorities for {len(lines)} lanes: give one per lane, or none")
        kept, kept_priorities = [], []
        for i, line in enumerate(lines):
            line = np.asarray(line, float)
            if line.ndim != 2 or line.shape[1] != 2 or len(line) < 2 or not np.isfinite(line).all():
                raise ValueError(f"LaneGraph: each lane must be a finite (P >= 2, 2) polyline, got shape {line.shape}")
            step = np.diff(line, axis=0)
            keep = np.ones(len(line), bool)
            keep[1:] = np.einsum("ij,ij->i", step, step) > 1e-12  # repeated points have no direction
            if keep.sum() >= 2:
                kept.append(line if keep.all() else line[keep])
                kept_priorities.extend(priorities[i:i + 1])
        if not kept:
            return cls((), ())
        starts = np.array([line[0] for line in kept])
        ends = np.array([line[-1] for line in kept])
        start_dir = np.array([line[1] - line[0] for line in kept])
        end_dir = np.array([line[-1] - line[-2] for line in kept])
        near = np.linalg.norm(starts[None] - ends[:, None], axis=-1) <= JOIN_M  # (from, to)
        turn = np.abs(wrap_angle(np.arctan2(start_dir[:, 1], start_dir[:, 0])[None]
                                 - np.arctan2(end_dir[:, 1], end_dir[:, 0])[:, None])) <= JOIN_RAD
        joins = near & turn
        np.fill_diagonal(joins, False)
        return cls(tuple(kept), tuple(tuple(int(j) for j in np.flatnonzero(row)) for row in joins), tuple(kept_priorities))

    @property
    def ranked(self) -> bool:
        """Whether some lane gives way to another (a junction's map): the priorities differ."""
        return len(set(self.priorities)) > 1

    @property
    def count(self) -> int:
        return len(self.lines)

    def match(self, position: np.ndarray, heading: float) -> list[tuple[int, int, float]]:
        """The lanes a car at position (2,) heading `heading` [rad] is on: (lane, segment, fraction
        along it), the best first (lateral distance and heading difference, each relative to its
        tolerance), one segment per lane."""
        if not self.lines:
            return []
        _, _, lane, index = self._segments
        _, segments, fractions = self._fits(np.asarray(position, float)[None], np.array([float(heading)]),
                                            MATCH_M, MATCH_RAD)
        found, lanes = [], set()
        for s, u in zip(segments.tolist(), fractions.tolist()):
            if lane[s] not in lanes:
                lanes.add(int(lane[s]))
                found.append((int(lane[s]), int(index[s]), float(u)))
        return found

    def priorities_at(self, positions: np.ndarray, headings: np.ndarray, max_gap_m: float = MATCH_M,
                      max_turn_rad: float = MATCH_RAD) -> tuple[np.ndarray, np.ndarray]:
        """The right of way of the lane that each of N poses (positions (N, 2) [m], headings (N,)
        [rad]) fits best, as `match` ranks them: (found (N,) bool, priority (N,) int, 0 where none is
        found). Nothing is found where the map gives no priorities. All poses at once: the right of
        way is asked of every few metres of a route and of every forecast mode in a tick."""
        positions = np.asarray(positions, float).reshape(-1, 2)
        headings = np.asarray(headings, float).reshape(-1)
        found, level = np.zeros(len(positions), bool), np.zeros(len(positions), int)
        if not self.priorities or not len(positions):
            return found, level
        pose, segments, _ = self._fits(positions, headings, max_gap_m, max_turn_rad)
        best = np.r_[True, pose[1:] != pose[:-1]] if len(pose) else np.zeros(0, bool)  # each pose's first
        found[pose[best]] = True
        level[pose[best]] = np.asarray(self.priorities)[self._segments[2][segments[best]]]
        return found, level

    def _fits(self, positions: np.ndarray, headings: np.ndarray, max_gap_m: float,
              max_turn_rad: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every (pose, segment) pair of N poses (positions (N, 2), headings (N,)) whose centre lies
        within max_gap_m of the segment and whose heading within max_turn_rad of its direction:
        (pose, segment, fraction along it), by pose, the best fit first (the lateral distance and
        heading difference, each relative to its tolerance; ties in segment order)."""
        a, d, _, _ = self._segments
        dx, dy = positions[:, 0, None] - a[:, 0], positions[:, 1, None] - a[:, 1]  # (N, S)
        u = np.clip((dx * d[:, 0] + dy * d[:, 1]) / (d[:, 0] ** 2 + d[:, 1] ** 2), 0.0, 1.0)
        gap2 = (dx - u * d[:, 0]) ** 2 + (dy - u * d[:, 1]) ** 2
        pose, segment = np.nonzero(gap2 <= max_gap_m ** 2)  # the few segments near each pose
        turn = np.abs(wrap_angle(np.arctan2(d[segment, 1], d[segment, 0]) - headings[pose]))
        ok = turn <= max_turn_rad
        pose, segment = pose[ok], segment[ok]
        order = np.lexsort((np.sqrt(gap2[pose, segment]) / max_gap_m + turn[ok] / max_turn_rad, pose))
        return pose[order], segment[order], u[pose[order], segment[order]]

    @functools.cached_property
    def _segments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Every lane's segments at once: (starts (S, 2), vectors (S, 2), lane (S,), index in lane (S,)),
        built on the first match and kept (the graph is matched against every blob of a tick)."""
        a = np.concatenate([line[:-1] for line in self.lines])
        d = np.concatenate([np.diff(line, axis=0) for line in self.lines])
        lane = np.concatenate([np.full(len(line) - 1, i) for i, line in enumerate(self.lines)])
        index = np.concatenate([np.arange(len(line) - 1) for line in self.lines])
        return a, d, lane, index

    def paths(self, position: np.ndarray, heading: float, reach_m: float, max_paths: int = 3) -> list[np.ndarray]:
        """Up to max_paths polylines (P, 2) from the car's point on each lane it is on, along that lane
        and on along the lanes that continue it, each at least reach_m long where the map goes that
        far (a path whose lanes end is extended straight by the caller). Branches that share a
        start are separate paths."""
        out: list[np.ndarray] = []
        seen: set[tuple[int, ...]] = set()
        for i, k, u in self.match(position, heading):
            line = self.lines[i]
            start = line[k] + u * (line[k + 1] - line[k])
            rest = line[k + 1:] if u < 1.0 else line[k + 2:]  # a start on a point is not repeated
            first = _cut(np.vstack([start[None], rest]), reach_m)
            stack = [((i,), first, _length(first))]
            while stack and len(out) < max_paths:
                lanes, path, length = stack.pop()
                nxt = [j for j in self.successors[lanes[-1]] if j not in lanes]
                if length >= reach_m or not nxt:
                    if lanes not in seen and length >= MIN_PATH_M:  # a lane's very end points nowhere
                        seen.add(lanes)
                        out.append(path)
                    continue
                for j in reversed(nxt):  # the first successor is explored first
                    extra = self.lines[j][1:] if np.linalg.norm(self.lines[j][0] - path[-1]) < 1e-6 else self.lines[j]
                    extra = _cut(np.vstack([path[-1:], extra]), reach_m - length)
                    stack.append((lanes + (j,), np.vstack([path, extra[1:]]), length + _length(extra)))
            if len(out) >= max_paths:
                break
        return out


def _cut(path: np.ndarray, reach_m: float) -> np.ndarray:
    """The shortest start of path (P, 2) at least reach_m long (all of it where it is shorter): a
    highway's lane runs on for hundreds of metres past where a forecast can reach."""
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1)
    enough = np.flatnonzero(np.cumsum(steps) >= reach_m)
    return path[: enough[0] + 2] if len(enough) else path


def _length(path: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()) if len(path) > 1 else 0.0


def along_path(path: np.ndarray, position: np.ndarray, distances: np.ndarray, times: np.ndarray) -> np.ndarray:
    """(..., T, 3) [x, y, yaw]: the points at `distances` (..., T) [m] along path (P, 2) (straight on
    past its end), shifted by the car's offset from the path's start (position - path[0]), which
    fades out linearly over HANDOVER_S (`times` (T,) [s])."""
    if len(path) < 2:
        raise ValueError("along_path: the path needs at least two points")
    seg = np.diff(path, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    keep = seg_len > 1e-9
    seg, seg_len = seg[keep], seg_len[keep]
    if not len(seg):
        raise ValueError("along_path: the path has no length")
    starts = path[:-1][keep]
    arc = np.concatenate([[0.0], np.cumsum(seg_len)])
    distances = np.asarray(distances, float)
    k = np.clip(np.searchsorted(arc, distances, side="right") - 1, 0, len(seg) - 1)
    along = distances - arc[k]  # past the end: the last segment, extended
    direction = seg[k] / seg_len[k][..., None]
    xy = starts[k] + along[..., None] * direction
    fade = np.clip(1.0 - np.asarray(times, float) / HANDOVER_S, 0.0, 1.0)
    xy = xy + fade[:, None] * (np.asarray(position, float) - path[0])
    return np.concatenate([xy, np.arctan2(direction[..., 1], direction[..., 0])[..., None]], axis=-1)
