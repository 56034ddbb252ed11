"""Issue-4 acceptance: the scripted goal_seeker with and without the safety filter.

100 standardized episodes (suite seed 0) of every TurtleBot3 and aquatic scene, each played
twice: raw, and through the preset CBF-QP filter (TurtleBot3: then wheel kinematics; boat:
then the NMPC). Prints the table and writes benchmarks/results/filter_acceptance.json.

    python -m benchmarks.filter_acceptance [--episodes 100] [--workers 2]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

SCENES = [
    ("turtlebot3", "goal", "open_room"),
    ("turtlebot3", "goal", "cluttered_room"),
    ("turtlebot3", "goal", "corridors"),
    ("aquatic_drone", "monitoring", "lake_buoys"),
    ("aquatic_drone", "monitoring", "lake_island"),
]


def run_scene(job: tuple[str, str, str, int]) -> dict:
    """Both variants of one scene; returns per-variant figures and the colliding episodes."""
    import numpy as np

    from safenav import tasks
    from safenav.agents import GoalSeeker
    from safenav.eval.rollout import run_episode
    from safenav.safety import make_safe_env

    domain, task, scene, episodes = job
    raw = tasks.load(domain, task, task_kwargs={"scene": scene, "random": 0})
    safe = make_safe_env(domain, task, {"scene": scene, "random": 0})
    high = raw.action_spec().maximum
    policy = GoalSeeker(max_speed=float(high[0]), max_turn=float(high[1]))
    out = {"domain": domain, "scene": scene, "episodes": episodes}
    for name, env in (("raw", raw), ("filtered", safe)):
        t0 = time.time()
        rows = []
        for index in range(episodes):
            traj = run_episode(env, policy, env.task.episode_spec(0, index))
            rows.append((traj.success, any(traj.collisions), sum(traj.collisions), traj.steps, min(traj.clearances)))
        r = np.array(rows, dtype=float)
        out[name] = {
            "success_rate": float(r[:, 0].mean()),
            "episode_collision_rate": float(r[:, 1].mean()),
            "step_collision_rate": float(r[:, 2].sum() / r[:, 3].sum()),
            "min_clearance_m": float(r[:, 4].min()),
            "colliding_episodes": [int(i) for i in np.flatnonzero(r[:, 1])],
            "wall_s": time.time() - t0,
        }
    return out


def main() -> None:
    from benchmarks.common import write_results

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    jobs = [(d, t, s, args.episodes) for d, t, s in SCENES]
    with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
        results = pool.map(run_scene, jobs, chunksize=1)
    print(f"{'scene':16s} {'variant':9s} {'success %':>9s} {'collision % (episodes)':>22s} {'min clearance':>13s}")
    for res in results:
        for name in ("raw", "filtered"):
            r = res[name]
            print(
                f"{res['scene']:16s} {name:9s} {100 * r['success_rate']:9.1f} "
                f"{100 * r['episode_collision_rate']:22.1f} {r['min_clearance_m']:13.3f}"
            )
    path = write_results("filter_acceptance", {"scenes": results})
    accepted = all(
        r["filtered"]["episode_collision_rate"] == 0.0 and r["filtered"]["success_rate"] >= r["raw"]["success_rate"]
        for r in results
    )
    print(f"zero collisions with the filter and success at least as high everywhere: {accepted}; wrote {path}")
    print(json.dumps({r["scene"]: r["filtered"]["colliding_episodes"] for r in results}))


if __name__ == "__main__":
    main()
