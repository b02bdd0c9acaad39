"""Tracking controller: the hand-off trajectory to the simulator's continuous action, so that every
planner reaches the simulator through the same hand-off a vehicle would use.

Pure pursuit for steering (look-ahead growing with speed), its arc leaving the car's centre along
the direction the centre moves (highway-env's bicycle slips off its heading); for the throttle, the acceleration that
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
from cogad.sim.scenes import highway_env_steering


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
    # highway-env's car tracking a path handed over each tick from its nearest point (the slip-aware
    # arc, _arc_through): farthest from it at 8 m/s, 0.43 m on a 9 m right turn and 0.33 m on a
    # roundabout-like S-bend at 0.5 s, against 0.80 and 0.76 m at 0.8 s (the arc reaches a farther
    # point with the heading further off, and overshoots the next bend). Drawn tangent to the
    # heading instead, 0.5 s took a roundabout entry's first bend so tightly that the yaw-
    # acceleration limit could not turn the car back for the ring (constant velocity's roundabouts,
    # 50 held-out episodes: DS 43 against 77 at 0.8 s)
    lookahead_s: float = 0.5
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
        half = self.vehicle_length / 2
        if arc[-1] < 0.5:  # a stop: no path to follow, hold the wheel straight
            curvature = 0.0
        else:
            s = min(lookahead, arc[-1])
            curvature = _arc_through(float(np.interp(s, arc, path.x)), float(np.interp(s, arc, path.y)), half)
        # yaw rate = v * curvature may change by at most max_yaw_accel per second
        step = self.max_yaw_accel * self.control_dt / max(speed, 1.0)
        curvature = float(np.clip(curvature, ego.curvature - step, ego.curvature + step))
        steering = highway_env_steering(curvature, self.vehicle_length)

        accel = (float(np.interp(self.speed_horizon_s, path.t, path.speed)) - speed) / self.speed_horizon_s
        soon = path.t <= 0.5 + 1e-9
        emergency = bool(soon.any() and path.accel[soon].min() < -self.emergency_brake - 1e-6)
        if not emergency:
            jump = self.max_jerk * self.control_dt
            accel = float(np.clip(accel, ego.accel - jump, ego.accel + jump))
            accel = float(np.clip(accel, -self.comfortable_brake, self.max_accel))
        return min(accel, self.max_accel), steering


def _arc_through(x: float, y: float, half_length: float) -> float:
    """The curvature [1/m] of the arc that takes the car's centre to (x, y) [m], ego frame.

    highway-env's centre does not move along the heading: it moves at the slip angle beta off it,
    with sin(beta) = curvature * half_length, so the arc leaves the centre along beta. A pure pursuit
    arc drawn tangent to the heading (curvature 2 y / d^2) turned the car inside every bend: 1.35 m
    on a 9 m right turn at 8 m/s, a path handed over each tick with no planner between (0.43 m along
    the slip at the 0.5 s look-ahead). Newton's method on
    sin(beta) / half_length = 2 (y cos(beta) - x sin(beta)) / d^2, from beta = 0, the heading-tangent
    arc."""
    d2 = max(x * x + y * y, 1e-6)
    beta = 0.0
    for _ in range(4):
        residual = np.sin(beta) / half_length - 2.0 * (y * np.cos(beta) - x * np.sin(beta)) / d2
        slope = np.cos(beta) / half_length + 2.0 * (y * np.sin(beta) + x * np.cos(beta)) / d2
        beta -= residual / slope
    return float(np.sin(beta) / half_length)
