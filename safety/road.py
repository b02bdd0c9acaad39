"""Road-boundary check (part of step 3): does the ego box cross a boundary line at any step?

Boundary polylines are resampled every SPACING_M, and a step is off the road when one of those
points falls inside the ego box (a line crossing a box at least 1 m wide must leave a point inside
it at this spacing). A k-d tree keeps the test to the points near each box.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from cogad.safety.densify import DenseTrajectories
from cogad.safety.types import RoadBoundaries

SPACING_M = 0.25
NEIGHBOURS = 16


def boundary_points(boundaries: RoadBoundaries | None) -> np.ndarray:
    """(P, 2) points every SPACING_M along the boundary polylines' segments between finite points,
    all at once (a map arrives as hundreds of short segments; a Python loop over them cost ms)."""
    if boundaries is None:
        return np.zeros((0, 2))
    try:
        lines = np.asarray(boundaries.points, float)
    except ValueError:  # ragged polylines: each on its own
        pieces = [boundary_points(RoadBoundaries(line[None])) for line in boundaries.valid_points()]
        return np.concatenate(pieces) if pieces else np.zeros((0, 2))
    if lines.ndim != 3 or lines.shape[1] < 2 or lines.shape[2] != 2 or len(lines) == 0:
        return np.zeros((0, 2))
    mask = np.ones(len(lines), bool) if boundaries.mask is None else np.asarray(boundaries.mask, bool)
    lines = lines[mask]
    start, end = lines[:, :-1].reshape(-1, 2), lines[:, 1:].reshape(-1, 2)
    keep = np.isfinite(start).all(-1) & np.isfinite(end).all(-1)
    # a run of segments contributes its end point once (the starts cover the rest)
    per_line = keep.reshape(len(lines), -1)
    run_end = (per_line & ~np.c_[per_line[:, 1:], np.zeros((len(lines), 1), bool)]).reshape(-1)
    tail = end[run_end]
    start, vector = start[keep], (end - start)[keep]
    if len(start) == 0:
        return np.zeros((0, 2))
    counts = np.maximum(np.ceil(np.linalg.norm(vector, axis=-1) / SPACING_M).astype(int), 1)
    segment = np.repeat(np.arange(len(counts)), counts)
    offset = np.arange(len(segment)) - np.repeat(np.cumsum(counts) - counts, counts)
    points = start[segment] + vector[segment] * (offset / counts[segment])[:, None]
    return np.concatenate([points, tail])


def first_boundary_crossing(ego: DenseTrajectories, points: np.ndarray, length: float, width: float) -> np.ndarray:
    """(N,) time [s] of the first step whose ego box holds a boundary point (inf if none)."""
    n, s1 = ego.xy.shape[:2]
    first = np.full(n, np.inf)
    if len(points) == 0 or n == 0:
        return first
    tree = cKDTree(points)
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
