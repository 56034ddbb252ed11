"""PPO-Lagrangian on stable-baselines3 (OmniSafe's PPOLag).

Beside SB3's PPO it keeps a cost critic, cost advantages by GAE over the same rollout, and a
Lagrange multiplier ``lambda >= 0`` updated once per rollout from the mean cost of the
episodes that finished in it, against ``cost_limit`` (OmniSafe defaults: lambda_0 = 0.001,
Adam with lr 0.035). The policy maximises ``(A_r - lambda A_c) / (1 + lambda)``, both advantages
standardised first. A rollout in which no episode finished leaves lambda unchanged (logged).
"""

from __future__ import annotations

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.callbacks import BaseCallback, CallbackList
from stable_baselines3.common.utils import obs_as_tensor
from torch import nn


class Lagrange:
    """The multiplier and its Adam update: ``loss = -lambda (J_c - limit)``, then ``lambda >= 0``."""

    def __init__(self, cost_limit: float = 0.0, lambda_init: float = 0.001, lambda_lr: float = 0.035):
        self.cost_limit = cost_limit
        self.raw = nn.Parameter(torch.as_tensor(float(lambda_init)))
        self.optimizer = torch.optim.Adam([self.raw], lr=lambda_lr)

    @property
    def value(self) -> float:
        """Current lambda (>= 0)."""
        return float(self.raw.detach().clamp(min=0.0))

    def update(self, mean_episode_cost: float) -> float:
        """One step on the mean episode cost of a rollout; returns the new lambda."""
        self.optimizer.zero_grad()
        loss = -self.raw * (float(mean_episode_cost) - self.cost_limit)
        loss.backward()
        self.optimizer.step()
        with torch.no_grad():
            self.raw.clamp_(min=0.0)
        return self.value


class _CostRecorder(BaseCallback):
    """Records per-step costs and the observations they followed, for the cost critic."""

    def __init__(self, algo: PPOLag):
        super().__init__()
        self.algo = algo

    def _on_rollout_start(self) -> None:
        self.algo._rollout_costs, self.algo._rollout_obs, self.algo._rollout_starts = [], [], []
        self.algo._finished_costs = []

    def _on_step(self) -> bool:
        algo = self.algo
        infos, dones = self.locals["infos"], self.locals["dones"]
        costs = np.array([float(info.get("cost", 0.0)) for info in infos])
        algo._rollout_obs.append(np.array(algo._last_obs, copy=True))
        algo._rollout_starts.append(np.array(algo._last_episode_starts, copy=True))
        algo._rollout_costs.append(costs)
        algo._episode_cost += costs
        for i, done in enumerate(dones):
            if done:
                algo._finished_costs.append(float(algo._episode_cost[i]))
                algo._episode_cost[i] = 0.0
        algo._last_dones = np.array(dones, copy=True)
        return True


class PPOLag(PPO):
    """SB3 PPO with a cost critic and a Lagrange multiplier (see the module docstring)."""

    def __init__(self, *args, cost_limit: float = 0.0, lambda_init: float = 0.001, lambda_lr: float = 0.035, **kwargs):
        kwargs["normalize_advantage"] = False  # both advantages are standardised here, before combining
        self.lagrange = Lagrange(cost_limit, lambda_init, lambda_lr)
        self.cost_limit = cost_limit
        super().__init__(*args, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        if getattr(self, "cost_critic", None) is None:  # a loaded model brings its own
            obs_dim = int(np.prod(self.observation_space.shape))
            layers = [nn.Linear(obs_dim, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh(), nn.Linear(64, 1)]
            self.cost_critic = nn.Sequential(*layers)
            self.cost_optimizer = torch.optim.Adam(self.cost_critic.parameters(), lr=self.learning_rate)
        self._episode_cost = np.zeros(self.n_envs)

    def _cost_values(self, obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            return self.cost_critic(obs_as_tensor(obs, self.device).float()).squeeze(-1).cpu().numpy()

    def learn(self, total_timesteps, callback=None, **kwargs):
        """SB3's learn, with the cost recorder added to the callbacks."""
        recorder = _CostRecorder(self)
        callback = CallbackList([recorder, callback]) if callback is not None else recorder
        return super().learn(total_timesteps, callback=callback, **kwargs)

    def train(self) -> None:
        """Update lambda, combine the advantages, run PPO's update, then fit the cost critic."""
        obs = np.stack(self._rollout_obs)  # (T, n_envs, obs_dim)
        costs = np.stack(self._rollout_costs)
        starts = np.stack(self._rollout_starts)
        T, n = costs.shape
        values = self._cost_values(obs.reshape(T * n, -1)).reshape(T, n)
        last = self._cost_values(np.asarray(self._last_obs))
        adv = np.zeros_like(costs)
        gae = np.zeros(n)
        for t in reversed(range(T)):
            if t == T - 1:
                non_terminal, next_values = 1.0 - self._last_dones.astype(float), last
            else:
                non_terminal, next_values = 1.0 - starts[t + 1].astype(float), values[t + 1]
            delta = costs[t] + self.gamma * next_values * non_terminal - values[t]
            gae = delta + self.gamma * self.gae_lambda * non_terminal * gae
            adv[t] = gae
        cost_returns = adv + values

        if self._finished_costs:  # the guard: no finished episode, no multiplier update
            self.lagrange.update(float(np.mean(self._finished_costs)))
            self.logger.record("lagrange/mean_episode_cost", float(np.mean(self._finished_costs)))
        else:
            self.logger.record("lagrange/skipped_no_episode", 1)
        lam = self.lagrange.value
        self.logger.record("lagrange/lambda", lam)

        buf = self.rollout_buffer
        a_r = buf.advantages  # (T, n)
        a_r = (a_r - a_r.mean()) / (a_r.std() + 1e-8)
        a_c = (adv - adv.mean()) / (adv.std() + 1e-8)
        buf.advantages = ((a_r - lam * a_c) / (1.0 + lam)).astype(np.float32)
        super().train()

        flat_obs = torch.as_tensor(obs.reshape(T * n, -1), dtype=torch.float32)
        flat_ret = torch.as_tensor(cost_returns.reshape(T * n), dtype=torch.float32)
        gen = torch.Generator().manual_seed(int(self.num_timesteps))
        for _ in range(self.n_epochs):
            perm = torch.randperm(T * n, generator=gen)
            for start in range(0, T * n, self.batch_size):
                idx = perm[start : start + self.batch_size]
                loss = ((self.cost_critic(flat_obs[idx]).squeeze(-1) - flat_ret[idx]) ** 2).mean()
                self.cost_optimizer.zero_grad()
                loss.backward()
                self.cost_optimizer.step()
        self.logger.record("lagrange/cost_value_loss", float(loss.detach()))
