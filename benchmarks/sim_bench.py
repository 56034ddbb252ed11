"""Simulation cost and accuracy: the TurtleBot3 and aquatic-drone tasks.

TurtleBot3: the task's env.step against the raw MuJoCo calls it contains.

Each standardized episode is played through ``env.step`` (timed), then replayed from the same
start state with the same controls on a second MjData of the same compiled model, timing only
the MuJoCo calls env.step makes (sensors off in the substeps, ``mj_step2``, ``mj_step`` x 19,
``mj_step1``); the replay must end bit-for-bit where the episode ended, so both cover the same
simulated time and contacts. Figures are means over all steps (totals / steps). A naive
``mj_step(m, d, 20)`` with every sensor on every substep is replayed too, for reference.

Boat: env.step with the compiled hydrodynamics callback against the same steps without it
(see bench_boat), and the physics' errors against closed-form answers.

    python -m benchmarks.sim_bench [--steps 3000] [--boat-steps 1500]

Writes benchmarks/results/sim.json (tb3_* and boat_* keys: docs/design.md, "Results files").
"""

from __future__ import annotations

import argparse
import math
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks.common import write_results  # noqa: E402
from safenav import tasks  # noqa: E402
from safenav.agents import GoalSeeker  # noqa: E402

SENSOR_OFF = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
STATE = mujoco.mjtState.mjSTATE_INTEGRATION


def contained_physics(m: mujoco.MjModel, d: mujoco.MjData, nstep: int) -> None:
    """The MuJoCo calls inside NavigationPhysics.step, without the Python around them."""
    m.opt.disableflags |= SENSOR_OFF
    mujoco.mj_step2(m, d)
    mujoco.mj_step(m, d, nstep - 1)
    m.opt.disableflags &= ~SENSOR_OFF
    mujoco.mj_step1(m, d)


def bench_step(steps: int, episode_steps: int = 150) -> dict:
    """Whole episodes through env.step, then the same episodes replayed as raw MuJoCo calls."""
    env = tasks.load(
        "turtlebot3", "goal", task_kwargs={"scene": "cluttered_room", "random": 0, "time_limit": episode_steps * 0.1}
    )
    m = env.physics.model.ptr
    d = env.physics.data.ptr
    nsub = env._n_sub_steps
    scratch = mujoco.MjData(m)
    state = np.empty(mujoco.mj_stateSize(m, STATE))
    seeker = GoalSeeker()
    rng = np.random.default_rng(0)
    t_env, t_phys, t_naive, n_steps = 0, 0, 0, 0
    per_step_env, per_step_phys = [], []
    episode = 0
    while n_steps < steps:
        env.task.set_next_episode(env.task.episode_spec(0, episode))
        episode += 1
        ts = env.reset()
        mujoco.mj_getState(m, d, state, STATE)
        actions = []
        ctrls = []
        times = []
        while not ts.last():
            # mostly goal-seeking (contacts, collisions), some random turning
            k = len(actions)
            action = seeker(ts.observation) if k % 50 < 40 else rng.uniform([0, -2.84], [0.22, 2.84])
            t0 = time.perf_counter_ns()
            ts = env.step(action)
            times.append(time.perf_counter_ns() - t0)
            actions.append(action)
            ctrls.append(d.ctrl.copy())
        final = d.qpos.copy()
        # replay: same start state, same controls -> the same trajectory, bit for bit
        for naive in (False, True):
            mujoco.mj_setState(m, scratch, state, STATE)
            mujoco.mj_step1(m, scratch)  # the reset's mj_forward already did this for env
            replay = []
            for ctrl in ctrls:
                scratch.ctrl[:] = ctrl
                t0 = time.perf_counter_ns()
                if naive:
                    mujoco.mj_step(m, scratch, nsub)
                else:
                    contained_physics(m, scratch, nsub)
                replay.append(time.perf_counter_ns() - t0)
            if naive:
                t_naive += sum(replay)
            else:
                assert np.array_equal(scratch.qpos, final), "replay diverged: the comparison would be void"
                t_phys += sum(replay)
                per_step_phys += replay
        t_env += sum(times)
        per_step_env += times
        n_steps += len(times)
    env_us, phys_us, naive_us = (t / n_steps / 1e3 for t in (t_env, t_phys, t_naive))
    # the machine is shared: the slowest 1 % of steps of either series are scheduler noise
    env_trim, phys_trim = (_trimmed_mean(np.array(t) / 1e3) for t in (per_step_env, per_step_phys))
    return {
        "tb3_env_step_us": env_trim,
        "tb3_physics_us": phys_trim,
        "tb3_step_over_physics": env_trim / phys_trim,
        "tb3_step_over_physics_untrimmed": env_us / phys_us,
        "tb3_step_over_physics_median": float(np.median(per_step_env) / np.median(per_step_phys)),
        "tb3_env_step_p99_us": float(np.percentile(per_step_env, 99) / 1e3),
        "tb3_naive_mj_step_us": naive_us,
        "tb3_step_over_naive_mj_step": env_us / naive_us,
        "tb3_env_steps_per_s": 1e6 / env_trim,
        "tb3_bench_steps": n_steps,
    }


def _trimmed_mean(values: np.ndarray, drop: float = 0.01) -> float:
    """Mean without the slowest ``drop`` fraction."""
    keep = np.sort(values)[: max(1, int(round(len(values) * (1 - drop))))]
    return float(keep.mean())


def bench_reset(resets: int) -> dict:
    out = {}
    for label, scene, randomize in (("", "open_room", False), ("_cluttered_randomized", "cluttered_room", True)):
        env = tasks.load("turtlebot3", "goal", task_kwargs={"scene": scene, "random": 0, "randomize_layout": randomize})
        model = env.physics.model.ptr
        times = []
        for _ in range(resets):
            t0 = time.perf_counter_ns()
            env.reset()  # draws a new episode spec, moves bodies, places robot and goal
            times.append(time.perf_counter_ns() - t0)
            assert env.physics.model.ptr is model
        times = np.array(times[10:]) / 1e6
        out[f"tb3_reset_ms{label}"] = float(np.median(times))
        out[f"tb3_reset_p99_ms{label}"] = float(np.percentile(times, 99))
    return out


def bench_boat(steps: int) -> dict:
    """The boat's env.step with the compiled hydrodynamics callback against the same without it.

    Each step of standardized lake episodes is timed twice from the same restored physics
    state with the same action: once as it runs (callback installed) and once with the
    callback uninstalled (AquaticPhysics.step's re-install guard patched out for that pass).
    Without buoyancy the two passes see the same states, so the ratio is what the callback costs.
    """
    from safenav.tasks import aquatic_drone, hydrodynamics

    env = tasks.load("aquatic_drone", "monitoring", task_kwargs={"scene": "lake_buoys", "random": 0, "time_limit": 30})
    m, d = env.physics.model.ptr, env.physics.data.ptr
    state = np.empty(mujoco.mj_stateSize(m, STATE))
    seeker = GoalSeeker(max_speed=1.5, max_turn=1.0)
    records = []
    episode = 0
    while len(records) < steps:
        env.task.set_next_episode(env.task.episode_spec(0, episode))
        episode += 1
        ts = env.reset()
        while not ts.last() and len(records) < steps:
            action = seeker(ts.observation)
            mujoco.mj_getState(m, d, state, STATE)
            records.append((state.copy(), action))
            ts = env.step(action)

    def timed_pass() -> float:
        total = 0
        for saved, action in records:
            mujoco.mj_setState(m, d, saved, STATE)
            mujoco.mj_forward(m, d)
            t0 = time.perf_counter_ns()
            env.step(action)
            total += time.perf_counter_ns() - t0
        return total / len(records) / 1e3

    hydrodynamics.install()
    with_cb = timed_pass()
    hydrodynamics.uninstall()
    guard = hydrodynamics.installed
    hydrodynamics.installed = lambda: True  # keep AquaticPhysics.step from putting it back
    try:
        without_cb = timed_pass()
    finally:
        hydrodynamics.installed = guard
        hydrodynamics.install()
    with_cb_again = timed_pass()
    assert aquatic_drone  # imported for the task registry
    return {
        "boat_env_step_us": with_cb,
        "boat_nocallback_step_us": without_cb,
        "boat_step_over_nocallback": with_cb / without_cb,
        "boat_env_step_us_second_pass": with_cb_again,
        "boat_env_steps_per_s": 1e6 / with_cb,
        "boat_bench_steps": len(records),
    }


def boat_validation() -> dict:
    """Errors of the boat physics against the closed-form answers of tests/test_hydrodynamics.py."""
    from safenav.tasks import EpisodeSpec, hydrodynamics
    from safenav.tasks.aquatic_drone import float_height
    from safenav.tasks.aquatic_model import STATE as MODEL_STATE
    from safenav.tasks.aquatic_model import discrete_dynamics, simulate

    env = tasks.load(
        "aquatic_drone", "monitoring", task_kwargs={"scene": "open_water", "disturbances": "calm", "time_limit": 1e4}
    )
    physics = env.physics
    m, d = physics.model.ptr, physics.data.ptr
    p = hydrodynamics.HydroParams.from_model(m)
    mass = float(m.body_subtreemass[physics._base])

    def start(height=None):
        env.task.set_next_episode(EpisodeSpec((0.0, 0.0, 0.0), (60.0, 0.0), ((0.0, -120.0),), 0))
        env.reset()
        if height is not None:
            d.qpos[2] = height
        mujoco.mj_forward(m, d)

    def hold(left, right, seconds):
        for _ in range(int(round(seconds / m.opt.timestep))):
            physics.set_thrusts(left, right)
            mujoco.mj_step(m, d)

    out = {}
    start(0.2)
    hold(0, 0, 10)
    draft, expected = p.hull_radius - physics.height(), p.hull_radius - float_height(p, mass)
    out["boat_draft_error_rel"] = abs(draft - expected) / expected
    start()
    hold(12, 12, 25)
    u_ss = math.sqrt(2 * 24 / (p.rho * p.drag[0] * p.area[0]))
    out["boat_surge_speed_error_rel"] = abs(physics.surge_and_yaw_rate()[0] - u_ss) / u_ss
    start()
    hold(-10, 10, 20)
    r_ss = math.sqrt(20 * 0.756 / (p.rho * p.drag[5] * p.area[5]))
    out["boat_yaw_rate_error_rel"] = abs(physics.surge_and_yaw_rate()[1] - r_ss) / r_ss
    start()
    hydrodynamics.set_current(m, 0.3, 0.0)
    hold(0, 0, 300)
    out["boat_current_drift_error_rel"] = abs(d.qvel[0] - 0.3) / 0.3
    hydrodynamics.set_current(m, 0.0, 0.0)
    start()
    hold(20, 15, 1.0)
    step = discrete_dynamics(p, dt=0.1)
    rng = np.random.default_rng(1)
    inputs = np.c_[rng.uniform(-15, 33, 20), rng.uniform(-15, 33, 20)]
    x0, measured = physics.model_state(), []
    for u in inputs:
        physics.set_thrusts(*u)
        mujoco.mj_step(m, d, 20)
        measured.append(physics.model_state())
    err = np.abs(np.array(measured) - simulate(step, x0, inputs)[1:]).max(axis=0)
    out["boat_model_2s_position_error_m"] = float(max(err[MODEL_STATE.index("px")], err[MODEL_STATE.index("py")]))
    out["boat_model_2s_heading_error_rad"] = float(err[MODEL_STATE.index("psi")])
    out["boat_model_2s_speed_error_mps"] = float(err[MODEL_STATE.index("v1")])
    return {k: float(v) for k, v in out.items()}


def bench_gym(steps: int) -> dict:
    import gymnasium

    env = gymnasium.make("safenav/Turtlebot3Goal-v0", scene="cluttered_room")
    env.reset(seed=0)
    a = np.array([0.2, 0.3], dtype=np.float32)
    t0 = time.perf_counter()
    for _ in range(steps):
        _, _, term, trunc, _ = env.step(a)
        if term or trunc:
            env.reset()
    return {"tb3_gym_steps_per_s": steps / (time.perf_counter() - t0)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=3000)
    parser.add_argument("--resets", type=int, default=300)
    parser.add_argument("--boat-steps", type=int, default=1500)
    args = parser.parse_args()
    figures = {}
    figures.update(bench_step(args.steps))
    figures.update(bench_reset(args.resets))
    figures.update(bench_gym(min(args.steps, 2000)))
    figures.update(bench_boat(args.boat_steps))
    figures.update(boat_validation())
    path = write_results("sim", figures)
    width = max(map(len, figures))
    for key, value in figures.items():
        print(
            f"{key:{width}s}  {value:.4g}"
            if isinstance(value, float) and not math.isnan(value)
            else f"{key:{width}s}  {value}"
        )
    print(
        f"targets: tb3_step_over_physics <= 1.15, tb3_reset_ms <= 2.0, boat_step_over_nocallback <= 1.3; wrote {path}"
    )


if __name__ == "__main__":
    main()
