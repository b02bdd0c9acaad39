"""The cars that would drive into the ego where it stands are forecast to stop short of it where
they can brake in time."""
import numpy as np
import pytest

from cogad.safety.config import SafetyConfig
from cogad.safety.handoff import PlanStatus
from cogad.safety.pipeline import SafetyLayer
from cogad.safety.types import Candidates, EgoState
from cogad.stack.occupancy import merged
from cogad.stack.yielding import YIELD_GAP_M, yielding_agents

from tests.safety.scenes import car, straight_candidates

LAYER = SafetyLayer(config=SafetyConfig(time_budget_s=0.0))
LENGTH, WIDTH = LAYER.screen_box


def test_a_follower_that_can_brake_in_time_stops_behind_the_ego():
    behind = car(-14.0, 0.3, vx=6.0, steps=10)
    held = yielding_agents(behind, LENGTH, WIDTH)
    front = behind.futures[0, 0, :, 0] + behind.boxes[0, 3] / 2
    front_held = held.futures[0, 0, :, 0] + behind.boxes[0, 3] / 2
    limit = -LENGTH / 2 - YIELD_GAP_M
    assert front.max() > 0.0  # forecast as it drives, it runs into the ego
    assert limit - 0.3 < front_held.max() <= limit  # held a gap short of the ego's rear (to the search's step)
    before = front < limit - 0.3
    np.testing.assert_allclose(held.futures[0, 0, before], behind.futures[0, 0, before])  # untouched until then
    np.testing.assert_allclose(held.futures[0, 0, :, 1:], behind.futures[0, 0, :, 1:])  # in its lane, its heading


def test_a_crossing_car_stops_beside_an_ego_standing_in_its_way():
    crossing = car(3.0, 20.0, vy=-7.0, steps=10)  # from the left, into the ego's side
    held = yielding_agents(crossing, LENGTH, WIDTH)
    nearest = held.futures[0, 0, :, 1] - crossing.boxes[0, 3] / 2  # its front, heading -y
    assert crossing.futures[0, 0, -1, 1] < -10.0
    assert WIDTH / 2 + YIELD_GAP_M <= nearest.min() < WIDTH / 2 + YIELD_GAP_M + 0.3
    np.testing.assert_allclose(held.futures[0, 0, :, 0], 3.0)


@pytest.mark.parametrize("agent", [
    car(-8.0, 0.0, vx=20.0, steps=10),   # too close to stop at 5 m/s^2 from 20 m/s
    car(-14.0, 3.2, vx=6.0, steps=10),   # passing in the next lane, 0.6 m beside the ego's box
    car(-14.0, 0.0, vx=-6.0, steps=10),  # behind, driving away the other way
    car(14.0, 0.0, vx=6.0, steps=10),    # ahead, driving away
    car(-3.0, 0.0, vx=6.0, steps=10),    # touching the ego's box already
], ids=["too-fast", "next-lane", "opposing", "ahead", "touching"])
def test_every_other_agent_keeps_its_forecast(agent):
    np.testing.assert_array_equal(yielding_agents(agent, LENGTH, WIDTH).futures, agent.futures)


def test_only_the_car_that_would_run_into_the_ego_is_held():
    agents = merged(car(-14.0, 0.0, vx=6.0, steps=10), car(20.0, 4.0, vx=-8.0, steps=10))
    held = yielding_agents(agents, LENGTH, WIDTH)
    assert not np.array_equal(held.futures[0], agents.futures[0])
    np.testing.assert_array_equal(held.futures[1], agents.futures[1])


def test_a_waiting_ego_may_creep_on_with_its_follower_held_behind_it():
    """A standing ego and a car 14 m behind at 6 m/s: forecast at its speed, it runs into whatever
    the ego does at walking pace, and the layer falls back to a stop that it flags as colliding; held
    behind the ego, the creeping candidate is handed off."""
    ego = EgoState(speed=0.0)
    creep = Candidates(straight_candidates([1.0]), np.ones(1), np.zeros(1, int), np.zeros(1, int))
    behind = car(-14.0, 0.0, vx=6.0, steps=10)
    LAYER.reset()
    raw = LAYER.plan(creep, ego, behind)
    assert raw.status == PlanStatus.FALLBACK
    assert any(r.startswith("emergency_stop_collides") for r in raw.reasons)
    LAYER.reset()
    held = LAYER.plan(creep, ego, yielding_agents(behind, LENGTH, WIDTH))
    assert held.status == PlanStatus.REFINED_NOMINAL, held.reasons
