"""Tables in the paper's format (Method | Success (%) | Collision (%)) from stored records."""

from __future__ import annotations

import csv
import json
from pathlib import Path

from safenav.eval.metrics import aggregate
from safenav.eval.records import read_results, unique_records


def summarize(records: list[dict], confidence: float = 0.95) -> list[dict]:
    """One row per (suite, method), in first-seen order, with mean +- std across seeds."""
    groups: dict[tuple[str, str], list[dict]] = {}
    suites = list(dict.fromkeys(r["suite"] for r in records))
    # workers finish in any order: rows go by suite, then policy, the raw row before "+CBF"
    for r in sorted(records, key=lambda r: (suites.index(r["suite"]), r["policy"], r["filtered"])):
        groups.setdefault((r["suite"], r["method"]), []).append(r)
    rows = []
    for (suite, method), rs in groups.items():
        agg = aggregate(rs, confidence)
        errors = [r["error"] for r in rs if r.get("error")]
        rows.append(
            {
                "suite": suite,
                "method": method,
                **{k: v for k, v in agg.items() if k != "per_seed"},
                "unfinished": len(errors),
                "unfinished_reason": errors[0] if errors else None,
            }
        )
    return rows


def format_table(rows: list[dict]) -> str:
    """Markdown, one table per suite: Method | Success (%) | Collision (%) | step collision (%)."""
    out = []
    for suite in dict.fromkeys(r["suite"] for r in rows):
        out += [
            f"### {suite}",
            "",
            "| Method | Success (%) | Collision (%) | Step collision (%) | Stuck (%) | Interventions (% of steps) "
            "| Correction \\|Δv\\| / \\|Δω\\| | episodes x seeds |",
            "|---|---|---|---|---|---|---|---|",
        ]
        for r in rows:
            if r["suite"] != suite:
                continue
            stuck = f"{100 * r['stuck_mean']:.1f}" if "stuck_mean" in r else "–"
            acted = f"{100 * r['interventions_per_step']:.1f}" if "interventions_per_step" in r else "–"
            size = (
                f"{r['correction_v_mean']:.3f} m/s / {r['correction_omega_mean']:.3f} rad/s"
                if "correction_v_mean" in r
                else "–"
            )
            out.append(
                f"| {r['method']} | {100 * r['success_mean']:.1f} ± {100 * r['success_std']:.1f} "
                f"| {100 * r['episode_collision_mean']:.1f} ± {100 * r['episode_collision_std']:.1f} "
                f"| {100 * r['step_collision_mean']:.2f} ± {100 * r['step_collision_std']:.2f} "
                f"| {stuck} | {acted} | {size} | {r['episodes'] // max(r['seeds'], 1)} x {r['seeds']} |"
            )
        out.append("")
        for r in rows:
            if r["suite"] == suite and r.get("unfinished"):
                out.append(
                    f"{r['method']}: {r['unfinished']} episode(s) did not finish and count as failed "
                    f"(first: {r['unfinished_reason']})"
                )
        if out[-1]:
            out.append("")
    return "\n".join(out)


def write_reports(records: list[dict], out_dir: Path | str, plots: bool = True) -> dict[str, Path]:
    """Write ``report.md``, ``report.csv``, ``report.json`` and the PNG plots into ``out_dir``."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    rows = summarize(records)
    paths = {"md": out_dir / "report.md", "csv": out_dir / "report.csv", "json": out_dir / "report.json"}
    paths["md"].write_text(format_table(rows))
    paths["json"].write_text(json.dumps(rows, indent=2, default=list))
    with open(paths["csv"], "w", newline="") as f:
        keys = [k for k in rows[0] if not isinstance(rows[0][k], (list, tuple))] if rows else []
        writer = csv.DictWriter(f, fieldnames=keys, extrasaction="ignore")
        writer.writeheader()
        writer.writerows(rows)
    if plots and rows:
        paths.update(write_plots(records, rows, out_dir))
    return paths


def _slug(text: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in text).strip("_")


def write_plots(records: list[dict], rows: list[dict], out_dir: Path) -> dict[str, Path]:
    """PNG plots: suite paths per method, rate bars, clearance histograms."""
    from safenav.eval.plots import plot_clearance, plot_rates, plot_suite_paths
    from safenav.tasks.scene import load_scene

    paths = {"rates": plot_rates(rows, out_dir / "rates.png")}
    for suite in dict.fromkeys(r["suite"] for r in records):
        rs = [r for r in records if r["suite"] == suite]
        scene_name = suite.partition(":")[2]
        drawn = [r for r in rs if "path" in r]  # episodes recorded as failed before they ran have no path
        if scene_name and scene_name != "default" and drawn:
            scene = load_scene(scene_name)
            for method in dict.fromkeys(r["method"] for r in drawn):
                mine = [r for r in drawn if r["method"] == method]
                paths[f"paths {suite} {method}"] = plot_suite_paths(
                    scene, mine, out_dir / f"paths_{_slug(suite)}_{_slug(method)}.png", f"{method} on {suite}"
                )
        paths[f"clearance {suite}"] = plot_clearance(rs, out_dir / f"clearance_{_slug(suite)}.png", suite)
    return paths


def report_from_file(results: Path | str, out_dir: Path | str | None = None) -> tuple[str, dict[str, Path]]:
    """Rebuild the tables of a stored results file without rerunning anything."""
    header, records, corrupt = read_results(results)
    if header is None:
        raise ValueError(f"{results} is not a safenav results file (no header line)")
    if corrupt:
        print(f"note: skipped unreadable or incomplete line(s) {corrupt} of {results}")
    records, duplicates = unique_records(records)
    if duplicates:
        print(f"note: dropped {duplicates} duplicate episode record(s) of {results}")
    if not records:
        raise ValueError(f"{results} holds no episode records yet")
    out_dir = Path(out_dir) if out_dir is not None else Path(results).parent
    paths = write_reports(records, out_dir)
    return format_table(summarize(records)), paths
