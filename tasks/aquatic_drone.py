"""Aquatic monitoring: a Heron-like surface drone reaching targets on a lake.

Hydrodynamics come from the compiled ``mjcb_passive`` callback (tasks/hydrodynamics.py);
disturbances (water current field, wind/wave gusts, range and odometry noise) are drawn from
the episode's seeded generator, so an episode spec fixes them too. The action is the paper's
reference ``[v1, omega3]``; a low-level controller (PI by default, pluggable) turns it into
the two thrusts.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from dm_control.mujoco import wrapper
from dm_control.rl import control

from safenav import assets
from safenav.tasks import hydrodynamics
from safenav.tasks.checks import InputError, number, overrides
from safenav.tasks.episodes import SpawnRules
from safenav.tasks.geometry import wrap_angle
from safenav.tasks.lidar import LidarConfig
from safenav.tasks.low_level import PIThrustController, ThrustController
from safenav.tasks.model_builder import ROBOT_PREFIX, build_model
from safenav.tasks.navigation import (
    NavigationPhysics,
    NavigationTask,
    RewardConfig,
    check_task_arguments,
    make_environment,
    task_configs,
)
from safenav.tasks.registry import register
from safenav.tasks.scene import load_scene

TIMESTEP = 0.005
ROBOT_RADIUS = 0.84  # half-diagonal of the 1.35 m x 1.0 m footprint
HULL_HALF_EXTENTS = (0.675, 0.51)  # the two hull capsules' rectangle (assets/aquatic_drone/heron.xml)
MAX_SURGE = 1.5  # m/s (reference bound; flat-out thrust gives ~1.7 m/s)
MAX_REVERSE = 0.5  # m/s astern, so that a filter can back away from what drifts it
MAX_YAW_RATE = 1.0  # rad/s
DEFAULT_TIME_LIMIT = 90.0
DEFAULT_LIDAR = LidarConfig(range_min=0.2, range_max=8.0, noise_std=0.02)
DEFAULT_SPAWN = SpawnRules(robot_radius=ROBOT_RADIUS, start_clearance=0.5, goal_clearance=0.3, min_goal_distance=5.0)


@dataclass(frozen=True)
class Disturbances:
    """Per-episode water current and gusts, and sensor noise (0 everywhere = calm water)."""

    current_speed: tuple[float, float] = (0.0, 0.15)  # uniform drift speed range (m/s), random heading
    current_field: float = 0.05  # amplitude of the cellular current field (m/s)
    current_wavelength: float = 8.0  # (m)
    gust_force: float = 3.0  # stationary std of the gust force (N), Ornstein-Uhlenbeck
    gust_torque: float = 0.5  # (N m)
    gust_time: float = 2.0  # correlation time (s)
    odometry_position: float = 0.02  # odometry noise std (m)
    odometry_angle: float = 0.005  # (rad)

    def __post_init__(self):
        speed = self.current_speed
        if not (isinstance(speed, (tuple, list)) and len(speed) == 2):
            raise InputError(f"disturbances current_speed must be a (low, high) pair of m/s, got {speed!r}")
        low = number("disturbances current_speed low", speed[0], low=0.0)
        number("disturbances current_speed high", speed[1], low=low)
        object.__setattr__(self, "current_speed", (float(speed[0]), float(speed[1])))
        for name in ("current_field", "gust_force", "gust_torque", "odometry_position", "odometry_angle"):
            number(f"disturbances {name}", getattr(self, name), low=0.0)
        number("disturbances current_wavelength", self.current_wavelength, low=0.0, low_open=True)
        number("disturbances gust_time", self.gust_time, low=0.0, low_open=True)

    @classmethod
    def level(cls, name: str) -> Disturbances:
        """Presets: ``calm`` (none), ``moderate`` (default), ``rough``."""
        if name == "calm":
            return cls((0.0, 0.0), 0.0, 8.0, 0.0, 0.0, 2.0, 0.0, 0.0)
        if name == "moderate":
            return cls()
        if name == "rough":
            return cls((0.1, 0.35), 0.12, 6.0, 8.0, 1.5, 1.5, 0.05, 0.01)
        raise ValueError(f"unknown disturbance level {name!r}; choose calm, moderate or rough")


def float_height(params: HydroParams, mass: float, gravity: float = 9.81) -> float:
    """Body height at which buoyancy carries ``mass`` on an even keel (bisection on the draft)."""
    hulls = len(params.hull_centres)
    weight = mass / (params.rho * params.buoyancy * params.hull_length * hulls)
    lo, hi = -params.hull_radius, params.hull_radius
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if hydrodynamics.submerged_area(params.hull_radius, mid) < weight:
            lo = mid
        else:
            hi = mid
    depth = 0.5 * (lo + hi)  # hull axis depth below the water line
    return params.water_level - params.hull_centres[0][2] - depth


HydroParams = hydrodynamics.HydroParams


class AquaticPhysics(NavigationPhysics):
    """NavigationPhysics plus the drone's thrusters, attitude and body-frame velocities."""

    footprint_half_extents = HULL_HALF_EXTENTS  # the clearance is the hull rectangle's, not its disc's

    def _bind(self) -> None:
        super()._bind()
        m = self.model.ptr
        self._left = m.actuator(f"{ROBOT_PREFIX}thruster_left").id
        self._right = m.actuator(f"{ROBOT_PREFIX}thruster_right").id
        self.hydro = hydrodynamics.params_vector(m)
        # every process that builds, copies or unpickles a boat needs the callback
        hydrodynamics.install()

    def step(self, nstep: int = 1) -> None:
        """Step as NavigationPhysics does, first making sure the hydrodynamics are installed.

        Someone may have replaced the process-global callback since this boat was built; then
        ours goes back on top, chaining to theirs, rather than the boat silently sinking.
        """
        if not hydrodynamics.installed():
            hydrodynamics.install()
        super().step(nstep)

    def set_thrusts(self, left: float, right: float) -> None:
        """Thruster commands (N); each passes the motors' first-order lag."""
        ctrl = self._d.ctrl
        ctrl[self._left] = left
        ctrl[self._right] = right

    def thrusts(self) -> tuple[float, float]:
        """Thrust the motors deliver now (N), after their lag."""
        f = self._d.actuator_force
        return float(f[self._left]), float(f[self._right])

    def attitude(self) -> tuple[float, float, float]:
        """Roll, pitch, yaw (rad; ZYX Euler angles of the hull)."""
        w, x, y, z = self._d.qpos[self._qadr + 3 : self._qadr + 7].tolist()
        roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
        pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
        yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
        return roll, pitch, yaw

    def body_velocity6(self) -> np.ndarray:
        """``[v1, v2, v3, omega1, omega2, omega3]`` in the body frame (the paper's state)."""
        rot = self._d.xmat[self._base].reshape(3, 3)
        qv = self._d.qvel[self._vadr : self._vadr + 6]
        return np.concatenate([rot.T @ qv[:3], qv[3:]])

    def model_state(self) -> np.ndarray:
        """The control model's state ``[p_x, p_y, psi, v1, v2, omega3, T_l, T_r]`` (tasks/aquatic_model.py)."""
        v = self.body_velocity6()
        tl, tr = self.thrusts()
        x, y = self._d.qpos[self._qadr : self._qadr + 2]
        return np.array([x, y, self.attitude()[2], v[0], v[1], v[5], tl, tr])

    def surge_and_yaw_rate(self) -> tuple[float, float]:
        """Body-frame forward speed over ground (m/s) and yaw rate (rad/s)."""
        rot = self._d.xmat[self._base]
        vx, vy, vz = self._d.qvel[self._vadr : self._vadr + 3].tolist()
        return rot[0] * vx + rot[3] * vy + rot[6] * vz, float(self._d.qvel[self._vadr + 5])


class AquaticMonitoring(NavigationTask):
    """Reach target locations on a lake; action ``[v1, omega3]`` (m/s, rad/s)."""

    stuck_distance = 0.5  # a drifting hull moves a little even when it is going nowhere
    odometry_names = ("x", "y", "z", "roll", "pitch", "yaw")
    odometry_bounds = (
        np.array([-np.inf, -np.inf, -np.inf, -np.pi, -np.pi / 2, -np.pi]),
        np.array([np.inf, np.inf, np.inf, np.pi, np.pi / 2, np.pi]),
    )

    def __init__(self, scene, *, controller: ThrustController, disturbances: Disturbances, start_height: float, **kw):
        super().__init__(scene, **kw)
        self.action_low = np.array([-MAX_REVERSE, -MAX_YAW_RATE])
        self.action_high = np.array([MAX_SURGE, MAX_YAW_RATE])
        self.controller = controller
        self.disturbances = disturbances
        self.start_height = start_height

    def initialize_episode(self, physics: AquaticPhysics) -> None:
        """Place the episode; draw its current and reset gusts and the controller."""
        super().initialize_episode(physics)
        dist, rng = self.disturbances, self._noise
        speed = rng.uniform(*dist.current_speed)
        heading = rng.uniform(-math.pi, math.pi)
        phase = rng.uniform(0, 2 * math.pi)
        hydrodynamics.set_current(
            physics.model.ptr,
            speed * math.cos(heading),
            speed * math.sin(heading),
            dist.current_field,
            dist.current_wavelength,
            phase,
        )
        self._gust = np.zeros(3)  # Fx, Fy, Mz in the world frame
        self._thrust_command = (0.0, 0.0)
        physics.data.ptr.xfrc_applied[physics._base] = 0.0
        self.controller.reset(physics)

    def _update_gust(self, physics: AquaticPhysics) -> None:
        dist = self.disturbances
        if dist.gust_force == 0 and dist.gust_torque == 0:
            return
        a = math.exp(-0.1 / dist.gust_time)
        scale = math.sqrt(1 - a * a) * np.array([dist.gust_force, dist.gust_force, dist.gust_torque])
        self._gust = a * self._gust + scale * self._noise.standard_normal(3)
        frc = physics.data.ptr.xfrc_applied[physics._base]
        frc[0], frc[1], frc[5] = self._gust

    def apply_action(self, physics: AquaticPhysics, v: float, omega: float) -> None:
        """Gusts for this step, then the low-level controller's thrusts."""
        self._update_gust(physics)
        left, right = self.controller(physics, v, omega)
        self._thrust_command = (left, right)
        physics.set_thrusts(left, right)

    def odometry(self, physics: AquaticPhysics, x: float, y: float, yaw: float) -> np.ndarray:
        """``(x, y, z, roll, pitch, yaw)`` with the configured odometry noise."""
        roll, pitch, _ = physics.attitude()
        odo = np.array((x, y, physics.height(), roll, pitch, yaw))
        dist = self.disturbances
        if dist.odometry_position > 0 or dist.odometry_angle > 0:
            sigma = np.array([dist.odometry_position] * 3 + [dist.odometry_angle] * 3)
            odo += sigma * self._noise.standard_normal(6)
            odo[3:] = wrap_angle(odo[3:])
            odo[4] = min(max(odo[4], -np.pi / 2), np.pi / 2)
        return odo

    def robot_info(self, physics: AquaticPhysics) -> dict:
        """The thrusts last commanded, the gust acting now, and the body-frame velocity over
        ground ``(surge, sway, yaw rate)`` as the low-level controller reads it (what a safety
        layer needs of the drift: the hull cannot push back sideways)."""
        v = physics.body_velocity6()
        return {
            "thrust_command": self._thrust_command,
            "gust": tuple(self._gust.tolist()),
            "body_velocity": (float(v[0]), float(v[1]), float(v[5])),
        }


def build_physics(scene, lidar: LidarConfig = DEFAULT_LIDAR) -> AquaticPhysics:
    """The drone attached to a lake ``scene`` (a Scene), compiled, its hydrodynamics packed."""
    robot = mujoco.MjSpec.from_file(str(assets.heron()))
    params = HydroParams.from_spec_numerics({n.name: list(n.data) for n in robot.numerics})
    model = build_model(
        scene,
        assets.heron(),
        lidar,
        robot_radius=ROBOT_RADIUS,
        timestep=TIMESTEP,
        numerics={hydrodynamics.PACKED_NAME: params.pack()},
    )
    hydrodynamics.params_vector(model)[hydrodynamics.P_BODY] = model.body(f"{ROBOT_PREFIX}base").id
    return AquaticPhysics.from_model(wrapper.MjModel(model))


@register("aquatic_drone", "monitoring")
def monitoring(
    scene: str | Path = "lake_buoys",
    *,
    time_limit: float = DEFAULT_TIME_LIMIT,
    lidar: LidarConfig | dict | None = None,
    spawn: SpawnRules | dict | None = None,
    reward: RewardConfig | dict | None = None,
    disturbances: str | Disturbances | dict = "moderate",
    controller: ThrustController | None = None,
    randomize_layout: bool | None = None,
    goal_radius: float = 0.5,
    terminate_on_collision: bool = False,
    random: int | np.random.RandomState | None = None,
    environment_kwargs: dict | None = None,
) -> control.Environment:
    """Aquatic-drone monitoring on a lake ``scene`` (a shipped name or an MJCF path)."""
    check_task_arguments(goal_radius, terminate_on_collision, random)
    number("time_limit (seconds)", time_limit, low=0.0, low_open=True)  # before the scene is compiled
    if isinstance(disturbances, str):
        disturbances = Disturbances.level(disturbances)
    elif not isinstance(disturbances, Disturbances):
        disturbances = Disturbances(**overrides("disturbances", disturbances, Disturbances))
    if controller is not None and not (callable(controller) and callable(getattr(controller, "reset", None))):
        raise InputError(
            f"controller must be a ThrustController (reset(physics) and a call giving thrusts), "
            f"got {type(controller).__name__}"
        )
    scene = load_scene(scene)
    scene.check_robot("aquatic_drone")
    lidar, spawn, reward = task_configs(lidar, spawn, reward, randomize_layout, DEFAULT_LIDAR, DEFAULT_SPAWN)
    physics = build_physics(scene, lidar)
    params = HydroParams.from_model(physics.model.ptr)
    if controller is None:
        distance = float(physics.model.ptr.numeric(f"{ROBOT_PREFIX}motor_distance").data[0])
        controller = PIThrustController(params, motor_distance=distance)
    mass = float(physics.model.ptr.body_subtreemass[physics._base])
    task = AquaticMonitoring(
        scene,
        controller=controller,
        disturbances=disturbances,
        start_height=float_height(params, mass, -physics.model.ptr.opt.gravity[2]),
        spawn=spawn,
        reward=reward,
        goal_radius=goal_radius,
        terminate_on_collision=terminate_on_collision,
        random=random,
    )
    return make_environment(physics, task, time_limit, environment_kwargs)
