"""The whole layer: never raises, always returns a finite trajectory within the limits or a fallback
with a reason, hands off in the controller's formats, and does not need torch."""
import json
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from cogad.benchmarks.safety_scene import highway_scene
from cogad.safety.config import SafetyConfig
from cogad.safety.handoff import PlanStatus
from cogad.safety.pipeline import SafetyLayer
from cogad.safety.screening import agent_tracks, screen
from cogad.safety.densify import DenseTrajectories
from cogad.safety.types import Candidates, EgoState, PredictedAgents, RoadBoundaries, VehicleParams

from tests.safety.scenes import straight_candidates

VEHICLE = VehicleParams()
LAYER = SafetyLayer(VEHICLE, SafetyConfig(time_budget_s=10.0))  # property runs are judged on results, not time
TOL = 1.02


def _within_limits(traj) -> bool:
    return (traj.speed.min() >= -1e-6 and traj.speed.max() <= VEHICLE.max_speed * TOL
            and traj.accel.max() <= VEHICLE.max_accel * TOL and traj.accel.min() >= -VEHICLE.max_brake * TOL
            # accelerations are held over each 0.1 s MPC step: a jump of at most max_jerk x 0.1 s
            and np.abs(np.diff(traj.accel)).max() <= VEHICLE.max_jerk * 0.1 * TOL + 1e-9
            and np.abs(traj.steering).max() <= VEHICLE.max_steer * TOL
            and np.abs(traj.curvature).max() <= VEHICLE.max_curvature * TOL)


def test_highway_scene_is_refined_verified_and_handed_off():
    candidates, agents, ego = highway_scene(0)
    traj = LAYER.plan(candidates, ego, agents)
    assert traj.status in (PlanStatus.REFINED_NOMINAL, PlanStatus.OTHER_CANDIDATE), traj.reasons
    assert traj.is_finite() and traj.duration >= 5.0 - 1e-9
    assert np.allclose(np.diff(traj.t), 0.05)
    assert traj.speed[0] == ego.speed and _within_limits(traj)
    verdicts = {v.index: v for v in traj.verdicts}
    assert len(verdicts) == candidates.count
    assert verdicts[traj.selected].verdict == "selected"
    assert any(v.verdict == "collision" for v in traj.verdicts)  # the scene has lane changes into traffic
    # the hand-off itself is collision-free against every screened agent mode
    n = 31
    idx = np.round(np.arange(n) * 0.1 / 0.05).astype(int)
    dense = DenseTrajectories(traj.t[idx], np.stack([traj.x[idx], traj.y[idx]], -1)[None], traj.yaw[idx][None],
                              *(np.zeros((1, n)) for _ in range(4)))
    tracks = agent_tracks(agents, dense.t, LAYER.config.min_confidence, LAYER.config.min_mode_prob)
    assert not screen(dense, tracks, VEHICLE.length, VEHICLE.width).collides[0]
    for key in ("validate", "densify", "screen", "road", "score", "refine_qp", "refine_mpc", "verify", "total"):
        assert traj.timings_s[key] >= 0


def test_handoff_formats_and_feed():
    candidates, agents, ego = highway_scene(1)
    traj = LAYER.plan(candidates, ego, agents)
    autoware = traj.to_autoware(stamp_s=12.25)
    points = autoware["points"]
    assert autoware["header"] == {"stamp": {"sec": 12, "nanosec": 250_000_000}, "frame_id": "base_link"}
    assert len(points) == len(traj.t) and points[10]["longitudinal_velocity_mps"] == traj.speed[10]
    assert points[10]["time_from_start"] == {"sec": 0, "nanosec": int(round(traj.t[10] * 1e9))}
    apollo = traj.to_apollo(stamp_s=12.25, sequence_num=7)
    assert apollo["header"]["timestamp_sec"] == 12.25 and apollo["header"]["sequence_num"] == 7
    assert apollo["trajectory_type"] in ("NORMAL", "SPEED_FALLBACK")
    assert apollo["trajectory_point"][-1]["path_point"]["s"] == pytest.approx(apollo["total_path_length"])
    assert apollo["total_path_length"] > 0
    assert apollo["total_path_time"] == traj.duration
    assert [p["da"] for p in apollo["trajectory_point"]] == [float(j) for j in traj.jerk]
    # the map frame: an ego at (100, 50) heading north; its forward axis is the map's +y
    in_map = traj.in_map_frame(100.0, 50.0, np.pi / 2)
    assert np.allclose(in_map.x, 100.0 - traj.y) and np.allclose(in_map.y, 50.0 + traj.x)
    assert np.allclose(in_map.yaw, traj.yaw + np.pi / 2) and np.array_equal(in_map.speed, traj.speed)
    assert in_map.to_autoware(frame_id="map")["header"]["frame_id"] == "map"
    body = json.loads(traj.to_json())
    assert body["status"] == traj.status.value and len(body["x"]) == len(traj.t) and len(body["verdicts"]) == candidates.count
    ticks = list(traj.feed(0.1))
    assert len(ticks) == int(traj.duration / 0.1 + 1e-9) + 1
    assert ticks[1]["t"] == 0.1 and np.isclose(ticks[1]["x"], np.interp(0.1, traj.t, traj.x))


def test_fallback_when_every_candidate_is_blocked():
    # a wall of stopped cars across the road 15 m ahead; every candidate drives through it
    candidates = straight_candidates([15.0, 20.0, 25.0])
    c = Candidates(candidates, np.array([0.5, 0.3, 0.2]), np.arange(3), np.zeros(3, int))
    ys = np.arange(-8, 9, 2.0)
    boxes = np.stack([np.full_like(ys, 15.0), ys, np.zeros_like(ys), np.full_like(ys, 4.5), np.full_like(ys, 2.0)], -1)
    fut = np.repeat(boxes[:, None, None, :3], 6, 2).repeat(2, 1)
    agents = PredictedAgents(boxes, np.ones(len(ys)), np.zeros(len(ys), int), fut, np.full((len(ys), 2), 0.5))
    traj = LAYER.plan(c, EgoState(speed=15.0), agents)
    assert traj.status == PlanStatus.FALLBACK and "every_candidate_collides" in traj.reasons
    # 15 m at 15 m/s is too short for a comfortable stop: the emergency limits are used
    assert "comfortable_stop_collides" in traj.reasons and traj.accel.min() < -VEHICLE.max_brake - 0.5
    assert traj.speed[-1] == 0.0 and traj.accel.min() >= -VEHICLE.emergency_brake - 1e-6
    assert all(v.verdict == "collision" for v in traj.verdicts)


def test_blocked_candidates_with_room_to_stop_brake_comfortably():
    # the same wall 45 m ahead: every candidate still drives through it, but a comfortable stop keeps clear
    c = Candidates(straight_candidates([15.0, 20.0, 25.0]), np.array([0.5, 0.3, 0.2]), np.arange(3), np.zeros(3, int))
    ys = np.arange(-8, 9, 2.0)
    boxes = np.stack([np.full_like(ys, 45.0), ys, np.zeros_like(ys), np.full_like(ys, 4.5), np.full_like(ys, 2.0)], -1)
    fut = np.repeat(boxes[:, None, None, :3], 6, 2)
    agents = PredictedAgents(boxes, np.ones(len(ys)), np.zeros(len(ys), int), fut, np.ones((len(ys), 1)))
    traj = LAYER.plan(c, EgoState(speed=15.0), agents)
    assert traj.status == PlanStatus.FALLBACK and "every_candidate_collides" in traj.reasons
    assert "comfortable_stop_collides" not in traj.reasons
    assert traj.accel.min() >= -VEHICLE.max_brake - 1e-6 and abs(traj.speed[-1]) < 1e-9
    assert traj.x.max() < 45.0 - 2.25 - VEHICLE.length / 2


def test_road_boundary_gates_candidates():
    # a boundary 3 m to the left: the left lane change must be refused, the lane keep chosen
    c = Candidates(np.stack([straight_candidates([20.0])[0], straight_candidates([20.0], lateral=0.0)[0] + [0, 0]]),
                   np.array([0.9, 0.1]), np.arange(2), np.zeros(2, int))
    left = c.waypoints.copy()
    left[0, :, 1] = np.linspace(0.5, 3.7, 6)
    c = Candidates(left, c.probabilities, c.intent_ids, c.mode_ids)
    line = np.stack([np.linspace(-20, 100, 50), np.full(50, 3.0)], -1)[None]
    traj = LAYER.plan(c, EgoState(speed=20.0), None, RoadBoundaries(line, np.array([True])))
    verdicts = {v.index: v.verdict for v in traj.verdicts}
    assert verdicts[0] == "off_road" and verdicts[1] == "selected" and traj.selected == 1


_floats = st.one_of(st.floats(-60, 60), st.sampled_from([np.nan, np.inf, -np.inf, 1e12, -1e12, 0.0]))


@settings(max_examples=40, deadline=None, derandomize=True, suppress_health_check=list(HealthCheck))
@given(n=st.integers(0, 6), a=st.integers(0, 4), data=st.data(),
       speed=st.one_of(st.floats(-5, 40), st.sampled_from([np.nan, np.inf, 1e9])),
       overlap_now=st.booleans())
def test_any_input_gives_a_finite_limited_trajectory_or_a_fallback_with_reason(n, a, data, speed, overlap_now):
    way = np.array(data.draw(st.lists(_floats, min_size=n * 12, max_size=n * 12)), float).reshape(n, 6, 2)
    # half the candidates are plausible forward paths, so the refinement path is exercised too
    way[: n // 2] = straight_candidates(np.full(n // 2, 12.0))
    probs = np.array(data.draw(st.lists(st.floats(0, 1), min_size=n, max_size=n)), float)
    boxes = np.array(data.draw(st.lists(_floats, min_size=a * 5, max_size=a * 5)), float).reshape(a, 5)
    boxes[:, 3:] = np.abs(boxes[:, 3:]) % 8 + 0.5
    if overlap_now and a:
        boxes[0] = [0.5, 0.0, 0.0, 4.5, 2.0]
    fut = np.array(data.draw(st.lists(_floats, min_size=a * 12, max_size=a * 12)), float).reshape(a, 2, 2, 3)
    fut = np.repeat(fut, 3, axis=2)
    agents = PredictedAgents(boxes, np.ones(a), np.zeros(a, int), fut, np.full((a, 2), 0.5))
    traj = LAYER.plan(Candidates(way, probs, np.arange(n), np.zeros(n, int)), EgoState(speed=speed, accel=0.0), agents)
    assert traj.is_finite()
    assert traj.duration >= 5.0 - 1e-9
    if traj.status == PlanStatus.FALLBACK:
        assert traj.reasons
        assert traj.speed.min() >= 0.0 and traj.speed[-1] <= traj.speed[0] + 1e-9
    else:
        assert _within_limits(traj)


def test_import_safety_without_torch():
    code = ("import sys; sys.modules['torch'] = None\n"
            "import safety, cogad.safety.pipeline, cogad.safety.screening, cogad.safety.smoothing, cogad.safety.mpc, cogad.safety.profiles, cogad.safety.handoff\n"
            "assert 'torch' not in [m for m in sys.modules if sys.modules[m] is not None]\n"
            "print('ok')")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "ok", out.stderr


def test_containers_validate_their_shapes():
    from cogad.safety.handoff import PlanStatus, Trajectory

    t = np.arange(1, 7) * 0.5
    good = Candidates(np.stack([np.c_[10.0 * t, np.zeros(6)]]), np.ones(1), np.zeros(1, int), np.zeros(1, int))
    good.validate()
    with pytest.raises(ValueError, match="Candidates.probabilities"):
        Candidates(good.waypoints, np.ones(3), good.intent_ids, good.mode_ids).validate()
    with pytest.raises(ValueError, match="Candidates.dt"):
        Candidates(good.waypoints, good.probabilities, good.intent_ids, good.mode_ids, dt=float("nan")).validate()
    agents = PredictedAgents(np.zeros((2, 5)), np.ones(2), np.zeros(2, int), np.zeros((2, 3, 6, 3)), np.ones((2, 3)))
    agents.validate()
    with pytest.raises(ValueError, match="PredictedAgents.boxes"):
        PredictedAgents(np.zeros((2, 4)), np.ones(2), np.zeros(2, int), np.zeros((2, 3, 6, 3)), np.ones((2, 3))).validate()
    with pytest.raises(ValueError, match="PredictedAgents.mode_probs"):
        PredictedAgents(np.zeros((2, 5)), np.ones(2), np.zeros(2, int), np.zeros((2, 3, 6, 3)), np.ones((2, 2))).validate()
    t = np.arange(5) * 0.1
    z = np.zeros(5)
    Trajectory(t, z, z, z, z, z, z, z, z, PlanStatus.FALLBACK).validate()
    with pytest.raises(ValueError, match="Trajectory.x"):
        Trajectory(t, np.zeros(4), z, z, z, z, z, z, z, PlanStatus.FALLBACK).validate()


def test_a_box_that_backs_up_or_whose_forecast_heading_flips_does_not_spin():
    from cogad.safety.densify import densify

    # a candidate crawling forward, then back: its heading stays along its axis, not half a turn round
    way = np.array([[[0.6, 0.0], [0.9, 0.02], [0.7, 0.0], [0.4, -0.02], [0.6, 0.0], [0.9, 0.0]]])
    dense = densify(way, 0.5, 0.5, 0.1, 3.0)
    assert np.abs(np.diff(dense.yaw, axis=1)).max() < np.pi / 2 and np.abs(dense.yaw).max() < 0.3
    # an agent whose box points one way and whose forecast headings the other: the same box, so its
    # track turns the lesser way between forecast steps
    t = np.arange(1, 7) * 0.5
    future = np.stack([20.0 + 5.0 * t, np.zeros(6), np.zeros(6)], -1)[None, None]
    agent = PredictedAgents(np.array([[20.0, 0.0, np.pi - 0.05, 4.5, 2.0]]), np.ones(1), np.zeros(1, int), future,
                            np.ones((1, 1)))
    tracks = agent_tracks(agent, np.arange(31) * 0.1, 0.3, 0.15)
    assert np.abs(np.diff(tracks.yaw, axis=1)).max() < 0.02
