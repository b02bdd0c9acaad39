"""Tracking controller: the hand-off trajectory to the simulator's continuous action, so that every
planner reaches the simulator through the same hand-off a vehicle would use.

Pure pursuit for steering (look-ahead growing with speed); for the throttle, the acceleration that
brings the car to the trajectory's speed a short time ahead (the plan's own acceleration when the car
is on its profile, a correction when it is not). Both commands are rate-limited against the measured
state, as a vehicle's controller is: the acceleration by a jerk limit, the curvature by a yaw-
acceleration limit, both inside the nuPlan comfort bounds, and the acceleration stays inside
nuPlan's longitudinal bounds, so that a plan that changes from one tick
to the next does not become a jolt. A plan that brakes harder than comfort allows (an emergency stop)
lifts the jerk limit. The curvature becomes highway-env's steering through its bicycle model
(yaw rate = v sin(beta) / (L / 2), beta = atan(tan(delta) / 2)).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cogad.safety.comfort import LON_ACCEL_BOUNDS
from cogad.safety.geometry import arc_length
from cogad.safety.types import EgoState, VehicleParams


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
    vehicle_length: float = VehicleParams().length  # [m] the bicycle model's length
    min_lookahead_m: float = 4.0
    # 0.8 s cuts highway-env's 9 m right turns by 1.5 m at 9 m/s (its car is off the road 2 m from the
    # lane); 0.5 s cuts them by 1 m, but at 8 m/s its 4 m look-ahead takes a roundabout entry's first
    # bend so tightly that the yaw-acceleration limit cannot turn the car back for the ring (the
    # constant-velocity planner's roundabouts, 50 held-out episodes: DS 43 against 77)
    lookahead_s: float = 0.8
    speed_horizon_s: float = 0.2  # reach the plan's speed this far ahead
    control_dt: float = 0.1
    # the rate and range limits sit just inside nuPlan's comfort bounds (cogad.safety.comfort): a
    # command at a bound measures just over it
    max_jerk: float = 4.0  # [m/s^3] inside MAX_LON_JERK
    max_yaw_accel: float = 1.8  # [rad/s^2] inside MAX_YAW_ACCEL
    max_accel: float = 2.35  # [m/s^2] inside LON_ACCEL_BOUNDS[1]
    comfortable_brake: float = 4.0  # [m/s^2] inside -LON_ACCEL_BOUNDS[0]
    # a plan braking harder than nuPlan's bound is an emergency: no jerk or braking limit
    emergency_brake: float = -LON_ACCEL_BOUNDS[0]  # [m/s^2]

    def control(self, path: TrackedPath, ego: EgoState) -> tuple[float, float]:
        """(acceleration [m/s^2], steering [rad], left positive) for the next control period, from the
        measured state (speed, acceleration, curvature of the last period)."""
        speed = ego.speed
        lookahead = max(self.min_lookahead_m, self.lookahead_s * speed)
        xy = np.stack([path.x, path.y], -1)
        arc = arc_length(xy)
        if arc[-1] < 0.5:  # a stop: no path to follow, hold the wheel straight
            curvature = 0.0
        else:
            s = min(lookahead, arc[-1])
            target = np.array([np.interp(s, arc, path.x), np.interp(s, arc, path.y)])
            distance = max(np.hypot(*target), 1e-3)
            curvature = 2.0 * target[1] / distance ** 2
        # yaw rate = v * curvature may change by at most max_yaw_accel per second
        step = self.max_yaw_accel * self.control_dt / max(speed, 1.0)
        curvature = float(np.clip(curvature, ego.curvature - step, ego.curvature + step))
        half = self.vehicle_length / 2
        beta = np.arcsin(np.clip(curvature * half, -1.0, 1.0))
        steering = float(np.arctan(2.0 * np.tan(beta)))

        accel = (float(np.interp(self.speed_horizon_s, path.t, path.speed)) - speed) / self.speed_horizon_s
        soon = path.t <= 0.5 + 1e-9
        emergency = bool(soon.any() and path.accel[soon].min() < -self.emergency_brake - 1e-6)
        if not emergency:
            jump = self.max_jerk * self.control_dt
            accel = float(np.clip(accel, ego.accel - jump, ego.accel + jump))
            accel = float(np.clip(accel, -self.comfortable_brake, self.max_accel))
        return min(accel, self.max_accel), steering
