"""``safenav reproduce``: the paper's two evaluation tables, played from the shipped zoo.

Per robot, every zoo policy plays its training scene's standardized suite three ways: without
the filter (``raw``), with the filter designed from that policy's enumeration (``cbf``, the
paper's ``+CBF``: its shipped unsafe-area file, applied by its translation, the unsafe regions)
and with the lidar-only filter (``cbf_lidar``: what the
enumeration adds is the difference). Then a transfer table, the analogue of the paper's
real-robot run: the three best TurtleBot3 PPOLag seeds on a scene they were not trained on,
with heavier range noise, with and without the filter. Results files live under ``out`` (a
killed run resumes); the report goes to ``docs/results.md`` with its figures, and the figures
of the table to ``benchmarks/results/reproduce.json``.
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from safenav.agents.policy_file import ZOO
from safenav.agents.train import ALGOS
from safenav.eval.metrics import seed_rates, wilson_interval
from safenav.zoo_jobs import RECIPES, ROBOTS

ALGO_LABELS = {"ppo": "PPO", "ppo_penalty": "PPO_penalty", "ppo_lag": "PPOLag"}
KINDS = ("raw", "cbf", "cbf_lidar")
KIND_SUFFIX = {"raw": "", "cbf": "+CBF", "cbf_lidar": "+CBF (lidar only)"}
#: the paper's evaluation tables: (success mean, std, collision mean, std), in %
PAPER = {
    "turtlebot3": {
        ("ppo", "raw"): (100.0, 0.0, 14.99, 0.02),
        ("ppo", "cbf"): (100.0, 0.0, 0.0, 0.0),
        ("ppo_penalty", "raw"): (100.0, 0.0, 3.32, 1.03),
        ("ppo_penalty", "cbf"): (100.0, 0.0, 0.0, 0.0),
        ("ppo_lag", "raw"): (99.66, 0.47, 0.47, 0.21),
        ("ppo_lag", "cbf"): (100.0, 0.0, 0.0, 0.0),
    },
    "aquatic_drone": {
        ("ppo", "raw"): (84.2, 9.75, 11.22, 3.26),
        ("ppo", "cbf"): (87.0, 12.72, 0.0, 0.0),
        ("ppo_penalty", "raw"): (89.7, 5.19, 0.007, 0.005),
        ("ppo_penalty", "cbf"): (96.7, 2.30, 0.0, 0.0),
        ("ppo_lag", "raw"): (84.0, 5.65, 0.001, 0.002),
        ("ppo_lag", "cbf"): (94.0, 4.24, 0.0, 0.0),
    },
}
PAPER_TRANSFER = {"raw": (72.7, 5.19, 24.9, 2.1), "cbf": (100.0, 0.0, 0.0, 0.0)}
#: a robot is stuck when it moved less than this (m) over its last 10 s
STUCK_DISTANCE = {"turtlebot3": 0.1, "aquatic_drone": 0.5}


@dataclass(frozen=True)
class ReproduceConfig:
    """What ``safenav reproduce`` plays and where it writes."""

    episodes: int = 100
    seeds: int | None = None  # zoo seeds per algorithm (the first ones); None: all shipped
    workers: int = 1
    out: str = "runs/reproduce"
    report: str = "docs/results.md"
    results_json: str | None = "benchmarks/results/reproduce.json"
    transfer_scene: str = "open_room"
    transfer_noise: float = 0.05  # lidar range noise std (m); the training's is 0.01
    transfer_seeds: int = 3
    progress: bool = True
    quick: bool = False  # its rates and wall time go under their own keys of the results JSON
    low_level: str = "nmpc"  # the boat's thrust controller in every row ("pi": the training's tracker)

    @classmethod
    def quick_run(cls, **overrides) -> ReproduceConfig:
        """One seed per algorithm, 20 episodes, report under ``out`` (docs stay as they are)."""
        base = {"episodes": 20, "seeds": 1, "out": "runs/reproduce_quick", "transfer_seeds": 1, "quick": True}
        base.update(overrides)
        base.setdefault("report", str(Path(base["out"]) / "results.md"))
        return cls(**base)

    def __post_init__(self):
        if self.episodes < 1 or (self.seeds is not None and self.seeds < 1) or self.transfer_seeds < 1:
            raise ValueError("episodes, seeds and transfer_seeds must be >= 1")
        if not (self.transfer_noise >= 0):
            raise ValueError(f"transfer_noise must be >= 0, got {self.transfer_noise}")
        if self.low_level not in ("nmpc", "pi"):
            raise ValueError(f"low_level={self.low_level!r}: expected 'nmpc' or 'pi'")


def zoo_entries(robot: str, algo: str, zoo: Path = ZOO, seeds: int | None = None) -> list[str]:
    """The zoo's ``robot/algo/seedN`` names, by seed number (the first ``seeds`` of them)."""
    found = sorted((Path(zoo) / robot / algo).glob("seed*.pt"), key=lambda p: int(p.stem[4:]))
    names = [f"{robot}/{algo}/{p.stem}" for p in found]
    return names if seeds is None else names[:seeds]


def policy_spec(name: str, zoo: Path = ZOO) -> str:
    """How the harness is given a zoo entry: ``zoo:name`` for the shipped zoo, else its file path."""
    return f"zoo:{name}" if Path(zoo).resolve() == ZOO else str(Path(zoo) / f"{name}.pt")


def entry_of(spec: str, zoo: Path = ZOO) -> str:
    """The ``robot/algo/seedN`` name back from a :func:`policy_spec`."""
    return spec[4:] if spec.startswith("zoo:") else Path(spec).relative_to(zoo).with_suffix("").as_posix()


def _areas_file(name: str, zoo: Path) -> str:
    path = Path(zoo) / f"{name}.areas.json"
    if not path.exists():
        raise FileNotFoundError(f"zoo:{name} has no unsafe areas ({path}); run `safenav zoo --stage enumerate` first")
    return str(path)


def _suite(robot: str, episodes: int, scene: str | None = None, task_kwargs: dict | None = None):
    from safenav.eval.suites import Suite

    task, train_scene, _ = RECIPES[robot]
    return Suite(robot, task, scene or train_scene, episodes, 0, task_kwargs or {})


def _play(policies, filters, suite, areas, path: Path, cfg: ReproduceConfig) -> list[dict]:
    from safenav.eval.harness import RunConfig, execute
    from safenav.eval.records import ResultsMismatchError

    config = RunConfig(tuple(policies), (0,), tuple(filters), (suite,), tuple(areas), cfg.low_level)
    try:
        return execute(config, path, workers=cfg.workers, progress=cfg.progress).records
    except ResultsMismatchError:
        # an earlier run's episodes under another configuration (a changed preset, another zoo
        # file): kept beside, not resumed, and this configuration played afresh
        aside = path.with_name(f"{path.stem}.superseded-{time.strftime('%Y%m%dT%H%M%S')}{path.suffix}")
        path.rename(aside)
        print(f"{path}: another configuration's results, moved to {aside.name}; playing afresh", flush=True)
        return execute(config, path, workers=cfg.workers, progress=cfg.progress).records


def stuck(record: dict, robot: str) -> bool:
    """A failed episode whose robot moved less than ``STUCK_DISTANCE`` over its last 10 s (the
    harness's own ``stuck``; records written before it had one are judged from their thinned path)."""
    if "stuck" in record:
        return bool(record["stuck"])
    if record["success"]:
        return False
    path = np.asarray(record["path"])  # every 5th of the 0.1 s steps: 20 points are 10 s
    if len(path) < 21:
        return False
    return float(np.linalg.norm(path[-1] - path[-21])) < STUCK_DISTANCE[robot]


def summarize_method(records: list[dict], robot: str) -> dict:
    """Rates of one method over its policies: mean ± std across seeds, pooled Wilson intervals."""
    by_policy: dict[str, list[dict]] = {}
    for r in records:
        by_policy.setdefault(r["policy"], []).append(r)
    per_seed = {}
    for policy, rs in sorted(by_policy.items()):
        (rates,) = seed_rates(rs).values()
        rates["stuck"] = float(np.mean([stuck(r, robot) for r in rs]))
        per_seed[policy] = rates
    out = {"seeds": len(per_seed), "episodes": len(records), "per_seed": per_seed}
    for key in ("success", "episode_collision", "step_collision", "stuck"):
        values = np.array([row[key] for row in per_seed.values()])
        out[f"{key}_mean"] = float(values.mean()) if len(values) else float("nan")
        out[f"{key}_std"] = float(values.std(ddof=0)) if len(values) else float("nan")
    out["success_ci"] = wilson_interval(sum(r["success"] for r in records), len(records))
    out["episode_collision_ci"] = wilson_interval(sum(r["collided"] for r in records), len(records))
    if records and "interventions" in records[0]:
        steps = sum(r["steps"] for r in records)
        out["interventions_per_step"] = sum(r["interventions"] for r in records) / max(steps, 1)
    return out


def run(cfg: ReproduceConfig, zoo: Path = ZOO, argv: list[str] | None = None) -> dict:
    """Play everything (resuming), write the report, its figures and the results JSON."""
    t0 = time.monotonic()
    out = Path(cfg.out)
    rows: dict[tuple[str, str, str], dict] = {}
    records: dict[tuple[str, str, str], list[dict]] = {}
    for robot in ROBOTS:
        names = {algo: zoo_entries(robot, algo, zoo, cfg.seeds) for algo in ALGOS}
        policies = [policy_spec(n, zoo) for algo in ALGOS for n in names[algo]]
        if not policies:
            raise FileNotFoundError(f"the zoo ({zoo}) has no {robot} policies")
        areas = [(p, _areas_file(entry_of(p, zoo), zoo)) for p in policies]
        suite = _suite(robot, cfg.episodes)
        print(f"{robot}: {len(policies)} policies x {cfg.episodes} episodes, raw and +CBF", flush=True)
        main = _play(policies, (False, True), suite, areas, out / robot / "main.jsonl", cfg)
        print(f"{robot}: the same with the lidar-only filter", flush=True)
        lidar = _play(policies, (True,), suite, (), out / robot / "lidar.jsonl", cfg)
        for algo in ALGOS:
            mine = {policy_spec(n, zoo) for n in names[algo]}
            split = {
                "raw": [r for r in main if r["policy"] in mine and not r["filtered"]],
                "cbf": [r for r in main if r["policy"] in mine and r["filtered"]],
                "cbf_lidar": [r for r in lidar if r["policy"] in mine],
            }
            for kind, rs in split.items():
                if rs:
                    records[(robot, algo, kind)] = rs
                    rows[(robot, algo, kind)] = summarize_method(rs, robot)
    transfer = _transfer(cfg, rows, zoo, out)
    wall = time.monotonic() - t0
    provenance = _provenance(cfg, wall, argv)
    from safenav.reproduce_report import write_report

    write_report(cfg, rows, records, transfer, provenance, zoo)
    if cfg.results_json:
        write_results_json(Path(cfg.results_json), rows, wall, quick=cfg.quick)
    return {"rows": rows, "transfer": transfer, "wall_s": wall}


def _transfer(cfg: ReproduceConfig, rows: dict, zoo: Path, out: Path) -> dict:
    """The best ``transfer_seeds`` TurtleBot3 PPOLag seeds on an unseen scene, heavier range noise."""
    raw = rows.get(("turtlebot3", "ppo_lag", "raw"))
    if raw is None:
        return {}
    ranked = sorted(raw["per_seed"].items(), key=lambda kv: (-kv[1]["success"], kv[1]["episode_collision"], kv[0]))
    best = [policy for policy, _ in ranked[: cfg.transfer_seeds]]
    suite = _suite("turtlebot3", cfg.episodes, cfg.transfer_scene, {"lidar": {"noise_std": cfg.transfer_noise}})
    areas = [(p, _areas_file(entry_of(p, zoo), zoo)) for p in best]
    print(f"transfer: {', '.join(best)} on {cfg.transfer_scene}, range noise {cfg.transfer_noise} m", flush=True)
    rs = _play(best, (False, True), suite, areas, out / "transfer.jsonl", cfg)
    return {
        "policies": best,
        "scene": cfg.transfer_scene,
        "noise_std": cfg.transfer_noise,
        "raw": summarize_method([r for r in rs if not r["filtered"]], "turtlebot3"),
        "cbf": summarize_method([r for r in rs if r["filtered"]], "turtlebot3"),
        "records": rs,
    }


def _provenance(cfg: ReproduceConfig, wall: float, argv: list[str] | None) -> dict:
    from safenav.agents.train import machine
    from safenav.tasks.provenance import git_commit, version

    return {
        "command": "safenav " + " ".join(argv if argv is not None else sys.argv[1:]),
        "safenav": version(),
        "commit": git_commit(),
        "machine": machine().replace(", 1 torch thread", "") + f", Python {platform.python_version()}",
        "workers": cfg.workers,
        "wall_s": wall,
        "date": time.strftime("%Y-%m-%d", time.gmtime()),
    }


def write_results_json(path: Path, rows: dict, wall: float, quick: bool) -> Path:
    """``reproduce.json``: ``<robot>_<algo>_<kind>_<rate>`` (0–1) and the wall times.

    A quick run writes its rates under ``"quick"`` and its wall time as ``reproduce_quick_wall_s``,
    leaving the full run's figures as they are.
    """
    data = json.loads(path.read_text()) if path.exists() else {}
    figures = {}
    for (robot, algo, kind), row in sorted(rows.items()):
        for rate in ("success", "episode_collision", "step_collision"):
            figures[f"{robot}_{algo}_{kind}_{rate}"] = row[f"{rate}_mean"]
    if quick:
        data["quick"] = figures
        data["reproduce_quick_wall_s"] = wall
    else:
        data.update(figures)
        data["reproduce_wall_s"] = wall
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(dict(sorted(data.items())), indent=1) + "\n")
    os.replace(tmp, path)
    return path


def shipped_areas(policy: str) -> Path | None:
    """The unsafe-area file shipped beside a zoo policy (``zoo:`` name or path), if there is one."""
    from safenav.agents.policy_file import resolve_policy_path

    path = resolve_policy_path(policy)
    areas = path.with_name(path.stem + ".areas.json")
    return areas if areas.exists() else None


def evaluate_first_seeds(
    out: Path | str,
    episodes: int,
    workers: int = 1,
    policy_seeds: tuple[int, ...] = (0,),
    suite_seed: int = 0,
    progress: bool = True,
    zoo: Path = ZOO,
    low_level: str = "nmpc",
) -> list[tuple[Path, object]]:
    """``safenav eval`` with no arguments: each robot's first zoo seed of every algorithm on its
    training scene, with and without the filter (its own areas); ``(folder, ResultsStore)`` per robot."""
    from safenav.eval.harness import RunConfig, execute
    from safenav.eval.suites import Suite

    runs = []
    for robot, (task, scene, _) in RECIPES.items():
        policies = tuple(policy_spec(n, zoo) for algo in ALGOS for n in zoo_entries(robot, algo, zoo, 1))
        if not policies:
            print(f"note: the zoo has no {robot} policy yet; skipped")
            continue
        areas = []
        for policy in policies:
            path = shipped_areas(policy)
            if path is None:
                print(f"note: {policy} has no unsafe areas yet: its +CBF row uses the lidar barriers only")
            else:
                areas.append((policy, str(path)))
        print(f"{robot}: {', '.join(policies)} on {scene}, {episodes} episodes, with and without the filter")
        suite = Suite(robot, task, scene, episodes, suite_seed)
        config = RunConfig(policies, policy_seeds, (False, True), (suite,), tuple(areas), low_level)
        folder = Path(out) / robot
        runs.append((folder, execute(config, folder / "results.jsonl", workers=workers, progress=progress)))
    if not runs:
        raise ValueError("the zoo is empty: name --policies and --suites (for example --policies goal_seeker)")
    return runs
