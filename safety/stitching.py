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
from cogad.safety.geometry import straight_on
from cogad.safety.handoff import PlanStatus, Trajectory
from cogad.safety.road import first_boundary_crossing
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
             timings: dict, verdicts: tuple = ()) -> Trajectory:
    """The stitched plan at the hand-off rate, continued straight at its last speed (and no
    acceleration) up to horizon_s when it ends earlier, as the refined plans are."""
    t = np.arange(int(round(max(horizon_s, previous.duration) / dt)) + 1) * dt
    inside = np.minimum(t, previous.duration)
    values = {f: np.interp(inside, previous.t, getattr(previous, f)) for f in ("speed", "accel", "jerk", "curvature", "steering")}
    yaw = np.interp(inside, previous.t, np.unwrap(previous.yaw))
    x, y = np.interp(inside, previous.t, previous.x), np.interp(inside, previous.t, previous.y)
    past = t > inside
    if past.any():
        end = np.array([x[-1], y[-1]])
        beyond = straight_on(end, np.array([np.cos(yaw[-1]), np.sin(yaw[-1])]), (t - inside)[past] * values["speed"][-1])
        x[past], y[past] = beyond[:, 0], beyond[:, 1]
    for name in ("accel", "jerk", "curvature", "steering"):
        values[name][past] = 0.0
    return Trajectory(t, x, y, yaw, status=status, reasons=reasons, selected=-1, verdicts=verdicts, timings_s=timings,
                      age_s=previous.age_s, **values)


def previous_problem(previous: Trajectory, ego: EgoState, config: SafetyConfig, vehicle: VehicleParams,
                     collides: Callable[[DenseTrajectories], bool], road_points: np.ndarray,
                     screening_times: np.ndarray) -> str | None:
    """None when the stitched previous plan is still safe to follow, else why not. collides: the
    screening of one trajectory sampled at screening_times."""
    why = reuse_problem(previous, ego.speed, config.horizon_s, config.max_plan_reuse_s, config.reuse_tolerance_m,
                        config.reuse_speed_tolerance)
    if why is not None:
        return why
    dense = previous.dense(screening_times)
    if collides(dense):
        return "collides"
    if np.isfinite(first_boundary_crossing(dense, road_points, vehicle.length, vehicle.width)[0]):
        return "leaves_road"
    return None
