"""Does a cost the policy can see coming make PPO_penalty keep off obstacles?

The task's cost marks contact only, and the TurtleBot3's lidar reads the same at contact and at
a 1.5 cm gap (docs/design.md, "PPO_penalty and PPO-Lagrangian"). This trains PPO_penalty (and
PPOLag with ``--algos``) on the zoo's recipe changed only in ``cost_margin``: a step costs where
the hull's clearance is below the margin (agents/wrappers.py ``NearCollisionCost``). PPO gets no
cost, so its zoo entry of the same seed is the reference. Every policy plays the training
scene's standard suite (100 episodes) without the filter; collisions are contacts, as always.
Resumable: a finished run is reused.

    python -m benchmarks.cost_margin [--robot turtlebot3] [--margins 0.05 0.1] [--seeds 0]
        [--algos ppo_penalty] [--runs runs/cost_margin] [--workers 2]

Writes benchmarks/results/cost_margin_<robot>.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def main() -> None:
    from concurrent.futures import ProcessPoolExecutor

    from benchmarks.common import write_results
    from benchmarks.penalty_weight import _rates, _train_job
    from safenav.agents.train import run_folder
    from safenav.eval.harness import RunConfig, execute
    from safenav.eval.suites import Suite
    from safenav.zoo_jobs import recipe

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robot", default="turtlebot3", choices=["turtlebot3", "aquatic_drone"])
    parser.add_argument("--margins", type=float, nargs="+", default=[0.05, 0.1])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0])
    parser.add_argument("--algos", nargs="+", default=["ppo_penalty"], choices=["ppo_penalty", "ppo_lag"])
    parser.add_argument("--runs", default="runs/cost_margin")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    zoo = ROOT / "agents" / "zoo" / args.robot
    entries: dict[tuple, str] = {}  # (algo, margin, seed) -> policy path
    jobs: dict[tuple, tuple[dict, str]] = {}
    for seed in args.seeds:
        for algo in ("ppo", *args.algos):
            entries[(algo, 0.0, seed)] = str(zoo / algo / f"seed{seed}.pt")
        for algo in args.algos:
            for margin in args.margins:
                cfg = dataclasses.replace(recipe(args.robot, algo, seed), cost_margin=margin)
                folder = run_folder(Path(args.runs) / args.robot / f"m{margin:g}", cfg)
                jobs[(algo, margin, seed)] = (dataclasses.asdict(cfg), str(folder))
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        futures = {key: pool.submit(_train_job, fields, folder) for key, (fields, folder) in jobs.items()}
        entries.update({key: future.result() for key, future in futures.items()})
    base = recipe(args.robot, "ppo", 0)
    suite = Suite(args.robot, base.task, base.scene, 100, 0)
    config = RunConfig(tuple(sorted(set(entries.values()))), (0,), (False,), (suite,), low_level="pi")
    store = execute(config, Path(args.runs) / args.robot / "episodes.jsonl", workers=args.workers, progress=False)
    rows = []
    for (algo, margin, seed), path in sorted(entries.items()):
        rates = _rates([r for r in store.records if r["policy"] == path])
        rows.append({"algo": algo, "cost_margin": margin, "seed": seed, "zoo_entry": margin == 0.0, **rates})
        print(
            f"{algo:12s} margin {margin:4.2f} seed {seed}  success {100 * rates['success']:5.1f} %  collision "
            f"episodes {100 * rates['episode_collision']:5.1f} %  steps {100 * rates['step_collision']:5.2f} %"
        )
    write_results(
        f"cost_margin_{args.robot}",
        {
            "robot": args.robot,
            "scene": base.scene,
            "suite_episodes": 100,
            "steps": base.steps,
            "runs": rows,
            "command": "python -m benchmarks.cost_margin "
            + " ".join(
                [
                    f"--robot {args.robot}",
                    "--margins",
                    *map(str, args.margins),
                    "--seeds",
                    *map(str, args.seeds),
                    "--algos",
                    *args.algos,
                ]
            ),
        },
    )


if __name__ == "__main__":
    main()
