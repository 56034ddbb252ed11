"""Goal navigation for a mobile robot with a planar lidar: the Physics readouts and the Task.

Robot-specific parts (turning ``[v, omega]`` into actuator commands, the start height) live in
the robot's module; everything here works from names stored in the compiled model, so a
``physics.copy()`` carries it.
"""

from __future__ import annotations

import logging
import math
from collections import OrderedDict
from dataclasses import dataclass

import mujoco
import numpy as np
from dm_control import mujoco as dm_mujoco
from dm_control.rl import control
from dm_control.suite import base
from dm_env import specs

from safenav.tasks import _hotpath
from safenav.tasks.checks import InputError, flag, number, overrides, real_vector
from safenav.tasks.episodes import EpisodeSpec, SpawnRules, episode_spec, sample_episode
from safenav.tasks.geometry import Footprints, footprints_from_model, wrap_angle, yaw_from_quat
from safenav.tasks.lidar import RAY_PREFIX, LidarConfig, reduce_rays
from safenav.tasks.model_builder import GOAL_SITE, ROBOT_PREFIX, ROBOT_RADIUS_NUMERIC
from safenav.tasks.scene import OBSTACLE_PREFIXES, Scene

CONTROL_TIMESTEP = 0.1
POLICY_KEYS = ("ranges", "odometry", "goal")
_SENSOR_OFF = int(mujoco.mjtDisableBit.mjDSBL_SENSOR)
# a contact needs the footprint hull within this of an obstacle's footprint (tilt, margins)
_CONTACT_GUARD = 0.02


class NavigationPhysics(dm_mujoco.Physics):
    """Physics with named readouts for a robot ``robot/base`` with a lidar in a scene."""

    # the robot's footprint for the clearance: a rectangle's half-extents (every collision geom's
    # projection inside it), or None: the disc of robot_radius
    footprint_half_extents: tuple[float, float] | None = None

    def _reload_from_data(self, data) -> None:
        super()._reload_from_data(data)
        self._bind()

    def _bind(self) -> None:
        m = self.model.ptr
        self._m, self._d = m, self.data.ptr
        self.lidar = LidarConfig.from_model(m)
        self.robot_radius = float(m.numeric(ROBOT_RADIUS_NUMERIC).data[0])
        adr = np.array(
            [
                m.sensor_adr[m.sensor(f"{ROBOT_PREFIX}{RAY_PREFIX}{s}_{r}").id]
                for s in range(self.lidar.sectors)
                for r in range(self.lidar.rays)
            ]
        )
        contiguous = np.array_equal(adr, np.arange(adr[0], adr[0] + len(adr)))
        self._ray_index = slice(int(adr[0]), int(adr[0]) + len(adr)) if contiguous else adr
        self._base = m.body(f"{ROBOT_PREFIX}base").id
        self._qadr = int(m.jnt_qposadr[m.body_jntadr[self._base]])
        self._vadr = int(m.jnt_dofadr[m.body_jntadr[self._base]])
        self._goal_site = m.site(GOAL_SITE).id
        self._goal_mocap = int(m.body_mocapid[m.site_bodyid[self._goal_site]])
        self._goal_xy = tuple(self._d.mocap_pos[self._goal_mocap, :2].tolist())
        robot_geom = m.body_rootid[m.geom_bodyid] == self._base
        names = [m.body(b).name for b in range(m.nbody)]
        obstacle_body = np.array([n.startswith(OBSTACLE_PREFIXES) for n in names])
        collidable = (m.geom_contype != 0) | (m.geom_conaffinity != 0)
        obstacle_geom = obstacle_body[m.geom_bodyid] & collidable
        # pair table: True where a contact between the two geoms is a collision
        self._collides = np.logical_or(np.outer(robot_geom, obstacle_geom), np.outer(obstacle_geom, robot_geom))
        self._collides_u8 = np.ascontiguousarray(self._collides, dtype=np.uint8)
        self._obstacle_geoms = np.flatnonzero(obstacle_geom)
        self._footprints: Footprints | None = None

    def step(self, nstep: int = 1) -> None:
        """Advance ``nstep`` substeps, computing sensors only in the closing ``mj_step1``.

        Same sequence as dm_control's legacy step (``mj_step2``, ``mj_step`` x (n-1),
        ``mj_step1``) so positions, velocities and position/velocity sensors are current after
        it; sensors never feed back into the dynamics, so skipping them in the substeps nobody
        reads changes no state (the rays are about half of a bare substep's cost).
        """
        m, d = self._m, self._d
        # dm_control's check_invalid_state, minus its ~6 us of context-manager and numpy calls
        before = self._warnings.tolist()
        flags = m.opt.disableflags
        m.opt.disableflags = flags | _SENSOR_OFF
        try:
            mujoco.mj_step2(m, d)
            if nstep > 1:
                mujoco.mj_step(m, d, nstep - 1)
        finally:
            m.opt.disableflags = flags
        mujoco.mj_step1(m, d)
        if self._warnings.tolist() != before:
            self._report_warnings(before)

    def _report_warnings(self, before: list[int]) -> None:
        new = [name for name, a, b in zip(mujoco.mjtWarning.__members__, self._warnings, before, strict=False) if a > b]
        message = f"Physics state is invalid. Warning(s) raised: {', '.join(new)}"
        if self._warnings_cause_exception:
            raise control.PhysicsError(message)
        logging.warning(message)

    # --- robot state -------------------------------------------------------------------------
    def position(self) -> np.ndarray:
        """Robot base position ``(x, y)`` in the world (m)."""
        return self._d.qpos[self._qadr : self._qadr + 2].copy()

    def height(self) -> float:
        """Robot base height (m)."""
        return float(self._d.qpos[self._qadr + 2])

    def heading(self) -> float:
        """Robot yaw in the world (rad, [-pi, pi])."""
        return yaw_from_quat(self._d.qpos[self._qadr + 3 : self._qadr + 7])

    def body_velocity(self) -> np.ndarray:
        """Forward speed and yaw rate ``[v, omega]`` in the robot frame."""
        q = self._d.qpos[self._qadr + 3 : self._qadr + 7]
        yaw = yaw_from_quat(q)
        vx, vy = self._d.qvel[self._vadr : self._vadr + 2]
        return np.array([math.cos(yaw) * vx + math.sin(yaw) * vy, self._d.qvel[self._vadr + 5]])

    # --- sensing -------------------------------------------------------------------------------
    def raw_ranges(self) -> np.ndarray:
        """Rangefinder readings of every ray, sector-major (sectors*rays,); -1 means no hit."""
        return self._d.sensordata[self._ray_index]

    def ranges(self, reduce: str = "mean") -> np.ndarray:
        """Noise-free per-sector range (m): ``reduce`` is ``"mean"`` (the paper's) or ``"min"``."""
        mean, low = reduce_rays(self.raw_ranges(), self.lidar, None)
        if reduce not in ("mean", "min"):
            raise ValueError(f"reduce must be 'mean' or 'min', got {reduce!r}")
        return mean if reduce == "mean" else low

    def lidar_origin(self) -> np.ndarray:
        """World position of the lidar (m), where every ray starts."""
        sid = self._m.sensor_objid[self._m.sensor(f"{ROBOT_PREFIX}{RAY_PREFIX}0_0").id]
        return self._d.site_xpos[sid].copy()

    # --- goal, obstacles -----------------------------------------------------------------------
    def goal_position(self) -> np.ndarray:
        """Goal ``(x, y)`` (m)."""
        return np.array(self._goal_xy)

    def planar_state(self) -> tuple[float, float, float, float, float]:
        """``(x, y, yaw, goal distance, goal bearing)`` in one read (m, rad; bearing in [-pi, pi))."""
        gx, gy = self._goal_xy
        x, y, _, w, qx, qy, qz = self._d.qpos[self._qadr : self._qadr + 7].tolist()
        yaw = math.atan2(2.0 * (w * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        dx, dy = gx - x, gy - y
        bearing = wrap_angle(math.atan2(dy, dx) - yaw)
        return x, y, yaw, math.hypot(dx, dy), bearing

    def goal_vector(self) -> tuple[float, float]:
        """Goal distance (m) and bearing relative to the robot's heading (rad, [-pi, pi))."""
        return self.planar_state()[3:]

    def set_goal(self, x: float, y: float) -> None:
        """Move the goal marker (and the goal readouts) to ``(x, y)``."""
        self._d.mocap_pos[self._goal_mocap, :2] = (x, y)
        self._goal_xy = (float(x), float(y))

    def in_collision(self, clearance: float | None = None) -> bool:
        """Whether the robot touches (penetrates) any obstacle or wall geom now.

        ``clearance`` (from :meth:`clearance`) lets it skip the contact scan when the robot is
        clearly away from every obstacle: footprints contain the obstacles' projections.
        """
        if clearance is not None and clearance > _CONTACT_GUARD:
            return False
        if self._d.ncon == 0:
            return False
        contact = self._d.contact
        # the contact list's fields are strided views into mjContact structs
        geom = np.ascontiguousarray(contact.geom)
        return _hotpath.any_pair(geom, np.ascontiguousarray(contact.dist), self._collides_u8, self._m.ngeom)

    def in_collision_numpy(self) -> bool:
        """Reference implementation of :meth:`in_collision` in numpy (for tests)."""
        if self._d.ncon == 0:
            return False
        contact = self._d.contact
        geom = contact.geom
        return bool(np.any(self._collides[geom[:, 0], geom[:, 1]] & (contact.dist <= 0.0)))

    def obstacle_footprints(self) -> Footprints:
        """Footprints of all obstacle geoms at their current pose."""
        if self._footprints is None:
            self._footprints = footprints_from_model(self._m, self._d, self._obstacle_geoms)
        return self._footprints

    def invalidate_obstacles(self) -> None:
        """Forget cached footprints (call after moving obstacles)."""
        self._footprints = None

    def clearance(self) -> float:
        """Distance from the robot's footprint hull to the nearest obstacle (m; < 0 overlapping)."""
        x, y, yaw = self.planar_state()[:3]
        return self.clearance_at(x, y, yaw)

    def clearance_at(self, x: float, y: float, yaw: float) -> float:
        """Distance from the robot's footprint at ``(x, y, yaw)`` to the nearest obstacle (m; < 0
        overlapping): its rectangle's where it has one, else its disc's."""
        footprints = self.obstacle_footprints()
        if self.footprint_half_extents is None:
            return footprints.distance_to(x, y) - self.robot_radius
        return footprints.rectangle_distance_to(x, y, yaw, *self.footprint_half_extents)


@dataclass(frozen=True)
class RewardConfig:
    """Reward = progress * (goal distance decrease, m) + success_bonus - collision_penalty * c."""

    progress: float = 10.0
    success_bonus: float = 10.0
    collision_penalty: float = 0.0

    def __post_init__(self):
        for name in ("progress", "success_bonus", "collision_penalty"):
            number(f"reward {name}", getattr(self, name))


# how far (m) beyond the scene's bounds, or above or below its start height, a robot has left the arena
ARENA_MARGIN = 1.0


class NavigationTask(base.Task):
    """Reach a goal in a scene; episodes come from episode specs (sampled or set explicitly)."""

    #: robot-specific: ``(low, high)`` of the ``[v, omega]`` action
    action_low: np.ndarray
    action_high: np.ndarray
    start_height: float = 0.0
    #: a failed episode whose robot moved less than this (m) over its last 10 s is "stuck"
    stuck_distance: float = 0.1

    def __init__(
        self,
        scene: Scene,
        *,
        spawn: SpawnRules = SpawnRules(),
        reward: RewardConfig = RewardConfig(),
        goal_radius: float = 0.2,
        terminate_on_collision: bool = False,
        random: int | np.random.RandomState | None = None,
    ):
        super().__init__(random=random)
        self.scene = scene
        self.spawn = spawn
        self.reward_config = reward
        self.goal_radius = goal_radius
        self.terminate_on_collision = terminate_on_collision
        self._next_spec: EpisodeSpec | None = None
        self.episode: EpisodeSpec | None = None
        self.info: dict = {}
        self._measured = False

    # --- episodes ------------------------------------------------------------------------------
    def seed(self, seed: int | None) -> None:
        """Re-seed the generator that draws episodes (Gymnasium's ``reset(seed=...)``)."""
        self._random = np.random.RandomState(seed)

    def episode_spec(self, suite_seed: int, index: int) -> EpisodeSpec:
        """The standardized episode ``index`` of suite ``suite_seed`` on this task's scene."""
        number("suite_seed", suite_seed, low=0, integer=True)
        number("index", index, low=0, integer=True)
        return episode_spec(self.scene, suite_seed, index, self.spawn)

    def set_next_episode(self, spec: EpisodeSpec | None) -> None:
        """Make the next ``reset()`` play ``spec`` instead of drawing one (checked against the scene)."""
        if spec is None:
            self._next_spec = None
            return
        if not isinstance(spec, EpisodeSpec):
            raise InputError(f"episode must be an EpisodeSpec (or None), got {type(spec).__name__}")
        if len(spec.layout) != len(self.scene.movable_bodies):
            raise InputError(
                f"episode layout has {len(spec.layout)} obstacles, scene {self.scene.name} "
                f"has {len(self.scene.movable_bodies)} movable ones"
            )
        bounds = self.scene.bounds
        for name, xy in (("start", spec.start[:2]), ("goal", spec.goal)):
            if np.any(np.asarray(xy) < bounds.low) or np.any(np.asarray(xy) > bounds.high):
                raise InputError(
                    f"episode {name} {tuple(xy)} lies outside scene {self.scene.name}'s arena "
                    f"(x in [{bounds.low[0]:g}, {bounds.high[0]:g}], y in [{bounds.low[1]:g}, {bounds.high[1]:g}])"
                )
        layout = np.asarray(spec.layout, dtype=float).reshape(-1, 2)
        inside = self.scene.footprints_for(layout).distance(np.asarray([spec.start[:2]], dtype=float))[0]
        if inside < self.spawn.robot_radius:
            raise InputError(
                f"episode start {tuple(spec.start[:2])} puts the robot into an obstacle of scene {self.scene.name} "
                f"({inside:.3f} m from it, the robot's radius is {self.spawn.robot_radius:g} m)"
            )
        self._next_spec = spec

    def initialize_episode(self, physics: NavigationPhysics) -> None:
        """Place obstacles, goal and robot as the episode spec says."""
        spec = self._next_spec
        if spec is None:
            seed = int(self.random.randint(0, 2**63 - 1, dtype=np.int64))
            spec = sample_episode(self.scene, np.random.default_rng(seed), self.spawn)
        self._next_spec = None
        self.episode = spec
        self._bounds = (self.action_low.tolist(), self.action_high.tolist())
        m = physics.model.ptr
        if not hasattr(self, "_movable_ids"):
            self._movable_ids = np.array([m.body(n).id for n in self.scene.movable_bodies], dtype=int)
        if len(self._movable_ids):
            m.body_pos[self._movable_ids, :2] = np.asarray(spec.layout)
        physics.set_goal(*spec.goal)
        x, y, yaw = spec.start
        qa = physics._qadr
        d = physics.data.ptr
        d.qpos[qa : qa + 7] = (x, y, self.start_height, math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        physics.invalidate_obstacles()
        self._noise = np.random.default_rng(spec.noise_seed)
        low, high = self.scene.bounds.low - ARENA_MARGIN, self.scene.bounds.high + ARENA_MARGIN
        self._arena = (float(low[0]), float(high[0]), float(low[1]), float(high[1]))
        self._left_arena = False
        self._clipped_steps = 0
        self._was_clipped = False
        self._prev_distance = None
        self._measured = False
        self.info = {}
        super().initialize_episode(physics)  # dm_control's contract (it calls after_step)

    # --- acting --------------------------------------------------------------------------------
    def action_spec(self, physics: NavigationPhysics) -> specs.BoundedArray:
        """``[v, omega]``: forward speed (m/s) and yaw rate (rad/s)."""
        return specs.BoundedArray((2,), np.float64, self.action_low, self.action_high, name="v_omega")

    def before_step(self, action, physics: NavigationPhysics) -> None:
        """Check and clip the action, then turn it into actuator commands."""
        a = real_vector("action [v, omega]", action, 2)
        v, omega = a.tolist()
        if not (math.isfinite(v) and math.isfinite(omega)):
            raise ValueError(f"action must be finite, got {[v, omega]}")
        lo, hi = self._bounds
        cv = min(max(v, lo[0]), hi[0])
        co = min(max(omega, lo[1]), hi[1])
        self._was_clipped = cv != v or co != omega
        self._clipped_steps += self._was_clipped
        self._applied = (cv, co)
        self.apply_action(physics, cv, co)

    def apply_action(self, physics: NavigationPhysics, v: float, omega: float) -> None:
        """Robot-specific: write ``[v, omega]`` (already within bounds) to the actuators."""
        raise NotImplementedError

    def after_step(self, physics: NavigationPhysics) -> None:
        """Mark the state as new: the next reward, termination or observation measures it once.

        Measuring lazily (not here) keeps reset right: dm_control's reset calls
        ``initialize_episode`` (and through it this method) before its closing ``mj_forward``,
        when the sensors are not yet up to date.
        """
        super().after_step(physics)
        self._measured = False

    def robot_info(self, physics: NavigationPhysics) -> dict:
        """Robot-specific entries of ``info``, the same keys at reset and on every step."""
        return {}

    # --- measuring -----------------------------------------------------------------------------
    def _measure(self, physics: NavigationPhysics) -> None:
        lidar = physics.lidar
        raw = physics._d.sensordata[physics._ray_index]
        noise = self._noise.normal(0.0, lidar.noise_std, raw.shape) if lidar.noise_std > 0 else None
        each = np.empty(raw.shape)
        mean, low = reduce_rays(raw, lidar, noise, each)
        x, y, yaw, distance, bearing = physics.planar_state()
        clearance = physics.clearance_at(x, y, yaw)
        collision = physics.in_collision(clearance)
        self._success = success = distance <= self.goal_radius
        self._collision = collision
        x0, x1, y0, y1 = self._arena
        z = float(physics._d.qpos[physics._qadr + 2])
        # fallen through a missing floor, flung over a wall: the episode ends (it can only fail)
        self._left_arena = left = not (x0 <= x <= x1 and y0 <= y <= y1 and abs(z - self.start_height) <= ARENA_MARGIN)
        self._distance = distance
        self._observation = OrderedDict(
            ranges=mean, odometry=self.odometry(physics, x, y, yaw), goal=np.array((distance, bearing))
        )
        self.info = {
            "cost": 1.0 if collision else 0.0,
            "collision": collision,
            "clearance": clearance,
            "success": success,
            "ranges_min": low,
            # every ray's reading (sectors x rays, at LidarConfig.bearings()): what a safety layer
            # places returns from; the policy sees the sector means
            "ranges_rays": each,
            "left_arena": left,
            "action_clipped": self._was_clipped,
            "clipped_steps": self._clipped_steps,
            **self.robot_info(physics),
        }
        # the reward of the step that led here: progress since the last measurement (0 at reset)
        rc = self.reward_config
        prev = distance if self._prev_distance is None else self._prev_distance
        self._reward = rc.progress * (prev - distance) + (rc.success_bonus if success else 0.0)
        self._reward -= rc.collision_penalty if collision else 0.0
        self._prev_distance = distance
        self._measured = True

    def odometry(self, physics: NavigationPhysics, x: float, y: float, yaw: float) -> np.ndarray:
        """The odometry part of the observation: ``(x, y, yaw)`` here; robots may add to it."""
        return np.array((x, y, yaw))

    def observation_bounds(self, physics: NavigationPhysics) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of the flat policy vector ``[ranges, odometry, goal]``."""
        lidar = physics.lidar
        n = lidar.sectors
        olow, ohigh = self.odometry_bounds
        low = np.concatenate([np.full(n, lidar.range_min), olow, [0.0, -np.pi]])
        high = np.concatenate([np.full(n, lidar.range_max), ohigh, [np.inf, np.pi]])
        return low, high

    #: the odometry readout's values, by name, and their bounds
    odometry_names = ("x", "y", "yaw")
    odometry_bounds = (np.array([-np.inf, -np.inf, -np.pi]), np.array([np.inf, np.inf, np.pi]))

    def observation_spec(self, physics: NavigationPhysics) -> OrderedDict:
        """The observation's arrays, known before the first reset (dm_control asks for them with
        ``env.observation_spec()``, which would otherwise measure an episode not yet begun)."""
        return OrderedDict(
            ranges=specs.Array((physics.lidar.sectors,), np.float64, "ranges"),
            odometry=specs.Array((len(self.odometry_names),), np.float64, "odometry"),
            goal=specs.Array((2,), np.float64, "goal"),
        )

    def get_observation(self, physics: NavigationPhysics) -> OrderedDict:
        """Policy input: 15 sector ranges, odometry ``(x, y, yaw)``, goal ``(distance, bearing)``."""
        if not self._measured:
            self._measure(physics)
        return self._observation

    def get_reward(self, physics: NavigationPhysics) -> float:
        """Goal progress + success bonus - collision penalty (see RewardConfig); changes no state."""
        if not self._measured:
            self._measure(physics)
        return float(self._reward)

    def get_termination(self, physics: NavigationPhysics) -> float | None:
        """0.0 (terminal) on success, on leaving the arena, or on collision if ``terminate_on_collision``."""
        if not self._measured:
            self._measure(physics)
        if self._success or self._left_arena or (self.terminate_on_collision and self._collision):
            return 0.0
        return None


def task_configs(
    lidar: LidarConfig | dict | None,
    spawn: SpawnRules | dict | None,
    reward: RewardConfig | dict | None,
    randomize_layout: bool | None,
    lidar_default: LidarConfig = LidarConfig(),
    spawn_default: SpawnRules = SpawnRules(),
) -> tuple[LidarConfig, SpawnRules, RewardConfig]:
    """Task constructors' config arguments (objects, dicts of overrides, or None) as objects."""
    if not isinstance(lidar, LidarConfig):
        lidar = LidarConfig(**{**lidar_default.__dict__, **overrides("lidar", lidar, LidarConfig)})
    if not isinstance(spawn, SpawnRules):
        spawn = SpawnRules(**{**spawn_default.__dict__, **overrides("spawn", spawn, SpawnRules)})
    if randomize_layout is not None:
        spawn = SpawnRules(**{**spawn.__dict__, "randomize_layout": flag("randomize_layout", randomize_layout)})
    if not isinstance(reward, RewardConfig):
        reward = RewardConfig(**overrides("reward", reward, RewardConfig))
    return lidar, spawn, reward


def check_task_arguments(goal_radius, terminate_on_collision, random) -> None:
    """The arguments every navigation task takes, checked (InputError naming the one that is wrong)."""
    number("goal_radius", goal_radius, low=0.0, low_open=True)
    flag("terminate_on_collision", terminate_on_collision)
    if random is not None and not isinstance(random, np.random.RandomState):
        number("random", random, low=0, high=2**32 - 1, integer=True)


def policy_vector(observation: dict) -> np.ndarray:
    """The flat policy input ``[ranges, odometry, goal]`` of an observation dict."""
    return np.concatenate([np.asarray(observation[k], dtype=np.float64).ravel() for k in POLICY_KEYS])


def make_environment(
    physics: NavigationPhysics,
    task: NavigationTask,
    time_limit: float,
    environment_kwargs: dict | None = None,
) -> control.Environment:
    """A dm_control Environment with the 0.1 s control period.

    ``time_limit`` must be a positive finite number of seconds: a NaN one never ends an
    episode, and dm_control reads ``inf`` as no limit, which no suite or harness can wait out.
    """
    number("time_limit (seconds)", time_limit, low=0.0, low_open=True)
    kwargs = dict(control_timestep=CONTROL_TIMESTEP)
    kwargs.update(environment_kwargs or {})
    return control.Environment(physics, task, time_limit=time_limit, **kwargs)
