"""Suites: a task, a scene, an episode count and a suite seed — fixed, standardized episodes."""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field

from safenav import tasks


@dataclass(frozen=True)
class Suite:
    """``episodes`` standardized episodes ``(seed, 0..episodes-1)`` of ``domain/task`` in ``scene``."""

    domain: str
    task: str
    scene: str | None = None  # None: the task's default scene
    episodes: int = 100
    seed: int = 0
    task_kwargs: dict = field(default_factory=dict)

    @classmethod
    def parse(cls, text: str, episodes: int = 100, seed: int = 0) -> Suite:
        """``"domain/task[:scene]"`` as a Suite."""
        name, _, scene = text.partition(":")
        domain, sep, task = name.partition("/")
        if not sep:
            raise ValueError(f"suite must be 'domain/task[:scene]', got {text!r}")
        tasks.registry.constructor(domain, task)  # UnknownTaskError now, not in a worker
        return cls(domain, task, scene or None, episodes, seed)

    def check(self) -> None:
        """Raise now (UnknownTaskError, SceneError, ValueError) what a worker would raise later."""
        tasks.registry.constructor(self.domain, self.task)
        if self.scene is not None:
            tasks.load_scene(self.scene)
        if self.episodes < 1 or self.seed < 0:
            raise ValueError(f"suite {self.name}: episodes must be >= 1 and seed >= 0")
        if self.task_kwargs:
            tasks.registry.check_task_kwargs(self.domain, self.task, self.load_kwargs())

    @property
    def name(self) -> str:
        """``domain/task:scene``."""
        return f"{self.domain}/{self.task}:{self.scene or 'default'}"

    def key(self) -> str:
        """A stable identifier of everything that fixes the suite's episodes."""
        blob = json.dumps(asdict(self), sort_keys=True, default=str)
        return hashlib.sha1(blob.encode()).hexdigest()[:12]

    def load_kwargs(self) -> dict:
        """``task_kwargs`` for tasks.load."""
        kwargs = dict(self.task_kwargs)
        if self.scene is not None:
            kwargs["scene"] = self.scene
        kwargs.setdefault("random", self.seed)
        return kwargs
