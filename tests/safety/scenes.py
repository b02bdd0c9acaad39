"""Small safety-layer inputs built by hand for the tests."""
from __future__ import annotations

import numpy as np

from cogad.safety.densify import DenseTrajectories
from cogad.safety.screening import AgentTracks


def straight_candidates(speeds, lateral=0.0, steps: int = 6, dt: float = 0.5) -> np.ndarray:
    t = np.arange(1, steps + 1) * dt
    return np.array([np.stack([v * t, np.full_like(t, lateral)], -1) for v in speeds]).reshape(len(speeds), steps, 2)


def dense_from_poses(xy: np.ndarray, yaw: np.ndarray, dt: float = 0.1) -> DenseTrajectories:
    """DenseTrajectories straight from poses (N, S+1, 2) and (N, S+1); other fields zero."""
    n, s1 = yaw.shape
    z = np.zeros((n, s1))
    return DenseTrajectories(np.arange(s1) * dt, xy, yaw, z, z, z, z)


def tracks_from_poses(xy: np.ndarray, yaw: np.ndarray, length: np.ndarray, width: np.ndarray) -> AgentTracks:
    m = len(length)
    return AgentTracks(xy, yaw, np.asarray(length, float), np.asarray(width, float), np.arange(m), np.zeros(m, int), np.ones(m))
