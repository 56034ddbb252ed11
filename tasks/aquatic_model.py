"""The aquatic drone's control model in casadi: the planar part of the paper's dynamics.

A documented reduction of the paper's 12-state model ("Aquatic drone"): the NMPC tracks
``[v1, omega3]`` on the water plane, where heave, roll and pitch are fast, stiff and
self-righting (tests/test_hydrodynamics.py), so the model keeps surge, sway and yaw of the
rigid body with the same drag and thrust terms as the simulator's callback, plus the two
thrusters' first-order lag:

    x = [p_x, p_y, psi, v1, v2, omega3, T_l, T_r],   u = [T_l_cmd, T_r_cmd],   p = [c_x, c_y]

    m  dv1/dt   = T_l + T_r - 1/2 rho C_Fx A_x s(v1r) - D_x v1r + m v2 omega3
    m  dv2/dt   =            - 1/2 rho C_Fy A_y s(v2r) - D_y v2r - m v1 omega3
    Iz domega3/dt = (T_r - T_l) d/2 - 1/2 rho C_Mz I_z s(omega3) - D_n omega3
    tau dT/dt   = T_cmd - T

with ``v1r, v2r`` the body-frame velocity relative to the current ``(c_x, c_y)`` and
``s(x) = x |x|`` (smoothed as ``x sqrt(x^2 + eps)`` so that gradients exist at 0). The
velocities are over ground, so the kinematics add no current term.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from safenav.tasks.hydrodynamics import HydroParams

STATE = ("px", "py", "psi", "v1", "v2", "omega3", "thrust_left", "thrust_right")
INPUT = ("thrust_left_cmd", "thrust_right_cmd")


@dataclass(frozen=True)
class BoatModelParams:
    """Rigid-body and actuator constants the control model needs besides the hydrodynamics."""

    mass: float = 28.0
    inertia_z: float = 6.6
    motor_distance: float = 0.756
    thruster_lag: float = 0.05
    smoothing: float = 1e-4  # eps of the smoothed x|x|


# the planar model's coefficients, in the order of :func:`planar_coefficients`
COEFFICIENTS = ("mass", "inertia_z", "half_motor_distance", "smoothing", "k_x", "k_y", "k_n", "d_x", "d_y", "d_n")


def planar_coefficients(hydro: HydroParams, boat: BoatModelParams = BoatModelParams()) -> np.ndarray:
    """The 10 numbers the planar model depends on (``COEFFICIENTS``): ``k = 1/2 rho C A``, ``d`` linear."""
    k = 0.5 * hydro.rho
    cf, area, lin = hydro.drag, hydro.area, hydro.linear
    return np.array(
        [
            boat.mass,
            boat.inertia_z,
            boat.motor_distance / 2,
            boat.smoothing,
            k * cf[0] * area[0],
            k * cf[1] * area[1],
            k * cf[5] * area[5],
            lin[0],
            lin[1],
            lin[5],
        ],
        dtype=float,
    )


def planar_rhs(x, u, p, theta, thruster_lag: float | None = None):
    """``dx/dt`` of the planar model as a casadi expression; ``theta`` as :func:`planar_coefficients`.

    ``theta`` may be numbers or casadi symbols (the NMPC's generated C takes them as an input,
    so that one compiled model serves every boat). ``thruster_lag=None``: x has 6 states and the
    commands act at once; otherwise 8, the last two the thrusts lagging by that time constant.
    """
    mass, inertia_z, half_d, eps, kx, ky, kn, dx, dy, dn = (theta[i] for i in range(10))
    psi, v1, v2, r = x[2], x[3], x[4], x[5]
    tl, tr = (u[0], u[1]) if thruster_lag is None else (x[6], x[7])
    c, s = ca.cos(psi), ca.sin(psi)
    v1r = v1 - (c * p[0] + s * p[1])
    v2r = v2 - (-s * p[0] + c * p[1])

    def sq(z):
        return z * ca.sqrt(z * z + eps)

    dv1 = (tl + tr - kx * sq(v1r) - dx * v1r) / mass + v2 * r
    dv2 = (-ky * sq(v2r) - dy * v2r) / mass - v1 * r
    dr = ((tr - tl) * half_d - kn * sq(r) - dn * r) / inertia_z
    rows = [c * v1 - s * v2, s * v1 + c * v2, r, dv1, dv2, dr]
    if thruster_lag is not None:
        rows += [(u[0] - tl) / thruster_lag, (u[1] - tr) / thruster_lag]
    return ca.vertcat(*rows)


def rk4(f, x, u, p, h: float, substeps: int = 1):
    """``substeps`` RK4 steps of ``h`` of ``f(x, u, p)``, inputs held constant."""
    xk = x
    for _ in range(substeps):
        k1 = f(xk, u, p)
        k2 = f(xk + h / 2 * k1, u, p)
        k3 = f(xk + h / 2 * k2, u, p)
        k4 = f(xk + h * k3, u, p)
        xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return xk


def continuous_dynamics(
    hydro: HydroParams, boat: BoatModelParams = BoatModelParams(), thruster_lag: bool = True
) -> ca.Function:
    """``f(x, u, p) -> dx/dt`` as a casadi Function (x: 8, u: 2, p: current 2).

    ``thruster_lag=False`` drops the two thrust states (x: 6): the commands act at once, a
    smaller model for controllers whose step is longer than the 50 ms lag.
    """
    x = ca.SX.sym("x", 8 if thruster_lag else 6)
    u = ca.SX.sym("u", 2)
    p = ca.SX.sym("p", 2)
    theta = planar_coefficients(hydro, boat)
    xdot = planar_rhs(x, u, p, theta, boat.thruster_lag if thruster_lag else None)
    return ca.Function("boat_dynamics", [x, u, p], [xdot], ["x", "u", "p"], ["xdot"])


def discrete_dynamics(
    hydro: HydroParams,
    dt: float = 0.1,
    substeps: int = 5,
    boat: BoatModelParams = BoatModelParams(),
    thruster_lag: bool = True,
) -> ca.Function:
    """``F(x, u, p) -> x_next`` over ``dt`` by ``substeps`` RK4 steps, inputs held constant."""
    f = continuous_dynamics(hydro, boat, thruster_lag)
    x = ca.SX.sym("x", 8 if thruster_lag else 6)
    u = ca.SX.sym("u", 2)
    p = ca.SX.sym("p", 2)
    xk = rk4(f, x, u, p, dt / substeps, substeps)
    return ca.Function("boat_step", [x, u, p], [xk], ["x", "u", "p"], ["x_next"])


def simulate(step: ca.Function, x0: np.ndarray, inputs: np.ndarray, current=(0.0, 0.0)) -> np.ndarray:
    """Roll ``step`` out from ``x0`` under ``inputs`` (T, 2); returns states (T+1, 8)."""
    xs = [np.asarray(x0, dtype=float)]
    for u in inputs:
        xs.append(np.asarray(step(xs[-1], u, current)).ravel())
    return np.array(xs)
