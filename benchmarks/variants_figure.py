"""The boat filter variants' trade, drawn: successes against colliding episodes on the lake cells.

Reads ``benchmarks/results/filter_variants.json`` (written by ``benchmarks/filter_variants.py``)
and plots every variant played on all 36 lake cells (3,600 episodes: the scripted policies and
the zoo on ``lake_buoys`` and ``lake_island``) with the preset it was measured against, into
``docs/figures/filter_variants.png``:

    python -m benchmarks.variants_figure
"""

from __future__ import annotations

import json
from pathlib import Path

from benchmarks.common import RESULTS

FIGURE = Path(__file__).resolve().parent.parent / "docs" / "figures" / "filter_variants.png"
CELLS = 36  # the full lake matrix: variants played on fewer cells are not comparable


def variants(results: dict) -> list[dict]:
    """The variants played on every lake cell, with their name."""
    rows = []
    for name, entry in results.items():
        if isinstance(entry, dict) and entry.get("cells") == CELLS and "successes" in entry:
            rows.append({"name": name, **entry})
    return rows


def main() -> Path:
    """Draw the figure and return its path."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = variants(json.loads((RESULTS / "filter_variants.json").read_text()))
    if not rows:
        raise SystemExit(f"no variant played on all {CELLS} lake cells in {RESULTS / 'filter_variants.json'}")
    fig, ax = plt.subplots(figsize=(8, 5))
    presets = {(r["preset_colliding_episodes"], r["preset_successes"]) for r in rows}
    for contacts, successes in sorted(presets):
        ax.scatter([contacts], [successes], marker="*", s=160, color="black", zorder=3)
        ax.annotate("preset", (contacts, successes), textcoords="offset points", xytext=(6, -12), fontsize=8)
    for i, r in enumerate(sorted(rows, key=lambda r: (r["colliding_episodes"], r["successes"]))):
        met = round(r["worst_zoo_cell_minus_raw"]) >= -2  # whole points (no float residue at -2)
        ax.scatter([r["colliding_episodes"]], [r["successes"]], color="tab:green" if met else "tab:blue", zorder=2)
        ax.annotate(
            r["name"],
            (r["colliding_episodes"], r["successes"]),
            textcoords="offset points",
            xytext=(5, 4 - 11 * (i % 2)),
            fontsize=7,
        )
    ax.set_xscale("symlog", linthresh=1)
    ax.set_xlabel("colliding episodes of 3,600 filtered (symlog)")
    ax.set_ylabel("successes of 3,600 filtered")
    ax.set_title("Boat filter variants on the lake cells (green: every zoo cell within 2 points of raw)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    FIGURE.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(FIGURE, dpi=110)
    print("wrote", FIGURE)
    return FIGURE


if __name__ == "__main__":
    main()
