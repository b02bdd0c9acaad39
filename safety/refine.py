"""Step 5: refinement of one candidate into a trajectory the car can follow.

The QP smooths its positions inside a corridor no wider than its clearance to the agents. Over the
candidate's horizon the smoothed path is driven at the candidate's own speeds: the candidates come
retimed to what the car can drive (densify.within_speed_limits), and they were screened where they
are at each time, so the refined plan keeps those times. (Timing the path afresh, from the current
speed to the end speed as fast as the limits allow, put the plan metres ahead of or behind the
screened candidate, and verification then met collisions that screening had not.) Past the
horizon, ruckig times the continuation from the candidate's end speed and acceleration (the
community edition plans one degree of freedom, the arc length): it holds the end speed, or brakes
to a stop where holding it would run into an agent (stop_past_horizon), straight along the path's
last heading. The MPC tracks that reference with a kinematic bicycle over the whole hand-off
horizon, which gives the controls and a trajectory the car can follow.
"""
from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import numpy as np

from cogad.safety.config import SafetyConfig
from cogad.safety.context import TickContext
from cogad.safety.densify import DenseTrajectories, from_positions
from cogad.safety.geometry import along_polyline
from cogad.safety.mpc import FULL_SOLVE_S, BicycleMpc
from cogad.safety.road import RoadCheck
from cogad.safety.profiles import ProfileLimits, speed_profile
from cogad.safety.smoothing import SmoothingLimits, TrajectorySmoother
from cogad.safety.types import EgoState, VehicleParams

CLEARANCE_TOLERANCE_M = 0.05  # the corridor stays this much inside the clearance


@functools.lru_cache(maxsize=32)
def _continuation_profile(end_speed: float, end_accel: float, target: float, limits: ProfileLimits, dt: float,
                          duration: float):
    """speed_profile, kept for the same inputs: a candidate's continuation is timed for the look past
    its horizon and again for its refinement, from the same end speed and acceleration. A pure
    function of its inputs, so a kept answer is the answer (its arrays are read-only)."""
    result = speed_profile(end_speed, end_accel, target, limits, dt, duration)
    if result.solution is not None:
        for values in vars(result.solution).values():
            if isinstance(values, np.ndarray):
                values.setflags(write=False)
    return result


def continuation_paths(dense: DenseTrajectories, limits: ProfileLimits, dt: float, steps: int) -> DenseTrajectories:
    """Each candidate's own path continued past its end for `steps` samples of dt, straight along its
    last heading, the way Refiner.reference continues it: rows 0..N-1 hold the end speed, rows
    N..2N-1 brake to a stop (sample 0 is the candidate's end). Timed in closed form for all at once:
    the acceleration runs from the candidate's end acceleration at the jerk limit to zero (holding)
    or to the braking limit (stopping), as ruckig's profile starts; ruckig's own profile, one solve
    per candidate, costs a millisecond each. Speeds, accelerations and curvatures are not filled in
    (zero): the paths are for screening."""
    n = dense.count
    t = np.arange(steps + 1) * dt
    end_speed = np.maximum(dense.speed[:, -1], 0.0)
    end_accel = np.clip(dense.accel[:, -1], -limits.max_brake, limits.max_accel)
    ramp = limits.max_jerk * t  # (K+1,) how far the acceleration has moved at the jerk limit
    holding = np.sign(end_accel)[:, None] * np.maximum(np.abs(end_accel)[:, None] - ramp, 0.0)
    braking = np.maximum(end_accel[:, None] - ramp, -limits.max_brake)
    accel = np.concatenate([holding, braking])  # (2N, K+1)
    v0 = np.r_[end_speed, end_speed][:, None]
    speed = np.maximum(v0 + np.c_[np.zeros(2 * n), np.cumsum(0.5 * (accel[:, 1:] + accel[:, :-1]) * dt, axis=1)], 0.0)
    s = np.c_[np.zeros(2 * n), np.cumsum(0.5 * (speed[:, 1:] + speed[:, :-1]) * dt, axis=1)]
    step = dense.xy[:, -1] - dense.xy[:, -2]
    length = np.linalg.norm(step, axis=1, keepdims=True)
    direction = np.where(length > 1e-6, step / np.maximum(length, 1e-6), np.array([[1.0, 0.0]]))
    direction = np.r_[direction, direction]
    end = np.r_[dense.xy[:, -1], dense.xy[:, -1]]
    xy = end[:, None] + s[..., None] * direction[:, None]
    yaw = np.repeat(np.arctan2(direction[:, 1], direction[:, 0])[:, None], steps + 1, axis=1)
    yaw[:, 0] = np.r_[dense.yaw[:, -1], dense.yaw[:, -1]]
    zeros = np.zeros(yaw.shape)
    return DenseTrajectories(t, xy, yaw, zeros, zeros, zeros, zeros)


@dataclass(frozen=True)
class RefinedPlan:
    """A refined trajectory at config.dt over the hand-off horizon: t (S+1,) [s], states (S+1, 4)
    [x m, y m, yaw rad, v m/s], controls (S+1, 2) [a m/s^2, steering rad] (the last repeated)."""

    t: np.ndarray
    states: np.ndarray
    controls: np.ndarray


@dataclass(frozen=True)
class Refinement:
    """plan: the refined plan, or None with failure saying why refinement failed."""

    plan: RefinedPlan | None
    failure: str = ""

    @property
    def ok(self) -> bool:
        return self.plan is not None


class Refiner:
    """The solvers of step 5, set up once per vehicle (their set-up is reused, never their answers)."""

    def __init__(self, vehicle: VehicleParams, config: SafetyConfig):
        v = vehicle
        self.vehicle, self.config = vehicle, config
        self.smoother = TrajectorySmoother(config.steps, config.dt, SmoothingLimits(
            v.max_accel, v.max_brake, v.max_jerk, v.max_lateral_accel, v.max_curvature))
        self.handoff_steps = int(round(config.handoff_horizon_s / config.dt))
        self.mpc = BicycleMpc(self.handoff_steps, config.dt, vehicle) if config.use_mpc else None
        self.profile_limits = ProfileLimits(v.max_speed, v.max_accel, v.max_brake, v.max_jerk)

    def reset(self) -> None:
        """Set the solvers up afresh on the next solve."""
        self.smoother.reset()
        if self.mpc is not None:
            self.mpc.reset()

    def reference(self, path: np.ndarray, one: DenseTrajectories, stop_past_horizon: bool
                  ) -> tuple[np.ndarray, np.ndarray] | str:
        """(positions (H+1, 2), speeds (H+1,)) over the hand-off, or why there are none: the path
        (S+1, 2) driven at the candidate's own speeds over its horizon, then ruckig's continuation from
        its end speed and acceleration (held, or braking to a stop), straight along the path's last
        heading."""
        cfg = self.config
        steps = cfg.steps
        speed = np.maximum(one.speed[0, :steps + 1], 0.0)
        travelled = np.r_[0.0, np.cumsum(0.5 * (speed[1:] + speed[:-1]) * cfg.dt)]
        end_speed, end_accel = float(speed[-1]), float(one.accel[0, steps])
        profile = _continuation_profile(end_speed, end_accel, 0.0 if stop_past_horizon else end_speed,
                                        self.profile_limits, cfg.dt, cfg.handoff_horizon_s - cfg.horizon_s)
        if not profile.ok:
            return f"profile_{profile.reason}"
        tail = profile.solution
        return along_polyline(path, np.r_[travelled, travelled[-1] + tail.s[1:]]), np.r_[speed, tail.v[1:]]

    def refine(self, one: DenseTrajectories, ego: EgoState, clearance_m: float, ctx: TickContext,
               road: RoadCheck | None = None, step_clearance_m: np.ndarray | None = None,
               budget_s: float = float("inf"), stop_past_horizon: bool = False) -> Refinement:
        """One densified candidate (a batch of one) with its minimum clearance [m] to the agents.
        step_clearance_m (S,): its distance to the nearest agent at each step 1..S, when known: the
        corridor then narrows where agents are near, so that the smoothed path is as clear as the
        candidate where verification asks it to be (at least min(clearance, comfortable_clearance_m)),
        and stays free elsewhere. The corridor is also kept inside the road: no wider at a step than
        the room between the candidate and the nearest road boundary point (road.room), so that
        smoothing a path that stays on the road through a narrow junction does not cut it off.
        budget_s: the tick's wall-clock budget; where less than the MPC's full solve is left of it, the
        MPC solves quickly, and its thorough solve starts only where the budget has room for it
        (BicycleMpc.solve), so that one attempt does not run far past it.
        stop_past_horizon: past the candidate's horizon the hand-off brakes to a stop at the
        comfortable limits instead of holding the candidate's end speed."""
        cfg = self.config
        mark = time.perf_counter()
        corridor = np.full(cfg.steps, max(0.0, min(cfg.corridor_m, clearance_m - CLEARANCE_TOLERANCE_M)))
        if step_clearance_m is not None and len(step_clearance_m) == cfg.steps:
            needed = min(clearance_m, cfg.comfortable_clearance_m)
            corridor = np.clip(np.minimum(cfg.corridor_m, np.asarray(step_clearance_m) - needed), 0.0, None)
        steps = min(cfg.steps, one.xy.shape[1] - 1)
        if steps != cfg.steps:
            return Refinement(None, "candidate_shorter_than_horizon")
        if road is not None:
            room = road.room(one.xy[0, 1:steps + 1])
            corridor = np.clip(np.minimum(corridor, room - CLEARANCE_TOLERANCE_M), 0.0, None)
        # the smoother shapes the path within the comfort bounds: a measured acceleration outside
        # them (braking out of a fallback's stop) enters it at the nearest bound; the speed profile
        # and the MPC start from the measured one and return to the bounds at the jerk limit
        accel0 = float(np.clip(ego.accel, -self.vehicle.max_brake, self.vehicle.max_accel))
        problem = self.smoother.build(one.xy[0, 1:], corridor, ego.speed, accel0, ego.curvature, one.speed[0, 1:],
                                      one.yaw[0, 1:])
        smooth = self.smoother.solve(problem)
        mark = ctx.stage("refine_qp", mark)
        if not smooth.ok:
            return Refinement(None, f"smoothing_{smooth.status.value}")
        path = np.vstack([np.zeros((1, 2)), smooth.solution.xy])
        # the smoothed path is driven at the candidate's own speeds, so that the refined plan is where
        # the candidate was screened at each time (the candidates come retimed to what the car can
        # drive, densify.within_speed_limits); past the horizon ruckig continues from the candidate's
        # end speed and acceleration
        reference = self.reference(path, one, stop_past_horizon)
        mark = ctx.stage("refine_ruckig", mark)
        if isinstance(reference, str):
            return Refinement(None, reference)
        ref_xy, ref_v = reference
        t = np.arange(len(ref_xy)) * cfg.dt
        if self.mpc is None:
            dense = from_positions(t, ref_xy[None])
            steer = np.arctan(self.vehicle.wheelbase * dense.curvature[0])
            states = np.stack([ref_xy[:, 0], ref_xy[:, 1], dense.yaw[0], ref_v], -1)
            controls = np.stack([dense.accel[0], steer], -1)
            return Refinement(RefinedPlan(t, states, controls))
        left = budget_s - ctx.elapsed()
        result = self.mpc.solve(ego.speed, ego.accel, ego.steering_angle(self.vehicle.wheelbase), ref_xy[1:], ref_v[1:],
                                left < FULL_SOLVE_S, left)
        ctx.stage("refine_mpc", mark)
        if not result.ok:
            return Refinement(None, f"mpc_{result.status.value}")
        controls = result.solution.controls
        return Refinement(RefinedPlan(t, result.solution.states, np.vstack([controls, controls[-1:]])))
