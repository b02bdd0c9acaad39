"""Candidates are screened at the timing the car can drive, refinement keeps that timing, past the
candidate's horizon the hand-off brakes where holding its speed would run into an agent, and
progress is made along the route."""
import numpy as np

from cogad.safety.config import SafetyConfig
from cogad.safety.context import TickContext
from cogad.safety.config import ScoreWeights
from cogad.safety.densify import DenseTrajectories, densify, within_speed_limits
from cogad.safety.handoff import PlanStatus
from cogad.safety.pipeline import SafetyLayer
from cogad.safety.refine import Refiner
from cogad.safety.scoring import route_adherence, route_progress, score_candidates
from cogad.safety.screening import ScreeningResult
from cogad.safety.types import Candidates, EgoState, PredictedAgents

from tests.safety.scenes import car, left_turn, overlap_at_any_instant, straight_candidates

LAYER = SafetyLayer(config=SafetyConfig(time_budget_s=0.0))
VEHICLE = LAYER.vehicle
T = np.arange(1, 7) * 0.5


def _one(waypoints: np.ndarray) -> Candidates:
    return Candidates(waypoints[None], np.ones(1), np.zeros(1, int), np.zeros(1, int))


def _crossing_car(x: float, reaches_lane_s: float, speed: float = 10.0) -> PredictedAgents:
    """A car crossing the ego's path at x, driving +y, its centre on the ego's lane at reaches_lane_s."""
    y0 = -speed * reaches_lane_s
    future = np.stack([np.full(6, x), y0 + speed * T, np.full(6, np.pi / 2)], -1)[None, None]
    return PredictedAgents(np.array([[x, y0, np.pi / 2, 4.5, 2.0]]), np.ones(1), np.zeros(1, int), future, np.ones((1, 1)))


def test_densify_is_the_cubic_spline_through_the_ego_and_the_waypoints():
    # densify evaluates the spline as fixed weights of its inputs: the same values and derivatives
    # as the spline fitted to each candidate, for any waypoints, horizon and resolution
    from scipy.interpolate import CubicSpline

    rng = np.random.default_rng(3)
    for n, count, waypoint_dt, dt, horizon, speed0 in ((7, 6, 0.5, 0.1, 3.0, 12.0), (3, 4, 0.5, 0.05, 5.0, 0.0),
                                                       (2, 8, 0.25, 0.1, 1.5, 30.0)):
        waypoints = np.cumsum(rng.uniform(-1.0, 8.0, (n, count, 2)), axis=1)
        dense = densify(waypoints, waypoint_dt, speed0, dt, horizon)
        t = np.arange(int(round(min(horizon, count * waypoint_dt) / dt)) + 1) * dt
        for i in range(n):
            knots = np.vstack([np.zeros((1, 2)), waypoints[i]])
            spline = CubicSpline(np.r_[0.0, np.arange(1, count + 1) * waypoint_dt], knots, axis=0,
                                 bc_type=((1, np.array([speed0, 0.0])), (2, np.zeros(2))))
            assert np.allclose(dense.xy[i], spline(t), atol=1e-9)
            assert np.allclose(dense.speed[i], np.linalg.norm(spline(t, 1), axis=-1), atol=1e-9)


def test_a_candidate_faster_than_the_car_can_accelerate_is_screened_where_the_car_will_be():
    # 80 m in 3 s from 3 m/s, as a network without ego state plans at a crawl: as planned it is past
    # x = 14 m within the first second, where the car, accelerating as it can, arrives at 2.5 s, when
    # a crossing car is there
    fast = _one(np.stack([80.0 / 3.0 * T, np.zeros(6)], -1))
    car = _crossing_car(14.0, reaches_lane_s=2.5)
    plan = LAYER.plan(fast, EgoState(3.0), car)
    verdict = plan.verdicts[0]
    assert verdict.verdict == "collision", verdict
    assert 1.8 < verdict.first_collision_s < 3.0
    assert plan.status == PlanStatus.FALLBACK
    assert overlap_at_any_instant(plan, car) is None


def test_the_retimed_candidate_keeps_its_path_and_the_limits_and_a_drivable_one_is_left_as_planned():
    ego_speed, cfg = 4.0, LAYER.config
    way = np.stack([straight_candidates([80.0 / 3.0])[0], straight_candidates([4.0])[0]])
    way[0, :, 1] = 0.02 * way[0, :, 0] ** 1.5  # a bend, so that the path itself is checked
    dense = densify(way, 0.5, ego_speed, cfg.dt, cfg.horizon_s)
    timed = within_speed_limits(dense, 0.0, VEHICLE.max_accel, VEHICLE.max_brake, VEHICLE.max_jerk)
    # the drivable one (on at 4 m/s) is untouched
    for field in ("xy", "yaw", "speed", "accel", "jerk", "curvature"):
        np.testing.assert_array_equal(getattr(timed, field)[1], getattr(dense, field)[1])
    # the fast one drives its own path, no farther than full throttle from 4 m/s would take it
    assert timed.xy[0, -1, 0] <= ego_speed * 3.0 + 0.5 * VEHICLE.max_accel * 9.0
    on_path = np.interp(timed.xy[0, :, 0], dense.xy[0, :, 0], dense.xy[0, :, 1])
    np.testing.assert_allclose(timed.xy[0, :, 1], on_path, atol=0.05)
    change = np.diff(timed.speed[0]) / cfg.dt
    assert change.max() <= VEHICLE.max_accel * 1.001 and change.min() >= -VEHICLE.max_brake * 1.001
    assert np.abs(np.diff(timed.accel[0]) / cfg.dt).max() <= VEHICLE.max_jerk * 1.001


def test_refinement_keeps_the_candidates_timing():
    # braking gently from 25 to 19 m/s over the 3 s: a profile planned afresh from the present speed
    # to the end speed gets there at once (2.4 m behind the candidate at 2 s); the candidate was
    # screened where it is at each time, so the refined plan stays there
    cfg = LAYER.config
    refiner = Refiner(VEHICLE, cfg)
    ego = EgoState(25.0, accel=-2.0)
    dense = densify(np.stack([25.0 * T - T ** 2, np.zeros(6)], -1)[None], 0.5, ego.speed, cfg.dt, cfg.horizon_s)
    refinement = refiner.refine(dense, ego, float("inf"), TickContext())
    assert refinement.ok, refinement.failure
    k = np.array([10, 20, 30])
    np.testing.assert_allclose(refinement.plan.states[k, 0], dense.xy[0, k, 0], atol=0.3)


def test_past_the_horizon_the_hand_off_brakes_where_holding_the_speed_would_collide():
    # a parked car 103 m ahead: the 3 s candidate ends at 60 m, holding 20 m/s for the rest of the
    # 5 s hand-off reaches 100 m, braking from 3 s on stops short of it
    parked = PredictedAgents(np.array([[103.0, 0.0, 0.0, 4.5, 2.0]]), np.ones(1), np.zeros(1, int),
                             np.tile([103.0, 0.0, 0.0], (1, 1, 6, 1)), np.ones((1, 1)))
    plan = LAYER.plan(_one(straight_candidates([20.0])[0]), EgoState(20.0), parked)
    assert plan.status == PlanStatus.REFINED_NOMINAL, plan.reasons
    assert "stop_past_horizon" in plan.reasons
    assert plan.sample(5.0)["speed"] < plan.sample(3.0)["speed"] - 3.0
    assert abs(plan.sample(3.0)["speed"] - 20.0) < 0.5  # the candidate's own horizon is unchanged
    assert overlap_at_any_instant(plan, parked) is None


def test_the_stop_is_refined_at_once_where_the_candidates_own_continuation_collides(monkeypatch):
    # the parked car 103 m ahead again: the candidate continued at its end speed runs into it, so
    # refining it with that continuation (a whole refinement and verification) would only fail
    layer = SafetyLayer(config=SafetyConfig(time_budget_s=0.0))
    refine, continuations = layer.refiner.refine, []

    def recorded(*args, **kwargs):
        continuations.append(args[-1])
        return refine(*args, **kwargs)

    monkeypatch.setattr(layer.refiner, "refine", recorded)
    parked = PredictedAgents(np.array([[103.0, 0.0, 0.0, 4.5, 2.0]]), np.ones(1), np.zeros(1, int),
                             np.tile([103.0, 0.0, 0.0], (1, 1, 6, 1)), np.ones((1, 1)))
    plan = layer.plan(_one(straight_candidates([20.0])[0]), EgoState(20.0), parked)
    assert plan.status == PlanStatus.REFINED_NOMINAL and "stop_past_horizon" in plan.reasons
    assert continuations == [True]
    # with the car 30 m further on, holding the speed is clear: it is refined first, and handed off
    farther = PredictedAgents(np.array([[133.0, 0.0, 0.0, 4.5, 2.0]]), np.ones(1), np.zeros(1, int),
                              np.tile([133.0, 0.0, 0.0], (1, 1, 6, 1)), np.ones((1, 1)))
    continuations.clear()
    plan = layer.plan(_one(straight_candidates([20.0])[0]), EgoState(20.0), farther)
    assert plan.status == PlanStatus.REFINED_NOMINAL and "stop_past_horizon" not in plan.reasons
    assert continuations == [False]


def test_a_candidate_whose_continuations_both_run_into_an_agent_is_not_refined(monkeypatch):
    # a parked car 80 m ahead: the straight candidate ends at 60 m at 3 s, and past it holding 20 m/s
    # and braking to a stop both reach the car, so no refinement of it could verify; the lane change
    # beside it is refined alone and handed off
    layer = SafetyLayer(config=SafetyConfig(time_budget_s=0.0))
    refine, refined = layer.refiner.refine, []

    def recorded(one, *args, **kwargs):
        refined.append(float(one.xy[0, -1, 1]))
        return refine(one, *args, **kwargs)

    monkeypatch.setattr(layer.refiner, "refine", recorded)
    paths = np.stack([straight_candidates([20.0])[0], np.stack([20.0 * T, 0.6 * T], -1)])
    plan = layer.plan(Candidates(paths, np.array([0.7, 0.3]), np.arange(2), np.zeros(2, int)), EgoState(20.0), car(80.0))
    assert plan.status == PlanStatus.OTHER_CANDIDATE
    assert [v.verdict for v in plan.verdicts] == ["refine_failed:continuations_collide_past_horizon", "selected"]
    assert "nominal_rejected:continuations_collide_past_horizon" in plan.reasons
    assert len(refined) == 1 and refined[0] > 1.0  # the lane change only


def test_candidates_passed_over_on_their_continuations_leave_the_refinements_to_the_next_ones():
    # the parked car 80 m ahead, three straight candidates ranked first (each one's continuations
    # reach the car) and a lane change fourth: the straight ones are passed over without a refinement
    # each, so the lane change is still refined within the three attempts and handed off, where the
    # tick would otherwise have fallen back to a stop behind the car
    layer = SafetyLayer(config=SafetyConfig(time_budget_s=0.0))
    straight = straight_candidates([20.0, 19.5, 20.5])
    paths = np.concatenate([straight, np.stack([20.0 * T, 0.6 * T], -1)[None]])
    candidates = Candidates(paths, np.array([0.4, 0.3, 0.2, 0.1]), np.arange(4), np.zeros(4, int))
    plan = layer.plan(candidates, EgoState(20.0), car(80.0))
    assert plan.status == PlanStatus.OTHER_CANDIDATE, plan.reasons
    assert plan.selected == 3
    assert [v.verdict for v in plan.verdicts[:3]] == ["refine_failed:continuations_collide_past_horizon"] * 3


def test_past_the_looks_a_tick_allows_candidates_whose_continuations_collide_are_passed_over_at_once():
    # twelve straight candidates ranked first, each one's continuations reaching the parked car 80 m
    # ahead, and the lane change last: a look each (nine in a tick) would end the tick in the
    # fallback's stop behind the car; the first one's failure has every candidate's continuations
    # screened at once, and the lane change is refined and handed off
    layer = SafetyLayer(config=SafetyConfig(time_budget_s=0.0))
    looks = layer.config.max_refine_attempts + layer.config.escape_attempts
    straight = straight_candidates(list(np.linspace(19.0, 21.0, looks + 3)))
    paths = np.concatenate([straight, np.stack([20.0 * T, 0.6 * T], -1)[None]])
    n = len(paths)
    probabilities = np.linspace(1.0, 0.5, n) / np.linspace(1.0, 0.5, n).sum()
    plan = layer.plan(Candidates(paths, probabilities, np.arange(n), np.zeros(n, int)), EgoState(20.0), car(80.0))
    assert plan.status == PlanStatus.OTHER_CANDIDATE, plan.reasons
    assert plan.selected == n - 1
    assert [v.verdict for v in plan.verdicts[:-1]] == ["refine_failed:continuations_collide_past_horizon"] * (n - 1)
    assert overlap_at_any_instant(plan, car(80.0)) is None


def test_the_continuations_screened_at_once_are_where_refinement_continues_each_candidate():
    # the closed-form timing of continuation_paths against ruckig's profile in Refiner.reference,
    # holding and braking, from end accelerations either side of zero and a near stop
    from cogad.safety.refine import continuation_paths

    cfg, refiner = LAYER.config, LAYER.refiner
    steps = refiner.handoff_steps - cfg.steps
    for speed, accel in ((20.0, 0.0), (26.0, 1.5), (26.0, -2.0), (3.0, -1.0), (12.0, 2.3)):
        waypoints = np.stack([speed * T + 0.5 * accel * T ** 2, 0.3 * T ** 2], -1)[None]
        one = within_speed_limits(densify(waypoints, 0.5, speed, cfg.dt, cfg.horizon_s), accel, VEHICLE.max_accel,
                                  VEHICLE.max_brake, VEHICLE.max_jerk, VEHICLE.max_lateral_accel)
        paths = continuation_paths(one, refiner.profile_limits, cfg.dt, steps)
        for row, stopping in ((0, False), (1, True)):
            exact = refiner.reference(one.xy[0], one, stopping)[0][cfg.steps:]
            gap = np.linalg.norm(paths.xy[row] - exact, axis=-1).max()
            assert gap < 0.5, (speed, accel, stopping, gap)


def test_a_stop_that_clears_an_agent_by_less_than_the_margins_is_still_refined(monkeypatch):
    # the judgement that a continuation collides uses the car's own box: a stop that ends 0.25 m short
    # of a parked car clears the car but not the screening's 0.5 m margin, and refinement, which may
    # end a little shorter, is left to find out
    layer = SafetyLayer(config=SafetyConfig(time_budget_s=0.0))
    cfg, veh = layer.config, layer.vehicle
    waypoints = straight_candidates([20.0])[0]
    one = within_speed_limits(densify(waypoints[None], 0.5, 20.0, cfg.dt, cfg.horizon_s), 0.0, veh.max_accel,
                              veh.max_brake, veh.max_jerk, veh.max_lateral_accel)
    stop_end = float(layer.refiner.reference(one.xy[0], one, True)[0][-1, 0])
    refine, continuations = layer.refiner.refine, []

    def recorded(*args, **kwargs):
        continuations.append(args[-1])
        return refine(*args, **kwargs)

    monkeypatch.setattr(layer.refiner, "refine", recorded)
    parked = car(stop_end + 0.5 * veh.length + 0.25 + 0.5 * 4.5)
    plan = layer.plan(_one(waypoints), EgoState(20.0), parked)
    assert continuations == [True]  # held collides; the stop is refined and verified
    assert plan.verdicts[0].verdict != "refine_failed:continuations_collide_past_horizon"
    assert plan.status is not PlanStatus.REFINED_NOMINAL or overlap_at_any_instant(plan, parked) is None

ROUTE_ALONG_X = np.stack([np.arange(0.0, 81.0, 2.0), np.zeros(41)], -1)  # a route lane straight along x


def _clear_pair(paths: np.ndarray, probabilities) -> tuple:
    """score_candidates' arguments for two paths (2, 31, 2) sampled at 0.1 s at 10 m/s, both clear of
    agents and on the road."""
    dense = DenseTrajectories(np.arange(31) * 0.1, paths, np.zeros((2, 31)), np.full((2, 31), 10.0),
                              np.zeros((2, 31)), np.zeros((2, 31)), np.zeros((2, 31)))
    clear = ScreeningResult(np.zeros(2, bool), np.full(2, np.inf), np.full(2, -1), np.full(2, -1), np.zeros(2),
                            np.full(2, np.inf), np.full(2, np.inf), 0, 0.0)
    return dense, np.asarray(probabilities, float), clear, np.full(2, np.inf), ScoreWeights(), 2.0


def test_progress_is_measured_along_the_route_lane_when_it_is_given():
    # two candidates of the same path length at 10 m/s: one along the route lane, one that bends
    # away from it onto another road (a quarter turn over 30 m); along the lane the second makes
    # about two thirds of the first's progress, by path length as much
    s = np.linspace(0.0, 30.0, 31)
    turn = 30.0 * 2 / np.pi
    bend = np.stack([turn * np.sin(s / turn), turn * (1 - np.cos(s / turn))], -1)
    straight = np.stack([s, np.zeros_like(s)], -1)
    args = _clear_pair(np.stack([straight, bend]), [0.45, 0.55])
    lane = ROUTE_ALONG_X
    by_length = score_candidates(*args)
    along_route = score_candidates(*args, lane=lane)
    np.testing.assert_allclose(by_length.progress, [1.0, 1.0], atol=0.01)
    assert 0.55 < along_route.progress[1] < 0.75 and along_route.progress[0] == 1.0
    assert by_length.ranking[0] == 1 and along_route.ranking[0] == 0
    np.testing.assert_allclose(route_progress(np.array([[95.0, 1.0], [-3.0, 0.0]]), lane), [95.0, -3.0])
    assert route_progress(np.array([[1.0, 0.0]]), np.full((5, 2), np.nan)) is None


def test_a_route_lane_that_is_not_numbers_leaves_progress_to_the_path_length():
    plan = LAYER.plan(_one(straight_candidates([20.0])[0]), EgoState(20.0), None, lane=[[0.0, 0.0], [1.0, 2.0, 3.0]])
    assert not any(r.startswith("internal_error") for r in plan.reasons), plan.reasons
    assert plan.status == PlanStatus.REFINED_NOMINAL


def test_a_bend_too_tight_for_the_speed_is_driven_slower_on_its_own_path_not_wider():
    # a lane keeper's 10 m/s through a 12 m left turn asks 8.3 m/s^2 of lateral acceleration; held to
    # the comfort bound (4.89), the plan must slow for the bend (to at most sqrt(4.89 x 12) = 7.7 m/s)
    # instead of widening it: the smoother had cut 1.5 m inside it, into the oncoming lane
    lane = left_turn(np.linspace(0.0, 80.0, 401))
    plan = LAYER.plan(_one(left_turn(10.0 * T)), EgoState(10.0), None, lane=lane)
    assert plan.status == PlanStatus.REFINED_NOMINAL, plan.reasons
    own = plan.t <= 2.5 + 1e-9  # within the candidate's horizon (past it the plan runs on straight)
    x, y = plan.x[own], plan.y[own]
    off_lane = np.hypot(x[:, None] - lane[None, :, 0], y[:, None] - lane[None, :, 1]).min(axis=1)
    assert off_lane.max() < 0.6, off_lane.max()  # 1.6 m when the plan kept 10 m/s
    assert plan.speed[own][x > 10.0].max() < np.sqrt(VEHICLE.max_lateral_accel * 12.0) + 0.3
    # a bend the speed can take is left as planned
    gentle = densify(left_turn(10.0 * T, radius=40.0)[None], 0.5, 10.0, LAYER.config.dt, LAYER.config.horizon_s)
    timed = within_speed_limits(gentle, 0.0, VEHICLE.max_accel, VEHICLE.max_brake, VEHICLE.max_jerk,
                                VEHICLE.max_lateral_accel)
    np.testing.assert_array_equal(timed.xy, gentle.xy)


def test_a_candidate_that_strays_from_the_route_lane_ranks_below_one_along_it():
    # a learned planner told "left" at a roundabout's entry turned left before the lane did; a less
    # likely candidate along the lane was there. Both are clear of agents and on the road.
    x = np.arange(31) * 1.0  # 10 m/s over 3 s
    along_lane = np.stack([x, np.zeros(31)], -1)
    strays = np.stack([x, 0.5 * x ** 2 / 30.0], -1)  # 5 m to the left after 30 m
    args = _clear_pair(np.stack([along_lane, strays]), [0.3, 0.7])
    lane = ROUTE_ALONG_X
    assert score_candidates(*args).ranking[0] == 1  # without a route, the likelier one
    with_route = score_candidates(*args, lane=lane)
    assert with_route.ranking[0] == 0
    np.testing.assert_allclose(with_route.route, [1.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(route_adherence(np.array([[[5.0, 2.0]], [[5.0, -1.0]]]), lane), [0.5, 0.75])
    assert route_adherence(np.zeros((1, 3, 2)), [[0.0, 0.0], [1.0]]) is None


def test_verification_asks_the_candidates_clearance_over_its_horizon_only():
    # a straight plan at 10 m/s past a car parked 0.7 m beside its path: within the candidate's 3 s
    # (the car at x = 20 m) the plan is less clear than its 1.5 m candidate and is refused; past
    # them (x = 45 m) it is not, though the whole hand-off's clearance is the same 0.7 m
    from cogad.safety.refine import RefinedPlan
    from cogad.safety.road import RoadCheck
    from cogad.safety.screening import agent_tracks
    from cogad.safety.verify import Verifier

    cfg = LAYER.config
    t = np.arange(51) * cfg.dt
    states = np.stack([10.0 * t, np.zeros(51), np.zeros(51), np.full(51, 10.0)], -1)
    plan = RefinedPlan(t, states, np.zeros((51, 2)))
    box = (VEHICLE.length + 2 * cfg.longitudinal_margin_m, VEHICLE.width + 2 * cfg.lateral_margin_m)
    verifier = Verifier(VEHICLE, cfg, box)
    road = RoadCheck.of(None, cfg.road_check, VEHICLE.length, VEHICLE.width)
    beside = 0.5 * box[1] + 1.0 + 0.7  # the parked car's centre, 0.7 m clear of the ego's box
    verdicts = {}
    for x in (20.0, 45.0):
        parked = PredictedAgents(np.array([[x, beside, 0.0, 4.5, 2.0]]), np.ones(1), np.zeros(1, int),
                                 np.tile([x, beside, 0.0], (1, 1, 6, 1)), np.ones((1, 1)))
        tracks = agent_tracks(parked, t, cfg.min_confidence, cfg.min_mode_prob)
        verdicts[x] = verifier.problem(plan, tracks, road, 1.5, TickContext())
    assert verdicts == {20.0: "refined_less_clear_than_candidate", 45.0: None}, verdicts
