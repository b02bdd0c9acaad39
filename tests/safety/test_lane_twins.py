"""Lane twins: the likeliest candidates tried again along the route lane, with their own distances,
and the following twin, at the speed that follows the lane's leader."""
import json

import numpy as np

from cogad.safety.config import SafetyConfig
from cogad.safety.geometry import arc_length
from cogad.safety.handoff import PlanStatus
from cogad.safety.lane_twins import (FOLLOWING_TWIN, IDM_STANDSTILL_GAP_M, LANE_JOIN_MIN_M, LANE_JOIN_S, TWIN_OF,
                                     TWIN_PROBABILITY_SHARE, following_twin, lane_twins)
from cogad.safety.pipeline import SafetyLayer
from cogad.safety.types import Candidates, EgoState, PredictedAgents, RoadBoundaries, VehicleParams
from tests.safety.scenes import car, left_turn, overlap_at_any_instant

T = np.arange(1, 7) * 0.5


def test_a_twin_keeps_its_sources_distances_and_runs_on_the_lane_from_where_the_ego_stands():
    lane = left_turn(np.linspace(0.0, 80.0, 801)) + np.array([0.0, -0.6])  # the ego 0.6 m left of it
    slow = np.stack([4.0 * T, 0.1 * T ** 2], -1)  # slowing to a stop is the planner's own call
    cutting = np.stack([9.0 * T, 0.8 * T ** 2], -1)  # a turn that leaves the lane early
    wide = np.stack([8.0 * T, -1.5 * T], -1)
    candidates = Candidates(np.stack([slow, cutting, wide]), np.array([0.2, 0.5, 0.3]), np.arange(3), np.zeros(3, int))
    twins, source = lane_twins(candidates, lane, 2)
    np.testing.assert_array_equal(source, [1, 2])  # the two likeliest, likeliest first
    np.testing.assert_allclose(twins.probabilities, TWIN_PROBABILITY_SHARE * np.array([0.5, 0.3]))
    for twin, k in zip(twins.waypoints, source):
        off = np.hypot(twin[:, None, 0] - lane[None, :, 0], twin[:, None, 1] - lane[None, :, 1]).min(axis=1)
        joined = T >= LANE_JOIN_S
        assert off[joined].max() < 0.05, off  # on the centre line once joined
        assert 0.2 < off[0] < 0.6  # half way from the ego's offset at 0.5 s
        # the same distance travelled at every waypoint (the sideways join adds a little)
        np.testing.assert_allclose(arc_length(np.vstack([np.zeros(2), twin]))[1:],
                                   arc_length(np.vstack([np.zeros(2), candidates.waypoints[k]]))[1:], rtol=0.02, atol=0.05)
    assert lane_twins(candidates, None, 2) is None and lane_twins(candidates, lane, 0) is None
    assert lane_twins(candidates, np.full((4, 2), np.nan), 2) is None


def test_a_twin_from_a_standstill_joins_the_lane_over_distance_not_time():
    # a car stopped 1 m right of a straight lane sets off at 1.5 m/s^2: over its first second it
    # covers 0.75 m, and a twin that joined in that second asked for a sideways step of 1 m there
    lane = np.stack([np.linspace(-10.0, 80.0, 901), np.full(901, 1.0)], -1)
    start = np.stack([0.75 * T ** 2, 0.0 * T], -1)
    twin = lane_twins(Candidates(start[None], np.ones(1), np.zeros(1, int), np.zeros(1, int)), lane, 1)[0].waypoints[0]
    travelled = 0.75 * T ** 2
    # the offset closes with distance over LANE_JOIN_MIN_M, from the ego's side of the lane, along a
    # cubic that starts along the ego's heading (here the lane's) and is flat where it joins
    u = np.minimum(travelled / LANE_JOIN_MIN_M, 1.0)
    np.testing.assert_allclose(twin[:, 1], 1.0 - (1 - 3 * u ** 2 + 2 * u ** 3), atol=1e-9)
    assert np.abs(np.diff(np.r_[0.0, twin[:, 1]])).max() < 0.35  # no waypoint steps sideways by more


def test_a_twin_sets_off_along_the_egos_heading_not_straight_at_the_lane():
    # the ego 0.5 m beside a straight lane and turned 0.3 rad away from it (heading out of a bend):
    # the twin starts where the car points, as a car can drive it. A twin that closed the offset
    # along a straight line asked for a kink of 0.36 rad at once; smoothing rounded it off outward
    angle = 0.3
    s = np.linspace(-10.0, 80.0, 901)
    lane = np.array([0.0, 0.5]) + s[:, None] * np.array([np.cos(angle), np.sin(angle)])
    crawl = np.stack([1.0 * T, 0.0 * T], -1)  # 0.5 m to the first waypoint
    cruise = np.stack([5.0 * T, 0.0 * T], -1)  # past the join's 8 m within 2 s
    candidates = Candidates(np.stack([crawl, cruise]), np.array([0.6, 0.4]), np.arange(2), np.zeros(2, int))
    twins = lane_twins(candidates, lane, 2)[0].waypoints
    first_heading = np.arctan2(twins[0, 0, 1], twins[0, 0, 0])
    assert abs(first_heading) < 0.05, first_heading
    off = np.abs((twins[1] - [0.0, 0.5]) @ np.array([-np.sin(angle), np.cos(angle)]))
    assert off[5.0 * T >= LANE_JOIN_MIN_M].max() < 1e-9  # on the lane once joined


def test_where_every_candidate_leaves_the_road_its_twin_along_the_lane_is_handed_off_and_named():
    # the network's right and left turns cut junction corners by metres: here its one candidate
    # bends 5 m to the left over a road edge, while the route lane runs straight on
    x = np.arange(0.0, 100.0, 1.0)
    lane = np.stack([x, np.zeros_like(x)], -1)
    edges = RoadBoundaries(np.stack([np.stack([x - 10, np.full_like(x, 3.0)], -1),
                                     np.stack([x - 10, np.full_like(x, -3.0)], -1)]))
    strays = np.stack([10.0 * T, 0.5 * (10.0 * T) ** 2 / 30.0], -1)
    unusable = np.full_like(strays, np.nan)  # dropped by validation: the twin is numbered after it
    candidates = Candidates(np.stack([unusable, strays]), np.ones(2), np.zeros(2, int), np.zeros(2, int))
    ego = EgoState(10.0)
    without = SafetyLayer(config=SafetyConfig(time_budget_s=0.0)).plan(candidates, ego, None, edges, lane=lane)
    assert without.status == PlanStatus.FALLBACK, without.reasons
    plan = SafetyLayer(config=SafetyConfig(time_budget_s=0.0, lane_twins=1)).plan(candidates, ego, None, edges, lane=lane)
    assert plan.status == PlanStatus.REFINED_NOMINAL, plan.reasons
    assert f"{TWIN_OF}1" in plan.reasons and plan.selected == 2
    assert np.abs(plan.y).max() < 0.1 and plan.x[plan.t <= 3.0 + 1e-9][-1] > 25.0  # along the lane, at speed
    verdicts = {v.index: v for v in plan.verdicts}
    assert verdicts[0].verdict.startswith("dropped:") and verdicts[1].verdict == "off_road"
    assert verdicts[1].twin_of == -1 and verdicts[2].verdict == "selected" and verdicts[2].twin_of == 1
    assert json.loads(plan.to_json())["verdicts"][2]["twin_of"] == 1
    # without a lane there is nothing to twin: the verdicts are the caller's candidates only
    alone = SafetyLayer(config=SafetyConfig(time_budget_s=0.0, lane_twins=1)).plan(candidates, ego, None, edges)
    assert alone.status == PlanStatus.FALLBACK and len(alone.verdicts) == 2


def test_the_planners_own_path_is_kept_where_it_keeps_near_the_lane_and_its_twin_taken_where_it_strays():
    # at its source's full probability the twin, on the centre line by construction, won almost
    # every tick, the highway's straight lanes included; at half of it the planner's own path stays
    x = np.arange(0.0, 100.0, 1.0)
    lane = np.stack([x, np.zeros_like(x)], -1)
    layer = SafetyLayer(config=SafetyConfig(time_budget_s=0.0, lane_twins=1))
    near = np.stack([10.0 * T, 0.4 * np.minimum(T, 1.0)], -1)  # 0.4 m beside the centre line
    far = np.stack([10.0 * T, 0.5 * (10.0 * T) ** 2 / 30.0], -1)  # 5 m off it after 30 m
    for path, twin_taken in ((near, False), (far, True)):
        plan = layer.plan(Candidates(path[None], np.ones(1), np.zeros(1, int), np.zeros(1, int)), EgoState(10.0),
                          None, lane=lane)
        assert plan.status == PlanStatus.REFINED_NOMINAL, plan.reasons
        assert (plan.selected == 1) == twin_taken and (f"{TWIN_OF}0" in plan.reasons) == twin_taken


STRAIGHT_LANE = np.stack([np.linspace(-10.0, 150.0, 81), np.zeros(81)], -1)
AT_15 = Candidates(np.stack([15.0 * T, np.zeros(6)], -1)[None], np.ones(1), np.zeros(1, int), np.zeros(1, int))


def _car(x: float, y: float = 0.0, vx: float = 0.0, vy: float = 0.0) -> PredictedAgents:
    return car(x, y, vx, vy, length=5.0)


def _following(agents: PredictedAgents) -> np.ndarray:
    made = following_twin(AT_15, STRAIGHT_LANE, agents, EgoState(15.0), VehicleParams(), 0.3, 0.15)
    assert made is not None and made[1].tolist() == [0]
    return made[0].waypoints[0]


def test_the_following_twin_drives_at_its_sources_speed_on_a_free_lane_and_a_car_beside_it_leads_nothing():
    free = _following(PredictedAgents.empty())
    np.testing.assert_allclose(free[:, 0], 15.0 * T, atol=0.05)
    np.testing.assert_allclose(free, _following(_car(40.0, y=3.7)), atol=1e-9)  # in the next lane


def test_the_following_twin_stops_behind_a_stopped_car_where_the_candidate_runs_into_it():
    vehicle = VehicleParams()
    twin = _following(_car(45.0))
    assert np.all(np.diff(twin[:, 0]) >= 0) and np.diff(twin[:, 0])[-1] < 0.5 * np.diff(twin[:, 0])[0]
    assert twin[-1, 0] + 0.5 * vehicle.length <= 45.0 - 2.5 - 0.5 * IDM_STANDSTILL_GAP_M
    # through the layer: the candidate collides, the following twin is verified and handed off
    plain = SafetyLayer(config=SafetyConfig(time_budget_s=0.0))
    layer = SafetyLayer(config=SafetyConfig(time_budget_s=0.0, following_twin=True))
    assert plain.plan(AT_15, EgoState(15.0), _car(45.0), lane=STRAIGHT_LANE).status == PlanStatus.FALLBACK
    plan = layer.plan(AT_15, EgoState(15.0), _car(45.0), lane=STRAIGHT_LANE)
    assert plan.status == PlanStatus.REFINED_NOMINAL, plan.reasons
    assert FOLLOWING_TWIN in plan.reasons and f"{TWIN_OF}0" in plan.reasons
    assert overlap_at_any_instant(plan, _car(45.0)) is None


def test_the_following_twin_waits_while_a_crossing_car_is_in_the_lane_and_goes_on_after_it():
    # a car crossing the lane at x = 35 m, in it from about 1.2 s to 1.8 s
    twin = _following(_car(35.0, y=-12.0, vy=8.0))
    free = 15.0 * T
    assert twin[2, 0] < free[2] - 1.0  # held back while the car crosses
    assert np.diff(twin[:, 0])[-1] > np.diff(twin[:, 0])[2]  # and picking up again once it has
