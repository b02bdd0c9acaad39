"""Unusable input is never an empty road, and the fallback starts from the measured state, never
reverses, and says when even the emergency stop collides."""
import json
import time
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from cogad.safety.handoff import PlanStatus
from cogad.safety.pipeline import SafetyLayer
from cogad.safety.config import SafetyConfig
from cogad.safety.types import Candidates, EgoState, PredictedAgents, RoadBoundaries, VehicleParams

from tests.safety.scenes import car, overlap_at_any_instant, straight_candidates

LAYER = SafetyLayer(config=SafetyConfig(time_budget_s=0.0))


def _straight(speed: float, count: int = 1) -> Candidates:
    way = straight_candidates([speed] * count)
    return Candidates(way, np.full(count, 1.0 / count), np.arange(count), np.zeros(count, int))


def _car(x: float, y: float = 0.0, length: float = 4.5, width: float = 2.0, speed: float = 0.0) -> PredictedAgents:
    return car(x, y, vx=speed, length=length, width=width)


def _with(agents: PredictedAgents, **changes) -> SimpleNamespace:
    """The agents with some arrays replaced, bypassing the container's own checks (as a caller's
    duck-typed object or a corrupted message would)."""
    fields = dict(boxes=agents.boxes.copy(), confidence=agents.confidence.copy(), classes=agents.classes.copy(),
                  futures=agents.futures.copy(), mode_probs=agents.mode_probs.copy(), dt=agents.dt)
    fields.update(changes)
    return SimpleNamespace(**fields, count=len(fields["boxes"]))


def _ends_before(traj, x_limit: float) -> bool:
    return float(np.max(traj.x)) + LAYER.vehicle.length / 2 < x_limit


@pytest.mark.parametrize("length", [-4.5, 0.0, 150.0, 1e12, float("nan"), float("inf")])
def test_a_car_of_unusable_size_is_still_screened(length):
    agents = _car(30.0)
    agents.boxes[0, 3] = length
    plan = LAYER.plan(_straight(15.0), EgoState(15.0), agents)
    assert plan.status != PlanStatus.REFINED_NOMINAL or _ends_before(plan, 30.0 - 2.25)
    assert "agent_0_size_unusable_largest_of_class" in plan.reasons
    assert "agent_0_size_unusable_largest_of_class" in json.loads(plan.to_json())["reasons"]


@pytest.mark.parametrize("field, value, reason", [
    ("confidence", np.array([np.nan]), "agent_0_confidence_unusable_taken_as_1"),
    ("mode_probs", np.array([[np.nan]]), "agent_0_mode_probability_unusable_taken_as_1"),
])
def test_a_nan_probability_keeps_the_agent(field, value, reason):
    agents = _with(_car(30.0), **{field: value})
    plan = LAYER.plan(_straight(15.0), EgoState(15.0), agents)
    assert reason in plan.reasons
    assert plan.status != PlanStatus.REFINED_NOMINAL or _ends_before(plan, 27.75)


def test_repairs_leave_the_callers_arrays_as_they_were():
    """A repaired confidence, size or forecast is the layer's own copy: the caller's message (which
    it may log or hand to another consumer) keeps what it said."""
    agents = _with(_car(30.0), confidence=np.array([np.nan]), mode_probs=np.array([[2.0]]))
    agents.boxes[0, 3] = -4.5
    agents.futures[0, 0, 3:] = np.nan
    before = {name: np.array(getattr(agents, name), copy=True) for name in ("boxes", "confidence", "futures", "mode_probs")}
    plan = LAYER.plan(_straight(15.0), EgoState(15.0), agents)
    assert {"agent_0_confidence_unusable_taken_as_1", "agent_0_size_unusable_largest_of_class",
            "agent_0_forecast_unusable_held"} <= set(plan.reasons)
    for name, value in before.items():
        np.testing.assert_array_equal(getattr(agents, name), value, err_msg=name)


def test_a_broken_forecast_holds_the_agent_where_it_was_last_seen():
    agents = _car(30.0)
    agents.futures[0, 0, 2:] = 1e12  # from 1.5 s on the forecast is garbage
    plan = LAYER.plan(_straight(15.0), EgoState(15.0), agents)
    assert "agent_0_forecast_unusable_held" in plan.reasons
    assert plan.status != PlanStatus.REFINED_NOMINAL or _ends_before(plan, 27.75)


def test_an_unknown_heading_becomes_a_box_that_covers_every_heading():
    agents = _car(30.0)
    agents.boxes[0, 2] = np.nan
    plan = LAYER.plan(_straight(15.0), EgoState(15.0), agents)
    assert "agent_0_heading_unusable_square_box" in plan.reasons


@pytest.mark.parametrize("boxes", [np.array([[np.nan, 0.0, 0.0, 4.5, 2.0]]), np.array([[None, 0.0, 0.0, 4.5, 2.0]]),
                                   np.array([[1e12, 0.0, 0.0, 4.5, 2.0]])])
def test_an_agent_without_a_usable_position_stops_the_car(boxes):
    agents = _with(_car(30.0), boxes=boxes)
    plan = LAYER.plan(_straight(15.0), EgoState(15.0), agents)
    assert plan.status == PlanStatus.FALLBACK and plan.emergency
    assert any(r.startswith("world_unusable:agents_without_position:0") for r in plan.reasons)


def test_agents_of_the_wrong_shape_stop_the_car():
    agents = _with(_car(30.0), futures=np.zeros((1, 1, 6, 2)))  # poses without a yaw
    plan = LAYER.plan(_straight(15.0), EgoState(15.0), agents)
    assert plan.status == PlanStatus.FALLBACK
    assert any(r.startswith("world_unusable:agents_bad_shape") for r in plan.reasons)


@pytest.mark.parametrize("points, why", [
    (np.zeros((2, 5, 3)), "boundaries_unusable:polylines_of_shape"),
    (np.full((2, 5, 2), np.nan), "boundaries_unusable:no_finite_segment"),
    ([["left", "edge"]], "boundaries_unusable:not_numbers"),
])
def test_road_edges_that_cannot_be_read_stop_the_car_rather_than_leave_the_road_unchecked(points, why):
    """Edges given and none readable were taken as a road without edges: every candidate passed the
    road check, and the plan was nominal with no reason."""
    plan = LAYER.plan(_straight(15.0), EgoState(15.0), None, RoadBoundaries(points))
    assert plan.status == PlanStatus.FALLBACK
    assert any(r.startswith(why) for r in plan.reasons)
    assert _ends_before(plan, 1e9) and plan.speed[-1] == 0.0


def test_road_edges_with_some_points_not_finite_are_checked_on_the_rest_and_said_so():
    """An edge 3 m to the left with one NaN point: its other segments still refuse a lane change into
    it, the lane keep is handed off, and the reason names what was dropped."""
    edge = np.array([[[0.0, 3.0], [25.0, 3.0], [50.0, 3.0], [np.nan, 3.0], [100.0, 3.0]]])
    keep, left = straight_candidates([15.0])[0], straight_candidates([15.0])[0] + np.c_[np.zeros(6), np.linspace(0.7, 4.0, 6)]
    candidates = Candidates(np.stack([left, keep]), np.array([0.6, 0.4]), np.arange(2), np.zeros(2, int))
    plan = LAYER.plan(candidates, EgoState(15.0), None, RoadBoundaries(edge))
    assert plan.status == PlanStatus.REFINED_NOMINAL and plan.selected == 1
    assert plan.verdicts[0].verdict == "off_road"
    assert "boundaries_repaired:2_segments_not_finite_dropped" in plan.reasons


_LANE = np.stack([np.linspace(-20.0, 120.0, 141), np.zeros(141)], -1)
_LANE_LAYER = SafetyLayer(config=SafetyConfig(time_budget_s=0.0, road_check="lane"))


@pytest.mark.parametrize("lanes, widths, why", [
    ((_LANE,), (), "boundaries_unusable:0_lane_widths_for_1_lanes"),
    ((_LANE,), (0.0,), "boundaries_unusable:lane_width_not_positive"),
    ((_LANE[:, :1],), (4.0,), "boundaries_unusable:lane_of_shape"),
    ((np.full((5, 2), np.nan),), (4.0,), "boundaries_unusable:no_finite_lane_segment"),
    ((["left", "lane"],), (4.0,), "boundaries_unusable:lanes_not_numbers"),
])
def test_lanes_that_cannot_be_read_stop_the_car_rather_than_leave_the_road_to_the_edges(lanes, widths, why):
    """Lanes given and unreadable are not a road without lanes, under the rule that reads them: the
    car stops, and says why."""
    edges = RoadBoundaries(np.stack([_LANE + [0, 3.0], _LANE - [0, 3.0]]), lanes=lanes, lane_widths=widths)
    plan = _LANE_LAYER.plan(_straight(15.0), EgoState(15.0), None, edges)
    assert plan.status == PlanStatus.FALLBACK
    assert any(r.startswith(why) for r in plan.reasons), plan.reasons
    # a rule that reads no lanes does not stop for them
    assert LAYER.plan(_straight(15.0), EgoState(15.0), None, edges).status == PlanStatus.REFINED_NOMINAL


def test_a_lane_with_some_points_not_finite_is_checked_on_the_rest_and_said_so():
    lane = _LANE.copy()
    lane[50] = np.nan
    road = RoadBoundaries(np.zeros((0, 2, 2)), np.zeros(0, bool), (lane,), (4.0,))
    plan = _LANE_LAYER.plan(_straight(15.0), EgoState(15.0), None, road)
    assert "boundaries_repaired:2_lane_segments_not_finite_dropped" in plan.reasons


@pytest.mark.parametrize("dt", [-0.5, 0.0, float("nan")])
def test_a_candidate_time_step_that_is_not_a_time_step_is_not_taken_as_half_a_second(dt):
    c = _straight(15.0)
    bad = SimpleNamespace(waypoints=c.waypoints, probabilities=c.probabilities, intent_ids=c.intent_ids,
                          mode_ids=c.mode_ids, dt=dt)
    plan = LAYER.plan(bad, EgoState(15.0), PredictedAgents.empty())
    assert plan.status == PlanStatus.FALLBACK
    assert any(r.startswith("candidates_dt_unusable") for r in plan.reasons)
    assert plan.verdicts[0].verdict == "dropped:dt_unusable"


def test_the_containers_refuse_bad_shapes_at_construction():
    with pytest.raises(ValueError, match="PredictedAgents.futures"):
        PredictedAgents(np.zeros((1, 5)), np.ones(1), np.zeros(1, int), np.zeros((1, 1, 6, 2)), np.ones((1, 1)))
    with pytest.raises(ValueError, match="Candidates.dt"):
        Candidates(np.zeros((1, 6, 2)), np.ones(1), np.zeros(1, int), np.zeros(1, int), dt=0.0)


def test_after_an_internal_error_the_stop_is_chosen_as_always(monkeypatch):
    layer = SafetyLayer(config=SafetyConfig(time_budget_s=0.0))

    def broken(*args, **kwargs):
        raise RuntimeError("boom")

    monkeypatch.setattr(layer, "_plan", broken)
    plan = layer.plan(_straight(20.0), EgoState(20.0), _car(40.0))
    assert plan.status == PlanStatus.FALLBACK and any(r.startswith("internal_error:RuntimeError") for r in plan.reasons)
    # the comfortable stop from 20 m/s needs ~57 m: it would hit the car at 40 m, so the stop is the emergency one
    assert plan.emergency and "comfortable_stop_collides" in plan.reasons


def test_an_emergency_stop_that_still_collides_says_so_and_sets_apollos_estop():
    plan = LAYER.plan(_straight(20.0, 3), EgoState(20.0), _car(30.0))
    assert plan.status == PlanStatus.FALLBACK and plan.emergency
    hit = [r for r in plan.reasons if r.startswith("emergency_stop_collides")]
    assert len(hit) == 1 and hit[0].endswith("agent=0")
    assert plan.to_apollo()["estop"]["is_estop"] is True
    # the agent is named by the caller's index, not by the row of its mode: a car far to the side
    # with three forecast modes before it (had it named agent 0, the far car)
    t = np.arange(1, 7) * 0.5
    far = np.stack([np.stack([5.0 * k * t, np.full(6, 60.0), np.zeros(6)], -1) for k in range(3)])
    stopped = _car(30.0)
    agents = PredictedAgents(np.r_[[[0.0, 60.0, 0.0, 4.5, 2.0]], stopped.boxes], np.ones(2), np.zeros(2, int),
                             np.stack([far, np.repeat(stopped.futures[0], 3, axis=0)]),
                             np.array([[0.4, 0.3, 0.3], [1.0, 0.0, 0.0]]))
    hit = [r for r in LAYER.plan(_straight(20.0, 3), EgoState(20.0), agents).reasons
           if r.startswith("emergency_stop_collides")]
    assert len(hit) == 1 and hit[0].endswith("agent=1"), hit


@pytest.mark.parametrize("accel", [-4.0, 0.0, 2.0])
def test_a_standing_car_stays_where_it_is(accel):
    stop = LAYER.fallback(EgoState(0.0, accel=accel), ("test",))
    assert np.all(stop.x == 0.0) and np.all(stop.y == 0.0) and np.all(stop.speed == 0.0)


@pytest.mark.parametrize("speed, accel", [(0.3, -4.0), (2.0, -6.0), (8.0, 1.5), (25.0, -1.0)])
def test_the_stop_never_goes_backwards_and_starts_from_the_measured_acceleration(speed, accel):
    vehicle = VehicleParams(emergency_brake=8.0)
    layer = SafetyLayer(vehicle, SafetyConfig(time_budget_s=0.0))
    stop = layer.fallback(EgoState(speed, accel=accel), ("test",))
    assert np.all(np.diff(stop.x) >= -1e-9) and np.all(stop.speed >= 0.0) and stop.speed[-1] == 0.0
    assert stop.accel[0] == pytest.approx(accel, abs=1e-6)
    moving = (stop.speed[:-1] > 0) & (stop.speed[1:] > 0)
    # while moving, the acceleration changes no faster than the jerk limit
    assert np.all(np.abs(np.diff(stop.accel))[moving] / 0.05 <= vehicle.max_jerk * 1.001)


def test_the_stop_starts_from_the_measured_steering():
    ego = EgoState(15.0, curvature=0.0, steering=0.25)
    stop = LAYER.fallback(ego, ("test",))
    assert stop.steering[0] == pytest.approx(0.25)
    rate = np.abs(np.diff(stop.steering)) / 0.05
    assert rate.max() <= LAYER.vehicle.max_steer_rate * 1.001


def test_a_stitched_plan_eases_off_past_its_end():
    from cogad.safety.stitching import extended

    plan = LAYER.plan(_straight(20.0), EgoState(20.0), PredictedAgents.empty())
    short = plan.moved(0.0, 0.0, 0.0, 0.0)
    cut = type(short)(**{**vars(short), **{f: getattr(short, f)[:61] for f in ("t", "x", "y", "yaw", "speed",
                                                                             "accel", "jerk", "curvature", "steering")}})
    # a plan that ends while accelerating hard
    cut = type(cut)(**{**vars(cut), "accel": np.full(61, 1.5)})
    longer = extended(cut, 5.0, 0.05, PlanStatus.PREVIOUS_PLAN, (), {}, LAYER.vehicle)
    assert longer.duration == pytest.approx(5.0)
    da = np.abs(np.diff(longer.accel[60:])) / 0.05
    assert da.max() <= LAYER.vehicle.max_jerk * 1.001
    assert np.allclose(longer.jerk[61:], np.diff(longer.accel[60:]) / 0.05)


def test_the_same_inputs_give_the_same_hand_off_whatever_was_planned_before():
    from cogad.benchmarks.safety_scene import highway_scene

    used = SafetyLayer(config=SafetyConfig(time_budget_s=0.0))  # never reset: carries every scene's solves
    fresh = SafetyLayer(config=SafetyConfig(time_budget_s=0.0))  # reset before each scene
    rng = np.random.default_rng(0)
    worst = 0.0
    for seed in range(40):
        candidates, agents, ego = highway_scene(seed, ego_speed=float(rng.uniform(5, 30)))
        ego = EgoState(ego.speed, accel=float(rng.uniform(-3, 2)), curvature=float(rng.uniform(-0.01, 0.01)))
        a = used.plan(candidates, ego, agents)
        fresh.reset()
        b = fresh.plan(candidates, ego, agents)
        assert (a.status, a.selected, len(a.t)) == (b.status, b.selected, len(b.t)), seed
        worst = max(worst, float(np.hypot(a.x - b.x, a.y - b.y).max()))
    assert worst < 0.01


def test_a_small_fast_object_between_samples_is_not_driven_through():
    # a 0.3 m object crosses the ego's path at x = 41 m at 34 m/s, at 2.05 s, when straight(20) puts
    # the ego there; at 2.0 s and 2.1 s it is 1.7 m to either side, so no 0.1 s sample shows it
    t = np.arange(1, 7) * 0.5
    future = np.stack([np.full(6, 41.0), -34.0 * (t - 2.05), np.full(6, -np.pi / 2)], -1)[None, None]
    agents = PredictedAgents(np.array([[41.0, 34 * 2.05, -np.pi / 2, 0.3, 0.3]]), np.ones(1), np.ones(1, int),
                             future, np.ones((1, 1)))
    plan = LAYER.plan(_straight(20.0), EgoState(20.0), agents)
    assert plan.status != PlanStatus.REFINED_NOMINAL
    assert overlap_at_any_instant(plan, agents) is None, (plan.status, plan.reasons)


def test_the_whole_hand_off_is_verified_not_only_the_first_three_seconds():
    # a parked car 80 m ahead: the 3 s candidate ends at 60 m, but the 5 s hand-off would reach it
    plan = LAYER.plan(_straight(20.0), EgoState(20.0), _car(80.0, length=4.5))
    assert overlap_at_any_instant(plan, _car(80.0, length=4.5)) is None, (plan.status, plan.reasons)
    assert plan.status != PlanStatus.REFINED_NOMINAL


def test_a_short_candidate_is_refused_with_its_reason_not_an_internal_error():
    t = np.arange(1, 5) * 0.5  # 2 s, shorter than the 3 s horizon
    short = Candidates(np.stack([15 * t, 0 * t], -1)[None], np.ones(1), np.zeros(1, int), np.zeros(1, int))
    plan = LAYER.plan(short, EgoState(15.0), _car(60.0))
    assert not any(r.startswith("internal_error") for r in plan.reasons)
    assert plan.verdicts[0].verdict == "refine_failed:candidate_shorter_than_horizon"


def test_apollo_marks_a_reused_plan_and_keeps_dkappa_while_standing():
    from cogad.safety.stitching import extended

    plan = LAYER.plan(_straight(20.0), EgoState(20.0), PredictedAgents.empty())
    reused = extended(plan.moved(2.0, 0.0, 0.0, 0.1), 5.0, 0.05, PlanStatus.PREVIOUS_PLAN, (), {}, LAYER.vehicle)
    assert reused.to_apollo()["trajectory_type"] == "PATH_REUSED"
    stop = LAYER.fallback(EgoState(10.0, curvature=0.02), ("test",))
    dkappa = np.array([p["path_point"]["dkappa"] for p in stop.to_apollo()["trajectory_point"]])
    standing = stop.speed == 0.0
    assert standing.any() and np.all(dkappa[standing] == dkappa[np.flatnonzero(~standing)[-1] + 1])


@pytest.mark.parametrize("accel", [-4.6, -5.0])
def test_a_plan_follows_on_from_a_hard_stop_instead_of_braking_on(accel):
    # the car brakes harder than the comfort bound (a fallback's stop): a clear road must give a
    # refined plan that eases the braking off at the jerk limit, not another fallback
    vehicle = LAYER.vehicle
    LAYER.reset()
    traj = LAYER.plan(_straight(15.0), EgoState(speed=15.0, accel=accel), None)
    assert traj.status == PlanStatus.REFINED_NOMINAL, (traj.reasons, [v.verdict for v in traj.verdicts])
    a = traj.accel[traj.t <= 1.0]
    assert a[0] == pytest.approx(accel, abs=vehicle.max_jerk * 0.1 + 1e-6)
    assert np.abs(np.diff(traj.accel)).max() <= vehicle.max_jerk * 0.1 * 1.02 + 1e-9


def _crossing_car(x: float, speed: float, reaches_ego_lane_s: float) -> PredictedAgents:
    """A car driving across the ego's road (towards -y) at x, reaching y = 0 at reaches_ego_lane_s."""
    t = np.arange(1, 7) * 0.5
    y0 = speed * reaches_ego_lane_s
    future = np.stack([np.full(6, x), y0 - speed * t, np.full(6, -np.pi / 2)], -1)[None, None]
    return PredictedAgents(np.array([[x, y0, -np.pi / 2, 4.5, 2.0]]), np.ones(1), np.zeros(1, int), future,
                           np.ones((1, 1)))


def _failing_first_verifications(layer: SafetyLayer, monkeypatch, failures: int) -> list:
    """The layer's verifier rejects its first `failures` plans (as a refinement that came out less
    clear would be); returns the list of verification calls made."""
    calls = []
    verify = layer.verifier.problem

    def problem(*args, **kwargs):
        calls.append(1)
        return "test_rejection" if len(calls) <= failures else verify(*args, **kwargs)

    monkeypatch.setattr(layer.verifier, "problem", problem)
    return calls


def test_when_every_stop_collides_a_verified_candidate_is_handed_off_instead(monkeypatch):
    # the ego at 7 m/s; a car crosses 4 m ahead at 1.6 s: driving on clears it, braking stops in its way
    layer = SafetyLayer(config=SafetyConfig(time_budget_s=0.0))
    calls = _failing_first_verifications(layer, monkeypatch, layer.config.max_refine_attempts)
    car = _crossing_car(4.0, 10.0, 1.6)
    plan = layer.plan(_straight(7.0, 6), EgoState(7.0), car)
    assert len(calls) == layer.config.max_refine_attempts + 1
    assert plan.status == PlanStatus.OTHER_CANDIDATE and not plan.emergency
    assert any(r.startswith("escape:stop_would_collide:t=") and r.endswith("agent=0") for r in plan.reasons)
    assert plan.speed[int(round(2.0 / (plan.t[1] - plan.t[0])))] > 5.0  # it drives on past the crossing
    # without escape attempts the same tick brakes into the car, and says so
    layer = SafetyLayer(config=SafetyConfig(time_budget_s=0.0, escape_attempts=0))
    _failing_first_verifications(layer, monkeypatch, layer.config.max_refine_attempts)
    stop = layer.plan(_straight(7.0, 6), EgoState(7.0), car)
    assert stop.status == PlanStatus.FALLBACK and stop.emergency
    assert any(r.startswith("emergency_stop_collides") for r in stop.reasons)


def test_a_stop_that_is_clear_is_not_traded_for_an_escape(monkeypatch):
    layer = SafetyLayer(config=SafetyConfig(time_budget_s=0.0))
    calls = _failing_first_verifications(layer, monkeypatch, layer.config.max_refine_attempts)
    plan = layer.plan(_straight(7.0, 6), EgoState(7.0), _crossing_car(40.0, 10.0, 1.6))  # far beyond the stop
    assert len(calls) == layer.config.max_refine_attempts
    assert plan.status == PlanStatus.FALLBACK and not any(r.startswith("escape") for r in plan.reasons)


def test_an_escape_that_fails_too_leaves_the_flagged_emergency_stop(monkeypatch):
    layer = SafetyLayer(config=SafetyConfig(time_budget_s=0.0))
    calls = _failing_first_verifications(layer, monkeypatch, 100)
    plan = layer.plan(_straight(7.0, 6), EgoState(7.0), _crossing_car(4.0, 10.0, 1.6))
    assert len(calls) == 6  # every candidate: 3 attempts, then the 3 left as escapes (of escape_attempts 6)
    assert plan.status == PlanStatus.FALLBACK and plan.emergency and "escape_failed" in plan.reasons
    assert any(r.startswith("emergency_stop_collides") for r in plan.reasons)
    assert sum(v.verdict == "refine_failed:test_rejection" for v in plan.verdicts) == len(calls)


def test_a_tick_out_of_time_keeps_its_flagged_stop_without_claiming_an_escape():
    layer = SafetyLayer(config=SafetyConfig(time_budget_s=1e-9))
    plan = layer.plan(_straight(7.0, 6), EgoState(7.0), _crossing_car(4.0, 10.0, 1.6))
    assert plan.status == PlanStatus.FALLBACK and "time_budget_exceeded" in plan.reasons
    assert any(r.startswith("emergency_stop_collides") for r in plan.reasons)
    assert not any(r.startswith("escape") for r in plan.reasons)


@pytest.mark.parametrize("budget", [0.0, -0.01, float("nan"), "soon"])
def test_a_tick_left_no_time_refines_nothing_and_says_so(budget):
    candidates, ego, agents = _straight(10.0), EgoState(10.0), _car(80.0, speed=10.0)
    assert LAYER.plan(candidates, ego, agents).status == PlanStatus.REFINED_NOMINAL  # the layer's own: no budget
    late = LAYER.plan(candidates, ego, agents, budget_s=budget)
    assert late.status == PlanStatus.FALLBACK and "time_budget_exceeded" in late.reasons
    assert LAYER.plan(candidates, ego, agents, budget_s=10.0).status == PlanStatus.REFINED_NOMINAL


def test_an_estimate_from_a_slow_spell_expires_and_refinement_resumes(monkeypatch):
    # one attempt slower than the tick's budget (the machine busy elsewhere): the next ticks start no
    # attempt, since one as long would not fit. Left at that, no attempt would ever run again to show
    # that the machine is fast once more; after ATTEMPT_MEMORY_TICKS ticks the slow one is forgotten
    from cogad.safety import pipeline
    layer = SafetyLayer(config=SafetyConfig(time_budget_s=0.0))
    refine = layer.refiner.refine
    slow = {"left": 1}

    def slow_once(*args, **kwargs):
        if slow["left"]:
            slow["left"] -= 1
            time.sleep(0.3)
        return refine(*args, **kwargs)

    monkeypatch.setattr(layer.refiner, "refine", slow_once)
    candidates, ego, agents = _straight(10.0), EgoState(10.0), _car(80.0, speed=10.0)
    assert layer.plan(candidates, ego, agents, budget_s=0.2).status == PlanStatus.REFINED_NOMINAL  # started at once
    statuses = [layer.plan(candidates, ego, agents, budget_s=0.2).status for _ in range(pipeline.ATTEMPT_MEMORY_TICKS)]
    assert statuses[:-1] == [PlanStatus.FALLBACK] * (pipeline.ATTEMPT_MEMORY_TICKS - 1)
    assert statuses[-1] == PlanStatus.REFINED_NOMINAL


@pytest.mark.parametrize("lane, reason", [
    (np.zeros((5, 3)), "lane_unusable:shape_5x3_not_Kx2"),
    ([[0.0, 0.0], [1.0]], "lane_unusable:not_numbers"),
    (np.full((4, 2), np.nan), "lane_unusable:not_finite"),
])
def test_an_unusable_route_lane_is_named_and_planned_without(lane, reason):
    # a parked car far ahead: the stops and the fail-safe check, which follow the lane, are run
    plan = LAYER.plan(_straight(15.0), EgoState(15.0), _car(80.0), lane=lane)
    without = LAYER.plan(_straight(15.0), EgoState(15.0), _car(80.0))
    assert reason in plan.reasons and plan.status is without.status
    assert np.allclose(plan.x, without.x) and np.allclose(plan.y, without.y)


def _recorded_scene(name: str):
    """A tick of highway-env's closed loop recorded as the layer's inputs (tests/safety/data)."""
    case = np.load(Path(__file__).parent / "data" / name)
    candidates = Candidates(case["waypoints"], case["probabilities"], case["intent_ids"], case["mode_ids"],
                            float(case["candidate_dt"]))
    speed, accel, curvature, steering = case["ego"]
    agents = PredictedAgents(case["boxes"], case["confidence"], case["classes"], case["futures"], case["mode_probs"],
                             float(case["agent_dt"]))
    return candidates, EgoState(speed, accel, curvature, steering), agents, \
        RoadBoundaries(case["boundary_points"], case["boundary_mask"]), case["lane"]


def test_a_refinement_only_less_clear_than_its_candidate_is_handed_off_rather_than_a_stop(monkeypatch):
    # the ego-motion network at the hand-over on the exit scene, 19 m/s with a car 10 m ahead at
    # 13.6 m/s: its candidates brake to 13 m/s within 0.5 s, harder than any car can, so each
    # refinement (within the limits) comes out nearer the car than its candidate. Refusing all three,
    # the layer braked to a stop on the highway and the car behind ran into it
    candidates, ego, agents, boundaries, lane = _recorded_scene("pipeline_every_refinement_less_clear_at_19mps.npz")
    car = VehicleParams(length=5.0, width=2.0, emergency_brake=5.0, slip_arm_m=2.5)  # highway-env's
    layer = SafetyLayer(car, SafetyConfig(time_budget_s=0.0, road_check="centre", lane_twins=6))
    plan = layer.plan(candidates, ego, agents, boundaries, None, lane)
    assert plan.status == PlanStatus.REFINED_NOMINAL and not plan.emergency
    assert "refinement_failed_for_all_attempts" in plan.reasons and "less_clear_refinement_over_stop" in plan.reasons
    assert plan.verdicts[plan.selected].verdict == "selected"
    assert overlap_at_any_instant(plan, agents, vehicle=car) is None
    assert plan.speed.min() > 10.0  # it brakes towards the leader's speed, not to a stop
    # the same tick with the rule as it was (every less clear refinement refused) stops the car
    from cogad.safety import pipeline
    monkeypatch.setattr(pipeline._Attempts, "take_reserve", lambda self: None)
    stop = layer.plan(candidates, ego, agents, boundaries, None, lane)
    assert stop.status == PlanStatus.FALLBACK and stop.reasons == ("refinement_failed_for_all_attempts",)


def test_a_stitched_previous_plan_comes_before_a_less_clear_refinement(monkeypatch):
    # every refinement that verifies is taken as less clear than its candidate: the previous plan,
    # still valid, is kept; without one, the first-ranked refinement is handed off
    layer = SafetyLayer(config=SafetyConfig(time_budget_s=0.0))
    verify = layer.verifier.problem

    def less_clear(*args, **kwargs):
        return verify(*args, **kwargs) or "refined_less_clear_than_candidate"

    first = layer.plan(_straight(10.0, 3), EgoState(10.0), _car(80.0, speed=10.0))
    assert first.status == PlanStatus.REFINED_NOMINAL
    monkeypatch.setattr(layer.verifier, "problem", less_clear)
    k = int(round(0.1 / 0.05))
    previous = first.moved(first.x[k], first.y[k], first.yaw[k], 0.1)
    ego = EgoState(float(first.speed[k]), float(first.accel[k]))
    kept = layer.plan(_straight(10.0, 3), ego, _car(80.0 - first.x[k] + 1.0, speed=10.0), previous=previous)
    assert kept.status == PlanStatus.PREVIOUS_PLAN and "less_clear_refinement_over_stop" not in kept.reasons
    taken = layer.plan(_straight(10.0, 3), EgoState(10.0), _car(80.0, speed=10.0))
    assert taken.status == PlanStatus.REFINED_NOMINAL and "less_clear_refinement_over_stop" in taken.reasons
    assert [v.verdict for v in taken.verdicts].count("selected") == 1
