"""Golden values for the smoothing QP, agreement of OSQP, qpsolvers backends and casadi, the MPC,
and ruckig profiles."""
from pathlib import Path

import numpy as np
import pytest
from ruckig import Result

from cogad.safety.densify import densify
from cogad.safety.mpc import BicycleMpc
from cogad.safety.profiles import ProfileLimits, _sampled_phases, speed_profile, stopping_distance_bound, velocity_trajectory
from cogad.safety.refine import RefinedPlan
from cogad.safety.smoothing import SmoothingLimits, TrajectorySmoother, solve_with_casadi, solve_with_qpsolvers
from cogad.safety.types import VehicleParams
from cogad.safety.verify import limit_violation

LIMITS = SmoothingLimits(max_accel=2.4, max_brake=4.05, max_jerk=4.13, max_lateral_accel=4.89, max_curvature=0.2)
S, DT = 30, 0.1
# the car of the MPC problems recorded in highway-env's closed loop (tests/safety/data/mpc_*.npz)
HIGHWAY_ENV_CAR = VehicleParams(length=5.0, width=2.0, emergency_brake=5.0)


def _lane_change(speed=20.0):
    w = np.stack([np.arange(1, 7) * speed * 0.5, np.array([0, 0.3, 1, 2, 3, 3.5])], -1)[None]
    return densify(w, 0.5, speed, DT, 3.0)


def test_constant_velocity_reference_is_its_own_smoothing():
    # zero acceleration and jerk, zero tracking error: the cost is zero exactly at the reference
    smoother = TrajectorySmoother(S, DT, LIMITS)
    t = np.arange(1, S + 1) * DT
    ref = np.stack([15.0 * t, np.zeros(S)], -1)
    result = smoother.solve(smoother.build(ref, np.ones(S), 15.0, 0.0, 0.0, np.full(S, 15.0), np.zeros(S)))
    assert result.ok
    assert np.abs(result.solution.xy - ref).max() < 1e-4


def test_a_bend_driven_as_planned_is_its_own_smoothing():
    # a car on a 15 m bend at 6 m/s (2.4 m/s^2 sideways, within every limit), planned along it: the
    # smoothing keeps it there. With the whole acceleration penalised, the path was pulled 0.43 m
    # out of the bend, towards the corridor's outer edge, and each tick's hand-off took the car
    # further out (highway-env roundabout exits, where it left the road)
    speed, radius = 6.0, 15.0
    t = np.arange(1, S + 1) * DT
    angle = speed * t / radius
    bend = np.stack([radius * np.sin(angle), radius * (1 - np.cos(angle))], -1)
    smoother = TrajectorySmoother(S, DT, LIMITS)
    result = smoother.solve(smoother.build(bend, np.full(S, 1.0), speed, 0.0, 1 / radius, np.full(S, speed), angle))
    assert result.ok, result.reason
    off_bend = np.abs(np.linalg.norm(result.solution.xy - [0.0, radius], axis=1) - radius)
    assert off_bend.max() < 0.1


def test_zero_corridor_pins_the_path_and_the_soft_timing_stays_close():
    smoother = TrajectorySmoother(S, DT, SmoothingLimits(**{**LIMITS.__dict__, "corridor_lon_m": 0.0}))
    d = _lane_change()
    result = smoother.solve(smoother.build(d.xy[0, 1:], np.zeros(S), 20.0, 0.0, 0.0, d.speed[0, 1:], d.yaw[0, 1:]))
    assert result.ok
    offset = result.solution.xy - d.xy[0, 1:]
    normal = np.stack([-np.sin(d.yaw[0, 1:]), np.cos(d.yaw[0, 1:])], -1)
    assert np.abs((offset * normal).sum(-1)).max() < 1e-4  # the lateral corridor is hard
    assert np.abs(offset).max() < 0.05  # the longitudinal one is soft, and a feasible reference needs little


def test_osqp_qpsolvers_and_casadi_agree_on_a_smoothing_problem():
    smoother = TrajectorySmoother(S, DT, LIMITS)
    d = _lane_change()
    noisy = d.xy[0, 1:] + np.random.default_rng(0).normal(0, 0.2, (S, 2))
    problem = smoother.build(noisy, np.full(S, 0.5), 20.0, 0.0, 0.0, d.speed[0, 1:], d.yaw[0, 1:])
    osqp_result = smoother.solve(problem)
    assert osqp_result.ok
    # the noise makes the smoothing do work: the solution is not the reference
    assert np.abs(osqp_result.solution.xy - noisy).max() > 0.05
    for other in (solve_with_qpsolvers(problem, S, "clarabel"), solve_with_qpsolvers(problem, S, "daqp"),
                  solve_with_casadi(problem, S)):
        assert other.ok, other.reason
        assert np.abs(other.solution.xy - osqp_result.solution.xy).max() < 2e-3, other.solver
    # constraints hold on the solution: acceleration along the path within the limits
    xy = np.vstack([[-20.0 * DT, 0.0], [0.0, 0.0], osqp_result.solution.xy])
    accel = np.diff(xy, 2, axis=0) / DT ** 2
    tangent = np.stack([np.cos(d.yaw[0, 1:]), np.sin(d.yaw[0, 1:])], -1)
    along = (accel * tangent).sum(-1)
    assert along.max() <= LIMITS.max_accel + 1e-3 and along.min() >= -LIMITS.max_brake - 1e-3


def test_the_dense_inequality_form_is_the_csc_forms_and_daqp_solves_it():
    # the dense solvers take A straight from its pattern's values: the same arrays, zeros' signs
    # included, that the csc form gives, and a fresh writable P each time (DAQP refuses a read-only one;
    # random problems may be infeasible, which DAQP then proves)
    import scipy.sparse as sp

    from cogad.safety.solvers import SolverStatus

    rng = np.random.default_rng(3)
    smoother = TrajectorySmoother(30, 0.1, LIMITS)
    solved = 0
    for _ in range(10):
        t, speed = np.arange(1, 31) * 0.1, rng.uniform(0, 25)
        reference = np.stack([speed * t, rng.uniform(-0.5, 0.5) * t ** 2], -1)
        problem = smoother.build(reference, np.full(30, rng.uniform(0.0, 1.0)), speed + rng.uniform(-2, 2),
                                 rng.uniform(-1, 1), rng.uniform(-0.01, 0.01), np.full(30, speed),
                                 rng.uniform(-0.1, 0.1, 30))
        P, q, G, h = problem.inequality_form(sparse=False)
        upper, lower = np.isfinite(problem.u), np.isfinite(problem.l)
        expected = sp.vstack([problem.A[upper], -problem.A[lower]], format="csc").toarray()
        assert np.array_equal(G, expected) and np.array_equal(np.signbit(G), np.signbit(expected))
        assert np.array_equal(P, problem.P.toarray()) and P.flags.writeable
        result = solve_with_qpsolvers(problem, 30, "daqp")
        assert result.status is not SolverStatus.FAILED, result.reason  # taken, solved or proved infeasible
        solved += result.ok
    assert solved >= 3


def test_warm_start_uses_fewer_iterations_and_unknown_backend_is_reported():
    smoother = TrajectorySmoother(S, DT, LIMITS)
    d = _lane_change()
    problem = smoother.build(d.xy[0, 1:], np.full(S, 0.5), 20.0, 0.0, 0.0, d.speed[0, 1:], d.yaw[0, 1:])
    cold = smoother.solve(problem)
    warm = smoother.solve(problem)
    assert cold.ok and warm.ok and warm.iterations <= cold.iterations
    missing = solve_with_qpsolvers(problem, S, "no_such_solver")
    assert not missing.ok and "not installed" in missing.reason


def test_mpc_tracks_a_lane_change_within_the_vehicle_limits():
    vehicle = VehicleParams()
    mpc = BicycleMpc(S, DT, vehicle)
    d = _lane_change()
    result = mpc.solve(20.0, 0.0, 0.0, d.xy[0, 1:], d.speed[0, 1:])
    assert result.ok, result.reason
    states, controls = result.solution.states, result.solution.controls
    assert np.abs(states[1:, :2] - d.xy[0, 1:]).max() < 0.3
    assert np.abs(controls[:, 1]).max() <= vehicle.max_steer + 1e-6
    assert np.abs(np.diff(np.r_[0.0, controls[:, 1]])).max() / DT <= vehicle.max_steer_rate + 1e-4
    assert controls[:, 0].max() <= vehicle.max_accel + 1e-6 and controls[:, 0].min() >= -vehicle.max_brake - 1e-6


def test_the_mpc_solved_on_its_coarser_grid_hands_off_at_dt_within_every_rate_limit():
    # the optimisation's grid is 0.2 s; what it hands off is at 0.1 s, the controls ramped between
    # the grid's, so that no 0.1 s step changes the steering or the acceleration faster than allowed
    vehicle = VehicleParams()
    d = _lane_change()
    fine = BicycleMpc(S, DT, vehicle, grid=1).solve(20.0, 1.0, 0.05, d.xy[0, 1:], d.speed[0, 1:])
    coarse = BicycleMpc(S, DT, vehicle, grid=2).solve(20.0, 1.0, 0.05, d.xy[0, 1:], d.speed[0, 1:])
    assert fine.ok and coarse.ok
    states, controls = coarse.solution.states, coarse.solution.controls
    assert states.shape == (S + 1, 4) and controls.shape == (S, 2)
    assert np.abs(np.diff(np.r_[0.05, controls[:, 1]])).max() / DT <= vehicle.max_steer_rate + 1e-6
    assert np.abs(np.diff(np.r_[1.0, controls[:, 0]])).max() / DT <= vehicle.max_jerk + 1e-6
    assert np.abs(states[:, :2] - fine.solution.states[:, :2]).max() < 0.1
    with pytest.raises(ValueError, match="multiple of grid"):
        BicycleMpc(S + 1, DT, vehicle, grid=2)


@pytest.mark.parametrize("v0,a0,target", [(0.0, 0.0, 15.0), (25.0, 1.0, 10.0), (10.0, -2.0, 10.0), (30.0, 0.0, 0.0)])
def test_ruckig_profiles_reach_their_target_within_limits(v0, a0, target):
    limits = ProfileLimits(max_speed=35.0, max_accel=2.4, max_brake=4.05, max_jerk=4.13)
    result = speed_profile(v0, a0, target, limits, 0.05, 20.0)
    assert result.ok
    v, a, s = result.solution.v, result.solution.a, result.solution.s
    assert v[0] == pytest.approx(v0) and a[0] == pytest.approx(a0)
    assert v[-1] == pytest.approx(target, abs=1e-6)
    assert a.max() <= limits.max_accel + 1e-6 and a.min() >= -limits.max_brake - 1e-6
    assert np.abs(np.diff(a)).max() / 0.05 <= limits.max_jerk + 1e-3
    assert np.all(np.diff(s) >= -1e-9)


@pytest.mark.parametrize("v0,a0", [(5.0, 0.0), (20.0, 1.5), (33.0, -1.0)])
def test_stop_profile_stops_within_the_physical_bound(v0, a0):
    limits = ProfileLimits(max_speed=35.0, max_accel=2.4, max_brake=6.0, max_jerk=10.0)
    result = speed_profile(v0, a0, 0.0, limits, 0.05, 30.0)
    s = result.solution.s
    stop_distance = s[-1]
    assert stop_distance <= stopping_distance_bound(v0, a0, 6.0, 10.0) + 1e-6
    # and not shorter than braking flat out from the first instant allows
    assert stop_distance >= v0 ** 2 / (2 * 6.0) - 1e-6


def test_the_profile_sampled_from_its_phases_is_what_ruckig_samples_one_time_at_a_time():
    """speed_profile samples ruckig's seven constant-jerk phases all at once; Trajectory.at_time, one
    call per time, is the reference, before and past the profile's end, and for starts at the limits."""
    limits = ProfileLimits(max_speed=35.0, max_accel=2.4, max_brake=4.05, max_jerk=4.13)
    rng = np.random.default_rng(3)
    starts = [(35.0, 2.4, 0.0), (0.0, -4.05, 20.0), (12.0, 0.0, 12.0)] + [
        (float(rng.uniform(0, 35)), float(rng.uniform(-4.05, 2.4)), float(rng.choice([0.0, rng.uniform(0, 35)])))
        for _ in range(200)]
    for v0, a0, target in starts:
        result, trajectory = velocity_trajectory(v0, a0, target, limits)
        assert result in (Result.Working, Result.Finished)
        t = np.arange(0.0, trajectory.duration + 2.0, 0.1)
        s, v, a = _sampled_phases(trajectory, t)
        reference = np.array([[values[0] for values in trajectory.at_time(min(tk, trajectory.duration))] for tk in t])
        np.testing.assert_allclose(np.c_[s, v, a], reference, atol=1e-9)
    # a start outside the limits begins with ruckig's brake pre-trajectory, which only at_time samples
    result, braking_in = velocity_trajectory(20.0, -8.0, 0.0, limits)
    assert result in (Result.Working, Result.Finished)
    assert _sampled_phases(braking_in, np.arange(0.0, 5.0, 0.1)) is None


def test_a_tick_short_of_time_gets_the_quick_mpc_solve_and_one_with_time_the_full_one(monkeypatch):
    from cogad.safety.config import SafetyConfig
    from cogad.safety.context import TickContext
    from cogad.safety.mpc import FULL_SOLVE_S
    from cogad.safety.refine import Refiner
    from cogad.safety.types import EgoState

    vehicle, config = VehicleParams(), SafetyConfig()
    refiner = Refiner(vehicle, config)
    asked = []
    solve = refiner.mpc.solve
    monkeypatch.setattr(refiner.mpc, "solve", lambda *args: asked.append(args[5]) or solve(*args))  # quick
    one = densify(np.stack([20.0 * np.arange(1, 7) * 0.5, np.zeros(6)], -1)[None], 0.5, 20.0, config.dt, config.horizon_s)
    for budget in (float("inf"), FULL_SOLVE_S / 2):
        assert refiner.refine(one, EgoState(20.0), float("inf"), TickContext(), budget_s=budget).ok
    assert asked == [False, True]
    # the quick solve is the same problem: on an easy reference it lands where the full one does
    mpc = BicycleMpc(S, DT, vehicle)
    d = _lane_change()
    full, quick = (mpc.solve(20.0, 0.0, 0.0, d.xy[0, 1:], d.speed[0, 1:], q) for q in (False, True))
    assert full.ok and quick.ok
    assert np.abs(full.solution.states - quick.solution.states).max() < 0.05


def _solve_recorded(name: str):
    """(case, mpc, result): one recorded MPC problem, over its own horizon, solved for HIGHWAY_ENV_CAR."""
    case = np.load(Path(__file__).parent / "data" / name)
    mpc = BicycleMpc(len(case["ref_v"]), DT, HIGHWAY_ENV_CAR)
    result = mpc.solve(float(case["speed0"]), float(case["accel0"]), float(case["steer0"]), case["ref_xy"], case["ref_v"])
    return case, mpc, result


def _plan_of(result) -> RefinedPlan:
    """An MPC solution as the refined plan verification judges (the last control held)."""
    states, controls = result.solution.states, result.solution.controls
    return RefinedPlan(np.arange(len(states)) * DT, states, np.vstack([controls, controls[-1:]]))


def test_mpc_keeps_the_lateral_bound_as_verification_measures_it_braking_into_a_bend():
    # recorded in the closed loop (highway-env intersection, a left turn entered at 7.4 m/s): the MPC
    # bounded each step's lateral acceleration at the speed the step ends with, verification
    # measures it at the speed it starts with, and this plan braking into the bend failed
    # verification by 2-4 % (as did every other candidate: the car fell back to a stop in the bend)
    case, _, result = _solve_recorded("mpc_fast_into_bend.npz")  # over the hand-off's 5 s
    vehicle = HIGHWAY_ENV_CAR
    assert result.ok, result.reason
    states, controls = result.solution.states, result.solution.controls
    lateral = states[:, 3] ** 2 * np.tan(np.r_[controls[:, 1], controls[-1, 1]]) / vehicle.wheelbase
    assert np.abs(lateral).max() > 0.9 * vehicle.max_lateral_accel  # the bound binds in this bend
    assert limit_violation(_plan_of(result), vehicle, DT, float(case["accel0"])) is None


def test_mpc_steers_a_standing_car_no_tighter_than_its_minimum_turning_radius():
    # recorded in the closed loop (highway-env roundabout, the constant-velocity lane keeper through
    # the layer): the car stood in a tight bend, where the lateral bound does not bind at a crawl;
    # bounded by the steering stop alone (0.6 rad, 0.23 1/m) the MPC steered past the 0.2 1/m that
    # verification holds a plan to, every refinement failed, and the car waited there for 9 s
    case, _, result = _solve_recorded("mpc_standing_in_a_tight_bend.npz")
    vehicle = HIGHWAY_ENV_CAR
    assert result.ok, result.reason
    curvature = np.tan(result.solution.controls[:, 1]) / vehicle.wheelbase
    assert np.abs(curvature).max() > 0.9 * vehicle.max_curvature  # the bend asks for the tightest turn
    assert limit_violation(_plan_of(result), vehicle, DT, float(case["accel0"])) != "limit:curvature"
    assert vehicle.steering_limit < vehicle.max_steer  # for this car the turning radius binds first


def test_an_mpc_solve_that_broke_its_bounds_is_solved_again_and_hands_off_what_its_controls_drive():
    # recorded in the closed loop (highway-env roundabout exit, the constant-velocity lane keeper
    # through the layer): the SQP stopped at its iteration cap, a QP unconverged, with steering rates
    # of 1.1 rad/s against the 0.8 it was bounded to; verification failed the plan on its limits
    # tick after tick
    case, mpc, result = _solve_recorded("mpc_unconverged_out_of_a_roundabout.npz")
    vehicle = HIGHWAY_ENV_CAR
    speed0, accel0, steer0 = float(case["speed0"]), float(case["accel0"]), float(case["steer0"])
    assert result.ok, result.reason
    states, controls = result.solution.states, result.solution.controls
    assert limit_violation(_plan_of(result), vehicle, DT, accel0) is None
    assert abs(controls[0, 1] - steer0) <= vehicle.max_steer_rate * DT + 1e-9  # from the measured steering
    assert mpc.dynamics_residual(states.T, controls.T) < 1e-9  # the states are what the controls drive
    assert np.allclose(states[0], [0.0, 0.0, 0.0, speed0])
    assert np.abs(states[:, :2] - np.vstack([np.zeros(2), case["ref_xy"]])).max() < 1.0  # still on the reference


def test_the_thorough_mpc_solve_starts_only_where_the_tick_has_time_for_it(monkeypatch):
    # the same recorded problem: its full solve breaks the bounds, and the thorough solve (2.5x the
    # QP iterations) is asked for only where what is left of the tick after the full solve holds
    # THOROUGH_SHARE times the full solve's time; without it the full solve's controls are held
    # to their bounds, and the plan still keeps every limit
    case = np.load(Path(__file__).parent / "data" / "mpc_unconverged_out_of_a_roundabout.npz")
    args = (float(case["speed0"]), float(case["accel0"]), float(case["steer0"]), case["ref_xy"], case["ref_v"])
    mpc = BicycleMpc(len(case["ref_v"]), DT, HIGHWAY_ENV_CAR)
    thorough, asked = mpc._thorough, []
    monkeypatch.setattr(mpc, "_thorough", lambda *a: asked.append(True) or thorough(*a))
    assert mpc.solve(*args).ok and asked == [True]
    asked.clear()
    short = mpc.solve(*args, time_left_s=0.0)  # no time left after the full solve, on any machine
    assert asked == []
    assert short.ok, short.reason
    assert limit_violation(_plan_of(short), HIGHWAY_ENV_CAR, DT, float(case["accel0"])) is None


def test_the_mpc_on_its_coarser_grid_tracks_a_tight_turn_it_speeds_up_through_as_the_fine_grid_does():
    # recorded in the closed loop (highway-env intersection, the network through the layer): a left
    # turn taken at the lateral bound while speeding up. Bounded only at the 0.2 s grid's steps, the
    # plan broke the bound in between, where the hand-off at 0.1 s then steered less: 0.15 m wider
    # than the fine grid's plan at 3 s, tick after tick, until the car left the road
    case = np.load(Path(__file__).parent / "data" / "mpc_speeding_up_through_a_tight_turn.npz")
    args = (float(case["speed0"]), float(case["accel0"]), float(case["steer0"]), case["ref_xy"], case["ref_v"])
    errors = []
    for grid in (1, 2):
        result = BicycleMpc(len(case["ref_v"]), DT, HIGHWAY_ENV_CAR, grid=grid).solve(*args)
        assert result.ok, result.reason
        errors.append(np.linalg.norm(result.solution.states[1:, :2] - case["ref_xy"], axis=1)[[19, 29]])
    assert np.all(errors[1] <= errors[0] + 0.1), errors


def test_the_rollout_holds_every_control_bound_whatever_it_is_given():
    vehicle = HIGHWAY_ENV_CAR
    mpc = BicycleMpc(S, DT, vehicle)
    rng = np.random.default_rng(0)
    for _ in range(20):
        wild = np.stack([rng.uniform(-20, 20, S), rng.uniform(-2, 2, S)])
        speed0 = float(rng.uniform(0, 20))
        states, controls = mpc.rollout_within_limits(speed0, 0.0, 0.0, wild)
        a, steer, v = controls[0], controls[1], states[3]
        assert v.min() >= -1e-9
        assert np.abs(np.diff(np.r_[0.0, a])).max() <= vehicle.max_jerk * DT + 1e-9
        assert np.abs(np.diff(np.r_[0.0, steer])).max() <= vehicle.max_steer_rate * DT + 1e-9
        assert np.abs(steer).max() <= vehicle.steering_limit + 1e-12
        assert mpc.dynamics_residual(states, controls) < 1e-9


def test_a_car_braking_too_hard_to_ease_off_before_it_stops_may_come_to_rest():
    """Recorded in closed loop (a junction approach, out of a fallback's braking): 1.76 m/s at
    -4.24 m/s^2, which the jerk limit cannot ease to zero before the car stops (that takes 2.2 m/s).
    The MPC's plan eases off at the limit and comes to rest with one larger step; held to the limit
    there, every refinement failed until the car stood. A jump anywhere else still fails."""
    case, _, result = _solve_recorded("mpc_coming_to_rest_out_of_braking.npz")
    vehicle, accel0 = HIGHWAY_ENV_CAR, float(case["accel0"])
    assert float(case["speed0"]) < accel0 ** 2 / (2 * vehicle.max_jerk)  # it cannot ease off before it stops
    assert result.ok, result.reason
    plan = _plan_of(result)
    v, a = plan.states[:, 3], plan.controls[:, 0]
    assert np.abs(np.diff(a)).max() / DT > 1.5 * vehicle.max_jerk  # the step into standing
    assert v.min() < 1e-3 and limit_violation(plan, vehicle, DT, accel0) is None  # it stands, then drives on

    def with_accel(values):
        return RefinedPlan(plan.t, plan.states, np.c_[values, plan.controls[:, 1]])

    moving = a.copy()
    moving[2] = moving[1] + 0.9  # a jump while the car still rolls
    assert limit_violation(with_accel(moving), vehicle, DT, accel0) == "limit:jerk"
    stop = int(np.flatnonzero(v[1:] <= 1e-3)[0])  # the control that brings it to rest
    harder = a.copy()
    harder[stop] = a[stop - 1] - 1.0  # into the stop braking harder, not easing off
    assert limit_violation(with_accel(harder), vehicle, DT, accel0) == "limit:jerk"
