"""Unsafe areas: the enumeration's unsafe input regions projected on the workspace.

Each property's unsafe boxes are projected on the position inputs ``(x, y)``; their bounding
rectangle becomes one area ``(cx, cy, radius)``: its centre (the paper's ``p_area``) and its
half-diagonal, so the circle covers every unsafe position found. Properties whose unsafe share
of the input box is below ``min_fraction`` give no area (the policy is not reliably unsafe
there). Areas whose circles overlap by more than ``merge_overlap`` of the smaller radius are
merged into the smallest circle covering both; the default (2) merges only a circle lying inside
another, because a covering circle over-approximates both, and the filter takes as many areas
as there are anyway (the nearest get barrier rows): on the PPO open_room suite, merging at 0.5
left 5 areas and 80 % success, not merging 12 areas and 85 % (both without collisions).
``include_undecided`` counts undecided boxes whose sampled unsafe fraction is at least
``undecided_threshold`` too; a result of the enumeration's conservative reading counts every
undecided box (its unsafe set is what it did not show safe). The filter uses the areas it is
given: ``safenav enumerate`` and the zoo's areas are of the default (unsafe-set) reading,
``safenav enumerate --conservative`` gives the conservative one.

An :class:`AreaMap` is saved as JSON with the provenance of the enumeration (policy checksum,
configuration, per-property figures), and read back by the filter, which uses the
``max_areas`` areas nearest the robot at each step.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from safenav.safety.enumeration import EnumerationResult

FORMAT = "safenav-unsafe-areas-1"


@dataclass
class AreaMap:
    """Unsafe areas ``(k, 3)`` rows ``(cx, cy, radius)``, with where they came from."""

    areas: np.ndarray
    provenance: dict = field(default_factory=dict)

    def save(self, path: Path | str) -> Path:
        """Write the map as JSON."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        record = {"format": FORMAT, "areas": np.asarray(self.areas).tolist(), "provenance": self.provenance}
        path.write_text(json.dumps(record, indent=1))
        return path

    @classmethod
    def load(cls, path: Path | str) -> AreaMap:
        """Read a map written by :meth:`save`; ValueError if it is not one."""
        path = Path(path)
        try:
            record = json.loads(path.read_text())
        except (OSError, ValueError) as err:
            raise ValueError(f"{path}: not a readable unsafe-area file ({err})") from None
        if not isinstance(record, dict) or record.get("format") != FORMAT:
            raise ValueError(f"{path}: not a {FORMAT} file")
        areas = np.asarray(record["areas"], dtype=float).reshape(-1, 3)
        if not np.all(np.isfinite(areas)) or np.any(areas[:, 2] < 0):
            raise ValueError(f"{path}: areas must be finite with radius >= 0")
        return cls(areas, record.get("provenance", {}))


def project(
    result: EnumerationResult, x_index: int, y_index: int, include_undecided: bool = False, threshold: float = 0.5
) -> np.ndarray | None:
    """The ``(x0, y0, x1, y1)`` rectangle covering the unsafe boxes' positions, or None."""
    lows, highs = [result.unsafe_low], [result.unsafe_high]
    if include_undecided:
        keep = ~(result.undecided_fraction < threshold)  # NaN (the budget ran out first): kept
        lows.append(result.undecided_low[keep])
        highs.append(result.undecided_high[keep])
    lo, hi = np.concatenate(lows), np.concatenate(highs)
    if not len(lo):
        return None
    return np.array([lo[:, x_index].min(), lo[:, y_index].min(), hi[:, x_index].max(), hi[:, y_index].max()])


def _merge(circles: np.ndarray, overlap: float) -> np.ndarray:
    circles = [c for c in circles]
    merged = True
    while merged and len(circles) > 1:
        merged = False
        for i in range(len(circles)):
            for j in range(i + 1, len(circles)):
                a, b = circles[i], circles[j]
                dist = float(np.hypot(*(a[:2] - b[:2])))
                if a[2] + b[2] - dist > overlap * min(a[2], b[2]):
                    big, small = (a, b) if a[2] >= b[2] else (b, a)
                    if dist + small[2] <= big[2]:
                        union = big
                    else:
                        radius = (dist + a[2] + b[2]) / 2
                        centre = a[:2] + (b[:2] - a[:2]) * ((radius - a[2]) / dist)
                        union = np.array([centre[0], centre[1], radius])
                    circles[i] = union
                    del circles[j]
                    merged = True
                    break
            if merged:
                break
    return np.array(circles).reshape(-1, 3)


@dataclass(frozen=True)
class AreaRules:
    """How results become areas."""

    min_fraction: float = 0.05
    include_undecided: bool = False
    undecided_threshold: float = 0.5
    merge_overlap: float = 2.0  # 2: only nested circles; smaller values merge overlapping ones


def areas_from_results(
    results: list[EnumerationResult], x_index: int, y_index: int, rules: AreaRules | None = None
) -> np.ndarray:
    """One circle per property with enough unsafe volume, overlapping ones merged; ``(k, 3)``."""
    rules = rules or AreaRules()
    circles = []
    for result in results:
        # the conservative reading's unsafe set is everything not shown safe: undecided boxes too
        conservative = result.config.reading == "conservative"
        include = rules.include_undecided or conservative
        share = result.unsafe_fraction + (result.undecided_volume if include else 0.0)
        if share < rules.min_fraction:
            continue
        rect = project(result, x_index, y_index, include, 0.0 if conservative else rules.undecided_threshold)
        if rect is not None:
            centre = (rect[:2] + rect[2:]) / 2
            circles.append([centre[0], centre[1], float(np.hypot(*(rect[2:] - rect[:2]))) / 2])
    return _merge(np.array(circles).reshape(-1, 3), rules.merge_overlap)
