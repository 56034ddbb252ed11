"""Issue-6 learnability check: one seed of each algorithm per robot, then the standard suite.

Trains (or resumes, or reuses finished runs in ``--runs``) PPO, PPO_penalty and PPO-Lagrangian
on ``turtlebot3/goal:open_room`` and ``aquatic_drone/monitoring:lake_buoys``, evaluates every
final policy file without the filter on the 100 standardized episodes of its suite, and writes
``agents/learnability/curves.png`` and ``results.json`` (steps, wall time, success and
collision rates) for agents/README.md.

    python -m benchmarks.learnability [--runs runs/train] [--tb3-steps 400000] [--boat-steps 300000]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

ROBOTS = {
    "turtlebot3": ("turtlebot3", "goal", "open_room"),
    "aquatic_drone": ("aquatic_drone", "monitoring", "lake_buoys"),
}
ALGOS = ("ppo", "ppo_penalty", "ppo_lag")
OUT = Path(__file__).resolve().parent.parent / "agents" / "learnability"


def run_dir(runs: Path, domain: str, scene: str, algo: str, seed: int = 0) -> Path:
    """The folder ``safenav train`` uses for this run."""
    from safenav.agents.train import TrainConfig, run_folder

    return run_folder(runs, TrainConfig(domain=domain, scene=scene, algo=algo, seed=seed))


def read_log(folder: Path) -> list[dict]:
    """SB3's CSV log of every training segment (a resumed run has several), empty fields dropped."""
    rows = []
    for path in sorted((folder / "logs").glob("progress_*.csv")) + [folder / "logs" / "progress.csv"]:
        if path.exists():
            with open(path) as f:
                rows += [{k: float(v) for k, v in row.items() if v not in ("", None)} for row in csv.DictReader(f)]
    return rows


def main() -> None:
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from safenav.agents.train import TrainConfig, train
    from safenav.eval.harness import RunConfig, execute
    from safenav.eval.suites import Suite

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", default="runs/train")
    parser.add_argument("--tb3-steps", type=int, default=400_000)
    parser.add_argument("--boat-steps", type=int, default=300_000)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    args = parser.parse_args()
    runs = Path(args.runs)
    OUT.mkdir(parents=True, exist_ok=True)
    results = []
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    for ax, (robot, (domain, task, scene)) in zip(axes, ROBOTS.items(), strict=True):
        steps = args.tb3_steps if robot == "turtlebot3" else args.boat_steps
        policies = []
        for algo in ALGOS:
            folder = run_dir(runs, domain, scene, algo)
            cfg = TrainConfig(domain=domain, task=task, scene=scene, algo=algo, seed=0, steps=steps)
            policy = train(cfg, folder)  # resumes, or returns at once when the run is complete
            log = read_log(folder)
            ax.plot([r["time/total_timesteps"] for r in log], [r.get("rollout/ep_rew_mean") for r in log], label=algo)
            policies.append((algo, str(policy), log[-1].get("time/time_elapsed")))
        config = RunConfig(tuple(p for _, p, _ in policies), (0,), (False,), (Suite(domain, task, scene, 100),))
        store = execute(config, runs / f"eval_{robot}.jsonl", workers=args.workers, progress=False)
        for algo, path, wall in policies:
            mine = [r for r in store.records if r["policy"] == path]
            results.append(
                {
                    "robot": robot,
                    "scene": scene,
                    "algo": algo,
                    "steps": steps,
                    "wall_s_last_segment": wall,
                    "success_rate": sum(r["success"] for r in mine) / len(mine),
                    "episode_collision_rate": sum(r["collided"] for r in mine) / len(mine),
                    "step_collision_rate": sum(r["collision_steps"] for r in mine) / sum(r["steps"] for r in mine),
                    "episodes": len(mine),
                }
            )
        ax.set_title(f"{domain}/{task}:{scene}", fontsize=9)
        ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(lambda x, _: f"{x / 1000:.0f}k"))
        ax.set_xlabel("environment steps")
        ax.set_ylabel("mean episode return (training)")
        ax.legend(fontsize=8)
    fig.savefig(OUT / "curves.png", dpi=110, bbox_inches="tight")
    (OUT / "results.json").write_text(json.dumps(results, indent=2))
    for r in results:
        print(
            f"{r['robot']:14s} {r['algo']:12s} steps {r['steps']:7d}  success {100 * r['success_rate']:5.1f} %  "
            f"collision {100 * r['episode_collision_rate']:5.1f} %"
        )
    print(f"wrote {OUT / 'curves.png'} and {OUT / 'results.json'}")


if __name__ == "__main__":
    main()
