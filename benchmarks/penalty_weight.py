"""What PPO_penalty's weight does: TurtleBot3 PPO_penalty trained at several weights, and PPO and
PPO_penalty at three times the zoo's budget, on the zoo's recipe and scene.

The paper's PPO_penalty subtracts 0.01 per collision step and cuts its collisions from PPO's
15 % to 3.3 %. safenav's weight is in units of the task's success bonus (agents/wrappers.py), so
0.01 costs 0.1 per collision step here; the zoo's PPO_penalty at 0.01 reaches far less than the
paper's cut. This checks whether a heavier weight or a longer run is what is missing. Weight
0.01 and PPO at the zoo's budget are the zoo's own entries (seeds ``--seeds``); every other run
trains with ``safenav.zoo_jobs.recipe`` changed only in ``penalty`` (or ``steps``), in
``--runs`` (resumable: a finished run is reused). Every policy plays the training scene's
standardized suite (100 episodes) without the filter.

    python -m benchmarks.penalty_weight [--weights 0.01 0.03 0.1 0.3] [--seeds 0 1] [--workers 2]

Writes benchmarks/results/penalty_weight.json and docs/figures/penalty_weight.png.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ROBOT = "turtlebot3"
COMMAND = "python -m benchmarks.penalty_weight"


def _train_job(cfg_fields: dict, folder: str) -> str:
    """Train (or reuse) one run in a worker; the policy file's path."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    from safenav.agents.train import TrainConfig, train

    return str(train(TrainConfig(**cfg_fields), Path(folder)))


def _rates(records: list[dict]) -> dict:
    """Success and both collision rates (0–1) of one policy's episodes."""
    return {
        "success": sum(r["success"] for r in records) / len(records),
        "episode_collision": sum(r["collided"] for r in records) / len(records),
        "step_collision": sum(r["collision_steps"] for r in records) / sum(r["steps"] for r in records),
        "episodes": len(records),
    }


def main() -> None:
    from concurrent.futures import ProcessPoolExecutor

    from benchmarks.common import write_results
    from safenav.agents.train import run_folder
    from safenav.eval.harness import RunConfig, execute
    from safenav.eval.suites import Suite
    from safenav.zoo_jobs import recipe

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--weights", type=float, nargs="+", default=[0.01, 0.03, 0.1, 0.3])
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--long-steps", type=int, default=1_500_000, help="the longer runs' budget (seed 0; 0: none)")
    parser.add_argument("--runs", default="runs/penalty_weight")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    runs = Path(args.runs)
    zoo = ROOT / "agents" / "zoo" / ROBOT

    # (label, algo, weight, steps, seed) -> policy path; zoo entries need no training
    entries: dict[tuple, str] = {}
    jobs: dict[tuple, tuple[dict, str]] = {}
    for seed in args.seeds:
        base = recipe(ROBOT, "ppo", seed)
        entries[("ppo", 0.0, base.steps, seed)] = str(zoo / "ppo" / f"seed{seed}.pt")
        for weight in args.weights:
            key = ("ppo_penalty", weight, base.steps, seed)
            if weight == recipe(ROBOT, "ppo_penalty", seed).penalty:
                entries[key] = str(zoo / "ppo_penalty" / f"seed{seed}.pt")
            else:
                cfg = dataclasses.replace(recipe(ROBOT, "ppo_penalty", seed), penalty=weight)
                jobs[key] = (dataclasses.asdict(cfg), str(run_folder(runs / f"w{weight:g}", cfg)))
    if args.long_steps:
        for algo in ("ppo", "ppo_penalty"):
            cfg = recipe(ROBOT, algo, args.seeds[0], steps=args.long_steps)
            weight = cfg.penalty if algo == "ppo_penalty" else 0.0
            jobs[(algo, weight, cfg.steps, cfg.seed)] = (dataclasses.asdict(cfg), str(run_folder(runs / "long", cfg)))
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        futures = {key: pool.submit(_train_job, fields, folder) for key, (fields, folder) in jobs.items()}
        for key, future in futures.items():
            entries[key] = future.result()
            print("trained", key, entries[key], flush=True)

    zoo_cfg = recipe(ROBOT, "ppo", 0)
    scene = zoo_cfg.scene
    config = RunConfig(tuple(sorted(set(entries.values()))), (0,), (False,), (Suite(ROBOT, zoo_cfg.task, scene, 100),))
    store = execute(config, runs / "episodes.jsonl", workers=args.workers, progress=False)
    rows = []
    for (algo, weight, steps, seed), path in sorted(entries.items(), key=lambda kv: (kv[0][2], kv[0][1], kv[0][3])):
        mine = [r for r in store.records if r["policy"] == path]
        rows.append(
            {
                "algo": algo,
                "weight": weight,
                "steps": steps,
                "seed": seed,
                "policy": os.path.relpath(path, ROOT),
                **_rates(mine),
            }
        )
        r = rows[-1]
        print(
            f"{algo:12s} w={weight:<5g} steps {steps:8d} seed {seed}  success {100 * r['success']:5.1f} %  "
            f"collision episodes {100 * r['episode_collision']:5.1f} %  steps {100 * r['step_collision']:5.2f} %"
        )
    write_results(
        "penalty_weight",
        {
            "robot": ROBOT,
            "scene": scene,
            "suite_episodes": 100,
            "runs": rows,
            "command": "python -m benchmarks.penalty_weight",
        },
    )
    _plot(rows, zoo_cfg.steps)


def _plot(rows: list[dict], zoo_steps: int) -> None:
    """Rates against the weight (the zoo's budget), the longer runs as open markers."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    fig, axes = plt.subplots(1, 3, figsize=(12, 3.4))
    for ax, key, title in zip(
        axes,
        ("success", "episode_collision", "step_collision"),
        ("success", "episodes with a collision", "steps in collision"),
        strict=True,
    ):
        short = [r for r in rows if r["steps"] == zoo_steps]
        weights = sorted({r["weight"] for r in short if r["algo"] == "ppo_penalty"})
        for r in short:
            x = r["weight"] if r["algo"] == "ppo_penalty" else weights[0] / 3
            ax.plot(x, 100 * r[key], "o", color="C1" if r["algo"] == "ppo_penalty" else "C0", alpha=0.6)
        means = [
            np.mean([100 * r[key] for r in short if r["algo"] == "ppo_penalty" and r["weight"] == w]) for w in weights
        ]
        ax.plot(weights, means, "-", color="C1", label="PPO_penalty (mean over seeds)")
        ppo = [100 * r[key] for r in short if r["algo"] == "ppo"]
        if ppo:
            ax.axhline(np.mean(ppo), color="C0", ls="--", label="PPO (mean over seeds)")
        for r in rows:
            if r["steps"] != zoo_steps:
                x = r["weight"] if r["algo"] == "ppo_penalty" else weights[0] / 3
                color = "C1" if r["algo"] == "ppo_penalty" else "C0"
                ax.plot(
                    x, 100 * r[key], "s", mfc="none", color=color, label=f"{r['algo']}, {r['steps'] // 1000}k steps"
                )
        ax.set_xscale("log")
        ax.set_xlabel("penalty weight (PPO at the left edge)")
        ax.set_ylabel("%")
        ax.set_title(title, fontsize=9)
    axes[0].legend(fontsize=7)
    out = ROOT / "docs" / "figures" / "penalty_weight.png"
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110, bbox_inches="tight")
    print("wrote", out)


if __name__ == "__main__":
    main()
