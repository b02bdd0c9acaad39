"""Vectorised oriented-box overlap (separating axis test) for the open-loop collision metrics."""
from __future__ import annotations

import numpy as np


def box_corners(centre: np.ndarray, yaw: np.ndarray, length: np.ndarray, width: np.ndarray) -> np.ndarray:
    """Corners (..., 4, 2) of boxes with centres (..., 2) [m], yaw (...) [rad], sizes (...) [m]."""
    c, s = np.cos(yaw), np.sin(yaw)
    hl, hw = length / 2.0, width / 2.0
    local = np.stack([np.stack([hl, hw], -1), np.stack([-hl, hw], -1), np.stack([-hl, -hw], -1),
                      np.stack([hl, -hw], -1)], -2)  # (..., 4, 2)
    rot = np.stack([np.stack([c, -s], -1), np.stack([s, c], -1)], -2)  # (..., 2, 2)
    return centre[..., None, :] + np.einsum("...ij,...kj->...ki", rot, local)


def boxes_overlap(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Whether convex quadrilaterals a and b (..., 4, 2) overlap (touching counts as overlap)."""
    def axes(corners):
        edge = np.roll(corners, -1, axis=-2) - corners
        return np.stack([-edge[..., 1], edge[..., 0]], -1)  # (..., 4, 2) edge normals
    all_axes = np.concatenate([axes(a), axes(b)], -2)  # (..., 8, 2)
    pa = np.einsum("...kj,...aj->...ak", a, all_axes)  # (..., 8 axes, 4 corners)
    pb = np.einsum("...kj,...aj->...ak", b, all_axes)
    separated = (pa.max(-1) < pb.min(-1)) | (pb.max(-1) < pa.min(-1))
    return ~separated.any(-1)
