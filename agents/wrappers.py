"""Reward shaping for training: PPO_penalty's collision penalty as a Gymnasium wrapper."""

from __future__ import annotations

import gymnasium


class CostPenaltyWrapper(gymnasium.Wrapper):
    """``reward - weight * info["cost"]`` each step (the paper's PPO_penalty: weight 0.01).

    The unshaped reward stays available as ``info["reward_raw"]``.
    """

    def __init__(self, env: gymnasium.Env, weight: float = 0.01):
        super().__init__(env)
        if weight < 0:
            raise ValueError(f"penalty weight must be >= 0, got {weight}")
        self.weight = weight

    def step(self, action):
        """Step, then subtract the weighted cost."""
        obs, reward, terminated, truncated, info = self.env.step(action)
        info["reward_raw"] = reward
        return obs, reward - self.weight * float(info["cost"]), terminated, truncated, info
