"""The CBF-QP of the paper: stated once in cvxpy, solved exactly in C, Clarabel as the fallback.

    minimise    w_v dv^2 + w_w dw^2 + rho s
    subject to  A_j (a_dnn + [dv, dw]) + alpha h_j + dh_j ... written as  a_j . [dv, dw] + s >= b_j
                low <= a_dnn + [dv, dw] <= high,   s >= 0

Each row ``j`` is one barrier (built in safety/barriers.py); unused rows are padded with
``a_j = 0, b_j = -1`` so the problem keeps one shape. ``s`` is a single slack with a large
linear (exact-penalty) weight, so that an infeasible set of barriers still gives the
least-violating action, reported as ``slack > 0``.

Three routes to the same answer:

* :meth:`CBFQP.solve` — the hot path: the exact solution by ``safenav.safety._cbfqp`` (C; two
  variables and a slack: the nearest point of a polygon by candidate enumeration, and for the
  slack the root of a monotone piecewise-affine function, solved exactly from its KKT system;
  safety/_cbfqp.c says how). A few microseconds, no iterations to converge, no tolerances but
  rounding. Where it cannot answer (bounds with low > high) it hands over to Clarabel, counted in
  ``fallbacks``;
* :meth:`CBFQP.solve_clarabel` — the same problem written directly in Clarabel's conic form
  (``P, q, A, b``, built here, not read from cvxpy) on a persistent solver updated in place;
* :meth:`CBFQP.solve_cvxpy` — ``problem.solve`` of the cvxpy statement, about a millisecond: the
  reference the tests hold the other two to.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import clarabel
import cvxpy as cp
import numpy as np
from scipy import sparse

from safenav.safety import _cbfqp

# tolerances tight enough that both routes agree to ~1e-8 (Clarabel's defaults are ~1e-5 off);
# iterative refinement off: on 2 variables it costs ~20 % of the solve and changed no answer
# beyond 1e-8 in the benchmark's problems
TOLERANCES = dict(
    tol_gap_abs=1e-10, tol_gap_rel=1e-10, tol_feas=1e-10, tol_ktratio=1e-8, iterative_refinement_enable=False
)
_SOLVED = ("Solved", "AlmostSolved")
# the C solver's outcomes (safety/_cbfqp.c); 3 (bounds with low > high) goes to Clarabel
EXACT_STATUS = {0: "Exact", 1: "ExactWithSlack", 2: "ExactWithSlackBisection"}
SOLVED = _SOLVED + ("NominalFeasible", *EXACT_STATUS.values())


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
        self.fallbacks = 0  # exact solves handed to Clarabel
        self._build_clarabel()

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

    # --- Clarabel, written directly -------------------------------------------------------
    def _build_clarabel(self) -> None:
        # z = (dv, dw, s); 1/2 z' P z + q' z; constraints A z + slack = b, slack >= 0, rows first:
        # -(a_j . x) - s <= -b_j, then x <= high, -x <= -low, -s <= 0
        m = self.rows
        self._P = sparse.csc_array(np.diag([2.0 * self.weights[0], 2.0 * self.weights[1], 0.0]))
        self._q = np.array([0.0, 0.0, self.slack_weight])
        dense = np.zeros((m + 5, 3))
        dense[:m, 2] = -1.0
        dense[m : m + 2, :2] = np.eye(2)
        dense[m + 2 : m + 4, :2] = -np.eye(2)
        dense[m + 4, 2] = -1.0
        dense[:m, :2] = 1.0  # placeholders: the pattern must hold every entry a row may use
        A = sparse.csc_array(dense)
        self._A_data = A.data.copy()
        # where each a_jk sits in A.data: column k's entries of rows 0..m-1, in row order
        self._a_slots = [A.indptr[k] + np.flatnonzero(A.indices[A.indptr[k] : A.indptr[k + 1]] < m) for k in (0, 1)]
        self._b = np.zeros(m + 5)
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False
        settings.input_sparse_dropzeros = False
        settings.max_threads = 1
        for key, value in TOLERANCES.items():
            setattr(settings, key, value)
        self._solver = clarabel.DefaultSolver(
            self._P, self._q, A, self._b, [clarabel.NonnegativeConeT(m + 5)], settings
        )
        if not self._solver.is_data_update_allowed():
            raise RuntimeError("Clarabel refuses data updates with these settings")

    def solve_clarabel(self, a: np.ndarray, b: np.ndarray, low: np.ndarray, high: np.ndarray) -> QPSolution:
        """Solve with the persistent Clarabel solver (the fallback); never raises on failure."""
        t0 = time.perf_counter()
        m = self.rows
        data = self._A_data
        data[self._a_slots[0]] = -a[:, 0]
        data[self._a_slots[1]] = -a[:, 1]
        self._b[:m] = -b
        self._b[m : m + 2] = high
        self._b[m + 2 : m + 4] = -low
        try:
            self._solver.update(A=data, b=self._b)
            result = self._solver.solve()
            status = str(result.status)
        except Exception as err:  # a solver failure must never escape into the control loop
            elapsed = time.perf_counter() - t0
            return QPSolution(np.full(2, np.nan), np.nan, np.zeros(0, int), f"solver_error: {err}", elapsed, False)
        elapsed = time.perf_counter() - t0
        if status not in _SOLVED:
            return QPSolution(np.full(2, np.nan), np.nan, np.zeros(0, int), status, elapsed, False)
        sol = np.asarray(result.x)
        x, s = sol[:2].copy(), max(float(sol[2]), 0.0)
        return QPSolution(x, s, self._active(a, b, x, s), status, elapsed, True)

    # --- the exact route ----------------------------------------------------------------------
    def solve(self, a: np.ndarray, b: np.ndarray, low: np.ndarray, high: np.ndarray) -> QPSolution:
        """Solve exactly in C (the hot path); Clarabel where C cannot answer; never raises on failure.

        When the nominal action already satisfies every row and bound, ``x = 0, s = 0`` is
        feasible and the objective is zero only there: that is the exact optimum, returned
        without calling a solver (status ``"NominalFeasible"``).
        """
        t0 = time.perf_counter()
        if b.max(initial=-1.0) <= 0.0 and low.max() <= 0.0 and high.min() >= 0.0:
            x = np.zeros(2)
            return QPSolution(x, 0.0, self._active(a, b, x, 0.0), "NominalFeasible", time.perf_counter() - t0, True)
        try:
            code, dv, dw, s = _cbfqp.solve(
                np.ascontiguousarray(a, dtype=np.float64),
                np.ascontiguousarray(b, dtype=np.float64),
                np.ascontiguousarray(low, dtype=np.float64),
                np.ascontiguousarray(high, dtype=np.float64),
                self.weights,
                self.slack_weight,
            )
        except (ValueError, TypeError):  # more rows than the C solver holds, or not numbers
            code, dv, dw, s = -1, np.nan, np.nan, np.nan
        elapsed = time.perf_counter() - t0
        if code in EXACT_STATUS and np.isfinite(dv) and np.isfinite(dw) and np.isfinite(s):
            x = np.array([dv, dw])
            return QPSolution(x, s, self._active(a, b, x, s), EXACT_STATUS[code], elapsed, True)
        self.fallbacks += 1
        return self.solve_clarabel(a, b, low, high)

    @staticmethod
    def _active(a: np.ndarray, b: np.ndarray, x: np.ndarray, s: float, tol: float = 1e-6) -> np.ndarray:
        # padded rows (a = 0, b = -1) have a x + s - b >= 1: they are never active
        if not np.all(np.isfinite(x)):
            return np.zeros(0, int)
        return np.flatnonzero(a @ x + s - b <= tol)
