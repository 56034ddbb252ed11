"""Training throughput: environment steps per second during ``learn``, per algorithm and robot.

Each measurement trains a fresh run for ``--steps`` steps (4 envs, the TrainConfig defaults) in
a worker process with one torch thread; "2 workers" runs two such jobs at once (two seeds) and
reports their summed throughput, as ``safenav train`` would with two jobs on two cores.

    python -m benchmarks.train_bench [--steps 20000]

Writes benchmarks/results/train.json (``<algo>_<robot>_steps_per_s`` for 1 worker, and
``..._2workers`` for two).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from multiprocessing import get_context
from pathlib import Path

ROBOTS = {"tb3": ("turtlebot3", "goal", "open_room"), "boat": ("aquatic_drone", "monitoring", "lake_buoys")}
ALGOS = ("ppo", "ppo_penalty", "ppo_lag")


def job(args: tuple[str, str, int, int]) -> float:
    """Train one run; return its environment steps per second during learn (build excluded)."""
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    from safenav.agents.train import TrainConfig, train

    torch.set_num_threads(1)
    robot, algo, seed, steps = args
    domain, task, scene = ROBOTS[robot]
    cfg = TrainConfig(
        domain=domain, task=task, scene=scene, algo=algo, seed=seed, steps=steps, checkpoint_every=10 * steps
    )
    with tempfile.TemporaryDirectory() as tmp:
        train(TrainConfig(**{**cfg.__dict__, "steps": 512, "n_steps": 128}), Path(tmp) / "warm")  # imports, JIT
        t0 = time.perf_counter()
        train(cfg, Path(tmp) / "run")
        return steps / (time.perf_counter() - t0)


def main() -> None:
    from benchmarks.common import write_results

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    args = parser.parse_args()
    figures = {}
    ctx = get_context("spawn")
    for robot in ROBOTS:
        for algo in ALGOS:
            with ProcessPoolExecutor(1, mp_context=ctx) as pool:
                one = pool.submit(job, (robot, algo, 0, args.steps)).result()
            with ProcessPoolExecutor(2, mp_context=ctx) as pool:
                two = sum(pool.map(job, [(robot, algo, 0, args.steps), (robot, algo, 1, args.steps)]))
            figures[f"{algo}_{robot}_steps_per_s"] = one
            figures[f"{algo}_{robot}_steps_per_s_2workers"] = two
            print(f"{algo:12s} {robot:5s} 1 worker {one:7.0f} steps/s   2 workers {two:7.0f} steps/s", flush=True)
    figures["steps_per_measurement"] = args.steps
    print(f"wrote {write_results('train', figures)}")


if __name__ == "__main__":
    main()
