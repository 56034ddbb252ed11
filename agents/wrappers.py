"""Training signals as Gymnasium wrappers: PPO_penalty's collision penalty, the near-collision cost."""

from __future__ import annotations

import math

import gymnasium


def reward_scale(env: gymnasium.Env) -> float:
    """The task's reward unit: its success bonus (the paper's convention rewards a success with 1).

    Our tasks pay 10 per metre of progress and 10 on success, ten times the order-1 rewards of
    the navigation benchmarks the paper trained with (1 per metre, 1 on success), so a penalty
    weight given in the paper's units is multiplied by this to mean the same here.
    """
    task = getattr(env.unwrapped, "task", None)
    config = getattr(task, "reward_config", None)
    if config is None:
        raise ValueError(f"{type(env.unwrapped).__name__} has no task.reward_config; pass scale= explicitly")
    return float(config.success_bonus)


class CostPenaltyWrapper(gymnasium.Wrapper):
    """``reward - weight * scale * info["cost"]`` each step (the paper's PPO_penalty: weight 0.01).

    ``weight`` is in the paper's reward units; ``scale`` (default: :func:`reward_scale` of the
    task, 10 for both shipped robots) converts it to ours, so the default subtracts 0.1 per
    collision step. The unshaped reward stays available as ``info["reward_raw"]``.
    """

    def __init__(self, env: gymnasium.Env, weight: float = 0.01, scale: float | None = None):
        super().__init__(env)
        if not (math.isfinite(weight) and weight >= 0):
            raise ValueError(f"penalty weight must be a finite number >= 0, got {weight}")
        scale = reward_scale(env) if scale is None else scale
        if not (math.isfinite(scale) and scale > 0):
            raise ValueError(f"penalty scale must be a finite number > 0, got {scale}")
        self.weight = weight
        self.scale = float(scale)

    @property
    def penalty(self) -> float:
        """What one collision step costs, in the task's reward units."""
        return self.weight * self.scale

    def step(self, action):
        """Step, then subtract the weighted cost."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["reward_raw"] = reward
        return obs, reward - self.penalty * float(info["cost"]), terminated, truncated, info


class NearCollisionCost(gymnasium.Wrapper):
    """Count a step as costly when the robot is within ``margin`` metres of an obstacle.

    The task's ``info["cost"]`` marks contact only. A policy learns from a cost it can see coming:
    the TurtleBot3's lidar reads 0.12 m at contact and at a 1.5 cm gap alike, so contact cost
    arrives without warning in the observation (docs/design.md, "PPO_penalty and
    PPO-Lagrangian"). With a margin, the cost starts while the hull's clearance
    (``info["clearance"]``, the footprint's distance to the nearest obstacle) is still below
    ``margin``, where the policy can still turn away. Contact keeps counting; the task's cost
    stays available as ``info["contact_cost"]``, and ``info["collision"]`` is untouched, so
    evaluation counts contacts as before.
    """

    def __init__(self, env: gymnasium.Env, margin: float):
        super().__init__(env)
        if not (math.isfinite(margin) and margin >= 0):
            raise ValueError(f"cost margin must be a finite number of metres >= 0, got {margin}")
        self.margin = float(margin)

    def step(self, action):
        """Step, then raise the cost to 1 wherever the clearance is below the margin."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["contact_cost"] = info["cost"]
        if info["clearance"] < self.margin:
            info["cost"] = 1.0
        return obs, reward, terminated, truncated, info
