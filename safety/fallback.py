"""Step 7: the fallback, a minimal-risk stop.

A ruckig stop profile under the comfortable limits, or the emergency ones where the comfortable stop
would collide (a hard stop has its own risks: the traffic behind); in the lane when its centre line
is given and the ego is on it, else along the current path (its curvature held).

The stop starts from the measured state: the profile from the measured acceleration (the limits
widen to contain it, so ruckig need not clip it), the steering from the measured angle, moving
toward the path's at most at the steering-rate limit; the path is integrated from those steering
angles, so it is the one the car can drive. It never moves backwards: once the speed reaches zero
the car stands, and a car that stands already stays where it is.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np
from numba import njit

from cogad.safety.config import SafetyConfig
from cogad.safety.geometry import gradient_rows
from cogad.safety.handoff import CandidateVerdict, PlanStatus, Trajectory
from cogad.safety.profiles import ProfileLimits, speed_profile
from cogad.safety.stop_path import arc_path, lane_path
from cogad.safety.types import EgoState, VehicleParams

STOPPED_MPS = 0.05  # at or below this the car stands: braking holds it, nothing moves
STOP_COLLIDES = "emergency_stop_collides"  # the reason of an emergency stop that still collides


def stop_collides(stop: Trajectory) -> bool:
    """Whether a stop from safe_stop was found to collide even under the emergency limits."""
    return any(reason.startswith(STOP_COLLIDES) for reason in stop.reasons)


@dataclass(frozen=True)
class StopCheck:
    """What a collision check found on a stop: collides, and the first hit's time [s] and agent (the
    caller's index), or -1."""

    collides: bool
    time_s: float = float("inf")
    agent: int = -1


def _monotone_profile(t: np.ndarray, v: np.ndarray, a: np.ndarray, dt: float) -> tuple[np.ndarray, ...]:
    """s, v, a, jerk with the car standing from the first time its speed reaches zero."""
    v = np.maximum(v, 0.0)
    stopped = np.flatnonzero(v <= 1e-6)
    if len(stopped):
        v[stopped[0]:] = 0.0
        a = a.copy()
        a[stopped[0]:] = 0.0
    s = np.r_[0.0, np.cumsum(0.5 * (v[1:] + v[:-1]) * dt)]
    return s, v, a, gradient_rows(a[None], dt)[0] if len(a) > 1 else np.zeros_like(a)


class Fallback:
    def __init__(self, vehicle: VehicleParams, config: SafetyConfig):
        self.vehicle, self.config = vehicle, config

    def stop(self, ego: EgoState, reasons: tuple[str, ...], verdicts: tuple[CandidateVerdict, ...] = (),
             timings: dict | None = None, urgent: bool = False, lane: np.ndarray | None = None,
             dt: float | None = None) -> Trajectory:
        """Brake to a stop with ruckig, under the comfortable limits, or the emergency ones when urgent:
        in the lane when its centre line is given and the ego is on it, else along the current path.
        dt: its step [s], the hand-off's unless given (a stop that is only screened, as the fail-safe
        check's, is planned at the screening step: half the points)."""
        veh, cfg = self.vehicle, self.config
        dt = cfg.handoff_dt if dt is None else dt
        timings = dict(timings or {})
        mark = time.perf_counter()
        brake = veh.emergency_brake if urgent else veh.max_brake
        jerk = veh.emergency_jerk if urgent else veh.max_jerk
        standing = ego.speed <= STOPPED_MPS
        accel0 = 0.0 if standing else float(ego.accel)
        # the measured acceleration is where the profile starts: widen the limits to contain it
        limits = ProfileLimits(veh.max_speed, max(veh.max_accel, accel0), max(brake, -accel0), jerk)
        # long enough to reach the stop, and never shorter than the hand-off horizon
        duration = max(cfg.handoff_horizon_s, ego.speed / brake + limits.max_brake / jerk + max(accel0, 0.0) / jerk + 1.0)
        t = np.arange(int(round(duration / dt)) + 1) * dt
        if standing:
            v, a = np.zeros_like(t), np.zeros_like(t)
            reasons = reasons + (("ego_standing",) if ego.speed > 0 or ego.accel else ())
        else:
            profile = speed_profile(ego.speed, accel0, 0.0, limits, dt, duration)
            if profile.ok:
                v, a = profile.solution.v.copy(), profile.solution.a.copy()
            else:  # ruckig refused: a constant deceleration stop, still finite and within braking
                v = np.maximum(ego.speed - brake * t, 0.0)
                a = np.where(v > 0, -brake, 0.0)
                reasons = reasons + (f"fallback_profile_{profile.reason}",)
        s, v, a, j = _monotone_profile(t, v, a, dt)
        reference, why = self._reference(ego, s, lane)
        if why:
            reasons = reasons + (f"fallback_{why}",)
        x, y, yaw, steer = self._follow(ego, s, reference, dt)
        curvature = np.tan(steer) / veh.wheelbase
        timings["fallback"] = time.perf_counter() - mark
        return Trajectory(t, x, y, yaw, v, a, j, curvature, steer, PlanStatus.FALLBACK,
                          tuple(reasons), -1, tuple(verdicts), timings, emergency=urgent)

    def _reference(self, ego: EgoState, s: np.ndarray, lane: np.ndarray | None) -> tuple[tuple[np.ndarray, ...], str]:
        """The path the stop follows (x, y, yaw, curvature at arc lengths s): onto the lane centre, or
        along the current curvature; and the reason when the lane could not be used."""
        veh = self.vehicle
        why = ""
        if lane is not None:
            geometry, why = lane_path(s, lane, ego.speed)
            if geometry is not None:
                x, y, yaw, kappa = geometry
                return (x, y, yaw, np.clip(kappa, -veh.max_curvature, veh.max_curvature)), ""
        kappa = float(np.clip(ego.curvature, -veh.max_curvature, veh.max_curvature))
        return arc_path(s, kappa), why

    def _follow(self, ego: EgoState, s: np.ndarray, reference: tuple[np.ndarray, ...],
                dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """x, y, yaw and steering of the car driving the reference from the measured steering: the
        curvature asked is the reference's plus a critically damped correction of the lateral and
        heading errors over a preview distance, the steering moves toward it within the rate limit,
        and the pose is integrated step by step over the arc lengths s."""
        veh = self.vehicle
        ref_x, ref_y, ref_yaw, ref_kappa = reference
        preview = max(5.0, 0.7 * ego.speed)  # [m] the errors fade over about this distance
        k_lateral, k_heading = 1.0 / preview ** 2, 2.0 / preview
        rate = veh.max_steer_rate * dt
        steer0 = min(max(float(ego.steering_angle(veh.wheelbase)), -float(veh.max_steer)), float(veh.max_steer))
        return _follow_reference(*(np.ascontiguousarray(v, np.float64) for v in (s, ref_x, ref_y, ref_yaw, ref_kappa)),
                                 steer0, float(veh.wheelbase), float(veh.max_steer), float(rate), float(k_lateral),
                                 float(k_heading))

    def safe_stop(self, ego: EgoState, reasons: tuple[str, ...], verdicts: tuple[CandidateVerdict, ...],
                  timings: dict, lane: np.ndarray | None, check: Callable[[Trajectory], StopCheck] | None) -> Trajectory:
        """The comfortable stop, or the emergency one where the comfortable stop collides; an
        emergency stop that still collides says so (`emergency_stop_collides`, with the time and the
        agent). check None: the world cannot be checked, so the stop is the emergency one."""
        if check is None:
            return self.stop(ego, reasons + ("emergency_stop:world_unchecked",), verdicts, timings, urgent=True,
                             lane=lane)
        stop = self.stop(ego, reasons, verdicts, timings, lane=lane)
        if not check(stop).collides:
            return stop
        stop = self.stop(ego, reasons + ("comfortable_stop_collides",), verdicts, timings, urgent=True, lane=lane)
        hit = check(stop)
        if hit.collides:
            stop = replace(stop, reasons=stop.reasons + (f"{STOP_COLLIDES}:t={hit.time_s:.2f}s:agent={hit.agent}",))
        return stop


@njit(cache=True)
def _follow_reference(s, ref_x, ref_y, ref_yaw, ref_kappa, steer0, wheelbase, max_steer, rate, k_lateral, k_heading):
    """Fallback._follow's step-by-step integration, compiled (in Python floats it cost 0.9 ms a
    tick, numpy's per-call cost on scalars ten times more): the same operations in the same order."""
    n = s.shape[0]
    x, y, yaw, steer = np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n)
    steer[0] = steer0
    for k in range(1, n):
        ds = s[k] - s[k - 1]
        kappa = math.tan(steer[k - 1]) / wheelbase
        heading = yaw[k - 1] + 0.5 * kappa * ds
        x[k] = x[k - 1] + math.cos(heading) * ds
        y[k] = y[k - 1] + math.sin(heading) * ds
        yaw[k] = yaw[k - 1] + kappa * ds
        lateral = -math.sin(ref_yaw[k]) * (ref_x[k] - x[k]) + math.cos(ref_yaw[k]) * (ref_y[k] - y[k])
        heading_error = (ref_yaw[k] - yaw[k] + math.pi) % (2.0 * math.pi) - math.pi  # wrap_angle's, on floats
        wanted = ref_kappa[k] + k_lateral * lateral + k_heading * heading_error
        wanted = min(max(math.atan(wheelbase * wanted), -max_steer), max_steer)
        steer[k] = min(max(wanted, steer[k - 1] - rate), steer[k - 1] + rate)
    return x, y, yaw, steer
