"""Scenes: an MJCF arena plus the metadata a navigation task needs, read from the MJCF itself.

The convention (docs/scenes.md):

* geoms of bodies whose name starts with ``wall`` or ``obstacle`` are obstacles; touching one
  is a collision. Any other collidable geom (a floor plane excepted) is refused, since touching
  it would go uncounted; visual-only geoms (``contype="0" conaffinity="0"``) are fine, but in a
  lake one at the water line is warned about (the lidar sees every geom). ``obstacle...``
  bodies must be static children of the world body: a task may move them per episode (layout
  randomisation) without recompiling;
* box sites named ``start_region...`` / ``goal_region...`` are where starts and goals are drawn;
* an optional box site ``bounds`` is the arena's extent (otherwise the obstacles' extent);
* an optional ``<numeric name="safenav_layout_jitter">`` is how far obstacles may move (m);
* an optional ``<text name="safenav_robots" data="aquatic_drone">`` names the robots the scene
  is made for (a lake has no floor to drive on); without it any robot may use it.
"""

from __future__ import annotations

import ctypes
import warnings
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from safenav import assets
from safenav.tasks.geometry import Footprints, footprints_from_model

OBSTACLE_PREFIXES = ("wall", "obstacle")
MOVABLE_PREFIX = "obstacle"
START_PREFIX = "start_region"
GOAL_PREFIX = "goal_region"
BOUNDS_SITE = "bounds"
JITTER_NUMERIC = "safenav_layout_jitter"
ROBOTS_TEXT = "safenav_robots"
# names the robot and the goal marker take when attached to a scene: a scene may not use them
ROBOT_PREFIX = "robot/"
GOAL_SITE = "goal"


class SceneWarning(UserWarning):
    """A scene that loads but probably does not do what its author meant."""


class SceneError(ValueError):
    """A scene file that is missing, does not compile, or breaks the scene convention."""

    def __init__(self, path: Path | str, problem: str):
        self.path = str(path)
        self.problem = problem
        super().__init__(f"scene {self.path}: {problem}")

    def __reduce__(self):  # raised in a worker process, it must unpickle in the parent
        return (type(self), (self.path, self.problem))


@dataclass(frozen=True)
class Region:
    """An axis-aligned rectangle on the floor: ``centre +- half``."""

    centre: np.ndarray
    half: np.ndarray

    @property
    def area(self) -> float:
        """Area in m^2."""
        return float(4.0 * self.half[0] * self.half[1])

    @property
    def low(self) -> np.ndarray:
        """Lower-left corner."""
        return self.centre - self.half

    @property
    def high(self) -> np.ndarray:
        """Upper-right corner."""
        return self.centre + self.half


def sample_regions(regions: tuple[Region, ...], rng: np.random.Generator, n: int) -> np.ndarray:
    """``n`` points drawn uniformly over the union of ``regions`` (by area), shape (n, 2)."""
    areas = np.array([r.area for r in regions])
    which = rng.choice(len(regions), size=n, p=areas / areas.sum())
    centres = np.array([r.centre for r in regions])[which]
    halves = np.array([r.half for r in regions])[which]
    return centres + halves * rng.uniform(-1.0, 1.0, size=(n, 2))


@dataclass(frozen=True)
class Scene:
    """A compiled-and-checked arena: where its obstacles are and where episodes may start."""

    name: str
    path: Path
    start_regions: tuple[Region, ...]
    goal_regions: tuple[Region, ...]
    bounds: Region
    obstacle_bodies: tuple[str, ...]
    movable_bodies: tuple[str, ...]
    nominal_layout: np.ndarray  # (n_movable, 2) xy of each movable body as written
    footprints: Footprints  # obstacle footprints in the nominal layout
    footprint_body: np.ndarray  # (k,) index into movable_bodies, or -1 for fixed ones
    layout_jitter: float
    robots: tuple[str, ...] | None = None  # None: any robot
    has_floor: bool = True  # a collidable plane (a ground robot needs one; a boat floats)

    def check_robot(self, robot: str) -> None:
        """Raise SceneError if the scene is not made for ``robot``."""
        if self.robots is not None and robot not in self.robots:
            raise SceneError(self.path, f"made for {', '.join(self.robots)}, not {robot}")

    def spec(self) -> mujoco.MjSpec:
        """A fresh, editable MjSpec of the arena."""
        return mujoco.MjSpec.from_file(str(self.path))

    def footprints_for(self, layout: np.ndarray) -> Footprints:
        """Obstacle footprints with the movable bodies at ``layout`` (n_movable, 2)."""
        layout = np.asarray(layout, dtype=float).reshape(self.nominal_layout.shape)
        moved = np.flatnonzero(self.footprint_body >= 0)
        offsets = layout[self.footprint_body[moved]] - self.nominal_layout[self.footprint_body[moved]]
        return self.footprints.shifted(moved, offsets)


def callback_hint() -> str:
    """Why compiling may have failed: MuJoCo's bindings cannot compile under a Python mjcb_passive."""
    passive = mujoco.get_mjcb_passive()
    if passive is not None and not isinstance(passive, ctypes._CFuncPtr):
        return (
            " (a Python function is installed as mjcb_passive: MuJoCo's bindings cannot compile models "
            "while one is; install it after building environments, or make it a ctypes C function)"
        )
    return ""


def resolve_scene_path(scene: str | Path) -> Path:
    """A shipped scene's name, or a path to a user's MJCF arena, as an absolute path."""
    text = str(scene)
    if text in assets.scene_names():
        return assets.SCENES_DIR / f"{text}.xml"
    path = Path(text).expanduser()
    if not path.suffix and not path.exists():
        raise SceneError(text, f"no such shipped scene (shipped: {', '.join(assets.scene_names())}) and no such file")
    if not path.is_file():
        raise SceneError(path, "file not found")
    return path.resolve()


def _box_region(model: mujoco.MjModel, data: mujoco.MjData, site: int, path: Path) -> Region:
    name = model.site(site).name
    if model.site_type[site] != mujoco.mjtGeom.mjGEOM_BOX:
        raise SceneError(path, f"site '{name}' must be a box site (type=\"box\")")
    xmat = data.site_xmat[site].reshape(3, 3)
    half = (np.abs(xmat) @ model.site_size[site])[:2]
    return Region(centre=data.site_xpos[site, :2].copy(), half=half)


def _geom_label(model: mujoco.MjModel, geom: int) -> str:
    name = model.geom(geom).name
    return f"geom '{name}'" if name else f"geom {geom} of body '{model.body(model.geom_bodyid[geom]).name or 'world'}'"


def _robots(model: mujoco.MjModel) -> tuple[str, ...] | None:
    """The robots named by the scene's ``safenav_robots`` text, or None (any robot)."""
    for i in range(model.ntext):
        if mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_TEXT, i) == ROBOTS_TEXT:
            raw = bytes(model.text_data[model.text_adr[i] : model.text_adr[i] + model.text_size[i]])
            return tuple(raw.rstrip(b"\0").decode().replace(",", " ").split())
    return None


def _warn_about_water_geoms(model: mujoco.MjModel, data: mujoco.MjData, in_obstacle: np.ndarray, path: Path) -> None:
    """Warn of non-obstacle geoms at the water line: the lidar sees every geom, so water must be a site."""
    for g in np.flatnonzero(~in_obstacle):
        z, reach = float(data.geom_xpos[g, 2]), float(model.geom_rbound[g])
        at_waterline = abs(z) < 0.05 if model.geom_type[g] == mujoco.mjtGeom.mjGEOM_PLANE else abs(z) <= reach
        if at_waterline:
            warnings.warn(
                f"scene {path}: {_geom_label(model, g)} reaches the water line (z = 0); the lidar sees "
                "every geom, so a boat tilting in waves reads it as an obstacle: draw water as a site",
                SceneWarning,
                stacklevel=3,
            )


def _extent(footprints: Footprints, which: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Lower-left and upper-right corners of the footprints ``which`` selects."""
    reach = footprints.half[which] + footprints.radius[which, None]
    return np.min(footprints.centres[which] - reach, axis=0), np.max(footprints.centres[which] + reach, axis=0)


def load_scene(scene: str | Path) -> Scene:
    """Load, compile and check a scene by shipped name or path; raise SceneError if it is unfit."""
    path = resolve_scene_path(scene)
    try:
        model = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as err:  # mujoco reports parse and compile errors as ValueError
        raise SceneError(path, f"MJCF does not compile: {err}{callback_hint()}") from None
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)

    problems: list[str] = []  # every breach of the convention, reported together
    sites = [model.site(i).name for i in range(model.nsite)]
    starts = tuple(_box_region(model, data, i, path) for i, s in enumerate(sites) if s.startswith(START_PREFIX))
    goals = tuple(_box_region(model, data, i, path) for i, s in enumerate(sites) if s.startswith(GOAL_PREFIX))
    if not starts:
        problems.append(f"no spawn region: add a box site named '{START_PREFIX}...'")
    if not goals:
        problems.append(f"no goal region: add a box site named '{GOAL_PREFIX}...'")

    obstacle_bodies, movable = [], []
    for b in range(1, model.nbody):
        name = model.body(b).name
        if not name.startswith(OBSTACLE_PREFIXES):
            continue
        if model.body_jntnum[b] > 0 or model.body_weldid[b] != 0:
            problems.append(f"obstacle body '{name}' must be static (no joints)")
        obstacle_bodies.append(b)
        if name.startswith(MOVABLE_PREFIX):
            if model.body_parentid[b] != 0:
                problems.append(f"movable obstacle '{name}' must be a direct child of <worldbody>")
            movable.append(b)
    if not obstacle_bodies:
        problems.append("no obstacle group: name the bodies of walls 'wall...' and of obstacles 'obstacle...'")

    collidable = (model.geom_contype != 0) | (model.geom_conaffinity != 0)
    in_obstacle = np.isin(model.geom_bodyid, obstacle_bodies)
    obstacle_geoms = np.flatnonzero(in_obstacle & collidable)
    if obstacle_bodies and len(obstacle_geoms) == 0:
        problems.append("obstacle bodies have no collidable geoms")
    # a collidable geom outside the obstacle bodies would be hit without counting as a collision
    # (nor as cost, clearance or a spawn keep-out); a floor plane is the one legitimate kind
    floor = model.geom_type == mujoco.mjtGeom.mjGEOM_PLANE
    stray = np.flatnonzero(collidable & ~in_obstacle & ~floor)
    if len(stray):
        names = ", ".join(_geom_label(model, g) for g in stray[:5]) + (" ..." if len(stray) > 5 else "")
        problems.append(
            f"{len(stray)} collidable geom(s) outside 'wall...'/'obstacle...' bodies ({names}): touching them "
            "would not count as a collision; move them into an obstacle body, or make them visual only "
            '(contype="0" conaffinity="0")'
        )
    taken = sorted(
        {
            name
            for kind in (mujoco.mjtObj.mjOBJ_BODY, mujoco.mjtObj.mjOBJ_SITE, mujoco.mjtObj.mjOBJ_GEOM)
            for i in range({"body": model.nbody, "site": model.nsite, "geom": model.ngeom}[kind.name[6:].lower()])
            if (name := mujoco.mj_id2name(model, kind, i) or "") == GOAL_SITE or name.startswith(ROBOT_PREFIX)
        }
    )
    if taken:
        problems.append(
            f"name(s) {taken} are the library's: the goal marker is '{GOAL_SITE}' and the robot's parts are "
            f"'{ROBOT_PREFIX}...'; rename them"
        )
    if problems:
        raise SceneError(path, "; ".join(problems))
    robots = _robots(model)
    if robots is not None and "aquatic_drone" in robots:
        _warn_about_water_geoms(model, data, in_obstacle, path)

    footprints = footprints_from_model(model, data, obstacle_geoms)
    body_index = {b: i for i, b in enumerate(movable)}
    footprint_body = np.array([body_index.get(int(model.geom_bodyid[g]), -1) for g in obstacle_geoms])

    regions = [("spawn", r) for r in starts] + [("goal", r) for r in goals]
    if BOUNDS_SITE in sites:
        bounds = _box_region(model, data, sites.index(BOUNDS_SITE), path)
        where = f"the '{BOUNDS_SITE}' site"
    else:
        # walls that enclose something (an extent of 1 m or more both ways) are the arena's edge;
        # a lone wall encloses nothing, and the arena is then what the obstacles and regions span
        walls = np.array([model.body(int(model.geom_bodyid[g])).name.startswith("wall") for g in obstacle_geoms])
        low, high = _extent(footprints, walls) if walls.any() else (np.zeros(2), np.zeros(2))
        if walls.any() and np.all(high - low >= 1.0):
            bounds, where = Region(centre=(low + high) / 2, half=(high - low) / 2), "the extent of its walls"
        else:
            bounds, where = None, ""
    for kind, region in regions if bounds is not None else ():
        if np.any(region.low < bounds.low - 1e-9) or np.any(region.high > bounds.high + 1e-9):
            raise SceneError(
                path,
                f"a {kind} region ({region.low.round(3).tolist()} to {region.high.round(3).tolist()}) reaches "
                f"outside the arena ({bounds.low.round(3).tolist()} to {bounds.high.round(3).tolist()}, {where}); "
                f"move it inside, or add a box site named '{BOUNDS_SITE}' covering the arena",
            )
    if BOUNDS_SITE not in sites:
        low, high = _extent(footprints, np.ones(len(obstacle_geoms), dtype=bool))
        low = np.min([low, *(r.low for _, r in regions)], axis=0)
        high = np.max([high, *(r.high for _, r in regions)], axis=0)
        bounds = Region(centre=(low + high) / 2, half=(high - low) / 2)

    jitter = 0.0
    for i in range(model.nnumeric):
        if model.numeric(i).name == JITTER_NUMERIC:
            jitter = float(model.numeric_data[model.numeric_adr[i]])

    return Scene(
        name=path.stem,
        path=path,
        start_regions=starts,
        goal_regions=goals,
        bounds=bounds,
        obstacle_bodies=tuple(model.body(b).name for b in obstacle_bodies),
        movable_bodies=tuple(model.body(b).name for b in movable),
        nominal_layout=np.array([model.body_pos[b, :2] for b in movable]).reshape(-1, 2),
        footprints=footprints,
        footprint_body=footprint_body,
        layout_jitter=jitter,
        robots=robots,
        has_floor=bool(np.any(floor & collidable)),
    )
