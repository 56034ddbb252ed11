"""Enumeration speed: milliseconds per box, from safenav's loop one box at a time to the compiled default.

The numpy variants run the torch network (``compiled=False``): "one box at a time" is safenav's
enumeration with the screen and the interval bounds off and one box per forward pass, then
batched, screened, with interval bounds (the default until the compiled sampling came). The
compiled ones draw and evaluate in safety/_enumeration.c, without and with inheritance (a child's
screen starts with its parent's points inside it: the default). The published algorithm itself
runs beside them as benchmarks/eprove_reference.py transcribes it (safenav's code, not the
authors', which is not in the project), at the default's samples, depth, p_min and box budget,
evaluating the network as published, with the deep-learning framework (torch, float32):
``per_box_speedup_vs_reference`` and the undecided share each leaves (``undecided_fraction_ours``
/ ``_reference``). So that the algorithm's share of the speed-up shows apart from the kernel's,
the published algorithm also runs with safenav's compiled network evaluation
(``per_box_speedup_vs_reference_on_kernel``).

The workload is real: a TurtleBot3 PPO policy trained here for ``--train-steps`` (seed 0, the
TrainConfig defaults on open_room), and approach properties built from the unsafe pairs of
that training (safety/properties.py). Every variant enumerates the same ``--properties``
properties with the same box budget per property (``--boxes``), in one process with one torch
thread and one BLAS thread; the figure is the least wall time of ``--repeats`` runs over boxes
examined. The default and the published algorithm also run on two zoo policies' stored pairs
(``per_box_speedup_zoo``: the TurtleBot3 PPO and the boat's PPOLag, seed 0), since the ratio
moves with the workload: every accepted box takes its n fresh samples in both. Also timed: interval bounds of 10,000
boxes, and the whole ``enumerate_policy`` pipeline on 2 workers (at most 100 properties, 10 s
each: ``safenav enumerate --max-properties 100 --time-budget 10``).

    python -m benchmarks.enumeration_bench [--properties 10] [--boxes 1000]

Adds its keys to benchmarks/results/enumeration.json (enumeration_guarantee's are kept).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

VARIANTS = {
    # name: EnumerationConfig overrides
    # safenav's loop in ε-ProVe's shape (every sample, no bounds, one box per pass): not the reference code
    "one_box_at_a_time": {"screen": 0, "chunk": 3500, "interval_bounds": False, "compiled": False},
    "batched": {"screen": 0, "interval_bounds": False, "compiled": False},
    "batched_screened": {"interval_bounds": False, "compiled": False},
    "batched_screened_ibp": {"compiled": False},
    "compiled": {"inherit": 0},
    "compiled_inherit": {},  # the default
}
DEFAULT = "compiled_inherit"


ZOO_WORKLOADS = ("turtlebot3/ppo/seed0", "aquatic_drone/ppo_lag/seed0")  # beside the trained one


def hard_properties(network, policy, pairs, count: int) -> list:
    """All approach properties of the pairs, and the first ``count`` of them that one box does not settle."""
    from safenav.safety.enumeration import EnumerationConfig, enumerate_unsafe
    from safenav.safety.presets import config_for_task
    from safenav.safety.properties import properties_from_pairs
    from safenav.unsafe_area_jobs import range_limits

    props = properties_from_pairs(
        pairs, config_for_task(policy.metadata["task"]).filter, range_limits(policy.metadata), max_properties=None
    )
    probe = [enumerate_unsafe(network, p, EnumerationConfig(max_boxes=1)) for p in props]
    return props, [p for p, r in zip(props, probe, strict=True) if r.stopped_by == "max_boxes"][:count]


def timed(fn, repeats: int) -> tuple[float, object]:
    """The least wall time of ``repeats`` calls, and the last call's result."""
    best, out = float("inf"), None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def reference_runs(network, hard, boxes: int, repeats: int) -> dict:
    """ε-ProVe's algorithm as published (benchmarks/eprove_reference.py: safenav's transcription,
    one node at a time) at the default's n, depth, p_min and box budget, no coverage stop; the
    network evaluated as published (torch), then by safenav's compiled kernel."""
    from benchmarks.eprove_reference import eprove
    from safenav.safety import _enumeration
    from safenav.safety.enumeration import EnumerationConfig

    ours = EnumerationConfig(max_boxes=boxes)

    def kernel_margin(p):
        args_ = network.kernel_args(p)

        def margin(x):
            out = np.empty(len(x))
            _enumeration.margins(*args_, np.ascontiguousarray(x, dtype=np.float32), out)
            return out

        return margin

    figures = {}
    for label, margin_of in (("reference", lambda p: lambda x: p.margin(network(x))),
                             ("reference_on_kernel", kernel_margin)):  # fmt: skip
        seconds, ref = timed(
            lambda margin_of=margin_of: [
                eprove(margin_of(p), p.low, p.high, samples=ours.samples, max_depth=ours.max_depth,
                       p_min=ours.p_min, coverage=None, max_nodes=boxes)
                for p in hard
            ],
            repeats,
        )  # fmt: skip
        nodes = sum(r.nodes for r in ref)
        figures[f"{label}_ms_per_box"] = 1e3 * seconds / max(nodes, 1)
        figures[f"{label}_boxes"] = nodes
        if label == "reference":
            figures["undecided_fraction_reference"] = float(
                np.mean([_share(r.undecided_low, r.undecided_high, p) for r, p in zip(ref, hard, strict=True)])
            )
    return figures


def variant_run(network, hard, config, repeats: int) -> dict:
    """Milliseconds per box of one configuration over the properties, and the undecided share."""
    from safenav.safety.enumeration import enumerate_unsafe

    seconds, results = timed(lambda: [enumerate_unsafe(network, p, config) for p in hard], repeats)
    boxes = sum(r.boxes_examined for r in results)
    return {
        "ms_per_box": 1e3 * seconds / max(boxes, 1),
        "boxes": boxes,
        "undecided": float(np.mean([r.undecided_volume for r in results])),
        "accepted_share": sum(len(r.unsafe_low) for r in results) / max(boxes, 1),
    }


def main() -> None:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    import torch

    from benchmarks.common import update_results
    from safenav.agents.policy_file import ZOO, load_policy
    from safenav.agents.train import TrainConfig, train
    from safenav.safety.enumeration import EnumerationConfig, Network
    from safenav.unsafe_area_jobs import enumerate_policy

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--properties", type=int, default=10)
    parser.add_argument("--boxes", type=int, default=1000, help="box budget per property and variant")
    parser.add_argument("--train-steps", type=int, default=60_000)
    parser.add_argument("--repeats", type=int, default=2, help="timings are the least of this many runs")
    args = parser.parse_args()
    torch.set_num_threads(1)
    figures: dict = {}
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        policy_path = train(TrainConfig(scene="open_room", steps=args.train_steps), Path(tmp) / "run")
        figures["train_seconds"] = time.perf_counter() - t0
        policy = load_policy(policy_path)
        network = Network.from_policy(policy)
        pairs = np.load(Path(tmp) / "run" / "unsafe_pairs.npz")["obs"]
        props, hard = hard_properties(network, policy, pairs, args.properties)
        figures.update(unsafe_pairs=len(pairs), properties_total=len(props), properties_timed=len(hard))
        for name, overrides in VARIANTS.items():
            run = variant_run(network, hard, EnumerationConfig(max_boxes=args.boxes, **overrides), args.repeats)
            figures[f"{name}_ms_per_box"], figures[f"{name}_boxes"] = run["ms_per_box"], run["boxes"]
            print(f"{name:24s} {run['boxes']:7d} boxes  {run['ms_per_box']:7.3f} ms/box", flush=True)
            if name == DEFAULT:
                figures["undecided_fraction_ours"] = run["undecided"]
            if name == "batched_screened_ibp":
                figures["undecided_fraction_numpy_path"] = run["undecided"]
        figures["speedup_batched_screened_ibp_over_one_at_a_time"] = (
            figures["one_box_at_a_time_ms_per_box"] / figures["batched_screened_ibp_ms_per_box"]
        )
        figures["speedup_default_over_one_at_a_time"] = (
            figures["one_box_at_a_time_ms_per_box"] / figures[f"{DEFAULT}_ms_per_box"]
        )
        figures.update(reference_runs(network, hard, args.boxes, args.repeats))
        for label in ("reference", "reference_on_kernel"):
            print(f"{label:24s} {figures[label + '_boxes']:7d} boxes  {figures[label + '_ms_per_box']:7.3f} ms/box")
        fast = figures[f"{DEFAULT}_ms_per_box"]
        figures["per_box_speedup_vs_reference"] = figures["reference_ms_per_box"] / fast
        figures["per_box_speedup_vs_reference_on_kernel"] = figures["reference_on_kernel_ms_per_box"] / fast
        # the same comparison on zoo policies: how it moves with the workload (the share of boxes
        # accepted: each takes n fresh samples, the floor of the cost per box)
        workloads = {}
        for entry in ZOO_WORKLOADS:
            zoo_policy = load_policy(ZOO / f"{entry}.pt")
            zoo_net = Network.from_policy(zoo_policy)
            zoo_pairs = np.load(ZOO / f"{entry}.pairs.npz")["obs"]
            _, zoo_hard = hard_properties(zoo_net, zoo_policy, zoo_pairs, args.properties)
            ours = variant_run(zoo_net, zoo_hard, EnumerationConfig(max_boxes=args.boxes), args.repeats)
            ref = reference_runs(zoo_net, zoo_hard, args.boxes, args.repeats)
            workloads[entry] = {
                "ms_per_box": ours["ms_per_box"],
                "reference_ms_per_box": ref["reference_ms_per_box"],
                "reference_on_kernel_ms_per_box": ref["reference_on_kernel_ms_per_box"],
                "per_box_speedup_vs_reference": ref["reference_ms_per_box"] / ours["ms_per_box"],
                "per_box_speedup_vs_reference_on_kernel": ref["reference_on_kernel_ms_per_box"] / ours["ms_per_box"],
                "undecided_fraction_ours": ours["undecided"],
                "undecided_fraction_reference": ref["undecided_fraction_reference"],
                "accepted_share": ours["accepted_share"],
            }
            print(f"zoo:{entry:26s} " + "  ".join(f"{k} {v:.3f}" for k, v in workloads[entry].items()), flush=True)
        figures["per_box_speedup_zoo"] = workloads
        rng = np.random.default_rng(0)
        centre = pairs[rng.integers(len(pairs), size=10_000)]
        width = rng.uniform(0, 0.2, size=centre.shape)
        t0 = time.perf_counter()
        network.bounds(centre - width, centre + width)
        figures["ibp_ms_per_10k_boxes"] = 1e3 * (time.perf_counter() - t0)
        t0 = time.perf_counter()
        area_map = enumerate_policy(
            policy_path,
            Path(tmp) / "run" / "unsafe_pairs.npz",
            Path(tmp) / "enum",
            config=EnumerationConfig(time_budget=10.0),
            max_properties=100,
            workers=2,
            progress=False,
        )
        figures["pipeline_seconds_2workers"] = time.perf_counter() - t0
        rows = area_map.provenance["per_property"]
        figures.update(
            pipeline_properties=len(rows),
            pipeline_properties_with_unsafe_regions=sum(r["unsafe_fraction"] > 0 for r in rows),
            pipeline_properties_stopped_by_budget=sum(r["stopped_by"] != "done" for r in rows),
            pipeline_areas=len(area_map.areas),
        )
    for key in (
        "speedup_batched_screened_ibp_over_one_at_a_time",
        "speedup_default_over_one_at_a_time",
        "per_box_speedup_vs_reference",
        "per_box_speedup_vs_reference_on_kernel",
        "undecided_fraction_numpy_path",
        "undecided_fraction_ours",
        "undecided_fraction_reference",
        "ibp_ms_per_10k_boxes",
        "pipeline_seconds_2workers",
    ):
        print(f"{key:50s} {figures[key]:.3f}")
    path = update_results("enumeration", figures, "speed")
    print(
        "target: per_box_speedup_vs_reference >= 20 with undecided_fraction_ours <= undecided_fraction_reference; "
        f"wrote {path}"
    )


def _share(low: np.ndarray, high: np.ndarray, prop) -> float:
    """Volume of the boxes over the property's box (its free inputs)."""
    width = prop.high - prop.low
    free = width > 0
    return float(np.sum(np.prod((high[:, free] - low[:, free]) / width[free], axis=1))) if len(low) else 0.0


if __name__ == "__main__":
    main()
