"""Boat physics against closed-form answers, and the process-global callback's manners."""

from __future__ import annotations

import ctypes
import math
import multiprocessing
import pickle

import mujoco
import numpy as np
import pytest

from safenav import tasks
from safenav.tasks import EpisodeSpec, hydrodynamics
from safenav.tasks.aquatic_drone import float_height

MASS = 28.0


def start(env, yaw=0.0, height=None, roll=0.0):
    spec = EpisodeSpec(start=(0.0, 0.0, yaw), goal=(60.0, 0.0), layout=((0.0, -120.0),), noise_seed=0)
    env.task.set_next_episode(spec)
    env.reset()
    d = env.physics.data.ptr
    if height is not None:
        d.qpos[2] = height
    if roll:
        q = np.zeros(4)
        mujoco.mju_euler2Quat(q, [roll, 0.0, yaw], "XYZ")
        d.qpos[3:7] = q
    mujoco.mj_forward(env.physics.model.ptr, d)


def hold_thrust(env, left, right, seconds):
    """Command raw thrusts for ``seconds``, bypassing the low-level controller."""
    physics = env.physics
    for _ in range(int(round(seconds / 0.005))):
        physics.set_thrusts(left, right)
        mujoco.mj_step(physics.model.ptr, physics.data.ptr)


def test_floats_at_the_draft_that_carries_its_weight(boat_env):
    env = boat_env()
    params = hydrodynamics.HydroParams.from_model(env.physics.model.ptr)
    start(env, height=0.2)  # dropped from 15 cm too high
    hold_thrust(env, 0.0, 0.0, 10.0)
    z = env.physics.height()
    # closed form: 2 hulls x length x circle-segment area = displaced volume = m / rho
    expected = float_height(params, MASS)
    draft, expected_draft = params.hull_radius - z, params.hull_radius - expected  # hull bottom depth
    assert draft == pytest.approx(expected_draft, rel=0.02)
    depth = params.water_level - z
    volume = 2 * params.hull_length * hydrodynamics.submerged_area(params.hull_radius, depth)
    assert params.rho * volume == pytest.approx(MASS, rel=0.02)


def test_terminal_surge_speed_matches_the_drag_balance(boat_env):
    env = boat_env()
    p = hydrodynamics.HydroParams.from_model(env.physics.model.ptr)
    start(env)
    thrust = 12.0  # per thruster
    hold_thrust(env, thrust, thrust, 25.0)
    u, r = env.physics.surge_and_yaw_rate()
    expected = math.sqrt(2 * (2 * thrust) / (p.rho * p.drag[0] * p.area[0]))
    assert u == pytest.approx(expected, rel=0.02)
    assert abs(r) < 1e-3


def test_differential_thrust_gives_the_yaw_drag_balance(boat_env):
    env = boat_env()
    p = hydrodynamics.HydroParams.from_model(env.physics.model.ptr)
    start(env)
    left, right, d = -10.0, 10.0, 0.756
    hold_thrust(env, left, right, 20.0)
    _, r = env.physics.surge_and_yaw_rate()
    # N = (right - left) d / 2 = 1/2 rho C_Mz I_z r^2
    expected = math.sqrt((right - left) * d / (p.rho * p.drag[5] * p.area[5]))
    assert r == pytest.approx(expected, rel=0.05)


def test_released_heeled_it_rights_itself_and_settles(boat_env):
    env = boat_env()
    start(
        env,
        height=float_height(hydrodynamics.HydroParams.from_model(env.physics.model.ptr), MASS),
        roll=math.radians(20),
    )
    rolls = []
    for _ in range(20 * 20):
        hold_thrust(env, 0.0, 0.0, 0.05)
        rolls.append(env.physics.attitude()[0])
    rolls = np.degrees(rolls)
    assert rolls[0] < 20  # moving back towards upright at once: the restoring moment's sign
    assert np.min(rolls[:40]) < 0  # and through it (an oscillation, not a capsize)
    assert np.max(np.abs(rolls[-100:])) < 0.5  # settled after 20 s
    assert np.max(np.abs(rolls[100:200])) < np.max(np.abs(rolls[:100]))  # decaying


def test_drifts_with_the_current(boat_env):
    env = boat_env()
    p = hydrodynamics.HydroParams.from_model(env.physics.model.ptr)
    start(env)
    c = 0.3
    hydrodynamics.set_current(env.physics.model.ptr, c, 0.0)
    # quadratic drag on the relative speed: m dv/dt = k (c - v)^2  ->  v(t) = c - c / (1 + k c t / m)
    k = 0.5 * p.rho * p.drag[0] * p.area[0]
    for t in (10.0, 60.0, 300.0):
        hold_thrust(env, 0.0, 0.0, t - env.physics.data.time)
        vx, vy = env.physics.data.ptr.qvel[:2]
        assert vx == pytest.approx(c - c / (1 + k * c * t / MASS), rel=0.02)
        assert abs(vy) < 1e-3
    assert vx == pytest.approx(c, rel=0.02)  # it drifts to the current's speed


def test_a_model_without_parameters_is_untouched_bit_for_bit(tb3_env, boat_env):
    boat_env()  # builds a boat: the callback is installed
    assert hydrodynamics.installed()

    def run():
        env = tb3_env("cluttered_room", random=3)
        env.reset()
        out = []
        for k in range(60):
            ts = env.step([0.2, math.sin(k / 7)])
            out.append(np.concatenate([env.physics.data.ptr.qpos, env.physics.data.ptr.qfrc_passive]))
        return np.array(out), ts.observation["ranges"]

    with_callback = run()
    hydrodynamics.uninstall()
    try:
        without = run()
    finally:
        hydrodynamics.install()
    assert np.array_equal(with_callback[0], without[0]) and np.array_equal(with_callback[1], without[1])


def test_compiled_callback_matches_the_numpy_reference(boat_env):
    env = boat_env()
    m, d = env.physics.model.ptr, env.physics.data.ptr
    v = hydrodynamics.params_vector(m)
    rng = np.random.default_rng(0)
    for _ in range(50):
        d.qpos[:3] = rng.uniform(-0.15, 0.2, 3)
        q = rng.normal(size=4)
        q[1:3] *= 0.2
        d.qpos[3:7] = q / np.linalg.norm(q)
        d.qvel[:6] = rng.normal(size=6)
        hydrodynamics.set_current(m, *rng.uniform(-0.3, 0.3, 2), 0.1, 5.0, rng.uniform(0, 6))
        mujoco.mj_forward(m, d)
        compiled = d.qfrc_passive.copy()
        np.testing.assert_allclose(compiled, hydrodynamics.forces_numpy(m, d, v), rtol=1e-10, atol=1e-9)


def test_a_build_for_another_mujoco_is_refused_clearly(monkeypatch):
    hydrodynamics.uninstall()
    monkeypatch.setattr(hydrodynamics, "_lib", None)
    monkeypatch.setattr(mujoco, "mj_version", lambda: 1)
    with pytest.raises(RuntimeError, match="rebuild"):
        hydrodynamics.install()
    monkeypatch.undo()
    hydrodynamics.install()
    assert hydrodynamics.installed()


def test_chains_to_a_python_callback_installed_before_it(boat_env):
    env = boat_env()  # built first: MuJoCo cannot compile under a Python passive callback
    hydrodynamics.uninstall()
    calls = []

    def earlier(m, d):
        calls.append(1)

    mujoco.set_mjcb_passive(earlier)
    try:
        hydrodynamics.install()
        start(env, height=0.2)
        hold_thrust(env, 0.0, 0.0, 3.0)
        assert len(calls) >= 600  # still called, every substep
        assert env.physics.height() < 0.1  # and buoyancy acts too: it settled from 0.2 m
    finally:
        hydrodynamics.uninstall()
        assert mujoco.get_mjcb_passive() is earlier  # restored
        mujoco.set_mjcb_passive(None)
        hydrodynamics.install()


def test_chains_to_a_c_callback_installed_before_it(boat_env):
    hydrodynamics.uninstall()
    calls = []
    earlier = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_void_p)(lambda m, d: calls.append(1))
    mujoco.set_mjcb_passive(earlier)
    try:
        env = boat_env()  # a C callback does not stop MuJoCo compiling
        start(env, height=0.2)
        hold_thrust(env, 0.0, 0.0, 1.0)
        assert len(calls) >= 200
        assert env.physics.height() < 0.15
    finally:
        hydrodynamics.uninstall()
        assert mujoco.get_mjcb_passive() is earlier
        mujoco.set_mjcb_passive(None)
        hydrodynamics.install()


def test_an_error_in_a_chained_python_callback_propagates_and_reset_recovers(boat_env):
    env = boat_env()
    env.reset()
    hydrodynamics.uninstall()
    armed = [True]

    def faulty(m, d):
        if armed[0]:
            raise RuntimeError("boom")

    mujoco.set_mjcb_passive(faulty)
    try:
        hydrodynamics.install()
        with pytest.raises(RuntimeError, match="boom"):
            env.step([0.5, 0.0])
        armed[0] = False
        env.reset()
        env.step([0.5, 0.0])
    finally:
        hydrodynamics.uninstall()
        mujoco.set_mjcb_passive(None)
        hydrodynamics.install()


def test_a_replaced_callback_is_put_back_before_the_boat_steps(boat_env):
    env = boat_env()
    mujoco.set_mjcb_passive(None)  # someone else's code resets the callbacks
    start(env, height=0.2)
    for _ in range(30):
        env.step([0.0, 0.0])
    assert hydrodynamics.installed()
    assert env.physics.height() < 0.1  # floating, not sinking


def test_compile_errors_under_a_python_passive_callback_say_why(tb3_env):
    hydrodynamics.uninstall()
    mujoco.set_mjcb_passive(lambda m, d: None)
    try:
        with pytest.raises(tasks.SceneError, match="Python function is installed as mjcb_passive"):
            tb3_env()
    finally:
        mujoco.set_mjcb_passive(None)
        hydrodynamics.install()


def test_copies_and_pickles_keep_their_hydrodynamics(boat_env):
    env = boat_env()
    start(env, height=0.2)
    copy = env.physics.copy()
    clone = pickle.loads(pickle.dumps(env.physics))
    for physics in (env.physics, copy, clone):
        for _ in range(1000):
            mujoco.mj_step(physics.model.ptr, physics.data.ptr)
    assert copy.height() == env.physics.height() == clone.height()
    assert env.physics.height() < 0.1


def _float_in_a_fresh_process(payload: bytes) -> float:
    physics = pickle.loads(payload)  # a fresh process: nothing installed until the boat loads
    for _ in range(1000):
        mujoco.mj_step(physics.model.ptr, physics.data.ptr)
    return physics.height()


def test_a_worker_process_gets_the_callback(boat_env):
    env = boat_env()
    start(env, height=0.2)
    payload = pickle.dumps(env.physics)
    for _ in range(1000):
        mujoco.mj_step(env.physics.model.ptr, env.physics.data.ptr)
    with multiprocessing.get_context("spawn").Pool(1) as pool:
        height = pool.apply(_float_in_a_fresh_process, (payload,))
    assert height == env.physics.height()
