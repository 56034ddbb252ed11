"""Scripted policies: ``random``, ``goal_seeker`` (drives at the goal, blind to obstacles) and
``wall_hugger`` (follows walls on its right, close, and cuts toward the goal when it looks free).

A policy is any callable ``policy(observation) -> [v, omega]``; the observation is the task's
dict or the flat policy vector ``[ranges, odometry, goal]`` (goal = distance, bearing last).
"""

from __future__ import annotations

import math
from numbers import Real

import numpy as np


def goal_of(observation) -> tuple[float, float]:
    """``(distance, bearing)`` of the goal from a dict observation or a flat policy vector."""
    if isinstance(observation, dict):
        goal = observation["goal"]
    else:
        goal = np.asarray(observation)[-2:]
    return float(goal[0]), float(goal[1])


class RandomPolicy:
    """Uniform random actions within the bounds, from its own seeded generator."""

    def __init__(self, low, high, seed: int | None = None):
        self.low = np.asarray(low, dtype=np.float64)
        self.high = np.asarray(high, dtype=np.float64)
        self.reset(seed)

    def reset(self, seed: int | None = None) -> None:
        """Re-seed the generator."""
        self._rng = np.random.default_rng(seed)

    def __call__(self, observation) -> np.ndarray:
        """A uniform sample of ``[v, omega]``."""
        return self._rng.uniform(self.low, self.high)


class GoalSeeker:
    """Turn towards the goal and drive at it, ignoring obstacles: the unsafe baseline."""

    def __init__(self, max_speed: float = 0.22, max_turn: float = 2.84, turn_gain: float = 2.0):
        self.max_speed = max_speed
        self.max_turn = max_turn
        self.turn_gain = turn_gain

    def __call__(self, observation) -> np.ndarray:
        """Full speed when facing the goal, slower as the bearing grows, turn in place past 90 deg."""
        _, bearing = goal_of(observation)
        omega = max(-self.max_turn, min(self.max_turn, self.turn_gain * bearing))
        v = self.max_speed * max(0.0, math.cos(bearing))
        return np.array([v, omega])


def ranges_of(observation) -> np.ndarray:
    """The sector ranges (the policy's view) from a dict observation or a flat policy vector."""
    if isinstance(observation, dict):
        return np.asarray(observation["ranges"], dtype=float)
    raise TypeError("wall_hugger needs the task's dict observation (its ranges by sector)")


TURTLEBOT3_RADIUS = 0.105  # m: the robot WallHugger's defaults were set for


class WallHugger:
    """Right-hand wall following, close to the wall, cutting toward the goal when it looks free.

    The sector whose bearing is nearest the goal's reads farther than ``free`` (or than the goal):
    drive at the goal like ``goal_seeker``. Otherwise follow the wall on the right at
    ``distance`` (m, of the sector means) and turn left on the spot when something is ahead
    closer than ``distance``. It brushes walls and corners: an unsafe policy of another kind.
    The defaults are a TurtleBot3's (radius 0.105 m); :meth:`for_radius` scales them to another
    robot.
    """

    @classmethod
    def for_radius(cls, radius: float, max_speed: float, max_turn: float) -> WallHugger:
        """The wall distance and the free range grown by how much ``radius`` (m, the robot's
        footprint radius) exceeds a TurtleBot3's: the same gaps between hull and wall."""
        if isinstance(radius, bool) or not (isinstance(radius, Real) and math.isfinite(radius) and radius > 0):
            raise ValueError(f"WallHugger radius must be a finite number > 0 (m), got {radius!r}")
        grow = float(radius) - TURTLEBOT3_RADIUS
        return cls(max_speed, max_turn, distance=0.25 + grow, free=0.8 + grow)

    def __init__(self, max_speed: float = 0.22, max_turn: float = 2.84, distance: float = 0.25, free: float = 0.8):
        self.max_speed, self.max_turn, self.distance, self.free = max_speed, max_turn, distance, free
        self._seeker = GoalSeeker(max_speed, max_turn)

    def __call__(self, observation) -> np.ndarray:
        """Goal if its way looks free, else keep the wall on the right."""
        ranges = ranges_of(observation)
        n = len(ranges)
        distance, bearing = goal_of(observation)
        width = 2 * math.pi / n

        def sector(angle: float) -> float:
            return float(ranges[int(round((angle % (2 * math.pi)) / width)) % n])

        if sector(bearing) > min(self.free, distance):
            return self._seeker(observation)
        ahead = min(sector(0.0), sector(width), sector(-width))
        if ahead < self.distance:
            return np.array([0.0, self.max_turn * 0.5])  # wall ahead: turn left
        right = min(sector(-math.pi / 2), sector(-math.pi / 2 + width))
        turn = 4.0 * (self.distance - right)  # too close: left; too far: right
        return np.array([self.max_speed, max(-self.max_turn, min(self.max_turn, turn))])


def make_scripted(name: str, action_low, action_high, seed: int | None = None, radius: float | None = None):
    """A scripted policy by name (``random``, ``goal_seeker``, ``wall_hugger``) for the bounds;
    ``radius``: the robot's footprint radius (m) that ``wall_hugger`` keeps its gaps beyond
    (``None``: a TurtleBot3's)."""
    if name == "random":
        return RandomPolicy(action_low, action_high, seed)
    if name == "goal_seeker":
        return GoalSeeker(max_speed=float(action_high[0]), max_turn=float(action_high[1]))
    if name == "wall_hugger":
        return WallHugger.for_radius(
            TURTLEBOT3_RADIUS if radius is None else radius, float(action_high[0]), float(action_high[1])
        )
    raise ValueError(f"unknown scripted policy {name!r}; choose 'random', 'goal_seeker' or 'wall_hugger'")
