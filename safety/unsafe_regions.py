"""Unsafe regions: the enumeration's result carried into the filter in the policy's own inputs.

The enumeration finds, per property (an unsafe training pair's neighbourhood), the boxes of
the policy's input space where it drives towards the pair's closest return (safety/properties.py).
An unsafe region keeps those boxes over the inputs that describe the **situation** — the range
sectors that see something near (closer than ``near_range`` in the pair) and the goal's bearing —
and drops the rest: the absolute position and yaw (a place in one scene, not a situation), the
goal's distance (the goal is elsewhere in every episode), the boat's height and attitude, and the
sectors that see far (free space beyond the obstacles, whatever it holds). Online the filter
tests the current observation against the regions (:meth:`UnsafeRegions.match`); where one holds
it, the policy is in a situation where it was found to act unsafely, and the return in that
property's sector (the obstacle the property is about, wherever it stands, in whatever scene)
gets a wider keep-out (safety/filter.py, ``FilterConfig.region_margin``). This is the paper's
``d_safe = max(σ, …)``: σ everywhere, more only where the enumeration found unsafe behaviour;
nothing in it is a place, so it goes with the policy to scenes it never saw.

Dropping inputs projects each unsafe box onto the ones kept: the region is the set of situations
that are unsafe for *some* value of the dropped inputs inside the property's box, an
over-approximation in those inputs only. Projected boxes that repeat are kept once. Properties
whose unsafe share is under the area rules' ``min_fraction`` give no region.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

FORMAT = "safenav-unsafe-regions-1"


def situation_inputs(
    observation: np.ndarray, sectors: int, odometry_size: int, near_range: float, sector: int
) -> np.ndarray:
    """Indices of the flat observation ``[ranges, odometry, goal]`` that describe the situation
    of an unsafe pair: the sectors closer than ``near_range`` (and ``sector``, its closest
    return's, always) and the goal's bearing (the last input)."""
    ranges = np.asarray(observation, dtype=float).ravel()[:sectors]
    near = np.flatnonzero(ranges < near_range)
    keep = np.union1d(near, [sector])
    return np.concatenate([keep, [sectors + odometry_size + 1]]).astype(np.int64)


@dataclass
class UnsafeRegions:
    """Per property: its closest return's sector, the inputs it keeps, its boxes over them."""

    size: int  # length of the flat observation
    sectors: list[int]
    inputs: list[np.ndarray]  # per property, indices into the flat observation
    low: list[np.ndarray]  # per property, (n_k, len(inputs_k))
    high: list[np.ndarray]

    def __post_init__(self):
        p = len(self.sectors)
        if not (len(self.inputs) == len(self.low) == len(self.high) == p):
            raise ValueError(f"unsafe regions: {p} properties need as many input lists and box arrays")
        self.sectors = [int(s) for s in self.sectors]
        self.inputs = [np.asarray(i, dtype=np.int64).ravel() for i in self.inputs]
        lows, highs = [], []
        for k, idx in enumerate(self.inputs):
            if len(idx) and (idx.min() < 0 or idx.max() >= self.size):
                raise ValueError(f"unsafe regions: property {k}'s inputs must index the {self.size} observation values")
            lo = np.asarray(self.low[k], dtype=np.float64).reshape(-1, len(idx))
            hi = np.asarray(self.high[k], dtype=np.float64).reshape(-1, len(idx))
            if hi.shape != lo.shape or not len(lo):
                raise ValueError(f"unsafe regions: property {k} needs at least one box, lows and highs alike")
            if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi)) and np.all(lo <= hi)):
                raise ValueError(f"unsafe regions: property {k}'s boxes must be finite with low <= high")
            lows.append(lo)
            highs.append(hi)
        self.low, self.high = lows, highs
        # one table over the full observation for the vectorised test: a dropped input is
        # unbounded; each property's bounding box first (most steps are in no region), then
        # the boxes of the properties it holds
        d = self.size
        self._outer_low, self._outer_high = np.full((p, d), -np.inf), np.full((p, d), np.inf)
        boxes_low, boxes_high, owner = [], [], []
        for k, idx in enumerate(self.inputs):
            self._outer_low[k, idx] = self.low[k].min(axis=0)
            self._outer_high[k, idx] = self.high[k].max(axis=0)
            full_low = np.full((len(self.low[k]), d), -np.inf)
            full_high = np.full((len(self.low[k]), d), np.inf)
            full_low[:, idx], full_high[:, idx] = self.low[k], self.high[k]
            boxes_low.append(full_low)
            boxes_high.append(full_high)
            owner.append(np.full(len(full_low), k))
        self._box_low = np.vstack(boxes_low) if p else np.zeros((0, d))
        self._box_high = np.vstack(boxes_high) if p else np.zeros((0, d))
        self._owner = np.concatenate(owner) if p else np.zeros(0, np.int64)
        self._sector_of = np.asarray(self.sectors, dtype=np.int64)

    def __len__(self) -> int:
        """The number of properties with a region."""
        return len(self.sectors)

    @property
    def boxes(self) -> int:
        """The number of boxes over all the regions."""
        return len(self._owner)

    @classmethod
    def empty(cls, size: int) -> UnsafeRegions:
        """No region at all."""
        return cls(size, [], [], [], [])

    def match(self, observation: np.ndarray) -> np.ndarray:
        """The properties (indices, sorted) whose unsafe region holds the flat ``observation``."""
        if not self.sectors:
            return np.zeros(0, np.int64)
        r = np.asarray(observation, dtype=np.float64).ravel()
        if r.shape != (self.size,):
            raise ValueError(f"unsafe regions: an observation of {self.size} values, got shape {r.shape}")
        near = np.all((self._outer_low <= r) & (r <= self._outer_high), axis=1)
        if not near.any():
            return np.zeros(0, np.int64)
        rows = near[self._owner]
        inside = np.all((self._box_low[rows] <= r) & (r <= self._box_high[rows]), axis=1)
        return np.unique(self._owner[rows][inside])

    def matched_sectors(self, observation: np.ndarray) -> np.ndarray:
        """The sectors (sorted, once each) of the properties whose region holds ``observation``."""
        return np.unique(self._sector_of[self.match(observation)])

    def to_json(self) -> dict:
        """A JSON-able record (read back by :meth:`from_json`)."""
        return {
            "format": FORMAT,
            "size": self.size,
            "properties": [
                {"sector": s, "inputs": i.tolist(), "low": lo.tolist(), "high": hi.tolist()}
                for s, i, lo, hi in zip(self.sectors, self.inputs, self.low, self.high, strict=True)
            ],
        }

    @classmethod
    def from_json(cls, record: dict) -> UnsafeRegions:
        """The regions of a record written by :meth:`to_json`; ValueError if it is not one."""
        if not isinstance(record, dict) or record.get("format") != FORMAT:
            raise ValueError(f"not a {FORMAT} record")
        try:
            props = record["properties"]
            return cls(
                int(record["size"]),
                [p["sector"] for p in props],
                [p["inputs"] for p in props],
                [p["low"] for p in props],
                [p["high"] for p in props],
            )
        except (KeyError, TypeError) as err:
            raise ValueError(f"not a {FORMAT} record ({err!r})") from None


def regions_from_boxes(
    observations: list[np.ndarray],
    sectors: list[int],
    boxes: list[tuple[np.ndarray, np.ndarray]],
    odometry_size: int,
    near_range: float,
) -> UnsafeRegions:
    """Regions from, per property, its pair's observation, its closest return's sector and its
    unsafe boxes ``(low, high)`` over the full input; properties without a box are left out."""
    if not near_range > 0:
        raise ValueError(f"near_range must be > 0 (m), got {near_range!r}")
    size = None
    kept_sectors, inputs, lows, highs = [], [], [], []
    for obs, sector, (low, high) in zip(observations, sectors, boxes, strict=True):
        obs = np.asarray(obs, dtype=float).ravel()
        size = len(obs) if size is None else size
        low, high = np.asarray(low, float).reshape(-1, len(obs)), np.asarray(high, float).reshape(-1, len(obs))
        if not len(low):
            continue
        n_sectors = len(obs) - odometry_size - 2
        idx = situation_inputs(obs, n_sectors, odometry_size, near_range, int(sector))
        rows = np.unique(np.hstack([low[:, idx], high[:, idx]]), axis=0)
        kept_sectors.append(int(sector))
        inputs.append(idx)
        lows.append(rows[:, : len(idx)])
        highs.append(rows[:, len(idx) :])
    return UnsafeRegions(size or 0, kept_sectors, inputs, lows, highs)
