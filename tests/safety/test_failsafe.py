"""The fail-safe check: a verified plan is handed off only where a stop branching off it one control
period later runs into no agent the car follows."""
import numpy as np
import pytest

from cogad.safety.config import SafetyConfig
from cogad.safety.failsafe import FAILSAFE_FAILS, FAILSAFE_WAIVED, followed_rows
from cogad.safety.fallback import STOP_COLLIDES
from cogad.safety.handoff import PlanStatus
from cogad.safety.pipeline import SafetyLayer
from cogad.safety.types import Candidates, EgoState, PredictedAgents, VehicleParams
from tests.safety.scenes import tracks_from_poses

CAR = VehicleParams(length=5.0, width=2.0, emergency_brake=5.0)
T = np.arange(1, 7) * 0.5
LANE = np.stack([np.linspace(-20.0, 200.0, 111), np.zeros(111)], -1)


@pytest.fixture(scope="module")
def layers():
    # no wall-clock budget: the verdicts, not the machine's load, decide what is handed off
    return {period: SafetyLayer(CAR, SafetyConfig(failsafe_period_s=period, time_budget_s=0.0)) for period in (0.0, 0.1)}


def overtaking(gap: float, decel: float = 3.0, speed: float = 19.0, lead_speed: float = 13.8):
    """The ego at `speed` changes lane to the left, past a car `gap` ahead in its lane at lead_speed
    that may be braking at `decel` (two modes, even odds): the lane change clears both, as the closed
    loop's rear-ending lane change cleared its forecast."""
    lane_change = np.stack([speed * T, np.where(T < 2.2, 2.0 * (1 - np.cos(np.pi * T / 2.2)), 4.0)], -1)
    candidates = Candidates(lane_change[None], np.ones(1), np.zeros(1, int), np.zeros(1, int))
    holding = np.c_[gap + lead_speed * T, np.zeros(6), np.zeros(6)]
    stop_t = lead_speed / decel
    braking = np.c_[gap + np.where(T < stop_t, lead_speed * T - 0.5 * decel * T ** 2, lead_speed * stop_t / 2),
                    np.zeros(6), np.zeros(6)]
    agents = PredictedAgents(np.array([[gap, 0.0, 0.0, 5.0, 2.0]]), np.ones(1), np.zeros(1, int),
                             np.stack([holding, braking])[None], np.array([[0.5, 0.5]]))
    return candidates, EgoState(speed), agents


def test_a_plan_that_leaves_no_stop_one_tick_later_is_not_handed_off(layers):
    candidates, ego, agents = overtaking(gap=16.0)
    unchecked = layers[0.0].plan(candidates, ego, agents, lane=LANE)
    assert unchecked.status is PlanStatus.REFINED_NOMINAL  # the lane change verifies
    checked = layers[0.1].plan(candidates, ego, agents, lane=LANE)
    assert checked.status is PlanStatus.FALLBACK
    assert checked.verdicts[0].verdict == f"refine_failed:{FAILSAFE_FAILS}"
    # the stop is taken while one is still free: the emergency stop runs into nothing
    assert checked.emergency and not any(r.startswith(STOP_COLLIDES) for r in checked.reasons)


def test_where_no_stop_is_left_from_now_the_check_is_waived_and_says_so(layers):
    candidates, ego, agents = overtaking(gap=14.0)
    checked = layers[0.1].plan(candidates, ego, agents, lane=LANE)
    assert checked.status is PlanStatus.REFINED_NOMINAL
    assert FAILSAFE_WAIVED in checked.reasons


def test_the_stitched_previous_plan_is_checked_too(layers):
    candidates, ego, agents = overtaking(gap=16.0)
    previous = layers[0.0].plan(candidates, ego, agents, lane=LANE)
    none = Candidates(np.zeros((0, 6, 2)), np.zeros(0), np.zeros(0, int), np.zeros(0, int))
    unchecked = layers[0.0].plan(none, ego, agents, previous=previous.moved(0.0, 0.0, 0.0, 0.0), lane=LANE)
    assert unchecked.status is PlanStatus.PREVIOUS_PLAN
    checked = layers[0.1].plan(none, ego, agents, previous=previous.moved(0.0, 0.0, 0.0, 0.0), lane=LANE)
    assert checked.status is PlanStatus.FALLBACK
    assert f"previous_plan_rejected:{FAILSAFE_FAILS}" in checked.reasons


def test_only_agents_ahead_heading_the_ego_s_way_are_followed():
    # ahead along the ego's way; ahead but crossing; ahead and oncoming; behind along its way
    x0 = np.array([20.0, 20.0, 20.0, -15.0])
    yaw0 = np.array([0.1, np.pi / 2, np.pi, 0.0])
    xy = np.stack([np.stack([np.full(3, x), np.zeros(3)], -1) for x in x0])
    tracks = tracks_from_poses(xy, np.repeat(yaw0[:, None], 3, 1), np.full(4, 4.5), np.full(4, 2.0))
    assert followed_rows(tracks).tolist() == [0]


def test_the_check_needs_a_whole_number_of_screening_steps():
    with pytest.raises(ValueError, match="failsafe_period_s"):
        SafetyConfig(failsafe_period_s=0.15).validate()
    SafetyConfig(failsafe_period_s=0.2).validate()
    SafetyConfig(failsafe_period_s=0.0).validate()
