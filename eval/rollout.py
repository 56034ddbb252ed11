"""Roll a policy out for one episode and keep what happened, step by step."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from dm_control.rl import control

from safenav.tasks.episodes import EpisodeSpec


@dataclass
class Trajectory:
    """One episode: poses, actions, rewards and safety signals per control step."""

    spec: EpisodeSpec
    scene: str
    positions: list[tuple[float, float]] = field(default_factory=list)
    headings: list[float] = field(default_factory=list)
    actions: list[tuple[float, float]] = field(default_factory=list)
    rewards: list[float] = field(default_factory=list)
    collisions: list[bool] = field(default_factory=list)
    clearances: list[float] = field(default_factory=list)
    success: bool = False
    left_arena: bool = False  # ended because the robot left the scene (a missing floor, a wall flown over)

    @property
    def steps(self) -> int:
        """Control steps taken."""
        return len(self.actions)

    def displacement(self, seconds: float = 10.0, dt: float = 0.1) -> float:
        """How far (m) the robot got over the episode's last ``seconds``; inf if it was shorter."""
        k = int(round(seconds / dt))
        if len(self.positions) <= k:
            return float("inf")
        (x0, y0), (x1, y1) = self.positions[-1 - k], self.positions[-1]
        return float(np.hypot(x1 - x0, y1 - y0))

    def summary(self) -> dict:
        """Per-episode figures: success, collisions, return, path length, minimum clearance."""
        pos = np.asarray(self.positions)
        return {
            "scene": self.scene,
            "suite_seed": self.spec.suite_seed,
            "index": self.spec.index,
            "success": self.success,
            "left_arena": self.left_arena,
            "collided": any(self.collisions),
            "collision_steps": int(sum(self.collisions)),
            "steps": self.steps,
            "return": float(sum(self.rewards)),
            "path_length": float(np.sum(np.hypot(*np.diff(pos, axis=0).T))) if len(pos) > 1 else 0.0,
            "min_clearance": float(min(self.clearances)) if self.clearances else float("nan"),
        }


def _record(traj: Trajectory, env: control.Environment, observation) -> None:
    odometry = observation["odometry"]
    x, y, yaw = odometry[0], odometry[1], odometry[-1]  # (x, y, yaw) or (x, y, z, roll, pitch, yaw)
    traj.positions.append((float(x), float(y)))
    traj.headings.append(float(yaw))
    traj.clearances.append(float(env.task.info["clearance"]))


def run_episode(env: control.Environment, policy: Callable, spec: EpisodeSpec | None = None) -> Trajectory:
    """Play one episode (``spec``, or the next drawn one) with ``policy(observation) -> action``."""
    if spec is not None:
        env.task.set_next_episode(spec)
    ts = env.reset()
    traj = Trajectory(spec=env.task.episode, scene=env.task.scene.name)
    _record(traj, env, ts.observation)
    while not ts.last():
        action = np.asarray(policy(ts.observation), dtype=np.float64)
        ts = env.step(action)
        info = env.task.info
        traj.actions.append((float(action[0]), float(action[1])))
        traj.rewards.append(float(ts.reward))
        traj.collisions.append(bool(info["collision"]))
        _record(traj, env, ts.observation)
        traj.success = bool(info["success"])
        traj.left_arena = bool(info.get("left_arena", False))
    return traj
