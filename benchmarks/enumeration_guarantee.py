"""Does an accepted box keep its promise? Checked box by box on networks with exactly known sets.

An enumeration accepts a box when every one of its n samples lies in the set, promising that
with probability at least 1 − Rⁿ at least a share R of the box does. On the networks of
benchmarks/exact_sets.py (2-D linear, a 2-D ReLU "diamond", 5-D linear; ``--seeds`` draws of
each) the share of every accepted box is computed exactly, and each box under R = 0.995 is a
broken promise. Three enumerations of the same set ``y > 0`` run on every network:

* **safenav** — ``enumerate_unsafe`` in its default configuration (3,500 samples per box, the
  first 500 a screen, interval bounds, depth 18);
* **reference** — ε-ProVe as published (benchmarks/eprove_reference.py: safenav's transcription
  of the published algorithm, not the authors' code; 1,000 samples per node, the "distr" split,
  depth 18, the 75 % coverage stop);
* **control** — safenav with 300 samples per box: a promise this weak must be seen broken,
  or the check itself is blind.

    python -m benchmarks.enumeration_guarantee [--seeds 30]

Adds ``guarantee_*`` keys to benchmarks/results/enumeration.json (the other keys are kept).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.eprove_reference import eprove
from benchmarks.exact_sets import KINDS, exact_set
from safenav.safety.enumeration import EnumerationConfig, Property, enumerate_unsafe

R = 0.995
METHODS = ("ours", "reference", "control")


def run(kind: str, seed: int, method: str) -> dict:
    """One enumeration of one exact set: its accepted boxes' exact shares and its costs."""
    ex = exact_set(kind, seed)
    if method == "reference":
        result = eprove(lambda x: ex.network(x)[:, 0], ex.low, ex.high, samples=1000, seed=seed)
        low, high, proven = result.low, result.high, np.zeros(len(result.low), bool)
        boxes, seconds = result.nodes, result.seconds
        undecided = _volume(result.undecided_low, result.undecided_high, ex)
    else:
        config = EnumerationConfig(seed=seed, samples=3500 if method == "ours" else 300)
        prop = Property(ex.low, ex.high, A=[[1.0]], b=[0.0], name=f"{kind}/{seed}")
        result = enumerate_unsafe(ex.network, prop, config)
        low, high, proven = result.unsafe_low, result.unsafe_high, result.proven
        boxes, seconds, undecided = result.boxes_examined, result.seconds, result.undecided_volume
    shares = np.array([ex.share(lo, hi) for lo, hi in zip(low, high, strict=True)])
    sampled = shares[~proven]
    set_volume = ex.share(ex.low, ex.high)
    found = float(np.sum(shares * np.prod((high - low) / (ex.high - ex.low), axis=1))) if len(low) else 0.0
    return {
        "accepted": int(len(sampled)),
        "proven": int(proven.sum()),
        "violations": int(np.sum(sampled < R)),
        "proven_short": int(np.sum(shares[proven] < 1.0 - 1e-9)),  # a sound bound cannot be short
        "worst": float(sampled.min()) if len(sampled) else 1.0,
        "coverage": found / set_volume if set_volume > 0 else 1.0,
        "undecided": float(undecided),
        "boxes": int(boxes),
        "seconds": float(seconds),
    }


def _volume(low, high, ex) -> float:
    return float(np.sum(np.prod((high - low) / (ex.high - ex.low), axis=1))) if len(low) else 0.0


def main() -> None:
    import torch

    from benchmarks.common import update_results

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=30)
    args = parser.parse_args()
    torch.set_num_threads(1)
    start = time.perf_counter()
    totals = {m: {"accepted": 0, "proven": 0, "violations": 0, "proven_short": 0, "boxes": 0, "seconds": 0.0}
              for m in METHODS}  # fmt: skip
    worst = {m: 1.0 for m in METHODS}
    per_kind: dict = {}
    for kind in KINDS:
        for seed in range(args.seeds):
            for method in METHODS:
                r = run(kind, seed, method)
                for key in totals[method]:
                    totals[method][key] += r[key]
                worst[method] = min(worst[method], r["worst"])
                empty = {"violations": 0, "accepted": 0, "coverage": []}
                cell = per_kind.setdefault(kind, {}).setdefault(method, empty)
                cell["violations"] += r["violations"]
                cell["accepted"] += r["accepted"]
                cell["coverage"].append(r["coverage"])
            print(f"{kind} seed {seed}: " + ", ".join(
                f"{m} {per_kind[kind][m]['violations']}/{per_kind[kind][m]['accepted']}" for m in METHODS
            ), flush=True)  # fmt: skip
    for kind in per_kind:
        for cell in per_kind[kind].values():
            cell["coverage"] = float(np.mean(cell["coverage"]))
    figures = {
        "guarantee_runs": args.seeds * len(KINDS),
        "guarantee_R": R,
        "guarantee_violations_ours": totals["ours"]["violations"],
        "guarantee_violations_reference": totals["reference"]["violations"],
        "guarantee_violations_control": totals["control"]["violations"],
        "guarantee_accepted_ours": totals["ours"]["accepted"],
        "guarantee_accepted_reference": totals["reference"]["accepted"],
        "guarantee_accepted_control": totals["control"]["accepted"],
        "guarantee_proven_ours": totals["ours"]["proven"],
        "guarantee_proven_short_ours": totals["ours"]["proven_short"],
        "guarantee_worst_share_ours": worst["ours"],
        "guarantee_worst_share_reference": worst["reference"],
        "guarantee_worst_share_control": worst["control"],
        "guarantee_ms_per_box_ours": 1e3 * totals["ours"]["seconds"] / max(totals["ours"]["boxes"], 1),
        "guarantee_ms_per_box_reference": 1e3 * totals["reference"]["seconds"] / max(totals["reference"]["boxes"], 1),
        "guarantee_per_kind": per_kind,
        "guarantee_wall_s": time.perf_counter() - start,
    }
    path = update_results("enumeration", figures, "guarantee")
    for key, value in figures.items():
        if key != "guarantee_per_kind":
            print(f"{key:36s} {value:.4g}" if isinstance(value, float) else f"{key:36s} {value}")
    print(f"target: guarantee_violations_ours == 0 (the reference's and the control's shown beside it); wrote {path}")


if __name__ == "__main__":
    main()
