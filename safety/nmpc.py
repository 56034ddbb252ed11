"""NMPC low-level controller of the aquatic drone: track ``[v1_ref, omega3_ref]``.

Over ``horizon`` steps of ``dt`` on the control model of tasks/aquatic_model.py (RK4), thrust
bounds as bounds on the commands, warm-started from the previous solution shifted by one step.
The problem is stated once in casadi (multiple shooting), the reference statement; it is solved
by a chain of solvers, each step counted in :class:`NMPCStats`:

1. ``"fast"`` (the default): ``safety/_nmpc.c``, a condensed Gauss-Newton SQP in C on the
   prediction model casadi generated (safety/nmpc_codegen.py): the same optimum, in a fraction
   of the time (docs/performance.md);
2. ``"sqp"``: casadi's ``sqpmethod`` with ``qrqp`` on the casadi statement;
3. ``"ipopt"`` on the same statement;
4. the PI tracker, when every NLP solver failed (``unrecovered``).

``solver="casadi"`` starts the chain at 2 (the controller as it was before the C solver: the
reference the tests compare against). The casadi solvers are built on first use. The warm start
is forgotten on ``reset`` (so an episode replays bit for bit).

The prediction model assumes still water: the water current is not estimated, and re-solving
from the measured state every control step is what corrects for it (docs/design.md).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from numbers import Real

import casadi as ca
import numpy as np

from safenav.safety import _nmpc
from safenav.tasks.aquatic_model import BoatModelParams, discrete_dynamics, planar_coefficients
from safenav.tasks.hydrodynamics import HydroParams
from safenav.tasks.low_level import THRUST_MAX, THRUST_MIN, PIThrustController

SOLVERS = ("fast", "casadi")
HESSIANS = ("exact", "limited-memory")  # IPOPT's hessian_approximation values


@dataclass
class NMPCStats:
    """Per-episode record: solve times (s) and which solver produced each command."""

    solve_times: list[float] = field(default_factory=list)
    fast: int = 0
    sqp: int = 0
    ipopt: int = 0
    pi: int = 0
    fast_failures: int = 0  # solves the C solver gave up on (a casadi solver took over)
    invalid_references: int = 0  # non-finite references, replaced by a stop (0, 0)

    @property
    def unrecovered(self) -> int:
        """Steps on which every NLP solver failed (the PI tracker stepped in)."""
        return self.pi


class _CasadiSolver:
    """``controller._sqp`` / ``._ipopt``: the casadi solver of that name, built on first use
    (assignable, so that tests can put a failing solver there)."""

    def __set_name__(self, owner, name: str) -> None:
        self.key = name.lstrip("_")

    def __get__(self, controller, owner=None):
        if controller is None:
            return self
        if controller._casadi_solvers is None:
            controller._build_casadi()
        return controller._casadi_solvers[self.key]

    def __set__(self, controller, solver) -> None:
        self.__get__(controller)  # build first: the other solver must exist too
        controller._casadi_solvers[self.key] = solver


class NMPCController:
    """Nonlinear MPC on thrusts; implements the task's ThrustController protocol."""

    def __init__(
        self,
        hydro: HydroParams,
        boat: BoatModelParams = BoatModelParams(),
        horizon: int = 20,
        dt: float = 0.1,
        weights: tuple[float, float] = (20.0, 20.0),  # surge speed, yaw rate errors
        thrust_weight: float = 1e-3,  # on (T / T_max)^2
        rate_weight: float = 1e-2,  # on ((T_k - T_{k-1}) / T_max)^2
        max_iter: int = 10,
        hessian: str = "exact",
        substeps: int = 1,
        solver: str = "fast",
        fast_tol: float = 1e-8,  # N: the C solver stops when a step moves no command further
        fast_max_iter: int = 50,
    ):
        if solver not in SOLVERS:
            raise ValueError(f"solver={solver!r}: expected one of {SOLVERS}")
        if hessian not in HESSIANS:
            raise ValueError(f"NMPCController hessian={hessian!r}: expected one of {HESSIANS}")
        for name, value in (("horizon", horizon), ("substeps", substeps), ("max_iter", max_iter)):
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
                raise ValueError(f"NMPCController {name} must be an integer >= 1, got {value!r}")
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"NMPCController dt must be a finite number > 0, got {dt!r}")
        self.horizon, self.dt, self.substeps, self.solver = horizon, dt, substeps, solver
        self._theta = planar_coefficients(hydro, boat)
        self._fast_args = (
            dt,
            substeps,
            float(weights[0]),
            float(weights[1]),
            float(thrust_weight),
            float(rate_weight),
            THRUST_MIN,
            THRUST_MAX,
            float(fast_tol),
            int(fast_max_iter),
        )
        self._statement = dict(
            hydro=hydro,
            boat=boat,
            weights=weights,
            thrust_weight=thrust_weight,
            rate_weight=rate_weight,
            max_iter=max_iter,
            hessian=hessian,
        )
        self._nx = 6
        self._nx_all = self._nx * (horizon + 1)
        self._nw = self._nx_all + 2 * horizon
        self._casadi_solvers = None
        self._pi = PIThrustController(hydro, motor_distance=boat.motor_distance, dt=dt)
        self.reset(None)

    def _build_casadi(self) -> None:
        """State the problem in casadi (multiple shooting) and build sqpmethod and ipopt on it."""
        st, horizon, nx, nu = self._statement, self.horizon, self._nx, 2
        # the 50 ms thruster lag is shorter than a control step: the NMPC's model leaves it out
        step = discrete_dynamics(st["hydro"], dt=self.dt, substeps=self.substeps, boat=st["boat"], thruster_lag=False)
        weights, thrust_weight, rate_weight = st["weights"], st["thrust_weight"], st["rate_weight"]
        X = ca.SX.sym("X", nx, horizon + 1)
        U = ca.SX.sym("U", nu, horizon)
        P = ca.SX.sym("P", nx + 2 + nu)  # x0, v_ref, w_ref, previous command
        x0, vref, wref, uprev = P[:nx], P[nx], P[nx + 1], P[nx + 2 :]
        still_water = ca.DM.zeros(2)  # the current is not estimated: re-solving each step absorbs it
        cost = 0
        g = [X[:, 0] - x0]
        prev = uprev
        for k in range(horizon):
            g.append(X[:, k + 1] - step(X[:, k], U[:, k], still_water))
            cost += weights[0] * (X[3, k + 1] - vref) ** 2 + weights[1] * (X[5, k + 1] - wref) ** 2
            cost += thrust_weight * ca.sumsqr(U[:, k] / THRUST_MAX) + rate_weight * ca.sumsqr(
                (U[:, k] - prev) / THRUST_MAX
            )
            prev = U[:, k]
        w = ca.vertcat(ca.vec(X), ca.vec(U))
        nlp = {"x": w, "f": cost, "g": ca.vertcat(*g), "p": P}
        lbw = np.full(self._nw, -np.inf)
        ubw = np.full(self._nw, np.inf)
        lbw[self._nx_all :] = THRUST_MIN
        ubw[self._nx_all :] = THRUST_MAX
        self._lbw, self._ubw = lbw, ubw
        quiet = {"print_time": False, "error_on_fail": False}
        sqp = ca.nlpsol(
            "nmpc_sqp",
            "sqpmethod",
            nlp,
            {
                **quiet,
                "qpsol": "qrqp",
                "qpsol_options": {"print_iter": False, "print_header": False, "error_on_fail": False},
                "print_header": False,
                "print_iteration": False,
                "print_status": False,
                "max_iter": st["max_iter"],
                "hessian_approximation": st["hessian"],
            },
        )
        ipopt = ca.nlpsol(
            "nmpc_ipopt", "ipopt", nlp, {**quiet, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.max_iter": 100}
        )
        self._casadi_solvers = {"sqp": sqp, "ipopt": ipopt}

    _sqp = _CasadiSolver()
    _ipopt = _CasadiSolver()

    def reset(self, physics) -> None:
        """Forget the warm start and the statistics (start of an episode)."""
        self._w = None  # the casadi statement's last solution (states and commands)
        self._U = None  # the last solution's commands, (horizon, 2)
        self._u_prev = np.zeros(2)
        self._pi.reset(physics)
        self.stats = NMPCStats()

    def _warm_commands(self) -> np.ndarray:
        if self._U is None:
            return np.tile(self._u_prev, (self.horizon, 1))
        return np.vstack([self._U[1:], self._U[-1:]])

    def _warm_start(self, x0: np.ndarray) -> np.ndarray:
        nx, h = self._nx, self.horizon
        if self._w is None:
            return np.concatenate([np.tile(x0, h + 1), self._warm_commands().ravel()])
        xs = self._w[: self._nx_all].reshape(h + 1, nx)
        us = self._w[self._nx_all :].reshape(h, 2)
        xs = np.vstack([x0, xs[2:], xs[-1:]])
        us = np.vstack([us[1:], us[-1:]])
        return np.concatenate([xs.ravel(), us.ravel()])

    def _solve_fast(self, x0: np.ndarray, v_ref: float, omega_ref: float) -> np.ndarray | None:
        U = np.ascontiguousarray(self._warm_commands(), dtype=float).ravel()
        status, _, _ = _nmpc.solve(
            np.ascontiguousarray(x0, dtype=float), self._u_prev, U, self._theta, v_ref, omega_ref, *self._fast_args
        )
        if status != _nmpc.OK or not np.all(np.isfinite(U)):
            self.stats.fast_failures += 1
            return None
        self.stats.fast += 1
        self._w = None
        self._U = U.reshape(self.horizon, 2)
        return U[:2].copy()

    def _solve_casadi(self, x0: np.ndarray, v_ref: float, omega_ref: float) -> np.ndarray | None:
        p = np.concatenate([x0, [v_ref, omega_ref], self._u_prev])
        w0 = self._warm_start(x0)
        for name in ("sqp", "ipopt"):
            solver = getattr(self, "_" + name)
            try:
                sol = solver(x0=w0, p=p, lbx=self._lbw, ubx=self._ubw, lbg=0.0, ubg=0.0)
                ok = bool(solver.stats()["success"])
            except RuntimeError:
                ok = False
            if ok:
                w = np.asarray(sol["x"]).ravel()
                if np.all(np.isfinite(w)):
                    self._w = w
                    self._U = w[self._nx_all :].reshape(self.horizon, 2)
                    setattr(self.stats, name, getattr(self.stats, name) + 1)
                    return w[self._nx_all : self._nx_all + 2]
        return None

    def __call__(self, physics, v_ref: float, omega_ref: float) -> tuple[float, float]:
        """Thrust commands for the reference; never raises on solver failure. A non-finite
        reference is replaced by a stop, ``(0, 0)``, and counted (``stats.invalid_references``)."""
        for name, value in (("v_ref", v_ref), ("omega_ref", omega_ref)):
            if not isinstance(value, (Real, np.floating, np.integer)) or isinstance(value, bool):
                raise ValueError(f"NMPC reference {name} must be a number, got {value!r}")
        if not (math.isfinite(v_ref) and math.isfinite(omega_ref)):
            self.stats.invalid_references += 1
            v_ref, omega_ref = 0.0, 0.0
        x0 = physics.model_state()[: self._nx]
        t0 = time.perf_counter()
        command = self._solve_fast(x0, v_ref, omega_ref) if self.solver == "fast" else None
        if command is None:
            command = self._solve_casadi(x0, v_ref, omega_ref)
        if command is None:
            self._w = self._U = None
            self.stats.pi += 1
            command = np.array(self._pi(physics, v_ref, omega_ref))
        self.stats.solve_times.append(time.perf_counter() - t0)
        command = np.clip(command, THRUST_MIN, THRUST_MAX)
        self._u_prev = command
        return float(command[0]), float(command[1])
