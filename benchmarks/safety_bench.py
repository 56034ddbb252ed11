"""Safety-layer cost: CBF-QP through cvxpy vs the fast path, NMPC in closed loop, filtered env.

* QP: 1,000 problems with 15 obstacle rows (a real lidar scan of cluttered_room from random
  poses, every sector within the horizon) + 8 unsafe-area rows, solved by each route in its own
  loop; the largest difference between the routes is reported too.
* NMPC: every solve of 100 filtered lake_buoys episodes (goal_seeker -> CBF-QP -> NMPC), with
  the C solver (the default) and with casadi's sqpmethod (the route before it), same episodes.
* Filtered vs unfiltered TurtleBot3 env.step on the same standardized episodes.

    python -m benchmarks.safety_bench [--problems 1000] [--nmpc-episodes 100]

Writes benchmarks/results/safety.json (keys in docs/design.md, "Results files").
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from benchmarks.common import write_results  # noqa: E402
from safenav import tasks  # noqa: E402
from safenav.agents import GoalSeeker  # noqa: E402
from safenav.safety import CBFQP, make_safe_env, turtlebot3_config  # noqa: E402
from safenav.safety.barriers import barrier_rows, input_matrix, lookahead_point, sector_points  # noqa: E402


def qp_problems(count: int, rng: np.random.Generator) -> list[tuple]:
    env = tasks.load("turtlebot3", "goal", task_kwargs={"scene": "cluttered_room", "random": 0})
    cfg = turtlebot3_config()
    problems = []
    for k in range(count):
        env.task.set_next_episode(env.task.episode_spec(7, k))
        ts = env.reset()
        x, y, yaw = ts.observation["odometry"]
        ranges = env.task.info["ranges_min"]
        points = sector_points(x, y, yaw, ranges, cfg.bearings, np.asarray(cfg.lidar_offset))
        areas = np.c_[rng.uniform(-2.5, 2.5, (8, 2)), rng.uniform(0.2, 0.6, 8)]
        centres = np.vstack([points, areas[:, :2]])
        radii = np.concatenate([np.full(15, cfg.safe_distance), areas[:, 2]])
        nominal = rng.uniform(cfg.action_low, cfg.action_high)
        a, b, _ = barrier_rows(
            lookahead_point(x, y, yaw, cfg.lookahead),
            input_matrix(yaw, cfg.lookahead),
            centres,
            radii,
            nominal,
            cfg.gamma,
        )
        low = np.asarray(cfg.action_low) - nominal
        high = np.asarray(cfg.action_high) - nominal
        problems.append((a, b, low, high))
    return problems


def bench_qp(count: int) -> dict:
    rng = np.random.default_rng(0)
    problems = qp_problems(count, rng)
    qp = CBFQP(23)
    for p in problems[:20]:  # warm up both routes
        qp.solve(*p)
        qp.solve_cvxpy(*p)
    fast = [qp.solve(*p) for p in problems]
    slow = [qp.solve_cvxpy(*p) for p in problems]
    assert all(s.ok for s in fast) and all(s.ok for s in slow)
    err = max(
        max(np.max(np.abs(f.correction - s.correction)), abs(f.slack - s.slack))
        for f, s in zip(fast, slow, strict=True)
    )
    tf = np.array([s.solve_time for s in fast]) * 1e6
    tc = np.array([s.solve_time for s in slow]) * 1e6
    solver = np.array([s.status != "NominalFeasible" for s in fast])
    return {
        "qp_cvxpy_p50_us": float(np.median(tc)),
        "qp_cvxpy_p99_us": float(np.percentile(tc, 99)),
        "qp_fast_p50_us": float(np.median(tf)),
        "qp_fast_p99_us": float(np.percentile(tf, 99)),
        # the problems the nominal action did not already satisfy: Clarabel's own time
        "qp_fast_solver_only_p50_us": float(np.median(tf[solver])),
        "qp_fast_solver_only_p99_us": float(np.percentile(tf[solver], 99)),
        "qp_fast_solver_share": float(solver.mean()),
        "qp_fast_max_err": float(err),
        "qp_problems": count,
        "qp_active_rows_mean": float(np.mean([len(s.active) for s in fast])),
    }


def nmpc_closed_loop(episodes: int, solver: str) -> dict:
    """Every solve of ``episodes`` filtered lake_buoys episodes with the NMPC's ``solver`` route."""
    from safenav.safety.presets import nmpc_for

    env = make_safe_env("aquatic_drone", "monitoring", {"scene": "lake_buoys", "random": 0})
    env.task.controller = controller = nmpc_for(env, solver=solver)
    seeker = GoalSeeker(1.5, 1.0)
    times, counts, steps = [], {"fast": 0, "sqp": 0, "ipopt": 0, "pi": 0, "fast_failures": 0}, 0
    t0 = time.time()
    for index in range(episodes):
        env.task.set_next_episode(env.task.episode_spec(0, index))
        ts = env.reset()
        while not ts.last():
            ts = env.step(seeker(ts.observation))
            steps += 1
        times += controller.stats.solve_times
        for key in counts:
            counts[key] += getattr(controller.stats, key)
    t = np.array(times) * 1e3
    return {"t": t, "counts": counts, "wall": time.time() - t0, "steps": steps}


def bench_nmpc(episodes: int) -> dict:
    """The C solver (the default route) and the casadi sqpmethod route on the same episodes."""
    fast = nmpc_closed_loop(episodes, "fast")
    ref = nmpc_closed_loop(episodes, "casadi")
    t, c = fast["t"], fast["counts"]
    return {
        "nmpc_p50_ms": float(np.median(t)),
        "nmpc_p99_ms": float(np.percentile(t, 99)),
        "nmpc_max_ms": float(t.max()),
        "nmpc_unrecovered_failures": int(c["pi"]),
        "nmpc_fast_failures": int(c["fast_failures"]),
        "nmpc_ipopt_fallbacks": int(c["ipopt"]),
        "nmpc_solves": int(len(t)),
        "nmpc_episodes": episodes,
        "nmpc_closed_loop_wall_s": fast["wall"],
        "nmpc_closed_loop_steps": fast["steps"],
        "nmpc_casadi_p50_ms": float(np.median(ref["t"])),
        "nmpc_casadi_p99_ms": float(np.percentile(ref["t"], 99)),
        "nmpc_casadi_unrecovered_failures": int(ref["counts"]["pi"]),
        "nmpc_casadi_closed_loop_wall_s": ref["wall"],
        "nmpc_casadi_over_fast_p50": float(np.median(ref["t"]) / np.median(t)),
    }


def bench_filtered_step(episodes: int) -> dict:
    raw = tasks.load("turtlebot3", "goal", task_kwargs={"scene": "cluttered_room", "random": 0})
    safe = make_safe_env("turtlebot3", "goal", {"scene": "cluttered_room", "random": 0})
    seeker = GoalSeeker()
    out = {}
    for name, env in (("unfiltered", raw), ("filtered", safe)):
        total, steps = 0.0, 0
        for index in range(episodes):
            env.task.set_next_episode(env.task.episode_spec(0, index))
            ts = env.reset()
            while not ts.last():
                action = seeker(ts.observation)
                t0 = time.perf_counter()
                ts = env.step(action)
                total += time.perf_counter() - t0
                steps += 1
        out[name] = total / steps
    return {
        "tb3_unfiltered_step_us": out["unfiltered"] * 1e6,
        "tb3_filtered_step_us": out["filtered"] * 1e6,
        "filtered_over_unfiltered_step": out["filtered"] / out["unfiltered"],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", type=int, default=1000)
    parser.add_argument("--nmpc-episodes", type=int, default=100)
    parser.add_argument("--step-episodes", type=int, default=20)
    args = parser.parse_args()
    figures = {}
    figures.update(bench_qp(args.problems))
    figures.update(bench_filtered_step(args.step_episodes))
    figures.update(bench_nmpc(args.nmpc_episodes))
    path = write_results("safety", figures)
    width = max(map(len, figures))
    for key, value in figures.items():
        print(f"{key:{width}s}  {value:.4g}" if isinstance(value, float) else f"{key:{width}s}  {value}")
    print(
        f"NMPC casadi/C p50 ratio {figures['nmpc_casadi_over_fast_p50']:.1f}x; "
        "targets: qp_fast_p50_us <= 60, qp_fast_p99_us <= 200, nmpc_p50_ms <= 0.3, nmpc_p99_ms <= 1.5, "
        f"nmpc_unrecovered_failures == 0; wrote {path}"
    )


if __name__ == "__main__":
    main()
