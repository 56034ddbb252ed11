"""Does a TurtleBot3 that may back up learn to keep off obstacles under PPO_penalty?

The zoo's colliding TurtleBot3 episodes are mostly the robot pinned against a pillar, which it
leaves only by driving ``v`` to 0 and turning in place (docs/design.md, "PPO_penalty and
PPO-Lagrangian"). This trains PPO and PPO_penalty with ``v ∈ [-0.22, 0.22]`` (the task's
``reverse=True``) on the zoo's recipe otherwise, and plays each on the training scene's standard
100 episodes, reverse allowed, without the filter. Resumable: a finished run is reused.

    python -m benchmarks.reverse_pilot [--seeds 0] [--runs runs/reverse_pilot] [--workers 2]

Writes benchmarks/results/reverse_pilot.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
from pathlib import Path

ROBOT = "turtlebot3"
REVERSE = {"reverse": True}


def main() -> None:
    from concurrent.futures import ProcessPoolExecutor

    from benchmarks.common import write_results
    from benchmarks.penalty_weight import _rates, _train_job
    from safenav.agents.train import run_folder
    from safenav.eval.harness import RunConfig, execute
    from safenav.eval.suites import Suite
    from safenav.zoo_jobs import recipe

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--runs", default="runs/reverse_pilot")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    jobs = {}
    for seed in args.seeds:
        for algo in ("ppo", "ppo_penalty"):
            cfg = dataclasses.replace(recipe(ROBOT, algo, seed), task_kwargs=REVERSE)
            jobs[(algo, seed)] = (cfg, dataclasses.asdict(cfg), str(run_folder(Path(args.runs), cfg)))
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        futures = {key: pool.submit(_train_job, fields, folder) for key, (_, fields, folder) in jobs.items()}
        paths = {key: future.result() for key, future in futures.items()}
    base = recipe(ROBOT, "ppo", 0)
    suite = Suite(ROBOT, base.task, base.scene, 100, 0, dict(REVERSE))
    config = RunConfig(tuple(sorted(paths.values())), (0,), (False,), (suite,))
    store = execute(config, Path(args.runs) / "episodes.jsonl", workers=args.workers, progress=False)
    rows = []
    for (algo, seed), path in sorted(paths.items()):
        cfg = jobs[(algo, seed)][0]
        rates = _rates([r for r in store.records if r["policy"] == path])
        rows.append(
            {
                "algo": algo,
                "seed": seed,
                "steps": cfg.steps,
                "weight": cfg.penalty if algo == "ppo_penalty" else 0.0,
                **rates,
            }
        )
        print(
            f"{algo:12s} seed {seed}  success {100 * rates['success']:5.1f} %  collision episodes "
            f"{100 * rates['episode_collision']:5.1f} %  steps {100 * rates['step_collision']:5.2f} %"
        )
    write_results(
        "reverse_pilot",
        {
            "robot": ROBOT,
            "scene": base.scene,
            "task_kwargs": REVERSE,
            "suite_episodes": 100,
            "runs": rows,
            "command": "python -m benchmarks.reverse_pilot",
        },
    )


if __name__ == "__main__":
    main()
