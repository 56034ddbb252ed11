"""The safety layer's settings for the shipped robots, and one-call safe environments.

Each robot's preset is a :class:`~safenav.safety.layer.LayerConfig`: the filter's, the escape
supervisor's and the backup check's settings, every part on. ``layer=`` picks an ablation row
(``lidar``, ``regions``, ``escape``, ``full``: safety/layer.py's ``LAYERS``); the robot's
constants (hull, thrusters, hydrodynamics) come in here, not in the generic parts.
"""

from __future__ import annotations

import math
from dataclasses import fields, replace

from safenav import tasks
from safenav.safety.backup_check import BackupConfig
from safenav.safety.deadlock_escape import EscapeConfig
from safenav.safety.filter import FilterConfig
from safenav.safety.layer import LayerConfig, SafetyLayer
from safenav.safety.nmpc import NMPCController
from safenav.safety.wrappers import SafeEnvironment
from safenav.tasks import aquatic_drone, turtlebot3
from safenav.tasks.aquatic_model import COEFFICIENTS, BoatModelParams, planar_coefficients
from safenav.tasks.hydrodynamics import HydroParams
from safenav.tasks.low_level import THRUST_MAX, THRUST_MIN

_FILTER_FIELDS = {f.name for f in fields(FilterConfig)}


def _with(config: LayerConfig, overrides: dict) -> LayerConfig:
    """``config`` with ``overrides``: FilterConfig fields, ``escape``, ``backup``, ``parts`` or
    ``layer`` (an ablation row)."""
    layer = overrides.pop("layer", None)
    filter_overrides = {key: overrides.pop(key) for key in list(overrides) if key in _FILTER_FIELDS}
    unknown = [key for key in overrides if key not in ("escape", "backup", "parts")]
    if unknown:
        allowed = ", ".join(sorted(_FILTER_FIELDS | {"escape", "backup", "parts", "layer"}))
        raise ValueError(f"unknown safety-layer setting {', '.join(unknown)}; allowed: {allowed}")
    config = replace(config, filter=replace(config.filter, **filter_overrides), **overrides)
    return config.with_layer(layer) if layer is not None else config


def boat_backup(hydro: HydroParams, boat: BoatModelParams = BoatModelParams(), **overrides) -> BackupConfig:
    """The backup check's model from a boat's hydrodynamics and thrusters: the sway drag
    ``1/2 rho C_y A_y / m``, the surge gained (lost) at full thrust ahead (astern) from rest,
    the yaw acceleration at full differential thrust; ``overrides`` for the rest."""
    theta = dict(zip(COEFFICIENTS, planar_coefficients(hydro, boat), strict=True))
    derived = dict(
        sway_drag=float(theta["k_y"] / theta["mass"]),
        accel=(2.0 * THRUST_MAX / boat.mass, -2.0 * THRUST_MIN / boat.mass),
        yaw_accel=float((THRUST_MAX - THRUST_MIN) * theta["half_motor_distance"] / boat.inertia_z),
    )
    return BackupConfig(**{**derived, **overrides})


def turtlebot3_config(**overrides) -> LayerConfig:
    """TurtleBot3: 0.145 m keep-out around every return = the 0.105 m hull + 4 cm (3 x the
    lidar's 1 cm noise, plus 1 cm for the 0.1 s control step); one hull radius more for a return
    in a situation where the policy was found unsafe; the escape supervisor out of deadlocks; no
    backup check (a unicycle's velocity follows its action)."""
    cfg = FilterConfig(
        action_low=(0.0, -turtlebot3.MAX_ANGULAR_SPEED),
        action_high=(turtlebot3.MAX_LINEAR_SPEED, turtlebot3.MAX_ANGULAR_SPEED),
        safe_distance=turtlebot3.ROBOT_RADIUS + 0.04,
        lookahead=0.08,
        gamma=1.5,
        horizon=1.0,
        odometry_size=3,
        lidar_offset=(-0.032, 0.0),
        region_margin=turtlebot3.ROBOT_RADIUS,
    )
    escape = EscapeConfig(
        follow_distance=0.17,
        follow_speed=0.2,
        heading_gain=2.0,
        leave_margin=0.05,
        leave_check_range=0.6,
        gap_range=0.6,  # a door in the wall being followed: driven through
        gap_search=0.5,  # ... and looked for either way along the wall where the robot meets it
        open_range=1.5,
        idle_reach=0.75,
        max_follow_steps=300,
    )
    return _with(LayerConfig(cfg, escape), overrides)


BOAT_SIGMA = 0.35  # m kept between every return and the boat's hull (see aquatic_config)
BOAT_PASSAGE = 1.2  # m: the boat's passing corridor half-width and the berth it narrows to (see aquatic_config)


def aquatic_config(**overrides) -> LayerConfig:
    """Aquatic drone: 0.35 m kept between every return and the hull's 1.35 m x 1.02 m
    rectangle (the guarantee: 3 x the lidar's 2 cm noise and what a scan 0.4 m above the water
    misses of a rock, wider at the waterline); a 1.5 m berth around the look-ahead point that
    steers early (the boat's momentum, and the drift it cannot push back sideways), giving way
    near the goal; half a hull length more for a return in a situation where the policy was
    found unsafe; robust to 0.1 m/s of drift beside the measured sway. The escape supervisor
    follows, passes, threads and homes (the berth narrowed to the 1.2 m passage meanwhile); the
    backup check keeps a way out on the boat's dynamics (a manoeuvre must still keep the hull
    0.15 m off every return, 0.1 m/s more per second ahead, with 0.1 m to spare). docs/design.md,
    "The safe distance", "The escape supervisor", "The backup check"."""
    cfg = FilterConfig(
        action_low=(-aquatic_drone.MAX_REVERSE, -aquatic_drone.MAX_YAW_RATE),
        action_high=(aquatic_drone.MAX_SURGE, aquatic_drone.MAX_YAW_RATE),
        safe_distance=BOAT_SIGMA,
        footprint=aquatic_drone.HULL_HALF_EXTENTS,
        lookahead=0.4,
        lookahead_keepout=1.5,
        region_margin=aquatic_drone.HULL_HALF_EXTENTS[0],
        gamma=2.0,
        horizon=5.0,
        odometry_size=6,
        lidar_offset=(0.0, 0.0),
        drift_margin=0.1,
        weights=(1.0, 0.2),  # turning is cheaper than slowing: it gets around obstacles
    )
    # the heron's constants (assets/aquatic_drone/heron.xml, the defaults of both); the action
    # kept only where a way out keeps 0.1 m to spare (docs/design.md, "The backup check")
    backup = boat_backup(HydroParams(), BoatModelParams(), keep_margin=0.1)
    escape = EscapeConfig(
        follow_distance=2.0,
        follow_speed=0.6,
        heading_gain=0.6,
        stall_window=30,
        min_progress=0.3,
        idle_window=200,
        idle_progress=0.5,
        idle_reach=4.0,
        leave_margin=0.5,
        leave_check_range=3.0,
        open_range=4.0,
        max_follow_steps=150,
        # the passage: openings the full berth closes are passed through a corridor this wide,
        # homing's detour keeps it, and the berth narrows to it meanwhile (the footprint's rows,
        # the guarantee, stay); threading follows the middle of gaps 2.4-3.1 m wide (twice the
        # passage to twice the berth); an opening's far end and the robot 2 m clear of every
        # return, no more than 90 degrees off the heading (a boat turning on the spot drifts)
        passage=BOAT_PASSAGE,
        thread_width=3.1,
        gap_range=4.0,
        gap_clearance=2.0,
        gap_max_turn=math.pi / 2,
    )
    return _with(LayerConfig(cfg, escape, backup), overrides)


PRESETS = {"turtlebot3": turtlebot3_config, "aquatic_drone": aquatic_config}


def config_for_task(task: str, **overrides) -> LayerConfig:
    """The preset configuration for a task named ``domain/task`` (e.g. a policy file's ``task``)."""
    domain = task.partition("/")[0]
    if domain not in PRESETS:
        raise ValueError(f"no filter preset for the task {task!r} (known: {', '.join(PRESETS)})")
    return PRESETS[domain](**overrides)


def filter_for(env, **overrides) -> SafetyLayer:
    """The preset safety layer for the robot of a safenav environment (``overrides``: see
    :func:`turtlebot3_config`; ``layer="lidar"`` and so on for an ablation row)."""
    if isinstance(env.task, aquatic_drone.AquaticMonitoring):
        config = aquatic_config(**overrides)
    elif isinstance(env.task, turtlebot3.Turtlebot3Goal):
        config = turtlebot3_config(**overrides)
    else:
        raise TypeError(f"no filter preset for task {type(env.task).__name__}")
    task = env.task
    return SafetyLayer(
        config,
        goal_radius=task.goal_radius,
        control_dt=float(env.control_timestep()),
        stuck_distance=task.stuck_distance,
    )


def make_safe_env(
    domain: str, task: str, task_kwargs: dict | None = None, low_level: str = "nmpc", **filter_overrides
) -> SafeEnvironment:
    """``tasks.load`` then wrap it with the robot's preset filter.

    For the aquatic drone the CBF-QP's reference goes to the NMPC (``low_level="nmpc"``, the
    paper's pipeline) unless ``task_kwargs`` names a controller or ``low_level="pi"``.
    """
    env = tasks.load(domain, task, task_kwargs=task_kwargs)
    set_low_level(env, low_level, task_kwargs)
    return SafeEnvironment(env, filter_for(env, **filter_overrides))


LOW_LEVELS = ("nmpc", "pi")


def set_low_level(env, low_level: str, task_kwargs: dict | None = None) -> None:
    """Give an aquatic-drone env the NMPC (``"nmpc"``) or leave its PI tracker (``"pi"``).

    A controller named in ``task_kwargs`` is kept; other robots are left as they are.
    """
    if low_level not in LOW_LEVELS:
        raise ValueError(f"low_level={low_level!r}: expected one of {LOW_LEVELS}")
    if isinstance(env.task, aquatic_drone.AquaticMonitoring) and low_level == "nmpc":
        if "controller" not in (task_kwargs or {}):
            env.task.controller = nmpc_for(env)


def nmpc_for(env, **options) -> NMPCController:
    """An NMPC built on the hydrodynamic parameters of the environment's own model.

    ``options`` go to :class:`~safenav.safety.nmpc.NMPCController` (``solver="casadi"``, ...).
    """
    model = env.physics.model.ptr
    hydro = HydroParams.from_model(model)
    boat = BoatModelParams(
        mass=float(model.body_subtreemass[env.physics._base]),
        inertia_z=float(model.body_inertia[env.physics._base][2]),
        motor_distance=float(model.numeric("robot/motor_distance").data[0]),
    )
    return NMPCController(hydro, boat, **options)
