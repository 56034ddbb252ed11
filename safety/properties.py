"""Safety properties around the unsafe (observation, action) pairs met in training.

The paper defines one property per unsafe pair by hand: an input region around the unsafe
state and the output that is unsafe there. Here that is automated, per pair:

* **input box**: the observation ± a :class:`Neighbourhood` (each range sector, position,
  yaw, the boat's other odometry, goal distance and bearing), ranges kept inside the limits of
  the task's lidar (``range_limits``: the TurtleBot3's 0.12–3.5 m, the boat's 0.2–8 m);
* **unsafe output** ("approach"): the action moves the robot's look-ahead point towards the
  closest return of the pair (the obstacle it hit) faster than ``approach_speed``. In the robot
  frame the obstacle is at ``d = r [cos β, sin β] + lidar offset − [l, 0]`` from the look-ahead
  point, which moves at ``[v, l ω]``, so the condition is the linear row
  ``d_x v + l d_y ω > approach_speed |d|`` — one row of a :class:`~safety.enumeration.Property`.

Pairs are thinned before enumeration: one per cell of ``cell`` metres and per sector of the
closest return (the first met), at most ``max_properties``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from safenav.safety.enumeration import Property
from safenav.safety.filter import FilterConfig


@dataclass(frozen=True)
class Neighbourhood:
    """Half-widths of the input box around an unsafe observation."""

    ranges: float = 0.1  # m, every sector
    position: float = 0.25  # m, x and y
    yaw: float = 0.2  # rad
    other_odometry: float = 0.05  # z (m), roll, pitch (rad): the boat only
    goal_distance: float = 0.25  # m
    goal_bearing: float = 0.2  # rad
    approach_speed: float = 0.02  # m/s towards the obstacle that counts as unsafe


def half_widths(config: FilterConfig, hood: Neighbourhood) -> np.ndarray:
    """The box half-width of every entry of the flat observation ``[ranges, odometry, goal]``."""
    odometry = np.full(config.odometry_size, hood.other_odometry)
    odometry[:2] = hood.position
    odometry[-1] = hood.yaw
    return np.concatenate([np.full(config.sectors, hood.ranges), odometry, [hood.goal_distance, hood.goal_bearing]])


def approach_property(
    observation: np.ndarray,
    config: FilterConfig,
    range_limits: tuple[float, float],
    hood: Neighbourhood | None = None,
    name: str = "",
) -> Property:
    """The property "around this observation, never approach its closest return"."""
    hood = hood or Neighbourhood()
    obs = np.asarray(observation, dtype=np.float64).ravel()
    expected = config.sectors + config.odometry_size + 2
    if obs.shape != (expected,) or not np.all(np.isfinite(obs)):
        raise ValueError(f"an unsafe observation must be {expected} finite values, got shape {obs.shape}")
    lo_r, hi_r = (float(v) for v in range_limits)
    if not 0 <= lo_r < hi_r:
        raise ValueError(f"range_limits must be (min, max) with 0 <= min < max, got {range_limits}")
    widths = half_widths(config, hood)
    low, high = obs - widths, obs + widths
    s = config.sectors
    low[:s], high[:s] = np.clip(low[:s], lo_r, hi_r), np.clip(high[:s], lo_r, hi_r)
    low[-2] = max(low[-2], 0.0)  # a distance
    sector = int(np.argmin(obs[:s]))
    r, bearing = obs[sector], config.bearings[sector]
    d = r * np.array([np.cos(bearing), np.sin(bearing)]) + np.asarray(config.lidar_offset) - [config.lookahead, 0.0]
    A = np.array([[d[0], config.lookahead * d[1]]])
    b = np.array([hood.approach_speed * float(np.linalg.norm(d))])
    meta = {"sector": sector, "range": float(r), "x": float(obs[s]), "y": float(obs[s + 1])}
    return Property(low, high, A, b, name=name, meta=meta)


def representative_pairs(
    observations: np.ndarray,
    config: FilterConfig,
    cell: float = 0.25,
    max_properties: int | None = None,
    seed: int = 0,
) -> np.ndarray:
    """Indices of the pairs to enumerate: one per (x cell, y cell, closest sector), in index order.

    Each group's pair, and with ``max_properties`` the groups kept, are drawn uniformly (seeded):
    the pairs come in training-step order, and taking the first would keep the policy's first
    steps of training, undoing the reservoir sample that collected them.
    """
    obs = np.asarray(observations, dtype=np.float64)
    s = config.sectors
    finite = np.flatnonzero(np.all(np.isfinite(obs), axis=1))
    keys = np.column_stack(
        [np.floor(obs[finite, s] / cell), np.floor(obs[finite, s + 1] / cell), np.argmin(obs[finite, :s], axis=1)]
    )
    rng = np.random.default_rng(seed)
    _, group = np.unique(keys, axis=0, return_inverse=True)
    group = group.ravel()
    order = rng.permutation(len(finite))  # a uniform member per group: the first in a random order
    _, first = np.unique(group[order], return_index=True)
    chosen = finite[order[first]]
    if max_properties is not None and max_properties < len(chosen):
        chosen = rng.choice(chosen, size=max_properties, replace=False)
    return np.sort(chosen)


def properties_from_pairs(
    observations: np.ndarray,
    config: FilterConfig,
    range_limits: tuple[float, float],
    hood: Neighbourhood | None = None,
    cell: float = 0.25,
    max_properties: int | None = None,
) -> list[Property]:
    """One approach property per representative unsafe pair (see :func:`representative_pairs`)."""
    chosen = representative_pairs(observations, config, cell, max_properties)
    props = [approach_property(observations[i], config, range_limits, hood, name=f"pair{i}") for i in chosen]
    for i, prop in zip(chosen, props, strict=True):
        prop.meta["pair"] = int(i)  # the row of ``observations`` it was built around
    return props
