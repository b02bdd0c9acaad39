"""Step 5a: smooth a trajectory with a quadratic program, solved by OSQP (warm-started, one solver per
problem shape) or by any qpsolvers backend (for users and for cross-checks).

Variables: the positions p_1..p_S (x then y) at dt. The ego now is p_0 = 0 and a virtual p_-1 =
(-v0 dt, 0) carries the current velocity, so the first accelerations and jerks join the present.
  minimise   w_track |p - r|^2 + w_accel |a|^2 + w_jerk |j|^2      (a, j: finite differences)
  subject to |n_i . (p_i - r_i)| <= corridor_i       lateral corridor around the reference r
             |t_i . (p_i - r_i)| <= corridor_lon      keeps the timing, hence the screened schedule
             -max_brake <= t_i . a_i <= max_accel
             |n_i . a_i| <= min(max_lateral_accel, max_curvature v_i^2)
             |t_i . j_i| <= max_jerk
with t_i, n_i the reference's tangent and normal. The corridor is narrowed where agents are near
(the caller passes per-step widths), so the smoothed path keeps clear of them.
Only the values of A change between cycles, never its pattern, so OSQP can update in place.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from safety.solvers import SolverResult, SolverStatus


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
    """min 1/2 z'Pz + q'z s.t. l <= Az <= u, the form OSQP takes; z = [x_1..x_S, y_1..y_S]."""

    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    l: np.ndarray
    u: np.ndarray

    def inequality_form(self, sparse: bool) -> tuple:
        """(P, q, G, h) with G z <= h, the qpsolvers form (rows of A stacked as [A; -A]); csc matrices
        for sparse backends, arrays for dense ones."""
        finite_u, finite_l = np.isfinite(self.u), np.isfinite(self.l)
        g = sp.vstack([self.A[finite_u], -self.A[finite_l]], format="csc")
        h = np.concatenate([self.u[finite_u], -self.l[finite_l]])
        if sparse:
            return self.P, self.q, g, h
        return self.P.toarray(), self.q, g.toarray(), h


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


class TrajectorySmoother:
    """One OSQP solver per horizon length, warm-started from the previous cycle."""

    def __init__(self, steps: int, dt: float, limits: SmoothingLimits, weights: SmoothingWeights = SmoothingWeights()):
        self.steps, self.dt, self.limits, self.weights = steps, dt, limits, weights
        d2, d3 = _difference_maps(steps, dt)
        self._d2_free, self._d3_free = d2[:, 2:], d3[:, 2:]  # columns of p_1..p_S
        self._d2_fixed, self._d3_fixed = d2[:, :2], d3[:, :2]  # columns of p_-1, p_0
        w = weights
        h = 2 * (w.track * np.eye(steps) + w.accel * self._d2_free.T @ self._d2_free + w.jerk * self._d3_free.T @ self._d3_free)
        self._hessian_axis = h
        self.P = sp.csc_matrix(sp.block_diag([h, h]))
        self._pattern = self._constraint_pattern()
        self._solver: osqp.OSQP | None = None

    def _constraint_pattern(self) -> tuple[np.ndarray, np.ndarray]:
        """The nonzeros of A in a fixed order: 5 blocks of S rows (lateral corridor, longitudinal
        corridor, longitudinal and lateral acceleration, jerk), each row touching the x and y columns
        of the positions it reads. Returns (row, column) of every nonzero and fills the per-entry
        block, step and difference coefficient used by build()."""
        s = self.steps
        rows, cols, blocks, steps, coeffs = [], [], [], [], []
        for block in range(5):
            op = {2: self._d2_free, 3: self._d2_free, 4: self._d3_free}.get(block)
            for i in range(s):
                span = [i] if op is None else np.flatnonzero(op[i]).tolist()
                for c in span:
                    # difference rows are scaled by dt^2 (accelerations) or dt^3 (jerks), as are their
                    # bounds, so that every coefficient is O(1) and OSQP converges tightly
                    coeff = 1.0 if op is None else op[i, c] * self._row_scale(block)
                    rows += [block * s + i] * 2
                    cols += [c, s + c]
                    blocks += [block] * 2
                    steps += [i] * 2
                    coeffs += [coeff] * 2
        self._entry_block, self._entry_step, self._entry_coeff = np.array(blocks), np.array(steps), np.array(coeffs)
        self._entry_axis = np.tile([0, 1], len(rows) // 2)
        return np.array(rows), np.array(cols)

    def _row_scale(self, block: int) -> float:
        return 1.0 if block < 2 else (self.dt ** 2 if block < 4 else self.dt ** 3)

    def build(self, reference: np.ndarray, corridor: np.ndarray, speed0: float, accel0: float,
              curvature0: float, ref_speed: np.ndarray, ref_yaw: np.ndarray) -> QPProblem:
        """reference (S, 2) positions at dt..S dt; corridor (S,) lateral half widths [m]; ref_speed,
        ref_yaw (S,) of the reference."""
        s, dt, lim, w = self.steps, self.dt, self.limits, self.weights
        tangent = np.stack([np.cos(ref_yaw), np.sin(ref_yaw)], -1)
        normal = np.stack([-tangent[:, 1], tangent[:, 0]], -1)
        fixed = np.array([[-speed0 * dt, 0.0], [0.0, 0.0]])  # p_-1, p_0
        a_const = self._d2_fixed @ fixed  # (S, 2)
        current_accel = np.array([accel0, speed0 ** 2 * curvature0])
        j_const = self._d3_fixed @ fixed
        j_const[0] -= current_accel / dt
        q_axis = [-2 * w.track * reference[:, k] + 2 * w.accel * self._d2_free.T @ a_const[:, k]
                  + 2 * w.jerk * self._d3_free.T @ j_const[:, k] for k in range(2)]
        q = np.concatenate(q_axis)
        # values in the pattern's order: the coefficient times the tangent (longitudinal rows) or the
        # normal (lateral rows) at the row's step
        along = np.isin(self._entry_block, (1, 2, 4))
        direction = np.where(along[:, None], tangent[self._entry_step], normal[self._entry_step])
        values = self._entry_coeff * direction[np.arange(len(direction)), self._entry_axis]
        rows, cols = self._pattern
        A = sp.csc_matrix(sp.coo_matrix((values, (rows, cols)), shape=(5 * s, 2 * s)))
        ref_n = (normal * reference).sum(-1)
        ref_t = (tangent * reference).sum(-1)
        a_t = (tangent * a_const).sum(-1)
        a_n = (normal * a_const).sum(-1)
        j_t = (tangent * j_const).sum(-1)
        lat_limit = np.minimum(lim.max_lateral_accel, lim.max_curvature * np.maximum(ref_speed, 0.5) ** 2)
        sa, sj = self._row_scale(2), self._row_scale(4)
        lower = np.concatenate([ref_n - corridor, ref_t - lim.corridor_lon_m, sa * (-lim.max_brake - a_t),
                                sa * (-lat_limit - a_n), sj * (-lim.max_jerk - j_t)])
        upper = np.concatenate([ref_n + corridor, ref_t + lim.corridor_lon_m, sa * (lim.max_accel - a_t),
                                sa * (lat_limit - a_n), sj * (lim.max_jerk - j_t)])
        return QPProblem(self.P, q, A, lower, upper)

    def solve(self, problem: QPProblem) -> SolverResult:
        """OSQP, set up once and then updated and warm-started."""
        started = time.perf_counter()
        try:
            if self._solver is None:
                self._solver = osqp.OSQP()
                self._solver.setup(P=problem.P, q=problem.q, A=problem.A, l=problem.l, u=problem.u, verbose=False,
                                   warm_starting=True, polishing=False, eps_abs=1e-6, eps_rel=1e-6, max_iter=4000)
            else:
                self._solver.update(q=problem.q, l=problem.l, u=problem.u, Ax=problem.A.data)
            res = self._solver.solve(raise_error=False)
        except Exception as exc:  # the adapter's contract: a result, never an exception
            self._solver = None
            return SolverResult("osqp", SolverStatus.FAILED, reason=f"osqp raised {type(exc).__name__}: {exc}",
                                time_s=time.perf_counter() - started)
        status = {1: SolverStatus.SOLVED, 2: SolverStatus.SOLVED_INACCURATE, -2: SolverStatus.MAX_ITERATIONS,
                  -3: SolverStatus.INFEASIBLE, 3: SolverStatus.INFEASIBLE}.get(res.info.status_val, SolverStatus.FAILED)
        solution = {"xy": res.x.reshape(2, self.steps).T.copy()} if status.usable and res.x is not None else {}
        return SolverResult("osqp", status, solution, res.info.status, time.perf_counter() - started, int(res.info.iter))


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
    return SolverResult(solver, SolverStatus.SOLVED, {"xy": np.asarray(x).reshape(2, steps).T.copy()},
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
    x = np.asarray(out["x"]).reshape(-1)
    return SolverResult("casadi_qrqp", SolverStatus.SOLVED, {"xy": x.reshape(2, steps).T.copy()}, time_s=time.perf_counter() - started)
