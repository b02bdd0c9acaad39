"""Simulate one expert episode at 10 Hz and record every road user's state."""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from cogad.sim.commands import route_command, route_points
from cogad.sim.frames import from_highway_env
from cogad.sim.road_map import RoadMap, extract_road_map
from cogad.sim.scenes import SIM_DT_S, make_scene, scene_spec


class AgentClass:
    VEHICLE = 0
    OBSTACLE = 1


AGENT_CLASS_NAMES = ("vehicle", "obstacle")


class StateColumn(IntEnum):
    """The columns of EpisodeLog.states (T, N, 6)."""

    X = 0  # [m] right-handed world
    Y = 1  # [m]
    YAW = 2  # [rad]
    SPEED = 3  # [m/s]
    LENGTH = 4  # [m]
    WIDTH = 5  # [m]


@dataclass(frozen=True)
class SteeringNoise:
    """Perturbations of the expert's steering, so that the data shows it recovering from the states a
    learned planner drifts into (heading off the lane, the car off its centre), which the expert
    alone never visits. Windows of duration_s [s] (drawn in [0.5, 1.5] x duration_s) start on
    average every every_s [s]; in each, the steering is held at a constant +-[0.4, 1] x peak_rad
    [rad] in place of what the expert commands (added to it instead, the expert's stiff lane
    controller cancels it within centimetres). The recorder marks the perturbed steps, and no keyframe whose
    future includes one is kept: every recorded future is the expert's own, unperturbed driving.
    peak_rad 0 (the default) records the expert as it drives."""

    peak_rad: float = 0.0
    every_s: float = 8.0
    duration_s: float = 0.8

    @property
    def active(self) -> bool:
        return self.peak_rad > 0.0

    def validate(self) -> None:
        if not 0.0 <= self.peak_rad <= 0.2:
            raise ValueError(f"steering noise peak must be in [0, 0.2] rad, got {self.peak_rad}")
        if self.active and not (self.every_s > 1.5 * self.duration_s > 0.0):
            raise ValueError(f"steering noise windows of {self.duration_s} s every {self.every_s} s would overlap")

    def offsets(self, seed: int, steps: int) -> np.ndarray:
        """(steps + 1,) the steering [rad] held during the step into each state (0: the expert's own)."""
        out = np.zeros(steps + 1)
        if not self.active:
            return out
        rng = np.random.default_rng([int(seed), 0x5EED])
        t = rng.uniform(0.5, 1.0) * self.every_s
        while t < steps * SIM_DT_S:
            length = rng.uniform(0.5, 1.5) * self.duration_s
            value = rng.choice([-1.0, 1.0]) * rng.uniform(0.4, 1.0) * self.peak_rad
            first, last = int(round(t / SIM_DT_S)) + 1, int(round((t + length) / SIM_DT_S))
            out[first:last + 1] = value
            t += length + rng.uniform(0.5, 1.5) * self.every_s
        return out


@dataclass(frozen=True)
class StopNoise:
    """A forced stop of the expert, so that the data shows it pulling away from a standstill where
    the road ahead lets it go, as a learned planner must after the safety layer's stop. The expert
    alone stands still only where it yields, so a network that sees the ego standing learns to stay
    standing (highway-env intersections: 120 of 156 standstill keyframes of the smooth expert move
    less than 5 m in 3 s, and the ego-motion network, stopped by the layer, then planned about 1 m).

    One stop per run, due at a time drawn in [EARLIEST_S, due_by_s]; a due stop waits until the expert is
    below below_speed_mps [m/s], because a full stop at highway speed has the traffic behind run into
    it (the layer's stops come in slow junction traffic). In the stop the expert brakes at brake_mps2
    [m/s^2] to a standstill, stands for [1, 2] x hold_s [s], and is released on a multiple of
    release_period_s [s], the keyframes' period (cogad.dataset.keyframes), so that a keyframe sees it
    standing with no acceleration; then it drives on by itself. As with SteeringNoise, the recorder
    marks the steps of the stop and no keyframe whose future includes one is kept. The stop and the
    3 s before it cost an episode most of its keyframes, so the data engine records each episode a
    second time with the stop and keeps that run's keyframes from the stop on only
    (cogad.dataset.generate). due_by_s 0 (the default) records the expert as it drives."""

    EARLIEST_S = 1.0  # [s] no stop is due sooner (a class constant, not a field)

    due_by_s: float = 0.0
    below_speed_mps: float = 12.0
    brake_mps2: float = 4.0
    hold_s: float = 0.5
    release_period_s: float = 0.5

    @property
    def active(self) -> bool:
        return self.due_by_s > 0.0

    def validate(self) -> None:
        if self.due_by_s < 0.0 or (self.active and self.due_by_s < self.EARLIEST_S):
            raise ValueError(f"a forced stop must be due by >= {self.EARLIEST_S:g} s into the episode, or 0 (off), "
                             f"got {self.due_by_s}")
        if not (0.5 <= self.brake_mps2 <= 8.0 and self.below_speed_mps > 0.0 and self.hold_s > 0.0
                and self.release_period_s > 0.0):
            raise ValueError(f"stop noise needs brake_mps2 in [0.5, 8], positive below_speed_mps, hold_s and "
                             f"release_period_s, got {self}")

    def controller(self, seed: int) -> "_StopController":
        return _StopController(self, np.random.default_rng([int(seed), 0x5709]))


class _StopController:
    """The state of one run's stop: asked once per step, it returns the acceleration [m/s^2] that
    replaces the expert's (None: the expert's own)."""

    def __init__(self, noise: StopNoise, rng: np.random.Generator):
        self.noise = noise
        self.due_s = rng.uniform(noise.EARLIEST_S, noise.due_by_s) if noise.active else np.inf
        self.hold_s = rng.uniform(1.0, 2.0) * noise.hold_s
        self.braking, self.done = False, False
        self.stopped_at_s: float | None = None  # when the car came to a standstill

    def acceleration(self, time_s: float, speed: float) -> float | None:
        n = self.noise
        if self.done:
            return None
        if not self.braking:
            if time_s < self.due_s or speed >= n.below_speed_mps:
                return None
            self.braking = True
        if self.stopped_at_s is None and speed <= 1e-6:
            self.stopped_at_s = time_s
        if self.stopped_at_s is not None and time_s - self.stopped_at_s >= self.hold_s:
            periods = time_s / n.release_period_s
            if abs(periods - round(periods)) < 1e-6:  # released: this step is the expert's own
                self.done = True
                return None
        return -min(n.brake_mps2, max(speed, 0.0) / SIM_DT_S)  # to exactly zero, never reversing


@dataclass(frozen=True)
class EpisodeLog:
    """One simulated episode, right-handed world frame.

    states: (T, N, 6) float64: x [m], y [m], yaw [rad], speed [m/s], length [m], width [m]; track 0 is
    the expert ego. present: (T, N) bool. classes: (N,) int8 AgentClass. outcome: "ok", "crash" or
    "off_road"; an episode that reaches the end of the road network is cut there and stays "ok".
    perturbed: (T,) bool, the states reached by a step whose steering was perturbed (SteeringNoise) or
    whose acceleration was forced (StopNoise). stopped: (T,) bool, the latter alone.
    commands: (T,) int8 cogad.sim.commands.Command, the route command at each state, as the closed
    loop hands it to a planner (route_command); None for a log built without a road, which keyframes
    then refuse. route_points: (T, K, 2) [m] world frame, the route's lane centre at
    cogad.sim.commands.ROUTE_POINT_DISTANCES_M ahead at each state (route_points); None with commands.
    """

    scene: str
    seed: int
    density: float
    states: np.ndarray
    present: np.ndarray
    classes: np.ndarray
    road_map: RoadMap
    outcome: str
    perturbed: np.ndarray | None = None
    stopped: np.ndarray | None = None
    commands: np.ndarray | None = None
    route_points: np.ndarray | None = None

    @property
    def num_steps(self) -> int:
        return self.states.shape[0]


def _past_road_end(vehicle) -> bool:
    lane = vehicle.road.network.get_lane(vehicle.lane_index)
    s, _ = lane.local_coordinates(vehicle.position)
    return s > lane.length - 1.0


def _snapshot(road, expert, tracks: dict[int, tuple[int, object]], classes: list[int]) -> dict[int, np.ndarray]:
    """States of every road user now, by track index. tracks keeps each user alive so that its id()
    is never reused by a vehicle spawned later (intersection removes and spawns vehicles)."""
    from highway_env.vehicle.kinematics import Vehicle

    users = [expert] + [v for v in road.vehicles if v is not expert] + list(road.objects)
    snap: dict[int, np.ndarray] = {}
    for user in users:
        key = id(user)
        if key not in tracks:
            tracks[key] = (len(tracks), user)
            classes.append(AgentClass.VEHICLE if isinstance(user, Vehicle) else AgentClass.OBSTACLE)
        xy, yaw = from_highway_env(np.asarray(user.position, dtype=float), float(user.heading))
        snap[tracks[key][0]] = np.array([xy[0], xy[1], float(yaw), float(user.speed), float(user.LENGTH), float(user.WIDTH)])
    return snap


def record_episode(scene: str, seed: int, density: float = 1.0, duration_s: float | None = None,
                   noise: SteeringNoise = SteeringNoise(), stops: StopNoise = StopNoise()) -> EpisodeLog:
    """Run the expert for duration_s (default: the scene's) and return the log; noise perturbs its
    steering in windows (SteeringNoise), stops brings it to forced stops (StopNoise), the defaults
    neither."""
    spec = scene_spec(scene)
    duration_s = spec.duration_s if duration_s is None else duration_s
    steps = int(round(duration_s / SIM_DT_S))
    offsets = noise.offsets(seed, steps)
    stop_control = stops.controller(seed)
    stopped = np.zeros(steps + 1, dtype=bool)
    env, expert = make_scene(scene, seed, density)
    road = env.road
    route = list(expert.route) if getattr(expert, "route", None) else []  # as the simulator keeps it
    tracks: dict[int, tuple[int, object]] = {}
    classes: list[int] = []
    snaps = [_snapshot(road, expert, tracks, classes)]
    commands = [int(route_command(expert, route))]
    points = [route_points(expert, route)]
    outcome = "ok"
    for step in range(1, steps + 1):
        road.act()
        if offsets[step] and not expert.crashed:  # in place of what the expert commands this step
            expert.action["steering"] = float(offsets[step])
        # the time the step starts at, as the recorded state before it
        forced = stop_control.acceleration((step - 1) * SIM_DT_S, float(expert.speed))
        if forced is not None and not expert.crashed:
            expert.action["acceleration"] = forced
            stopped[step] = True
        road.step(SIM_DT_S)
        if spec.on_step is not None:
            spec.on_step(env, step)
        if expert.crashed:
            outcome = "crash"
            break
        if not expert.on_road:
            if not _past_road_end(expert):
                outcome = "off_road"
            break
        snaps.append(_snapshot(road, expert, tracks, classes))
        commands.append(int(route_command(expert, route)))
        points.append(route_points(expert, route))
    num_tracks = len(tracks)
    states = np.zeros((len(snaps), num_tracks, len(StateColumn)))
    present = np.zeros((len(snaps), num_tracks), dtype=bool)
    for t, snap in enumerate(snaps):
        for idx, state in snap.items():
            states[t, idx] = state
            present[t, idx] = True
    ego_xy = states[:, 0, :2]
    margin = 60.0
    # region in highway-env's frame (y mirrored) for cutting long lanes to what the episode can see.
    region = (ego_xy[:, 0].min() - margin, -ego_xy[:, 1].max() - margin, ego_xy[:, 0].max() + margin, -ego_xy[:, 1].min() + margin)
    road_map = extract_road_map(road, region)
    env.close()
    return EpisodeLog(scene, int(seed), float(density), states, present, np.asarray(classes, dtype=np.int8), road_map,
                      outcome, (offsets[:len(snaps)] != 0.0) | stopped[:len(snaps)], stopped[:len(snaps)], np.asarray(commands, np.int8), np.asarray(points))
