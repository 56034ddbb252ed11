"""Evaluation throughput: a 100-episode filtered TurtleBot3 suite on 1 and 2 local workers, and Ray;
a 100-episode filtered boat suite (lake_buoys, the NMPC) on 2 local workers.

    python -m benchmarks.eval_bench [--episodes 100]

Writes benchmarks/results/eval.json (keys in docs/design.md, "Results files"). Each pass writes a fresh
results file, so every pass plays every episode; both local passes use worker processes (the
main process only writes records), so the scaling compares like with like.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

from benchmarks.common import write_results
from safenav.eval.harness import RunConfig, execute
from safenav.eval.suites import Suite


def timed(config: RunConfig, workers: int, executor: str = "local") -> float:
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        # worker processes for 1 too, so that both sides pay the same start-up and hand-over
        store = execute(
            config, Path(tmp) / "r.jsonl", workers=workers, progress=False, executor=executor, processes=True
        )
        elapsed = time.perf_counter() - t0
        assert len(store.records) == config.count()
    return elapsed


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    args = parser.parse_args()
    suite = Suite("turtlebot3", "goal", "cluttered_room", episodes=args.episodes)
    config = RunConfig(("goal_seeker",), (0,), (True,), (suite,))
    one = timed(config, 1)
    two = timed(config, 2)
    ray = timed(config, 2, "ray")
    boat = RunConfig(
        ("goal_seeker",), (0,), (True,), (Suite("aquatic_drone", "monitoring", "lake_buoys", args.episodes),)
    )
    boat_two = timed(boat, 2)
    n = config.count()
    figures = {
        "suite100_filtered_wall_s_1worker": one,
        "suite100_filtered_wall_s_2workers": two,
        "scaling_1_to_2_workers": one / two,
        "suite100_filtered_wall_s_ray_2cpus": ray,
        "local_episodes_per_s_2workers": n / two,
        "ray_episodes_per_s_2cpus": n / ray,
        "ray_over_local_episodes_per_s": (n / ray) / (n / two),
        "boat_filtered_suite_2workers_s": boat_two,
        "episodes": n,
    }
    path = write_results("eval", figures)
    for key, value in figures.items():
        print(f"{key:36s} {value:.4g}" if isinstance(value, float) else f"{key:36s} {value}")
    print(f"targets: scaling_1_to_2_workers >= 1.8, boat_filtered_suite_2workers_s <= 60; wrote {path}")


if __name__ == "__main__":
    main()
