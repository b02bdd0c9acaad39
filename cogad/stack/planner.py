"""The planner that composes the network and the safety layer.

`NetworkPlanner.propose` runs the network on a batch of one and picks its plan under the inference
mode; `safe_handoff` turns a PlanOutput into the safety layer's inputs (cogad.stack.inputs), checks
the detections against the sensor's own occupancy and adds the agents read off it (a check
independent of the learned detector), and runs the layer; `NetworkPlanner.plan` is both. `SafePlan`
holds the raw network trajectory beside the hand-off, so that the two can be compared.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import torch

from cogad.intent_planner.sampling import InferenceMode
from cogad.model.backends import Network, load_network, network_device
from cogad.model.network import PlanOutput
from cogad.safety.handoff import Trajectory
from cogad.safety.config import SafetyConfig
from cogad.safety.pipeline import SafetyLayer
from cogad.safety.types import EgoState, PredictedAgents, RoadBoundaries
from cogad.sim.commands import ROUTE_POINT_DISTANCES_M
from cogad.sim.raster import BevSpec, widened
from cogad.sim.simulator import HIGHWAY_ENV_VEHICLE
from cogad.stack.inputs import to_safety_inputs
from cogad.stack.lane_following import LaneGraph
from cogad.stack.occupancy import (anchored, ego_arc_history, forecast_steps, lengthened, merged, occupancy_agents,
                                   supported, unseen_detections)
from cogad.stack.yielding import courteous_lane_changes, right_of_way_agents, yielding_agents

def screened_agents(predicted: PredictedAgents, raster: np.ndarray, spec: BevSpec, ego_speed: float,
                    sensor_occupancy: bool = True, lanes: LaneGraph | None = None,
                    ego_history: np.ndarray | None = None, horizon_s: float = 0.0,
                    ego_box: tuple[float, float] | None = None, route: np.ndarray | None = None) -> PredictedAgents:
    """What the safety layer screens. With sensor_occupancy (the default): the network's predicted
    agents that the raster's own occupancy supports (a detection over empty road is dropped), each
    moved onto the occupancy's measurement of its car (cogad.stack.occupancy.anchored; inside the
    raster, a detection that is not its blob's match is dropped), and the agents read straight off
    that occupancy, which the learned detector may have missed, forecast along the map's lanes
    where they are given (cogad.stack.lane_following), their velocities measured with the ego's own
    motion taken out (ego_history: its poses at the raster's history frames,
    cogad.stack.occupancy.blob_motions). horizon_s: how far ahead the layer screens (its hand-off
    horizon); the sensor's agents are forecast that far, the network's run on to it
    (cogad.stack.occupancy.lengthened). ego_box: the (length, width) the layer screens for the ego;
    given, the cars that would drive into it where it stands are forecast to stop short of it where
    they can (cogad.stack.yielding); with the route's lane centre too (route (P, 2) [m], from the
    ego on) and lanes that carry the map's priorities, the cars on a lane of lower priority than the
    ego's are forecast to stop short of its route where they can (the right of way,
    cogad.stack.yielding.right_of_way_agents); off junctions, with the route, a car's forecast change
    into the ego's lane ahead that MOBIL's safety criterion forbids is screened in its own lane
    (cogad.stack.yielding.courteous_lane_changes). At a junction (lanes that rank their right of way),
    a car the sensor sees whole is screened by its lane forecast alone, the network's detection of
    it dropped (cogad.stack.occupancy.unseen_detections). Without sensor_occupancy: the network's
    predicted agents as they are."""
    if not sensor_occupancy:
        return predicted
    predicted = lengthened(predicted, forecast_steps(horizon_s, predicted.dt))
    occupancy = occupancy_agents(raster, spec, ego_speed, predicted.futures.shape[2], predicted.dt, lanes, ego_history)
    confirmed = anchored(predicted.take(supported(predicted, raster, spec)), occupancy, spec, drop_unmatched=True)
    if lanes is not None and lanes.ranked:
        # a junction: the sensor's lane forecast drives each car it sees along every way the car may
        # take; the network's forecast of the same car adds ways that follow no lane and held the ego
        # back (40 held-out intersections: 0.695 -> 0.767 of the route). Elsewhere both stay: a lane
        # change, which only the network forecasts, is a highway's cut-in
        confirmed = unseen_detections(confirmed, occupancy, spec)
    agents = merged(confirmed, occupancy)
    if ego_box is None:
        return agents
    agents = yielding_agents(agents, *ego_box)
    if route is None:
        return agents
    if lanes is not None and not lanes.ranked:  # off junctions: lane changes keep MOBIL's safety criterion
        agents = courteous_lane_changes(agents, route, ego_speed, ego_box[0], lanes)
    return right_of_way_agents(agents, lanes, route, *ego_box)


@dataclass(frozen=True)
class Proposal:
    """The network's own plan: raw (T, 2) [m] under the inference mode, with its intent and mode;
    output: the whole PlanOutput (batch of one); network_s: the forward pass and selection [s]."""

    raw: np.ndarray
    intent: int
    mode: int
    output: PlanOutput
    network_s: float


@dataclass(frozen=True)
class SafeTick:
    """What the safety layer made of one PlanOutput: the hand-off, the agents it screened, and the
    time spent turning the network's output into its inputs [s]."""

    handoff: Trajectory
    agents: PredictedAgents
    inputs_s: float


def safe_handoff(safety: SafetyLayer, out: PlanOutput, raster: np.ndarray, ego: EgoState, spec: BevSpec,
                 sensor_occupancy: bool = True, index: int = 0, boundaries: RoadBoundaries | None = None,
                 agents: PredictedAgents | None = None, previous: Trajectory | None = None,
                 lane: np.ndarray | None = None, deadline: float | None = None,
                 lanes: LaneGraph | None = None, ego_history: np.ndarray | None = None,
                 sensor: tuple[np.ndarray, BevSpec] | None = None) -> SafeTick:
    """Sample `index` of a PlanOutput through the safety layer. agents: screen these (e.g. the
    simulator's ground truth, for diagnosis) instead of the network's predictions and the sensor
    occupancy; previous, lane: see SafetyLayer.plan; lanes: the map's lanes, along which the sensor's
    agents are forecast, and ego_history: the ego's poses at the raster's history frames, with which
    their motion is told from the ego's (odometry; None: the arc of the ego's speed and curvature now;
    both screened_agents); deadline: time.perf_counter() by which the
    layer is to be done, when it has a wall-clock budget (its budget is then the lesser of its own
    and what is left until the deadline); sensor: (raster, spec) of the safety layer's own sensor,
    a wider view than the network's raster of the same frames (SENSOR_LATERAL_M), which the sensor's
    agents are read off and the detections checked against (None: the network's raster, spec)."""
    mark = time.perf_counter()
    candidates, predicted = to_safety_inputs(out, index)
    if agents is None:
        if ego_history is None:
            ego_history = ego_arc_history(spec.history_s, ego.speed, ego.speed * ego.curvature)
        seen, seen_spec = (raster, spec) if sensor is None else sensor
        agents = screened_agents(predicted, seen, seen_spec, ego.speed, sensor_occupancy, lanes, ego_history,
                                 safety.config.handoff_horizon_s, safety.screen_box, lane)
    now = time.perf_counter()
    inputs_s = now - mark
    budget = None
    if deadline is not None and safety.config.time_budget_s > 0:
        budget = min(safety.config.time_budget_s, deadline - now)
    return SafeTick(safety.plan(candidates, ego, agents, boundaries, previous, lane, budget), agents, inputs_s)


@dataclass(frozen=True)
class SafePlan:
    """raw: the network's trajectory under the inference mode (T, 2) [m], with its intent and mode;
    handoff: the safety layer's result, its timings_s including the network's ("network") and the
    input conversion's ("safety_inputs"); output: the network's whole PlanOutput (batch of one)."""

    raw: np.ndarray
    intent: int
    mode: int
    handoff: Trajectory
    network_s: float
    output: PlanOutput


# The one car of every entry point (plan, open loop, closed loop, demo, benchmarks): highway-env's,
# which the data were driven with and the closed loop drives, braking at most at its 5 m/s^2.
STACK_VEHICLE = HIGHWAY_ENV_VEHICLE
# highway-env judges a car on the road while its centre is on a lane, and its roundabouts bring its
# own expert's footprint up to 0.76 m over painted edges (the island corners at entries and exits,
# which the lane centres pass within 0.1-0.4 m): the stack checks the road by the centre, the rule
# the benchmark judges, not by the whole footprint. The "lane" rule, which also keeps the centre on
# the lane highway-env would judge it by (the simulator's boundaries carry the lanes), kept the ego
# on the road at the two roundabout entries where the centre rule let it off (2 000 180 and 236),
# left it at two others (203 and 220), and scored lower: roundabouts 83.4 against 85.4 over 80
# held-out episodes, merges 93.7 against 93.9 (docs/benchmarks.md, "The lane rule")
STACK_ROAD_CHECK = "centre"
# the six likeliest candidates are also tried along the route lane (cogad.safety.lane_twins): the
# network's right and left turns cut junction corners by metres where its speed is sound
STACK_LANE_TWINS = 6
# the following twin (the likeliest candidate along the route lane at the speed that follows the
# lane's leader, cogad.safety.lane_twins.following_twin) stays off: in a run of 50 held-out episodes it
# helped merges (87 -> 88, and 93 -> 95 for constant velocity through the layer) and cost
# roundabouts (86 -> 78, 81 -> 78) and intersections, where constant velocity through the layer left
# the road in two turns it had kept to without it (docs/benchmarks.md)
STACK_FOLLOWING_TWIN = False


# The safety layer's own sensor sees farther to the sides than the network's raster: a roundabout's
# ring traffic at 14-17 m/s crosses the ego's entry from beyond the raster's 24 m, and entered it
# 1.5-1.7 s before the crash in three traced roundabout collisions: the ego, half-way into the
# entry, braked for the car it now saw and stopped in its path. 36 m shows such a car about 2.4 s
# before it reaches the entry. 48 m held the ego at the entries for cars on the other approach
# roads, whose lane forecasts branch into the ring: over 80 held-out roundabouts, 12 collisions at
# 24 m, 6 at 48 m with 0.82 of the route (0.87 at 24 m), 7 at 36 m with 0.87. On 40 roundabouts
# that nothing was chosen on it scored lower (87.7 against 92.0); intersections complete more of
# their route on all six ranges measured (docs/benchmarks.md, "The safety layer's sensor"). A car's
# lidar and radar reach beyond what a planning network's BEV crops
SENSOR_LATERAL_M = 36.0


def safety_sensor_spec(network_spec: BevSpec) -> BevSpec:
    """The safety layer's sensor raster for a network that reads network_spec: the same raster
    widened to SENSOR_LATERAL_M each side (cogad.sim.raster.widened)."""
    return widened(network_spec, SENSOR_LATERAL_M)


# A tick of the 10 Hz loop, and what of it the safety layer's budget leaves for the attempt under way
# when the budget runs out, the stop after it and the controller: the layer is done by TICK_S less
# TICK_MARGIN_S after the tick started, whatever the network took (measured by `cogad bench stack`,
# docs/benchmarks.md)
TICK_S = 0.1
TICK_MARGIN_S = 0.015


def stack_safety_layer(time_budget_s: float = SafetyConfig().time_budget_s) -> SafetyLayer:
    """The safety layer for STACK_VEHICLE on highway-env's roads (time_budget_s 0: no wall-clock
    budget, reproducible)."""
    return SafetyLayer(STACK_VEHICLE, SafetyConfig(time_budget_s=time_budget_s, road_check=STACK_ROAD_CHECK,
                                                   lane_twins=STACK_LANE_TWINS, following_twin=STACK_FOLLOWING_TWIN))


def ego_motion(ego: EgoState) -> tuple[float, float, float]:
    """The CAN-bus signals (speed m/s, acceleration m/s^2, yaw rate rad/s) of an EgoState, in the
    order of the dataset's ego_state."""
    return (float(ego.speed), float(ego.accel), float(ego.curvature * ego.speed))


class NetworkPlanner:
    """The network plus the safety layer, set up once, called once per tick."""

    def __init__(self, model: Network, safety: SafetyLayer | None = None, inference_mode: str = "deterministic",
                 temperature: float = 1.0, seed: int = 0, sensor_occupancy: bool = True,
                 bev_spec: BevSpec | None = None, tick_s: float | None = TICK_S):
        """model: the CogAD module (on any device) or its ONNX export (cogad.model.backends);
        bev_spec: the geometry of the rasters it will be given (default: the one the network reads);
        tick_s: the control loop's tick, whose deadline (tick_s - TICK_MARGIN_S after plan() starts)
        bounds the safety layer's budget when it has one; None: no deadline (a one-shot plan, whose
        layer keeps the budget it was given)."""
        bev_spec = model.config.bev_spec() if bev_spec is None else bev_spec
        model.config.check_against(bev_spec)
        self.model = model.eval() if isinstance(model, torch.nn.Module) else model
        self.device = network_device(model)
        self.sensor_occupancy, self.bev_spec, self.tick_s = sensor_occupancy, bev_spec, tick_s
        self.safety = safety or stack_safety_layer()
        self.mode = InferenceMode(inference_mode)
        self.temperature = temperature
        self.seed = seed
        self.generator = torch.Generator().manual_seed(seed)
        # the first forward pass allocates and picks kernels (~1 s); pay it here, not in the first tick
        c = self.model.config
        self.network(np.zeros((c.raster_channels, *c.raster_hw), np.float32), 2, EgoState(speed=10.0),
                     np.array([[d, 0.0] for d in ROUTE_POINT_DISTANCES_M]))

    def reset(self) -> None:
        """A fresh start (a new episode): the sampling generator reseeded, the safety layer's warm
        starts forgotten."""
        self.generator = torch.Generator().manual_seed(self.seed)
        self.safety.reset()

    @classmethod
    def from_checkpoint(cls, source: str | Path, device: str = "auto", **kwargs) -> "NetworkPlanner":
        """source: a checkpoint folder, or an .onnx export to run through onnxruntime; device:
        cogad.model.backends.resolve_device's names."""
        return cls(load_network(source, device), **kwargs)

    @torch.no_grad()
    def network(self, raster: np.ndarray, command: int, ego: EgoState,
                route_points: np.ndarray | None = None) -> PlanOutput:
        """raster (C, H, W) bool or float -> PlanOutput of a batch of one. The ego's motion reaches
        the network only when it was trained with the ego-motion option, the route points (K, 2) [m]
        (cogad.sim.commands.ROUTE_POINT_DISTANCES_M ahead along the route, ego frame) only when it was
        trained with the route-points option, which needs them."""
        config = self.model.config
        x = torch.as_tensor(np.asarray(raster, dtype=np.float32))[None].to(self.device)
        cmd = torch.tensor([int(command)], device=self.device)
        motion = (torch.tensor([ego_motion(ego)], dtype=torch.float32, device=self.device)
                  if config.ego_motion_input else None)
        # points the network does not read are dropped here; the network itself refuses their absence
        route = (torch.as_tensor(np.asarray(route_points, dtype=np.float32))[None].to(self.device)
                 if config.route_points_input and route_points is not None else None)
        out = self.model(x, cmd, motion, route)
        return out if self.device.type == "cpu" else out.to("cpu")

    def propose(self, raster: np.ndarray, command: int, ego: EgoState,
                route_points: np.ndarray | None = None) -> Proposal:
        """The network alone: its output and its plan under the inference mode (route_points: see
        network)."""
        start = time.perf_counter()
        out = self.network(raster, command, ego, route_points)
        intent, mode, traj = out.select(self.mode, self.temperature, self.generator)
        return Proposal(traj[0].numpy().astype(float), int(intent[0]), int(mode[0]), out, time.perf_counter() - start)

    def plan(self, raster: np.ndarray, command: int, ego: EgoState, boundaries: RoadBoundaries | None = None,
             agents: PredictedAgents | None = None, previous: Trajectory | None = None,
             lane: np.ndarray | None = None, lanes: LaneGraph | None = None,
             ego_history: np.ndarray | None = None, route_points: np.ndarray | None = None,
             sensor: tuple[np.ndarray, BevSpec] | None = None) -> SafePlan:
        """One tick: propose, then safe_handoff (see there for agents, previous, lane, lanes,
        ego_history and sensor; network for route_points). Where the safety layer has a wall-clock budget, the tick is held to tick_s: the
        layer's budget is what the network and the input conversion left of tick_s - TICK_MARGIN_S,
        at most its own."""
        deadline = None if self.tick_s is None else time.perf_counter() + self.tick_s - TICK_MARGIN_S
        proposal = self.propose(raster, command, ego, route_points)
        tick = safe_handoff(self.safety, proposal.output, raster, ego, self.bev_spec, self.sensor_occupancy,
                            boundaries=boundaries, agents=agents, previous=previous, lane=lane, deadline=deadline,
                            lanes=lanes, ego_history=ego_history, sensor=sensor)
        timings = {**tick.handoff.timings_s, "network": proposal.network_s, "safety_inputs": tick.inputs_s}
        handoff = replace(tick.handoff, timings_s=timings)
        return SafePlan(proposal.raw, proposal.intent, proposal.mode, handoff, proposal.network_s, proposal.output)
