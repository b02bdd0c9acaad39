"""Step 5a: smooth a trajectory with a quadratic program, solved by OSQP (set up once per problem shape,
its factorisation reused, its iterates started afresh each solve) or by any qpsolvers backend (for users and for cross-checks).

Variables: the positions p_1..p_S (x then y) at dt, then one longitudinal slack e_i per step. The ego now is p_0 = 0 and a virtual p_-1 =
(-v0 dt, 0) carries the current velocity, so the first accelerations and jerks join the present.
  minimise   w_track |p - r|^2 + w_accel |a - a_r|^2 + w_jerk |j|^2 + w_slack |e|^2
             (a, j: finite differences from the ego's motion now; a_r the reference's own acceleration)
  subject to |n_i . (p_i - r_i)| <= corridor_i       lateral corridor around the reference r
             |t_i . (p_i - r_i)| <= corridor_lon + e_i  keeps the timing (soft: e_i >= 0, penalised)
             -max_brake <= t_i . a_i <= max_accel
             |n_i . a_i| <= min(max_lateral_accel, max_curvature v_i^2)
             |t_i . j_i| <= max_jerk
with t_i, n_i the reference's tangent and normal. The corridor is narrowed where agents are near
(the caller passes per-step widths), so the smoothed path keeps clear of them.
Only the values of A change between cycles, never its pattern, so OSQP can update in place.
"""
from __future__ import annotations

import functools
import time
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from cogad.safety.solvers import SmoothedPath, SolverResult, SolverStatus


@dataclass(frozen=True)
class SmoothingWeights:
    track: float = 1.0
    accel: float = 0.05
    jerk: float = 0.02


@dataclass(frozen=True)
class SmoothingLimits:
    max_accel: float
    max_brake: float
    max_jerk: float
    max_lateral_accel: float
    max_curvature: float
    corridor_lon_m: float = 1.0


@dataclass(frozen=True)
class QPProblem:
    """min 1/2 z'Pz + q'z s.t. l <= Az <= u, the form OSQP takes; z = [x_1..x_S, y_1..y_S, e_1..e_S].

    A is given by its nonzeros (values at the smoother's fixed pattern, rows and cols) and built as
    OSQP's csc matrix only when asked for: the dense solvers take it straight from the values (the
    sparse construction and its row slicing cost 1.1 ms a solve, five times DAQP's own solve)."""

    P: sp.csc_matrix
    q: np.ndarray
    values: np.ndarray
    rows: np.ndarray
    cols: np.ndarray
    l: np.ndarray
    u: np.ndarray
    P_dense: np.ndarray | None = None  # P as an array, when the caller has it (copied for each solve)

    @functools.cached_property
    def A(self) -> sp.csc_matrix:
        """The constraint matrix, every entry of the pattern stored (explicit zeros too), so that its
        data line up with the pattern from one problem to the next (OSQP's update takes them so)."""
        return sp.csc_matrix(sp.coo_matrix((self.values, (self.rows, self.cols)), shape=(len(self.l), len(self.q))))

    def inequality_form(self, sparse: bool) -> tuple:
        """(P, q, G, h) with G z <= h, the qpsolvers form (rows of A stacked as [A; -A]); csc matrices
        for sparse backends, arrays for dense ones (the same arrays the csc form would give, zeros'
        signs included)."""
        finite_u, finite_l = np.isfinite(self.u), np.isfinite(self.l)
        h = np.concatenate([self.u[finite_u], -self.l[finite_l]])
        if sparse:
            return self.P, self.q, sp.vstack([self.A[finite_u], -self.A[finite_l]], format="csc"), h
        dense = np.zeros((len(self.l), len(self.q)))
        dense[self.rows, self.cols] = self.values
        # + 0.0: the csc form's toarray adds each stored entry to a zero, so its zeros are all +0.0
        g = np.vstack([dense[finite_u], -dense[finite_l]]) + 0.0
        # a copy: DAQP takes the array as a writable buffer
        return (self.P.toarray() if self.P_dense is None else self.P_dense.copy()), self.q, g, h


def _difference_maps(steps: int, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Dense maps from the padded positions [p_-1, p_0, p_1..p_S] (S+2) to accelerations a_0..a_{S-1}
    (S rows) and jerks j_0..j_{S-1} (S rows, j_0 against the current acceleration, passed as a constant)."""
    d2 = np.zeros((steps, steps + 2))
    for i in range(steps):  # a_i at p_i: (p_{i+1} - 2 p_i + p_{i-1}) / dt^2, indices shifted by 1
        d2[i, i:i + 3] = np.array([1.0, -2.0, 1.0]) / dt ** 2
    d3 = np.zeros((steps, steps + 2))
    d3[1:] = (d2[1:] - d2[:-1]) / dt
    d3[0] = d2[0] / dt  # minus the current acceleration, added as a constant
    return d2, d3


# constraint blocks of S rows each: (name, direction of the positions' coefficients, difference
# operator, coefficient of the step's longitudinal slack)
_BLOCKS = (("lateral_corridor", "normal", None, 0.0), ("longitudinal_upper", "tangent", None, -1.0),
           ("longitudinal_lower", "tangent", None, 1.0), ("longitudinal_accel", "tangent", "d2", 0.0),
           ("lateral_accel", "normal", "d2", 0.0), ("jerk", "tangent", "d3", 0.0), ("slack", None, None, 1.0))
_SLACK_AXIS = 2


MAX_ITERATE_RESIDUAL = 1e-3  # [m], on the corridor rows; accelerations and jerks are scaled to match
# OSQP (ADMM) converges in a few hundred iterations when the limits are slack, but stalls on
# problems whose acceleration and jerk limits are active over many steps (a car braking hard whose
# plan wants it faster: measured in closed loop, most such solves ran to 4000 iterations, 25 ms).
# On the benchmark's scenes it reached its 400-iteration budget in every one of 62 solves (4 ms
# each) before DAQP solved them. DAQP, an exact active-set solver that takes 1-2.5 ms on these
# 90-variable problems whatever their active set, therefore goes first (through qpsolvers), and
# OSQP, set up once, takes what DAQP does not return (or all of it where DAQP is not installed).
OSQP_MAX_ITERATIONS = 400
OSQP_INITIAL_RHO = 0.1  # OSQP's default step size, restored before every solve
ACTIVE_SET_SOLVER = "daqp"


class TrajectorySmoother:
    """The smoothing QP of one horizon length: solved by the active-set solver (DAQP, a fresh exact
solve each time), and by OSQP, set up once, where that returns nothing; each OSQP solve starts from
zero iterates, so that an earlier tick's answer never moves this one.

    The longitudinal corridor is soft: a slack per step, penalised by slack_weight, lets the timing
    move as far as the acceleration and jerk limits require (a planner that misjudges the current
    speed proposes a schedule no car can follow), while the lateral corridor, which keeps the path
    clear of the agents, and every kinematic limit stay hard. The verification step screens the
    result again, so a timing that moved is never handed off unchecked."""

    def __init__(self, steps: int, dt: float, limits: SmoothingLimits, weights: SmoothingWeights = SmoothingWeights(),
                 slack_weight: float = 100.0, osqp_max_iterations: int = OSQP_MAX_ITERATIONS,
                 active_set_solver: str | None = ACTIVE_SET_SOLVER):
        self.steps, self.dt, self.limits, self.weights = steps, dt, limits, weights
        self.osqp_max_iterations, self.active_set_solver = osqp_max_iterations, active_set_solver
        d2, d3 = _difference_maps(steps, dt)
        self._d2_free, self._d3_free = d2[:, 2:], d3[:, 2:]  # columns of p_1..p_S
        self._d2_fixed, self._d3_fixed = d2[:, :2], d3[:, :2]  # columns of p_-1, p_0
        w = weights
        self._d2_gram = self._d2_free.T @ self._d2_free
        h = 2 * (w.track * np.eye(steps) + w.accel * self._d2_gram + w.jerk * self._d3_free.T @ self._d3_free)
        self.P = sp.csc_matrix(sp.block_diag([h, h, 2 * slack_weight * np.eye(steps)]))
        self._P_dense = self.P.toarray()
        self._pattern = self._constraint_pattern()
        self._solver: osqp.OSQP | None = None

    def _row_scale(self, op: str | None) -> float:
        # difference rows are scaled by dt^2 (accelerations) or dt^3 (jerks), as are their bounds, so
        # that every coefficient is O(1) and OSQP converges tightly
        return {"d2": self.dt ** 2, "d3": self.dt ** 3}.get(op, 1.0)

    def _constraint_pattern(self) -> tuple[np.ndarray, np.ndarray]:
        """The nonzeros of A in a fixed order, block by block (_BLOCKS), each row touching the x and y
        columns of the positions it reads and its step's slack. Returns (row, column) of every nonzero
        and keeps, per entry, its step, axis (0 x, 1 y, 2 slack), direction and coefficient for build()."""
        s = self.steps
        ops = {"d2": self._d2_free, "d3": self._d3_free}
        rows, cols, steps, axes, dirs, coeffs = [], [], [], [], [], []
        for block, (_, direction, op_name, slack) in enumerate(_BLOCKS):
            op = ops.get(op_name)
            for i in range(s):
                row = block * s + i
                if direction is not None:
                    span = [i] if op is None else np.flatnonzero(op[i]).tolist()
                    for c in span:
                        coeff = 1.0 if op is None else op[i, c] * self._row_scale(op_name)
                        rows += [row, row]
                        cols += [c, s + c]
                        steps += [i, i]
                        axes += [0, 1]
                        dirs += [direction, direction]
                        coeffs += [coeff, coeff]
                if slack:
                    rows.append(row)
                    cols.append(2 * s + i)
                    steps.append(i)
                    axes.append(_SLACK_AXIS)
                    dirs.append("none")
                    coeffs.append(slack)
        self._entry_step, self._entry_axis = np.array(steps), np.array(axes)
        self._entry_tangent = np.array([d == "tangent" for d in dirs])
        self._entry_coeff = np.array(coeffs)
        return np.array(rows), np.array(cols)

    def build(self, reference: np.ndarray, corridor: np.ndarray, speed0: float, accel0: float,
              curvature0: float, ref_speed: np.ndarray, ref_yaw: np.ndarray) -> QPProblem:
        """reference (S, 2) positions at dt..S dt; corridor (S,) lateral half widths [m]; ref_speed,
        ref_yaw (S,) of the reference. The current acceleration is clipped into the limits first (the
        jerk limit could not otherwise bring it inside them in the first step)."""
        s, dt, lim, w = self.steps, self.dt, self.limits, self.weights
        tangent = np.stack([np.cos(ref_yaw), np.sin(ref_yaw)], -1)
        normal = np.stack([-tangent[:, 1], tangent[:, 0]], -1)
        fixed = np.array([[-speed0 * dt, 0.0], [0.0, 0.0]])  # p_-1, p_0
        a_const = self._d2_fixed @ fixed  # (S, 2)
        accel0 = float(np.clip(accel0, -lim.max_brake, lim.max_accel))
        current_accel = np.array([accel0, speed0 ** 2 * curvature0])
        j_const = self._d3_fixed @ fixed
        j_const[0] -= current_accel / dt
        # the acceleration is penalised where it departs from the reference's own (both start from
        # the ego's motion now, so that term is D2 (p - r)): penalised whole, it pulled every bend
        # straight until the path rode the corridor's outer edge, 0.8-1 m off a reference on the
        # lane's centre, and each tick's hand-off took the car further out of the bend (highway-env
        # roundabout exits, where it left the road). The jerk is penalised whole: it smooths kinks
        q_axis = [-2 * w.track * reference[:, k] - 2 * w.accel * self._d2_gram @ reference[:, k]
                  + 2 * w.jerk * self._d3_free.T @ j_const[:, k] for k in range(2)]
        q = np.concatenate(q_axis + [np.zeros(s)])
        # values in the pattern's order: the coefficient times the tangent or the normal at the row's
        # step for position entries, the fixed coefficient for slack entries
        direction = np.where(self._entry_tangent[:, None], tangent[self._entry_step], normal[self._entry_step])
        is_slack = self._entry_axis == _SLACK_AXIS
        component = direction[np.arange(len(direction)), np.minimum(self._entry_axis, 1)]
        values = self._entry_coeff * np.where(is_slack, 1.0, component)
        rows, cols = self._pattern
        ref_n = (normal * reference).sum(-1)
        ref_t = (tangent * reference).sum(-1)
        a_t = (tangent * a_const).sum(-1)
        a_n = (normal * a_const).sum(-1)
        j_t = (tangent * j_const).sum(-1)
        lat_limit = np.minimum(lim.max_lateral_accel, lim.max_curvature * np.maximum(ref_speed, 0.5) ** 2)
        sa, sj = self._row_scale("d2"), self._row_scale("d3")
        inf = np.full(s, np.inf)
        lower = np.concatenate([ref_n - corridor, -inf, ref_t - lim.corridor_lon_m, sa * (-lim.max_brake - a_t),
                                sa * (-lat_limit - a_n), sj * (-lim.max_jerk - j_t), np.zeros(s)])
        upper = np.concatenate([ref_n + corridor, ref_t + lim.corridor_lon_m, inf, sa * (lim.max_accel - a_t),
                                sa * (lat_limit - a_n), sj * (lim.max_jerk - j_t), inf])
        return QPProblem(self.P, q, values, rows, cols, lower, upper, self._P_dense)

    def reset(self) -> None:
        """Forget the warm start (the next solve sets OSQP up afresh)."""
        self._solver = None

    def solve(self, problem: QPProblem) -> SolverResult:
        """The active-set solver (`active_set_solver`, through qpsolvers) first; when it returns no
        solution other than for infeasibility, OSQP solves the same problem. The result names the
        solver that gave it, and its reason says what the first one reported."""
        if self.active_set_solver is None:
            return self.solve_osqp(problem)
        first = solve_with_qpsolvers(problem, self.steps, self.active_set_solver)
        if first.status in (SolverStatus.SOLVED, SolverStatus.INFEASIBLE):
            return first
        second = self.solve_osqp(problem)
        reason = f"{first.solver}: {first.reason}; {second.reason}".rstrip("; ")
        return SolverResult(second.solver, second.status, second.solution, reason, first.time_s + second.time_s,
                            second.iterations)

    def solve_osqp(self, problem: QPProblem) -> SolverResult:
        """OSQP alone, set up once and then updated (its iterates reset)."""
        started = time.perf_counter()
        try:
            if self._solver is None:
                self._solver = osqp.OSQP()
                self._solver.setup(P=problem.P, q=problem.q, A=problem.A, l=problem.l, u=problem.u, verbose=False,
                                   warm_starting=True, polishing=False, eps_abs=1e-6, eps_rel=1e-6, rho=OSQP_INITIAL_RHO,
                                   max_iter=self.osqp_max_iterations)
            else:
                self._solver.update(q=problem.q, l=problem.l, u=problem.u, Ax=problem.A.data)
            # the set-up is reused, the iterates and the adapted step size are not: an earlier tick's
            # answer must not move this one (OSQP stops at a tolerance, so where it starts shows in
            # where it stops)
            self._solver.update_settings(rho=OSQP_INITIAL_RHO)
            self._solver.warm_start(x=np.zeros(problem.P.shape[0]), y=np.zeros(problem.A.shape[0]))
            res = self._solver.solve(raise_error=False)
        except Exception as exc:  # the adapter's contract: a result, never an exception
            self._solver = None
            return SolverResult("osqp", SolverStatus.FAILED, reason=f"osqp raised {type(exc).__name__}: {exc}",
                                time_s=time.perf_counter() - started)
        text = str(res.info.status)
        status = {"solved": SolverStatus.SOLVED, "solved inaccurate": SolverStatus.SOLVED_INACCURATE,
                  "maximum iterations reached": SolverStatus.MAX_ITERATIONS}.get(
            text, SolverStatus.INFEASIBLE if "infeasible" in text else SolverStatus.FAILED)
        if status == SolverStatus.MAX_ITERATIONS and res.x is not None and res.info.prim_res < MAX_ITERATE_RESIDUAL:
            # a nearly feasible last iterate is still a smoothed path; the MPC and the verification that
            # follow enforce the limits exactly, so nothing unverified is handed off
            status = SolverStatus.SOLVED_INACCURATE
            text = f"maximum iterations reached, primal residual {res.info.prim_res:.2g}"
        solution = SmoothedPath(positions(res.x, self.steps)) if status.usable and res.x is not None else None
        return SolverResult("osqp", status, solution, text, time.perf_counter() - started, int(res.info.iter))


def positions(z: np.ndarray, steps: int) -> np.ndarray:
    """(S, 2) positions from a solution vector [x_1..x_S, y_1..y_S, slacks]."""
    return np.asarray(z, float)[: 2 * steps].reshape(2, steps).T.copy()


def solve_with_qpsolvers(problem: QPProblem, steps: int, solver: str) -> SolverResult:
    """The same QP through qpsolvers with any installed backend (a fresh solve each call)."""
    started = time.perf_counter()
    try:
        import qpsolvers

        if solver not in qpsolvers.available_solvers:
            return SolverResult(solver, SolverStatus.FAILED,
                                reason=f"qpsolvers backend {solver!r} is not installed; available: {qpsolvers.available_solvers}")
        P, q, G, h = problem.inequality_form(sparse=solver in qpsolvers.sparse_solvers)
        x = qpsolvers.solve_qp(P, q, G, h, solver=solver)
    except Exception as exc:
        return SolverResult(solver, SolverStatus.FAILED, reason=f"{type(exc).__name__}: {exc}", time_s=time.perf_counter() - started)
    if x is None:
        return SolverResult(solver, SolverStatus.INFEASIBLE, reason="no solution returned", time_s=time.perf_counter() - started)
    return SolverResult(solver, SolverStatus.SOLVED, SmoothedPath(positions(x, steps)),
                        time_s=time.perf_counter() - started)


def solve_with_casadi(problem: QPProblem, steps: int) -> SolverResult:
    """The same QP through casadi's qrqp active-set solver (a third, independent implementation)."""
    started = time.perf_counter()
    try:
        import casadi as ca

        n = problem.P.shape[0]
        H = ca.DM(problem.P.toarray())
        A = ca.DM(problem.A.toarray())
        solver = ca.conic("smoothing_qp", "qrqp", {"h": H.sparsity(), "a": A.sparsity()},
                          {"print_iter": False, "print_header": False, "error_on_fail": False})
        big = 1e20
        out = solver(h=H, g=problem.q, a=A, lba=np.nan_to_num(problem.l, neginf=-big), uba=np.nan_to_num(problem.u, posinf=big),
                     lbx=-big * np.ones(n), ubx=big * np.ones(n))
        ok = bool(solver.stats().get("success", False))
    except Exception as exc:
        return SolverResult("casadi_qrqp", SolverStatus.FAILED, reason=f"{type(exc).__name__}: {exc}",
                            time_s=time.perf_counter() - started)
    if not ok:
        return SolverResult("casadi_qrqp", SolverStatus.FAILED, reason="qrqp did not converge", time_s=time.perf_counter() - started)
    return SolverResult("casadi_qrqp", SolverStatus.SOLVED, SmoothedPath(positions(np.asarray(out["x"]).reshape(-1), steps)),
                        time_s=time.perf_counter() - started)
