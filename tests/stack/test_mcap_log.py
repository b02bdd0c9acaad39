"""The MCAP hand-off log: what is written reads back as the same ROS 2 messages, in the right frame,
from the library, from `cogad plan` and from a closed-loop episode."""
import json

import numpy as np
import pytest

from cogad import shipped_checkpoint
from cogad.cli import EXIT_OK, main
from cogad.evaluation.closed_loop.runner import EpisodeSpec, run_episode
from cogad.safety.pipeline import SafetyLayer
from cogad.safety.types import Candidates, EgoState, PredictedAgents, RoadBoundaries
from cogad.stack.mcap_log import SCENE_TOPIC, TRAJECTORY_TOPIC, HandoffLog, read_log


def _handoff():
    waypoints = np.stack([np.arange(1, 7) * 5.0, np.zeros(6)], -1)
    candidates = Candidates(waypoints[None], np.ones(1), np.zeros(1, int), np.zeros(1, int))
    return SafetyLayer().plan(candidates, EgoState(10.0)), waypoints


def test_ticks_read_back_in_the_map_frame(tmp_path):
    handoff, raw = _handoff()
    agents = PredictedAgents(np.array([[30.0, 3.5, 0.0, 5.0, 2.0]]), np.ones(1), np.zeros(1, int),
                             np.tile(np.array([30.0, 3.5, 0.0]), (1, 1, 6, 1)), np.ones((1, 1)))
    edges = np.array([[[x, -5.0] for x in range(0, 60, 5)]], float)
    edges[0, 4] = np.nan  # an edge cut where another lane joins: two runs
    pose = (100.0, -20.0, np.pi / 2)  # facing +y in the map
    with HandoffLog(tmp_path / "run.mcap") as log:
        for k in range(3):
            log.write(0.1 * k, handoff, pose, raw, agents=agents, boundaries=RoadBoundaries(edges))
    messages = read_log(tmp_path / "run.mcap")
    assert [topic for topic, _, _ in messages] == [TRAJECTORY_TOPIC, SCENE_TOPIC] * 3
    assert [ns for _, ns, _ in messages][::2] == [0, 100_000_000, 200_000_000]
    trajectory = messages[2][2]
    assert trajectory.header.frame_id == "map" and trajectory.header.stamp.nanosec == 100_000_000
    k = 20  # 1 s into the hand-off: ahead in the ego frame is +y in the map
    point = trajectory.points[k]
    assert point.time_from_start.sec == 1 and point.time_from_start.nanosec == 0
    assert point.pose.position.x == pytest.approx(100.0 - handoff.y[k], abs=1e-6)
    assert point.pose.position.y == pytest.approx(-20.0 + handoff.x[k], abs=1e-6)
    assert point.longitudinal_velocity_mps == pytest.approx(handoff.speed[k], rel=1e-5)
    scene = {entity.id: entity for entity in messages[3][2].entities}
    assert set(scene) == {"ego", "handoff", "network_plan", "agent_truth", "road_edges"}
    assert all(entity.frame_id == "map" for entity in scene.values())
    assert {kv.key: kv.value for kv in scene["handoff"].metadata}["status"] == handoff.status.value
    agent = scene["agent_truth"].cubes[0]
    assert agent.pose.position.x == pytest.approx(100.0 - 3.5) and agent.pose.position.y == pytest.approx(10.0)
    assert len(scene["road_edges"].lines) == 2


def test_an_interrupted_log_leaves_no_file(tmp_path):
    handoff, _ = _handoff()
    with pytest.raises(RuntimeError):
        with HandoffLog(tmp_path / "cut.mcap") as log:
            log.write(0.0, handoff)
            raise RuntimeError("the run stopped")
    assert list(tmp_path.iterdir()) == []


def test_plan_logs_its_tick_in_the_ego_frame(tiny_dataset, tmp_path):
    log = tmp_path / "plan.mcap"
    assert main(["plan", "--data", str(tiny_dataset), "--index", "3", "--boundaries", "ground-truth", "--device", "cpu",
                 "--out", str(tmp_path / "plan.json"), "--log-mcap", str(log)]) == EXIT_OK
    plan = json.loads((tmp_path / "plan.json").read_text())
    (_, _, trajectory), (_, _, scene) = read_log(log)
    assert trajectory.header.frame_id == "base_link"
    assert np.allclose([p.pose.position.x for p in trajectory.points], plan["handoff"]["x"])
    ids = {entity.id for entity in scene.entities}
    assert {"ego", "handoff", "network_plan", "road_edges"} <= ids


def test_a_closed_loop_episode_logs_every_tick(tmp_path):
    log = tmp_path / "episode.mcap"
    result = run_episode(EpisodeSpec("cogad-safe", "highway", 2_000_000, str(shipped_checkpoint()), time_budget_s=1.0,
                                     log_mcap=str(log)), max_ticks=5)
    messages = read_log(log)
    ticks = sum(result["statuses"].values())
    trajectories = [m for topic, _, m in messages if topic == TRAJECTORY_TOPIC]
    assert len(trajectories) == ticks == 5 and all(m.header.frame_id == "map" for m in trajectories)
    scene = [m for topic, _, m in messages if topic == SCENE_TOPIC][-1]
    assert {"ego", "handoff", "network_plan", "agent_truth", "agent_predicted", "road_edges"} <= {e.id for e in scene.entities}
