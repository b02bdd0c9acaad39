"""The simulator behind a small adapter, so that another simulator can be added without touching the
planners: `reset` builds a scene, `observe` returns what the planners see (a rendered BEV raster, the
route command, the ego state, and for diagnosis the ground truth), `step` applies one 0.1 s control.

HighwayEnvSimulator drives highway-env's road directly at 10 Hz, as the data engine does. The
scene's expert drives the first second (so that the raster has its history, as in the data); then,
unless the expert itself is the planner, a plain kinematic vehicle replaces it at the same state and
follows the controls it is given. highway-env's frame is mirrored (y to the right) once here.
"""
from __future__ import annotations

import copy
from collections import deque
from dataclasses import dataclass
from typing import Callable

import numpy as np

from cogad.safety.geometry import wrap_angle
from cogad.sim.frames import from_highway_env, world_to_ego
from cogad.sim.raster import BevRenderer, BevSpec, SensorFrame
from cogad.sim.road_map import MapClass, clip_polyline_runs, drivable_edges, extract_road_map
from cogad.sim.commands import Command, route_command, route_point, route_points
from cogad.sim.scenes import (FIRST_KEYFRAME_S, HIGHWAY_ENV_CAR_LENGTH_M, SIM_DT_S, ExpertVehicle,
                              highway_env_curvature, make_scene, scene_spec)
from cogad.safety.types import EgoState, PredictedAgents, RoadBoundaries, VehicleParams

MAX_STEERING = np.pi / 4  # highway-env's continuous-action range
# the hand-over to the planner waits, from FIRST_KEYFRAME_S, until the expert's steering is at most
# HANDOVER_MAX_STEERING [rad] and moved at most HANDOVER_MAX_STEERING_STEP in its last step, but no
# later than HANDOVER_LATEST_S [s]
HANDOVER_MAX_STEERING = 0.3
HANDOVER_MAX_STEERING_STEP = 0.05
HANDOVER_LATEST_S = 4.0
MAX_ACCEL = 5.0  # [m/s^2] highway-env's continuous-action range
# highway-env's car (5 x 2 m, its Vehicle.LENGTH and WIDTH), braking at most at MAX_ACCEL: an emergency
# stop planned harder would be longer than planned. It is a kinematic bicycle with its length as the
# wheelbase and its centre as the reference point: the centre slips off the heading, with
# sin(beta) = curvature * 2.5 m
HIGHWAY_ENV_VEHICLE = VehicleParams(length=HIGHWAY_ENV_CAR_LENGTH_M, width=2.0, emergency_brake=MAX_ACCEL, slip_arm_m=2.5)


def planning_steering(steering: float, vehicle: VehicleParams = HIGHWAY_ENV_VEHICLE) -> float:
    """highway-env's front-wheel angle [rad] as the angle of the safety layer's bicycle (curvature =
    tan(angle) / wheelbase) that drives the same curvature. The two bicycles differ: handed
    highway-env's own angle, the layer read a car holding 0.12 1/m on a right turn (0.58 rad) as
    one at 0.22 1/m, past its curvature limit, so that every refinement failed and the fallback,
    starting there, turned the car off the road at the turn's exit."""
    return float(np.arctan(vehicle.wheelbase * highway_env_curvature(steering)))


@dataclass(frozen=True)
class EgoPose:
    """Right-handed world pose and motion of the ego: x, y [m], yaw [rad], speed [m/s]."""

    x: float
    y: float
    yaw: float
    speed: float


@dataclass(frozen=True)
class Observation:
    """What a planner gets each tick, ego frame now. raster (C, H, W) bool; command Command; ego
    EgoState; truth_agents: the simulator's agents with constant-velocity futures (diagnosis only);
    boundaries: the road boundaries near the ego; centreline (K, 2) [m]: the route's lane centre ahead
    (what a lane-keeping baseline follows, and where a fallback stops); time_s since the episode
    start; pose: the ego's world pose (odometry, to carry a plan from one tick into the next);
    expert_plan: called, the expert's own plan from this state (its 0.5 s waypoints over 3 s, ego
    frame), for planners that filter the expert (costly: a rollout of the road); lanes: every lane's
    centre near the ego, each (P, 2) [m] in its direction of travel (the map's lanes, along which the
    sensor's agents are forecast: cogad.stack.lane_following); ego_history (H, 3) [x, y, yaw]: the
    ego's pose at each of the raster's history frames (oldest first), ego frame now (odometry, with
    which the sensor's agents' motion is told from the ego's own); route_points (K, 2) [m]: the
    route's lane centre at cogad.sim.commands.ROUTE_POINT_DISTANCES_M ahead, ego frame, as the data
    engine records them (what a network with the route-points option reads); lane_priorities: each
    lane's right of way, aligned with `lanes` (highway-env's lane priority: where two cars' paths
    cross, the one on the lower lane yields; cogad.stack.yielding.right_of_way_agents); sensor_raster
    (C, H', W') bool with sensor_spec: the occupancy the safety layer's own sensor reads, where the
    simulator was given a sensor_spec (a wider view than the network's raster: the safety layer
    screens what it shows, the network reads `raster`), else None."""

    raster: np.ndarray
    command: int
    ego: EgoState
    truth_agents: PredictedAgents
    boundaries: RoadBoundaries
    centreline: np.ndarray
    time_s: float
    pose: EgoPose
    expert_plan: Callable[[], np.ndarray] | None = None
    lanes: tuple[np.ndarray, ...] = ()
    ego_history: np.ndarray | None = None
    route_points: np.ndarray | None = None
    lane_priorities: tuple[int, ...] = ()
    sensor_raster: np.ndarray | None = None
    sensor_spec: BevSpec | None = None


class HighwayEnvSimulator:
    def __init__(self, scene: str, seed: int, density: float = 1.0, spec: BevSpec = BevSpec(),
                 expert_drives: bool = False, sensor_spec: BevSpec | None = None):
        """spec: the raster the planner's network reads; sensor_spec: a second raster for the safety
        layer's own sensor, rendered from the same frames (None: none)."""
        from highway_env.vehicle.kinematics import Vehicle

        self.scene, self.seed, self.spec, self.sensor_spec = scene, int(seed), spec, sensor_spec
        if sensor_spec is not None and sensor_spec.history_s != spec.history_s:
            raise ValueError(f"HighwayEnvSimulator: the sensor's history_s {sensor_spec.history_s} must be the "
                             f"network raster's {spec.history_s}: both are rendered from the same frames")
        self.scene_spec = scene_spec(scene)
        self.env, expert = make_scene(scene, seed, density)
        self.road = self.env.road
        self.route = list(expert.route) if getattr(expert, "route", None) else []
        self.time_s, self.step_index = 0.0, 0
        self.history: deque[SensorFrame] = deque(maxlen=len(spec.history_s))
        reach = self.scene_spec.duration_s * 40.0 + 100.0
        x0, y0 = expert.position
        self.road_map = extract_road_map(self.road, (x0 - reach, y0 - reach, x0 + reach, y0 + reach))
        self.renderer = BevRenderer(spec, self.road_map)
        self.sensor_renderer = None if sensor_spec is None else BevRenderer(sensor_spec, self.road_map)
        # the map's lanes and edges are cut to what either raster can reach
        self._reach_m = max(spec.radius, 0.0 if sensor_spec is None else sensor_spec.radius)
        self._edges = drivable_edges(self.road_map)  # the safety layer's boundaries: static, cut once
        self._centrelines = [line for line, kind in zip(self.road_map.lines, self.road_map.line_classes)
                             if kind == MapClass.CENTRELINE]
        self._centreline_priorities = self.road_map.centreline_priorities or (0,) * len(self._centrelines)
        self._centreline_widths = self.road_map.centreline_widths
        self.ego = expert
        self._expert = expert  # its route and settings, for the expert's rollouts
        self._record()
        while self.time_s < FIRST_KEYFRAME_S - 1e-9:  # the expert drives the first second
            self._advance()
        # The planner takes over once the expert steers steadily: highway-env's own lateral controller
        # starts a lane change with a steering spike (0.4-0.5 rad for a step or two, yaw rates near
        # 2 rad/s), and a planner handed the car in one starts from a swerve it did not make. The
        # expert's own steering (ExpertVehicle) ramps instead and rarely waits here; an ego that keeps
        # highway-env's controller still does. The car it gets keeps the expert's last controls, so
        # that it moves on as the expert was moving and the measured yaw rate is the one it has (a
        # steady turn in a roundabout included).
        previous = self._expert_steering(expert)
        while self.time_s < HANDOVER_LATEST_S - 1e-9:
            steering = self._expert_steering(expert)
            if abs(steering) <= HANDOVER_MAX_STEERING and abs(steering - previous) <= HANDOVER_MAX_STEERING_STEP:
                break
            previous = steering
            self._advance()
        handover_steering = None
        if not expert_drives:
            ego = Vehicle(self.road, np.array(expert.position, float), float(expert.heading), float(expert.speed))
            last = dict(getattr(expert, "action", None) or {})
            ego.action = {"acceleration": float(last.get("acceleration", 0.0)),
                          "steering": float(np.clip(last.get("steering", 0.0), -MAX_STEERING, MAX_STEERING))}
            handover_steering = -ego.action["steering"]  # highway-env steers toward its +y, our right
            self.road.vehicles[self.road.vehicles.index(expert)] = ego
            self.env.controlled_vehicles = [ego]
            self.ego = ego
        self.start_time_s = self.time_s
        self._last_speed = float(self.ego.speed)
        self._accel = 0.0
        self._steering: float | None = handover_steering  # the last steering applied (None: the expert's own)

    # ---- state -------------------------------------------------------------------------------
    @staticmethod
    def _expert_steering(expert) -> float:
        """The expert's last steering command [rad] (highway-env's sign)."""
        return float((getattr(expert, "action", None) or {}).get("steering", 0.0))

    def pose(self) -> EgoPose:
        xy, yaw = from_highway_env(np.asarray(self.ego.position, float), float(self.ego.heading))
        return EgoPose(float(xy[0]), float(xy[1]), float(yaw), float(self.ego.speed))

    @property
    def crashed(self) -> bool:
        return bool(self.ego.crashed)

    @property
    def off_road(self) -> bool:
        return not bool(self.ego.on_road)

    @property
    def done(self) -> bool:
        return self.time_s >= self.scene_spec.duration_s - 1e-9

    def others(self) -> list:
        return [v for v in self.road.vehicles if v is not self.ego] + list(self.road.objects)

    def _frame(self) -> SensorFrame:
        pose = self.pose()
        boxes = []
        for user in self.others():
            xy, yaw = from_highway_env(np.asarray(user.position, float), float(user.heading))
            boxes.append([xy[0], xy[1], yaw, float(user.LENGTH), float(user.WIDTH)])
        return SensorFrame(np.array([pose.x, pose.y]), pose.yaw, np.array(boxes, float).reshape(-1, 5))

    def _record(self) -> None:
        self.history.append(self._frame())

    def _advance(self) -> None:
        self.road.act()
        self.road.step(SIM_DT_S)
        self.step_index += 1
        self.time_s = self.step_index * SIM_DT_S
        if self.scene_spec.on_step is not None:
            self.scene_spec.on_step(self.env, self.step_index)
        self._record()

    # ---- the adapter's interface --------------------------------------------------------------
    def observe(self) -> Observation:
        frames = list(self.history)
        while len(frames) < len(self.spec.history_s):
            frames.insert(0, frames[0])
        raster = self.renderer.render(frames)
        pose = self.pose()
        yaw_rate = 0.0
        if len(frames) >= 2:
            yaw_rate = float(wrap_angle(frames[-1].ego_yaw - frames[-2].ego_yaw)) / SIM_DT_S
        ego = EgoState.from_yaw_rate(max(pose.speed, 0.0), self._accel, yaw_rate, (
            None if self._steering is None else planning_steering(self._steering)))
        now = frames[-1]
        ego_history = np.array([[*world_to_ego(f.ego_xy[None], now.ego_xy, now.ego_yaw)[0],
                                 wrap_angle(f.ego_yaw - now.ego_yaw)] for f in frames])
        # every lane's centre near the ego (the parts within the BEV's reach), in its direction of
        # travel, and each one's right of way (the map's lane priority)
        runs, owners = self._near_runs(self._centrelines, with_owners=True)
        lanes, priorities = tuple(runs), tuple(self._centreline_priorities[i] for i in owners)
        return Observation(raster, int(self.command()), ego, self.truth_agents(), self.boundaries((runs, owners)),
                           self.centreline(),
                           self.time_s, pose, self.expert_rollout, lanes, ego_history,
                           world_to_ego(route_points(self.ego, self.route), np.array([pose.x, pose.y]), pose.yaw),
                           priorities, None if self.sensor_renderer is None else self.sensor_renderer.render(frames),
                           self.sensor_spec)

    def expert_rollout(self, steps: int = 6, dt: float = 0.5) -> np.ndarray:
        """(steps, 2) [m] ego frame: where the expert would drive from the ego's state now, at dt
        steps. The road is copied, the ego in the copy replaced by an IDM/MOBIL vehicle with the
        expert's route, settings and steering (ExpertVehicle), and the copy driven forward (the
        other road users by their own models, as they will move)."""
        k = self.road.vehicles.index(self.ego)
        road = copy.deepcopy(self.road)
        ego = road.vehicles[k]
        shadow = ExpertVehicle(road, np.array(ego.position, float), heading=float(ego.heading), speed=float(ego.speed),
                               target_lane_index=ego.lane_index, route=list(self.route) or None)
        shadow.action = dict(getattr(ego, "action", None) or {})  # its yaw rate goes on from the car's
        for name in ("target_speed", "DISTANCE_WANTED", "TIME_WANTED", "COMFORT_ACC_MAX", "COMFORT_ACC_MIN"):
            if hasattr(self._expert, name):
                setattr(shadow, name, getattr(self._expert, name))
        road.vehicles[k] = shadow
        substeps = int(round(dt / SIM_DT_S))
        points = []
        for step in range(steps * substeps):
            road.act()
            road.step(SIM_DT_S)
            if (step + 1) % substeps == 0:
                points.append(np.array(shadow.position, float))
        pose = self.pose()
        return world_to_ego(from_highway_env(np.array(points)), np.array([pose.x, pose.y]), pose.yaw)

    def centreline(self, length: float = 80.0, spacing: float = 2.0) -> np.ndarray:
        """(K, 2) points of the route's lane centre from the ego onward, ego frame."""
        pose = self.pose()
        pts = np.array([route_point(self.ego, self.route, d) for d in np.arange(0.0, length + 1e-9, spacing)])
        return world_to_ego(from_highway_env(pts), np.array([pose.x, pose.y]), pose.yaw)

    def command(self) -> Command:
        """The route command (cogad.sim.commands.route_command), as the data engine records it."""
        return route_command(self.ego, self.route)

    def truth_agents(self, steps: int = 6, dt: float = 0.5) -> PredictedAgents:
        """The other road users in the ego frame, with constant-velocity futures (one mode)."""
        pose = self.pose()
        origin = np.array([pose.x, pose.y])
        boxes, futures = [], []
        t = np.arange(1, steps + 1) * dt
        for user in self.others():
            xy, yaw = from_highway_env(np.asarray(user.position, float), float(user.heading))
            local = world_to_ego(xy[None], origin, pose.yaw)[0]
            rel_yaw = float(wrap_angle(yaw - pose.yaw))
            if np.hypot(*local) > self._reach_m + 30:
                continue
            speed = float(getattr(user, "speed", 0.0))
            path = local[None] + speed * t[:, None] * np.array([np.cos(rel_yaw), np.sin(rel_yaw)])
            boxes.append([local[0], local[1], rel_yaw, float(user.LENGTH), float(user.WIDTH)])
            futures.append(np.c_[path, np.full(steps, rel_yaw)][None])
        if not boxes:
            return PredictedAgents.empty(1, steps, dt)
        a = len(boxes)
        return PredictedAgents(np.array(boxes), np.ones(a), np.zeros(a, int), np.array(futures), np.ones((a, 1)), dt)

    def _near_runs(self, lines, with_owners: bool = False):
        """The runs of each world-frame polyline within the BEV's reach of the ego (points that are
        no number, such as an edge's gaps, lie outside it), each in the ego frame; with_owners, also
        the index of the line that each run was cut from."""
        pose = self.pose()
        origin = np.array([pose.x, pose.y])
        out, owners = [], []
        for i, line in enumerate(lines):
            near = np.linalg.norm(line - origin, axis=1) < self._reach_m + 20  # NaN: False
            runs = clip_polyline_runs(line, near)
            out.extend(world_to_ego(run, origin, pose.yaw) for run in runs)
            owners.extend([i] * len(runs))
        return (out, owners) if with_owners else out

    def boundaries(self, lane_runs: tuple[list, list] | None = None) -> RoadBoundaries:
        """The road near the ego, in its frame: the map's boundary lines cut where lanes join across
        them (road_map.drivable_edges), each run of edge a polyline of its own, and the lanes'
        centrelines with their widths (highway-env judges the road by them). lane_runs: the
        centrelines' runs near the ego and the line each was cut from, when already at hand."""
        runs, owners = self._near_runs(self._centrelines, with_owners=True) if lane_runs is None else lane_runs
        lanes = tuple(runs) if self._centreline_widths else ()
        widths = tuple(self._centreline_widths[i] for i in owners) if lanes else ()
        lines = self._near_runs(self._edges)
        if not lines:
            return RoadBoundaries(np.zeros((0, 2, 2)), np.zeros(0, bool), lanes, widths)
        length = max(len(l) for l in lines)
        points = np.stack([np.vstack([l, np.repeat(l[-1:], length - len(l), 0)]) for l in lines])
        return RoadBoundaries(points, np.ones(len(lines), bool), lanes, widths)

    def step(self, accel: float, steering: float) -> None:
        """Apply one 0.1 s control, ego frame convention (steering > 0 turns left) [m/s^2, rad]."""
        if self.ego.__class__.__name__ == "Vehicle":
            a = float(np.clip(accel, -MAX_ACCEL, MAX_ACCEL))
            # highway-env integrates speed without a floor: braking at a standstill would reverse the car
            a = max(a, -float(self.ego.speed) / SIM_DT_S)
            # highway-env's heading grows toward its +y, which is our right: the sign flips
            self._steering = float(np.clip(steering, -MAX_STEERING, MAX_STEERING))
            self.ego.act({"acceleration": a, "steering": -self._steering})
        before = float(self.ego.speed)
        self._advance()
        self._accel = (float(self.ego.speed) - before) / SIM_DT_S

    def close(self) -> None:
        self.env.close()
