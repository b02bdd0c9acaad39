"""The safety layer as one numbered pipeline (PDM-Closed habit): each step lives in its own module and
can be tested alone; this module only runs them in order, keeps time, and never raises.

    1 validate  2 densify  3 screen (FCL, road)  4 score + select
    5 refine (OSQP / qpsolvers path smoothing, ruckig speed profile, casadi bicycle MPC)
    6 verify (FCL again, every kinematic limit)
    6b when nothing new passes: the last verified plan, stitched into this tick and verified again
    7 fall back (a stop in the lane, or along the current path)  8 hand off

Refinement of one candidate: the QP smooths its positions inside a corridor no wider than its
clearance to the agents; ruckig times the smoothed path from the current speed and acceleration to
the plan's final speed (the community edition plans one degree of freedom: the arc length); the MPC
tracks that reference with a kinematic bicycle over the whole hand-off horizon, which gives the
controls and a trajectory the car can follow. Beyond the plan's horizon the path continues
straight along its last heading at the profile's speed.
"""
from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass

import numpy as np

from safety.config import SafetyConfig
from safety.densify import DenseTrajectories, densify, from_positions
from safety.handoff import CandidateVerdict, PlanStatus, Trajectory
from safety.mpc import BicycleMpc
from safety.profiles import ProfileLimits, speed_profile
from safety.road import boundary_points, first_boundary_crossing
from safety.scoring import Scores, score_candidates
from safety.screening import AgentTracks, ScreeningResult, agent_tracks, screen
from safety.smoothing import SmoothingLimits, TrajectorySmoother
from safety.stitching import extended, reuse_problem
from safety.stop_path import arc_path, lane_path
from safety.types import Candidates, EgoState, PredictedAgents, RoadBoundaries, VehicleParams
from safety.validate import validate_inputs

LIMIT_TOLERANCE = 1.02  # 2 % over a limit is discretisation, not a violation
CLEARANCE_TOLERANCE_M = 0.05
ATTEMPT_HISTORY = 50  # refinement attempts remembered for the budget's estimate of the next one


@dataclass(frozen=True)
class RefinedPlan:
    """A refined trajectory at config.dt over the hand-off horizon: t (S+1,), states (S+1, 4) [x, y, yaw, v],
    controls (S+1, 2) [a, steering] (the last repeated)."""

    t: np.ndarray
    states: np.ndarray
    controls: np.ndarray


def _arc_length(xy: np.ndarray) -> np.ndarray:
    return np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=-1))]


def _along_path(path: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Points at arc lengths s on a polyline (continued straight beyond its end)."""
    arc = _arc_length(path)
    if arc[-1] < 1e-6:
        return np.repeat(path[-1:], len(s), 0)
    end_dir = path[-1] - path[-2] if np.linalg.norm(path[-1] - path[-2]) > 1e-6 else np.array([1.0, 0.0])
    end_dir = end_dir / np.linalg.norm(end_dir)
    inside = np.minimum(s, arc[-1])
    xy = np.stack([np.interp(inside, arc, path[:, 0]), np.interp(inside, arc, path[:, 1])], -1)
    return xy + np.maximum(s - arc[-1], 0.0)[:, None] * end_dir


class SafetyLayer:
    """Set up once per vehicle; call plan() every tick. Holds the warm-started solvers."""

    def __init__(self, vehicle: VehicleParams = VehicleParams(), config: SafetyConfig = SafetyConfig()):
        vehicle.validate()
        config.validate()
        self.vehicle, self.config = vehicle, config
        v = vehicle
        self.smoother = TrajectorySmoother(config.steps, config.dt, SmoothingLimits(
            v.max_accel, v.max_brake, v.max_jerk, v.max_lateral_accel, v.max_curvature))
        self.handoff_steps = int(round(config.handoff_horizon_s / config.dt))
        self.mpc = BicycleMpc(self.handoff_steps, config.dt, vehicle) if config.use_mpc else None
        self.profile_limits = ProfileLimits(v.max_speed, v.max_accel, v.max_brake, v.max_jerk)
        self._screen_box = (v.length + 2 * config.longitudinal_margin_m, v.width + 2 * config.lateral_margin_m)
        self._budget_s = float("inf")
        self._attempt_s: deque[float] = deque(maxlen=ATTEMPT_HISTORY)
        self._warm_up()
        self._attempt_s.clear()  # the warm-up's first solves are 10-100x slower than what follows
        self._budget_s = config.time_budget_s or float("inf")  # 0: no wall-clock budget (deterministic)

    def _warm_up(self) -> None:
        """One tick through every stage, so that the first real tick does not pay for imports, FCL's and
        casadi's first calls and solver set-up (10-100x a warm call) inside its time budget."""
        t = np.arange(1, 7) * 0.5
        way = np.stack([np.stack([10.0 * t, np.zeros(6)], -1), np.stack([10.0 * t, 0.5 * t], -1)])
        box = np.array([[25.0, 3.5, 0.0, 4.5, 2.0]])
        fut = np.stack([np.c_[25.0 + 10 * t, np.full(6, 3.5), np.zeros(6)]])[:, None]
        agents = PredictedAgents(box, np.ones(1), np.zeros(1, int), fut, np.ones((1, 1)))
        line = np.stack([np.linspace(-10, 60, 30), np.full(30, -5.0)], -1)[None]
        self.plan(Candidates(way, np.array([0.6, 0.4]), np.arange(2), np.zeros(2, int)), EgoState(10.0), agents,
                  RoadBoundaries(line))
        if self.mpc is not None:
            self.mpc.reset()

    def reset(self) -> None:
        """Forget the solvers' warm starts, so that what follows (a new episode, a new drive) does not
        depend on what the layer solved before: the same inputs then give the same plans."""
        self.smoother.reset()
        self._attempt_s.clear()
        if self.mpc is not None:
            self.mpc.reset()

    # ---- the pipeline -------------------------------------------------------------------------
    def plan(self, candidates: Candidates, ego: EgoState, agents: PredictedAgents | None = None,
             boundaries: RoadBoundaries | None = None, previous: Trajectory | None = None,
             lane: np.ndarray | None = None) -> Trajectory:
        """previous: the last hand-off, already moved into this tick (Trajectory.moved), followed
        again when no new candidate passes; lane: (K, 2) [m] the centre line of the ego's lane ahead,
        where the fallback stops (else it stops along the current curvature)."""
        started = time.perf_counter()
        timings: dict[str, float] = {}
        try:
            return self._plan(candidates, ego, agents, boundaries, previous, lane, started, timings)
        except Exception as exc:  # the control loop must get a trajectory, whatever happened
            safe_ego = ego.sanitised(self.vehicle)[0] if isinstance(ego, EgoState) else EgoState(0.0)
            try:
                return self.fallback(safe_ego, (f"internal_error:{type(exc).__name__}:{exc}",), (), timings, lane=lane)
            except Exception:  # not even the lane could be used: stop along the current path
                return self.fallback(safe_ego, (f"internal_error:{type(exc).__name__}:{exc}",), (), timings)

    def _tick(self, timings: dict, name: str, since: float) -> float:
        """Adds the time since `since` to stage `name` (refinement stages run once per attempt)."""
        now = time.perf_counter()
        timings[name] = timings.get(name, 0.0) + now - since
        return now

    def _plan(self, candidates, ego, agents, boundaries, previous, lane, started, timings) -> Trajectory:
        cfg, veh = self.config, self.vehicle
        ego, reasons = ego.sanitised(veh)
        reasons = list(reasons)
        agents = agents if agents is not None else PredictedAgents.empty()
        # 1 validate
        val = validate_inputs(candidates, agents)
        reasons += val.problems
        mark = self._tick(timings, "validate", started)
        # 2 densify
        dense = densify(val.candidates.waypoints, val.candidates.dt, ego.speed, cfg.dt, cfg.horizon_s) \
            if val.candidates.count else None
        mark = self._tick(timings, "densify", mark)
        road_points = boundary_points(boundaries)
        if dense is None or dense.count == 0:
            verdicts = self._verdicts(candidates, val, None, None, None, {})
            tracks = agent_tracks(val.agents, np.arange(cfg.steps + 1) * cfg.dt, cfg.min_confidence, cfg.min_mode_prob)
            return self._last_resort(ego, previous, lane, tracks, road_points, reasons + ["no_valid_candidates"],
                                     verdicts, timings, started)
        # 3 screen
        tracks = agent_tracks(val.agents, dense.t, cfg.min_confidence, cfg.min_mode_prob)
        screening = screen(dense, tracks, *self._screen_box, cfg.near_distance_m)
        crossing = first_boundary_crossing(dense, road_points, veh.length, veh.width)
        mark = self._tick(timings, "screen", mark)
        # 4 score and select
        scores = score_candidates(dense, val.candidates.probabilities, screening, crossing, cfg.weights,
                                  cfg.comfortable_clearance_m)
        mark = self._tick(timings, "score", mark)
        # 5 refine and 6 verify, best first, a bounded number of attempts
        failures: dict[int, str] = {}
        gated = [int(i) for i in scores.ranking if scores.score[i] > 0]
        # an attempt starts only if one as long as the recent long ones (the 90th percentile of the
        # last attempts, or the longest of this tick) still fits the budget, so that a tick ends near
        # its budget rather than one attempt past it
        expected = float(np.percentile(self._attempt_s, 90)) if self._attempt_s else 0.0
        for attempt, local in enumerate(gated[:cfg.max_refine_attempts]):
            if time.perf_counter() - started + expected > self._budget_s:
                reasons.append("time_budget_exceeded")
                break
            attempt_start = time.perf_counter()
            refined, why = self._refine(dense.take(np.array([local])), ego,
                                        screening, local, timings)
            if refined is not None:
                why = self._verify(refined, tracks, road_points, screening.min_clearance_m[local], timings)
            self._attempt_s.append(time.perf_counter() - attempt_start)
            expected = max(expected, self._attempt_s[-1])
            if why is None:
                status = PlanStatus.REFINED_NOMINAL if attempt == 0 else PlanStatus.OTHER_CANDIDATE
                if attempt:
                    reasons.append(f"nominal_rejected:{failures[gated[0]]}")
                verdicts = self._verdicts(candidates, val, screening, scores, crossing, failures, selected=local)
                timings["total"] = time.perf_counter() - started
                return self._handoff(refined, status, tuple(reasons), int(val.candidate_index[local]), verdicts, timings)
            failures[local] = why
        if not gated:
            reasons.append("every_candidate_collides" if screening.collides.all() else "no_candidate_passes_the_gates")
        elif "time_budget_exceeded" not in reasons:
            reasons.append("refinement_failed_for_all_attempts")
        verdicts = self._verdicts(candidates, val, screening, scores, crossing, failures)
        return self._last_resort(ego, previous, lane, tracks, road_points, reasons, verdicts, timings, started)

    # ---- 6b the previous plan, then 7 ---------------------------------------------------------
    def _last_resort(self, ego, previous, lane, tracks, road_points, reasons, verdicts, timings, started) -> Trajectory:
        if previous is not None:
            mark = time.perf_counter()
            why = self._check_previous(previous, ego, tracks, road_points)
            self._tick(timings, "previous_plan", mark)
            if why is None:
                timings["total"] = time.perf_counter() - started
                return extended(previous, self.config.handoff_horizon_s, self.config.handoff_dt, PlanStatus.PREVIOUS_PLAN,
                                tuple(reasons), timings, tuple(verdicts))
            reasons = list(reasons) + [f"previous_plan_rejected:{why}"]
        stop = self.fallback(ego, tuple(reasons), verdicts, timings, lane=lane)
        # the emergency limits only where the comfortable stop does not keep clear (a hard stop has
        # its own risks: the traffic behind)
        if self._collides(self._screening_samples(stop), tracks):
            stop = self.fallback(ego, tuple(reasons) + ("comfortable_stop_collides",), verdicts, timings, urgent=True,
                                 lane=lane)
        return stop

    def _collides(self, dense: DenseTrajectories, tracks: AgentTracks) -> bool:
        """Whether one trajectory, sampled at the screening times, collides with a screened agent."""
        return bool(screen(dense, tracks, *self._screen_box, self.config.near_distance_m).collides[0])

    def _screening_samples(self, trajectory: Trajectory) -> DenseTrajectories:
        return trajectory.dense(np.arange(self.config.steps + 1) * self.config.dt)

    def _check_previous(self, previous: Trajectory, ego: EgoState, tracks: AgentTracks, road_points: np.ndarray) -> str | None:
        """None when the stitched previous plan is still safe to follow, else why not."""
        cfg, veh = self.config, self.vehicle
        why = reuse_problem(previous, ego.speed, cfg.horizon_s, cfg.max_plan_reuse_s, cfg.reuse_tolerance_m,
                            cfg.reuse_speed_tolerance)
        if why is not None:
            return why
        dense = self._screening_samples(previous)
        if self._collides(dense, tracks):
            return "collides"
        if np.isfinite(first_boundary_crossing(dense, road_points, veh.length, veh.width)[0]):
            return "leaves_road"
        return None

    # ---- 5 refine ----------------------------------------------------------------------------
    def _refine(self, one: DenseTrajectories, ego: EgoState, screening: ScreeningResult, local: int,
                timings: dict) -> tuple[RefinedPlan | None, str]:
        cfg = self.config
        mark = time.perf_counter()
        clearance = float(screening.min_clearance_m[local])
        corridor = np.full(cfg.steps, max(0.0, min(cfg.corridor_m, clearance - CLEARANCE_TOLERANCE_M)))
        steps = min(cfg.steps, one.xy.shape[1] - 1)
        if steps != cfg.steps:
            return None, "candidate_shorter_than_horizon"
        problem = self.smoother.build(one.xy[0, 1:], corridor, ego.speed, ego.accel, ego.curvature, one.speed[0, 1:],
                                      one.yaw[0, 1:])
        smooth = self.smoother.solve(problem)
        mark = self._tick(timings, "refine_osqp", mark)
        if not smooth.ok:
            return None, f"smoothing_{smooth.status.value}"
        path = np.vstack([np.zeros((1, 2)), smooth.solution["xy"]])
        end_speed = float(np.linalg.norm(path[-1] - path[-2]) / cfg.dt)
        profile = speed_profile(ego.speed, ego.accel, end_speed, self.profile_limits, cfg.dt, cfg.handoff_horizon_s)
        mark = self._tick(timings, "refine_ruckig", mark)
        if not profile.ok:
            return None, f"profile_{profile.reason}"
        t = profile.solution["t"]
        ref_xy = _along_path(path, profile.solution["s"])
        if self.mpc is None:
            dense = from_positions(t, ref_xy[None])
            steer = np.arctan(self.vehicle.wheelbase * dense.curvature[0])
            states = np.stack([ref_xy[:, 0], ref_xy[:, 1], dense.yaw[0], profile.solution["v"]], -1)
            controls = np.stack([profile.solution["a"], steer], -1)
            return RefinedPlan(t, states, controls), ""
        result = self.mpc.solve(ego.speed, ego.accel, ego.steering, ref_xy[1:], profile.solution["v"][1:])
        self._tick(timings, "refine_mpc", mark)
        if not result.ok:
            return None, f"mpc_{result.status.value}"
        controls = result.solution["controls"]
        return RefinedPlan(t, result.solution["states"], np.vstack([controls, controls[-1:]])), ""

    # ---- 6 verify ----------------------------------------------------------------------------
    def _verify(self, plan: RefinedPlan, tracks: AgentTracks, road_points: np.ndarray, candidate_clearance: float,
                timings: dict) -> str | None:
        """None when the refined plan is safe and within every limit, else the first reason it is not."""
        mark = time.perf_counter()
        cfg, veh = self.config, self.vehicle
        try:
            if not (np.isfinite(plan.states).all() and np.isfinite(plan.controls).all()):
                return "refined_not_finite"
            n = cfg.steps + 1
            xy = plan.states[None, :n, :2]
            dense = DenseTrajectories(plan.t[:n], xy, plan.states[None, :n, 2], plan.states[None, :n, 3],
                                      plan.controls[None, :n, 0], np.zeros((1, n)), np.zeros((1, n)))
            again = screen(dense, tracks, *self._screen_box, cfg.near_distance_m)
            if again.collides[0]:
                return "refined_collides"
            # never less safe than the candidate: keep its clearance up to the comfortable distance
            needed = min(candidate_clearance, cfg.comfortable_clearance_m) - CLEARANCE_TOLERANCE_M
            if again.min_clearance_m[0] < needed:
                return "refined_less_clear_than_candidate"
            if np.isfinite(first_boundary_crossing(dense, road_points, veh.length, veh.width)[0]):
                return "refined_leaves_road"
            return self._limit_violation(plan)
        finally:
            self._tick(timings, "verify", mark)

    def _limit_violation(self, plan: RefinedPlan) -> str | None:
        veh, dt, tol = self.vehicle, self.config.dt, LIMIT_TOLERANCE
        v, a, steer = plan.states[:, 3], plan.controls[:, 0], plan.controls[:, 1]
        curvature = np.tan(steer) / veh.wheelbase
        checks = {
            "speed": (v.min() >= -1e-3) and (v.max() <= veh.max_speed * tol),
            "accel": (a.max() <= veh.max_accel * tol) and (a.min() >= -veh.max_brake * tol),
            "jerk": np.abs(np.diff(a)).max(initial=0.0) / dt <= veh.max_jerk * tol,
            "steering": np.abs(steer).max() <= veh.max_steer * tol,
            "steering_rate": np.abs(np.diff(steer)).max(initial=0.0) / dt <= veh.max_steer_rate * tol,
            "curvature": np.abs(curvature).max() <= veh.max_curvature * tol,
            "lateral_accel": np.abs(v ** 2 * curvature).max() <= veh.max_lateral_accel * tol,
        }
        bad = [name for name, ok in checks.items() if not ok]
        return f"limit:{bad[0]}" if bad else None

    # ---- 7 fall back -------------------------------------------------------------------------
    def fallback(self, ego: EgoState, reasons: tuple[str, ...], verdicts: tuple = (), timings: dict | None = None,
                 urgent: bool = False, lane: np.ndarray | None = None) -> Trajectory:
        """Brake to a stop with ruckig, under the comfortable limits, or the emergency ones when urgent
        (the pipeline sets it where the comfortable stop would collide): in the lane when its centre
        line is given and the ego is on it, else along the current path (its curvature held)."""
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
            t, s, v, a, j = (profile.solution[k] for k in ("t", "s", "v", "a", "jerk"))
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

    # ---- 8 hand off --------------------------------------------------------------------------
    def _handoff(self, plan: RefinedPlan, status: PlanStatus, reasons: tuple[str, ...], selected: int,
                 verdicts: tuple, timings: dict) -> Trajectory:
        cfg, veh = self.config, self.vehicle
        t = np.arange(int(round(cfg.handoff_horizon_s / cfg.handoff_dt)) + 1) * cfg.handoff_dt
        t = t[t <= plan.t[-1] + 1e-9]
        x, y = (np.interp(t, plan.t, plan.states[:, k]) for k in (0, 1))
        yaw = np.interp(t, plan.t, np.unwrap(plan.states[:, 2]))
        speed = np.interp(t, plan.t, plan.states[:, 3])
        # controls hold over each MPC step (zero-order hold), as the model integrated them
        index = np.minimum(np.floor(t / cfg.dt + 1e-9).astype(int), len(plan.controls) - 1)
        accel, steer = plan.controls[index, 0], plan.controls[index, 1]
        jerk = np.gradient(accel, cfg.handoff_dt)
        curvature = np.tan(steer) / veh.wheelbase
        return Trajectory(t, x, y, yaw, speed, accel, jerk, curvature, steer, status, reasons, selected, verdicts, timings)

    def _verdicts(self, candidates: Candidates, val, screening: ScreeningResult | None, scores: Scores | None,
                  crossing: np.ndarray | None, failures: dict[int, str], selected: int | None = None) -> tuple:
        out = []
        for index, reason in sorted(val.dropped_candidates.items()):
            out.append(CandidateVerdict(int(index), -1, -1, 0.0, f"dropped:{reason}"))
        c = val.candidates
        for local in range(c.count):
            if screening is None or scores is None:
                verdict, extra = "not_screened", {}
            else:
                if local == selected:
                    verdict = "selected"
                elif local in failures:
                    verdict = f"refine_failed:{failures[local]}"
                elif screening.collides[local]:
                    verdict = "collision"
                elif crossing is not None and np.isfinite(crossing[local]):
                    verdict = "off_road"
                else:
                    verdict = "passed"
                extra = dict(score=float(scores.score[local]), first_collision_s=float(screening.first_collision_s[local]),
                             hit_agent=int(val.agent_index[screening.hit_agent[local]]) if screening.hit_agent[local] >= 0 else -1,
                             risk=float(screening.risk[local]),
                             min_clearance_m=float(screening.min_clearance_m[local]))
            out.append(CandidateVerdict(int(val.candidate_index[local]), int(c.intent_ids[local]), int(c.mode_ids[local]),
                                        float(c.probabilities[local]), verdict, **extra))
        return tuple(sorted(out, key=lambda v: v.index))
