"""Frame conventions and rigid transforms.

The project frame is right-handed: x forward, y left, yaw counter-clockwise in radians. highway-env's
world has y growing toward the right-hand lanes, so its coordinates are mirrored once, here, at the
edge (y -> -y, yaw -> -yaw). Everything downstream sees only the right-handed "world" and the ego
frame at a keyframe.
"""
from __future__ import annotations

import numpy as np

from cogad.safety.geometry import wrap_angle


def from_highway_env(xy: np.ndarray, yaw: np.ndarray | float | None = None):
    """highway-env world (y to the right) -> right-handed world (y to the left).

    xy: (..., 2) [m]; yaw: (...) [rad]. Returns (xy, yaw) or xy alone when yaw is None.
    """
    out = np.array(xy, dtype=np.float64, copy=True)
    out[..., 1] *= -1.0
    if yaw is None:
        return out
    return out, wrap_angle(-np.asarray(yaw, dtype=np.float64))


def world_to_ego(xy: np.ndarray, ego_xy: np.ndarray, ego_yaw: float) -> np.ndarray:
    """Points (..., 2) in the right-handed world -> ego frame of a pose (ego_xy (2,), ego_yaw)."""
    c, s = np.cos(ego_yaw), np.sin(ego_yaw)
    d = np.asarray(xy, dtype=np.float64) - np.asarray(ego_xy, dtype=np.float64)
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def ego_to_world(xy: np.ndarray, ego_xy: np.ndarray, ego_yaw: float) -> np.ndarray:
    """Inverse of world_to_ego."""
    c, s = np.cos(ego_yaw), np.sin(ego_yaw)
    p = np.asarray(xy, dtype=np.float64)
    return np.stack([c * p[..., 0] - s * p[..., 1] + ego_xy[0], s * p[..., 0] + c * p[..., 1] + ego_xy[1]], axis=-1)
