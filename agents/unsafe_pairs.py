"""Unsafe (observation, action) pairs met in training: the raw material of the enumeration.

Every step with cost > 0 is recorded with its global step and episode number, deduplicated on
the rounded observation and action, and written to ``unsafe_pairs.npz`` in the run folder
(sorted by step). Beyond ``capacity`` pairs the file keeps a uniform sample of all the distinct
pairs met (reservoir sampling, seeded; its count and state are saved, so a resumed run goes on
sampling): keeping the first ones would leave out what the policy did late in training, which
is what the final policy does.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback


class UnsafePairLogger(BaseCallback):
    """SB3 callback: collect (raw observation, action) wherever the step was a contact.

    A contact is ``info["contact_cost"] > 0`` where a near-collision cost
    (``TrainConfig.cost_margin``) widened ``info["cost"]``, else ``info["cost"] > 0``: the pairs
    are the paper's unsafe pairs, collisions, whatever cost the policy trains on.
    """

    def __init__(
        self,
        path: Path | str,
        capacity: int = 50_000,
        decimals: int = 3,
        seed: int = 0,
        action_bounds: tuple[np.ndarray, np.ndarray] | None = None,
    ):
        super().__init__()
        # the task's action bounds when the policy acts in [-1, 1] (TrainConfig.unit_actions):
        # pairs are kept in the task's units, as the enumeration and the filter read them
        self.action_bounds = None if action_bounds is None else tuple(np.asarray(b, float) for b in action_bounds)
        self.path = Path(path)
        self.capacity = capacity
        self.decimals = decimals
        self._rng = np.random.default_rng(seed)
        self._seen: set[bytes] = set()
        self._keys: list[bytes] = []  # the key of each kept pair, to forget it when it is replaced
        self.distinct = 0  # distinct pairs met, kept or not
        self.obs, self.actions, self.steps, self.episodes = [], [], [], []

    def _on_training_start(self) -> None:
        next_episode = 0
        if self.path.exists():  # a resumed run goes on from what it had
            with np.load(self.path) as data:
                for o, a, s, e in zip(data["obs"], data["actions"], data["steps"], data["episodes"], strict=True):
                    self._keep(len(self.obs), self._key(o, a), o, a, int(s), int(e))
                self.distinct = int(data["distinct"]) if "distinct" in data else len(self.obs)
                next_episode = int(data["next_episode"]) if "next_episode" in data else 0
                if "rng_state" in data:
                    self._rng.bit_generator.state = json.loads(str(data["rng_state"]))
        n = self.training_env.num_envs
        first = max(max(self.episodes, default=-1) + 1, next_episode)
        self._current = np.arange(first, first + n)  # episode id running in each env
        self._next_id = first + n
        env = self.training_env
        # the observations the first actions will be taken on (never reset the env here)
        self._last_raw = np.array(env.get_original_obs() if hasattr(env, "get_original_obs") else self.model._last_obs)

    def _key(self, obs, action) -> bytes:
        return np.round(np.concatenate([obs, action]), self.decimals).tobytes()

    def _keep(self, slot: int, key: bytes, obs, action, step: int, episode: int) -> None:
        row = (np.asarray(obs, dtype=np.float64), np.asarray(action, dtype=np.float64), step, episode)
        if slot == len(self.obs):
            self._keys.append(key)
            for column, value in zip((self.obs, self.actions, self.steps, self.episodes), row, strict=True):
                column.append(value)
        else:
            self._seen.discard(self._keys[slot])
            self._keys[slot] = key
            for column, value in zip((self.obs, self.actions, self.steps, self.episodes), row, strict=True):
                column[slot] = value
        self._seen.add(key)

    def _add(self, obs, action, step: int, episode: int) -> None:
        key = self._key(obs, action)
        if key in self._seen:
            return
        self.distinct += 1
        if len(self.obs) < self.capacity:
            self._keep(len(self.obs), key, obs, action, step, episode)
            return
        slot = int(self._rng.integers(self.distinct))  # Algorithm R: keep with chance capacity / distinct
        if slot < self.capacity:
            self._keep(slot, key, obs, action, step, episode)

    def _on_step(self) -> bool:
        infos, dones = self.locals["infos"], self.locals["dones"]
        env = self.training_env
        raw = env.get_original_obs() if hasattr(env, "get_original_obs") else self.locals["new_obs"]
        actions = np.asarray(self.locals.get("clipped_actions", self.locals["actions"]), dtype=np.float64)
        if self.action_bounds is not None:
            low, high = self.action_bounds
            actions = low + (np.clip(actions, -1.0, 1.0) + 1.0) * (high - low) / 2
        for i, info in enumerate(infos):
            if info.get("contact_cost", info.get("cost", 0.0)) > 0:
                # the pair is the observation the action was taken on, and that action
                self._add(self._last_raw[i], actions[i], int(self.num_timesteps), int(self._current[i]))
            if dones[i]:
                self._current[i] = self._next_id
                self._next_id += 1
        self._last_raw = np.array(raw, copy=True)
        return True

    def save(self) -> Path:
        """Write the pairs kept so far, sorted by step, with the sampler's state."""
        self.path.parent.mkdir(parents=True, exist_ok=True)
        obs_dim = int(np.prod(self.training_env.observation_space.shape))
        act_dim = int(np.prod(self.training_env.action_space.shape))
        order = np.argsort(np.array(self.steps, dtype=np.int64), kind="stable")
        np.savez_compressed(
            self.path,
            obs=np.array(self.obs, dtype=np.float64).reshape(len(self.obs), obs_dim)[order],
            actions=np.array(self.actions, dtype=np.float64).reshape(len(self.actions), act_dim)[order],
            steps=np.array(self.steps, dtype=np.int64)[order],
            episodes=np.array(self.episodes, dtype=np.int64)[order],
            distinct=np.int64(self.distinct),
            next_episode=np.int64(getattr(self, "_next_id", 0)),
            rng_state=json.dumps(self._rng.bit_generator.state),
        )
        return self.path

    def _on_rollout_end(self) -> None:
        self.save()

    def _on_training_end(self) -> None:
        self.save()
