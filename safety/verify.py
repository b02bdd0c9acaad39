"""Step 6: verification of a refined plan over the whole hand-off (5 s, not only the 3 s the
candidates span): screened again against the agents continuously (and never less clear over the
candidate's horizon than the candidate it came from), checked against the road over the candidate's
horizon, and against every kinematic limit."""
from __future__ import annotations

import time

import numpy as np

from cogad.safety.config import SafetyConfig
from cogad.safety.context import TickContext
from cogad.safety.densify import DenseTrajectories
from cogad.safety.refine import CLEARANCE_TOLERANCE_M, RefinedPlan
from cogad.safety.road import RoadCheck
from cogad.safety.screening import AgentTracks, screen
from cogad.safety.types import VehicleParams

LIMIT_TOLERANCE = 1.02  # 2 % over a limit is discretisation, not a violation
# a collision only past the candidate's horizon, where the hand-off is the layer's own continuation
# (refinement may then try the continuation that brakes to a stop)
COLLIDES_PAST_HORIZON = "refined_collides_past_horizon"
# collision-free over the whole hand-off, on the road and within every limit, but nearer an agent over
# the candidate's horizon than the candidate it came from
LESS_CLEAR = "refined_less_clear_than_candidate"


class Verifier:
    def __init__(self, vehicle: VehicleParams, config: SafetyConfig, screen_box: tuple[float, float]):
        self.vehicle, self.config, self.screen_box = vehicle, config, screen_box

    def problem(self, plan: RefinedPlan, tracks: AgentTracks, road: RoadCheck, candidate_clearance: float,
                ctx: TickContext, measured_accel: float = 0.0) -> str | None:
        """None when the refined plan is safe and within every limit, else the first reason it is not.
        tracks: the agents at the plan's times (the whole hand-off); measured_accel: the acceleration
        the car has now [m/s^2], which the plan starts from."""
        mark = time.perf_counter()
        cfg, veh = self.config, self.vehicle
        try:
            if not (np.isfinite(plan.states).all() and np.isfinite(plan.controls).all()):
                return "refined_not_finite"
            n = min(len(plan.t), tracks.xy.shape[1]) if tracks.count else len(plan.t)
            dense = DenseTrajectories(plan.t[:n], plan.states[None, :n, :2], plan.states[None, :n, 2],
                                      plan.states[None, :n, 3], plan.controls[None, :n, 0], np.zeros((1, n)),
                                      np.zeros((1, n)))
            again = screen(dense, tracks.first(n), *self.screen_box, cfg.near_distance_m)
            if again.collides[0]:
                return "refined_collides" if again.first_collision_s[0] <= cfg.horizon_s + 1e-9 else COLLIDES_PAST_HORIZON
            # never less safe than the candidate over its horizon: keep its clearance up to the
            # comfortable distance. The clearance over the whole hand-off is a lower bound of the one
            # over the candidate's horizon (a minimum over more samples), so only a plan that is too
            # near somewhere is screened again over the horizon alone
            k = min(cfg.steps + 1, n)
            needed = min(candidate_clearance, cfg.comfortable_clearance_m) - CLEARANCE_TOLERANCE_M
            less_clear = False
            if again.min_clearance_m[0] < needed:
                near = screen(dense.take_samples(k), tracks.first(k), *self.screen_box, cfg.near_distance_m)
                less_clear = bool(near.min_clearance_m[0] < needed)
            # the road over what was planned (the candidates' horizon); past it the hand-off runs on
            # straight along its last heading, an extrapolation the next tick replaces, which on a
            # curve leaves any road: it is screened against the agents, not against the road
            planned = dense.take_samples(k)
            if np.isfinite(road.first_exit(planned)[0]):
                return "refined_leaves_road"
            # last, so that a plan refused only for being less clear than its candidate is known to
            # pass everything else: the layer may still prefer it to a stop (LESS_CLEAR)
            return limit_violation(plan, veh, cfg.dt, measured_accel) or (LESS_CLEAR if less_clear else None)
        finally:
            ctx.stage("verify", mark)


STANDSTILL_MPS = 1e-3  # a planned speed this low is standing


def coming_to_rest(v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """(len(a) - 1,) bool: the changes of acceleration (a[k + 1] - a[k]) that the car's coming to rest
    makes, into and out of the control that brings the planned speed v to a standstill, where each
    eases the braking towards zero and not past it. A car braking harder than it can ease off at the
    jerk limit before it stops (from v0 under a0^2 / (2 jerk): 1.8 m/s at -4.2 m/s^2) cannot stop
    without that step, whatever it plans; held to the limit there, every refinement out of a
    fallback's braking failed (`limit:jerk`) until the car stood, and at a junction it stopped short
    of where its candidates drove on (measured in closed loop). The jerk anywhere else is held to
    the limit as ever."""
    da = np.diff(a)
    rest = np.flatnonzero((v[:-1] > STANDSTILL_MPS) & (v[1:] <= STANDSTILL_MPS))  # control k brings it to rest
    easing = (da * a[:-1] <= 0.0) & (np.abs(da) <= np.abs(a[:-1]) + 1e-9)
    at_rest = np.zeros(len(da), bool)
    at_rest[rest[rest >= 1] - 1] = True  # into the control that stops it
    at_rest[rest[rest < len(da)]] = True  # out of it, to standing
    return at_rest & easing


def limit_violation(plan: RefinedPlan, vehicle: VehicleParams, dt: float, measured_accel: float = 0.0) -> str | None:
    """'limit:<name>' of the first kinematic limit the plan breaks (beyond LIMIT_TOLERANCE), else None.
    measured_accel: the acceleration the plan starts from; only beyond the comfort bounds does it
    widen them, along the way back at the jerk limit."""
    veh, tol = vehicle, LIMIT_TOLERANCE
    v, a, steer = plan.states[:, 3], plan.controls[:, 0], plan.controls[:, 1]
    t = plan.t - plan.t[0]
    curvature = np.tan(steer) / veh.wheelbase
    checks = {
        "speed": (v.min() >= -1e-3) and (v.max() <= veh.max_speed * tol),
        # outside the comfort bounds only on the way back from a measured acceleration beyond them
        # (the refinement starts there: its first control is one step of the jerk limit from it)
        "accel": bool(np.all(a <= np.maximum(veh.max_accel, measured_accel - veh.max_jerk * (t + dt)) * tol)
                      and np.all(a >= np.minimum(-veh.max_brake, measured_accel + veh.max_jerk * (t + dt)) * tol)),
        "jerk": bool(np.all((np.abs(np.diff(a)) / dt <= veh.max_jerk * tol) | coming_to_rest(v, a))),
        "steering": np.abs(steer).max() <= veh.max_steer * tol,
        "steering_rate": np.abs(np.diff(steer)).max(initial=0.0) / dt <= veh.max_steer_rate * tol,
        "curvature": np.abs(curvature).max() <= veh.max_curvature * tol,
        "lateral_accel": np.abs(v ** 2 * curvature).max() <= veh.max_lateral_accel * tol,
    }
    bad = [name for name, ok in checks.items() if not ok]
    return f"limit:{bad[0]}" if bad else None
