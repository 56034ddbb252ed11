"""Aggregates of per-episode records: rates per seed, mean +- std across seeds, Wilson intervals."""

from __future__ import annotations

import numpy as np
from scipy.stats import binomtest


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of a binomial rate (scipy's); (0, 1) when there are no trials."""
    if trials == 0:
        return (0.0, 1.0)
    ci = binomtest(int(successes), int(trials)).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)


def seed_rates(records: list[dict]) -> dict:
    """Per-seed success, episode-collision and step-collision rates of one method on one suite."""
    by_seed: dict[int, list[dict]] = {}
    for r in records:
        by_seed.setdefault(r["policy_seed"], []).append(r)
    rows = {}
    for seed, rs in sorted(by_seed.items()):
        steps = sum(r["steps"] for r in rs)
        rows[seed] = {
            "episodes": len(rs),
            "success": float(np.mean([r["success"] for r in rs])),
            "episode_collision": float(np.mean([r["collided"] for r in rs])),
            "step_collision": sum(r["collision_steps"] for r in rs) / steps if steps else 0.0,
        }
        if all("stuck" in r for r in rs):
            rows[seed]["stuck"] = float(np.mean([r["stuck"] for r in rs]))
    return rows


def aggregate(records: list[dict], confidence: float = 0.95) -> dict:
    """Mean and std across seeds of each rate, and Wilson intervals over all episodes."""
    per_seed = seed_rates(records)
    out = {"seeds": len(per_seed), "episodes": len(records), "per_seed": per_seed}
    keys = ["success", "episode_collision", "step_collision"]
    if per_seed and all("stuck" in row for row in per_seed.values()):
        keys.append("stuck")
    for key in keys:
        values = np.array([row[key] for row in per_seed.values()])
        out[f"{key}_mean"] = float(values.mean()) if len(values) else float("nan")
        out[f"{key}_std"] = float(values.std(ddof=0)) if len(values) else float("nan")
    n = len(records)
    out["success_ci"] = wilson_interval(sum(r["success"] for r in records), n, confidence)
    out["episode_collision_ci"] = wilson_interval(sum(r["collided"] for r in records), n, confidence)
    if records and all("interventions" in r for r in records):  # filtered: how much the filter did
        steps = max(sum(r["steps"] for r in records), 1)
        interventions = sum(r["interventions"] for r in records)
        out["interventions_per_step"] = interventions / steps
        if all("correction_v_mean" in r for r in records):  # the mean change when the filter acts
            for key in ("correction_v_mean", "correction_omega_mean"):
                out[key] = sum(r[key] * r["steps"] for r in records) / max(interventions, 1)
    return out
