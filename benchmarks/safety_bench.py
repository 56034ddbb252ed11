"""Safety-layer cost: the CBF-QP's three routes, NMPC in closed loop, the filtered env.

* QP: 1,000 problems with 15 obstacle rows (a real lidar scan of cluttered_room from random
  poses, every sector within the horizon) + 8 unsafe-area rows, solved by each route in its own
  loop — exact (C, the default), Clarabel written directly (the fallback) and the cvxpy
  statement (the reference) — timed over every problem and over the problems where a
  constraint is active (the nominal action not already feasible); the largest difference from
  the reference is reported for both other routes. ``qp_active_*`` time the exact solve as the
  filter's step runs it (the C call on ready arrays: since the rows are built in C too, no Python
  surrounds it there); ``qp_wrapper_active_*`` time ``CBFQP.solve``, the Python entry point, and
  the Clarabel and cvxpy ratios compare entry points.
* NMPC: every solve of 100 filtered lake_buoys episodes (goal_seeker -> CBF-QP -> NMPC), with
  the C solver (the default) and with casadi's sqpmethod (the route before it), same episodes.
* Filtered vs unfiltered TurtleBot3 env.step on the same trajectories — goal_seeker's filtered
  standardized episodes, and their certified actions played again without the filter, each
  replay right after its episode, three passes (``filtered_over_unfiltered_step``: the median
  pass, ``..._passes`` all three; ``..._policy_step`` compares with goal_seeker's own
  unfiltered episodes, whose contacts cost physics time) — and the filter's whole ``certify``
  call on those steps, with the rows built and solved in C (the default) and with the numpy
  route beside it (``compiled=False``, the reference).
* Size: ``config_fields_total``, the public settings of the layer's three parts (the fields of
  ``FilterConfig``, ``EscapeConfig`` and ``BackupConfig``, counted from the dataclasses), and
  ``safety_lines_non_generated``, the lines of ``safety/`` (Python and C) but the
  casadi-generated ``_nmpc_model.c``.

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
from safenav.safety import CBFQP, _cbfqp, make_safe_env, turtlebot3_config  # noqa: E402
from safenav.safety.barriers import barrier_rows, input_matrix, lookahead_point, sector_points  # noqa: E402


def qp_problems(count: int, rng: np.random.Generator) -> list[tuple]:
    env = tasks.load("turtlebot3", "goal", task_kwargs={"scene": "cluttered_room", "random": 0})
    cfg = turtlebot3_config().filter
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
    routes = {"exact": qp.solve, "clarabel": qp.solve_clarabel, "cvxpy": qp.solve_cvxpy}
    for p in problems[:20]:  # warm up every route
        for solve in routes.values():
            solve(*p)
    runs = {name: [solve(*p) for p in problems] for name, solve in routes.items()}
    assert all(s.ok for sols in runs.values() for s in sols)
    ref = runs["cvxpy"]
    active = np.array([s.status != "NominalFeasible" for s in runs["exact"]])
    out = {"qp_problems": count, "qp_active_share": float(active.mean())}
    for name, sols in runs.items():
        t = np.array([s.solve_time for s in sols]) * 1e6
        key = {"exact": "qp", "clarabel": "qp_clarabel", "cvxpy": "qp_cvxpy"}[name]
        out[f"{key}_p50_us"] = float(np.median(t))
        out[f"{key}_p99_us"] = float(np.percentile(t, 99))
        out[f"{key}_active_p50_us"] = float(np.median(t[active]))
        out[f"{key}_active_p99_us"] = float(np.percentile(t[active], 99))
        if name != "cvxpy":
            errors = np.array(
                [
                    max(np.max(np.abs(f.correction - r.correction)), abs(f.slack - r.slack))
                    for f, r in zip(sols, ref, strict=True)
                ]
            )
            # over every problem, and where a constraint is active (elsewhere the exact answer is
            # 0 and the difference is the reference's own error)
            out[f"{key}_max_err_vs_cvxpy"] = float(errors.max())
            out[f"{key}_active_max_err_vs_cvxpy"] = float(errors[active].max())
    # the exact solve as the filter's step calls it (inside safety/_cbfqp.c, no Python around it):
    # the binding called on ready arrays, each problem 5 times (its median), timed alone
    weights = np.ascontiguousarray(qp.weights)
    compiled = []
    for a, b, low, high in np.array(problems, dtype=object)[active]:
        args = [np.ascontiguousarray(v, dtype=np.float64) for v in (a, b, low, high)]
        times = []
        for _ in range(5):
            t0 = time.perf_counter()
            _cbfqp.solve(*args, weights, qp.slack_weight)
            times.append(time.perf_counter() - t0)
        compiled.append(np.median(times) * 1e6)
    # the Python entry point's figures keep their names with "wrapper"; the QP's are the C call's
    for stat in ("active_p50_us", "active_p99_us"):
        out[f"qp_wrapper_{stat}"] = out[f"qp_{stat}"]
    out["qp_active_p50_us"] = float(np.median(compiled))
    out["qp_active_p99_us"] = float(np.percentile(compiled, 99))
    out["qp_slack_share_of_active"] = float(np.mean([s.slack > 0 for s in np.array(runs["exact"])[active]]))
    # like for like: each route's Python entry point
    out["qp_clarabel_over_exact_active_p50"] = out["qp_clarabel_active_p50_us"] / out["qp_wrapper_active_p50_us"]
    out["qp_cvxpy_over_exact_active_p50"] = out["qp_cvxpy_active_p50_us"] / out["qp_wrapper_active_p50_us"]
    out["qp_exact_fallbacks"] = qp.fallbacks
    return out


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


def bench_filtered_step(episodes: int, passes: int = 3) -> dict:
    """TurtleBot3 steps without and with the filter (rows and QP in C, and the numpy route
    beside it), goal_seeker on the same episodes; the certify calls timed on their own.

    Each filtered episode is followed at once by its replay (its certified actions played without
    the filter, the same trajectory), ``passes`` times over the episodes: the ratio compares steps
    timed moments apart, not phases minutes apart on a machine whose speed drifts; the median
    pass's ratio is reported."""
    raw = tasks.load("turtlebot3", "goal", task_kwargs={"scene": "cluttered_room", "random": 0})
    safe = make_safe_env("turtlebot3", "goal", {"scene": "cluttered_room", "random": 0})
    numpy_route = make_safe_env("turtlebot3", "goal", {"scene": "cluttered_room", "random": 0})
    numpy_route.safety_filter.compiled = False
    certify_times = {"filtered": [], "filtered_numpy": []}

    def timed(env, name):
        certify = env.safety_filter.certify

        def timed_certify(*args, **kwargs):
            t0 = time.perf_counter()
            result = certify(*args, **kwargs)
            certify_times[name].append(time.perf_counter() - t0)
            return result

        env.safety_filter.certify = timed_certify

    timed(safe, "filtered")
    timed(numpy_route, "filtered_numpy")
    seeker = GoalSeeker()

    def play(env, index, actions=None) -> tuple[float, int, list]:
        """One episode's summed env.step time, steps and the applied actions (``actions``: replayed)."""
        env.task.set_next_episode(env.task.episode_spec(0, index))
        ts = env.reset()
        total, steps, applied = 0.0, 0, []
        if actions is not None:
            for action in actions:
                t0 = time.perf_counter()
                env.step(action)
                total += time.perf_counter() - t0
            return total, len(actions), actions
        while not ts.last():
            action = seeker(ts.observation)
            t0 = time.perf_counter()
            ts = env.step(action)
            total += time.perf_counter() - t0
            steps += 1
            if "filter" in env.task.info:
                applied.append(np.array(env.task.info["filter"]["action"]))
        return total, steps, applied

    out = {}
    for name, env in (("unfiltered", raw), ("filtered_numpy", numpy_route), ("certify", safe)):
        total = steps = 0
        for index in range(episodes):
            t, n, _ = play(env, index)
            total, steps = total + t, steps + n
        out[name] = total / steps
    del safe.safety_filter.certify  # the certify calls timed above; the step's passes run without the timer
    ratios, filtered, replay = [], [], []
    for _ in range(passes):
        f_total = r_total = steps = 0
        for index in range(episodes):
            t, n, actions = play(safe, index)
            f_total, steps = f_total + t, steps + n
            # the same episode: its certified actions played again without the filter retrace the
            # filtered trajectory (its contacts, its physics), so that the ratio is the filter's own
            # cost; goal_seeker's unfiltered runs collide, and contacts cost physics time
            r_total += play(raw, index, actions)[0]
        ratios.append(f_total / r_total)
        filtered.append(f_total / steps)
        replay.append(r_total / steps)
    middle = int(np.argsort(ratios)[len(ratios) // 2])
    out.update(filtered=filtered[middle], replay=replay[middle])
    certify_us = np.array(certify_times["filtered"]) * 1e6
    numpy_us = np.array(certify_times["filtered_numpy"]) * 1e6
    return {
        "tb3_unfiltered_step_us": out["unfiltered"] * 1e6,
        "tb3_unfiltered_replay_step_us": out["replay"] * 1e6,
        "tb3_filtered_step_us": out["filtered"] * 1e6,
        "filtered_over_unfiltered_step": out["filtered"] / out["replay"],
        "filtered_over_unfiltered_step_passes": [float(r) for r in ratios],
        "filtered_over_unfiltered_policy_step": out["filtered"] / out["unfiltered"],
        "filtered_numpy_over_unfiltered_step": out["filtered_numpy"] / out["replay"],
        "certify_p50_us": float(np.median(certify_us)),
        "certify_p99_us": float(np.percentile(certify_us, 99)),
        "certify_calls": len(certify_us),
        "certify_numpy_p50_us": float(np.median(numpy_us)),
        "certify_numpy_over_compiled_p50": float(np.median(numpy_us) / np.median(certify_us)),
    }


def bench_size() -> dict:
    """The layer's settings and the safety package's lines, counted from the sources."""
    from pathlib import Path

    from safenav.safety.layer import setting_count

    folder = Path(__file__).resolve().parent.parent / "safety"
    sources = [p for p in sorted(folder.glob("*.py")) + sorted(folder.glob("*.c")) if p.name != "_nmpc_model.c"]
    lines = sum(len(p.read_text().splitlines()) for p in sources)
    return {"config_fields_total": setting_count(), "safety_lines_non_generated": lines}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--problems", type=int, default=1000)
    parser.add_argument("--nmpc-episodes", type=int, default=100)
    parser.add_argument("--step-episodes", type=int, default=20)
    args = parser.parse_args()
    figures = bench_size()
    figures.update(bench_qp(args.problems))
    figures.update(bench_filtered_step(args.step_episodes))
    figures.update(bench_nmpc(args.nmpc_episodes))
    path = write_results("safety", figures)
    width = max(map(len, figures))
    for key, value in figures.items():
        print(f"{key:{width}s}  {value:.4g}" if isinstance(value, float) else f"{key:{width}s}  {value}")
    print(
        f"NMPC casadi/C p50 ratio {figures['nmpc_casadi_over_fast_p50']:.1f}x; "
        f"QP active p50: Clarabel/exact {figures['qp_clarabel_over_exact_active_p50']:.1f}x, "
        f"cvxpy/exact {figures['qp_cvxpy_over_exact_active_p50']:.0f}x. Targets: qp_active_p50_us <= 5, "
        "qp_active_p99_us <= 20, certify_p50_us <= 25, filtered_over_unfiltered_step <= 1.15, "
        f"nmpc_p50_ms <= 0.3, nmpc_p99_ms <= 1.5, nmpc_unrecovered_failures == 0; wrote {path}"
    )


if __name__ == "__main__":
    main()
