"""Training callbacks: success, collision and cost rates of recent episodes; the run's status file."""

from __future__ import annotations

import json
import os
import time
from collections import deque
from pathlib import Path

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


STATUS_FILE = "status.json"


def write_status(run_dir: Path, timesteps: int, total: int, wall_s: float | None = None) -> None:
    """Record how far a run is (``status.json``, replaced atomically so a reader never sees half)."""
    status = {"timesteps": int(timesteps), "total": int(total), "time": time.time()}
    if wall_s is not None:
        status["wall_s"] = float(wall_s)
    tmp = run_dir / (STATUS_FILE + ".tmp")
    tmp.write_text(json.dumps(status))
    os.replace(tmp, run_dir / STATUS_FILE)


def read_status(run_dir: Path) -> dict | None:
    """A run's last recorded progress, or None before it first wrote one."""
    try:
        return json.loads((Path(run_dir) / STATUS_FILE).read_text())
    except (OSError, ValueError):
        return None


class RunStatusCallback(BaseCallback):
    """Keeps ``status.json`` in the run folder current (each rollout), for progress bars, with the
    training wall time summed over the run's segments (``wall_s``; a resumed run adds to it)."""

    def __init__(self, run_dir: Path, total: int):
        super().__init__()
        self.run_dir, self.total = Path(run_dir), total

    def _write(self) -> None:
        write_status(self.run_dir, self.num_timesteps, self.total, self._before + time.monotonic() - self._start)

    def _on_training_start(self) -> None:
        self._before = float((read_status(self.run_dir) or {}).get("wall_s", 0.0))
        self._start = time.monotonic()
        self._write()

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        self._write()

    def _on_training_end(self) -> None:
        self._write()
