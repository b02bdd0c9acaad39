"""Closed loop: the controller, the scores, and whole (short) episodes through the same hand-off."""
import dataclasses
import json

import numpy as np
import pytest
from PIL import Image

from cogad import shipped_checkpoint
from cogad.cli import EXIT_USAGE, main
from cogad.evaluation.closed_loop.controller import PurePursuit, TrackedPath
from cogad.evaluation.closed_loop.metrics import EpisodeTrace, comfort_share, episode_scores
from cogad.evaluation.closed_loop.runner import (METRICS, EpisodeSpec, driving_score_interval, format_summary, run_episode,
                                                 summarise)
from cogad.sim.raster import bev_preset
from cogad.sim.scenes import highway_env_curvature, highway_env_steering
from cogad.sim.simulator import HIGHWAY_ENV_VEHICLE, HighwayEnvSimulator, planning_steering
from cogad.sim.commands import Command
from cogad.safety.types import EgoState

CHECKPOINT = str(shipped_checkpoint())


def _arc(curvature, speed=10.0):
    t = np.arange(0, 5.0001, 0.05)
    s = speed * t
    if curvature == 0:
        x, y = s, np.zeros_like(s)
    else:
        x, y = np.sin(curvature * s) / curvature, (1 - np.cos(curvature * s)) / curvature
    return TrackedPath(t, x, y, np.full_like(t, speed), np.zeros_like(t))


def test_each_driving_score_comes_with_its_bootstrap_interval():
    # ten episodes spread as a junction's do: the interval holds the mean, is the same on every
    # call, narrows with four times the episodes, and is not given below two episodes
    scores = [31.2, 95.1, 43.1, 60.0, 33.9, 24.9, 22.4, 24.7, 31.0, 23.4]
    low, high = driving_score_interval(scores)
    assert low < np.mean(scores) < high and 25.0 < low < 32.0 and 48.0 < high < 58.0
    assert driving_score_interval(scores) == [low, high]
    low4, high4 = driving_score_interval(scores * 4)
    assert high4 - low4 < 0.7 * (high - low)
    assert all(np.isnan(driving_score_interval([80.0])))
    episodes = [{"episode": {"planner": "cogad-safe", "scene": "intersection", "seed": 2000000 + i},
                 "latency_ms": {"tick": {"p99": 60.0}}, **{m: 0.5 for m in METRICS}, "driving_score": score}
                for i, score in enumerate(scores)]
    summary = summarise(episodes, ["cogad-safe"])
    assert summary["cogad-safe"]["intersection"]["driving_score_ci95"] == [low, high]
    assert summary["cogad-safe"]["all"]["driving_score_ci95"] == [low, high]
    assert f"| {np.mean(scores):.1f} | {low:.1f}-{high:.1f} |" in format_summary(summary)


def test_pure_pursuit_steers_toward_the_path_and_holds_speed():
    pp = PurePursuit(max_yaw_accel=100.0)
    a, left = pp.control(_arc(0.05), EgoState(10.0))
    _, right = pp.control(_arc(-0.05), EgoState(10.0))
    _, straight = pp.control(_arc(0.0), EgoState(10.0))
    assert left > 0 > right and straight == 0.0 and abs(a) < 1e-9
    faster, _ = pp.control(_arc(0.0, speed=15.0), EgoState(10.0))
    assert faster > 0  # behind the path's speed: accelerate


def _right_turn(radius=9.0, step=0.2):
    """A 25 m approach, a 90-degree right turn and the road after it, points every `step` [m]."""
    straight = np.arange(0.0, 25.0, step)
    turn = np.arange(0.0, np.pi / 2, step / radius)
    after = np.arange(0.0, 30.0, step)
    return np.concatenate([np.stack([straight, 0 * straight], 1),  # our frame: x ahead, y left
                           np.stack([25.0 + radius * np.sin(turn), -radius * (1 - np.cos(turn))], 1),
                           np.stack([25.0 + radius + 0 * after, -radius - after], 1)])


def _s_bends(step=0.2):
    """A roundabout's passage: a right bend onto the ring (12 m), the ring to the left (20 m), a right
    bend off it (15 m), each joined to the next without a straight."""
    points, heading = [np.zeros(2)], 0.0
    for radius, degrees in ((np.inf, 15.0), (-12.0, 30.0), (20.0, 75.0), (-15.0, 45.0), (np.inf, 30.0)):
        length = degrees if np.isinf(radius) else abs(np.radians(degrees) * radius)
        for _ in range(int(length / step)):
            heading += 0.0 if np.isinf(radius) else step / radius
            points.append(points[-1] + step * np.array([np.cos(heading), np.sin(heading)]))
    return np.array(points)


def _tracking_error(controller, world, speed, step=0.2):
    """The farthest [m] highway-env's own car strays from the path `world` (K, 2) [m], points every
    `step`, driven by the controller at constant speed; the path is handed over each 0.1 s from the
    car's nearest point on, as a replanning stack hands it, with no planner between."""
    from highway_env.road.road import Road, RoadNetwork
    from highway_env.vehicle.kinematics import Vehicle

    from cogad.sim.frames import from_highway_env, world_to_ego
    car = Vehicle(Road(RoadNetwork.straight_road_network()), np.zeros(2), 0.0, speed)
    assert car.LENGTH == controller.vehicle_length
    curvature, steering, worst = 0.0, 0.0, 0.0
    for _ in range(400):
        xy, yaw = from_highway_env(np.asarray(car.position, float), float(car.heading))
        gap = np.hypot(*(world - xy).T)
        nearest = int(np.argmin(gap))
        worst = max(worst, float(gap[nearest]))
        if nearest > len(world) - 80:
            return worst
        ahead = world_to_ego(world[nearest:nearest + 300], xy, float(yaw))
        t = np.arange(len(ahead)) * step / speed
        path = TrackedPath(t, ahead[:, 0], ahead[:, 1], np.full(len(t), speed), np.zeros(len(t)))
        _, steering = controller.control(path, EgoState(speed, 0.0, curvature, steering))
        car.act({"acceleration": 0.0, "steering": -steering})  # highway-env steers toward its +y, our right
        before = float(car.heading)
        car.step(0.1)
        curvature = -(float(car.heading) - before) / 0.1 / speed
    raise AssertionError("the car never reached the end of the path")


def test_the_pursuit_arc_leaves_along_the_slip_its_curvature_sets_and_meets_the_target():
    from cogad.evaluation.closed_loop.controller import _arc_through
    half = 2.5
    for x, y in ((7.0, 0.5), (7.0, -2.0), (5.0, 3.0), (4.0, -4.0), (10.0, 0.0)):
        curvature = _arc_through(x, y, half)
        beta = np.arcsin(curvature * half)
        # the circle through the origin, tangent to the direction beta, with this curvature
        s = np.linspace(0.0, 2.0 * np.hypot(x, y), 20001)
        heading = beta + curvature * s
        if abs(curvature) > 1e-9:
            px = (np.sin(heading) - np.sin(beta)) / curvature
            py = (np.cos(beta) - np.cos(heading)) / curvature
        else:
            px, py = s * np.cos(beta), s * np.sin(beta)
        assert np.hypot(px - x, py - y).min() < 1e-3
        assert abs(curvature) <= abs(2.0 * y / (x * x + y * y)) + 1e-12  # the slip turns part of the way


def test_controller_tracks_tight_turns_and_bends_with_the_cars_slip():
    # highway-env's centre moves at the slip angle off its heading (about 0.28 rad on a 9 m turn): a
    # pursuit arc drawn tangent to the heading turned the car 1.35 m inside this turn at 8 m/s, and
    # strayed 0.7 m on the bends; at the 0.8 s look-ahead the slip-aware arc still strayed 0.8 m
    controller = PurePursuit(vehicle_length=5.0)
    assert _tracking_error(controller, _right_turn(), 8.0) < 0.6
    assert _tracking_error(controller, _s_bends(), 8.0) < 0.5


def test_controller_limits_jerk_and_yaw_acceleration_except_in_an_emergency():
    pp = PurePursuit()
    # far behind the plan's speed: the command rises by at most max_jerk * dt from the measured accel
    a, _ = pp.control(_arc(0.0, speed=20.0), EgoState(10.0, accel=0.5))
    assert a == pytest.approx(0.5 + pp.max_jerk * pp.control_dt)
    # a sharp turn from straight driving: the yaw rate changes by at most max_yaw_accel * dt
    _, steering = pp.control(_arc(0.1), EgoState(10.0))
    beta = np.arctan(np.tan(steering) / 2)
    yaw_rate = 10.0 * np.sin(beta) / (pp.vehicle_length / 2)
    assert yaw_rate == pytest.approx(pp.max_yaw_accel * pp.control_dt, rel=1e-6)
    # a plan that brakes at 8 m/s^2 (an emergency stop) is followed at once
    t = np.arange(0, 5.0001, 0.05)
    v = np.maximum(20.0 - 8.0 * t, 0.0)
    stop = TrackedPath(t, np.cumsum(v) * 0.05, np.zeros_like(t), v, np.gradient(v, t))
    a, _ = pp.control(stop, EgoState(20.0))
    assert a == pytest.approx(-8.0, abs=0.1)


def test_comfort_and_driving_score_golden():
    t = np.arange(40) * 0.1
    assert comfort_share(np.full(40, 20.0), np.zeros(40)) == 1.0
    jerky = np.full(40, 20.0)
    jerky[25] = 26.0  # one 60 m/s^2 spike spoils the windows that hold it
    share = comfort_share(jerky, np.zeros(40))
    assert 0.0 < share < 0.5
    trace = EpisodeTrace(list(t * 20.0), [0.0] * 40, [0.0] * 40, [20.0] * 40, [25.0] * 40, [np.inf] * 40)
    scores = episode_scores(trace, collided=True, off_road=False, reference_distance_m=78.0)
    assert scores["route_completion"] == pytest.approx(1.0) and scores["driving_score"] == pytest.approx(60.0)
    assert scores["efficiency"] == pytest.approx(80.0) and not scores["success"]
    assert scores["nuplan_comfortable"]  # constant speed, straight
    # nuPlan judges the whole episode: one hard brake anywhere makes it uncomfortable
    braking = [20.0] * 15 + [20.0 - 6.0 * 0.1 * k for k in range(1, 11)] + [14.0] * 15
    assert not episode_scores(EpisodeTrace(list(t * 20.0), [0.0] * 40, [0.0] * 40, braking, [25.0] * 40, [np.inf] * 40),
                              False, False, 78.0)["nuplan_comfortable"]
    # leaving the road is no multiplicative infraction (CARLA, Bench2Drive): it ends the route
    half = EpisodeTrace(list(t[:20] * 20.0), [0.0] * 20, [0.0] * 20, [20.0] * 20, [25.0] * 20, [np.inf] * 20)
    off = episode_scores(half, collided=False, off_road=True, reference_distance_m=76.0)
    assert off["driving_score"] == pytest.approx(50.0) and off["off_road"] and not off["success"]


def test_simulator_command_follows_the_route():
    sim = HighwayEnvSimulator("highway", 2_000_000)
    obs = sim.observe()
    assert obs.raster.shape == (11, 150, 96) and obs.command == Command.STRAIGHT
    assert abs(obs.centreline[0, 1]) < 2.5 and obs.centreline[-1, 0] > 60  # the lane ahead, ego frame
    speed = obs.ego.speed
    sim.step(2.0, 0.0)
    assert sim.ego.speed == pytest.approx(speed + 0.2, abs=1e-6)
    sim.close()


def test_the_measured_steering_is_handed_over_in_the_safety_layers_own_bicycle():
    # highway-env's car (a 5 m bicycle referenced at its centre) needs 0.58 rad for 0.12 1/m, the
    # layer's (curvature = tan(angle) / wheelbase) 0.35 rad: handed the first, it read the car as
    # turning at 0.22 1/m, past its curvature limit
    assert highway_env_steering(highway_env_curvature(0.58)) == pytest.approx(0.58)
    assert highway_env_curvature(0.58) == pytest.approx(0.124, abs=1e-3)
    sim = HighwayEnvSimulator("highway", 2_000_100)
    wheelbase = HIGHWAY_ENV_VEHICLE.wheelbase
    for _ in range(3):  # a steady turn: the curvature of the last step is the steering's
        sim.step(0.0, 0.3)
    ego = sim.observe().ego
    assert ego.steering == pytest.approx(planning_steering(0.3))
    assert np.tan(ego.steering) / wheelbase == pytest.approx(ego.curvature, rel=0.02)
    assert np.tan(ego.steering) / wheelbase == pytest.approx(highway_env_curvature(0.3), rel=1e-9)
    sim.close()


def test_the_planner_takes_over_a_steadily_steering_car_with_the_experts_controls(monkeypatch):
    # the expert steers smoothly (cogad.sim.scenes.ExpertVehicle); with highway-env's own lane
    # controller, on highway test seed 2 000 100, it is in a lane-change steering spike (0.42 rad) at
    # 1.0 s: the hand-over waits for it to settle, and the car keeps the expert's steering
    from highway_env.vehicle.behavior import IDMVehicle

    from cogad.sim.scenes import ExpertVehicle

    monkeypatch.setattr(ExpertVehicle, "steering_control", IDMVehicle.steering_control)
    sim = HighwayEnvSimulator("highway", 2_000_100)
    assert 1.0 < sim.start_time_s <= 4.0
    assert sim._steering is not None and abs(sim._steering) <= 0.3
    assert sim.ego.action["steering"] == pytest.approx(-sim._steering)
    sim.close()


@pytest.mark.parametrize("planner", ["constant-velocity", "cogad-safe", "constant-velocity-safe", "expert-safe"])
def test_a_whole_episode_through_the_handoff(planner, tmp_path):
    gif = tmp_path / "ep.gif"
    result = run_episode(EpisodeSpec(planner, "merge", 2_000_000, CHECKPOINT, record=str(gif), time_budget_s=1.0), 250.0)
    assert result["duration_s"] > 5.0
    assert 0.0 <= result["route_completion"] <= 1.0 and 0.0 <= result["driving_score"] <= 100.0
    assert result["latency_ms"]["tick"]["median"] > 0 and gif.read_bytes()[:3] == b"GIF"
    with Image.open(gif) as frames:  # real time, one frame a tick; square pixels above a legend
        spec = bev_preset("highway")
        assert frames.info["duration"] == 100 and frames.n_frames == sum(result["statuses"].values())
        assert frames.width == round(3 * (spec.y_range[1] - spec.y_range[0]))
        assert frames.height > round(3 * (spec.x_range[1] - spec.x_range[0]))
    json.dumps(result)  # the episode record is JSON as it is
    if planner == "cogad-safe":
        assert "network" in result["latency_ms"] and sum(result["statuses"].values()) > 40
    if planner in ("constant-velocity-safe", "expert-safe"):  # the safety layer's statuses, without a network
        assert "network" not in result["latency_ms"] and "screen" in result["latency_ms"]
        assert set(result["statuses"]) <= {"refined_nominal", "other_candidate", "previous_plan", "fallback"}
    assert result["vehicle"]["emergency_brake"] == 5.0  # the one car, written into the record


def test_an_episode_is_reproducible_whatever_ran_before_it():
    # the safety layer's warm starts are reset per episode: another episode in between changes nothing
    spec = EpisodeSpec("cogad-safe", "intersection", 2_000_001, CHECKPOINT)
    first = run_episode(spec, 100.0)
    run_episode(EpisodeSpec("cogad-safe", "exit", 2_000_000, CHECKPOINT), 100.0)
    again = run_episode(spec, 100.0)
    assert first["statuses"] == again["statuses"] and first["travelled_m"] == again["travelled_m"]
    assert first["collision"] == again["collision"] and first["comfort"] == again["comfort"]


def test_constant_velocity_keeps_its_set_speed_and_resumes_it_after_a_stop():
    from types import SimpleNamespace

    from cogad.evaluation.closed_loop.planners import RESUME_ACCEL, _SetSpeed

    t = np.arange(0.0, 5.01, 0.5)
    set_speed = _SetSpeed()
    s, v = set_speed.speeds(SimpleNamespace(ego=EgoState(speed=20.0)), t)  # handed the car at 20 m/s
    assert np.allclose(v, 20.0) and np.allclose(s, 20.0 * t)
    # stopped by the safety layer: it plans back up to 20 m/s at the resume acceleration, not 0 m/s
    s, v = set_speed.speeds(SimpleNamespace(ego=EgoState(speed=0.0)), t)
    assert np.allclose(v, np.minimum(RESUME_ACCEL * t, 20.0)) and s[-1] == pytest.approx(0.5 * RESUME_ACCEL * 25.0)
    assert np.all(np.diff(s) >= 0)


def test_training_seeds_are_refused_for_evaluation(capsys):
    assert main(["eval", "closed-loop", "--seeds", "0-3", "--out", "/tmp/never"]) == EXIT_USAGE
    assert "training seeds" in capsys.readouterr().err


def test_a_recorded_episode_is_reused_only_with_the_same_settings(tmp_path, monkeypatch):
    import cogad.evaluation.closed_loop.runner as runner

    calls = []

    def fake_episode(spec, reference):
        calls.append(spec)
        return {"episode": dataclasses.asdict(spec), "driving_score": 50.0 + len(calls)}

    monkeypatch.setattr(runner, "run_episode", fake_episode)
    spec = EpisodeSpec("cogad-safe", "merge", 2_000_000, CHECKPOINT)
    first = runner._worker((spec, 100.0, tmp_path, False))
    assert len(calls) == 1 and first["checkpoint_sha256"] and first["code_version"]
    assert runner._worker((spec, 100.0, tmp_path, False))["driving_score"] == first["driving_score"]  # reused
    assert len(calls) == 1
    other_budget = dataclasses.replace(spec, time_budget_s=0.07)
    runner._worker((other_budget, 100.0, tmp_path, False))  # another budget: run again
    assert len(calls) == 2
    runner._worker((other_budget, 100.0, tmp_path, True))  # --force
    assert len(calls) == 3
    # weights that differ by one byte are other weights
    weights = tmp_path / "ck"
    weights.mkdir()
    (weights / "model.safetensors").write_bytes(b"abc")
    moved = dataclasses.replace(other_budget, checkpoint=str(weights))
    runner._worker((moved, 100.0, tmp_path / "b", False))
    (weights / "model.safetensors").write_bytes(b"abd")
    runner._worker((moved, 100.0, tmp_path / "b", False))
    assert len(calls) == 5
    # edited code is other code: an episode recorded before a change to the layer is run again
    runner._code_digest.cache_clear()
    import pathlib

    original = pathlib.Path.read_bytes
    monkeypatch.setattr(pathlib.Path, "read_bytes",
                        lambda self: original(self) + (b"# edited" if self.name == "road.py" else b""))
    runner._worker((moved, 100.0, tmp_path / "b", False))
    assert len(calls) == 6
    monkeypatch.setattr(pathlib.Path, "read_bytes", original)
    runner._code_digest.cache_clear()
