"""Road-boundary check (part of step 3): does the car leave the road at any step?

Three rules (SafetyConfig.road_check):
  footprint  the car's whole box stays inside the road edges: boundary polylines are resampled every
             SPACING_M, and a step is off the road when one of those points falls inside the box (a
             line crossing a box at least SPACING_M wide leaves a point inside it). What a real car
             needs, and the default.
  centre     the car's centre never crosses a road edge between two steps: exact segment
             intersection. What a simulator that judges the road by the car's centre on a lane
             (highway-env) calls leaving the road, where its edges are painted.
  lane       the centre rule, and where the map's lane centrelines are given (RoadBoundaries.lanes)
             the centre stays on its lane: at every step after the first, the lane it is nearest by
             distance plus heading difference [m + rad] holds it within half that lane's width
             (LANE_MARGIN_M less at an edge with no lane alongside; each lane reaching
             LANE_END_REACH_M past its ends). highway-env's own judgement (the centre within half a
             width of the lane nearest by that same weighted distance, its vehicle length past the
             ends), where the edges are cut.
A k-d tree (footprint) or a grid of the segments (centre, compiled) keeps each test to the boundary
near the car.

Why the lanes: a map's edges are cut where lanes join across them, and a roundabout's entry opens
onto its ring there. Measured in highway-env's roundabouts (3 of 120 held-out episodes at the
centre rule): the ego followed its last plan out of the entry lane where the ring begins, its
centre 2.0 m off the entry's centre and 1.97 m off the ring lane's, headed 0.42 rad off the first
and 0.62 rad off the second, so the entry was its lane, and the simulator took it off the road
without an edge crossed. A car whose centre is already off every lane, where the map has none (a
gap in it, or a car already off), is judged by the edges alone: the lanes then say nothing that
could be trusted. The highway-env stack keeps the centre rule: with the lanes it left the road at
the entries of two other held-out roundabouts the same way, following a last plan the rule had
passed, and scored lower (docs/benchmarks.md, "The lane rule").
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit
from scipy.spatial import cKDTree

from cogad.safety.config import ROAD_RULES
from cogad.safety.densify import DenseTrajectories
from cogad.safety.geometry import even_parts
from cogad.safety.types import RoadBoundaries

SPACING_M = 0.25
NEIGHBOURS = 16


def boundary_points(boundaries: RoadBoundaries | None) -> np.ndarray:
    """(P, 2) points every SPACING_M along the boundary polylines' segments between finite points,
    all at once (a map arrives as hundreds of short segments; a Python loop over them cost ms)."""
    return _resampled(boundaries)[0]


def boundary_segments(boundaries: RoadBoundaries | None) -> np.ndarray:
    """(M, 2, 2) the boundary polylines as segments at most SPACING_M long (between finite points)."""
    return _segments(*_resampled(boundaries))


def _segments(points: np.ndarray, starts: np.ndarray) -> np.ndarray:
    return np.stack([points[starts], points[starts + 1]], 1) if len(starts) else np.zeros((0, 2, 2))


def boundary_problems(boundaries: RoadBoundaries | None, lanes: bool = False) -> tuple[str, ...]:
    """What is wrong with road boundaries that were given: `boundaries_unusable:<why>` where not one
    finite segment is left (the road cannot be checked, which is not an empty road),
    `boundaries_repaired:<n>_segments_not_finite_dropped` where some were dropped; with lanes (the
    "lane" rule, which reads them), the same for the lanes where given; () for None or boundaries
    that are whole. Cheap: one pass over the points."""
    if boundaries is None:
        return ()
    lanes = _lane_problems(boundaries) if lanes else ()
    if any(p.startswith("boundaries_unusable") for p in lanes):
        return lanes
    return _edge_problems(boundaries) + lanes


def _lane_problems(boundaries: RoadBoundaries) -> tuple[str, ...]:
    """boundary_problems of the lanes: unusable where they cannot be read, where their widths do not
    pair with them or are not positive, or where not one finite segment is left of lanes given."""
    if not len(boundaries.lanes):
        return ()
    if len(boundaries.lane_widths) != len(boundaries.lanes):
        return (f"boundaries_unusable:{len(boundaries.lane_widths)}_lane_widths_for_{len(boundaries.lanes)}_lanes",)
    try:
        lines = [np.asarray(line, float) for line in boundaries.lanes]
        widths = np.asarray(boundaries.lane_widths, float)
    except (TypeError, ValueError):
        return ("boundaries_unusable:lanes_not_numbers",)
    bad = [line.shape for line in lines if line.ndim != 2 or line.shape[-1] != 2 or len(line) < 2]
    if bad:
        return (f"boundaries_unusable:lane_of_shape_{bad[0]}_not_(P>=2,2)",)
    if not (np.isfinite(widths) & (widths > 0)).all():
        return ("boundaries_unusable:lane_width_not_positive",)
    finite = [np.isfinite(line).all(axis=1) for line in lines]
    segments = sum(len(line) - 1 for line in lines)
    kept = sum(int((ok[:-1] & ok[1:]).sum()) for ok in finite)
    if kept == 0:
        return ("boundaries_unusable:no_finite_lane_segment",)
    return (f"boundaries_repaired:{segments - kept}_lane_segments_not_finite_dropped",) if kept < segments else ()


def _edge_problems(boundaries: RoadBoundaries) -> tuple[str, ...]:
    try:
        lines = [np.asarray(line, float) for line in boundaries.valid_points()]
    except (TypeError, ValueError):
        return ("boundaries_unusable:not_numbers",)
    if not lines:
        return ()  # every line masked out: no road was given
    bad = [line.shape for line in lines if line.ndim != 2 or line.shape[-1] != 2 or len(line) < 2]
    if bad:
        return (f"boundaries_unusable:polylines_of_shape_{bad[0]}_not_(P>=2,2)",)
    finite = [np.isfinite(line).all(axis=1) for line in lines]
    segments = sum(len(line) - 1 for line in lines)
    kept = sum(int((ok[:-1] & ok[1:]).sum()) for ok in finite)
    if kept == 0:
        return ("boundaries_unusable:no_finite_segment",)
    return (f"boundaries_repaired:{segments - kept}_segments_not_finite_dropped",) if kept < segments else ()


def _resampled(boundaries: RoadBoundaries | None) -> tuple[np.ndarray, np.ndarray]:
    """(P, 2) points every SPACING_M along the polylines, and the indices of the points that start a
    segment (the next point continues the same line)."""
    if boundaries is None:
        return np.zeros((0, 2)), np.zeros(0, int)
    try:
        lines = np.asarray(boundaries.points, float)
    except ValueError:  # ragged polylines: each on its own
        pieces = [_resampled(RoadBoundaries(line[None])) for line in boundaries.valid_points()]
        if not pieces:
            return np.zeros((0, 2)), np.zeros(0, int)
        offsets = np.cumsum([0] + [len(p) for p, _ in pieces[:-1]])
        return (np.concatenate([p for p, _ in pieces]),
                np.concatenate([starts + offset for (_, starts), offset in zip(pieces, offsets)]))
    if lines.ndim != 3 or lines.shape[1] < 2 or lines.shape[2] != 2 or len(lines) == 0:
        return np.zeros((0, 2)), np.zeros(0, int)
    mask = np.ones(len(lines), bool) if boundaries.mask is None else np.asarray(boundaries.mask, bool)
    lines = lines[mask]
    start, end = lines[:, :-1].reshape(-1, 2), lines[:, 1:].reshape(-1, 2)
    keep = np.isfinite(start).all(-1) & np.isfinite(end).all(-1)
    # a run of segments contributes its end point once (the starts cover the rest)
    per_line = keep.reshape(len(lines), -1)
    run_end = (per_line & ~np.c_[per_line[:, 1:], np.zeros((len(lines), 1), bool)]).reshape(-1)
    tail = end[run_end]
    run_end = run_end[keep.reshape(-1)]
    start, vector = start[keep], (end - start)[keep]
    if len(start) == 0:
        return np.zeros((0, 2)), np.zeros(0, int)
    counts = np.maximum(np.ceil(np.linalg.norm(vector, axis=-1) / SPACING_M).astype(int), 1)
    segment, fraction, _ = even_parts(counts)
    points = start[segment] + vector[segment] * fraction[:, None]
    # every run's tail goes right after the run's last piece, so that each point that is not a
    # tail starts a segment to the next point
    ends_run = (np.cumsum(counts) - 1)[run_end]
    everything = np.insert(points, ends_run + 1, tail, axis=0)
    is_tail = np.zeros(len(everything), bool)
    is_tail[ends_run + 1 + np.arange(len(ends_run))] = True
    return everything, np.flatnonzero(~is_tail)


def first_boundary_crossing(ego: DenseTrajectories, points: np.ndarray, length: float, width: float,
                            tree: cKDTree | None = None) -> np.ndarray:
    """(N,) time [s] of the first step whose ego box holds a boundary point (inf if none). tree: a
    k-d tree of the points, when one is at hand."""
    n, s1 = ego.xy.shape[:2]
    first = np.full(n, np.inf)
    if len(points) == 0 or n == 0:
        return first
    tree = cKDTree(points) if tree is None else tree
    centres = ego.xy[:, 1:].reshape(-1, 2)
    yaw = ego.yaw[:, 1:].reshape(-1)
    k = min(NEIGHBOURS, len(points))
    dist, idx = tree.query(centres, k=k, distance_upper_bound=0.5 * np.hypot(length, width))
    dist, idx = dist.reshape(len(centres), k), idx.reshape(len(centres), k)
    found = np.isfinite(dist)
    if not found.any():
        return first
    pts = points[np.where(found, idx, 0)] - centres[:, None]
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]
    along = pts[..., 0] * c + pts[..., 1] * s
    across = -pts[..., 0] * s + pts[..., 1] * c
    inside = found & (np.abs(along) <= length / 2) & (np.abs(across) <= width / 2)
    hit = inside.any(-1).reshape(n, s1 - 1)
    dt = float(ego.t[1] - ego.t[0])
    rows = hit.any(1)
    first[rows] = (hit[rows].argmax(1) + 1) * dt
    return first


CENTRE_PIECE_M = 0.5  # the centre path is cut into pieces this long, so that each looks only nearby


def first_centre_crossing(ego: DenseTrajectories, segments: np.ndarray, cells: "SegmentCells | None" = None) -> np.ndarray:
    """(N,) time [s] of the first step whose centre path (from the previous sample) meets a boundary
    segment (M, 2, 2), touching included (inf if none). cells: the segments' SegmentCells, when at
    hand.

    Each step is cut into pieces of at most CENTRE_PIECE_M, and each piece is tested against the
    segments filed under the grid cells its bounding box covers: a segment that meets the piece
    shares a point with it, and that point's cell is under both boxes. A wild candidate with steps
    of tens of metres costs pieces, not a search of half the map per step. Compiled
    (_first_centre_crossing): in numpy, with k-d tree queries per piece, this stage took 4.6 ms a
    stack tick at the median and 11 ms at p99."""
    n, s1 = ego.xy.shape[:2]
    if len(segments) == 0 or n == 0 or s1 < 2:
        return np.full(n, np.inf)
    cells = SegmentCells.of(segments) if cells is None else cells
    return _first_centre_crossing(np.ascontiguousarray(ego.xy, np.float64), cells.segments, cells.keys, cells.items,
                                  cells.origin[0], cells.origin[1], cells.cell, cells.columns, cells.rows,
                                  CENTRE_PIECE_M, float(ego.t[1] - ego.t[0]))


CELL_M = 1.0  # the grid cell of SegmentCells: a piece (0.5 m) or a segment (0.25 m) covers at most 2 x 2
MAX_CELLS_PER_AXIS = 1 << 30  # a wider map gets larger cells: a cell's key (column x 2^31 + row) fits 62 bits


@dataclass(frozen=True)
class SegmentCells:
    """Boundary (or lane) segments (M, 2, 2) filed under the grid cells (`cell` wide, CELL_M or the
    cell_m asked for, unless the map is wider than MAX_CELLS_PER_AXIS of them) that their bounding
    boxes cover: keys (P,) the cells in increasing order (column x 2^31 + row, counted from origin,
    columns x rows in all), items (P,) the segment filed under each."""

    segments: np.ndarray
    origin: tuple[float, float]
    cell: float
    columns: int
    rows: int
    keys: np.ndarray
    items: np.ndarray

    @classmethod
    def of(cls, segments: np.ndarray, cell_m: float = CELL_M) -> "SegmentCells":
        segments = np.ascontiguousarray(segments, np.float64)
        low, high = segments.reshape(-1, 2).min(0) - cell_m, segments.reshape(-1, 2).max(0) + cell_m
        cell = max(cell_m, float((high - low).max()) / MAX_CELLS_PER_AXIS)
        columns, rows = (int((high - low)[axis] // cell) + 1 for axis in (0, 1))
        keys, items = _segment_cells(segments, float(low[0]), float(low[1]), cell)
        return cls(segments, (float(low[0]), float(low[1])), cell, columns, rows, keys, items)


_ROW_SPAN = 1 << 31  # a cell's key: column x _ROW_SPAN + row


@njit(cache=True)
def _box_cells(ax, ay, bx, by, origin_x, origin_y, cell):
    """(first column, last column, first row, last row) of the cells the bounding box of the segment
    from (ax, ay) to (bx, by) covers."""
    return (int(math.floor((min(ax, bx) - origin_x) / cell)), int(math.floor((max(ax, bx) - origin_x) / cell)),
            int(math.floor((min(ay, by) - origin_y) / cell)), int(math.floor((max(ay, by) - origin_y) / cell)))


@njit(cache=True)
def _segment_cells(segments, origin_x, origin_y, cell):
    count = 0
    for j in range(segments.shape[0]):
        x0, x1, y0, y1 = _box_cells(segments[j, 0, 0], segments[j, 0, 1], segments[j, 1, 0], segments[j, 1, 1],
                                    origin_x, origin_y, cell)
        count += (x1 - x0 + 1) * (y1 - y0 + 1)
    keys = np.empty(count, np.int64)
    items = np.empty(count, np.int64)
    at = 0
    for j in range(segments.shape[0]):
        x0, x1, y0, y1 = _box_cells(segments[j, 0, 0], segments[j, 0, 1], segments[j, 1, 0], segments[j, 1, 1],
                                    origin_x, origin_y, cell)
        for ix in range(x0, x1 + 1):
            for iy in range(y0, y1 + 1):
                keys[at], items[at] = ix * _ROW_SPAN + iy, j
                at += 1
    order = np.argsort(keys, kind="mergesort")
    return keys[order], items[order]


@njit(cache=True)
def _cross(ux, uy, vx, vy):
    return ux * vy - uy * vx


@njit(cache=True)
def _piece_meets(ax, ay, bx, by, segments, keys, items, origin_x, origin_y, cell, columns, rows):
    """Whether the piece from (ax, ay) to (bx, by) meets a segment filed under a cell it covers
    (touching included)."""
    x0, x1, y0, y1 = _box_cells(ax, ay, bx, by, origin_x, origin_y, cell)
    # within the grid: no segment lies outside it
    for ix in range(max(x0, 0), min(x1, columns - 1) + 1):
        for iy in range(max(y0, 0), min(y1, rows - 1) + 1):
            key = ix * _ROW_SPAN + iy
            j = np.searchsorted(keys, key)
            while j < keys.shape[0] and keys[j] == key:
                seg = items[j]
                cx, cy, dx, dy = segments[seg, 0, 0], segments[seg, 0, 1], segments[seg, 1, 0], segments[seg, 1, 1]
                if (_cross(dx - cx, dy - cy, ax - cx, ay - cy) * _cross(dx - cx, dy - cy, bx - cx, by - cy) <= 0
                        and _cross(bx - ax, by - ay, cx - ax, cy - ay) * _cross(bx - ax, by - ay, dx - ax, dy - ay) <= 0):
                    return True
                j += 1
    return False


@njit(cache=True)
def _first_centre_crossing(xy, segments, keys, items, origin_x, origin_y, cell, columns, rows, piece_m, dt):
    n, s1 = xy.shape[0], xy.shape[1]
    first = np.full(n, np.inf)
    for c in range(n):
        for k in range(s1 - 1):
            sx, sy = xy[c, k, 0], xy[c, k, 1]
            vx, vy = xy[c, k + 1, 0] - sx, xy[c, k + 1, 1] - sy
            pieces = int(max(math.ceil(math.sqrt(vx * vx + vy * vy) / piece_m), 1.0))
            meets = False
            for index in range(pieces):
                lo, hi = index / pieces, (index + 1) / pieces
                if _piece_meets(sx + vx * lo, sy + vy * lo, sx + vx * hi, sy + vy * hi, segments, keys, items,
                                origin_x, origin_y, cell, columns, rows):
                    meets = True
                    break
            if meets:
                first[c] = (k + 1) * dt
                break
    return first


# A lane segment within LANE_CELL_M of the car's centre is always looked at (the 3 x 3 grid cells
# around it). A lane farther off can be nearer by distance plus heading difference only where the
# nearest one found is turned from the car by more than LANE_CELL_M less its distance [rad], i.e.
# at least 2 rad for a centre still on its lane: a lane running the other way
LANE_CELL_M = 4.0
# Within LANE_MARGIN_M of its lane's edge the centre is on the road only where another lane runs
# alongside it there (within LANE_MARGIN_M of that lane's edge, headed within ALONGSIDE_RAD of the
# first): a lane change crosses the line between two lanes, while a car at an edge with nothing beside
# it is about to leave the road. highway-env measures a sine lane's offset (a roundabout's entries)
# across the lane's axis, not across the lane, up to 0.12 m more than the distance to its centre
# (3 000 random poses, judged by its own closest lane and on_lane): without the margin, the rule let
# the ego of a held-out roundabout leave its entry as before, off the road at highway-env's 2.0004 m
LANE_MARGIN_M = 0.15
ALONGSIDE_RAD = 0.3
# each lane reaches this far past either end, straight on, as highway-env's on_lane has it (its
# vehicle length): past the end the centre is still on the lane within half its width of that line,
# and the lane nearest by distance and heading counts the distance past its end too. highway-env's
# roundabout entries end metres short of the ring lanes they join: without the reach, 112 to 144 of
# the 180 plans a tick left the road at the entry's end, for an ego standing there (a held-out
# roundabout, 2 000 163, that then completed 0.59 of its route against 0.87)
LANE_END_REACH_M = 5.0
# a lane's polyline is a chord of its curve: on the line between two lanes of a roundabout's ring,
# the centre lies a few millimetres beyond both half widths (1 m chords of a 20 m circle: 6 mm);
# this much beyond is still on the road where a lane runs alongside
CHORD_TOLERANCE_M = 0.01


def lane_segments(boundaries: RoadBoundaries | None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                                                             np.ndarray]:
    """(M, 2, 2) the lane centrelines' segments between finite points, with each lane's reach past
    its ends (LANE_END_REACH_M, straight on, each from the lane's end outward), (M,) the heading
    [rad] of each (its lane's direction of travel), (M,) the half width [m] of its lane, (M,) the
    index of its lane, (M,) whether it is a reach past an end; empty without lanes."""
    if boundaries is None or not len(boundaries.lanes):
        return np.zeros((0, 2, 2)), np.zeros(0), np.zeros(0), np.zeros(0, np.int64), np.zeros(0, bool)
    # all lanes at once, each point's segment to the next kept where both are finite, distinct and
    # of one lane (a loop over a map's dozens of lanes cost a millisecond a tick)
    lines = [np.asarray(line, float) for line in boundaries.lanes]
    points = np.concatenate(lines)
    owner = np.repeat(np.arange(len(lines)), [len(line) for line in lines])
    start, end = points[:-1], points[1:]
    step = end - start
    keep = (owner[:-1] == owner[1:]) & np.isfinite(start).all(-1) & np.isfinite(end).all(-1) \
        & (np.abs(step).sum(-1) > 0)
    owner = owner[:-1][keep]
    segments, step = np.stack([start[keep], end[keep]], 1), step[keep]
    if not len(segments):
        return np.zeros((0, 2, 2)), np.zeros(0), np.zeros(0), np.zeros(0, np.int64), np.zeros(0, bool)
    direction = step / np.linalg.norm(step, axis=-1, keepdims=True)
    first = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])  # each lane's first segment
    last = np.r_[first[1:] - 1, len(owner) - 1]  # and its last
    before = np.stack([segments[first, 0], segments[first, 0] - LANE_END_REACH_M * direction[first]], 1)
    after = np.stack([segments[last, 1], segments[last, 1] + LANE_END_REACH_M * direction[last]], 1)
    owner = np.concatenate([owner, owner[first], owner[last]]).astype(np.int64)
    headings = np.arctan2(step[:, 1], step[:, 0])
    return (np.concatenate([segments, before, after]), np.concatenate([headings, headings[first], headings[last]]),
            0.5 * np.asarray(boundaries.lane_widths, float)[owner], owner,
            np.r_[np.zeros(len(segments), bool), np.ones(len(first) + len(last), bool)])


def first_lane_exit(ego: DenseTrajectories, segments: np.ndarray, headings: np.ndarray, half_widths: np.ndarray,
                    owners: np.ndarray, beyond: np.ndarray, cells: "SegmentCells | None" = None) -> np.ndarray:
    """(N,) time [s] of the first step whose centre is off its lane (inf if none): the lane segment
    (M, 2, 2) nearest by distance plus heading difference (headings (M,) [rad]) is farther than its
    half width (half_widths (M,) [m]), or within LANE_MARGIN_M of it with no other lane (owners (M,):
    each segment's lane) alongside, or no lane lies within LANE_CELL_M; a segment that reaches past
    a lane's end (beyond (M,)) adds the distance past the end to the lane's. A trajectory whose first
    sample (the car now) is off its lane is not judged (inf). cells: the segments' SegmentCells of
    LANE_CELL_M, when at hand. Compiled (_first_lane_exit)."""
    n, s1 = ego.xy.shape[:2]
    if len(segments) == 0 or n == 0:
        return np.full(n, np.inf)
    cells = SegmentCells.of(segments, LANE_CELL_M) if cells is None else cells
    return _first_lane_exit(np.ascontiguousarray(ego.xy, np.float64), np.ascontiguousarray(ego.yaw, np.float64),
                            cells.segments, np.ascontiguousarray(headings, np.float64),
                            np.ascontiguousarray(half_widths, np.float64), np.ascontiguousarray(owners, np.int64),
                            np.ascontiguousarray(beyond, np.bool_), cells.keys, cells.items,
                            cells.origin[0], cells.origin[1], cells.cell, cells.columns, cells.rows,
                            float(ego.t[1] - ego.t[0]) if s1 > 1 else 0.0)


@njit(cache=True)
def _segment_distance(px, py, segments, seg):
    """(distance [m] from (px, py) to the segment, how far along it [m] the nearest point lies)."""
    ax, ay = segments[seg, 0, 0], segments[seg, 0, 1]
    vx, vy = segments[seg, 1, 0] - ax, segments[seg, 1, 1] - ay
    u = min(max(((px - ax) * vx + (py - ay) * vy) / (vx * vx + vy * vy), 0.0), 1.0)
    dx, dy = px - ax - u * vx, py - ay - u * vy
    return math.sqrt(dx * dx + dy * dy), u * math.sqrt(vx * vx + vy * vy)


@njit(cache=True)
def _lane_distance(px, py, segments, beyond, seg):
    """(distance [m] from (px, py) to the lane segment, how far past its lane's end the nearest point
    lies [m]: 0 on the lane itself); distance inf past the end of a lane's reach."""
    distance, along = _segment_distance(px, py, segments, seg)
    if not beyond[seg]:
        return distance, 0.0
    if along >= LANE_END_REACH_M - 1e-9:
        return np.inf, along
    return distance, along


@njit(cache=True)
def _turn(yaw, heading):
    turn = yaw - heading
    return abs(math.atan2(math.sin(turn), math.cos(turn)))


@njit(cache=True)
def _cell_spans(px, py, keys, origin_x, origin_y, cell, columns, rows, spans):
    """Fill spans (9, 2) with the [first, last) indices into keys of the 3 x 3 grid cells around
    (px, py) that lie in the grid; their count."""
    ix = int(math.floor((px - origin_x) / cell))
    iy = int(math.floor((py - origin_y) / cell))
    count = 0
    for gx in range(max(ix - 1, 0), min(ix + 1, columns - 1) + 1):
        for gy in range(max(iy - 1, 0), min(iy + 1, rows - 1) + 1):
            key = gx * _ROW_SPAN + gy
            spans[count, 0] = np.searchsorted(keys, key)
            spans[count, 1] = np.searchsorted(keys, key, side="right")
            count += 1
    return count


@njit(cache=True)
def _off_lane(px, py, yaw, segments, headings, half_widths, owners, beyond, keys, items, origin_x, origin_y, cell,
              columns, rows, spans):
    """Whether the centre (px, py) headed `yaw` is off the lane nearest by distance plus heading
    difference (a reach past a lane's end adds the distance past it): beyond its half width, or
    within LANE_MARGIN_M of it with no other lane alongside; also where no lane lies in the 3 x 3
    cells. spans: a (9, 2) buffer for _cell_spans."""
    cells = _cell_spans(px, py, keys, origin_x, origin_y, cell, columns, rows, spans)
    best, gap, lane, lane_heading = np.inf, np.inf, -1, 0.0
    for k in range(cells):
        for j in range(spans[k, 0], spans[k, 1]):
            seg = items[j]
            distance, past = _lane_distance(px, py, segments, beyond, seg)
            if distance + past >= best:  # the heading can only add to it (past the reach: inf)
                continue
            cost = distance + past + _turn(yaw, headings[seg])
            if cost < best:
                best, gap, lane, lane_heading = cost, distance - half_widths[seg], owners[seg], headings[seg]
    if gap <= -LANE_MARGIN_M:
        return False
    if best == np.inf:
        return True
    # the lane's offset is the least over its segments and reaches (highway-env measures it across the
    # lane, past its end too, where the nearest point of its last segment is its end), and at its edge
    # a lane alongside keeps the car on the road
    beside = np.inf
    for k in range(cells):
        for j in range(spans[k, 0], spans[k, 1]):
            seg = items[j]
            distance = _lane_distance(px, py, segments, beyond, seg)[0]
            if owners[seg] == lane:
                gap = min(gap, distance - half_widths[seg])
            elif _turn(lane_heading, headings[seg]) <= ALONGSIDE_RAD:
                beside = min(beside, distance - half_widths[seg])
    if gap <= -LANE_MARGIN_M:
        return False
    return not (gap <= CHORD_TOLERANCE_M and beside <= LANE_MARGIN_M)


@njit(cache=True)
def _first_lane_exit(xy, yaw, segments, headings, half_widths, owners, beyond, keys, items, origin_x, origin_y, cell,
                     columns, rows, dt):
    n, s1 = xy.shape[0], xy.shape[1]
    first = np.full(n, np.inf)
    spans = np.empty((9, 2), np.int64)
    for c in range(n):
        if _off_lane(xy[c, 0, 0], xy[c, 0, 1], yaw[c, 0], segments, headings, half_widths, owners, beyond, keys,
                     items, origin_x, origin_y, cell, columns, rows, spans):
            continue  # off every lane now: the map has no lane here, and the edges alone judge
        for k in range(1, s1):
            if _off_lane(xy[c, k, 0], xy[c, k, 1], yaw[c, k], segments, headings, half_widths, owners, beyond, keys,
                         items, origin_x, origin_y, cell, columns, rows, spans):
                first[c] = k * dt
                break
    return first


@dataclass(frozen=True)
class RoadCheck:
    """One tick's road: the boundaries resampled once (with their k-d trees), the lanes' segments
    filed in their grid (the lane rule's, where lanes are given), and the rule that judges a
    trajectory. length, width: the car's box (the footprint rule's)."""

    rule: str
    length: float
    width: float
    points: np.ndarray
    segments: np.ndarray
    point_tree: cKDTree | None
    segment_cells: SegmentCells | None
    lane_headings: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lane_half_widths: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lane_owners: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    lane_beyond: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    lane_cells: SegmentCells | None = None

    @classmethod
    def of(cls, boundaries: RoadBoundaries | None, rule: str, length: float, width: float) -> "RoadCheck":
        if rule not in ROAD_RULES:
            raise ValueError(f"road_check must be one of {ROAD_RULES}, got {rule!r}")
        points, starts = _resampled(boundaries)
        # one resampling for both the points and the segments
        segments = _segments(points, starts) if rule in ("centre", "lane") else np.zeros((0, 2, 2))
        lanes, headings, half_widths, owners, beyond = lane_segments(boundaries if rule == "lane" else None)
        return cls(rule, float(length), float(width), points, segments,
                   cKDTree(points) if len(points) else None,
                   SegmentCells.of(segments) if len(segments) else None,
                   headings, half_widths, owners, beyond, SegmentCells.of(lanes, LANE_CELL_M) if len(lanes) else None)

    def first_exit(self, ego: DenseTrajectories, rows: np.ndarray | None = None) -> np.ndarray:
        """(N,) time [s] of the first step at which each trajectory leaves the road (inf if none).
        rows: (N,) bool, the trajectories to check; the others are given inf (unchecked)."""
        if rows is not None:
            first = np.full(ego.count, np.inf)
            checked = np.flatnonzero(rows)
            if len(checked):
                first[checked] = self.first_exit(ego.take(checked))
            return first
        if self.rule in ("centre", "lane"):
            crossing = first_centre_crossing(ego, self.segments, self.segment_cells)
            if self.lane_cells is None:
                return crossing
            lanes = self.lane_cells
            return np.minimum(crossing, first_lane_exit(ego, lanes.segments, self.lane_headings, self.lane_half_widths,
                                                        self.lane_owners, self.lane_beyond, lanes))
        return first_boundary_crossing(ego, self.points, self.length, self.width, self.point_tree)

    def room(self, xy: np.ndarray) -> np.ndarray:
        """(S,) how far [m] each position xy (S, 2) may move sideways before the rule's checked
        shape (the centre, or the box's half width to each side) reaches a boundary point: a lower
        bound on the lateral room (inf without points)."""
        if self.point_tree is None:
            return np.full(len(xy), np.inf)
        distance, _ = self.point_tree.query(xy)
        return distance - (0.5 * self.width if self.rule == "footprint" else 0.0)
