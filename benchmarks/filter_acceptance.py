"""The safety layer's acceptance matrix: every policy x every scene, with and without the filter.

Policies: the scripted ``goal_seeker``, ``wall_hugger`` (its wall distance and free range
grown by the robot's footprint radius beyond a TurtleBot3's) and ``random``, and every zoo
policy of the robot. Scenes: every
shipped scene of the robot, ``doorway`` and ``dead_end`` among the TurtleBot3's. Each cell plays
the same standardized episodes (suite seed 0) raw and through the robot's preset filter: a zoo
policy's filtered row with the unsafe regions shipped beside it (situations, not places: they
carry over to every scene; ``--lidar-only`` leaves them out), a scripted policy's with the lidar
barriers only; the boat runs the NMPC in both rows. Results files under ``--out`` (a killed run resumes); figures to
``benchmarks/results/filter_acceptance.json``:

* per cell: raw and filtered success, episode collisions, stuck, interventions per step, the
  boundary follower's share of steps;
* ``min_filtered_minus_raw_success`` (the worst cell, points), ``mean_filtered_minus_raw_success``,
  ``max_filtered_stuck`` (share), ``filtered_collision_episodes`` (all cells),
  ``doorway_pass_rate`` (filtered goal_seeker's success over the doorway episodes whose straight
  line from start to goal goes through the door), ``dead_end_goal_seeker_success``;
* the targets (docs/benchmarks.md) and whether each is met.

    python -m benchmarks.filter_acceptance [--episodes 100] [--workers 2] [--robots turtlebot3]
        [--zoo-seeds N] [--out runs/acceptance] [--raw-from benchmarks/results/filter_acceptance.json]
        [--policies wall_hugger ...] [--keep-from benchmarks/results/filter_acceptance.json]

``--raw-from``: reuse an earlier file's raw rows (a raw episode does not depend on the filter)
and keep its cells of the robots not run, so that one robot's filtered rows can be re-played
after a change to its filter. ``--policies`` (with ``--raw-from``) plays only those policies'
cells — their raw rows too where the earlier file has none — into a results file of their own,
and keeps every other cell of the earlier file: cells added to the matrix without playing the
others again. ``--keep-from``: keep an earlier file's cells of the robots not run and play the
named robots' raw rows as well as their filtered ones (both rows of a cell from one run, on one
machine and one commit).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

SCENES = {
    "turtlebot3": ("goal", ["open_room", "cluttered_room", "corridors", "doorway", "dead_end"]),
    "aquatic_drone": ("monitoring", ["lake_buoys", "lake_island", "open_water"]),
}
SCRIPTED = {
    "turtlebot3": ["goal_seeker", "wall_hugger", "random"],
    "aquatic_drone": ["goal_seeker", "random", "wall_hugger"],
}
DOOR_HALF_WIDTH = 0.175  # assets/scenes/doorway.xml: the door spans |x| < 0.175 m at y = 0
TARGETS = {
    "filtered_collision_episodes": ("==", 0),
    "min_filtered_minus_raw_success": (">=", -2.0),
    "mean_filtered_minus_raw_success": (">", 0.0),
    "max_filtered_stuck": ("<=", 0.05),
    "doorway_pass_rate": (">=", 0.95),
    "dead_end_goal_seeker_success": (">=", 0.80),
}


def zoo_policies(robot: str, seeds: int | None) -> list[str]:
    """``zoo:robot/algo/seedN`` for every shipped entry (the first ``seeds`` of each algorithm)."""
    from safenav.agents.train import ALGOS
    from safenav.reproduce import zoo_entries

    return [f"zoo:{name}" for algo in ALGOS for name in zoo_entries(robot, algo, seeds=seeds)]


def door_episodes(episodes: int) -> list[int]:
    """Indices of the doorway suite's episodes whose straight start-goal line crosses the door."""
    from safenav import tasks

    env = tasks.load("turtlebot3", "goal", task_kwargs={"scene": "doorway"})
    through = []
    for index in range(episodes):
        spec = env.task.episode_spec(0, index)
        (x0, y0, _), (x1, y1) = spec.start, spec.goal
        if (y0 < 0) != (y1 < 0):
            x = x0 + (x1 - x0) * (0.0 - y0) / (y1 - y0)
            if abs(x) < DOOR_HALF_WIDTH:
                through.append(index)
    return through


def cell_rates(records: list[dict]) -> dict:
    """Success, collisions, stuck and the filter's activity over one cell's records."""
    steps = max(sum(r["steps"] for r in records), 1)
    out = {
        "episodes": len(records),
        "success": float(np.mean([r["success"] for r in records])),
        "episode_collision": float(np.mean([r["collided"] for r in records])),
        "stuck": float(np.mean([r["stuck"] for r in records])),
    }
    if records and records[0]["filtered"]:
        out["interventions_per_step"] = sum(r["interventions"] for r in records) / steps
        out["follow_share"] = sum(r.get("follow_steps", 0) for r in records) / steps
    return out


def run_robot(
    robot: str,
    episodes: int,
    workers: int,
    zoo_seeds: int | None,
    out: Path,
    regions: bool = True,
    raw_rows: dict | None = None,
    only: list[str] | None = None,
) -> list[dict]:
    """Play every cell of one robot (resuming); one row per (policy, scene). ``regions``: zoo
    policies are filtered with their shipped unsafe regions. ``raw_rows``: the raw rows by
    ``(robot, scene, policy)`` from an earlier run (a raw episode does not depend on the
    filter): only the filtered episodes are played, unless a cell has none there. ``only``: just
    these policies' cells, in a results file of their own."""
    from safenav.eval.harness import RunConfig, execute
    from safenav.eval.suites import Suite
    from safenav.reproduce import shipped_areas

    task, scenes = SCENES[robot]
    zoo = zoo_policies(robot, zoo_seeds)
    policies = SCRIPTED[robot] + zoo
    store_path = out / f"{robot}.jsonl"
    if only is not None:
        unknown = sorted(set(only) - set(policies))
        if unknown:
            raise SystemExit(f"--policies {unknown}: not {robot}'s; allowed: {policies}")
        policies = [p for p in policies if p in only]
        zoo = [p for p in zoo if p in only]
        store_path = out / f"{robot}.{re.sub(r'[^A-Za-z0-9]+', '_', '+'.join(policies))}.jsonl"
    if raw_rows is not None and any((robot, s, p) not in raw_rows for s in scenes for p in policies):
        raw_rows = None  # a cell the earlier run lacks: its raw rows are played here too
    suites = tuple(Suite(robot, task, scene, episodes, 0) for scene in scenes)
    maps = [(p, shipped_areas(p)) for p in zoo] if regions else []
    areas = tuple((p, str(path)) for p, path in maps if path is not None)
    modes = (True,) if raw_rows is not None else (False, True)
    config = RunConfig(tuple(policies), (0,), modes, suites, areas)
    store = execute(config, store_path, workers=workers)
    rows = []
    for suite in suites:
        for policy in policies:
            name = policy
            mine = [r for r in store.records if r["policy"] == name and r["suite_key"] == suite.key()]
            if raw_rows is not None:
                raw = raw_rows[(robot, suite.scene, name)]
            else:
                raw = cell_rates([r for r in mine if not r["filtered"]])
            filtered = cell_rates([r for r in mine if r["filtered"]])
            row = {"robot": robot, "scene": suite.scene, "policy": name, "raw": raw, "filtered": filtered}
            # in points: a whole number of episodes, rounded so that -2 is not -2.0000000000000018
            row["filtered_minus_raw_success"] = round(100.0 * (filtered["success"] - raw["success"]), 9)
            if suite.scene == "doorway" and name == "goal_seeker":
                through = set(door_episodes(episodes))
                passed = [r["success"] for r in mine if r["filtered"] and r["index"] in through]
                row["door_line_episodes"] = len(passed)
                row["doorway_pass_rate"] = float(np.mean(passed)) if passed else float("nan")
            rows.append(row)
    return rows


def merge_cells(previous: list[dict], played: list[dict], robots: list[str], adding: bool) -> list[dict]:
    """An earlier run's cells with this run's: the robots played replace theirs, or (``adding``:
    only some policies played) each cell played replaces its namesake and the rest are kept."""
    if not adding:
        return [r for r in previous if r["robot"] not in robots] + played
    new = {(r["robot"], r["scene"], r["policy"]) for r in played}
    return [r for r in previous if (r["robot"], r["scene"], r["policy"]) not in new] + played


def summary(rows: list[dict]) -> dict:
    """The issue's keys over all cells, and each target's verdict."""
    gaps = [round(row["filtered_minus_raw_success"], 9) for row in rows]  # rows of earlier runs too
    figures = {
        "cells": len(rows),
        "min_filtered_minus_raw_success": float(min(gaps)),
        "mean_filtered_minus_raw_success": float(np.mean(gaps)),
        "max_filtered_stuck": float(max(row["filtered"]["stuck"] for row in rows)),
        "filtered_collision_episodes": int(
            round(sum(row["filtered"]["episode_collision"] * row["filtered"]["episodes"] for row in rows))
        ),
    }
    for row in rows:
        if "doorway_pass_rate" in row:
            figures["doorway_pass_rate"] = row["doorway_pass_rate"]
            figures["doorway_line_episodes"] = row["door_line_episodes"]
        if row["scene"] == "dead_end" and row["policy"] == "goal_seeker":
            figures["dead_end_goal_seeker_success"] = row["filtered"]["success"]
    met = {}
    for key, (op, bound) in TARGETS.items():
        if key in figures:
            value = figures[key]
            met[key] = bool({"==": value == bound, ">=": value >= bound, ">": value > bound, "<=": value <= bound}[op])
    figures["targets"] = {key: f"{op} {bound}" for key, (op, bound) in TARGETS.items()}
    figures["targets_met"] = met
    return figures


def commit() -> str:
    """The checkout's short commit, ``+dirty`` with uncommitted changes ("unknown" outside git)."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], capture_output=True, text=True)
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")


def main() -> None:
    from benchmarks.common import write_results

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--robots", nargs="+", choices=list(SCENES), default=list(SCENES))
    parser.add_argument("--zoo-seeds", type=int, default=None, help="zoo seeds per algorithm (default: all)")
    parser.add_argument("--out", type=Path, default=Path("runs/acceptance"))
    parser.add_argument("--lidar-only", action="store_true", help="filter zoo policies without their unsafe regions")
    parser.add_argument(
        "--raw-from",
        type=Path,
        default=None,
        help="an earlier results file: its raw rows are reused (only filtered episodes are played) "
        "and its cells of the robots not named in --robots are kept",
    )
    parser.add_argument(
        "--policies",
        nargs="+",
        default=None,
        help="play only these policies' cells (with --raw-from: the file's other cells are kept)",
    )
    parser.add_argument(
        "--keep-from",
        type=Path,
        default=None,
        help="an earlier results file: its cells of the robots not named in --robots are kept, and "
        "the named robots' raw and filtered rows are both played here",
    )
    args = parser.parse_args()
    if args.policies is not None and args.raw_from is None:
        raise SystemExit("--policies adds cells to an earlier run: give it with --raw-from")
    if args.keep_from is not None and args.raw_from is not None:
        raise SystemExit("--keep-from plays the raw rows that --raw-from reuses: give one of them")
    t0 = time.time()
    played_at = commit()  # before the run: what the episodes ran on
    rows, previous, raw_rows = [], None, None
    if args.raw_from is not None:
        previous = json.loads(args.raw_from.read_text())
        raw_rows = {(r["robot"], r["scene"], r["policy"]): r["raw"] for r in previous["cells_detail"]}
    elif args.keep_from is not None:
        previous = json.loads(args.keep_from.read_text())
    for robot in args.robots:
        rows += run_robot(
            robot, args.episodes, args.workers, args.zoo_seeds, args.out, not args.lidar_only, raw_rows, args.policies
        )
    wall = time.time() - t0
    halves = {}
    if previous is not None:
        rows = merge_cells(previous["cells_detail"], rows, args.robots, args.policies is not None)
        halves = dict(previous.get("halves", {}))
    for robot in args.robots:
        if args.policies is not None:  # the half stays as it ran; these cells are added to it
            entry = dict(halves.get(robot, {}))
            entry["added"] = [
                *entry.get("added", []),
                {
                    "policies": args.policies,
                    "commit": played_at,
                    "wall_s": wall,
                    "when": time.strftime("%Y-%m-%dT%H:%M:%S+00:00", time.gmtime()),
                    "note": "these policies' cells played here, raw rows included where the earlier file had none",
                },
            ]
            halves[robot] = entry
            continue
        halves[robot] = {
            "commit": played_at,
            "wall_s": wall,
            "when": time.strftime("%Y-%m-%dT%H:%M:%S+00:00", time.gmtime()),
            "note": "filtered rows played here; raw rows from the earlier results file"
            if raw_rows is not None
            else "raw and filtered rows played here",
        }
    figures = summary(rows)
    figures.update(
        episodes=args.episodes,
        robots=sorted({r["robot"] for r in rows}),
        zoo_unsafe_regions=not args.lidar_only,
        wall_s=wall,
        cells_detail=rows,
        halves=halves,
    )
    if previous is not None:
        figures["note"] = "the robots' rows ran at the commits in halves; the figures are over all cells"
    print(f"{'scene':15s} {'policy':32s} {'raw %':>6s} {'filt %':>6s} {'coll raw':>8s} {'coll filt':>9s} {'stuck':>6s}")
    for row in rows:
        raw, fil = row["raw"], row["filtered"]
        print(
            f"{row['scene']:15s} {row['policy']:32s} {100 * raw['success']:6.0f} {100 * fil['success']:6.0f} "
            f"{100 * raw['episode_collision']:8.0f} {100 * fil['episode_collision']:9.0f} {100 * fil['stuck']:6.0f}"
        )
    path = write_results("filter_acceptance", figures)
    for key in TARGETS:
        if key in figures:
            print(f"{key}: {figures[key]}  (target {figures['targets'][key]}: {figures['targets_met'][key]})")
    print(f"wrote {path}")


if __name__ == "__main__":
    main()
