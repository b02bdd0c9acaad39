"""Step 5d and 7: jerk-limited speed profiles along a path with ruckig (community edition).

The community edition has no intermediate waypoints, so the path is planned as one degree of
freedom, the arc length s(t), through ruckig's velocity interface: from the current speed and
acceleration to a target speed, within acceleration, braking and jerk limits. Stopping is the same
call with a target of zero.
"""
from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import numpy as np
from ruckig import ControlInterface, InputParameter, Result, Ruckig, Trajectory

from cogad.safety.geometry import gradient_rows
from cogad.safety.solvers import SolverResult, SolverStatus, SpeedProfile


@dataclass(frozen=True)
class ProfileLimits:
    max_speed: float
    max_accel: float
    max_brake: float
    max_jerk: float


def velocity_trajectory(speed0: float, accel0: float, target_speed: float, limits: ProfileLimits
                        ) -> tuple[Result, Trajectory]:
    """ruckig's one-degree-of-freedom trajectory through its velocity interface, from position 0 at
    speed0 and accel0 to target_speed at zero acceleration within the limits, as given (a start
    outside them is ruckig's to refuse or to brake in from): (its result, the trajectory)."""
    otg, inp, trajectory = Ruckig(1), InputParameter(1), Trajectory(1)
    inp.control_interface = ControlInterface.Velocity
    inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [speed0], [accel0]
    inp.target_velocity, inp.target_acceleration = [target_speed], [0.0]
    inp.max_velocity = [limits.max_speed]
    inp.max_acceleration, inp.min_acceleration = [limits.max_accel], [-limits.max_brake]
    inp.max_jerk = [limits.max_jerk]
    return otg.calculate(inp, trajectory), trajectory


def speed_profile(speed0: float, accel0: float, target_speed: float, limits: ProfileLimits, dt: float,
                  duration: float) -> SolverResult:
    """Samples every dt over [0, duration] of s [m], v [m/s], a [m/s^2], jerk [m/s^3]; after reaching the
    target the speed is held. The current acceleration is clipped into the limits first (ruckig
    refuses a start outside them)."""
    started = time.perf_counter()
    try:
        # clipped as Python floats (NaN stays NaN, and ruckig refuses it): numpy's per-call cost on
        # scalars is most of a profile's
        a0 = min(max(float(accel0), -limits.max_brake), limits.max_accel)
        v0 = min(max(float(speed0), 0.0), limits.max_speed)
        target = min(max(float(target_speed), 0.0), limits.max_speed)
        result, trajectory = velocity_trajectory(v0, a0, target, limits)
    except Exception as exc:
        return SolverResult("ruckig", SolverStatus.FAILED, reason=f"{type(exc).__name__}: {exc}",
                            time_s=time.perf_counter() - started)
    if result not in (Result.Working, Result.Finished):
        return SolverResult("ruckig", SolverStatus.FAILED, reason=f"ruckig returned {result}",
                            time_s=time.perf_counter() - started)
    t = np.arange(int(round(duration / dt)) + 1) * dt
    end = trajectory.duration
    sampled = _sampled_phases(trajectory, t)
    if sampled is None:  # a profile with a pre-trajectory: ruckig samples it, one call per time
        s, v, a = (np.empty_like(t) for _ in range(3))
        for k, tk in enumerate(t):
            (s[k],), (v[k],), (a[k],) = trajectory.at_time(min(tk, end))
    else:
        s, v, a = sampled
    beyond = t > end  # past the target the reached speed is held
    s[beyond] += v[beyond] * (t[beyond] - end)
    a[beyond] = 0.0
    v = np.maximum(v, 0.0)  # the velocity interface can undershoot zero by rounding
    jerk = gradient_rows(a[None], dt)[0] if len(a) > 1 else np.gradient(a, dt)
    return SolverResult("ruckig", SolverStatus.SOLVED, SpeedProfile(t, s, v, a, jerk, float(end)),
                        time_s=time.perf_counter() - started)


def _sampled_phases(trajectory: Trajectory, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(s, v, a) of a one-degree-of-freedom ruckig trajectory at the times t (held at its end past its
    duration), from its seven constant-jerk phases, all at once: what Trajectory.at_time gives one
    time per call, a Python call per sample that cost most of a profile (about 40 samples a profile,
    three profiles per refinement). None where the profile starts with a brake or acceleration
    pre-trajectory (a start outside the limits, which speed_profile clips away), which only at_time
    samples."""
    profile = trajectory.profiles[0][0]
    if profile.brake.duration > 0.0 or profile.accel.duration > 0.0:
        return None
    starts = np.array(list(itertools.accumulate(profile.t[:-1], initial=0.0)))
    tk = np.minimum(t, trajectory.duration)
    # the phase of each time (t >= 0): the last one that starts at or before it (a zero-length phase
    # is never chosen over the one that follows it)
    phase = np.searchsorted(starts, tk, side="right") - 1
    tau = tk - starts[phase]
    j = np.asarray(profile.j, float)[phase]
    a0, v0, p0 = (np.asarray(values, float)[phase] for values in (profile.a, profile.v, profile.p))
    return (p0 + tau * (v0 + tau * (0.5 * a0 + tau * j / 6.0)), v0 + tau * (a0 + 0.5 * tau * j), a0 + tau * j)


def stopping_distance_bound(speed0: float, accel0: float, brake: float, jerk: float) -> float:
    """Upper bound [m] on the distance to stop from speed0 with braking ramped at the jerk limit:
    the distance covered while the deceleration ramps from accel0 to -brake, plus v^2 / (2 brake)
    from the speed left then (a conservative physical bound for the fallback tests)."""
    ramp = (accel0 + brake) / jerk if jerk > 0 else 0.0
    v_after = max(speed0 + accel0 * ramp - 0.5 * jerk * ramp ** 2, 0.0)
    ramp_distance = speed0 * ramp + 0.5 * max(accel0, 0.0) * ramp ** 2
    return ramp_distance + v_after ** 2 / (2 * brake)
