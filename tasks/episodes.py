"""Episode specs: everything that makes one episode, drawn deterministically from a seed.

``episode_spec(scene, suite_seed, index)`` is a pure function, so every policy evaluated on
``(suite_seed, 0..n-1)`` faces the same starts, goals, obstacle layouts and sensor noise.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from safenav.tasks.checks import InputError, flag, number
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

    def __post_init__(self):
        for name, size in (("start", 3), ("goal", 2)):
            value = getattr(self, name)
            if not (isinstance(value, (tuple, list, np.ndarray)) and len(value) == size):
                raise InputError(f"episode {name} must be {size} finite numbers, got {value!r}")
            for v in value:
                number(f"episode {name}", v)
        for xy in self.layout:
            if not (isinstance(xy, (tuple, list, np.ndarray)) and len(xy) == 2):
                raise InputError(f"episode layout must be (x, y) pairs, got {xy!r}")
            for v in xy:
                number("episode layout", v)
        number("episode noise_seed", self.noise_seed, low=0, integer=True)
        for name in ("suite_seed", "index"):
            if getattr(self, name) is not None:
                number(f"episode {name}", getattr(self, name), low=0, integer=True)

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> EpisodeSpec:
        """Inverse of :meth:`to_dict`; InputError naming what is missing or malformed."""
        if not isinstance(d, dict):
            raise InputError(f"an episode must be an EpisodeSpec or its dict form, got {type(d).__name__}")
        missing = [k for k in ("start", "goal", "layout", "noise_seed") if k not in d]
        unknown = [k for k in d if k not in cls.__dataclass_fields__]
        if missing or unknown:
            raise InputError(
                f"episode dict: missing {missing}, unknown {unknown}; it has start, goal, layout, noise_seed "
                "(and optionally suite_seed, index)"
            )
        try:
            return cls(
                start=tuple(d["start"]),
                goal=tuple(d["goal"]),
                layout=tuple(tuple(xy) for xy in d["layout"]),
                noise_seed=d["noise_seed"],
                suite_seed=d.get("suite_seed"),
                index=d.get("index"),
            )
        except TypeError as err:  # not iterable
            if isinstance(err, InputError):
                raise
            raise InputError(f"episode dict: {err}") from None


@dataclass(frozen=True)
class SpawnRules:
    """How far starts and goals keep from obstacles and from each other (m)."""

    robot_radius: float = 0.105
    start_clearance: float = 0.15
    goal_clearance: float = 0.10
    min_goal_distance: float = 1.5
    randomize_layout: bool = False
    layout_jitter: float | None = None  # None: the scene's own value

    def __post_init__(self):
        number("spawn robot_radius", self.robot_radius, low=0.0, low_open=True)
        for name in ("start_clearance", "goal_clearance", "min_goal_distance"):
            number(f"spawn {name}", getattr(self, name), low=0.0)
        flag("spawn randomize_layout", self.randomize_layout)
        if self.layout_jitter is not None:
            number("spawn layout_jitter", self.layout_jitter, low=0.0)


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
