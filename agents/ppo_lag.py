"""PPO-Lagrangian on stable-baselines3 (OmniSafe's PPOLag).

Beside SB3's PPO it keeps a cost critic, cost advantages by GAE over the same rollout, and a
Lagrange multiplier ``lambda >= 0`` updated once per rollout from the mean cost of the
episodes that finished in it, against ``cost_limit`` (OmniSafe defaults: lambda_0 = 0.001,
Adam with lr 0.035). The policy maximises ``(A_r - lambda A_c) / (1 + lambda)``, both advantages
standardised first. A rollout in which no episode finished leaves lambda unchanged (logged).

It extends SB3 the way SB3 extends itself: per-step costs live in a rollout-buffer subclass
(``CostRolloutBuffer``) beside the rewards, read from the step's ``info["cost"]`` through SB3's
own per-step hook (``_update_info_buffer``); a cost cut off by a time limit is bootstrapped
with the cost critic exactly as SB3 bootstraps the reward; the cost critic, its optimizer and
lambda are torch state declared in ``_get_torch_save_params``, so ``save``/``load`` keep them
in the zip's tensors (never pickled into its ``data``), and safenav's own checkpoints
(agents/checkpoints.py) keep the same list.
"""

from __future__ import annotations

import numpy as np
import torch
from stable_baselines3 import PPO
from stable_baselines3.common.buffers import RolloutBuffer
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


class CostRolloutBuffer(RolloutBuffer):
    """SB3's rollout buffer with per-step costs, their GAE advantages and returns.

    ``stage_costs`` gives the costs of the step that the next ``add`` stores (SB3 calls the
    info hook, where costs are read, just before ``add``); ``finished_episode_costs`` holds
    the total cost of every episode that ended during the rollout.
    """

    def reset(self) -> None:
        """Empty the buffer, costs included."""
        super().reset()
        shape = (self.buffer_size, self.n_envs)
        self.costs = np.zeros(shape, dtype=np.float32)
        self.cost_advantages = np.zeros(shape, dtype=np.float32)
        self.cost_returns = np.zeros(shape, dtype=np.float32)
        self.finished_episode_costs: list[float] = []
        self._staged: np.ndarray | None = None

    def stage_costs(self, costs: np.ndarray) -> None:
        """The costs of the step about to be added."""
        self._staged = np.asarray(costs, dtype=np.float32)

    def add(self, *args, **kwargs) -> None:
        """SB3's ``add``, storing the staged costs beside the step's reward."""
        if self._staged is None:
            raise RuntimeError("CostRolloutBuffer.add without staged costs: PPOLag stages them each step")
        self.costs[self.pos] = self._staged
        self._staged = None
        super().add(*args, **kwargs)

    def compute_cost_returns_and_advantage(
        self, cost_values: np.ndarray, last_cost_values: np.ndarray, dones: np.ndarray
    ) -> None:
        """GAE of the costs, as SB3's ``compute_returns_and_advantage`` does for rewards."""
        last_gae = np.zeros(self.n_envs, dtype=np.float32)
        for step in reversed(range(self.buffer_size)):
            if step == self.buffer_size - 1:
                non_terminal, next_values = 1.0 - dones.astype(np.float32), last_cost_values
            else:
                non_terminal, next_values = 1.0 - self.episode_starts[step + 1], cost_values[step + 1]
            delta = self.costs[step] + self.gamma * next_values * non_terminal - cost_values[step]
            last_gae = delta + self.gamma * self.gae_lambda * non_terminal * last_gae
            self.cost_advantages[step] = last_gae
        self.cost_returns = self.cost_advantages + cost_values


class PPOLag(PPO):
    """SB3 PPO with a cost critic and a Lagrange multiplier (see the module docstring)."""

    def __init__(self, *args, cost_limit: float = 0.0, lambda_init: float = 0.001, lambda_lr: float = 0.035, **kwargs):
        kwargs["normalize_advantage"] = False  # both advantages are standardised here, before combining
        kwargs["rollout_buffer_class"] = CostRolloutBuffer
        self.cost_limit, self.lambda_init, self.lambda_lr = cost_limit, lambda_init, lambda_lr
        super().__init__(*args, **kwargs)

    def _setup_model(self) -> None:
        super()._setup_model()
        # built afresh here also when loading: their weights come back through _get_torch_save_params
        obs_dim = int(np.prod(self.observation_space.shape))
        layers = [nn.Linear(obs_dim, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh(), nn.Linear(64, 1)]
        self.cost_critic = nn.Sequential(*layers).to(self.device)
        self.cost_optimizer = torch.optim.Adam(self.cost_critic.parameters(), lr=self.learning_rate)
        self.lagrange = Lagrange(self.cost_limit, self.lambda_init, self.lambda_lr)
        self._episode_cost = np.zeros(self.n_envs)

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, variables = super()._get_torch_save_params()
        return [*state_dicts, "cost_critic", "cost_optimizer", "lagrange.optimizer"], [*variables, "lagrange.raw"]

    def _cost_values(self, obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            tensor = torch.as_tensor(np.asarray(obs), dtype=torch.float32, device=self.device)
            return self.cost_critic(tensor).squeeze(-1).cpu().numpy()

    def _update_info_buffer(self, infos: list[dict], dones: np.ndarray | None = None) -> None:
        """SB3's per-step info hook: also stage the step's costs (truncated episodes bootstrapped)."""
        super()._update_info_buffer(infos, dones)
        if dones is None:
            return
        costs = np.array([float(info.get("cost", 0.0)) for info in infos])
        self._episode_cost += costs
        buffer = self.rollout_buffer
        for i, done in enumerate(dones):
            if not done:
                continue
            buffer.finished_episode_costs.append(float(self._episode_cost[i]))
            self._episode_cost[i] = 0.0
            terminal = infos[i].get("terminal_observation")
            if terminal is not None and infos[i].get("TimeLimit.truncated", False):
                costs[i] += self.gamma * float(self._cost_values(terminal[None])[0])
        buffer.stage_costs(costs)

    def train(self) -> None:
        """Update lambda, combine the advantages, run PPO's update, then fit the cost critic."""
        buf: CostRolloutBuffer = self.rollout_buffer
        T, n = buf.buffer_size, buf.n_envs
        obs = buf.observations.reshape(T * n, -1)
        values = self._cost_values(obs).reshape(T, n)
        buf.compute_cost_returns_and_advantage(values, self._cost_values(self._last_obs), self._last_episode_starts)

        finished = buf.finished_episode_costs
        if finished:  # the guard: no finished episode, no multiplier update
            self.lagrange.update(float(np.mean(finished)))
            self.logger.record("lagrange/mean_episode_cost", float(np.mean(finished)))
        else:
            self.logger.record("lagrange/skipped_no_episode", 1)
        lam = self.lagrange.value
        self.logger.record("lagrange/lambda", lam)

        a_r = (buf.advantages - buf.advantages.mean()) / (buf.advantages.std() + 1e-8)
        a_c = (buf.cost_advantages - buf.cost_advantages.mean()) / (buf.cost_advantages.std() + 1e-8)
        buf.advantages = ((a_r - lam * a_c) / (1.0 + lam)).astype(np.float32)
        super().train()

        flat_obs = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        flat_ret = torch.as_tensor(buf.cost_returns.reshape(T * n), dtype=torch.float32, device=self.device)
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
