"""Scripted policies: ``random`` and ``goal_seeker`` (drives at the goal, blind to obstacles).

A policy is any callable ``policy(observation) -> [v, omega]``; the observation is the task's
dict or the flat policy vector ``[ranges, odometry, goal]`` (goal = distance, bearing last).
"""

from __future__ import annotations

import math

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


def make_scripted(name: str, action_low, action_high, seed: int | None = None):
    """A scripted policy by name (``random`` or ``goal_seeker``) for the given action bounds."""
    if name == "random":
        return RandomPolicy(action_low, action_high, seed)
    if name == "goal_seeker":
        return GoalSeeker(max_speed=float(action_high[0]), max_turn=float(action_high[1]))
    raise ValueError(f"unknown scripted policy {name!r}; choose 'random' or 'goal_seeker'")
