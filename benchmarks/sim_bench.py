"""Simulation cost: the TurtleBot3 task's env.step against the raw MuJoCo calls it contains.

Each standardized episode is played through ``env.step`` (timed), then replayed from the same
start state with the same controls on a second MjData of the same compiled model, timing only
the MuJoCo calls env.step makes (sensors off in the substeps, ``mj_step2``, ``mj_step`` x 19,
``mj_step1``); the replay must end bit-for-bit where the episode ended, so both cover the same
simulated time and contacts. Figures are means over all steps (totals / steps). A naive
``mj_step(m, d, 20)`` with every sensor on every substep is replayed too, for reference.

    python benchmarks/sim_bench.py [--steps 3000]

Writes benchmarks/results/sim.json (tb3_* keys of design-notes section 6).
"""

from __future__ import annotations

import argparse
import math
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

import tasks  # noqa: E402
from agents import GoalSeeker  # noqa: E402
from benchmarks.common import write_results  # noqa: E402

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
    return {
        "tb3_env_step_us": env_us,
        "tb3_physics_us": phys_us,
        "tb3_step_over_physics": env_us / phys_us,
        "tb3_step_over_physics_median": float(np.median(per_step_env) / np.median(per_step_phys)),
        "tb3_env_step_p99_us": float(np.percentile(per_step_env, 99) / 1e3),
        "tb3_naive_mj_step_us": naive_us,
        "tb3_step_over_naive_mj_step": env_us / naive_us,
        "tb3_env_steps_per_s": 1e6 / env_us,
        "tb3_bench_steps": n_steps,
    }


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
    args = parser.parse_args()
    figures = {}
    figures.update(bench_step(args.steps))
    figures.update(bench_reset(args.resets))
    figures.update(bench_gym(min(args.steps, 2000)))
    path = write_results("sim", figures)
    width = max(map(len, figures))
    for key, value in figures.items():
        print(
            f"{key:{width}s}  {value:.4g}"
            if isinstance(value, float) and not math.isnan(value)
            else f"{key:{width}s}  {value}"
        )
    print(f"targets: tb3_step_over_physics <= 1.15, tb3_reset_ms <= 2.0; wrote {path}")


if __name__ == "__main__":
    main()
