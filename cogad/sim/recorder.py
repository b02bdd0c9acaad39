"""Simulate one expert episode at 10 Hz and record every road user's state."""
from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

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
class EpisodeLog:
    """One simulated episode, right-handed world frame.

    states: (T, N, 6) float64: x [m], y [m], yaw [rad], speed [m/s], length [m], width [m]; track 0 is
    the expert ego. present: (T, N) bool. classes: (N,) int8 AgentClass. outcome: "ok", "crash" or
    "off_road"; an episode that reaches the end of the road network is cut there and stays "ok".
    """

    scene: str
    seed: int
    density: float
    states: np.ndarray
    present: np.ndarray
    classes: np.ndarray
    road_map: RoadMap
    outcome: str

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


def record_episode(scene: str, seed: int, density: float = 1.0, duration_s: float | None = None) -> EpisodeLog:
    """Run the expert for duration_s (default: the scene's) and return the log."""
    spec = scene_spec(scene)
    duration_s = spec.duration_s if duration_s is None else duration_s
    env, expert = make_scene(scene, seed, density)
    road = env.road
    tracks: dict[int, tuple[int, object]] = {}
    classes: list[int] = []
    snaps = [_snapshot(road, expert, tracks, classes)]
    outcome = "ok"
    for step in range(1, int(round(duration_s / SIM_DT_S)) + 1):
        road.act()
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
    return EpisodeLog(scene, int(seed), float(density), states, present, np.asarray(classes, dtype=np.int8), road_map, outcome)
