"""The CBF-QP of the paper, stated once in cvxpy and solved by Clarabel.

    minimise    w_v dv^2 + w_w dw^2 + rho s
    subject to  A_j (a_dnn + [dv, dw]) + alpha h_j + dh_j ... written as  a_j . [dv, dw] + s >= b_j
                low <= a_dnn + [dv, dw] <= high,   s >= 0

Each row ``j`` is one barrier (built in safety/barriers.py); unused rows are padded with
``a_j = 0, b_j = -1`` so the problem keeps one shape and is canonicalised once. ``s`` is a
single slack with a large linear (exact-penalty) weight, so that an infeasible set of barriers
still gives the least-violating action, reported as ``slack > 0``.

Two routes to the same answer:

* :meth:`CBFQP.solve_cvxpy` — ``problem.solve`` on the Parameters (DPP), about a millisecond;
* :meth:`CBFQP.solve` — the hot path. cvxpy's canonicalised data (``P, q, A, b`` of Clarabel's
  conic form) are affine in the Parameters; the map is read off cvxpy once, by applying unit
  parameter vectors at build time, and at run time the data are one small matrix-vector
  product fed to a persistent Clarabel solver through ``update()``. Clarabel is an interior
  point method: nothing of one solve is carried into the next (no warm start).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import clarabel
import cvxpy as cp
import numpy as np
from scipy import sparse

# tolerances tight enough that both routes agree to ~1e-8 (Clarabel's defaults are ~1e-5 off);
# iterative refinement off: on 2 variables it costs ~20 % of the solve and changed no answer
# beyond 1e-8 in the benchmark's problems
TOLERANCES = dict(
    tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10, tol_ktratio=1e-8, iterative_refinement_enable=False
)
_SOLVED = ("Solved", "AlmostSolved")
SOLVED = _SOLVED + ("NominalFeasible",)


@dataclass
class QPSolution:
    """One solve: the correction, the slack, which rows are active, status and time."""

    correction: np.ndarray  # [dv, dw]
    slack: float
    active: np.ndarray  # indices of rows that hold with equality
    status: str
    solve_time: float  # seconds
    ok: bool


class CBFQP:
    """A fixed-size CBF-QP with ``rows`` barrier rows and box bounds on the corrected action."""

    def __init__(self, rows: int, weights=(1.0, 1.0), slack_weight: float = 1e4):
        self.rows = rows
        self.weights = np.asarray(weights, dtype=float)
        self.slack_weight = float(slack_weight)
        self._x = cp.Variable(2, name="correction")
        self._s = cp.Variable(name="slack")  # s >= 0 as a constraint: keeps its id through canonicalisation
        self.a = cp.Parameter((rows, 2), name="a")
        self.b = cp.Parameter(rows, name="b")
        self.low = cp.Parameter(2, name="low")
        self.high = cp.Parameter(2, name="high")
        objective = cp.sum_squares(cp.multiply(np.sqrt(self.weights), self._x)) + self.slack_weight * self._s
        constraints = [self.a @ self._x + self._s >= self.b, self._x >= self.low, self._x <= self.high, self._s >= 0]
        self.problem = cp.Problem(cp.Minimize(objective), constraints)
        assert self.problem.is_dpp()
        self._build_fast_path()

    # --- the cvxpy route --------------------------------------------------------------------
    def _set(self, a: np.ndarray, b: np.ndarray, low: np.ndarray, high: np.ndarray) -> None:
        self.a.value, self.b.value, self.low.value, self.high.value = a, b, low, high

    def solve_cvxpy(self, a: np.ndarray, b: np.ndarray, low: np.ndarray, high: np.ndarray) -> QPSolution:
        """Solve through ``cvxpy.Problem.solve`` (the reference route)."""
        self._set(a, b, low, high)
        t0 = time.perf_counter()
        try:
            self.problem.solve(solver=cp.CLARABEL, **TOLERANCES)
            status = self.problem.status
        except cp.error.SolverError as err:
            status = f"solver_error: {err}"
        elapsed = time.perf_counter() - t0
        ok = status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE)
        x = np.asarray(self._x.value, dtype=float) if ok else np.full(2, np.nan)
        s = float(self._s.value) if ok else np.nan
        return QPSolution(x, s, self._active(a, b, x, s), str(status), elapsed, ok)

    # --- the fast route -----------------------------------------------------------------------
    def _params(self) -> list[cp.Parameter]:
        return [self.a, self.b, self.low, self.high]

    def _build_fast_path(self) -> None:
        for p in self._params():
            p.value = np.zeros(p.shape)
        data, _, _ = self.problem.get_problem_data(cp.CLARABEL)
        prog = data["param_prob"]
        sizes = [p.size for p in self._params()]
        n = sum(sizes)

        def canon(theta: np.ndarray):
            values, k = {}, 0
            for p, size in zip(self._params(), sizes, strict=True):
                values[p.id] = theta[k : k + size].reshape(p.shape, order="F")
                k += size
            P, q, _, A, b = prog.apply_parameters(values, keep_zeros=True, quad_obj=True)
            # cvxpy stuffs constraints as A x + b in K; Clarabel wants A' x + s = b, s in K
            A = sparse.csc_array(A)
            A.data = -A.data
            return sparse.csc_array(P), q, A, b

        P0, q0, A0, b0 = canon(np.zeros(n))
        self._P, self._q = sparse.triu(P0, format="csc"), np.asarray(q0, dtype=float)
        self._A_pattern = (A0.indptr.copy(), A0.indices.copy(), A0.shape)
        self._A0, self._b0 = A0.data.copy(), np.asarray(b0, dtype=float)
        map_a = np.empty((len(self._A0), n))
        map_b = np.empty((len(self._b0), n))
        for i in range(n):
            unit = np.zeros(n)
            unit[i] = 1.0
            P, q, A, b = canon(unit)
            if not (np.array_equal(A.indptr, A0.indptr) and np.array_equal(A.indices, A0.indices)):
                raise RuntimeError("cvxpy changed the constraint sparsity between parameter values")
            if not (np.allclose(P.toarray(), P0.toarray()) and np.allclose(q, q0)):
                raise RuntimeError("the objective must not depend on the parameters")
            map_a[:, i] = A.data - self._A0
            map_b[:, i] = b - self._b0
        self._map_a, self._map_b = map_a, map_b
        dims = data["dims"]
        self._cones = []
        if dims.zero:
            self._cones.append(clarabel.ZeroConeT(dims.zero))
        if dims.nonneg:
            self._cones.append(clarabel.NonnegativeConeT(dims.nonneg))
        if dims.soc or dims.exp or dims.psd or dims.p3d:
            raise RuntimeError(f"unexpected cones in the CBF-QP: {dims}")
        self._x_cols = slice(prog.var_id_to_col[self._x.id], prog.var_id_to_col[self._x.id] + 2)
        self._s_col = prog.var_id_to_col[self._s.id]
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False
        settings.input_sparse_dropzeros = False
        settings.max_threads = 1
        for key, value in TOLERANCES.items():
            setattr(settings, key, value)
        A = sparse.csc_array((self._A0, self._A_pattern[1], self._A_pattern[0]), shape=self._A_pattern[2])
        self._solver = clarabel.DefaultSolver(self._P, self._q, A, self._b0, self._cones, settings)
        if not self._solver.is_data_update_allowed():
            raise RuntimeError("Clarabel refuses data updates with these settings")
        self._theta = np.empty(n)

    def solve(self, a: np.ndarray, b: np.ndarray, low: np.ndarray, high: np.ndarray) -> QPSolution:
        """Solve through the persistent Clarabel solver (the hot path); never raises on failure.

        When the nominal action already satisfies every row and bound, ``x = 0, s = 0`` is
        feasible and the objective is zero only there: that is the exact optimum, returned
        without calling the solver (status ``"NominalFeasible"``).
        """
        t0 = time.perf_counter()
        if b.max(initial=-1.0) <= 0.0 and low.max() <= 0.0 and high.min() >= 0.0:
            x = np.zeros(2)
            return QPSolution(x, 0.0, self._active(a, b, x, 0.0), "NominalFeasible", time.perf_counter() - t0, True)
        theta = self._theta
        k = 2 * self.rows
        theta[:k] = a.ravel(order="F")
        theta[k : k + self.rows] = b
        theta[k + self.rows : k + self.rows + 2] = low
        theta[k + self.rows + 2 :] = high
        try:
            self._solver.update(A=self._A0 + self._map_a @ theta, b=self._b0 + self._map_b @ theta)
            result = self._solver.solve()
            status = str(result.status)
        except Exception as err:  # a solver failure must never escape into the control loop
            elapsed = time.perf_counter() - t0
            return QPSolution(np.full(2, np.nan), np.nan, np.zeros(0, int), f"solver_error: {err}", elapsed, False)
        elapsed = time.perf_counter() - t0
        ok = status in _SOLVED
        if not ok:
            return QPSolution(np.full(2, np.nan), np.nan, np.zeros(0, int), status, elapsed, False)
        sol = np.asarray(result.x)
        x = sol[self._x_cols].copy()
        s = max(float(sol[self._s_col]), 0.0)
        return QPSolution(x, s, self._active(a, b, x, s), status, elapsed, True)

    @staticmethod
    def _active(a: np.ndarray, b: np.ndarray, x: np.ndarray, s: float, tol: float = 1e-6) -> np.ndarray:
        # padded rows (a = 0, b = -1) have a x + s - b >= 1: they are never active
        if not np.all(np.isfinite(x)):
            return np.zeros(0, int)
        return np.flatnonzero(a @ x + s - b <= tol)
