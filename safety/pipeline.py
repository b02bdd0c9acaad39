"""The safety layer as one numbered pipeline (PDM-Closed habit): each step lives in its own module and
can be tested alone; this module only runs them in order, keeps time, and never raises.

    1 validate (validate)   1b lane twins of the likeliest candidates, and the one that follows the
       lane's leader, where a lane is given (lane_twins)
    2 densify (densify: splined, then retimed to what the car can drive)
    3 screen (screening: FCL; road: boundaries, timed as its own stage "road")
    4 score and select (scoring)   5 refine (refine: smoothing, profiles, mpc)   6 verify (verify),
       then 6a the fail-safe check: an emergency stop branching off the plan one control period
       from now runs into no agent the car follows (failsafe; waived where the stop from now does);
       where the hand-off collides only past the candidate's horizon, refined and verified again with
       the continuation that brakes to a stop there (at once, where the candidate's own path
       continued at its end speed runs into an agent; not at all, and the next candidate looked at
       in its place, where the stop runs into one too: after the first such, the rest are judged so
       all at once)
    6b when nothing new passes: the last verified plan, stitched into this tick and verified again
       (stitching), with the fail-safe check; then the best-ranked refinement refused only for being
       less clear than its candidate (collision-free over the hand-off, on the road, within every
       limit, with its fail-safe stop), rather than a stop
    7 fall back: a stop in the lane, or along the current path (fallback, stop_path)
    7b when every stop collides too: the candidates that passed screening but were not tried, refined
       and verified in turn (a verified one is handed off instead of the stop)
    8 hand off (handoff), with one verdict per candidate (verdicts)

One TickContext (context) carries the tick's timings and reasons through the steps.
"""
from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass, replace
from typing import Callable

import numpy as np

from cogad.safety.config import SafetyConfig
from cogad.safety.context import TickContext
from cogad.safety.densify import DenseTrajectories, densify, within_speed_limits
from cogad.safety.densify import warm_up as densify_kernels_warm_up
from cogad.safety.failsafe import FailSafe
from cogad.safety.fallback import STOP_COLLIDES, Fallback, StopCheck, stop_collides
from cogad.safety.geometry import end_direction
from cogad.safety.handoff import CandidateVerdict, PlanStatus, Trajectory, handoff_from_plan
from cogad.safety.lane_twins import FOLLOWING_TWIN, TWIN_OF, with_lane_twins
from cogad.safety.refine import RefinedPlan, Refiner, continuation_paths
from cogad.safety.road import RoadCheck, boundary_problems
from cogad.safety.scoring import in_lane_ahead, score_candidates
from cogad.safety import screening_kernels
from cogad.safety.screening import step_clearance, AgentTracks, agent_tracks, screen
from cogad.safety.stitching import extended, previous_problem
from cogad.safety.types import Candidates, EgoState, PredictedAgents, RoadBoundaries, VehicleParams
from cogad.safety.validate import usable_lane, validate_agents, validate_inputs
from cogad.safety.verdicts import candidate_verdicts
from cogad.safety.verify import COLLIDES_PAST_HORIZON, LESS_CLEAR, Verifier

# the reason a hand-off carries when past its candidate's horizon it brakes to a stop (holding the
# candidate's end speed there would have run into an agent)
STOP_PAST_HORIZON = "stop_past_horizon"
ATTEMPT_HISTORY = 50  # refinement attempts remembered for the budget's estimate of the next one
# ticks after which a remembered attempt no longer counts: an estimate kept from a slow spell of the
# machine would otherwise stop every later attempt, and no attempt would then ever renew it (a stack
# bench run refined in 16 ticks of 400 so)
ATTEMPT_MEMORY_TICKS = 50
# the failure of a candidate whose own path, continued past its horizon either way (holding its end
# speed, braking to a stop), runs into an agent: none of its refinements could pass verification
CONTINUATIONS_COLLIDE = "continuations_collide_past_horizon"
# the reason of a hand-off that is a refinement refused only for being less clear than its candidate,
# taken because nothing else verified and the previous plan could not be kept: it is as collision-
# free as a stop by the layer's own checks, and keeps the car moving where a stop had the car behind
# run into it (on a highway at 19 m/s, every refinement of a braking candidate was 0.1 m less clear
# than the candidate, which no car can drive: it brakes harder than the limits)
LESS_CLEAR_TAKEN = "less_clear_refinement_over_stop"


@dataclass(frozen=True)
class ScreenedWorld:
    """What a tick screens against: the agent tracks at the screening times and the road (its
    boundaries and the rule that judges them)."""

    tracks: AgentTracks
    road: RoadCheck
    agent_index: np.ndarray  # the caller's index of each validated agent


class _Attempts:
    """Refinement and verification of one tick's candidates, one at a time, within the time budget.
    An attempt starts only if one as long as the recent long ones (the 90th percentile of the last
    attempts of the last ATTEMPT_MEMORY_TICKS ticks, or the longest of this tick) still fits the
    budget, so that a tick ends near its budget rather than one attempt past it; an attempt is timed
    to its first verification (a second refinement starts only where the first one's time is left).
    tried: the candidates attempted, in order; failures: why each failed; a verified plan passes
    the fail-safe check too while require_failsafe (the escapes of 7b, where every stop collides,
    need not); reserves: (candidate, plan, stops past the horizon) of each refinement refused only
    for being less clear than its candidate, best-ranked first (their fail-safe check waits until
    one is needed: it costs about 2 ms, and nearly every tick needs none)."""

    def __init__(self, layer: "SafetyLayer", ctx: TickContext, dense: DenseTrajectories, tracks: AgentTracks,
                 world: ScreenedWorld, road: RoadCheck, screening, ego: EgoState, failsafe: FailSafe):
        self.layer, self.ctx, self.dense, self.tracks, self.world, self.road = layer, ctx, dense, tracks, world, road
        self.screening, self.ego, self.failsafe = screening, ego, failsafe
        self.require_failsafe = True
        self.tried: list[int] = []
        self.refined = 0  # of the tried candidates, those refined (the others' continuations collide)
        self.failures: dict[int, str] = {}
        self.stopping_past_horizon: set[int] = set()  # the candidates verified with the continuation that stops
        self.reserves: list[tuple[int, RefinedPlan, bool]] = []
        recent = [seconds for tick, seconds in layer._attempt_s if layer._ticks - tick < ATTEMPT_MEMORY_TICKS]
        self.expected = _percentile_90(recent) if recent else 0.0

    def fits_budget(self) -> bool:
        return self._room_for(self.expected)

    def _room_for(self, seconds: float) -> bool:
        if self.ctx.elapsed() + seconds > self.ctx.budget_s:
            if "time_budget_exceeded" not in self.ctx.reasons:
                self.ctx.reasons.append("time_budget_exceeded")
            return False
        return True

    def _continuations(self, one: DenseTrajectories) -> tuple[bool, ...]:
        """The continuations past the candidate's horizon to refine it with, in order (stop_past_horizon
        False: holding its end speed; True: braking to a stop): both, holding first, unless the
        candidate's own path continued so already runs into an agent. A refinement follows its
        candidate to within the corridor and keeps its speeds and continuation, so a continuation
        that collides for the candidate collides for its refinement too (verified, it fails on
        COLLIDES_PAST_HORIZON after a whole refinement, 7-14 ms): only the stop is refined where the
        held speed collides, and nothing where the stop collides too (CONTINUATIONS_COLLIDE). The
        look costs one screening of the two continuations past the horizon, about 1 ms."""
        cfg = self.layer.config
        if one.xy.shape[1] - 1 != cfg.steps or self.world.tracks.count == 0:
            return False, True
        mark = time.perf_counter()
        held, stop = self._continuations_collide(one)
        self.ctx.stage("continuation", mark)
        if not held:
            return False, True
        return () if stop else (True,)

    def _continuations_collide(self, one: DenseTrajectories) -> tuple[bool, bool]:
        """Whether the candidate's own path, continued past its horizon as refinement would continue
        it (holding its end speed; braking to a stop), runs into an agent there (over the horizon the
        candidate passed screening), both in one screening. The car's own box, without the
        screening's margins: the refinement's path and speeds stray from the candidate's by
        centimetres to decimetres, and only a continuation that hits an agent even so is judged to
        fail for the refinement too (of 84 so judged on 200 bench scenes, one refinement would have
        verified; with the margins, 4 of 97)."""
        layer, cfg = self.layer, self.layer.config
        references = [layer.refiner.reference(one.xy[0], one, stopping) for stopping in (False, True)]
        if any(isinstance(r, str) for r in references):  # refinement fails on it too, and says why
            return False, False
        start, stop = cfg.steps, min(len(references[0][0]), self.world.tracks.xy.shape[1])
        xy = np.stack([r[0][start:stop] for r in references])
        heading = np.arctan2(*end_direction(one.xy[0])[::-1])
        yaw = np.tile(np.r_[one.yaw[0, start], np.full(xy.shape[1] - 1, heading)], (2, 1))
        zeros = np.zeros(yaw.shape)
        paths = DenseTrajectories(np.arange(xy.shape[1]) * cfg.dt, xy, yaw, zeros, zeros, zeros, zeros)
        hits = screen(paths, self.world.tracks.window(start, stop), layer.vehicle.length, layer.vehicle.width, 0.0).collides
        return bool(hits[0]), bool(hits[1])

    def pass_over_colliding_continuations(self, locals_: list[int]) -> list[int]:
        """Those of the candidates `locals_` whose own paths, continued past the horizon, do not both
        run into an agent, in order; the others are recorded as failed (CONTINUATIONS_COLLIDE), without
        a look of their own. One screening of every candidate's two continuations at once, timed as
        refinement would time them, to within the jerk ramp (`continuation_paths`); a candidate
        passed here is looked at exactly before it is refined. Why: in merges, the ramp car forecast
        to cut in ahead ran into both continuations of the nine best-scored candidates, which hold
        the speed to the horizon, on tick after tick, and each such tick ended in the fallback's stop
        at 4 m/s^2 while a candidate that slowed in time had passed screening."""
        layer, cfg = self.layer, self.layer.config
        rows = np.array([local for local in locals_ if local not in self.failures], int)
        if len(rows) == 0 or self.world.tracks.count == 0 or self.dense.xy.shape[1] - 1 != cfg.steps:
            return [local for local in locals_ if local not in self.failures]
        mark = time.perf_counter()
        stop = min(layer.refiner.handoff_steps, self.world.tracks.xy.shape[1] - 1)
        paths = continuation_paths(self.dense.take(rows), layer.refiner.profile_limits, cfg.dt, stop - cfg.steps)
        hits = screen(paths, self.world.tracks.window(cfg.steps, stop + 1), layer.vehicle.length,
                      layer.vehicle.width, 0.0).collides.reshape(2, len(rows))
        doomed = set(rows[hits.all(axis=0)].tolist())
        for local in doomed:
            self.failures[local] = CONTINUATIONS_COLLIDE
        self.ctx.stage("continuation", mark)
        return [local for local in locals_ if local not in self.failures]

    def refine_and_verify(self, local: int):
        """The verified plan of candidate `local`, or None (its failure recorded)."""
        layer, cfg = self.layer, self.layer.config
        start = time.perf_counter()
        self.tried.append(local)
        clearance = float(self.screening.min_clearance_m[local])
        one = self.dense.take(np.array([local]))
        continuations = self._continuations(one)
        if not continuations:
            self.failures[local] = CONTINUATIONS_COLLIDE
            return None
        self.refined += 1
        # the corridor is narrowed by the agents nearer than this; farther ones cannot bind it
        near = step_clearance(one, self.tracks, *layer._screen_box, within=cfg.comfortable_clearance_m + cfg.corridor_m)
        for stop_past_horizon in continuations:
            refinement = layer.refiner.refine(one, self.ego, clearance, self.ctx, self.road, near, self.ctx.budget_s,
                                              stop_past_horizon)
            why = refinement.failure
            if refinement.ok:
                why = layer.verifier.problem(refinement.plan, self.world.tracks, self.road, clearance, self.ctx,
                                             self.ego.accel)
                if why is None and self.require_failsafe:
                    why = self.failsafe.plan_problem(refinement.plan.states, refinement.plan.controls)
            if stop_past_horizon == continuations[0]:  # an attempt is timed to its first verification
                layer._attempt_s.append((layer._ticks, time.perf_counter() - start))
                self.expected = max(self.expected, layer._attempt_s[-1][1])
            # past the candidate's horizon the hand-off is the layer's own continuation: where holding
            # the end speed runs into an agent there, the continuation that brakes to a stop may not
            # (tried when the budget has room for a second refinement as long as this one)
            if why != COLLIDES_PAST_HORIZON or not self._room_for(time.perf_counter() - start):
                break
        if why is None:
            if stop_past_horizon:
                self.stopping_past_horizon.add(local)
            return refinement.plan
        if why == LESS_CLEAR:
            self.reserves.append((local, refinement.plan, stop_past_horizon))
        self.failures[local] = why
        return None

    def take_reserve(self) -> tuple[int, RefinedPlan] | None:
        """(candidate, plan) of the best-ranked reserve that passes the fail-safe check, now handed
        off (its failure no longer counts), or None; None too where the budget has no room for an
        attempt as long as the recent ones (the tick then ends on its stop, as ever)."""
        for local, plan, stop_past_horizon in self.reserves:
            if not self.fits_budget():
                return None
            if self.require_failsafe:
                why = self.failsafe.plan_problem(plan.states, plan.controls)
                if why is not None:
                    self.failures[local] = why
                    continue
            del self.failures[local]
            if stop_past_horizon:
                self.stopping_past_horizon.add(local)
            self.ctx.reasons.append(LESS_CLEAR_TAKEN)
            return local, plan
        return None


class SafetyLayer:
    """Set up once per vehicle; call plan() every tick. Holds the solvers, set up once."""

    def __init__(self, vehicle: VehicleParams = VehicleParams(), config: SafetyConfig = SafetyConfig()):
        vehicle.validate()
        config.validate()
        self.vehicle, self.config = vehicle, config
        self._screen_box = (vehicle.length + 2 * config.longitudinal_margin_m,
                            vehicle.width + 2 * config.lateral_margin_m)
        self.refiner = Refiner(vehicle, config)
        self.verifier = Verifier(vehicle, config, self._screen_box)
        self.fallbacks = Fallback(vehicle, config)
        self._budget_s = float("inf")
        self._attempt_s: deque[tuple[int, float]] = deque(maxlen=ATTEMPT_HISTORY)  # (tick, seconds)
        self._ticks = 0
        self._warm_up()
        self._attempt_s.clear()  # the warm-up's first solves are 10-100x slower than what follows
        self._budget_s = config.time_budget_s or float("inf")  # 0: no wall-clock budget (deterministic)

    @property
    def screen_box(self) -> tuple[float, float]:
        """(length, width) [m] of the box the layer screens for the ego: the car and its margins."""
        return self._screen_box

    def _warm_up(self) -> None:
        """One tick through every stage, so that the first real tick does not pay for imports, FCL's and
        casadi's first calls and solver set-up (10-100x a warm call) and the screening's compiled code
        and densify's (loaded from numba's cache, or compiled on the first run after an install)
        inside its time budget."""
        screening_kernels.warm_up()
        densify_kernels_warm_up()
        t = np.arange(1, 7) * 0.5
        way = np.stack([np.stack([10.0 * t, np.zeros(6)], -1), np.stack([10.0 * t, 0.5 * t], -1)])
        box = np.array([[25.0, 3.5, 0.0, 4.5, 2.0]])
        fut = np.stack([np.c_[25.0 + 10 * t, np.full(6, 3.5), np.zeros(6)]])[:, None]
        agents = PredictedAgents(box, np.ones(1), np.zeros(1, int), fut, np.ones((1, 1)))
        line = np.stack([np.linspace(-10, 60, 30), np.full(30, -5.0)], -1)
        self.plan(Candidates(way, np.array([0.6, 0.4]), np.arange(2), np.zeros(2, int)), EgoState(10.0), agents,
                  RoadBoundaries(line[None], lanes=(line + [0.0, 5.0],), lane_widths=(4.0,)))
        self.fallbacks.stop(EgoState(10.0), (), (), {})  # its compiled integration, whatever the tick above ran
        mpc = self.refiner.mpc
        if mpc is not None:  # the quick solve too, which a tick short of time takes
            t = np.arange(1, mpc.steps + 1) * mpc.dt
            mpc.solve(10.0, 0.0, 0.0, np.stack([10.0 * t, np.zeros_like(t)], -1), np.full(len(t), 10.0), quick=True)
            mpc.reset()

    def reset(self) -> None:
        """Forget the recent refinement times that the time budget's estimate uses (a new episode, a new
        drive). The plans never depend on what was solved before: every solve starts from its own
        problem, so the same inputs give the same hand-off with or without a reset (with no time
        budget; a wall-clock budget makes a tick depend on the machine's speed)."""
        self.refiner.reset()
        self._attempt_s.clear()

    def fallback(self, ego: EgoState, reasons: tuple[str, ...], verdicts: tuple[CandidateVerdict, ...] = (),
                 timings: dict | None = None, urgent: bool = False, lane: np.ndarray | None = None) -> Trajectory:
        """Step 7 alone: a stop under the comfortable limits, or the emergency ones when urgent (see
        cogad.safety.fallback)."""
        return self.fallbacks.stop(ego, reasons, verdicts, timings, urgent, lane)

    # ---- the pipeline -------------------------------------------------------------------------
    def plan(self, candidates: Candidates, ego: EgoState, agents: PredictedAgents | None = None,
             boundaries: RoadBoundaries | None = None, previous: Trajectory | None = None,
             lane: np.ndarray | None = None, budget_s: float | None = None) -> Trajectory:
        """previous: the last hand-off, already moved into this tick (Trajectory.moved), followed
        again when no new candidate passes; lane: (K, 2) [m] the centre line of the ego's lane ahead,
        where the fallback stops (else it stops along the current curvature), along which progress
        and route adherence are scored and lane twins run (SafetyConfig.lane_twins); budget_s: this
        tick's wall-clock budget [s] instead of the config's, as a control loop's deadline leaves it
        (at or below 0 no refinement starts: the tick ends with the previous plan or a stop)."""
        ctx = TickContext(self._tick_budget(budget_s))
        self._ticks += 1
        try:
            # the layer's models move the ego frame's origin along its heading; a car whose origin
            # slips (VehicleParams.slip_arm_m) is planned for in the frame of its course, and handed
            # off in its own. Planned along the heading, highway-env's car (11 degrees of slip at
            # 0.37 rad of steering) got hand-offs outside its true course in every bend, followed
            # them outward and left the road in a 9 m right turn
            turn = self.vehicle.course_angle(getattr(ego, "curvature", 0.0))
            inputs = (candidates, agents, boundaries, previous, lane)
            if turn:
                try:
                    inputs = _turned(inputs, -turn)
                except Exception:  # inputs that cannot be turned are validated, and refused, unturned
                    turn = 0.0
            turned_candidates, turned_agents, turned_boundaries, turned_previous, turned_lane = inputs
            handoff = self._plan(turned_candidates, ego, turned_agents, turned_boundaries, turned_previous, turned_lane,
                                 ctx)
            # after an internal error the stop is planned from the inputs as given, in the car's frame
            return handoff.rotated(turn) if turn else handoff
        except Exception as exc:  # the control loop must get a trajectory, whatever happened
            return self._after_error(exc, ego, agents, lane, ctx)

    def _tick_budget(self, budget_s) -> float:
        """The budget of one tick: the config's, or the caller's where it gives one (what is not a
        positive number, NaN included, leaves no time)."""
        if budget_s is None:
            return self._budget_s
        try:
            budget = float(budget_s)
        except (TypeError, ValueError):
            return 0.0
        return budget if budget > 0 else 0.0

    def _after_error(self, exc: Exception, ego, agents, lane, ctx: TickContext) -> Trajectory:
        """The stop after an internal error, chosen as every other stop is: the comfortable one unless
        it collides with the agents (when they can still be read), else the emergency one."""
        try:
            safe_ego = ego.sanitised(self.vehicle)[0] if isinstance(ego, EgoState) else EgoState(0.0)
        except Exception:
            safe_ego = EgoState(0.0)
        why = tuple(ctx.reasons) + (f"internal_error:{type(exc).__name__}:{exc}",)
        try:
            kept, index, _, world_unusable, _ = validate_agents(agents if agents is not None else PredictedAgents.empty())
            check = None if world_unusable else self._stop_check(self._world(kept, index, np.zeros((0, 2))))
        except Exception:
            check = None
        for use_lane in (lane, None):
            try:
                return self.fallbacks.safe_stop(safe_ego, why, (), ctx.timings, use_lane, check)
            except Exception:  # the lane (or the check) failed too: stop along the current path
                check = None
        return self.fallbacks.stop(EgoState(0.0), why + ("fallback_failed",), (), ctx.timings, urgent=True)

    def _plan(self, candidates, ego, agents, boundaries, previous, lane, ctx: TickContext) -> Trajectory:
        cfg, veh = self.config, self.vehicle
        ego, ego_reasons = ego.sanitised(veh)
        ctx.reasons += ego_reasons
        lane, lane_reasons = usable_lane(lane)
        ctx.reasons += lane_reasons
        agents = agents if agents is not None else PredictedAgents.empty()
        # 1 validate
        val = validate_inputs(candidates, agents)
        ctx.reasons += val.problems
        mark = ctx.stage("validate", ctx.started)
        if val.world_unusable:  # an agent is somewhere unknown: nothing can be checked, so stop now
            verdicts = candidate_verdicts(candidates, val, None, None, None, {})
            return self.fallbacks.safe_stop(ego, tuple(ctx.reasons), verdicts, ctx.timings, lane, None)
        # 1b lane twins
        val = with_lane_twins(val, lane, cfg.lane_twins, (ego, veh, cfg.min_confidence, cfg.min_mode_prob)
                              if cfg.following_twin else None)
        mark = ctx.stage("lane_twins", mark)
        road_problems = boundary_problems(boundaries, lanes=cfg.road_check == "lane")
        ctx.reasons += road_problems
        if any(p.startswith("boundaries_unusable") for p in road_problems):
            # road edges were given and none can be read: the road cannot be checked, which is not a
            # road without edges. The stop is still checked against the agents
            road = RoadCheck.of(None, cfg.road_check, veh.length, veh.width)
            verdicts = candidate_verdicts(candidates, val, None, None, None, {})
            return self.fallbacks.safe_stop(ego, tuple(ctx.reasons), verdicts, ctx.timings, lane,
                                            self._stop_check(self._world(val.agents, val.agent_index, road)))
        # 2 densify
        dense = densify(val.candidates.waypoints, val.candidates.dt, ego.speed, cfg.dt, cfg.horizon_s) \
            if val.candidates.count else None
        if dense is not None:
            dense = within_speed_limits(dense, ego.accel, veh.max_accel, veh.max_brake, veh.max_jerk,
                                        veh.max_lateral_accel)
        mark = ctx.stage("densify", mark)
        road = RoadCheck.of(boundaries, cfg.road_check, veh.length, veh.width)
        # the agents are resampled once, over the whole hand-off, for verification and the stops
        world = self._world(val.agents, val.agent_index, road)
        failsafe = FailSafe(self.fallbacks, cfg, self._screen_box, world.tracks, lane, ego, ctx)
        if dense is None or dense.count == 0:
            verdicts = candidate_verdicts(candidates, val, None, None, None, {})
            ctx.reasons.append("no_valid_candidates")
            return self._last_resort(ctx, ego, world, verdicts, previous, lane, failsafe)
        # 3 screen
        tracks = world.tracks.first(len(dense.t))
        screening = screen(dense, tracks, *self._screen_box, cfg.near_distance_m,
                           int(round(cfg.clearance_horizon_s / cfg.dt)), in_lane_ahead(tracks, lane))
        mark = ctx.stage("screen", mark)
        # the road's own stage (the standalone screening has no road), on the candidates that do not
        # collide: a colliding one is out whatever the road says, and its verdict is the collision
        crossing = road.first_exit(dense, ~screening.collides)
        mark = ctx.stage("road", mark)
        # 4 score and select
        scores = score_candidates(dense, val.candidates.probabilities, screening, crossing, cfg.weights,
                                  cfg.comfortable_clearance_m, lane)
        ctx.stage("score", mark)
        # 5 refine and 6 verify, best first, a bounded number of refinements: a candidate whose
        # continuations both collide is looked at (about 1 ms) and passed over without one, and the
        # next is looked at in its place, up to max_refine_attempts + escape_attempts candidates in
        # all this tick (the escapes of 7b included); after the first such, the continuations of all
        # the rest are screened at once, and those that collide too are passed over without a look
        gated = [int(i) for i in scores.ranking if scores.score[i] > 0]
        attempts = _Attempts(self, ctx, dense, tracks, world, road, screening, ego, failsafe)
        looks = cfg.max_refine_attempts + cfg.escape_attempts
        queue, looked, passed_over = list(gated), 0, False
        while looked < min(len(queue), looks):
            local = queue[looked]
            if attempts.refined >= cfg.max_refine_attempts or not attempts.fits_budget():
                break
            plan = attempts.refine_and_verify(local)
            if plan is not None:
                return self._handoff(plan, local, attempts, candidates, val, screening, scores, crossing)
            looked += 1
            if attempts.failures[local] == CONTINUATIONS_COLLIDE and not passed_over:
                # the best-scored candidates tend to share their end speed: where one's continuations
                # collide, every candidate's are looked at at once, and those that collide too are
                # passed over without a look each
                passed_over = True
                queue = queue[:looked] + attempts.pass_over_colliding_continuations(queue[looked:])
        if not gated:
            ctx.reasons.append("every_candidate_collides" if screening.collides.all() else "no_candidate_passes_the_gates")
        elif "time_budget_exceeded" not in ctx.reasons:
            ctx.reasons.append("refinement_failed_for_all_attempts")
        verdicts = candidate_verdicts(candidates, val, screening, scores, crossing, attempts.failures)

        def reserve() -> Trajectory | None:
            taken = attempts.take_reserve()
            return None if taken is None else self._handoff(taken[1], taken[0], attempts, candidates, val, screening,
                                                            scores, crossing)

        stop = self._last_resort(ctx, ego, world, verdicts, previous, lane, failsafe, reserve=reserve)
        escapes = [local for local in gated if local not in attempts.failures][:looks - len(attempts.tried)]
        if stop.status is not PlanStatus.FALLBACK or not stop_collides(stop) or not escapes:
            return stop
        # 7b every stop collides: a candidate that passed screening but was not tried may still be
        # verified collision-free, and driving on along it is safer than braking into the collision
        # (no stop being left, it needs none to branch off it)
        hit = next(reason for reason in stop.reasons if reason.startswith(STOP_COLLIDES))
        tried, refined = len(attempts.tried), attempts.refined
        attempts.require_failsafe = False
        for local in escapes:
            if attempts.refined - refined >= cfg.escape_attempts or not attempts.fits_budget():
                break
            plan = attempts.refine_and_verify(local)
            if plan is not None:
                ctx.reasons.append(f"escape:stop_would_collide{hit[len(STOP_COLLIDES):]}")
                return self._handoff(plan, local, attempts, candidates, val, screening, scores, crossing)
        if len(attempts.tried) == tried:  # the budget left no time to try one
            return stop
        return replace(stop, reasons=stop.reasons + ("escape_failed",),
                       verdicts=candidate_verdicts(candidates, val, screening, scores, crossing, attempts.failures),
                       timings_s={**ctx.timings, "fallback": stop.timings_s.get("fallback", 0.0)})

    def _handoff(self, plan, local: int, attempts: "_Attempts", candidates, val, screening, scores, crossing) -> Trajectory:
        """The hand-off of a verified plan: the nominal when it was the best-ranked candidate, else
        another candidate, with why the better-ranked ones were not taken."""
        cfg, ctx = self.config, attempts.ctx
        first = attempts.tried[0]
        status = PlanStatus.REFINED_NOMINAL if local == first else PlanStatus.OTHER_CANDIDATE
        if local != first:
            ctx.reasons.append(f"nominal_rejected:{attempts.failures[first]}")
        if local in attempts.stopping_past_horizon:
            ctx.reasons.append(STOP_PAST_HORIZON)
        source = val.twin_of.get(int(val.candidate_index[local]))
        if source is not None:
            ctx.reasons.append(f"{TWIN_OF}{source}")
            if int(val.candidate_index[local]) == val.following_twin:
                ctx.reasons.append(FOLLOWING_TWIN)
        verdicts = candidate_verdicts(candidates, val, screening, scores, crossing, attempts.failures, selected=local)
        return handoff_from_plan(plan, status, tuple(ctx.reasons), int(val.candidate_index[local]), verdicts, ctx.finish(),
                                 cfg.dt, cfg.handoff_dt, cfg.handoff_horizon_s, self.vehicle.wheelbase)

    # ---- 6b the previous plan, then 7 ---------------------------------------------------------
    def _world(self, agents: PredictedAgents, agent_index: np.ndarray, road: RoadCheck) -> ScreenedWorld:
        """The validated agents at the fallback's screening times (the whole hand-off) and the road;
        agent_index: the caller's index of each."""
        tracks = agent_tracks(agents, self._fallback_times(), self.config.min_confidence, self.config.min_mode_prob)
        return ScreenedWorld(tracks, road, agent_index)

    def _stop_check(self, world: ScreenedWorld):
        def check(stop: Trajectory) -> StopCheck:
            # whether it collides, when and with what: no clearance (a near distance of 0 skips it)
            result = screen(stop.dense(self._fallback_times()), world.tracks, *self._screen_box, 0.0)
            if not result.collides[0]:
                return StopCheck(False)
            # screening names the validated agent (not the row of its mode): the caller's index of it
            agent = int(world.agent_index[result.hit_agent[0]]) if result.hit_agent[0] >= 0 else -1
            return StopCheck(True, float(result.first_collision_s[0]), agent)
        return check

    def _last_resort(self, ctx: TickContext, ego: EgoState, world: ScreenedWorld, verdicts: tuple,
                     previous: Trajectory | None, lane: np.ndarray | None, failsafe: FailSafe | None = None,
                     reserve: Callable[[], Trajectory | None] | None = None) -> Trajectory:
        """6b the previous plan, stitched and verified again; then the reserve (a hand-off of this
        tick's, or None); else 7 the stop."""
        def collides(dense: DenseTrajectories) -> bool:
            return bool(screen(dense, world.tracks, *self._screen_box, 0.0).collides[0])

        if previous is not None:
            mark = time.perf_counter()
            why = previous_problem(previous, ego, self.config, self.vehicle, collides, world.road,
                                   self._fallback_times())
            ctx.stage("previous_plan", mark)
            if why is None and failsafe is not None:
                why = failsafe.trajectory_problem(previous)
            if why is None:
                return extended(previous, self.config.handoff_horizon_s, self.config.handoff_dt, PlanStatus.PREVIOUS_PLAN,
                                tuple(ctx.reasons), ctx.finish(), self.vehicle, tuple(verdicts))
            ctx.reasons.append(f"previous_plan_rejected:{why}")
        kept = reserve() if reserve is not None else None
        if kept is not None:
            return kept
        return self.fallbacks.safe_stop(ego, tuple(ctx.reasons), verdicts, ctx.timings, lane, self._stop_check(world))

    def _fallback_times(self) -> np.ndarray:
        """A stop is checked over the whole hand-off, at the screening step."""
        return np.arange(int(round(self.config.handoff_horizon_s / self.config.dt)) + 1) * self.config.dt


def _percentile_90(values: list[float]) -> float:
    """np.percentile(values, 90) (linear between the nearest ranks) of a short list, in Python: numpy's
    call costs 0.2 ms, on every tick."""
    ordered = sorted(values)
    rank = 0.9 * (len(ordered) - 1)
    low = int(rank)
    high = min(low + 1, len(ordered) - 1)
    return ordered[low] + (rank - low) * (ordered[high] - ordered[low])


def _turned(inputs: tuple, angle: float) -> tuple:
    """(candidates, agents, boundaries, previous, lane) in a frame turned by -angle [rad] about the
    origin: every point and heading turned by +angle. Raises on inputs whose shapes are not
    theirs (the caller then plans them unturned, and validation refuses them)."""
    candidates, agents, boundaries, previous, lane = inputs
    c, s = np.cos(angle), np.sin(angle)
    turn = np.array([[c, s], [-s, c]])  # row vectors: p @ turn is p turned by +angle

    def points(p):
        p = np.asarray(p, float)
        if p.shape[-1] != 2:
            raise ValueError("not (..., 2) points")
        return p @ turn

    candidates = replace(candidates, waypoints=points(candidates.waypoints))
    if agents is not None and agents.count:
        boxes, futures = np.array(agents.boxes, float), np.array(agents.futures, float)
        boxes[:, :2], futures[..., :2] = points(boxes[:, :2]), points(futures[..., :2])
        boxes[:, 2] += angle
        futures[..., 2] += angle
        agents = replace(agents, boxes=boxes, futures=futures)
    if boundaries is not None:
        boundaries = replace(boundaries, points=points(boundaries.points),
                             lanes=tuple(points(line) for line in boundaries.lanes))
    if previous is not None:
        previous = previous.rotated(angle)
    if lane is not None:
        lane = points(lane)
    return candidates, agents, boundaries, previous, lane
