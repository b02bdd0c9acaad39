"""Planar geometry that every part of the stack shares (numpy, with the row-wise loops compiled by
numba): angle wrapping, arc length, points along a polyline or along many paths at once (row-wise
interpolation), straight continuation past an end, oriented box corners and the separating-axis test. Ego frame conventions: x forward, y left, yaw counter-clockwise [rad]."""
from __future__ import annotations

import math

import numpy as np
from numba import njit


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Angles [rad] wrapped to [-pi, pi)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def arc_length(xy: np.ndarray) -> np.ndarray:
    """(..., P) [m] cumulative length along polylines (..., P, 2), each starting at 0."""
    xy = np.asarray(xy, np.float64)
    if xy.ndim < 2 or xy.shape[-1] != 2:
        raise ValueError(f"arc_length: points (..., P, 2) expected, got shape {xy.shape}")
    if xy.shape[-2] == 0:
        return np.zeros(xy.shape[:-1])
    return _arc_lengths(np.ascontiguousarray(xy.reshape(-1, *xy.shape[-2:]))).reshape(xy.shape[:-1])


@njit(cache=True)
def _arc_lengths(xy):
    """arc_length of (R, P, 2) polylines, compiled: the sum of each step's length, in order."""
    rows, points = xy.shape[:2]
    arc = np.empty((rows, points))
    for r in range(rows):
        arc[r, 0] = 0.0
        for k in range(1, points):
            dx, dy = xy[r, k, 0] - xy[r, k - 1, 0], xy[r, k, 1] - xy[r, k - 1, 1]
            arc[r, k] = arc[r, k - 1] + math.sqrt(dx * dx + dy * dy)
    return arc


def straight_on(end: np.ndarray, direction: np.ndarray, distance: np.ndarray) -> np.ndarray:
    """Points (K, 2) at distances (K,) [m] from `end` (2,), or from each of K points (K, 2), along the
    unit vector `direction` (2,): how a path is continued straight past its last point."""
    return end + np.asarray(distance)[:, None] * direction


def end_direction(xy: np.ndarray) -> np.ndarray:
    """Unit vector (2,) of a polyline's last segment, or the x axis where that segment is degenerate."""
    if len(xy) < 2:
        return np.array([1.0, 0.0])
    dx, dy = float(xy[-1, 0] - xy[-2, 0]), float(xy[-1, 1] - xy[-2, 1])
    length = math.sqrt(dx * dx + dy * dy)  # in Python floats: numpy's norm of two numbers costs 20x
    if length <= 1e-6:
        return np.array([1.0, 0.0])
    return np.array([dx / length, dy / length])


def along_polyline(path: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points (K, 2) at arc lengths s (K,) [m] on a polyline (P, 2), continued straight beyond its end."""
    arc = arc_length(path)
    if arc[-1] < 1e-6:
        return np.repeat(path[-1:], len(s), 0)
    inside = np.minimum(s, arc[-1])
    xy = np.stack([np.interp(inside, arc, path[:, 0]), np.interp(inside, arc, path[:, 1])], -1)
    return straight_on(xy, end_direction(path), np.maximum(s - arc[-1], 0.0))


@njit(cache=True)
def gradient_rows(f, dt):
    """np.gradient(f, dt, axis=1) of (N, S) samples, S >= 2, compiled with the same expressions
    (central differences inside, first order at the ends): numpy's own costs 0.1-0.2 ms of set-up a
    call, more than the differences themselves on a tick's few hundred rows."""
    n, samples = f.shape
    out = np.empty((n, samples))
    for i in range(n):
        out[i, 0] = (f[i, 1] - f[i, 0]) / dt
        for k in range(1, samples - 1):
            out[i, k] = (f[i, k + 1] - f[i, k - 1]) / (2.0 * dt)
        out[i, samples - 1] = (f[i, samples - 1] - f[i, samples - 2]) / dt
    return out


def interp_rows(x_new: np.ndarray, x: np.ndarray, *ys: np.ndarray) -> list[np.ndarray]:
    """np.interp row by row: for each row r, every y[r] (a function sampled at the non-decreasing
    x[r], (R, P)) at x_new[r] (R, Q), held at the row's ends outside them."""
    # the compiled loop reads its arrays unchecked: every shape is made the loop's here, or refused;
    # each array also comes in one layout whatever the caller's (the queries always a read-only
    # broadcast, the rest writable), so that numba compiles and loads one copy of the loop
    x = np.require(x, np.float64, ["C", "W"])
    if x.ndim != 2 or x.shape[1] == 0:
        raise ValueError(f"interp_rows: samples (R, P >= 1) expected, got shape {x.shape}")
    x_new = np.asarray(x_new, np.float64)
    x_new = np.ascontiguousarray(np.broadcast_to(x_new, (len(x), x_new.shape[-1])))
    stacked = np.stack([np.broadcast_to(np.asarray(y, np.float64), x.shape) for y in ys]) if ys else np.zeros((0,) + x.shape)
    return list(_interp_rows(x_new, x, np.ascontiguousarray(stacked)))


@njit(cache=True)
def _interp_rows(x_new, x, ys):
    """interp_rows compiled, ys stacked (Y, R, P): a binary search per query in its own row (in numpy,
    the rows laid end to end for one search and a dozen passes over the queries cost most of
    retiming a tick's candidates)."""
    rows, p = x.shape
    queries = x_new.shape[1]
    out = np.empty((ys.shape[0], rows, queries))
    for r in range(rows):
        first, last = x[r, 0], x[r, p - 1]
        for j in range(queries):
            value = x_new[r, j]
            if value <= first:
                out[:, r, j] = ys[:, r, 0]
            elif value >= last:
                out[:, r, j] = ys[:, r, p - 1]
            else:  # first < value < last, or value not a number
                hi = min(max(np.searchsorted(x[r], value, side="right"), 1), p - 1)
                lo = hi - 1
                w = (value - x[r, lo]) / (x[r, hi] - x[r, lo]) if x[r, hi] > x[r, lo] else 0.0
                for y in range(ys.shape[0]):
                    out[y, r, j] = ys[y, r, lo] * (1 - w) + ys[y, r, hi] * w
    return out


def along_paths(s: np.ndarray, arc: np.ndarray, xy: np.ndarray, yaw: np.ndarray,
                *extras: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[np.ndarray]]:
    """Poses at arc lengths s (R, Q) [m] along R paths sampled at the non-decreasing arc lengths arc
    (R, P) with positions xy (R, P, 2) and headings yaw (R, P), continued straight along each path's
    last heading past its end (a retimed path that runs on where braking could not stop it):
    (xy (R, Q, 2), yaw (R, Q), past (R, Q) bool: beyond the path's end, every extra (R, P) at s, held
    at the end past it)."""
    inside = np.minimum(s, arc[:, -1:])
    beyond = s - inside
    x, y, heading, *values = interp_rows(inside, arc, xy[..., 0], xy[..., 1], yaw, *extras)
    end = yaw[:, -1:]
    past = beyond > 0
    return (np.stack([x + beyond * np.cos(end), y + beyond * np.sin(end)], -1), np.where(past, end, heading), past,
            values)


def box_corners(xy: np.ndarray, yaw: np.ndarray, length: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Corners (..., 4, 2) of oriented boxes with centres (..., 2) [m], yaw (...) [rad] and sizes (...) [m]:
    front-left, rear-left, rear-right, front-right (counter-clockwise)."""
    xy = np.asarray(xy, dtype=np.float64)
    c, s = np.cos(yaw)[..., None], np.sin(yaw)[..., None]
    hl, hw = (np.asarray(length) / 2.0)[..., None], (np.asarray(width) / 2.0)[..., None]
    local_x = np.array([1.0, -1.0, -1.0, 1.0]) * hl
    local_y = np.array([1.0, 1.0, -1.0, -1.0]) * hw
    return np.stack([xy[..., :1] + c * local_x - s * local_y, xy[..., 1:2] + s * local_x + c * local_y], axis=-1)


def even_parts(counts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Spans cut into counts[i] equal parts each: (owner (P,), start (P,), end (P,)), the span each
    part belongs to and where the part starts and ends, as fractions of its span."""
    counts = np.asarray(counts, int)
    owner = np.repeat(np.arange(len(counts)), counts)
    index = np.arange(len(owner)) - np.repeat(np.cumsum(counts) - counts, counts)
    return owner, index / counts[owner], (index + 1) / counts[owner]


def box_separation(xy_a, yaw_a, length_a, width_a, xy_b, yaw_b, length_b, width_b) -> np.ndarray:
    """The separating-axis gap [m] of pairs of oriented boxes (broadcast over leading dimensions):
    the largest, over the four box axes, of the gap between the boxes' projections. Positive only
    where an axis separates them, and then a lower bound of their distance (equal to it where the
    nearest features face each other, as for boxes side by side). For two rectangles the
    projections reduce to the cosine and sine of the relative yaw, so the test is written out rather
    than projected corner by corner."""
    xy_a, xy_b = np.asarray(xy_a), np.asarray(xy_b)
    return separation_of_offset(xy_b[..., 0] - xy_a[..., 0], xy_b[..., 1] - xy_a[..., 1], np.cos(yaw_a), np.sin(yaw_a),
                                0.5 * np.asarray(length_a), 0.5 * np.asarray(width_a), np.cos(yaw_b), np.sin(yaw_b),
                                0.5 * np.asarray(length_b), 0.5 * np.asarray(width_b))


def separation_of_offset(dx, dy, ca, sa, half_length_a, half_width_a, cb, sb, half_length_b, half_width_b,
                         lateral_only: bool = False):
    """box_separation from B's offset (dx, dy) to A, the boxes' headings as cosine and sine (a
    caller screening many pairs computes them once per pose, not once per pair) and their half
    sizes. lateral_only: the gap along A's lateral axis alone, one of the four and so a cheaper
    lower bound of the separation (what tells a car in the next lane apart)."""
    la, wa, lb, wb = half_length_a, half_width_a, half_length_b, half_width_b
    c = np.abs(ca * cb + sa * sb)  # |cos(b - a)|
    s = np.abs(sa * cb - ca * sb)  # |sin(b - a)|
    lateral = np.abs(-dx * sa + dy * ca) - (wa + lb * s + wb * c)
    if lateral_only:
        return lateral
    return np.maximum.reduce([np.abs(dx * ca + dy * sa) - (la + lb * c + wb * s), lateral,
                              np.abs(dx * cb + dy * sb) - (lb + la * c + wa * s),
                              np.abs(-dx * sb + dy * cb) - (wb + la * s + wa * c)])


def boxes_may_touch(xy_a, yaw_a, length_a, width_a, xy_b, yaw_b, length_b, width_b, slack: float = 0.0) -> np.ndarray:
    """Separating-axis test for pairs of oriented boxes: False only where one of the four box axes
    separates them by more than slack [m]. With slack 0, touching boxes count as overlapping."""
    return box_separation(xy_a, yaw_a, length_a, width_a, xy_b, yaw_b, length_b, width_b) <= slack


def integrate_curvature(s: np.ndarray, curvature: np.ndarray, start=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """x, y, yaw along arc lengths s (P,) with curvature (P,) from the pose start (x, y, yaw), by the
    midpoint rule: the path a car drives with that curvature."""
    ds = np.diff(s)
    yaw = start[2] + np.r_[0.0, np.cumsum(0.5 * (curvature[1:] + curvature[:-1]) * ds)]
    mid = 0.5 * (yaw[1:] + yaw[:-1])
    x = start[0] + np.r_[0.0, np.cumsum(np.cos(mid) * ds)]
    y = start[1] + np.r_[0.0, np.cumsum(np.sin(mid) * ds)]
    return x, y, yaw
