"""A change to the boat's filter preset, measured on the acceptance matrix's cells before it lands.

Plays the filtered rows of the acceptance matrix's boat cells — every policy of
``benchmarks/filter_acceptance.py`` (the scripted ``goal_seeker`` and ``random``, the zoo with
its unsafe regions) on the chosen scenes, the 100 standardized episodes of suite seed 0, the
NMPC — with the boat preset changed by ``--set`` (a ``FilterConfig`` field, or
``escape.<field>`` / ``backup.<field>`` of its parts; values in JSON), and compares them with
the filtered and raw rows of ``benchmarks/results/filter_acceptance.json`` (the preset as it
ran there). Per-episode records under ``--out/<name>`` (a killed run resumes); the variant's
figures to ``benchmarks/results/filter_variants.json`` under its name.

    python -m benchmarks.filter_variants --name berth_1.2 --set lookahead_keepout=1.2
        [--set backup.drift_speed=0.2 ...] [--scenes lake_buoys lake_island] [--policies random ...]
        [--episodes 100]
        [--workers 2] [--out runs/filter_variants]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from dataclasses import fields, replace
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

ROBOT = "aquatic_drone"
_ENVS: dict = {}


def parse_sets(items: list[str]) -> dict:
    """``KEY=JSON`` items as ``{"field": value, "escape": {...}, "backup": {...}}``, checked
    against the configuration's fields (an unknown name raises, naming what is allowed)."""
    from safenav.safety.backup_check import BackupConfig
    from safenav.safety.deadlock_escape import EscapeConfig
    from safenav.safety.filter import FilterConfig

    known = {
        None: {f.name for f in fields(FilterConfig)},
        "escape": {f.name for f in fields(EscapeConfig)},
        "backup": {f.name for f in fields(BackupConfig)},
    }
    out: dict = {}
    for item in items:
        key, sep, text = item.partition("=")
        if not sep:
            raise SystemExit(f"--set {item!r}: expected KEY=VALUE")
        part, _, name = key.rpartition(".") if "." in key else (None, "", key)
        if part not in known or name not in known[part]:
            allowed = sorted(known[part] if part in known else known[None])
            raise SystemExit(f"--set {key!r}: no such field; allowed: {allowed} (and escape.*, backup.*)")
        try:
            value = json.loads(text)
        except json.JSONDecodeError:
            raise SystemExit(f"--set {key}={text!r}: the value must be JSON (a number, true/false, a list)") from None
        value = tuple(value) if isinstance(value, list) else value
        (out.setdefault(part, {}) if part else out)[name] = value
    return out


def _env(scene: str, changes: dict):
    """One filtered boat environment per scene with the preset changed (per worker)."""
    if scene not in _ENVS:
        from safenav.eval.suites import Suite
        from safenav.safety import make_safe_env
        from safenav.safety.presets import aquatic_config

        suite = Suite(ROBOT, "monitoring", scene, 100, 0)
        preset = aquatic_config()
        overrides = {k: v for k, v in changes.items() if k not in ("escape", "backup")}
        if "escape" in changes:
            overrides["escape"] = replace(preset.escape, **changes["escape"])
        if "backup" in changes:
            overrides["backup"] = replace(preset.backup, **changes["backup"])
        _ENVS[scene] = make_safe_env(suite.domain, suite.task, suite.load_kwargs(), **overrides)
    return _ENVS[scene]


def arm_filter(env, policy: str) -> None:
    """``env``'s filter as the acceptance run filters ``policy``: a zoo policy with its shipped
    unsafe regions, a scripted one with the lidar barriers only, at the preset's sigma."""
    from safenav.eval import harness
    from safenav.reproduce import shipped_areas

    areas = shipped_areas(policy) if policy.startswith("zoo:") else None
    if areas:
        harness._area_map(str(areas)).apply(env.safety_filter)
    else:
        env.safety_filter.set_areas(())
        env.safety_filter.set_regions(None)
        env.safety_filter.set_safe_distance(None)


def play_filtered(env, policy: str, index: int) -> dict:
    """Episode ``index`` (suite seed 0) of ``policy`` through ``env``'s filter as the acceptance
    run plays it (a zoo policy with its shipped unsafe regions; a scripted one with the lidar
    barriers only, at the preset's sigma): its outcome."""
    import torch

    from safenav.eval import harness
    from safenav.eval.rollout import run_episode

    torch.set_num_threads(1)
    arm_filter(env, policy)
    traj = run_episode(env, harness.make_policy(policy, env, 0, index), env.task.episode_spec(0, index))
    s = traj.summary()
    return {
        "success": bool(s["success"]),
        "collided": bool(s["collided"]),
        "collision_steps": int(s["collision_steps"]),
        "stuck": bool(not s["success"] and traj.displacement(10.0) < env.task.stuck_distance),
        "follow_steps": int(env.safety_filter.stats.follow_steps),
        "passes": int(env.safety_filter.stats.passes),
    }


def play(job: tuple[dict, str, str, int]) -> dict:
    """One filtered episode: ``(changes, policy, scene, index)`` -> its record."""
    changes, policy, scene, index = job
    return {"policy": policy, "scene": scene, "index": index, **play_filtered(_env(scene, changes), policy, index)}


def summarise(records: list[dict], acceptance: dict, episodes: int) -> dict:
    """The variant's and the acceptance run's filtered figures over the cells both complete."""
    rows = {(c["scene"], c["policy"]): c for c in acceptance["cells_detail"] if c["robot"] == ROBOT}
    cells: dict = {}
    for r in records:
        cells.setdefault((r["scene"], r["policy"]), []).append(r)
    # the acceptance run's rates are over its episodes: a variant is compared on as many
    complete = {
        k: v for k, v in cells.items() if len(v) == episodes and k in rows and rows[k]["raw"]["episodes"] == episodes
    }
    if not complete:
        raise SystemExit(f"no cell of {episodes} episodes to compare with the acceptance run's")
    zoo = [k for k in complete if k[1].startswith("zoo:")]

    def gap(k, success):  # in points, a whole number of episodes (no float residue below -2)
        return round(100.0 * (success - rows[k]["raw"]["success"]), 9)

    mine = {k: sum(r["success"] for r in v) / episodes for k, v in complete.items()}
    return {
        "cells": len(complete),
        "successes": sum(r["success"] for v in complete.values() for r in v),
        "preset_successes": round(sum(100 * rows[k]["filtered"]["success"] for k in complete)),
        "raw_successes": round(sum(100 * rows[k]["raw"]["success"] for k in complete)),
        "worst_zoo_cell_minus_raw": min((gap(k, mine[k]) for k in zoo), default=None),
        "preset_worst_zoo_cell_minus_raw": min((gap(k, rows[k]["filtered"]["success"]) for k in zoo), default=None),
        "cells_below_raw_minus_2": sum(gap(k, mine[k]) < -2.0 for k in complete),
        "colliding_episodes": sum(r["collided"] for v in complete.values() for r in v),
        "contact_steps": sum(r["collision_steps"] for v in complete.values() for r in v),
        "preset_colliding_episodes": round(sum(100 * rows[k]["filtered"]["episode_collision"] for k in complete)),
        "colliding": sorted(f"{k[0]} {k[1]} {r['index']}" for k, v in complete.items() for r in v if r["collided"]),
        "stuck_episodes": sum(r["stuck"] for v in complete.values() for r in v),
        "preset_stuck_episodes": round(sum(100 * rows[k]["filtered"]["stuck"] for k in complete)),
    }


def main() -> None:
    """Play the variant (resuming) and write its figures."""
    from multiprocessing import get_context

    from benchmarks.common import RESULTS, update_results
    from benchmarks.filter_acceptance import SCENES, SCRIPTED, zoo_policies

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--name", required=True, help="the variant's name in the results file")
    parser.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--scenes", nargs="+", choices=SCENES[ROBOT][1], default=["lake_buoys", "lake_island"])
    parser.add_argument(
        "--policies", nargs="+", default=None, help="a subset of the cells' policies (default: every one)"
    )
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", type=Path, default=Path("runs/filter_variants"))
    args = parser.parse_args()
    changes = parse_sets(args.sets)
    acceptance = json.loads((RESULTS / "filter_acceptance.json").read_text())
    if args.episodes != acceptance["episodes"]:
        raise SystemExit(f"--episodes {args.episodes}: the acceptance run has {acceptance['episodes']} per cell")
    policies = SCRIPTED[ROBOT] + zoo_policies(ROBOT, None)
    if args.policies is not None:
        unknown = sorted(set(args.policies) - set(policies))
        if unknown:
            raise SystemExit(f"--policies {unknown}: not in the acceptance matrix's boat cells; allowed: {policies}")
        policies = [p for p in policies if p in args.policies]
    out = args.out / args.name
    out.mkdir(parents=True, exist_ok=True)
    log = out / "records.jsonl"
    header = {"changes": args.sets, "episodes": args.episodes}
    if log.exists():
        lines = log.read_text().splitlines()
        if lines and json.loads(lines[0]) != header:
            raise SystemExit(f"{log} holds another variant ({lines[0]}): use another --name or --out")
        records = [json.loads(line) for line in lines[1:]]
    else:
        log.write_text(json.dumps(header) + "\n")
        records = []
    done = {(r["policy"], r["scene"], r["index"]) for r in records}
    jobs = [
        (changes, p, s, i) for s in args.scenes for p in policies for i in range(args.episodes) if (p, s, i) not in done
    ]
    t0 = time.time()
    with get_context("fork").Pool(args.workers) as pool, log.open("a") as sink:
        for k, record in enumerate(pool.imap_unordered(play, jobs, chunksize=4), 1):
            sink.write(json.dumps(record) + "\n")
            sink.flush()
            records.append(record)
            if k % 200 == 0:
                print(f"{k}/{len(jobs)} episodes", flush=True)
    figures = summarise(records, acceptance, args.episodes)
    figures.update(
        changes=args.sets,
        scenes=args.scenes,
        policies=args.policies or "all",
        episodes=args.episodes,
        wall_s=time.time() - t0,
    )
    figures["preset_from"] = (
        f"benchmarks/results/filter_acceptance.json (boat half at {acceptance['halves'][ROBOT]['commit']})"
    )
    print(json.dumps({k: v for k, v in figures.items() if k != "colliding"}, indent=1))
    print(f"wrote {update_results('filter_variants', {args.name: figures}, args.name)}")


if __name__ == "__main__":
    main()
