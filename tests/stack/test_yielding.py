"""The cars that would drive into the ego where it stands, and those that give way to its route, are
forecast to stop short of it where they can brake in time."""
import numpy as np
import pytest

from cogad.safety.config import SafetyConfig
from cogad.safety.handoff import PlanStatus
from cogad.safety.pipeline import SafetyLayer
from cogad.safety.types import Candidates, EgoState, PredictedAgents
from cogad.stack.lane_following import LaneGraph
from cogad.stack.occupancy import merged
from cogad.stack.yielding import (RIGHT_OF_WAY_GAP_M, YIELD_GAP_M, courteous_lane_changes, right_of_way_agents,
                                 yielding_agents)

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
    car(4.0, 0.0, vx=1.0, steps=10),     # touching it ahead, driving off at walking pace
], ids=["too-fast", "next-lane", "opposing", "ahead", "touching", "walking-off"])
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


# The right of way: the ego drives along +x (its route), a road crosses it at x = 20 m, running -y.
ROUTE = np.c_[np.linspace(0.0, 60.0, 61), np.zeros(61)]
CROSSING = np.c_[np.full(61, 20.0), np.linspace(30.0, -30.0, 61)]


def _crossing_map(ego_priority: int, crossing_priority: int) -> LaneGraph:
    return LaneGraph.from_centrelines([ROUTE, CROSSING], [ego_priority, crossing_priority])


def _crosser(speed: float = 8.0, y: float = 20.0) -> PredictedAgents:
    return car(20.0, y, vy=-speed, steps=10)


def test_a_car_on_a_lower_lane_is_held_short_of_the_egos_route():
    """8 m/s, 20 m from the route: it can stop at 5 m/s^2, so it gives way and waits beside it."""
    agent = _crosser()
    held = right_of_way_agents(agent, _crossing_map(1, 0), ROUTE, LENGTH, WIDTH)
    front = held.futures[0, 0, :, 1] - agent.boxes[0, 3] / 2  # its front, heading -y
    assert agent.futures[0, 0, -1, 1] < 0.0  # forecast as it drives, it crosses the route
    assert WIDTH / 2 + RIGHT_OF_WAY_GAP_M - 1e-9 <= front.min() < WIDTH / 2 + RIGHT_OF_WAY_GAP_M + 0.3
    np.testing.assert_allclose(held.futures[0, 0, :, 0], 20.0)


@pytest.mark.parametrize("priorities, agent", [
    ((1, 1), _crosser()),           # the same priority: no right of way either side
    ((1, 3), _crosser()),           # the crossing road has the right of way
    ((1, 0), _crosser(20.0, 12.0)),  # lower, but too fast to stop in the 7 m left
], ids=["same", "higher", "too-fast"])
def test_a_car_that_need_not_or_cannot_give_way_keeps_its_forecast(priorities, agent):
    held = right_of_way_agents(agent, _crossing_map(*priorities), ROUTE, LENGTH, WIDTH)
    np.testing.assert_array_equal(held.futures, agent.futures)


def test_without_the_maps_priorities_nothing_gives_way():
    agent = _crosser()
    no_priorities = LaneGraph.from_centrelines([ROUTE, CROSSING])
    np.testing.assert_array_equal(right_of_way_agents(agent, no_priorities, ROUTE, LENGTH, WIDTH).futures, agent.futures)
    with pytest.raises(ValueError, match="one per lane"):
        LaneGraph.from_centrelines([ROUTE, CROSSING], [1])


def test_a_waiting_car_in_the_route_already_stands_and_a_moving_one_drives_on():
    waiting = _crosser(0.5, 2.0)  # its front 1.5 m into the ego's box along the route, at walking pace
    moving = _crosser(6.0, 2.0)
    lanes = _crossing_map(1, 0)
    np.testing.assert_allclose(right_of_way_agents(waiting, lanes, ROUTE, LENGTH, WIDTH).futures[0, 0, :, :2],
                               np.broadcast_to([20.0, 2.0], (10, 2)))
    np.testing.assert_array_equal(right_of_way_agents(moving, lanes, ROUTE, LENGTH, WIDTH).futures, moving.futures)


def test_only_the_mode_that_turns_onto_a_lower_lane_gives_way():
    """A car on an approach of the ego's priority, 8 m short of where its road branches: on straight
    (the same priority, crossing the route at x = 20 m), or onto a lower lane that slants across it
    at x = 26 m. Only the mode that turns is held short of the route."""
    approach = np.c_[np.full(19, 20.0), np.linspace(30.0, 12.0, 19)]
    on = np.c_[np.full(43, 20.0), np.linspace(12.0, -30.0, 43)]
    turn = np.c_[np.linspace(20.0, 35.0, 31), np.linspace(12.0, -18.0, 31)]
    lanes = LaneGraph.from_centrelines([ROUTE, approach, on, turn], [1, 1, 1, 0])
    t = np.arange(1, 11) * 0.5
    travelled = 8.0 * t  # from y = 20 m down the approach, then along each branch
    straight = np.stack([np.full(10, 20.0), 20.0 - travelled, np.full(10, -np.pi / 2)], -1)
    slant = np.array([2.0, -4.0]) / np.hypot(2.0, -4.0)
    past = np.maximum(travelled - 8.0, 0.0)
    turning = np.stack([20.0 + past * slant[0], np.maximum(20.0 - travelled, 12.0) + past * slant[1],
                        np.where(past > 0, np.arctan2(slant[1], slant[0]), -np.pi / 2)], -1)
    agent = PredictedAgents(np.array([[20.0, 20.0, -np.pi / 2, 4.5, 2.0]]), np.ones(1), np.zeros(1, int),
                            np.stack([straight, turning])[None], np.full((1, 2), 0.5))
    held = right_of_way_agents(agent, lanes, ROUTE, LENGTH, WIDTH)
    np.testing.assert_array_equal(held.futures[0, 0], agent.futures[0, 0])
    assert agent.futures[0, 1, -1, 1] < -10.0  # forecast as it drives, the turn crosses the route
    assert held.futures[0, 1, :, 1].min() > WIDTH / 2  # held, it waits on the route's left


ROUTE_X = np.stack([np.arange(-20.0, 200.0, 2.0), np.zeros(110)], -1)  # the ego's lane, straight along x
TWO_LANES = LaneGraph.from_centrelines([np.c_[np.linspace(-30.0, 200.0, 231), np.full(231, y)] for y in (0.0, -4.0)])


def _ramp_car(x: float, y: float, speed: float, drift: float) -> PredictedAgents:
    """A car at (x, y) driving +x at `speed` with two modes: holding its lane, and drifting towards
    the ego's lane at `drift` [m/s] (ten 0.5 s steps)."""
    t = np.arange(1, 11) * 0.5
    stay = np.stack([x + speed * t, np.full(10, y), np.zeros(10)], -1)
    cut = np.stack([x + speed * t, y + np.sign(-y) * np.minimum(drift * t, abs(y)), np.zeros(10)], -1)
    return PredictedAgents(np.array([[x, y, 0.0, 4.5, 2.0]]), np.ones(1), np.zeros(1, int), np.stack([stay, cut])[None],
                           np.array([[0.4, 0.6]]))


def test_a_lane_change_that_would_make_the_ego_brake_hard_keeps_the_car_in_its_lane():
    # a ramp car 16 m ahead, 4 m to the right, 4 m/s slower than the ego at 22 m/s: the ego behind it
    # would brake at over 30 m/s^2 by IDM, so by MOBIL the car does not change lanes; both modes keep
    # their progress and the lane
    agent = _ramp_car(16.0, -4.0, 18.0, drift=1.5)
    held = courteous_lane_changes(agent, ROUTE_X, 22.0, LENGTH, TWO_LANES)
    assert np.abs(agent.futures[0, 1, :, 1]).min() < 1.0  # as forecast, it ends in the ego's lane
    np.testing.assert_allclose(held.futures[0, 1, :, 1], -4.0, atol=1e-6)
    np.testing.assert_allclose(held.futures[0, 1, :, 0], agent.futures[0, 1, :, 0], atol=1e-6)
    np.testing.assert_array_equal(held.futures[0, 0], agent.futures[0, 0])


@pytest.mark.parametrize("agent, ego_speed", [
    (_ramp_car(70.0, -4.0, 22.0, drift=1.5), 22.0),   # far ahead at the ego's speed: a safe change by MOBIL
    (_ramp_car(16.0, -2.5, 18.0, drift=1.5), 22.0),   # changing lanes already, across the lane line
    (_ramp_car(-12.0, -4.0, 26.0, drift=1.5), 22.0),  # behind the ego
], ids=["safe-gap", "changing-already", "behind"])
def test_a_lane_change_mobil_allows_keeps_its_forecast(agent, ego_speed):
    np.testing.assert_array_equal(courteous_lane_changes(agent, ROUTE_X, ego_speed, LENGTH, TWO_LANES).futures, agent.futures)


def test_a_car_crossing_the_route_is_no_lane_change():
    crossing = car(16.0, -12.0, vy=8.0, steps=10)
    np.testing.assert_array_equal(courteous_lane_changes(crossing, ROUTE_X, 22.0, LENGTH, TWO_LANES).futures,
                                  crossing.futures)


def test_a_car_whose_lane_runs_into_the_route_is_no_lane_change():
    """An entry lane 4 m to the right that bends into the ego's lane 20 m on (a roundabout's entry
    into its ring): the car follows its lane there, MOBIL does not judge it, and its forecast
    stands; so does every car where no map is given, and one on none of the map's lanes."""
    x = np.linspace(-30.0, 40.0, 71)
    entry = np.c_[x, np.where(x < 20.0, -4.0, -4.0 + 4.0 * np.minimum((x - 20.0) / 10.0, 1.0))]
    joining = LaneGraph.from_centrelines([np.c_[np.linspace(-30.0, 200.0, 231), np.zeros(231)], entry])
    agent = _ramp_car(16.0, -4.0, 18.0, drift=1.5)
    for lanes in (joining, None, LaneGraph.from_centrelines([np.c_[np.linspace(-30.0, 200.0, 231), np.zeros(231)]])):
        np.testing.assert_array_equal(courteous_lane_changes(agent, ROUTE_X, 22.0, LENGTH, lanes).futures, agent.futures)
    assert not np.array_equal(courteous_lane_changes(agent, ROUTE_X, 22.0, LENGTH, TWO_LANES).futures, agent.futures)


def test_the_stack_screens_a_cut_in_that_mobil_forbids_in_the_cars_own_lane():
    """Through screened_agents on a two-lane road: the network's detection of a ramp car 16 m ahead,
    whose likelier mode drifts into the ego's lane, is screened in its own lane once the ego's route
    is given; without the route it is screened as forecast."""
    from cogad.sim.raster import BevRenderer, BevSpec, SensorFrame
    from cogad.sim.road_map import RoadMap
    from cogad.stack.planner import screened_agents

    spec = BevSpec()
    # the car 4 m/s slower than the ego at 22 m/s: in the ego's frame it drew nearer over the history
    boxes = [np.array([16.0 + 4.0 * h, -4.0, 0.0, 4.5, 2.0]) for h in spec.history_s]  # oldest first
    renderer = BevRenderer(spec, RoadMap((), np.zeros(0, np.int8), np.zeros((0, 4, 2)), np.zeros((0, 2, 2))))
    raster = renderer.render([SensorFrame(np.zeros(2), 0.0, b[None]) for b in boxes]).astype(np.float32)
    detection = _ramp_car(16.0, -4.0, 18.0, drift=1.5)
    kwargs = dict(horizon_s=5.0, ego_box=(LENGTH, WIDTH), route=ROUTE_X)
    road = screened_agents(detection, raster, spec, 22.0, lanes=TWO_LANES, **kwargs)
    assert road.count >= 1 and np.abs(road.futures[..., 1]).min() > 3.0  # no mode enters the ego's lane
    unheld = screened_agents(detection, raster, spec, 22.0, lanes=TWO_LANES, horizon_s=5.0)
    assert np.abs(unheld.futures[..., 1]).min() < 1.0  # without the route, the cut-in mode is screened as forecast
