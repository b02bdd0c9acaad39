"""Step 7: the fallback, a minimal-risk stop.

A ruckig stop profile under the comfortable limits, or the emergency ones where the comfortable stop
would collide (a hard stop has its own risks: the traffic behind); in the lane when its centre line
is given and the ego is on it, else along the current path (its curvature held).
"""
from __future__ import annotations

import time
from typing import Callable

import numpy as np

from cogad.safety.config import SafetyConfig
from cogad.safety.handoff import CandidateVerdict, PlanStatus, Trajectory
from cogad.safety.profiles import ProfileLimits, speed_profile
from cogad.safety.stop_path import arc_path, lane_path
from cogad.safety.types import EgoState, VehicleParams


class Fallback:
    def __init__(self, vehicle: VehicleParams, config: SafetyConfig):
        self.vehicle, self.config = vehicle, config

    def stop(self, ego: EgoState, reasons: tuple[str, ...], verdicts: tuple[CandidateVerdict, ...] = (),
             timings: dict | None = None, urgent: bool = False, lane: np.ndarray | None = None) -> Trajectory:
        """Brake to a stop with ruckig, under the comfortable limits, or the emergency ones when urgent:
        in the lane when its centre line is given and the ego is on it, else along the current path."""
        veh, cfg = self.vehicle, self.config
        timings = dict(timings or {})
        mark = time.perf_counter()
        brake = veh.emergency_brake if urgent else veh.max_brake
        jerk = veh.emergency_jerk if urgent else veh.max_jerk
        limits = ProfileLimits(veh.max_speed, veh.max_accel, brake, jerk)
        # long enough to reach the stop, and never shorter than the hand-off horizon
        duration = max(cfg.handoff_horizon_s, ego.speed / brake + brake / jerk + max(ego.accel, 0.0) / jerk + 1.0)
        profile = speed_profile(ego.speed, ego.accel, 0.0, limits, cfg.handoff_dt, duration)
        if profile.ok:
            p = profile.solution
            t, s, v, a, j = p.t, p.s, p.v, p.a, p.jerk
        else:  # ruckig refused: a constant deceleration stop, still finite and within braking
            t = np.arange(int(round(duration / cfg.handoff_dt)) + 1) * cfg.handoff_dt
            v = np.maximum(ego.speed - brake * t, 0.0)
            s = np.r_[0.0, np.cumsum(0.5 * (v[1:] + v[:-1]) * cfg.handoff_dt)]
            a = np.gradient(v, cfg.handoff_dt)
            j = np.gradient(a, cfg.handoff_dt)
            reasons = reasons + (f"fallback_profile_{profile.reason}",)
        kappa = float(np.clip(ego.curvature, -veh.max_curvature, veh.max_curvature))
        geometry, why = lane_path(s, lane, ego.speed) if lane is not None else (None, "")
        if geometry is None:
            geometry = arc_path(s, kappa)
            reasons = reasons + ((f"fallback_{why}",) if why else ())
        x, y, yaw, curvature = geometry
        curvature = np.clip(curvature, -veh.max_curvature, veh.max_curvature)
        steer = np.arctan(veh.wheelbase * curvature)
        timings["fallback"] = time.perf_counter() - mark
        return Trajectory(t, x, y, yaw, v, a, j, curvature, steer, PlanStatus.FALLBACK,
                          tuple(reasons), -1, tuple(verdicts), timings)

    def safe_stop(self, ego: EgoState, reasons: tuple[str, ...], verdicts: tuple[CandidateVerdict, ...],
                  timings: dict, lane: np.ndarray | None, collides: Callable[[Trajectory], bool]) -> Trajectory:
        """The comfortable stop, or the emergency one where the comfortable stop collides."""
        stop = self.stop(ego, reasons, verdicts, timings, lane=lane)
        if collides(stop):
            stop = self.stop(ego, reasons + ("comfortable_stop_collides",), verdicts, timings, urgent=True, lane=lane)
        return stop
