"""Interchangeable planners behind one Planner protocol (the nuPlan habit): set up once, then one
call per tick from an Observation to a PlannerStep.

  expert             highway-env's IDM/MOBIL vehicle, the data's teacher (it drives itself)
  constant-velocity  lane keeping on the route's lane centre at the speed it was handed the car at
  cogad-raw          the network's trajectory under the inference mode, only densified for tracking
  cogad-safe         the network followed by the safety layer (screening the network's own predicted
                     agents, or the simulator's ground truth with truth_agents=True, for diagnosis)
  constant-velocity-safe  the constant-velocity path as the one candidate of the same safety layer,
                     screened against the agents read off the raster's occupancy (no network at
                     all): what the layer does for a planner that is not ours
  expert-safe        likewise with the expert's own plan (a rollout of its IDM/MOBIL from the ego's
                     state) as the candidate

PLANNERS lists them once, by name, with what builds each from an episode's settings.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field, replace
from typing import Callable, Protocol

import numpy as np

from cogad.evaluation.closed_loop.controller import TrackedPath
from cogad.safety.geometry import arc_length, straight_on
from cogad.safety.handoff import Trajectory
from cogad.sim.raster import BevSpec
from cogad.sim.simulator import Observation
from cogad.safety.pipeline import SafetyLayer
from cogad.safety.types import Candidates, PredictedAgents
from cogad.model.network import PlanOutput
from cogad.stack.inputs import PLAN_DT_S, densify_plan
from cogad.stack.lane_following import LaneGraph
from cogad.stack.planner import NetworkPlanner, safety_sensor_spec, screened_agents, stack_safety_layer

HANDOFF_DT = 0.05
HANDOFF_S = 5.0


@dataclass(frozen=True)
class PlannerStep:
    """path: what the controller tracks (None when the planner drives the simulator itself); raw: the
    network's own plan (T, 2) where there is one; status and reasons of the safety layer; timings_s;
    handoff: the safety layer's Trajectory, for the planners behind it; output: the network's
    PlanOutput, for the network planners (the hand-off log draws its detected agents)."""

    path: TrackedPath | None
    raw: np.ndarray | None = None
    status: str = ""
    reasons: tuple[str, ...] = ()
    timings_s: dict = field(default_factory=dict)
    handoff: Trajectory | None = None
    output: PlanOutput | None = None


class Planner(Protocol):
    """What the closed loop drives with. name: as listed in PLANNERS; drives_itself: the simulator's
    own expert moves the ego (no path to track); bev_spec: the raster geometry it reads (the
    simulator renders that one); sensor_spec: the raster its safety layer's own sensor reads, where
    it has a safety layer (the simulator renders it too, as Observation.sensor_raster), else None."""

    name: str
    drives_itself: bool
    bev_spec: BevSpec
    sensor_spec: BevSpec | None

    def plan(self, obs: Observation) -> PlannerStep:
        """One tick: the path to track from this observation."""
        ...


def _sensor_view(obs: Observation, bev_spec: BevSpec) -> tuple[np.ndarray, BevSpec]:
    """(raster, spec) that the safety layer's sensor reads: the observation's sensor raster where the
    simulator rendered one, else the network's raster (bev_spec)."""
    if obs.sensor_raster is None or obs.sensor_spec is None:
        return obs.raster, bev_spec
    return obs.sensor_raster, obs.sensor_spec


def map_lanes(obs: Observation) -> LaneGraph:
    """The map's lanes of an observation, with their right of way."""
    return LaneGraph.from_centrelines(obs.lanes, obs.lane_priorities)


def _extend(t: np.ndarray, x: np.ndarray, y: np.ndarray, speed: np.ndarray) -> TrackedPath:
    """Continue a path straight along its last heading at its last speed up to HANDOFF_S."""
    if t[-1] < HANDOFF_S:
        heading = np.arctan2(y[-1] - y[-2], x[-1] - x[-2]) if len(x) > 1 and np.hypot(x[-1] - x[-2], y[-1] - y[-2]) > 1e-6 else 0.0
        extra = np.arange(t[-1] + HANDOFF_DT, HANDOFF_S + 1e-9, HANDOFF_DT)
        beyond = straight_on(np.array([x[-1], y[-1]]), np.array([np.cos(heading), np.sin(heading)]), speed[-1] * (extra - t[-1]))
        t = np.r_[t, extra]
        x = np.r_[x, beyond[:, 0]]
        y = np.r_[y, beyond[:, 1]]
        speed = np.r_[speed, np.full(len(extra), speed[-1])]
    accel = np.gradient(speed, t) if len(t) > 1 else np.zeros_like(t)
    return TrackedPath(t, x, y, speed, accel)


class ExpertPlanner:
    name = "expert"
    bev_spec = BevSpec()  # it reads no raster; the default one is rendered
    sensor_spec = None
    drives_itself = True

    def plan(self, obs: Observation) -> PlannerStep:
        return PlannerStep(None, status="expert")


# how a constant-velocity planner below its set speed (after a stop the safety layer made) gets back
# to it: the comfortable acceleration of the comfort bounds
RESUME_ACCEL = 1.5


class _SetSpeed:
    """A constant-velocity planner's set speed: the speed it was handed the car at, kept. Raw, it
    drives at that speed throughout; behind the safety layer, which may slow it or stop it, it
    plans from the measured speed back up to the set speed at RESUME_ACCEL (a planner that took the
    measured speed as its constant would stay stopped after the first stop)."""

    def __init__(self):
        self.speed: float | None = None

    def speeds(self, obs: Observation, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(distance (len(t),) [m], speed (len(t),) [m/s]) at times t from now."""
        if self.speed is None:
            self.speed = float(obs.ego.speed)
        v0 = float(obs.ego.speed)
        cruise = max(self.speed, v0)  # above the set speed it keeps what it has
        ramp = (cruise - v0) / RESUME_ACCEL  # seconds to the set speed
        v = np.where(t < ramp, v0 + RESUME_ACCEL * t, cruise)
        s = np.where(t < ramp, v0 * t + 0.5 * RESUME_ACCEL * t ** 2,
                     v0 * ramp + 0.5 * RESUME_ACCEL * ramp ** 2 + cruise * (t - ramp))
        return s, v


def lane_keeping_path(obs: Observation, s: np.ndarray) -> np.ndarray:
    """(len(s), 2) [m]: the points at distances s along the route's lane centre."""
    line = obs.centreline
    arc = arc_length(line)
    s = np.minimum(s, arc[-1])
    return np.stack([np.interp(s, arc, line[:, 0]), np.interp(s, arc, line[:, 1])], -1)


class ConstantVelocityPlanner:
    name = "constant-velocity"
    bev_spec = BevSpec()  # it reads no raster; the default one is rendered
    sensor_spec = None
    drives_itself = False

    def __init__(self):
        self.set_speed = _SetSpeed()

    def plan(self, obs: Observation) -> PlannerStep:
        start = time.perf_counter()
        t = np.arange(0.0, HANDOFF_S + 1e-9, HANDOFF_DT)
        s, v = self.set_speed.speeds(obs, t)
        xy = lane_keeping_path(obs, s)
        path = TrackedPath(t, xy[:, 0], xy[:, 1], v, np.gradient(v, t))
        return PlannerStep(path, status="lane_keeping", timings_s={"planner": time.perf_counter() - start})


class _HandoffMemory:
    """The last hand-off, carried into each tick by odometry (the safety layer follows it again when
    no new candidate passes)."""

    def __init__(self):
        self._last: tuple[Trajectory, Observation] | None = None

    def previous(self, obs: Observation) -> Trajectory | None:
        """The last hand-off seen from this tick: the ego's motion since then, in the last frame."""
        if self._last is None:
            return None
        handoff, then = self._last
        dx, dy = obs.pose.x - then.pose.x, obs.pose.y - then.pose.y
        c, s = np.cos(then.pose.yaw), np.sin(then.pose.yaw)
        return handoff.moved(c * dx + s * dy, -s * dx + c * dy, obs.pose.yaw - then.pose.yaw, obs.time_s - then.time_s)

    def step(self, handoff: Trajectory, obs: Observation, raw: np.ndarray | None = None,
             output: PlanOutput | None = None) -> PlannerStep:
        self._last = (handoff, obs)
        path = TrackedPath(handoff.t, handoff.x, handoff.y, handoff.speed, handoff.accel)
        return PlannerStep(path, raw, handoff.status.value, handoff.reasons, dict(handoff.timings_s), handoff, output)


class SafetyFilteredPlanner:
    """Another planner's 3 s path (its 0.5 s waypoints) as the one candidate of the safety layer, with
    the road boundaries, the lane and the stitched last hand-off, as cogad-safe has them. These
    planners have no perception of their own, so the layer screens the agents read off the raster's
    occupancy (cogad.stack.occupancy), the part of cogad-safe's screening that needs no network.
    Subclasses say whose path: `waypoints(obs)` -> (6, 2) [m]."""

    name = ""
    bev_spec = BevSpec()
    sensor_spec = safety_sensor_spec(BevSpec())
    drives_itself = False

    def __init__(self, safety: SafetyLayer):
        self.safety = safety
        self.memory = _HandoffMemory()

    def waypoints(self, obs: Observation) -> np.ndarray:
        raise NotImplementedError

    def plan(self, obs: Observation) -> PlannerStep:
        start = time.perf_counter()
        waypoints = self.waypoints(obs)
        candidates = Candidates(waypoints[None], np.ones(1), np.zeros(1, int), np.zeros(1, int), PLAN_DT_S)
        # the sensor's agents as the network planners screen them, with no detections of a network
        raster, spec = _sensor_view(obs, self.bev_spec)
        agents = screened_agents(PredictedAgents.empty(dt=PLAN_DT_S), raster, spec, obs.ego.speed,
                                 lanes=map_lanes(obs), ego_history=obs.ego_history,
                                 horizon_s=self.safety.config.handoff_horizon_s, ego_box=self.safety.screen_box,
                                 route=obs.centreline)
        mark = time.perf_counter()
        handoff = self.safety.plan(candidates, obs.ego, agents, obs.boundaries, self.memory.previous(obs), obs.centreline)
        timings = dict(handoff.timings_s, safety_inputs=mark - start)
        return self.memory.step(replace(handoff, timings_s=timings), obs, waypoints)


class ConstantVelocitySafePlanner(SafetyFilteredPlanner):
    """The constant-velocity lane keeper through the safety layer."""

    name = "constant-velocity-safe"

    def __init__(self, safety: SafetyLayer):
        super().__init__(safety)
        self.set_speed = _SetSpeed()

    def waypoints(self, obs: Observation) -> np.ndarray:
        return lane_keeping_path(obs, self.set_speed.speeds(obs, np.arange(1, 7) * PLAN_DT_S)[0])


class ExpertSafePlanner(SafetyFilteredPlanner):
    """The expert through the safety layer: each tick, its own plan from the ego's state (a rollout of
    highway-env's IDM/MOBIL on a copy of the road, Observation.expert_plan) is the candidate. The
    rollout is the expert's intention, which the real expert does not state; it costs about 100 ms a
    tick, so this planner is for evaluation, not for latency."""

    name = "expert-safe"

    def waypoints(self, obs: Observation) -> np.ndarray:
        if obs.expert_plan is None:
            raise ValueError("expert-safe needs Observation.expert_plan (the simulator's expert rollout)")
        return obs.expert_plan()


class CogadRawPlanner:
    """The network's plan, densified from the current state (cubic spline, as the safety layer's step 2)
    and continued at its final speed; nothing else is done to it."""

    name = "cogad-raw"
    drives_itself = False
    sensor_spec = None

    def __init__(self, network: NetworkPlanner):
        self.bev_spec = network.bev_spec
        self.network = network

    def plan(self, obs: Observation) -> PlannerStep:
        start = time.perf_counter()
        proposal = self.network.propose(obs.raster, obs.command, obs.ego, obs.route_points)
        dense = densify_plan(proposal.raw, obs.ego.speed, HANDOFF_DT)
        path = _extend(dense.t, dense.xy[0, :, 0], dense.xy[0, :, 1], np.maximum(dense.speed[0], 0.0))
        return PlannerStep(path, proposal.raw, "raw",
                           timings_s={"network": proposal.network_s, "planner": time.perf_counter() - start},
                           output=proposal.output)


class CogadSafePlanner:
    """The network and the safety layer, with the map's road boundaries and the route's lane (where
    a fallback stops), and the last hand-off carried into each tick by odometry (the layer follows
    it again when no new candidate passes)."""

    name = "cogad-safe"
    drives_itself = False

    def __init__(self, network: NetworkPlanner, truth_agents: bool = False, use_boundaries: bool = True):
        self.bev_spec = network.bev_spec
        self.sensor_spec = safety_sensor_spec(network.bev_spec)
        self.network = network
        self.truth_agents = truth_agents
        self.use_boundaries = use_boundaries
        self.memory = _HandoffMemory()

    def plan(self, obs: Observation) -> PlannerStep:
        result = self.network.plan(obs.raster, obs.command, obs.ego, obs.boundaries if self.use_boundaries else None,
                                   obs.truth_agents if self.truth_agents else None, self.memory.previous(obs),
                                   obs.centreline, map_lanes(obs), obs.ego_history,
                                   obs.route_points, _sensor_view(obs, self.bev_spec))
        return self.memory.step(result.handoff, obs, result.raw, result.output)


_NETWORK_CACHE: dict = {}


def network_planner(checkpoint: str, mode: str = "deterministic", time_budget_s: float = 0.0,
                    sensor_occupancy: bool = True, device: str = "cpu") -> NetworkPlanner:
    """The network and the safety layer for highway-env's car, one per process, built on first use
    and reset at each call, i.e. for each episode (so that an episode's result does not depend on
    which ran before it in the process)."""
    key = (checkpoint, mode, time_budget_s, sensor_occupancy, device)
    if key not in _NETWORK_CACHE:
        _NETWORK_CACHE[key] = NetworkPlanner.from_checkpoint(
            checkpoint, device, inference_mode=mode, sensor_occupancy=sensor_occupancy,
            safety=stack_safety_layer(time_budget_s))
    _NETWORK_CACHE[key].reset()
    return _NETWORK_CACHE[key]


def _network_builder(build: Callable[[NetworkPlanner, "object"], Planner], screens: bool):
    """A builder that hands the episode's network planner (cached per process) to the planner.
    screens: the planner runs the safety layer, so the episode's sensor-occupancy setting applies."""
    def from_spec(spec) -> Planner:
        sensor_occupancy = spec.sensor_occupancy if screens else True
        return build(network_planner(spec.checkpoint, spec.inference_mode, spec.time_budget_s, sensor_occupancy,
                                     spec.device), spec)
    return from_spec


# every closed-loop planner, once: name -> what builds it from an EpisodeSpec
PLANNER_BUILDERS: dict[str, Callable[..., Planner]] = {
    "expert": lambda spec: ExpertPlanner(),
    "constant-velocity": lambda spec: ConstantVelocityPlanner(),
    "constant-velocity-safe": lambda spec: ConstantVelocitySafePlanner(stack_safety_layer(spec.time_budget_s)),
    "expert-safe": lambda spec: ExpertSafePlanner(stack_safety_layer(spec.time_budget_s)),
    "cogad-raw": _network_builder(lambda network, spec: CogadRawPlanner(network), screens=False),
    "cogad-safe": _network_builder(lambda network, spec: CogadSafePlanner(network, truth_agents=spec.truth_agents),
                                   screens=True),
}
PLANNERS = tuple(PLANNER_BUILDERS)
