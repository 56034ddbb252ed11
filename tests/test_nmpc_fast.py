"""The NMPC's C solver (safety/_nmpc.c) against the casadi statement of the same problem."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest

from safenav import tasks
from safenav.agents.scripted import GoalSeeker
from safenav.safety import _nmpc
from safenav.safety.nmpc import NMPCController
from safenav.safety.nmpc_codegen import step_functions
from safenav.safety.presets import make_safe_env, nmpc_for
from safenav.tasks import hydrodynamics
from safenav.tasks.aquatic_model import BoatModelParams, discrete_dynamics, planar_coefficients
from safenav.tasks.low_level import THRUST_MAX, THRUST_MIN

HYDRO = hydrodynamics.HydroParams()
BOAT = BoatModelParams(mass=31.0, inertia_z=7.1, motor_distance=0.7)  # not the defaults: theta is an input
THETA = planar_coefficients(HYDRO, BOAT)


def compiled_step(x, u, dt, substeps):
    xn, A, B = np.zeros(6), np.zeros(36), np.zeros(12)
    _nmpc.step(np.asarray(x, float), np.asarray(u, float), THETA, dt, substeps, xn, A, B)
    return xn, A.reshape(6, 6, order="F"), B.reshape(2, 6).T


@pytest.mark.parametrize("substeps", [1, 3])
def test_the_compiled_model_is_the_simulators_control_model(substeps):
    """Generated C (with theta as an input) = tasks/aquatic_model.py's step, values and Jacobians."""
    step = discrete_dynamics(HYDRO, dt=0.1, substeps=substeps, boat=BOAT, thruster_lag=False)
    x, u = ca.SX.sym("x", 6), ca.SX.sym("u", 2)
    xn = step(x, u, ca.DM.zeros(2))
    ref = ca.Function("ref", [x, u], [xn, ca.jacobian(xn, x), ca.jacobian(xn, u)])
    rng = np.random.default_rng(0)
    for _ in range(20):
        xv = rng.normal(size=6) * [3, 3, 2, 1, 0.3, 0.6]
        uv = rng.uniform(THRUST_MIN, THRUST_MAX, 2)
        got = compiled_step(xv, uv, 0.1, substeps)
        for a, b in zip(got, ref(xv, uv), strict=True):
            np.testing.assert_allclose(a, np.asarray(b).reshape(a.shape), rtol=1e-11, atol=1e-12)


def test_the_generated_file_matches_the_generator():
    """A stale safety/_nmpc_model.c (model changed, not regenerated) fails here."""
    _, jac = step_functions()
    rng = np.random.default_rng(1)
    x, u = rng.normal(size=6), rng.uniform(THRUST_MIN, THRUST_MAX, 2)
    got = compiled_step(x, u, 0.05, 1)
    for a, b in zip(got, jac(x, u, THETA, 0.05), strict=True):
        np.testing.assert_allclose(a, np.asarray(b).reshape(a.shape), rtol=1e-12, atol=1e-14)


def random_problem(rng):
    x0 = np.array([0, 0, rng.uniform(-3, 3), rng.uniform(-0.2, 1.6), rng.uniform(-0.3, 0.3), rng.uniform(-0.8, 0.8)])
    return x0, rng.uniform(-0.3, 1.8), rng.uniform(-1.2, 1.2), rng.uniform(THRUST_MIN, THRUST_MAX, 2)


def kkt_residual(controller, x0, v_ref, w_ref, u_prev, U):
    """Projected gradient of the casadi statement's cost (states eliminated) at commands U."""
    step = discrete_dynamics(HYDRO, dt=0.1, substeps=1, boat=BOAT, thruster_lag=False)
    Us = ca.SX.sym("U", 2, controller.horizon)
    x, prev, cost = ca.DM(x0), ca.DM(u_prev), 0
    for k in range(controller.horizon):
        x = step(x, Us[:, k], ca.DM.zeros(2))
        cost += 20 * (x[3] - v_ref) ** 2 + 20 * (x[5] - w_ref) ** 2
        cost += 1e-3 * ca.sumsqr(Us[:, k] / THRUST_MAX) + 1e-2 * ca.sumsqr((Us[:, k] - prev) / THRUST_MAX)
        prev = Us[:, k]
    grad = np.asarray(ca.Function("g", [Us], [ca.gradient(cost, Us)])(U.reshape(-1, 2).T)).T.ravel()
    U = U.ravel()
    grad[(U <= THRUST_MIN + 1e-9) & (grad > 0)] = 0  # at a bound, pushing outward is optimal
    grad[(U >= THRUST_MAX - 1e-9) & (grad < 0)] = 0
    return np.abs(grad).max()


def test_the_c_solver_reaches_the_casadi_statements_optimum():
    """On random problems: same commands as casadi's sqpmethod, and a KKT point of the stated cost."""
    controller = NMPCController(HYDRO, BOAT, solver="casadi")
    rng = np.random.default_rng(2)
    active = 0
    for _ in range(40):
        x0, v_ref, w_ref, u_prev = random_problem(rng)
        U = np.tile(u_prev, controller.horizon)
        status, iterations, _ = _nmpc.solve(x0, u_prev, U, THETA, v_ref, w_ref, *controller._fast_args)
        assert status == _nmpc.OK and iterations <= controller._fast_args[-1]
        w0 = np.concatenate([np.tile(x0, controller.horizon + 1), np.tile(u_prev, controller.horizon)])
        sol = controller._sqp(
            x0=w0, p=np.r_[x0, v_ref, w_ref, u_prev], lbx=controller._lbw, ubx=controller._ubw, lbg=0, ubg=0
        )
        assert controller._sqp.stats()["success"]
        reference = np.asarray(sol["x"]).ravel()[controller._nx_all :]
        np.testing.assert_allclose(U, reference, atol=1e-4)  # N; casadi stops at its own 1e-6 KKT tolerance
        assert kkt_residual(controller, x0, v_ref, w_ref, u_prev, U) < 1e-9
        active += np.any((U <= THRUST_MIN + 1e-9) | (U >= THRUST_MAX - 1e-9))
    assert active >= 5  # the thrust bounds were reached, not only interior optima


def test_closed_loop_trajectories_match_the_casadi_nmpc():
    """A few filtered lake_buoys episodes: the C solver's boat follows the casadi solver's path."""
    paths = {}
    for solver in ("fast", "casadi"):
        env = make_safe_env("aquatic_drone", "monitoring", {"scene": "lake_buoys", "random": 0, "time_limit": 20.0})
        env.task.controller = nmpc_for(env, solver=solver)
        seeker, runs = GoalSeeker(1.5, 1.0), []
        for index in range(2):
            env.task.set_next_episode(env.task.episode_spec(0, index))
            ts, path = env.reset(), []
            while not ts.last():
                ts = env.step(seeker(ts.observation))
                path.append(env.physics.position()[:2].copy())
            runs.append(np.array(path))
            stats = env.task.controller.stats
            assert stats.pi == 0 and stats.fast_failures == 0
            assert (stats.fast > 0) == (solver == "fast") and (stats.sqp > 0) == (solver == "casadi")
        paths[solver] = runs
    for fast, ref in zip(paths["fast"], paths["casadi"], strict=True):
        assert len(fast) == len(ref) > 100
        assert np.abs(fast - ref).max() < 1e-5  # m


def test_a_failing_c_solve_hands_over_to_casadi_and_is_counted(monkeypatch):
    env = tasks.load("aquatic_drone", "monitoring", task_kwargs={"disturbances": "calm"})
    controller = nmpc_for(env)
    env.task.controller = controller
    env.reset()
    env.step([0.8, 0.0])
    assert controller.stats.fast == 1 and controller.stats.sqp == 0
    monkeypatch.setattr(controller, "_fast_args", controller._fast_args[:-1] + (1,))  # one iteration: not converged
    env.step([0.8, 0.6])
    assert controller.stats.fast_failures == 1 and controller.stats.sqp == 1 and controller.stats.pi == 0


def test_the_c_solver_refuses_non_finite_and_malformed_input():
    U = np.zeros(40)
    args = NMPCController(HYDRO, BOAT)._fast_args
    status, _, _ = _nmpc.solve(np.zeros(6), np.zeros(2), U, THETA, float("nan"), 0.0, *args)
    assert status == _nmpc.NOT_FINITE
    with pytest.raises(ValueError, match="x0"):
        _nmpc.solve(np.zeros(5), np.zeros(2), U, THETA, 0.5, 0.0, *args)
    with pytest.raises(ValueError, match="horizon"):
        _nmpc.solve(np.zeros(6), np.zeros(2), np.zeros(3), THETA, 0.5, 0.0, *args)
    with pytest.raises(ValueError, match="solver="):
        NMPCController(HYDRO, BOAT, solver="acados")
