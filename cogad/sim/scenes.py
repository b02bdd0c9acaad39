"""Scenes of highway-env with an expert ego: highway-env's IDM/MOBIL vehicle on a route, steering as a
driver would (ExpertVehicle).

We drive the road directly (road.act(); road.step(dt)) at 10 Hz instead of env.step(): it avoids the
environments' reward code, which crashes with continuous actions in merge and roundabout, and keeps
the 10 Hz rate exact (the default 15 Hz simulation with a 1 Hz policy costs about 0.5 s a step).
"""
from __future__ import annotations

from dataclasses import dataclass
import warnings
from typing import Callable

import numpy as np
from highway_env.vehicle.behavior import IDMVehicle

SIM_DT_S = 0.1
# Recording and closed-loop driving start after the expert has driven this long: it settles after it
# replaces the env's own ego, and the BEV history needs its frames.
FIRST_KEYFRAME_S = 1.0


class UnknownSceneError(ValueError):
    """A scene name that is not in SCENES."""


@dataclass(frozen=True)
class SceneSpec:
    """How to build one scene type.

    env_id: the gymnasium id; config: (density) -> highway-env config overrides; duration_s: the
    simulated length of an episode [s]; make_expert: replaces env.vehicle by the expert and returns it;
    on_step: called after every 0.1 s step (traffic spawning where the scene has it), or None.
    """

    name: str
    env_id: str
    config: Callable[[float], dict]
    duration_s: float
    make_expert: Callable
    on_step: Callable | None = None


HIGHWAY_ENV_CAR_LENGTH_M = 5.0  # highway-env's Vehicle.LENGTH, also its bicycle's wheelbase


def highway_env_curvature(steering: float, length: float = HIGHWAY_ENV_CAR_LENGTH_M) -> float:
    """The heading's curvature [1/m] highway-env's car (of this length [m]) drives at a front-wheel
    angle [rad]: its bicycle has the car's length as the wheelbase and the centre as the reference
    point, so beta = atan(tan(delta) / 2) and yaw rate = v sin(beta) / (length / 2)."""
    return float(np.sin(np.arctan(0.5 * np.tan(steering))) / (0.5 * length))


def highway_env_steering(curvature: float, length: float = HIGHWAY_ENV_CAR_LENGTH_M) -> float:
    """The front-wheel angle [rad] at which highway-env's car (of this length [m]) drives a heading
    curvature [1/m] (highway_env_curvature's inverse; past the bicycle's reach, its largest angle)."""
    beta = np.arcsin(np.clip(curvature * 0.5 * length, -1.0, 1.0))
    return float(np.arctan(2.0 * np.tan(beta)))


class ExpertVehicle(IDMVehicle):
    """highway-env's IDM/MOBIL vehicle with a driver's steering: its lane controller asks for a
    lateral speed of at most MAX_LATERAL_SPEED, and its yaw rate stays within MAX_YAW_RATE and
    changes by at most MAX_YAW_ACCEL.

    highway-env's own controller turns towards a new lane at up to 45 degrees and a full lock of
    1.05 rad: at a roundabout's entry the expert swerved into the ring's outer lane and, 0.9 s later,
    back into its inner one, each time at 1.8-2 rad/s of yaw rate (the comfort bound is 0.95), and
    every lane change on the highway did the same. The network trained on those futures, driving
    alone, planned a sharp right at that entry where the lane still bent left, and left the road
    in every held-out roundabout. The other road users keep highway-env's controller."""

    MAX_LATERAL_SPEED = 1.2  # [m/s] towards the target lane's centre: a lane change of about 3-4 s
    # highway-env's roundabout exits take 1.3-1.5 rad/s at the 8 m/s the expert keeps into them: at
    # 1.3 rad/s and 3 rad/s^2 one of 20 roundabouts (seeds 2 000 100-2 000 119) left the road at an
    # exit, at these none (but for one whose IDM reverses when stopped, as with highway-env's own)
    MAX_YAW_RATE = 1.5  # [rad/s]
    MAX_YAW_ACCEL = 4.0  # [rad/s^2]

    def steering_control(self, target_lane_index) -> float:
        """The front-wheel angle [rad] (highway-env's sign) that steers towards the target lane."""
        lane = self.road.network.get_lane(target_lane_index)
        s, lateral = lane.local_coordinates(self.position)
        speed = max(float(self.speed), 1.0)
        lane_heading = lane.heading_at(s + speed * self.TAU_PURSUIT)
        lateral_speed = float(np.clip(-self.KP_LATERAL * lateral, -self.MAX_LATERAL_SPEED, self.MAX_LATERAL_SPEED))
        heading_error = (lane_heading + np.arcsin(lateral_speed / max(speed, self.MAX_LATERAL_SPEED)) - self.heading
                         + np.pi) % (2 * np.pi) - np.pi
        previous = self._yaw_rate_now()
        step = self.MAX_YAW_ACCEL * SIM_DT_S
        yaw_rate = float(np.clip(self.KP_HEADING * heading_error, previous - step, previous + step))
        yaw_rate = float(np.clip(yaw_rate, -self.MAX_YAW_RATE, self.MAX_YAW_RATE))
        steering = highway_env_steering(yaw_rate / speed, self.LENGTH)
        return float(np.clip(steering, -self.MAX_STEERING_ANGLE, self.MAX_STEERING_ANGLE))

    def _yaw_rate_now(self) -> float:
        """The yaw rate [rad/s] the last steering command drives at the current speed."""
        steering = float((getattr(self, "action", None) or {}).get("steering", 0.0))
        return float(self.speed) * highway_env_curvature(steering, self.LENGTH)


def _replace_ego(env, expert) -> None:
    road = env.road
    road.vehicles[road.vehicles.index(env.vehicle)] = expert
    env.controlled_vehicles = [expert]


def _idm_expert(env, route=None, target_lane_index=None):
    ego = env.vehicle
    expert = ExpertVehicle(
        env.road,
        np.array(ego.position, dtype=float),
        heading=float(ego.heading),
        speed=float(ego.speed),
        target_lane_index=target_lane_index or ego.lane_index,
        route=route,
    )
    _replace_ego(env, expert)
    return expert


def _highway_expert(env):
    expert = _idm_expert(env)
    expert.target_speed = float(env.np_random.uniform(22.0, 30.0))
    return expert


def _merge_expert(env):
    return _idm_expert(env)


def _roundabout_expert(env):
    exits = ["exr", "sxr", "nxr", "wxr"]
    expert = _idm_expert(env)
    expert.plan_route_to(exits[int(env.np_random.integers(len(exits)))])
    return expert


def _intersection_expert(env):
    """intersection-v0 fixes the ego's destination to "o1" (a left turn) in its default config, so
    the route is drawn here instead: left, straight or right with equal odds."""
    expert = _idm_expert(env)
    expert.plan_route_to(INTERSECTION_EXITS[int(env.np_random.integers(len(INTERSECTION_EXITS)))])
    return expert


# from the south approach (o0): o1 is a left turn, o2 straight on, o3 a right turn
INTERSECTION_EXITS = ("o1", "o2", "o3")


def _exit_expert(env):
    """Half the episodes take the exit: the route names the extra lane, so MOBIL moves toward it."""
    lanes = env.config["lanes_count"]
    ego = env.vehicle
    if env.np_random.uniform() < 0.5:
        lane = env.road.network.get_lane(("0", "1", lanes - 1))
        s, _ = lane.local_coordinates(ego.position)
        ego.position = lane.position(s, 0.0)
        expert = _idm_expert(env, route=[("0", "1", lanes - 1), ("1", "2", lanes), ("2", "exit", 0)],
                             target_lane_index=("0", "1", lanes - 1))
    else:
        expert = _idm_expert(env, route=[("0", "1", None), ("1", "2", None), ("2", "3", None)])
    return expert


def _intersection_spawn(env, step: int) -> None:
    # Keep traffic flowing as intersection-v0's own step() would: spawn every 1 s, clear the gone.
    if step % 10 == 0:
        env._spawn_vehicle(spawn_probability=env.config["spawn_probability"])
    env._clear_vehicles()


SCENES: dict[str, SceneSpec] = {
    spec.name: spec
    for spec in (
        SceneSpec("highway", "highway-v0",
                  lambda d: {"lanes_count": 3, "vehicles_count": max(1, round(20 * d)), "vehicles_density": d},
                  20.0, _highway_expert),
        SceneSpec("merge", "merge-generic-v1",
                  lambda d: {"vehicles_count": max(1, round(6 * d))}, 14.0, _merge_expert),
        SceneSpec("roundabout", "roundabout-generic-v1",
                  lambda d: {"vehicles_count": max(1, round(8 * d))}, 16.0, _roundabout_expert),
        # intersection-v2 (connected-lane neighbour search) made the IDM expert crash in 3 of 4 seeds
        # where v0 crashed in none; v0 only warns that it is out of date.
        SceneSpec("intersection", "intersection-v0",
                  lambda d: {"initial_vehicle_count": max(1, round(10 * d)), "spawn_probability": min(1.0, 0.6 * d)},
                  13.0, _intersection_expert, _intersection_spawn),
        SceneSpec("exit", "exit-v1",
                  lambda d: {"vehicles_count": max(1, round(20 * d)), "vehicles_density": d, "lanes_count": 3},
                  16.0, _exit_expert),
    )
}


def scene_name(index: int) -> str:
    """The name of a scene as a sample records it (its index in SCENES)."""
    names = tuple(SCENES)
    return names[index] if 0 <= index < len(names) else f"scene {index}"


def scene_spec(name: str) -> SceneSpec:
    """Look a scene up by name; an unknown name gets an error listing the valid ones."""
    try:
        return SCENES[name]
    except KeyError:
        raise UnknownSceneError(f"unknown scene {name!r}; valid scenes: {', '.join(SCENES)}") from None


# intersection-v0 writes IDM parameters onto the IDMVehicle *class* (DISTANCE_WANTED, COMFORT_ACC_*),
# so every scene built later in the same process drove differently. We restore the class defaults
# before each build, which makes an episode depend on its (scene, seed) only.
# The defaults are read when this module is imported, before any scene can have been built by it.
_IDM_CLASS_PARAMS = ("DISTANCE_WANTED", "TIME_WANTED", "COMFORT_ACC_MAX", "COMFORT_ACC_MIN", "DELTA", "ACC_MAX")
_IDM_DEFAULTS = {key: getattr(IDMVehicle, key) for key in _IDM_CLASS_PARAMS}


def _restore_idm_class_defaults() -> None:
    for key, value in _IDM_DEFAULTS.items():
        setattr(IDMVehicle, key, value)


def make_scene(name: str, seed: int, density: float = 1.0):
    """Build and reset a scene's environment with its expert ego. Returns (env, expert)."""
    import gymnasium as gym
    import highway_env  # noqa: F401  (registers the environments)

    spec = scene_spec(name)
    if not (0.05 <= density <= 5.0):
        raise ValueError(f"traffic density must be in [0.05, 5.0], got {density}")
    _restore_idm_class_defaults()
    config = {"simulation_frequency": 10, "policy_frequency": 10, **spec.config(density)}
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*is out of date.*")
        env = gym.make(spec.env_id, config=config).unwrapped
    env.reset(seed=int(seed))
    expert = spec.make_expert(env)
    return env, expert
