"""Golden values for the open-loop metrics under both protocols, and for the perception scores."""
import numpy as np
import pytest

from cogad.evaluation.open_loop.metrics import (
    OpenLoopInputs, at_horizons, collision_per_step, open_loop_metrics, path_headings,
)
from cogad.evaluation.open_loop.perception_scores import (average_precision, chamfer, greedy_match,
                                                          nuscenes_average_precision)
from cogad.evaluation.open_loop.evaluator import constant_velocity_plan


def test_l2_protocols_on_a_hand_computed_case():
    # per-step errors 0.1 .. 0.6 m for sample 0; sample 1 misses its last two steps with errors 1.0
    per_step = np.array([[0.1, 0.2, 0.3, 0.4, 0.5, 0.6], [1.0, 1.0, 1.0, 1.0, 0.0, 0.0]])
    mask = np.array([[True] * 6, [True] * 4 + [False] * 2])
    stp3 = at_horizons(per_step, mask, "stp3")  # sample 1 is left out (incomplete future)
    assert stp3["1s"] == pytest.approx(0.15) and stp3["2s"] == pytest.approx(0.25) and stp3["3s"] == pytest.approx(0.35)
    assert stp3["avg"] == pytest.approx(0.25)
    uniad = at_horizons(per_step, mask, "uniad")  # value at step 2k over all samples, missing = 0
    assert uniad["1s"] == pytest.approx((0.2 + 1.0) / 2) and uniad["2s"] == pytest.approx((0.4 + 1.0) / 2)
    assert uniad["3s"] == pytest.approx((0.6 + 0.0) / 2)
    with pytest.raises(ValueError, match="protocol"):
        at_horizons(per_step, mask, "nuplan")


def test_collision_uses_the_simulators_car_centred_on_the_waypoint():
    plan = np.array([[[10.0, 0.0]]])  # one step: the 5 x 2 m ego box spans x 7.5 .. 12.5
    agents = np.array([[[0, 0, 0, 4.0, 2.0, 0, 0]]], float)
    for agent_x, hit in ((14.5, True), (14.6, False), (5.5, True), (5.4, False)):
        fut = np.array([[[[agent_x, 0.0, 0.0]]]])
        assert collision_per_step(plan, agents, fut, np.ones((1, 1, 1), bool))[0, 0] == hit, agent_x


def test_the_ego_box_turns_with_the_planned_path():
    # a plan heading 90 degrees left: the 5 m length lies along y (x -1..1), so an agent 3.2 m to the
    # side (x 1.2..5.2) misses it, which an unrotated box (x -2.5..2.5) would hit; one ahead along y hits
    plan = np.array([[[0.0, 5.0], [0.0, 10.0]]])
    agents = np.array([[[0, 0, 0, 4.0, 2.0, 0, 0]]], float)
    beside = np.array([[[[3.2, 10.0, 0.0], [3.2, 10.0, 0.0]]]])
    ahead = np.array([[[[0.0, 13.4, np.pi / 2], [0.0, 13.4, np.pi / 2]]]])
    mask = np.ones((1, 1, 2), bool)
    assert not collision_per_step(plan, agents, beside, mask)[0, 1]
    assert collision_per_step(plan, agents, ahead, mask)[0, 1]
    assert np.allclose(path_headings(plan), np.pi / 2)
    # a stopped plan keeps the last heading
    assert np.allclose(path_headings(np.array([[[0.0, 5.0], [0.0, 5.0]]])), np.pi / 2)


def test_stp3_collision_ignores_steps_where_the_recorded_ego_collides():
    t = np.arange(1, 7) * 0.5
    truth = np.stack([10 * t, np.zeros(6)], -1)[None]
    agents = np.array([[[0, 0, 0, 4.0, 2.0, 0, 0]]], float)
    fut = np.zeros((1, 1, 6, 3))
    fut[0, 0, :, 0] = 10 * t  # the agent sits on the recorded ego path at every step from 1 s
    fut[0, 0, :2, 0] = 100.0
    x = OpenLoopInputs(truth.copy(), np.concatenate([truth, np.zeros((1, 6, 1))], -1), np.ones((1, 6), bool), agents,
                       fut, np.ones((1, 1, 6), bool))
    m = open_loop_metrics(x)
    assert m["stp3"]["collision_pct"]["3s"] == 0.0  # excluded: the ground truth itself collides there
    assert m["uniad"]["collision_pct"]["3s"] == 100.0
    assert m["stp3"]["l2_m"]["avg"] == 0.0


def test_constant_velocity_baseline():
    plan = constant_velocity_plan(np.array([10.0]), 6, 0.5)
    assert np.allclose(plan[0, :, 0], [5, 10, 15, 20, 25, 30]) and np.all(plan[..., 1] == 0)


def test_average_precision_golden():
    # 3 truths; predictions by score: TP, FP, TP, TP -> precision 1, .5, .67, .75 at recall 1/3, 1/3, 2/3, 1
    ap = average_precision(np.array([0.9, 0.8, 0.7, 0.6]), np.array([True, False, True, True]), 3)
    assert ap == pytest.approx(1 / 3 * 1.0 + 1 / 3 * 0.75 + 1 / 3 * 0.75)
    assert np.isnan(average_precision(np.zeros(0), np.zeros(0, bool), 0))


def test_nuscenes_average_precision_clips_low_recall_and_precision():
    # perfect detections: 1 at every recall point
    assert nuscenes_average_precision(np.array([0.9, 0.8]), np.array([True, True]), 2) == pytest.approx(1.0)
    # precision 0.1 everywhere is no better than the floor: 0
    flags = np.zeros(100, bool)
    flags[::10] = True
    assert nuscenes_average_precision(np.linspace(1, 0, 100), flags, 10) == pytest.approx(0.0, abs=0.02)
    # recall only up to 0.1 is clipped away entirely, where all-point AP still counts it
    one = (np.array([0.9]), np.array([True]), 10)
    assert nuscenes_average_precision(*one) == 0.0 and average_precision(*one) == pytest.approx(0.1)


def test_greedy_matching_and_chamfer():
    dist = np.array([[0.2, 3.0], [0.1, 0.9]])
    tp = greedy_match(dist, np.array([0.9, 0.5]), 1.0)
    assert tp.tolist() == [True, True]  # the higher score takes truth 0, the other takes truth 1
    a = np.stack([np.linspace(0, 10, 11), np.zeros(11)], -1)[None]
    b = a + np.array([0.0, 1.0])
    assert chamfer(a, b)[0, 0] == pytest.approx(1.0)
