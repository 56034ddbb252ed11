"""dm_control navigation tasks of safenav and their registry.

>>> from safenav import tasks
>>> env = tasks.load("turtlebot3", "goal", task_kwargs={"scene": "open_room", "random": 0})
"""

import os

# headless by default: dm_control picks its GL backend at import time
os.environ.setdefault("MUJOCO_GL", "egl")

from safenav.tasks import aquatic_drone, turtlebot3  # noqa: F401  (register their tasks)
from safenav.tasks.episodes import EpisodeSpec, SpawnRules, episode_spec
from safenav.tasks.lidar import LidarConfig
from safenav.tasks.navigation import POLICY_KEYS, RewardConfig, policy_vector
from safenav.tasks.registry import UnknownTaskError, load, names
from safenav.tasks.scene import Scene, SceneError, SceneWarning, load_scene

__all__ = [
    "EpisodeSpec",
    "LidarConfig",
    "POLICY_KEYS",
    "RewardConfig",
    "Scene",
    "SceneError",
    "SceneWarning",
    "SpawnRules",
    "UnknownTaskError",
    "episode_spec",
    "load",
    "load_scene",
    "names",
    "policy_vector",
]

from safenav.tasks.gym_env import register_envs as _register_envs

_register_envs()
