"""Episode specs: everything that makes one episode, drawn deterministically from a seed.

``episode_spec(scene, suite_seed, index)`` is a pure function, so every policy evaluated on
``(suite_seed, 0..n-1)`` faces the same starts, goals, obstacle layouts and sensor noise.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from safenav.tasks.scene import Scene, SceneError, sample_regions

_BATCH = 64
_TRIES = 50
_LAYOUT_TRIES = 20


@dataclass(frozen=True)
class EpisodeSpec:
    """Start pose ``(x, y, yaw)``, goal ``(x, y)``, movable-obstacle layout, noise seed."""

    start: tuple[float, float, float]
    goal: tuple[float, float]
    layout: tuple[tuple[float, float], ...]
    noise_seed: int
    suite_seed: int | None = None
    index: int | None = None

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> EpisodeSpec:
        """Inverse of :meth:`to_dict`."""
        return cls(
            start=tuple(float(v) for v in d["start"]),
            goal=tuple(float(v) for v in d["goal"]),
            layout=tuple(tuple(float(v) for v in xy) for xy in d["layout"]),
            noise_seed=int(d["noise_seed"]),
            suite_seed=d.get("suite_seed"),
            index=d.get("index"),
        )


@dataclass(frozen=True)
class SpawnRules:
    """How far starts and goals keep from obstacles and from each other (m)."""

    robot_radius: float = 0.105
    start_clearance: float = 0.15
    goal_clearance: float = 0.10
    min_goal_distance: float = 1.5
    randomize_layout: bool = False
    layout_jitter: float | None = None  # None: the scene's own value


def _first_clear(points: np.ndarray, clear: np.ndarray) -> np.ndarray | None:
    hits = np.flatnonzero(clear)
    return points[hits[0]] if len(hits) else None


def sample_episode(scene: Scene, rng: np.random.Generator, rules: SpawnRules = SpawnRules()) -> EpisodeSpec:
    """Draw a collision-free episode in ``scene`` from ``rng``; SceneError if none is found."""
    jitter = scene.layout_jitter if rules.layout_jitter is None else rules.layout_jitter
    for _ in range(_LAYOUT_TRIES):
        layout = scene.nominal_layout
        if rules.randomize_layout and jitter > 0 and len(layout):
            layout = layout + rng.uniform(-jitter, jitter, size=layout.shape)
            layout = np.clip(layout, scene.bounds.low, scene.bounds.high)
        footprints = scene.footprints_for(layout)

        start = None
        for _ in range(_TRIES):
            pts = sample_regions(scene.start_regions, rng, _BATCH)
            start = _first_clear(pts, footprints.distance(pts) >= rules.robot_radius + rules.start_clearance)
            if start is not None:
                break
        if start is None:
            continue
        goal = None
        for _ in range(_TRIES):
            pts = sample_regions(scene.goal_regions, rng, _BATCH)
            ok = footprints.distance(pts) >= rules.goal_clearance
            ok &= np.hypot(*(pts - start).T) >= rules.min_goal_distance
            goal = _first_clear(pts, ok)
            if goal is not None:
                break
        if goal is None:
            continue
        yaw = rng.uniform(-math.pi, math.pi)
        return EpisodeSpec(
            start=(float(start[0]), float(start[1]), float(yaw)),
            goal=(float(goal[0]), float(goal[1])),
            layout=tuple((float(x), float(y)) for x, y in layout),
            noise_seed=int(rng.integers(2**63 - 1)),
        )
    raise SceneError(
        scene.path,
        f"could not sample a collision-free start and goal (>= {rules.min_goal_distance} m apart) "
        f"in {_LAYOUT_TRIES * _TRIES * _BATCH} tries: are the regions free of obstacles?",
    )


def episode_spec(scene: Scene, suite_seed: int, index: int, rules: SpawnRules = SpawnRules()) -> EpisodeSpec:
    """The standardized episode ``index`` of suite ``suite_seed`` (a pure function)."""
    if suite_seed < 0 or index < 0:
        raise ValueError(f"suite_seed and index must be >= 0, got {suite_seed}, {index}")
    rng = np.random.default_rng([int(suite_seed), int(index)])
    spec = sample_episode(scene, rng, rules)
    return EpisodeSpec(spec.start, spec.goal, spec.layout, spec.noise_seed, int(suite_seed), int(index))
