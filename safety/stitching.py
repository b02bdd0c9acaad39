"""Step 6b: plan consistency across ticks. When no new candidate survives refinement and
verification, the last verified plan, stitched into this tick (Trajectory.moved), is screened again
against this tick's agents and road and followed if it still passes. This is what keeps one bad tick
from turning into a stop and a restart (Apollo stitches every cycle for the same reason); a plan is
reused for at most max_plan_reuse_s, and only while the ego is still on it.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from cogad.safety.config import SafetyConfig
from cogad.safety.densify import DenseTrajectories
from cogad.safety.geometry import integrate_curvature
from cogad.safety.handoff import PlanStatus, Trajectory
from cogad.safety.road import RoadCheck
from cogad.safety.types import EgoState, VehicleParams


def reuse_problem(previous: Trajectory, speed: float, horizon_s: float, max_age_s: float, tolerance_m: float,
                  speed_tolerance: float) -> str | None:
    """Why the stitched previous plan may not be reused (None when it may)."""
    if previous.status == PlanStatus.FALLBACK:
        return "previous_was_fallback"
    if not previous.is_finite():
        return "previous_not_finite"
    if previous.age_s > max_age_s + 1e-9:
        return "previous_too_old"
    if len(previous.t) < 2 or previous.duration < horizon_s - 1e-9:
        return "previous_too_short"
    if np.hypot(previous.x[0], previous.y[0]) > tolerance_m or abs(previous.speed[0] - speed) > speed_tolerance:
        return "ego_left_previous_plan"
    return None


def extended(previous: Trajectory, horizon_s: float, dt: float, status: PlanStatus, reasons: tuple[str, ...],
             timings: dict, vehicle: VehicleParams, verdicts: tuple = ()) -> Trajectory:
    """The stitched plan at the hand-off rate, continued past its end up to horizon_s when it ends
    earlier: the acceleration eases to zero at the jerk limit and the steering straightens at the
    steering-rate limit, and the path is integrated from them (so no field jumps where the plan
    ended, and the jerk reads what the acceleration does)."""
    t = np.arange(int(round(max(horizon_s, previous.duration) / dt)) + 1) * dt
    inside = t <= previous.duration + 1e-9
    values = {f: np.interp(t[inside], previous.t, getattr(previous, f))
              for f in ("x", "y", "speed", "accel", "jerk", "curvature", "steering")}
    values["yaw"] = np.interp(t[inside], previous.t, np.unwrap(previous.yaw))
    extra = int((~inside).sum())
    if extra:
        accel, steer, speed = [values["accel"][-1]], [values["steering"][-1]], [values["speed"][-1]]
        for _ in range(extra):
            accel.append(float(np.clip(0.0, accel[-1] - vehicle.max_jerk * dt, accel[-1] + vehicle.max_jerk * dt)))
            steer.append(float(np.clip(0.0, steer[-1] - vehicle.max_steer_rate * dt, steer[-1] + vehicle.max_steer_rate * dt)))
            speed.append(max(speed[-1] + 0.5 * (accel[-1] + accel[-2]) * dt, 0.0))
        accel, steer, speed = np.array(accel), np.array(steer), np.array(speed)
        accel[speed <= 0.0] = 0.0
        curvature = np.tan(steer) / vehicle.wheelbase
        s = np.r_[0.0, np.cumsum(0.5 * (speed[1:] + speed[:-1]) * dt)]
        x, y, yaw = integrate_curvature(s, curvature, (values["x"][-1], values["y"][-1], values["yaw"][-1]))
        for name, tail in (("x", x), ("y", y), ("yaw", yaw), ("speed", speed), ("accel", accel),
                           ("curvature", curvature), ("steering", steer)):
            values[name] = np.r_[values[name], tail[1:]]
        values["jerk"] = np.r_[values["jerk"], np.diff(accel) / dt]
    return Trajectory(t, status=status, reasons=reasons, selected=-1, verdicts=verdicts, timings_s=timings,
                      age_s=previous.age_s, **values)


def previous_problem(previous: Trajectory, ego: EgoState, config: SafetyConfig, vehicle: VehicleParams,
                     collides: Callable[[DenseTrajectories], bool], road: RoadCheck,
                     screening_times: np.ndarray) -> str | None:
    """None when the stitched previous plan, as it would be handed off again (extended to the
    hand-off horizon), is still safe to follow, else why not. collides: the screening of one
    trajectory sampled at screening_times (the whole hand-off)."""
    why = reuse_problem(previous, ego.speed, config.horizon_s, config.max_plan_reuse_s, config.reuse_tolerance_m,
                        config.reuse_speed_tolerance)
    if why is not None:
        return why
    handed = extended(previous, config.handoff_horizon_s, config.handoff_dt, PlanStatus.PREVIOUS_PLAN, (), {}, vehicle)
    dense = handed.dense(screening_times)
    if collides(dense):
        return "collides"
    planned = dense.take_samples(int(np.searchsorted(dense.t, config.horizon_s + 1e-9)))  # the road as in verification
    if np.isfinite(road.first_exit(planned)[0]):
        return "leaves_road"
    return None
