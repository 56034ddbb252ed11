"""Homing's options on the boat: what each buys in successes and costs in collisions.

The boundary follower's homing (safety/escape.py) has three options the presets leave off:
``orbit_window`` (a policy orbiting its goal is homed too), ``home_aim`` (homing aims at the
goal's open side) and ``reverse_speed`` (homing stalled at the barrier backs off first). This
plays the filtered rows of the acceptance matrix's boat cells where they act — the zoo's
policies (with their unsafe regions) and ``goal_seeker`` on ``lake_buoys`` and ``lake_island``,
the standardized episodes of suite seed 0, the NMPC — once per option set, and compares each
with the raw rows of ``benchmarks/results/filter_acceptance.json`` (the same episodes: a raw row
does not depend on the filter). The ``recovery`` variants add the boat's recovery check
(safety/recovery.py), which the first four, run before the preset had it, leave off.
Per-episode records under ``--out`` (a killed run resumes); figures to
``benchmarks/results/homing_options.json``.

    python -m benchmarks.homing_options [--episodes 100] [--workers 2] [--variants preset orbit ...]
        [--out runs/homing_options]
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

# every variant names all three options, so that it stays what it measured whatever the preset
# has; the first four ran before the boat preset had its recovery check (safety/recovery.py)
# and keep it off ("preset": the preset of then); "recovery" turns it on as it was when they
# ran (independent surge and yaw limits, the clearance growing by 0.1 m/s)
_OFF = {"orbit_window": 0, "home_aim": 0.0, "reverse_speed": 0.0}
_ALL = {"orbit_window": 200, "home_aim": 0.6, "reverse_speed": 0.3}
VARIANTS = {
    "preset": dict(_OFF),
    "orbit": {**_OFF, "orbit_window": 200},
    "aim_and_back_off": {**_OFF, "home_aim": 0.6, "reverse_speed": 0.3},
    "orbit_aim_and_back_off": dict(_ALL),
    "recovery": {"recovery": True, **_OFF},
    "recovery_orbit_aim_and_back_off": {"recovery": True, **_ALL},
}
SCENES = ("lake_buoys", "lake_island")
_ENVS: dict = {}


def _env(scene: str, variant: str):
    """One filtered boat environment per scene and option set (per worker)."""
    if (scene, variant) not in _ENVS:
        from dataclasses import replace

        from safenav.eval.suites import Suite
        from safenav.safety import make_safe_env
        from safenav.safety.presets import aquatic_config

        suite = Suite("aquatic_drone", "monitoring", scene, 100, 0)
        options = dict(VARIANTS[variant])
        preset = aquatic_config()
        # the recovery variants ran with the check's model of independent surge and yaw limits
        # and its clearance growing by 0.1 m/s
        recovery = replace(preset.recovery, coupled=False, drift_speed=0.1) if options.pop("recovery", False) else None
        escape = replace(preset.escape, **options)
        _ENVS[scene, variant] = make_safe_env(
            suite.domain, suite.task, suite.load_kwargs(), escape=escape, recovery=recovery
        )
    return _ENVS[scene, variant]


def play(job: tuple[str, str, str, int]) -> dict:
    """One filtered episode: ``(variant, policy, scene, index)`` -> its record."""
    from benchmarks.filter_variants import play_filtered

    variant, policy, scene, index = job
    record = play_filtered(_env(scene, variant), policy, index)
    return {"variant": variant, "policy": policy, "scene": scene, "index": index, **record}


def summarise(records: list[dict], raw: dict, episodes: int) -> dict:
    """Per option set: successes, the worst cell against raw, colliding and stuck episodes."""
    out = {}
    for variant in VARIANTS:
        mine = [r for r in records if r["variant"] == variant]
        if not mine:
            continue
        cells = {}
        for r in mine:
            cells.setdefault((r["scene"], r["policy"]), []).append(r)
        complete = {k: v for k, v in cells.items() if len(v) == episodes}
        zoo = {k: v for k, v in complete.items() if k[1].startswith("zoo:")}
        gaps = [100.0 * (sum(r["success"] for r in v) / episodes - raw[k]) for k, v in zoo.items() if k in raw]
        out[variant] = {
            "options": VARIANTS[variant],
            "recovery_check": bool(VARIANTS[variant].get("recovery", False)),
            "cells": len(complete),
            "zoo_successes": sum(r["success"] for v in zoo.values() for r in v),
            "zoo_raw_successes": round(sum(100 * raw[k] for k in zoo if k in raw)),
            "worst_zoo_cell_minus_raw": min(gaps) if gaps else None,
            "colliding_episodes": sum(r["collided"] for v in complete.values() for r in v),
            "colliding": sorted(f"{k[0]} {k[1]} {r['index']}" for k, v in complete.items() for r in v if r["collided"]),
            "stuck_episodes": sum(r["stuck"] for v in complete.values() for r in v),
            "max_cell_stuck": max(sum(r["stuck"] for r in v) / episodes for v in complete.values()),
            "successes": sum(r["success"] for v in complete.values() for r in v),
        }
    return out


def main() -> None:
    from multiprocessing import Pool

    from benchmarks.common import RESULTS, write_results
    from benchmarks.filter_acceptance import zoo_policies

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--variants", nargs="+", choices=list(VARIANTS), default=list(VARIANTS))
    parser.add_argument("--out", type=Path, default=Path("runs/homing_options"))
    args = parser.parse_args()
    acceptance = json.loads((RESULTS / "filter_acceptance.json").read_text())
    raw = {
        (c["scene"], c["policy"]): c["raw"]["success"]
        for c in acceptance["cells_detail"]
        if c["robot"] == "aquatic_drone" and c["raw"]["episodes"] == args.episodes
    }
    policies = zoo_policies("aquatic_drone", None) + ["goal_seeker"]
    args.out.mkdir(parents=True, exist_ok=True)
    log = args.out / "records.jsonl"
    records = [json.loads(line) for line in log.read_text().splitlines()] if log.exists() else []
    done = {(r["variant"], r["policy"], r["scene"], r["index"]) for r in records}
    t0 = time.time()
    for variant in args.variants:
        jobs = [(variant, p, s, i) for s in SCENES for p in policies for i in range(args.episodes)]
        jobs = [j for j in jobs if j not in done]
        with Pool(args.workers) as pool, log.open("a") as sink:
            for record in pool.imap_unordered(play, jobs, chunksize=4):
                sink.write(json.dumps(record) + "\n")
                sink.flush()
                records.append(record)
        print(variant, json.dumps(summarise(records, raw, args.episodes).get(variant)), flush=True)
    figures = {
        "variants": summarise(records, raw, args.episodes),
        "episodes": args.episodes,
        "scenes": list(SCENES),
        "raw_from": "benchmarks/results/filter_acceptance.json (cells_detail, raw rows)",
        "wall_s": time.time() - t0,
    }
    print(f"wrote {write_results('homing_options', figures)}")


if __name__ == "__main__":
    main()
