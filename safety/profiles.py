"""Step 5d and 7: jerk-limited speed profiles along a path with ruckig (community edition).

The community edition has no intermediate waypoints, so the path is planned as one degree of
freedom, the arc length s(t), through ruckig's velocity interface: from the current speed and
acceleration to a target speed, within acceleration, braking and jerk limits. Stopping is the same
call with a target of zero.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from ruckig import ControlInterface, InputParameter, Result, Ruckig, Trajectory

from cogad.safety.solvers import SolverResult, SolverStatus, SpeedProfile


@dataclass(frozen=True)
class ProfileLimits:
    max_speed: float
    max_accel: float
    max_brake: float
    max_jerk: float


def speed_profile(speed0: float, accel0: float, target_speed: float, limits: ProfileLimits, dt: float,
                  duration: float) -> SolverResult:
    """Samples every dt over [0, duration] of s [m], v [m/s], a [m/s^2], jerk [m/s^3]; after reaching the
    target the speed is held. The current acceleration is clipped into the limits first (ruckig
    refuses a start outside them)."""
    started = time.perf_counter()
    try:
        a0 = float(np.clip(accel0, -limits.max_brake, limits.max_accel))
        v0 = float(np.clip(speed0, 0.0, limits.max_speed))
        target = float(np.clip(target_speed, 0.0, limits.max_speed))
        otg = Ruckig(1)
        inp = InputParameter(1)
        inp.control_interface = ControlInterface.Velocity
        inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [v0], [a0]
        inp.target_velocity, inp.target_acceleration = [target], [0.0]
        inp.max_velocity = [limits.max_speed]
        inp.max_acceleration, inp.min_acceleration = [limits.max_accel], [-limits.max_brake]
        inp.max_jerk = [limits.max_jerk]
        trajectory = Trajectory(1)
        result = otg.calculate(inp, trajectory)
    except Exception as exc:
        return SolverResult("ruckig", SolverStatus.FAILED, reason=f"{type(exc).__name__}: {exc}",
                            time_s=time.perf_counter() - started)
    if result not in (Result.Working, Result.Finished):
        return SolverResult("ruckig", SolverStatus.FAILED, reason=f"ruckig returned {result}",
                            time_s=time.perf_counter() - started)
    t = np.arange(int(round(duration / dt)) + 1) * dt
    end = trajectory.duration
    s = np.empty_like(t)
    v = np.empty_like(t)
    a = np.empty_like(t)
    for k, tk in enumerate(t):
        pos, vel, acc = trajectory.at_time(min(tk, end))
        s[k], v[k], a[k] = pos[0], vel[0], acc[0]
        if tk > end:  # hold the reached speed
            s[k] += v[k] * (tk - end)
            a[k] = 0.0
    v = np.maximum(v, 0.0)  # the velocity interface can undershoot zero by rounding
    jerk = np.gradient(a, dt)
    return SolverResult("ruckig", SolverStatus.SOLVED, SpeedProfile(t, s, v, a, jerk, float(end)),
                        time_s=time.perf_counter() - started)


def stopping_distance_bound(speed0: float, accel0: float, brake: float, jerk: float) -> float:
    """Upper bound [m] on the distance to stop from speed0 with braking ramped at the jerk limit:
    the distance covered while the deceleration ramps from accel0 to -brake, plus v^2 / (2 brake)
    from the speed left then (a conservative physical bound for the fallback tests)."""
    ramp = (accel0 + brake) / jerk if jerk > 0 else 0.0
    v_after = max(speed0 + accel0 * ramp - 0.5 * jerk * ramp ** 2, 0.0)
    ramp_distance = speed0 * ramp + 0.5 * max(accel0, 0.0) * ramp ** 2
    return ramp_distance + v_after ** 2 / (2 * brake)
