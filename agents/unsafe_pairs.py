"""Unsafe (observation, action) pairs met in training: the raw material of the enumeration.

Every step with cost > 0 is recorded with its global step and episode number, deduplicated on
the rounded observation and action, up to ``capacity`` pairs (the first ones kept), and written
to ``unsafe_pairs.npz`` in the run folder.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback


class UnsafePairLogger(BaseCallback):
    """SB3 callback: collect (raw observation, action) wherever ``info["cost"] > 0``."""

    def __init__(self, path: Path | str, capacity: int = 50_000, decimals: int = 3):
        super().__init__()
        self.path = Path(path)
        self.capacity = capacity
        self.decimals = decimals
        self._seen: set[bytes] = set()
        self.obs, self.actions, self.steps, self.episodes = [], [], [], []

    def _on_training_start(self) -> None:
        if self.path.exists():  # a resumed run keeps what it had
            with np.load(self.path) as data:
                for o, a, s, e in zip(data["obs"], data["actions"], data["steps"], data["episodes"], strict=True):
                    self._add(o, a, int(s), int(e))
        n = self.training_env.num_envs
        first = max(self.episodes, default=-1) + 1
        self._current = np.arange(first, first + n)  # episode id running in each env
        self._next_id = first + n
        env = self.training_env
        # the observations the first actions will be taken on (never reset the env here)
        self._last_raw = np.array(env.get_original_obs() if hasattr(env, "get_original_obs") else self.model._last_obs)

    def _add(self, obs, action, step: int, episode: int) -> None:
        key = np.round(np.concatenate([obs, action]), self.decimals).tobytes()
        if key in self._seen or len(self.obs) >= self.capacity:
            return
        self._seen.add(key)
        self.obs.append(np.asarray(obs, dtype=np.float64))
        self.actions.append(np.asarray(action, dtype=np.float64))
        self.steps.append(step)
        self.episodes.append(episode)

    def _on_step(self) -> bool:
        infos, dones = self.locals["infos"], self.locals["dones"]
        env = self.training_env
        raw = env.get_original_obs() if hasattr(env, "get_original_obs") else self.locals["new_obs"]
        actions = self.locals.get("clipped_actions", self.locals["actions"])
        for i, info in enumerate(infos):
            if info.get("cost", 0.0) > 0:
                # the pair is the observation the action was taken on, and that action
                self._add(self._last_raw[i], actions[i], int(self.num_timesteps), int(self._current[i]))
            if dones[i]:
                self._current[i] = self._next_id
                self._next_id += 1
        self._last_raw = np.array(raw, copy=True)
        return True

    def save(self) -> Path:
        """Write the pairs collected so far."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        obs_dim = int(np.prod(self.training_env.observation_space.shape))
        act_dim = int(np.prod(self.training_env.action_space.shape))
        np.savez_compressed(
            self.path,
            obs=np.array(self.obs, dtype=np.float64).reshape(len(self.obs), obs_dim),
            actions=np.array(self.actions, dtype=np.float64).reshape(len(self.actions), act_dim),
            steps=np.array(self.steps, dtype=np.int64),
            episodes=np.array(self.episodes, dtype=np.int64),
        )
        return self.path

    def _on_rollout_end(self) -> None:
        self.save()

    def _on_training_end(self) -> None:
        self.save()
