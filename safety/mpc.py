"""Step 5c: a casadi nonlinear MPC with a kinematic bicycle, so that the hand-off is a trajectory the
car can drive and comes with its controls (acceleration, steering angle).

    state (x, y, yaw, v), control (a, delta), Euler steps of h (the grid's step, below):
      x' = v cos yaw, y' = v sin yaw, yaw' = v tan(delta) / wheelbase, v' = a
    minimise  sum w_pos |p - r|^2 + w_v (v - v_r)^2 + w_a a^2 + w_d delta^2 + w_da da^2 + w_dd ddelta^2
    subject to a in [-brake, accel] (or on the way back there at the jerk limit), |delta| <= steering_limit,
               |ddelta| <= steer_rate h, |da| <= jerk h,
               0 <= v <= max_speed, |v_k^2 tan(delta_k) / wheelbase| <= max_lateral_accel
The problem can be posed on a coarser grid, h = grid steps of dt, which halves its variables at
grid 2: on the bench's 35 pipeline solves 4.4 against 6.1 ms at the median and 6.3 against 12.4 ms
at p99, the plans within 4 cm of the fine grid's. The model then integrates each grid step in steps
of dt with the control ramped from the step before's (ramped), and holds the lateral bound at every
step of dt, so that what is handed off at dt, the bicycle driven by the ramped controls, is the plan
itself, every dt step within the rate and jerk limits (bounded at the grid's steps alone, a plan
speeding up through a tight junction turn broke the bound in between, and the hand-off ran 0.1-0.15
m wider). The layer keeps the fine grid (GRID_STEPS 1): in closed loop at grid 2, three of ten
held-out intersection episodes of the network through the layer left the road in a turn, in two runs
(where none did at grid 1), and the same three of the constant-velocity planner's in one.
The problem is built once per horizon as a casadi Function (SQP with the qrqp QP
solver on an expanded graph). Every solve starts from its own reference, never from an earlier tick's
solution, so that the same inputs give the same plan whatever ran before. What a solve returns is
the model driven by its controls, each held to the bounds above (rollout_within_limits): the
states are then exactly what the controls handed off do, even where the capped SQP stopped short.
"""
from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np
from numba import njit

from cogad.safety.solvers import MpcSolution, SolverResult, SolverStatus
from cogad.safety.types import VehicleParams


@dataclass(frozen=True)
class MpcWeights:
    position: float = 4.0
    speed: float = 1.0
    accel: float = 0.1
    steer: float = 1.0
    accel_rate: float = 1.0
    steer_rate: float = 20.0


BOUND_SHARE = 0.97
OVERSTEP_TOLERANCE = 1e-6  # a control bound broken by more than this marks a QP stopped unconverged
FULL_SOLVE_S = 0.04  # the full solve's p99 and a little: a tick with less left takes the quick one
# the thorough solve's QP iterations over the full one's (below): what it can cost over the full
# solve's own time, so that it starts only where the tick has that much left
THOROUGH_SHARE = 2.5
GRID_STEPS = 1  # steps of dt per step of the optimisation's grid (the module's docstring)


class BicycleMpc:
    def __init__(self, steps: int, dt: float, vehicle: VehicleParams, weights: MpcWeights = MpcWeights(),
                 max_iterations: int = 5, qp_solver: str = "qrqp", qp_options: dict | None = None,
                 grid: int = GRID_STEPS):
        """steps of dt: the horizon and the resolution of what solve returns; grid: steps of dt per
        step of the optimisation (steps must be a multiple of it)."""
        if grid < 1 or steps % grid:
            raise ValueError(f"BicycleMpc: steps ({steps}) must be a positive multiple of grid ({grid})")
        self.steps, self.dt, self.vehicle, self.grid = steps, dt, vehicle, grid
        steps, dt = steps // grid, dt * grid  # the optimisation's grid from here on
        self.grid_dt = dt
        # each grid step's tracking stands for `grid` steps of dt: the levels weigh grid times as much,
        # and a rate, a change per step grid times as large, 1 / grid as much
        w = MpcWeights(weights.position * grid, weights.speed * grid, weights.accel * grid, weights.steer * grid,
                       weights.accel_rate / grid, weights.steer_rate / grid)
        opti = ca.Opti()
        X = opti.variable(4, steps + 1)
        U = opti.variable(2, steps)
        x0 = opti.parameter(4)
        u_prev = opti.parameter(2)
        ref = opti.parameter(3, steps * grid)  # x, y, v at the steps of dt 1..N grid
        L = vehicle.wheelbase
        cost = 0
        lateral = []  # v^2 tan(delta) of every step of dt, at the speed it starts with
        opti.subject_to(X[:, 0] == x0)
        for k in range(steps):
            xk, uk = X[:, k], U[:, k]
            before = u_prev if k == 0 else U[:, k - 1]
            du = uk - before
            # the Euler steps of dt within the grid step, the controls ramped as ramped() hands them
            # off: the model planned is then exactly the one the hand-off drives (the cost is taken
            # at the grid's steps; weighing the tracking at every step of dt as well cost most of the
            # coarse grid's speed-up and tracked no closer)
            nxt = xk
            for m in range(grid):
                u = before + du * ((m + 1) / grid)
                lateral.append(nxt[3] ** 2 * ca.tan(u[1]))
                nxt = ca.vertcat(nxt[0] + self.dt * nxt[3] * ca.cos(nxt[2]), nxt[1] + self.dt * nxt[3] * ca.sin(nxt[2]),
                                 nxt[2] + self.dt * nxt[3] * ca.tan(u[1]) / L, nxt[3] + self.dt * u[0])
            opti.subject_to(X[:, k + 1] == nxt)
            r = ref[:, (k + 1) * grid - 1]
            cost += (w.position * ca.sumsqr(X[0:2, k + 1] - r[0:2]) + w.speed * (X[3, k + 1] - r[2]) ** 2
                     + w.accel * uk[0] ** 2 + w.steer * uk[1] ** 2 + w.accel_rate * du[0] ** 2 + w.steer_rate * du[1] ** 2)
            opti.subject_to(opti.bounded(-vehicle.max_jerk * dt, du[0], vehicle.max_jerk * dt))
            opti.subject_to(opti.bounded(-vehicle.max_steer_rate * dt, du[1], vehicle.max_steer_rate * dt))
        # the acceleration bounds, widened where the car starts outside them (braking out of a
        # fallback's stop) to the envelope it can return along at the jerk limit; planned at
        # BOUND_SHARE of the limits, because the capped SQP's last iterate may overstep its bounds a
        # little and verification holds the plan to the limits themselves
        brake, accel = BOUND_SHARE * vehicle.max_brake, BOUND_SHARE * vehicle.max_accel
        for k in range(steps):
            back = vehicle.max_jerk * dt * (k + 1)
            opti.subject_to(opti.bounded(ca.fmin(-brake, u_prev[0] + back), U[0, k], ca.fmax(accel, u_prev[0] - back)))
        # the steering within both the stop and the minimum turning radius: bounded by the stop alone,
        # a car standing in a tight bend steered to 0.6 rad (0.23 1/m) while the speed was too low
        # for the lateral bound to bind, failed verification's curvature limit, and waited there
        opti.subject_to(opti.bounded(-vehicle.steering_limit, U[1, :], vehicle.steering_limit))
        opti.subject_to(opti.bounded(0.0, X[3, :], vehicle.max_speed))
        # the lateral acceleration of each step of dt at the speed it starts with, as the dynamics
        # turn the car (yaw' = v_k tan(delta_k) / L) and as verification measures it, and the last
        # control at the end speed, which verification also holds it to. Bounded at the end speed of
        # each step instead, a plan braking into a bend it entered fast passed here and failed
        # verification by 2-4 %; every candidate then failed and the car fell back to a stop inside
        # the bend. Bounded at the grid's steps alone, a plan speeding up through a tight turn broke
        # it in between, where the hand-off then steered less and ran 0.1-0.15 m wider 2-3 s on
        lateral = ca.horzcat(*lateral, X[3, -1] ** 2 * ca.tan(U[1, -1])) / L
        opti.subject_to(opti.bounded(-vehicle.max_lateral_accel, lateral, vehicle.max_lateral_accel))
        opti.minimize(cost)
        # capped so that one hard solve cannot take a tick's budget: measured on 60 random references,
        # 15 SQP x 50 QP iterations gave a p99 of 79 ms, 5 x 20 one of 30 ms with fewer failures
        # (a failed solve is judged by its residual and the next candidate or the fallback takes over)
        qp_options = {"print_iter": False, "print_header": False, "error_on_fail": False, "max_iter": 20} \
            if qp_options is None else qp_options

        def compiled(name: str, qp_iterations: int):
            opti.solver("sqpmethod", {"expand": True, "qpsol": qp_solver, "max_iter": max_iterations,
                                      "print_header": False, "print_iteration": False, "print_time": False,
                                      "print_status": False, "error_on_fail": False,
                                      "qpsol_options": {**qp_options, "max_iter": qp_iterations}})
            return opti.to_function(name, [x0, u_prev, ref, X, U], [X, U])

        self._function = compiled("bicycle_mpc", qp_options["max_iter"])
        # for a tick short of time: half the QP iterations, a p99 of 21 ms instead of 38 ms on the 404
        # solves of four closed-loop episodes (9 failed instead of 7; some hard references, such as
        # easing off a hard stop at the jerk limit, need the full solve)
        self._quick = compiled("bicycle_mpc_quick", max(qp_options["max_iter"] // 2, 1))
        # for a solve whose controls broke the linear bounds they were given (a QP stopped at its cap
        # unconverged): 2.5x the QP iterations, which on the recorded roundabout exit converged in 4
        # SQP iterations where the full solve stopped at its 5 (every solve pays 1 ms more at the
        # median with this cap, so only such a solve takes it)
        self._thorough = compiled("bicycle_mpc_thorough", max(int(qp_options["max_iter"] * THOROUGH_SHARE), 1))

    def solve(self, speed0: float, accel0: float, steer0: float, reference_xy: np.ndarray,
              reference_speed: np.ndarray, quick: bool = False, time_left_s: float = math.inf) -> SolverResult:
        """reference_xy (N, 2), reference_speed (N,) at dt..N dt; the ego starts at the origin, yaw 0.
        Returns states (N+1, 4) [x, y, yaw, v] and controls (N, 2) [a, delta] at dt. quick: the
        solve with half the QP iterations, for a tick that has less than FULL_SOLVE_S left.
        time_left_s: what the tick has left for this solve; the thorough solve after a full one whose
        controls broke their bounds starts only where THOROUGH_SHARE times the full solve's time is
        left after it (on hard references the full solve took 30 ms and the thorough one 60-70 ms
        more, most of them failing even so: with a 60 ms budget such a tick took 140 ms). Without
        it, what is handed off is the full solve's controls held to their bounds
        (rollout_within_limits), verified as every plan is."""
        started = time.perf_counter()
        x0 = np.array([0.0, 0.0, 0.0, max(speed0, 0.0)])
        ref = np.vstack([reference_xy.T, reference_speed[None]])
        # the initial guess at the grid's steps
        reference_xy, reference_speed = reference_xy[self.grid - 1::self.grid], reference_speed[self.grid - 1::self.grid]
        # the initial guess is the reference itself, never an earlier tick's solution: the SQP stops
        # after a few iterations, so a guess carried over from another scene would move the answer
        n = len(reference_speed)
        x_init = np.vstack([np.c_[np.zeros(2), reference_xy.T], np.zeros((1, n + 1)), np.r_[speed0, reference_speed][None]])
        x_init[2, 1:] = np.arctan2(np.diff(np.c_[np.zeros(2), reference_xy.T][1]), np.diff(np.c_[np.zeros(2), reference_xy.T][0]))
        u_init = np.zeros((2, n))
        try:
            X, U = (self._quick if quick else self._function)(x0, np.array([accel0, steer0]), ref, x_init, u_init)
            X, U = np.asarray(X), np.asarray(U)
            spent = time.perf_counter() - started
            if (not quick and self.control_overstep(U, accel0, steer0, self.grid_dt) > OVERSTEP_TOLERANCE
                    and time_left_s - spent >= THOROUGH_SHARE * spent):
                X, U = (np.asarray(v) for v in self._thorough(x0, np.array([accel0, steer0]), ref, x_init, u_init))
        except Exception as exc:
            return SolverResult("casadi", SolverStatus.FAILED, reason=f"{type(exc).__name__}: {exc}",
                                time_s=time.perf_counter() - started)
        if not np.isfinite(X).all() or not np.isfinite(U).all():
            return SolverResult("casadi", SolverStatus.FAILED, reason="non-finite solution",
                                time_s=time.perf_counter() - started)
        # judged by the model's own residual rather than Function.stats(), which keeps ~0.7 KB per call
        # in casadi 3.8 and so grows a long-running planner's memory
        fine = self.ramped(U, accel0, steer0)
        residual = self.dynamics_residual(X, fine, self.grid)
        status = (SolverStatus.SOLVED if residual < 1e-4 else SolverStatus.SOLVED_INACCURATE if residual < 0.05
                  else SolverStatus.FAILED)
        if status == SolverStatus.FAILED:
            return SolverResult("casadi", status, reason=f"dynamics residual {residual:.3g}",
                                time_s=time.perf_counter() - started)
        X, U = self.rollout_within_limits(speed0, accel0, steer0, fine)
        return SolverResult("casadi", status, MpcSolution(X.T.copy(), U.T.copy()),
                            f"dynamics residual {residual:.2g}", time.perf_counter() - started)

    def ramped(self, U: np.ndarray, accel0: float, steer0: float) -> np.ndarray:
        """(2, N) controls at dt from the grid's controls U (2, N / grid): over each grid step the
        control ramps from the one before (the measured one at first) to the step's own, in equal
        steps of dt, so that a grid step's change within the limits is one within them at dt."""
        if self.grid == 1:
            return U
        before = np.c_[[accel0, steer0], U[:, :-1]]
        share = np.arange(1, self.grid + 1) / self.grid
        return (before[:, :, None] + (U - before)[:, :, None] * share).reshape(2, -1)

    def control_overstep(self, U: np.ndarray, accel0: float, steer0: float, dt: float | None = None) -> float:
        """How far [in the bound's units a step] the controls U (2, N), at steps of dt (the hand-off's
        by default), break the linear bounds the MPC gives them: the jerk and steering-rate steps
        from the measured controls, and the steering limit (0 where they keep them all)."""
        a, d = np.r_[accel0, U[0]], np.r_[steer0, U[1]]
        veh, dt = self.vehicle, self.dt if dt is None else dt
        return float(max(np.abs(np.diff(a)).max() - veh.max_jerk * dt, np.abs(np.diff(d)).max() - veh.max_steer_rate * dt,
                         np.abs(U[1]).max() - veh.steering_limit, 0.0))

    def rollout_within_limits(self, speed0: float, accel0: float, steer0: float, U: np.ndarray
                              ) -> tuple[np.ndarray, np.ndarray]:
        """(states (4, N+1), controls (2, N)): the controls U (2, N) held, step by step, to the bounds
        the MPC sets them (acceleration within its envelope and the jerk limit, steering within the
        steering limit, its rate limit and the lateral bound at the step's speeds, speed never
        below 0), and the bicycle model driven by them from the ego now. The capped SQP's last
        iterate can overstep its bounds (measured on recorded roundabout ticks: steering rates of
        1.1 rad/s against 0.8, after 5 iterations unconverged), and its states then are not
        exactly what its controls drive: verification failed such plans on their limits and the car
        kept a stale plan off its lane. The rollout is what the car does under the controls handed
        off, exactly (where the solve converged, the same plan within its residual)."""
        veh = self.vehicle
        return _rollout(float(speed0), float(accel0), float(steer0), np.ascontiguousarray(U, np.float64), self.dt,
                        veh.max_jerk * self.dt, veh.max_steer_rate * self.dt, veh.steering_limit,
                        BOUND_SHARE * veh.max_brake, BOUND_SHARE * veh.max_accel, veh.wheelbase,
                        veh.max_lateral_accel * veh.wheelbase)

    def dynamics_residual(self, X: np.ndarray, U: np.ndarray, substeps: int = 1) -> float:
        """Largest violation of the bicycle model between consecutive states (4, N+1) under controls
        (2, N substeps) at dt, `substeps` Euler steps of dt from each state to the next."""
        dt, L = self.dt, self.vehicle.wheelbase
        x, y, yaw, v = X[:, :-1]
        for m in range(substeps):
            a, steer = U[0, m::substeps], U[1, m::substeps]
            x, y, yaw, v = x + dt * v * np.cos(yaw), y + dt * v * np.sin(yaw), yaw + dt * v * np.tan(steer) / L, v + dt * a
        return float(np.abs(X[:, 1:] - np.stack([x, y, yaw, v])).max())

    def reset(self) -> None:
        """Nothing to forget: every solve starts from its own reference."""


@njit(cache=True)
def _rollout(speed0, accel0, steer0, U, dt, jerk_step, rate_step, steer_limit, brake, accel, wheelbase,
             lateral_share):
    """BicycleMpc.rollout_within_limits' loop, compiled: 50 short sequential steps, which in Python
    cost 0.4 ms a solve, mostly the interpreter's."""
    n = U.shape[1]
    X, held = np.empty((4, n + 1)), np.empty((2, n))
    x = y = yaw = 0.0
    v = max(speed0, 0.0)
    X[0, 0], X[1, 0], X[2, 0], X[3, 0] = x, y, yaw, v
    last_a, last_d = accel0, steer0
    for k in range(n):
        a, d = U[0, k], U[1, k]
        back = jerk_step * (k + 1)
        a = min(max(a, last_a - jerk_step, min(-brake, accel0 + back)), last_a + jerk_step, max(accel, accel0 - back))
        a = max(a, -v / dt)  # a stop stays a stop
        v_next = v + dt * a
        fastest = max(v, v_next)
        cap = math.atan(lateral_share / (fastest * fastest)) if fastest > 0.0 else steer_limit
        d = min(max(d, last_d - rate_step, -steer_limit, -cap), last_d + rate_step, steer_limit, cap)
        x, y, yaw = x + dt * v * math.cos(yaw), y + dt * v * math.sin(yaw), yaw + dt * v * math.tan(d) / wheelbase
        v = v_next
        X[0, k + 1], X[1, k + 1], X[2, k + 1], X[3, k + 1] = x, y, yaw, v
        held[0, k], held[1, k] = a, d
        last_a, last_d = a, d
    return X, held
