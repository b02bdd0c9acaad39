"""Plan consistency across ticks (the stitched previous plan) and the fallback's stop in the lane."""
import numpy as np
import pytest

from cogad.safety.config import SafetyConfig
from cogad.safety.handoff import PlanStatus
from cogad.safety.pipeline import SafetyLayer
from cogad.safety.stop_path import lane_path
from cogad.safety.types import Candidates, EgoState, PredictedAgents
from tests.safety.scenes import straight_candidates

LAYER = SafetyLayer(config=SafetyConfig(time_budget_s=10.0))


def _wall(x: float) -> PredictedAgents:
    """Stopped cars across the whole road x metres ahead."""
    ys = np.arange(-8, 9, 2.0)
    boxes = np.stack([np.full_like(ys, x), ys, np.zeros_like(ys), np.full_like(ys, 4.5), np.full_like(ys, 2.0)], -1)
    fut = np.repeat(boxes[:, None, None, :3], 6, 2)
    return PredictedAgents(boxes, np.ones(len(ys)), np.zeros(len(ys), int), fut, np.ones((len(ys), 1)))


def _first_plan():
    c = Candidates(straight_candidates([20.0]), np.ones(1), np.zeros(1, int), np.zeros(1, int))
    plan = LAYER.plan(c, EgoState(20.0))
    assert plan.status == PlanStatus.REFINED_NOMINAL, plan.reasons
    return plan


def _blocked_candidates():
    """Candidates that all swerve into a car beside the ego: nothing new passes."""
    way = straight_candidates([20.0, 20.0])
    way[:, :, 1] = np.linspace(0.5, 3.5, 6)
    return Candidates(way, np.array([0.6, 0.4]), np.arange(2), np.zeros(2, int))


def _car_on_the_left() -> PredictedAgents:
    box = np.array([[0.0, 3.5, 0.0, 4.5, 2.0]])
    t = np.arange(1, 7) * 0.5
    fut = np.c_[20.0 * t, np.full(6, 3.5), np.zeros(6)][None, None]
    return PredictedAgents(box, np.ones(1), np.zeros(1, int), fut, np.ones((1, 1)))


def test_moved_trajectory_starts_where_the_ego_now_is():
    plan = _first_plan()
    k = int(round(0.1 / 0.05))
    later = plan.moved(plan.x[k], plan.y[k], plan.yaw[k], 0.1)
    assert later.t[0] == 0.0 and later.age_s == pytest.approx(0.1)
    assert np.hypot(later.x[0], later.y[0]) < 1e-9 and abs(later.yaw[0]) < 1e-9
    assert later.duration == pytest.approx(plan.duration - 0.1)
    assert later.speed[0] == pytest.approx(plan.speed[k])
    # a point ahead stays the same world point: 0.1 s later, it is 0.1 s of travel closer
    assert later.x[10] == pytest.approx(plan.x[10 + k] - plan.x[k])


def test_previous_plan_is_followed_when_no_new_candidate_passes():
    plan = _first_plan()
    k = int(round(0.1 / 0.05))
    previous = plan.moved(plan.x[k], plan.y[k], plan.yaw[k], 0.1)
    ego = EgoState(float(plan.speed[k]), float(plan.accel[k]))
    reused = LAYER.plan(_blocked_candidates(), ego, _car_on_the_left(), previous=previous)
    assert reused.status == PlanStatus.PREVIOUS_PLAN, reused.reasons
    assert reused.duration >= 5.0 - 1e-9 and reused.is_finite() and reused.age_s == pytest.approx(0.1)
    assert np.allclose(reused.x[:20], previous.x[:20]) and np.allclose(reused.speed[:20], previous.speed[:20])
    # the new candidates' verdicts still come with it: why they were not followed
    assert len(reused.verdicts) == 2 and all(v.verdict != "selected" for v in reused.verdicts)
    # without the previous plan, the same tick falls back
    assert LAYER.plan(_blocked_candidates(), ego, _car_on_the_left()).status == PlanStatus.FALLBACK


@pytest.mark.parametrize("case, reason", [("old", "previous_too_old"), ("blocked", "collides"),
                                          ("left_it", "ego_left_previous_plan"), ("fallback", "previous_was_fallback")])
def test_previous_plan_is_rejected_with_a_reason(case, reason):
    plan = _first_plan()
    k = int(round(0.1 / 0.05))
    previous = plan.moved(plan.x[k], plan.y[k], plan.yaw[k], 0.1)
    agents = _car_on_the_left()
    ego = EgoState(float(plan.speed[k]))
    if case == "old":
        previous = plan.moved(plan.x[k], plan.y[k], plan.yaw[k], 0.1)
        previous = type(previous)(**{**vars(previous), "age_s": 2.0})
    elif case == "blocked":
        agents = _wall(25.0)
    elif case == "left_it":
        previous = plan.moved(plan.x[k], plan.y[k] + 1.5, plan.yaw[k], 0.1)
    else:
        previous = LAYER.fallback(ego, ("test",)).moved(2.0, 0.0, 0.0, 0.1)
    out = LAYER.plan(_blocked_candidates(), ego, agents, previous=previous)
    assert out.status == PlanStatus.FALLBACK
    assert f"previous_plan_rejected:{reason}" in out.reasons


def test_fallback_stops_in_the_lane():
    # the ego 1.2 m right of its lane's centre, its wheel turned right: the stop ends on the centre line
    lane = np.stack([np.linspace(-5.0, 120.0, 60), np.full(60, 1.2)], -1)
    ego = EgoState(20.0, curvature=-0.01)
    stop = LAYER.fallback(ego, ("test",), lane=lane)
    assert stop.status == PlanStatus.FALLBACK and stop.speed[-1] == 0.0
    # it starts with the wheel turned right, so it drifts right a few centimetres before the steering
    # (rate-limited) turns it back toward the lane; it never overshoots the centre line
    assert abs(stop.y[-1] - 1.2) < 0.05 and np.all(stop.y >= -0.05) and np.all(stop.y <= 1.2 + 0.02)
    assert np.abs(stop.curvature).max() < 0.02 and stop.is_finite()
    # along the curvature instead, it would have ended metres to the right
    assert LAYER.fallback(ego, ("test",)).y[-1] < -5.0


def test_a_lane_that_is_not_the_egos_is_refused_with_a_reason():
    far = np.stack([np.linspace(0.0, 100.0, 30), np.full(30, 7.0)], -1)
    stop = LAYER.fallback(EgoState(15.0), ("test",), lane=far)
    assert "fallback_lane_too_far" in stop.reasons and np.allclose(stop.y, 0.0)
    assert lane_path(np.linspace(0, 10, 5), np.full((3, 2), np.nan), 10.0)[0] is None
    across = np.stack([np.zeros(10), np.linspace(-5, 20, 10)], -1)  # a lane crossing the ego's path
    assert lane_path(np.linspace(0, 10, 5), across, 10.0)[1] == "lane_heading_differs"
