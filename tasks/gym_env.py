"""Gymnasium adapter over the dm_control tasks: ``gymnasium.make("safenav/Turtlebot3Goal-v0")``.

Observations are the flat policy vector ``[ranges (15), odometry, goal (distance, bearing)]``;
``info`` carries ``cost``, ``collision``, ``success``, ``clearance``, the per-sector minimum
ranges and ``episode_spec`` (not ``episode``: SB3's Monitor and Gymnasium's
RecordEpisodeStatistics own that key). ``reset(seed=s)`` re-seeds the episode generator, and
``reset(options={"episode": spec})`` or ``options={"suite_seed": s, "index": i}`` plays a
standardized episode.

The ids are registered with ``max_episode_steps`` equal to the tasks' default time limits; with a
custom ``time_limit`` (s), pass ``max_episode_steps=time_limit / 0.1`` to ``gymnasium.make`` too.
Stepping before the first ``reset()`` or after an episode ended raises a ``RuntimeError``.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from safenav.tasks.checks import InputError, number
from safenav.tasks.episodes import EpisodeSpec
from safenav.tasks.navigation import policy_vector
from safenav.tasks.registry import load

GYM_IDS = {
    "safenav/Turtlebot3Goal-v0": ("turtlebot3", "goal"),
    "safenav/AquaticMonitoring-v0": ("aquatic_drone", "monitoring"),
}
# the tasks' default time limits (60 s and 90 s) in 0.1 s control steps; the task truncates its
# episodes itself, so a custom ``time_limit`` needs ``max_episode_steps`` to match in make()
MAX_EPISODE_STEPS = {"safenav/Turtlebot3Goal-v0": 600, "safenav/AquaticMonitoring-v0": 900}


RESET_OPTIONS = ("episode", "suite_seed", "index")


class StepOrderError(RuntimeError, ValueError):
    """``step()`` before the first ``reset()`` or after the episode ended."""


class NavigationEnv(gymnasium.Env):
    """A registered safenav task behind the Gymnasium API."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        domain: str = "turtlebot3",
        task: str = "goal",
        render_mode: str | None = None,
        render_size: tuple[int, int] = (240, 320),
        camera: str | int = -1,
        environment_kwargs: dict | None = None,
        **task_kwargs: Any,
    ):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.env = load(domain, task, task_kwargs=task_kwargs, environment_kwargs=environment_kwargs)
        self.render_mode = render_mode
        self._render_size = render_size
        self._camera = camera
        spec = self.env.action_spec()
        self.action_space = spaces.Box(
            spec.minimum.astype(np.float32), spec.maximum.astype(np.float32), dtype=np.float32
        )
        low, high = self.env.task.observation_bounds(self.env.physics)
        self.observation_space = spaces.Box(low, high, dtype=np.float64)
        self._ended: bool | None = None  # None: never reset

    @property
    def task(self):
        """The underlying dm_control task."""
        return self.env.task

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode: drawn from the (re-)seeded generator, or the one ``options`` names."""
        if seed is not None:
            number("seed", seed, low=0, high=2**32 - 1, integer=True)
        options = {} if options is None else options
        if not isinstance(options, dict):
            raise InputError(f"reset options must be a dict, got {type(options).__name__}")
        unknown = [k for k in options if k not in RESET_OPTIONS]
        if unknown:
            raise InputError(f"reset options: unknown key(s) {unknown}; allowed: {', '.join(RESET_OPTIONS)}")
        if "episode" in options and ("suite_seed" in options or "index" in options):
            raise InputError("reset options: give either 'episode' or 'suite_seed' (with 'index'), not both")
        if "index" in options and "suite_seed" not in options:
            raise InputError("reset options: 'index' needs 'suite_seed' (which suite's episode)")
        super().reset(seed=seed)
        if seed is not None:
            self.env.task.seed(seed)
        if "episode" in options:
            spec = options["episode"]
            self.env.task.set_next_episode(spec if isinstance(spec, EpisodeSpec) else EpisodeSpec.from_dict(spec))
        elif "suite_seed" in options:
            self.env.task.set_next_episode(self.env.task.episode_spec(options["suite_seed"], options.get("index", 0)))
        ts = self.env.reset()
        self._ended = False
        return policy_vector(ts.observation), self._info()

    def step(self, action):
        """Apply ``[v, omega]``; terminated on success (or collision if so configured)."""
        if self._ended is not False:
            when = "before the first reset()" if self._ended is None else "after the episode ended"
            raise StepOrderError(f"step() called {when}: call reset() to start an episode")
        ts = self.env.step(action)
        terminated = bool(ts.last() and ts.discount == 0.0)
        truncated = bool(ts.last() and not terminated)
        self._ended = terminated or truncated
        return policy_vector(ts.observation), float(ts.reward), terminated, truncated, self._info()

    def _info(self) -> dict:
        info = dict(self.env.task.info)
        info["episode_spec"] = self.env.task.episode
        return info

    def render(self) -> np.ndarray | None:
        """An RGB frame (offscreen) if ``render_mode == "rgb_array"``."""
        if self.render_mode != "rgb_array":
            return None
        h, w = self._render_size
        return self.env.physics.render(height=h, width=w, camera_id=self._camera)

    def close(self) -> None:
        """Free rendering contexts."""
        self.env.physics.free()


def register_envs() -> None:
    """Register the Gymnasium ids (idempotent)."""
    for gym_id, (domain, task) in GYM_IDS.items():
        if gym_id not in gymnasium.registry:
            gymnasium.register(
                gym_id,
                entry_point="safenav.tasks.gym_env:NavigationEnv",
                kwargs={"domain": domain, "task": task},
                max_episode_steps=MAX_EPISODE_STEPS[gym_id],
            )
