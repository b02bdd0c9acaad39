"""Road-boundary check (part of step 3): does the ego box cross a boundary line at any step?

Boundary polylines are resampled every SPACING_M, and a step is off the road when one of those
points falls inside the ego box (a line crossing a box at least 1 m wide must leave a point inside
it at this spacing). A k-d tree keeps the test to the points near each box.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from safety.densify import DenseTrajectories
from safety.types import RoadBoundaries

SPACING_M = 0.25
NEIGHBOURS = 16


def boundary_points(boundaries: RoadBoundaries | None) -> np.ndarray:
    """(P, 2) points every SPACING_M along the finite parts of the boundary polylines."""
    if boundaries is None:
        return np.zeros((0, 2))
    out = []
    for line in boundaries.valid_points():
        line = line[np.isfinite(line).all(-1)]
        if len(line) < 2:
            continue
        seg = np.diff(line, axis=0)
        length = np.linalg.norm(seg, axis=-1)
        for start, vec, ln in zip(line[:-1], seg, length):
            count = max(int(np.ceil(ln / SPACING_M)), 1)
            out.append(start + vec * (np.arange(count) / count)[:, None])
        out.append(line[-1:])
    return np.concatenate(out) if out else np.zeros((0, 2))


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
