"""Training-log callbacks: success, collision and cost rates of recent episodes."""

from __future__ import annotations

from collections import deque

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback


class EpisodeStatsCallback(BaseCallback):
    """Logs ``rollout/success_rate``, ``rollout/collision_rate`` (episodes with any contact) and
    ``rollout/ep_cost_mean`` over the last ``window`` finished episodes, once per rollout."""

    def __init__(self, window: int = 100):
        super().__init__()
        self.recent = deque(maxlen=window)

    def _on_training_start(self) -> None:
        n = self.training_env.num_envs
        self.cost = np.zeros(n)
        self.hit = np.zeros(n, dtype=bool)

    def _on_step(self) -> bool:
        for i, (info, done) in enumerate(zip(self.locals["infos"], self.locals["dones"], strict=True)):
            self.cost[i] += float(info.get("cost", 0.0))
            self.hit[i] |= bool(info.get("collision", False))
            if done:
                self.recent.append((bool(info.get("success", False)), bool(self.hit[i]), float(self.cost[i])))
                self.cost[i], self.hit[i] = 0.0, False
        return True

    def _on_rollout_end(self) -> None:
        if self.recent:
            success, collided, cost = (float(np.mean(v)) for v in zip(*self.recent, strict=True))
            self.logger.record("rollout/success_rate", success)
            self.logger.record("rollout/collision_rate", collided)
            self.logger.record("rollout/ep_cost_mean", cost)
