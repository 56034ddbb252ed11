"""Apply a safety filter to any policy's actions: dm_control and Gymnasium wrappers."""

from __future__ import annotations

import gymnasium


class SafeEnvironment:
    """A dm_control environment whose every action first passes ``safety_filter.certify``.

    The filter's per-step report is put into ``env.task.info["filter"]``; everything else
    (``physics``, ``task``, specs) is the wrapped environment's.
    """

    def __init__(self, env, safety_filter):
        self._env = env
        self.safety_filter = safety_filter
        self._last = None

    def reset(self):
        """Reset the environment and the filter's per-episode state."""
        self.safety_filter.reset()
        self._last = self._env.reset()
        return self._last

    def step(self, action):
        """Certify ``action`` against the current observation, then step with the safe one."""
        if self._last is None or self._last.last():
            return self.reset()
        task = self._env.task
        info = task.info
        safe, report = self.safety_filter.certify(
            self._last.observation,
            action,
            ranges_min=info.get("ranges_min"),
            ranges_rays=info.get("ranges_rays"),
            body_velocity=info.get("body_velocity"),
        )
        self._last = self._env.step(safe)
        task.info["filter"] = report  # the step's own info dict (the task makes a new one per step)
        return self._last

    def __getattr__(self, name):
        return getattr(self._env, name)


class SafetyFilterWrapper(gymnasium.Wrapper):
    """Gymnasium wrapper: ``step(a)`` steps with ``certify(obs, a)``; the report is ``info["filter"]``."""

    def __init__(self, env: gymnasium.Env, safety_filter):
        super().__init__(env)
        self.safety_filter = safety_filter
        self._obs = None
        self._info = {}

    def reset(self, **kwargs):
        """Reset the environment and the filter."""
        self.safety_filter.reset()
        self._obs, self._info = self.env.reset(**kwargs)
        return self._obs, self._info

    def step(self, action):
        """Certify, then step with the safe action."""
        safe, report = self.safety_filter.certify(
            self._obs,
            action,
            ranges_min=self._info.get("ranges_min"),
            ranges_rays=self._info.get("ranges_rays"),
            body_velocity=self._info.get("body_velocity"),
        )
        self._obs, reward, terminated, truncated, self._info = self.env.step(safe.astype(self.action_space.dtype))
        self._info["filter"] = report
        return self._obs, reward, terminated, truncated, self._info
