"""NMPC low-level controller of the aquatic drone (casadi): track ``[v1_ref, omega3_ref]``.

Multiple shooting over ``horizon`` steps of ``dt`` on the control model of
tasks/aquatic_model.py (RK4), thrust bounds as variable bounds, warm-started from the previous
solution shifted by one step. ``sqpmethod`` with the ``qrqp`` QP solver by default; if it
fails, ``ipopt`` on the same problem; if that fails too, the PI tracker — each counted. The
warm start is forgotten on ``reset`` (so an episode replays bit for bit).

The prediction model assumes still water: the water current is not estimated, and re-solving
from the measured state every control step is what corrects for it (docs/design.md).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from safenav.tasks.aquatic_model import BoatModelParams, discrete_dynamics
from safenav.tasks.hydrodynamics import HydroParams
from safenav.tasks.low_level import THRUST_MAX, THRUST_MIN, PIThrustController


@dataclass
class NMPCStats:
    """Per-episode record: solve times (s) and which solver produced each command."""

    solve_times: list[float] = field(default_factory=list)
    sqp: int = 0
    ipopt: int = 0
    pi: int = 0

    @property
    def unrecovered(self) -> int:
        """Steps on which both NLP solvers failed (the PI tracker stepped in)."""
        return self.pi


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
    ):
        self.horizon, self.dt = horizon, dt
        # the 50 ms thruster lag is shorter than a control step: the NMPC's model leaves it out
        step = discrete_dynamics(hydro, dt=dt, substeps=substeps, boat=boat, thruster_lag=False)
        nx, nu = 6, 2
        self._nx = nx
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
        self._nw = w.shape[0]
        self._nx_all = nx * (horizon + 1)
        lbw = np.full(self._nw, -np.inf)
        ubw = np.full(self._nw, np.inf)
        lbw[self._nx_all :] = THRUST_MIN
        ubw[self._nx_all :] = THRUST_MAX
        self._lbw, self._ubw = lbw, ubw
        quiet = {"print_time": False, "error_on_fail": False}
        self._sqp = ca.nlpsol(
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
                "max_iter": max_iter,
                "hessian_approximation": hessian,
            },
        )
        self._ipopt = ca.nlpsol(
            "nmpc_ipopt", "ipopt", nlp, {**quiet, "ipopt.print_level": 0, "ipopt.sb": "yes", "ipopt.max_iter": 100}
        )
        self._pi = PIThrustController(hydro, motor_distance=boat.motor_distance, dt=dt)
        self.reset(None)

    def reset(self, physics) -> None:
        """Forget the warm start and the statistics (start of an episode)."""
        self._w = None
        self._u_prev = np.zeros(2)
        self._pi.reset(physics)
        self.stats = NMPCStats()

    def _warm_start(self, x0: np.ndarray) -> np.ndarray:
        nx, h = self._nx, self.horizon
        if self._w is None:
            xs = np.tile(x0, h + 1)
            us = np.tile(self._u_prev, h)
            return np.concatenate([xs, us])
        xs = self._w[: self._nx_all].reshape(h + 1, nx)
        us = self._w[self._nx_all :].reshape(h, 2)
        xs = np.vstack([x0, xs[2:], xs[-1:]])
        us = np.vstack([us[1:], us[-1:]])
        return np.concatenate([xs.ravel(), us.ravel()])

    def __call__(self, physics, v_ref: float, omega_ref: float) -> tuple[float, float]:
        """Thrust commands for the reference; never raises on solver failure."""
        x0 = physics.model_state()[: self._nx]
        p = np.concatenate([x0, [v_ref, omega_ref], self._u_prev])
        w0 = self._warm_start(x0)
        t0 = time.perf_counter()
        command = None
        for solver, name in ((self._sqp, "sqp"), (self._ipopt, "ipopt")):
            try:
                sol = solver(x0=w0, p=p, lbx=self._lbw, ubx=self._ubw, lbg=0.0, ubg=0.0)
                ok = bool(solver.stats()["success"])
            except RuntimeError:
                ok = False
            if ok:
                w = np.asarray(sol["x"]).ravel()
                if np.all(np.isfinite(w)):
                    self._w = w
                    command = w[self._nx_all : self._nx_all + 2]
                    setattr(self.stats, name, getattr(self.stats, name) + 1)
                    break
        if command is None:
            self._w = None
            self.stats.pi += 1
            command = np.array(self._pi(physics, v_ref, omega_ref))
        self.stats.solve_times.append(time.perf_counter() - t0)
        command = np.clip(command, THRUST_MIN, THRUST_MAX)
        self._u_prev = command
        return float(command[0]), float(command[1])
