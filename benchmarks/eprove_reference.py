"""ε-ProVe as published (Marzari et al., AAAI 2024), re-implemented here as the benchmarks' baseline.

This is safenav's own transcription of the published algorithm, not the authors' code (which is
not part of this project): one node at a time, breadth first, as the reference runs it —

* a node draws ``samples`` fresh uniform points and counts those in the set (``y >= 0`` for the
  reference's "safe"; here the set is given as a margin function, in the set where > 0);
* all of them in the set: the node is accepted; fewer than 0.1 % (``p_min``): dropped; otherwise
  it is split in two (the children of the last of ``max_depth`` levels are left undecided);
* the split ("distr"): the in-set samples' largest and smallest relative coordinates per side;
  if some side's largest is under 0.9 the box is cut there (the side where it is smallest), and
  if some side's smallest is over 0.1 the box is cut there instead (the largest); if neither,
  the widest side in absolute units, at the in-set samples' median along it;
* the loop stops when every node is decided, at ``max_depth`` levels, or once the accepted
  volume reaches ``coverage`` of the set's volume estimated from 1,000,000 root samples (the
  published configuration: 75 %).

Its published settings are 1,000 samples per node (``wilks_samples``) and the 75 % coverage stop.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np


@dataclass
class ReferenceResult:
    """Accepted boxes, nodes examined, the undecided boxes left at the depth limit, wall time."""

    low: np.ndarray
    high: np.ndarray
    undecided_low: np.ndarray
    undecided_high: np.ndarray
    nodes: int
    seconds: float
    stopped_by: str  # "done", "max_depth", "coverage" or "max_nodes"


def eprove(
    margin: Callable[[np.ndarray], np.ndarray],
    low: np.ndarray,
    high: np.ndarray,
    samples: int = 1000,
    max_depth: int = 18,
    p_min: float = 0.001,
    coverage: float | None = 0.75,
    seed: int = 0,
    max_nodes: int | None = None,
) -> ReferenceResult:
    """Enumerate the set ``margin(x) > 0`` inside ``[low, high]`` the published way
    (``max_nodes``: a budget of nodes examined, the rest left undecided; the published code has none)."""
    rng = np.random.default_rng(seed)
    start = time.perf_counter()
    low, high = np.asarray(low, float), np.asarray(high, float)
    total = float(np.prod(high - low))
    rate = None
    if coverage is not None:
        estimate = low + (high - low) * rng.random((1_000_000, len(low)))
        rate = float(np.mean(margin(estimate) > 0))
    frontier = [(low, high)]
    accepted: list[tuple[np.ndarray, np.ndarray]] = []
    nodes, stopped = 0, "done"
    for _ in range(max_depth):  # levels 0 .. max_depth - 1; the last level's children are left
        if max_nodes is not None and nodes + len(frontier) > max_nodes:
            stopped = "max_nodes"
            break
        following = []
        for lo, hi in frontier:
            nodes += 1
            points = lo + (hi - lo) * rng.random((samples, len(lo)))
            inside = margin(points) > 0
            share = inside.mean()
            if share == 1.0:
                accepted.append((lo, hi))
            elif share >= p_min:
                following.extend(_split(lo, hi, points[inside]))
        frontier = following
        if not frontier:
            break
        if rate and total > 0:
            volume = sum(float(np.prod(h - lo_)) for lo_, h in accepted)
            if volume / total >= coverage * rate:
                stopped = "coverage"
                break
    else:
        stopped = "max_depth"  # every level ran and the last one's children are still open
    left = frontier if stopped != "done" else []

    def stack(boxes, i):
        return np.array([b[i] for b in boxes]) if boxes else np.zeros((0, len(low)))

    return ReferenceResult(
        stack(accepted, 0),
        stack(accepted, 1),
        stack(left, 0),
        stack(left, 1),
        nodes,
        time.perf_counter() - start,
        stopped,
    )


def _split(lo: np.ndarray, hi: np.ndarray, inside: np.ndarray) -> list[tuple[np.ndarray, np.ndarray]]:
    """The "distr" split of ``[lo, hi]`` from its in-set samples."""
    width = hi - lo
    free = width > 0  # a fixed input is never cut (the published code divides by its zero width)
    rel = (inside - lo) / np.where(free, width, 1.0)
    top, bottom = np.where(free, rel.max(axis=0), 1.0), np.where(free, rel.min(axis=0), 0.0)
    side, cut = None, None
    if top.min() < 0.9:  # room above the in-set samples along some side
        side = int(np.argmin(top))
        cut = lo[side] + top[side] * width[side]
    if bottom.max() > 0.1:  # room below them: this one wins, as in the reference
        side = int(np.argmax(bottom))
        cut = lo[side] + bottom[side] * width[side]
    if side is None:
        side = int(np.argmax(width))
        cut = float(np.median(inside[:, side]))
    left_hi, right_lo = hi.copy(), lo.copy()
    left_hi[side] = right_lo[side] = cut
    return [(lo, left_hi), (right_lo, hi)]
