"""Attach a robot MJCF to a scene programmatically (MjSpec) and compile the combined model."""

from __future__ import annotations

from pathlib import Path

import mujoco

from safenav.tasks.lidar import NUMERIC_NAME as LIDAR_NUMERIC
from safenav.tasks.lidar import LidarConfig, add_lidar
from safenav.tasks.scene import GOAL_SITE, ROBOT_PREFIX, Scene, SceneError, callback_hint

__all__ = ["GOAL_SITE", "ROBOT_PREFIX", "build_model"]
ROBOT_RADIUS_NUMERIC = "safenav_robot_radius"


def build_model(
    scene: Scene,
    robot_xml: Path,
    lidar: LidarConfig,
    *,
    robot_radius: float,
    timestep: float,
    integrator: mujoco.mjtIntegrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    base_body: str = "base",
    lidar_mount: str = "lidar",
    numerics: dict[str, list[float]] | None = None,
) -> mujoco.MjModel:
    """Compile ``scene`` with the robot attached under ``robot/``, its lidar and a goal marker."""
    robot = mujoco.MjSpec.from_file(str(robot_xml))
    body = robot.body(base_body)
    mount = robot.site(lidar_mount)
    if body is None or mount is None:
        raise ValueError(f"{robot_xml}: needs a body '{base_body}' and a site '{lidar_mount}' on it")
    add_lidar(body, mount, robot, lidar)

    arena = scene.spec()
    arena.option.timestep = timestep
    arena.option.integrator = integrator
    # pyramidal cones are anisotropic in the world frame: a wheel pushing near its friction
    # limit then yaws the robot by an amount that depends on its heading
    arena.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    arena.worldbody.add_frame().attach_body(body, ROBOT_PREFIX, "")
    # the goal marker rides a mocap body: its position is data, placed by every kinematics pass
    # (a site of the world body itself is placed once, at compile time, and would stay drawn there)
    arena.worldbody.add_body(name=GOAL_SITE, mocap=True).add_site(
        name=GOAL_SITE, type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.2, 0.002, 0], rgba=[0.1, 0.8, 0.2, 0.5]
    )
    arena.add_numeric(name=LIDAR_NUMERIC, data=lidar.as_numeric())
    arena.add_numeric(name=ROBOT_RADIUS_NUMERIC, data=[robot_radius])
    for name, values in (numerics or {}).items():
        arena.add_numeric(name=name, data=list(values))
    try:
        return arena.compile()
    except ValueError as err:
        raise SceneError(scene.path, f"does not compile with the robot attached: {err}{callback_hint()}") from None
