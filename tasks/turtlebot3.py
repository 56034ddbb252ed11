"""TurtleBot3 Burger goal navigation: differential drive on velocity-controlled wheels."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from dm_control.mujoco import wrapper
from dm_control.rl import control

from safenav import assets
from safenav.tasks.checks import flag, number
from safenav.tasks.episodes import SpawnRules
from safenav.tasks.lidar import LidarConfig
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
from safenav.tasks.scene import SceneError, load_scene

# ROBOTIS burger.yaml / turtlebot3_burger.urdf (assets/turtlebot3/README.md)
WHEEL_RADIUS = 0.033
WHEEL_SEPARATION = 0.160
MAX_WHEEL_SPEED = 6.67  # rad/s, Dynamixel XL430 at 61 rpm
MAX_LINEAR_SPEED = 0.22  # m/s
MAX_ANGULAR_SPEED = 2.84  # rad/s
ROBOT_RADIUS = 0.105
TIMESTEP = 0.005

DEFAULT_TIME_LIMIT = 60.0


def wheel_speeds(v: float, omega: float) -> tuple[float, float, bool]:
    """Differential-drive inverse kinematics: wheel speeds (left, right) in rad/s.

    If a wheel would exceed its limit both are scaled down together, keeping the path's
    curvature; the flag says whether that happened.
    """
    half = 0.5 * WHEEL_SEPARATION * omega
    left, right = (v - half) / WHEEL_RADIUS, (v + half) / WHEEL_RADIUS
    peak = max(abs(left), abs(right))
    if peak > MAX_WHEEL_SPEED:
        scale = MAX_WHEEL_SPEED / peak
        return left * scale, right * scale, True
    return left, right, False


class Turtlebot3Physics(NavigationPhysics):
    """NavigationPhysics plus the Burger's wheel actuators."""

    def _bind(self) -> None:
        super()._bind()
        m = self.model.ptr
        self._left = m.actuator(f"{ROBOT_PREFIX}wheel_left").id
        self._right = m.actuator(f"{ROBOT_PREFIX}wheel_right").id

    def set_wheel_speeds(self, left: float, right: float) -> None:
        """Command the wheel velocity servos (rad/s)."""
        ctrl = self._d.ctrl
        ctrl[self._left] = left
        ctrl[self._right] = right


class Turtlebot3Goal(NavigationTask):
    """Drive the Burger to a goal; the action is ``[v, omega]`` in m/s and rad/s."""

    def __init__(self, scene, *, reverse: bool = False, **kwargs):
        super().__init__(scene, **kwargs)
        self.action_low = np.array([-MAX_LINEAR_SPEED if reverse else 0.0, -MAX_ANGULAR_SPEED])
        self.action_high = np.array([MAX_LINEAR_SPEED, MAX_ANGULAR_SPEED])

    def initialize_episode(self, physics: Turtlebot3Physics) -> None:
        """Place the episode, wheels at rest."""
        super().initialize_episode(physics)
        self._wheel_saturated_steps = 0

    def apply_action(self, physics: Turtlebot3Physics, v: float, omega: float) -> None:
        """Inverse kinematics to the two wheel velocity servos."""
        left, right, saturated = wheel_speeds(v, omega)
        self._wheel_saturated_steps += saturated
        physics.set_wheel_speeds(left, right)

    def robot_info(self, physics: Turtlebot3Physics) -> dict:
        """Steps of this episode on which a wheel would have passed its speed limit."""
        return {"wheel_saturated_steps": self._wheel_saturated_steps}


def build_physics(scene, lidar: LidarConfig = LidarConfig()) -> Turtlebot3Physics:
    """The Burger attached to ``scene`` (a Scene), compiled."""
    model = build_model(scene, assets.turtlebot3_burger(), lidar, robot_radius=ROBOT_RADIUS, timestep=TIMESTEP)
    return Turtlebot3Physics.from_model(wrapper.MjModel(model))


@register("turtlebot3", "goal")
def goal(
    scene: str | Path = "open_room",
    *,
    time_limit: float = DEFAULT_TIME_LIMIT,
    lidar: LidarConfig | dict | None = None,
    spawn: SpawnRules | dict | None = None,
    reward: RewardConfig | dict | None = None,
    randomize_layout: bool | None = None,
    goal_radius: float = 0.2,
    terminate_on_collision: bool = False,
    reverse: bool = False,
    random: int | np.random.RandomState | None = None,
    environment_kwargs: dict | None = None,
) -> control.Environment:
    """TurtleBot3 Burger goal navigation in ``scene`` (a shipped name or an MJCF path)."""
    check_task_arguments(goal_radius, terminate_on_collision, random)
    flag("reverse", reverse)
    number("time_limit (seconds)", time_limit, low=0.0, low_open=True)  # before the scene is compiled
    scene = load_scene(scene)
    scene.check_robot("turtlebot3")
    if not scene.has_floor:
        raise SceneError(scene.path, "a TurtleBot3 drives on a floor: add a collidable plane geom to the worldbody")
    lidar, spawn, reward = task_configs(lidar, spawn, reward, randomize_layout)
    physics = build_physics(scene, lidar)
    task = Turtlebot3Goal(
        scene,
        spawn=spawn,
        reward=reward,
        goal_radius=goal_radius,
        terminate_on_collision=terminate_on_collision,
        reverse=reverse,
        random=random,
    )
    return make_environment(physics, task, time_limit, environment_kwargs)
