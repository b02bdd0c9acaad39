"""Small safety-layer inputs built by hand for the tests."""
from __future__ import annotations

import numpy as np

from cogad.safety.densify import DenseTrajectories
from cogad.safety.geometry import boxes_may_touch
from cogad.safety.screening import AgentTracks, agent_tracks
from cogad.safety.types import PredictedAgents, VehicleParams


def straight_candidates(speeds, lateral=0.0, steps: int = 6, dt: float = 0.5) -> np.ndarray:
    t = np.arange(1, steps + 1) * dt
    return np.array([np.stack([v * t, np.full_like(t, lateral)], -1) for v in speeds]).reshape(len(speeds), steps, 2)


def car(x: float, y: float = 0.0, vx: float = 0.0, vy: float = 0.0, length: float = 4.5, width: float = 2.0,
        steps: int = 6, dt: float = 0.5) -> PredictedAgents:
    """One sure car at (x, y) [m], one forecast mode at constant velocity (vx, vy) [m/s], heading
    along it (along x when standing)."""
    t = np.arange(1, steps + 1) * dt
    yaw = float(np.arctan2(vy, vx)) if vx or vy else 0.0
    future = np.stack([x + vx * t, y + vy * t, np.full(steps, yaw)], -1)[None, None]
    return PredictedAgents(np.array([[x, y, yaw, length, width]]), np.ones(1), np.zeros(1, int), future, np.ones((1, 1)))


def left_turn(s: np.ndarray, straight_m: float = 8.0, radius: float = 12.0) -> np.ndarray:
    """Points at distances s along a lane that runs straight, then turns left by a quarter turn of
    `radius`, then runs straight again (a junction's left turn)."""
    quarter = 0.5 * np.pi * radius
    on_arc = np.clip(s - straight_m, 0.0, quarter) / radius
    after = np.maximum(s - straight_m - quarter, 0.0)
    x = np.minimum(s, straight_m) + radius * np.sin(on_arc)
    y = radius * (1 - np.cos(on_arc)) + after
    return np.stack([x, y], -1)


def dense_from_poses(xy: np.ndarray, yaw: np.ndarray, dt: float = 0.1) -> DenseTrajectories:
    """DenseTrajectories straight from poses (N, S+1, 2) and (N, S+1); other fields zero."""
    n, s1 = yaw.shape
    z = np.zeros((n, s1))
    return DenseTrajectories(np.arange(s1) * dt, xy, yaw, z, z, z, z)


def tracks_from_poses(xy: np.ndarray, yaw: np.ndarray, length: np.ndarray, width: np.ndarray) -> AgentTracks:
    m = len(length)
    return AgentTracks(xy, yaw, np.asarray(length, float), np.asarray(width, float), np.arange(m), np.zeros(m, int), np.ones(m))


def overlap_at_any_instant(plan, agents: PredictedAgents, step: float = 0.01,
                           vehicle: VehicleParams = VehicleParams()) -> float | None:
    """The first time [s] the hand-off's box (the vehicle's, without margins) overlaps an agent's
    most likely mode, looked at every `step` (linear between the hand-off's points; past the forecast
    at its last velocity), or None."""
    t = np.arange(0.0, plan.duration + 1e-9, step)
    tracks = agent_tracks(agents, t, 0.0, 1.0)
    xy = np.stack([np.interp(t, plan.t, plan.x), np.interp(t, plan.t, plan.y)], -1)
    yaw = np.interp(t, plan.t, np.unwrap(plan.yaw))
    hit = boxes_may_touch(xy[None], yaw[None], vehicle.length, vehicle.width, tracks.xy, tracks.yaw,
                          tracks.length[:, None], tracks.width[:, None]).any(0)
    return float(t[np.argmax(hit)]) if hit[1:].any() else None
