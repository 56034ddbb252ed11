"""Regression tests on collision rates, for users' test suites.

>>> from safenav.eval.regression import assert_collision_rate
>>> assert_collision_rate("goal_seeker", Suite("turtlebot3", "goal", "open_room", episodes=20), at_most=0.0)

With ``at_most=0`` every episode must be collision-free; otherwise the upper end of the Wilson
interval of the episode collision rate must not exceed ``at_most``. Results are cached in
``cache`` (a results file) when given, so a rerun reads them instead of playing again.
"""

from __future__ import annotations

import tempfile
from pathlib import Path

from safenav.eval.harness import RunConfig, execute
from safenav.eval.metrics import wilson_interval
from safenav.eval.suites import Suite


class CollisionRateError(AssertionError):
    """A policy that collides more often than allowed."""


def assert_collision_rate(
    policy: str,
    suite: Suite,
    at_most: float = 0.0,
    confidence: float = 0.95,
    filtered: bool = True,
    policy_seed: int = 0,
    workers: int = 1,
    cache: Path | str | None = None,
) -> dict:
    """Run (or read) ``suite`` and fail with the colliding episodes if the rate is too high."""
    config = RunConfig(policies=(policy,), policy_seeds=(policy_seed,), filters=(filtered,), suites=(suite,))
    if cache is None:
        with tempfile.TemporaryDirectory() as tmp:
            records = execute(config, Path(tmp) / "results.jsonl", workers=workers, progress=False).records
    else:
        records = execute(config, cache, workers=workers, progress=False).records
    n = len(records)
    colliding = sorted(r["index"] for r in records if r["collided"])
    low, high = wilson_interval(len(colliding), n, confidence)
    ok = not colliding if at_most == 0 else high <= at_most
    summary = {"episodes": n, "colliding": colliding, "rate": len(colliding) / n if n else 0.0, "upper": high}
    if not ok:
        label = f"{policy}{'+CBF' if filtered else ''}"
        raise CollisionRateError(
            f"{label} on {suite.name}: {len(colliding)}/{n} episodes collided "
            f"(rate {summary['rate']:.3f}, {int(confidence * 100)} % upper bound {high:.3f} > {at_most}); "
            f"colliding episodes (suite seed {suite.seed}): {colliding}"
        )
    return summary
