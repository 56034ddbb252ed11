"""The aquatic monitoring task: control model, low-level tracking, episodes, disturbances, adapter."""

from __future__ import annotations

import math

import gymnasium
import mujoco
import numpy as np
import pytest
from conftest import run_env_checkers

from safenav import tasks
from safenav.agents import GoalSeeker
from safenav.tasks import EpisodeSpec, hydrodynamics
from safenav.tasks.aquatic_model import STATE, continuous_dynamics, discrete_dynamics, simulate

OPEN = EpisodeSpec(start=(0.0, 0.0, 0.3), goal=(60.0, 0.0), layout=((0.0, -120.0),), noise_seed=0)


def test_control_model_predicts_two_seconds_of_mujoco(boat_env):
    """Open loop, same thrust sequence: casadi model vs the MuJoCo simulation with its callback."""
    env = boat_env()
    env.task.set_next_episode(OPEN)
    env.reset()
    physics = env.physics
    m, d = physics.model.ptr, physics.data.ptr
    step = discrete_dynamics(hydrodynamics.HydroParams.from_model(m), dt=0.1)
    for _ in range(200):  # get moving first
        physics.set_thrusts(20.0, 15.0)
        mujoco.mj_step(m, d)
    rng = np.random.default_rng(1)
    inputs = np.c_[rng.uniform(-15, 33, 20), rng.uniform(-15, 33, 20)]
    x0 = physics.model_state()
    measured = [x0]
    for u in inputs:
        physics.set_thrusts(*u)
        mujoco.mj_step(m, d, 20)
        measured.append(physics.model_state())
    error = np.abs(np.array(measured) - simulate(step, x0, inputs)).max(axis=0)
    tolerance = dict(px=0.02, py=0.02, psi=0.01, v1=0.02, v2=0.02, omega3=0.02)
    for name, tol in tolerance.items():
        assert error[STATE.index(name)] < tol, f"{name}: {error[STATE.index(name)]:.4f} >= {tol}"


def test_control_model_has_the_closed_form_steady_states():
    hydro = hydrodynamics.HydroParams()
    f = continuous_dynamics(hydro)
    thrust = 12.0
    u_ss = math.sqrt(2 * 2 * thrust / (hydro.rho * hydro.drag[0] * hydro.area[0]))
    xdot = np.asarray(f([0, 0, 0, u_ss, 0, 0, thrust, thrust], [thrust, thrust], [0, 0])).ravel()
    assert abs(xdot[3]) < 1e-3 and xdot[0] == pytest.approx(u_ss)


def test_pi_tracker_follows_the_reference(boat_env):
    env = boat_env()
    env.task.set_next_episode(OPEN)
    env.reset()
    for _ in range(100):
        env.step([1.0, 0.0])
    u, r = env.physics.surge_and_yaw_rate()
    assert u == pytest.approx(1.0, abs=0.03) and abs(r) < 0.02
    for _ in range(60):
        env.step([0.6, 0.4])
    u, r = env.physics.surge_and_yaw_rate()
    assert u == pytest.approx(0.6, abs=0.05) and r == pytest.approx(0.4, abs=0.03)


def test_a_custom_low_level_controller_plugs_in(open_water):
    class Fixed:
        def reset(self, physics):
            self.resets = getattr(self, "resets", 0) + 1

        def __call__(self, physics, v, omega):
            return 5.0, -5.0

    ctrl = Fixed()
    env = tasks.load(
        "aquatic_drone", "monitoring", task_kwargs={"scene": open_water, "controller": ctrl, "disturbances": "calm"}
    )
    env.reset()
    for _ in range(30):
        env.step([1.0, 0.0])
    assert ctrl.resets == 1
    assert env.task.info["thrust_command"] == (5.0, -5.0)
    assert env.physics.surge_and_yaw_rate()[1] < -0.1  # turning right, whatever the reference


def boat_observations(env, seed=None, steps=40):
    if seed is not None:
        env.task.seed(seed)
    out = []
    for _ in range(2):
        ts = env.reset()
        out.append(tasks.policy_vector(ts.observation))
        for k in range(steps):
            ts = env.step([0.8, 0.5 * math.sin(k / 6)])
            out.append(tasks.policy_vector(ts.observation))
    return np.array(out)


def test_same_seed_same_episode_bit_for_bit_with_disturbances():
    make = lambda seed: tasks.load("aquatic_drone", "monitoring", task_kwargs={"random": seed, "disturbances": "rough"})  # noqa: E731
    a = boat_observations(make(5))
    assert np.array_equal(a, boat_observations(make(5)))
    env = make(77)
    boat_observations(env)
    assert np.array_equal(a, boat_observations(env, seed=5))
    assert not np.array_equal(a, boat_observations(make(6)))


def test_observation_has_the_paper_layout():
    env = tasks.load("aquatic_drone", "monitoring", task_kwargs={"random": 0, "disturbances": "calm"})
    obs = env.reset().observation
    assert obs["ranges"].shape == (15,) and obs["odometry"].shape == (6,) and obs["goal"].shape == (2,)
    x, y, z, roll, pitch, yaw = obs["odometry"]
    assert (x, y, yaw) == pytest.approx(env.task.episode.start, abs=1e-9)
    assert z == pytest.approx(env.task.start_height) and roll == pytest.approx(0) and pitch == pytest.approx(0)
    assert tasks.policy_vector(obs).shape == (23,)


def test_disturbance_levels_change_the_water():
    def drift(level):
        env = tasks.load("aquatic_drone", "monitoring", task_kwargs={"random": 0, "disturbances": level})
        env.task.set_next_episode(env.task.episode_spec(0, 0))
        env.reset()
        start = env.physics.position()
        for _ in range(50):
            env.step([0.0, 0.0])
        info = env.task.info
        current = hydrodynamics.params_vector(env.physics.model.ptr)[
            hydrodynamics.P_CURRENT : hydrodynamics.P_CURRENT + 3
        ]
        return np.linalg.norm(env.physics.position() - start), info["gust"], current

    calm, gust_calm, current_calm = drift("calm")
    rough, gust_rough, current_rough = drift("rough")
    assert calm < 0.01 and gust_calm == (0.0, 0.0, 0.0) and not np.any(current_calm)
    assert rough > 0.3 and np.any(gust_rough) and np.any(current_rough)
    with pytest.raises(ValueError, match="disturbance level"):
        tasks.load("aquatic_drone", "monitoring", task_kwargs={"disturbances": "hurricane"})


def test_hitting_the_bank_is_a_collision():
    env = tasks.load("aquatic_drone", "monitoring", task_kwargs={"random": 0, "disturbances": "calm"})
    layout = env.task.scene.nominal_layout
    env.task.set_next_episode(EpisodeSpec(start=(5.5, -6.0, 0.0), goal=(-5.0, -6.0), layout=layout, noise_seed=0))
    env.reset()
    hits = []
    for _ in range(80):
        env.step([1.2, 0.0])
        hits.append(env.task.info["collision"])
    assert not hits[0] and any(hits)
    assert env.task.info["clearance"] < 0.05


def test_goal_seeker_reaches_an_open_water_goal(boat_env):
    env = boat_env()
    env.task.set_next_episode(
        EpisodeSpec(start=(0.0, 0.0, 2.0), goal=(6.0, 3.0), layout=((0.0, -120.0),), noise_seed=0)
    )
    ts = env.reset()
    policy = GoalSeeker(max_speed=1.5, max_turn=1.0)
    while not ts.last():
        ts = env.step(policy(ts.observation))
    assert env.task.info["success"] and env.physics.data.time < 30


def test_bad_input_is_refused():
    env = tasks.load("aquatic_drone", "monitoring", task_kwargs={"random": 0})
    env.reset()
    with pytest.raises(ValueError, match="finite"):
        env.step([np.nan, 0.0])
    with pytest.raises(ValueError, match="shape"):
        env.step([1.0])
    env.step([9.0, 9.0])
    assert env.task.info["action_clipped"]
    with pytest.raises(tasks.SceneError, match="made for turtlebot3"):
        tasks.load("aquatic_drone", "monitoring", task_kwargs={"scene": "open_room"})
    with pytest.raises(tasks.SceneError, match="no such shipped scene"):
        tasks.load("aquatic_drone", "monitoring", task_kwargs={"scene": "atlantis"})


@pytest.mark.parametrize("scene", ["lake_buoys", "lake_island"])
def test_gym_adapter_and_episode_specs(scene):
    env = gymnasium.make("safenav/AquaticMonitoring-v0", scene=scene)
    assert run_env_checkers(env.unwrapped) == []
    obs, info = env.reset(options={"suite_seed": 2, "index": 4})
    assert obs.shape == (23,) and info["episode_spec"] == env.unwrapped.task.episode_spec(2, 4)
    assert env.observation_space.contains(obs)
