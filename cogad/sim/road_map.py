"""Static road geometry of a scene, extracted once per episode from highway-env's lane network.

Everything is stored in the right-handed world frame (see frames.py) as plain arrays, so that the BEV
renderer and the map ground truth never touch highway-env objects in their inner loops.
"""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from cogad.sim.frames import from_highway_env

SAMPLE_SPACING_M = 1.0
# Painted dashes: 3 m dash, 9 m gap (the common 10 ft / 30 ft pattern). The 12 m period keeps the
# dash shift between 0.1 s history frames unambiguous up to 60 m/s, so ego motion is visible.
DASH_LENGTH_M = 3.0
DASH_PERIOD_M = 12.0


class MapClass(IntEnum):
    DIVIDER = 0
    BOUNDARY = 1
    CENTRELINE = 2


MAP_CLASS_NAMES = tuple(c.name.lower() for c in MapClass)

# highway-env LineType values: NONE 0, STRIPED 1, CONTINUOUS 2, CONTINUOUS_LINE 3.
_LINE_TYPE_TO_CLASS = {1: MapClass.DIVIDER, 2: MapClass.BOUNDARY, 3: MapClass.BOUNDARY}


@dataclass(frozen=True)
class RoadMap:
    """Road geometry of one episode.

    lines: polylines, each (P_i, 2) float64 [m] world frame, sampled every ~1 m.
    line_classes: (L,) int8 MapClass of each line.
    drivable_quads: (Q, 4, 2) float64 [m] world frame; their union is the drivable area.
    dashes: (D, 2, 2) float64 [m] world frame; start and end of each painted divider dash.
    centreline_priorities: the right of way of each CENTRELINE line's lane, in the order those lines
    come in `lines` (highway-env's lane priority: at a junction the car on the lower one yields);
    empty where the map gives none.
    centreline_widths: the width [m] of each CENTRELINE line's lane (its narrowest), in the same
    order; empty where the map gives none.
    """

    lines: tuple[np.ndarray, ...]
    line_classes: np.ndarray
    drivable_quads: np.ndarray
    dashes: np.ndarray
    centreline_priorities: tuple[int, ...] = ()
    centreline_widths: tuple[float, ...] = ()

    def validate(self) -> None:
        if len(self.lines) != len(self.line_classes):
            raise ValueError(f"RoadMap: {len(self.lines)} lines but {len(self.line_classes)} classes")
        if self.drivable_quads.ndim != 3 or self.drivable_quads.shape[1:] != (4, 2):
            raise ValueError(f"RoadMap: drivable_quads must be (Q, 4, 2), got {self.drivable_quads.shape}")
        if self.dashes.ndim != 3 or self.dashes.shape[1:] != (2, 2):
            raise ValueError(f"RoadMap: dashes must be (D, 2, 2), got {self.dashes.shape}")
        centrelines = int(np.sum(self.line_classes == MapClass.CENTRELINE))
        if self.centreline_priorities and len(self.centreline_priorities) != centrelines:
            raise ValueError(f"RoadMap: {len(self.centreline_priorities)} centreline priorities for {centrelines} centrelines")
        if self.centreline_widths and len(self.centreline_widths) != centrelines:
            raise ValueError(f"RoadMap: {len(self.centreline_widths)} centreline widths for {centrelines} centrelines")
        for line in self.lines:
            if line.ndim != 2 or line.shape[1] != 2 or len(line) < 2:
                raise ValueError(f"RoadMap: each line must be (P>=2, 2), got {line.shape}")


def _lane_s_window(lane, region: tuple[float, float, float, float] | None) -> tuple[float, float] | None:
    """Arc-length window of a lane that lies inside region (highway-env frame) or None if none does."""
    if region is None:
        return 0.0, float(lane.length)
    x0, y0, x1, y1 = region
    coarse = np.linspace(0.0, lane.length, max(2, int(np.ceil(lane.length / 5.0)) + 1))
    pts = np.array([lane.position(s, 0.0) for s in coarse])
    inside = (pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (pts[:, 1] >= y0) & (pts[:, 1] <= y1)
    if not inside.any():
        return None
    idx = np.flatnonzero(inside)
    lo = coarse[max(idx[0] - 1, 0)]
    hi = coarse[min(idx[-1] + 1, len(coarse) - 1)]
    return float(lo), float(hi)


def _line_key(points: np.ndarray) -> tuple:
    """Direction-free key of a polyline, to drop lines that two lanes both paint."""
    ends = sorted([tuple(np.round(points[0], 0)), tuple(np.round(points[-1], 0))])
    return (*ends, tuple(np.round(points[len(points) // 2], 0)))


def extract_road_map(road, region: tuple[float, float, float, float] | None = None) -> RoadMap:
    """Sample every lane of a highway-env road.

    region: (x_min, y_min, x_max, y_max) [m] in highway-env's frame; lanes are cut to it, so that a
    10 km highway costs only the part the episode can see.
    """
    lines: list[np.ndarray] = []
    classes: list[int] = []
    quads: list[np.ndarray] = []
    dashes: list[np.ndarray] = []
    priorities: list[int] = []
    widths: list[float] = []
    seen: set[tuple] = set()
    for _from, tos in road.network.graph.items():
        for _to, lanes in tos.items():
            for lane in lanes:
                window = _lane_s_window(lane, region)
                if window is None:
                    continue
                s0, s1 = window
                n = max(2, int(np.ceil((s1 - s0) / SAMPLE_SPACING_M)) + 1)
                s = np.linspace(s0, s1, n)
                half_w = np.array([lane.width_at(si) / 2.0 for si in s])
                centre = np.array([lane.position(si, 0.0) for si in s])
                # side 0 of highway-env is at lateral -w/2, side 1 at +w/2.
                sides = [np.array([lane.position(si, -hw) for si, hw in zip(s, half_w)]),
                         np.array([lane.position(si, hw) for si, hw in zip(s, half_w)])]
                centre_w = from_highway_env(centre)
                sides_w = [from_highway_env(p) for p in sides]
                lines.append(centre_w)
                classes.append(MapClass.CENTRELINE)
                priorities.append(int(getattr(lane, "priority", 0)))
                widths.append(float(2.0 * half_w.min()))
                quads.append(np.stack([sides_w[0][:-1], sides_w[0][1:], sides_w[1][1:], sides_w[1][:-1]], axis=1))
                for side in (0, 1):
                    cls = _LINE_TYPE_TO_CLASS.get(int(lane.line_types[side]))
                    if cls is None:
                        continue
                    key = (int(cls), *_line_key(sides_w[side]))
                    if key in seen:
                        continue
                    seen.add(key)
                    lines.append(sides_w[side])
                    classes.append(cls)
                    if cls == MapClass.DIVIDER:
                        lateral = (-1.0 if side == 0 else 1.0)
                        first = np.ceil(s0 / DASH_PERIOD_M) * DASH_PERIOD_M
                        for start in np.arange(first, s1 - DASH_LENGTH_M, DASH_PERIOD_M):
                            a = lane.position(start, lateral * lane.width_at(start) / 2.0)
                            b = lane.position(start + DASH_LENGTH_M, lateral * lane.width_at(start + DASH_LENGTH_M) / 2.0)
                            dashes.append(from_highway_env(np.stack([a, b])))
    road_map = RoadMap(
        lines=tuple(lines),
        line_classes=np.asarray(classes, dtype=np.int8),
        drivable_quads=np.concatenate(quads) if quads else np.zeros((0, 4, 2)),
        dashes=np.stack(dashes) if dashes else np.zeros((0, 2, 2)),
        centreline_priorities=tuple(priorities),
        centreline_widths=tuple(widths),
    )
    road_map.validate()
    return road_map


EDGE_PROBE_M = 0.5


def _quads_containing(points: np.ndarray, quads: np.ndarray, tree, reach: float) -> list[np.ndarray]:
    """For each point, the indices of the (convex) quads that hold it."""
    held = []
    for point, near in zip(points, tree.query_ball_point(points, reach)):
        if not near:
            held.append(np.zeros(0, int))
            continue
        near = np.asarray(near)
        corners = quads[near]
        edge = np.roll(corners, -1, axis=1) - corners
        rel = point - corners
        cross = edge[..., 0] * rel[..., 1] - edge[..., 1] * rel[..., 0]
        inside = (cross >= -1e-9).all(1) | (cross <= 1e-9).all(1)
        held.append(near[inside])
    return held


def drivable_edges(road_map: RoadMap, probe_m: float = EDGE_PROBE_M) -> tuple[np.ndarray, ...]:
    """The lines cut to where they are edges of the drivable area: each point (P_i, 2) [m] world
    frame, NaN where the line runs through the road.

    BOUNDARY lines: highway-env paints a lane's continuous line along its whole length, also where
    another lane joins across it: a roundabout ring's outer line runs across every entry and exit,
    and a car entering the ring drives over it with its centre. Such a point has lanes flowing the
    same way on both sides (EDGE_PROBE_M to each side lies on a lane, and the two lanes' directions
    agree); a line between opposing lanes, or with no road beyond it, stays an edge.

    DIVIDER lines (striped) are edges where they run between opposing lanes only: highway-env judges
    a car on the road while it is on the nearest lane of its own heading, so a car whose centre
    crosses the centre line of a two-way road into the oncoming lane is off the road (an
    intersection's approach, a roundabout's entries), while a car changing lanes across a divider
    between lanes of one direction is not."""
    from scipy.spatial import cKDTree

    quads = road_map.drivable_quads
    boundary = [line for line, cls in zip(road_map.lines, road_map.line_classes) if cls == MapClass.BOUNDARY]
    dividers = [line for line, cls in zip(road_map.lines, road_map.line_classes) if cls == MapClass.DIVIDER]
    if len(quads) == 0:
        return tuple(line.astype(float) for line in boundary)
    centres = quads.mean(axis=1)
    reach = float(np.linalg.norm(quads - centres[:, None], axis=-1).max()) + 1e-6
    tree = cKDTree(centres)
    along = quads[:, 1] - quads[:, 0]  # side 0's direction: the lane's
    along = along / np.maximum(np.linalg.norm(along, axis=-1, keepdims=True), 1e-9)
    def sides(line: np.ndarray) -> tuple[list[np.ndarray], list[np.ndarray]]:
        tangent = np.gradient(line, axis=0)
        tangent = tangent / np.maximum(np.linalg.norm(tangent, axis=-1, keepdims=True), 1e-9)
        normal = np.c_[-tangent[:, 1], tangent[:, 0]]
        return (_quads_containing(line + probe_m * normal, quads, tree, reach),
                _quads_containing(line - probe_m * normal, quads, tree, reach))

    edges = []
    for line in boundary:
        through = np.array([len(a) > 0 and len(b) > 0 and bool(((along[a] @ along[b].T) > 0).any())
                            for a, b in zip(*sides(line))])
        edge = line.astype(float).copy()
        edge[through] = np.nan
        edges.append(edge)
    for line in dividers:
        opposing = np.array([len(a) > 0 and len(b) > 0 and bool(((along[a] @ along[b].T) < 0).all())
                             for a, b in zip(*sides(line))])
        if opposing.any():
            edge = line.astype(float).copy()
            edge[~opposing] = np.nan
            edges.append(edge)
    return tuple(edges)


def resample_polyline(points: np.ndarray, num: int) -> np.ndarray:
    """Resample a polyline (P, 2) to num points equally spaced in arc length."""
    seg = np.linalg.norm(np.diff(points, axis=0), axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)])
    if s[-1] <= 1e-9:
        return np.repeat(points[:1], num, axis=0)
    target = np.linspace(0.0, s[-1], num)
    return np.stack([np.interp(target, s, points[:, 0]), np.interp(target, s, points[:, 1])], axis=-1)


def clip_polyline_runs(points: np.ndarray, inside: np.ndarray, min_points: int = 2) -> list[np.ndarray]:
    """Split a polyline into the runs of consecutive points flagged inside."""
    runs: list[np.ndarray] = []
    if not inside.any():
        return runs
    edges = np.diff(np.concatenate([[0], inside.astype(np.int8), [0]]))
    for start, stop in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
        if stop - start >= min_points:
            runs.append(points[start:stop])
    return runs
