"""Tracking controller: the hand-off trajectory to the simulator's continuous action, so that every
planner reaches the simulator through the same hand-off a vehicle would use.

Pure pursuit for steering (look-ahead growing with speed), and the trajectory's own acceleration
plus a proportional speed correction for the throttle. The curvature becomes highway-env's steering
through its bicycle model (yaw rate = v sin(beta) / (L / 2), beta = atan(tan(delta) / 2)).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class TrackedPath:
    """What the controller follows, ego frame at planning time: t [s], x, y [m], speed [m/s], accel [m/s^2]."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    speed: np.ndarray
    accel: np.ndarray


@dataclass(frozen=True)
class PurePursuit:
    vehicle_length: float = 5.0
    min_lookahead_m: float = 4.0
    lookahead_s: float = 0.8
    speed_gain: float = 1.0
    control_dt: float = 0.1

    def control(self, path: TrackedPath, speed: float) -> tuple[float, float]:
        """(acceleration [m/s^2], steering [rad], left positive) for the next control period."""
        lookahead = max(self.min_lookahead_m, self.lookahead_s * speed)
        xy = np.stack([path.x, path.y], -1)
        arc = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=-1))]
        if arc[-1] < 0.5:  # a stop: no path to follow, hold the wheel straight
            curvature = 0.0
        else:
            s = min(lookahead, arc[-1])
            target = np.array([np.interp(s, arc, path.x), np.interp(s, arc, path.y)])
            distance = max(np.hypot(*target), 1e-3)
            curvature = 2.0 * target[1] / distance ** 2
        half = self.vehicle_length / 2
        beta = np.arcsin(np.clip(curvature * half, -1.0, 1.0))
        steering = float(np.arctan(2.0 * np.tan(beta)))
        t_ref = self.control_dt
        v_ref = float(np.interp(2 * t_ref, path.t, path.speed))
        a_ref = float(np.interp(t_ref, path.t, path.accel))
        return a_ref + self.speed_gain * (v_ref - speed), steering
