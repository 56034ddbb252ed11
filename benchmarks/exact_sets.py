"""Networks whose sets are known exactly, and the exact share of a box inside them.

An enumeration's accepted box comes with a probabilistic promise: with probability at least
1 − Rⁿ, at least a share R of it lies in the set. On a learned policy nobody knows the set, so
the promise cannot be checked; on these networks it can, box by box:

* ``linear2d`` / ``linear5d``: ``y = w·x + c``; the set ``y > 0`` is a half-space, and the share
  of a box inside it is a polygon's area (2-D, by clipping) or the distribution function of a
  weighted sum of uniforms (any dimension, closed form);
* ``diamond``: a ReLU network computing ``y = r − |x₁ − a₁| − |x₂ − a₂|``; the set ``y > 0`` is
  a diamond, the intersection of four half-planes, and its share of a box is again an area by
  clipping.

Every network is a :class:`safenav.safety.enumeration.Network` (float32 forward passes, as the
enumeration runs them) on the box ``[-1, 1]^d``, drawn from a seed.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from safenav.safety.enumeration import Network

KINDS = ("linear2d", "diamond", "linear5d")


@dataclass
class ExactSet:
    """A network, its input box, and the half-planes ``a·x + b > 0`` whose intersection is its set."""

    kind: str
    network: Network
    low: np.ndarray
    high: np.ndarray
    planes: list[tuple[np.ndarray, float]]

    def share(self, low: np.ndarray, high: np.ndarray) -> float:
        """The exact share of the box ``[low, high]`` inside the set."""
        if len(self.low) == 2:
            area = (high[0] - low[0]) * (high[1] - low[1])
            inside = _clipped_area(low, high, self.planes)
            return float(inside / area) if area > 0 else 0.0
        ((a, b),) = self.planes  # one half-space in more dimensions: the closed form
        return _halfspace_share(a, b, low, high)


def exact_set(kind: str, seed: int) -> ExactSet:
    """The ``kind`` network drawn from ``seed`` (see the module's docstring)."""
    rng = np.random.default_rng(seed)
    if kind in ("linear2d", "linear5d"):
        d = 2 if kind == "linear2d" else 5
        w = rng.normal(size=d)
        c = float(rng.uniform(-0.5, 0.5) * np.abs(w).sum())  # |c| < |w|_1: the boundary crosses the box
        net = Network([w[None, :]], [np.array([c])], [], np.zeros(d), np.ones(d))
        return ExactSet(kind, net, -np.ones(d), np.ones(d), [(w, c)])
    if kind == "diamond":
        r, (a1, a2) = float(rng.uniform(0.5, 1.2)), rng.uniform(-0.3, 0.3, 2)
        w1 = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
        b1 = np.array([-a1, a1, -a2, a2])  # relu of each: |x1 - a1| and |x2 - a2| in two halves
        mlp = nn.Sequential(nn.Linear(2, 4), nn.ReLU(), nn.Linear(4, 1)).double()
        with torch.no_grad():
            mlp[0].weight.copy_(torch.as_tensor(w1)), mlp[0].bias.copy_(torch.as_tensor(b1))
            mlp[2].weight.fill_(-1.0), mlp[2].bias.fill_(r)
        net = Network.from_sequential(mlp)
        planes = [(np.array([-s1, -s2]), r + s1 * a1 + s2 * a2) for s1 in (1.0, -1.0) for s2 in (1.0, -1.0)]
        return ExactSet(kind, net, -np.ones(2), np.ones(2), planes)
    raise ValueError(f"kind must be one of {', '.join(KINDS)}, got {kind!r}")


def _clipped_area(low, high, planes) -> float:
    """Area of the rectangle ``[low, high]`` clipped to every half-plane ``a·x + b > 0``."""
    poly = [(low[0], low[1]), (high[0], low[1]), (high[0], high[1]), (low[0], high[1])]
    for a, b in planes:
        out = []
        for i, p in enumerate(poly):
            q = poly[(i + 1) % len(poly)]
            fp, fq = a[0] * p[0] + a[1] * p[1] + b, a[0] * q[0] + a[1] * q[1] + b
            if fp >= 0:
                out.append(p)
            if (fp >= 0) != (fq >= 0):  # the edge crosses the line: keep the crossing
                t = fp / (fp - fq)
                out.append((p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])))
        poly = out
        if len(poly) < 3:
            return 0.0
    return 0.5 * abs(sum(p[0] * q[1] - q[0] * p[1] for p, q in zip(poly, poly[1:] + poly[:1], strict=True)))


def _halfspace_share(a, b, low, high) -> float:
    """Share of the box ``[low, high]`` where ``a·x + b > 0``: with ``x = low + (high − low) t``
    it is ``P(Σ cᵢ Uᵢ > s)`` for uniform ``Uᵢ``, whose distribution function is
    ``Σ_S (−1)^|S| max(0, s − Σ_S cᵢ)^k / (k! Π cᵢ)`` over the subsets of the k sides with
    ``cᵢ > 0`` (a negative ``cᵢ`` is turned by ``Uᵢ → 1 − Uᵢ``; a zero one does not matter)."""
    coef = np.asarray(a, float) * (np.asarray(high, float) - np.asarray(low, float))
    s = -(float(b) + float(np.dot(a, low)))  # a·x + b > 0  <=>  Σ coef t > s
    s -= float(coef[coef < 0].sum())
    c = np.abs(coef[coef != 0])
    k = len(c)
    if k == 0:
        return 1.0 if s < 0 else 0.0
    cdf = 0.0
    for size in range(k + 1):
        for subset in itertools.combinations(c, size):
            cdf += (-1) ** size * max(0.0, s - sum(subset)) ** k
    cdf /= math.factorial(k) * float(np.prod(c))
    return float(min(1.0, max(0.0, 1.0 - cdf)))
