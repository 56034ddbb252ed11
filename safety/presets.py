"""Filter settings for the shipped robots, and one-call safe environments."""

from __future__ import annotations

import math
from dataclasses import replace

from safenav import tasks
from safenav.safety.escape import EscapeConfig
from safenav.safety.filter import CBFSafetyFilter, FilterConfig
from safenav.safety.nmpc import NMPCController
from safenav.safety.recovery import RecoveryConfig
from safenav.safety.wrappers import SafeEnvironment
from safenav.tasks import aquatic_drone, turtlebot3
from safenav.tasks.aquatic_model import BoatModelParams
from safenav.tasks.hydrodynamics import HydroParams


def turtlebot3_config(**overrides) -> FilterConfig:
    """TurtleBot3: 0.145 m keep-out around every return = the 0.105 m hull + 4 cm (3 x the
    lidar's 1 cm noise, plus 1 cm for the 0.1 s control step); one hull radius more for a return
    in a situation where the policy was found unsafe; boundary following out of deadlocks."""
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
        escape=EscapeConfig(
            follow_distance=0.17,
            follow_speed=0.2,
            heading_gain=2.0,
            stall_steps=8,
            corridor=turtlebot3.ROBOT_RADIUS + 0.045,
            leave_margin=0.05,
            leave_check_range=0.6,
            gap_range=0.6,  # a door in the wall being followed: driven through
            gap_search=0.5,  # ... and looked for either way along the wall where the robot meets it
            open_range=1.5,
            idle_reach=0.75,
            flip_distance=1.5,
            max_follow_steps=300,
        ),
    )
    return replace(cfg, **overrides)


BOAT_SIGMA = 0.35  # m kept between every return and the boat's hull (see aquatic_config)


def aquatic_config(**overrides) -> FilterConfig:
    """Aquatic drone: 0.35 m kept between every return and the hull's 1.35 m x 1.02 m
    rectangle (the guarantee: 3 x the lidar's 2 cm noise and what a scan 0.4 m above the water
    misses of a rock, wider at the waterline), and a 1.5 m berth around the look-ahead point that
    steers early (the boat's momentum, and the drift it cannot push back sideways), giving way
    near the goal so that goals beside an obstacle stay reachable, half a hull length more for a
    return in a situation where the policy was found unsafe; robust to 0.1 m/s of drift beside
    the measured sway; a recovery check on the boat's own dynamics (after each action a
    manoeuvre must still keep the hull 0.15 m off every return, 0.1 m/s more per second
    ahead, with 0.1 m to spare, or the nearest manoeuvre that does replaces it); boundary
    following out of deadlocks (passing openings the berth closes and threading gaps it closes,
    with the berth relieved to 1.2 m meanwhile), homing onto a goal the policy circles (its
    course over ground steered, the boat crabbing against the drift, round an obstacle in its
    way), and from anywhere for a
    policy frozen with nothing in sight (docs/design.md, "The safe distance", "The recovery
    check", "Leaving deadlocks")."""
    cfg = FilterConfig(
        action_low=(-aquatic_drone.MAX_REVERSE, -aquatic_drone.MAX_YAW_RATE),
        action_high=(aquatic_drone.MAX_SURGE, aquatic_drone.MAX_YAW_RATE),
        safe_distance=BOAT_SIGMA,
        footprint=aquatic_drone.HULL_HALF_EXTENTS,
        lookahead=0.4,
        lookahead_keepout=1.5,
        goal_relief=0.0,
        region_margin=aquatic_drone.HULL_HALF_EXTENTS[0],
        gamma=2.0,
        horizon=5.0,
        odometry_size=6,
        lidar_offset=(0.0, 0.0),
        fallback_turn=0.5,
        drift_margin=0.1,
        weights=(1.0, 0.2),  # turning is cheaper than slowing: it gets around obstacles
        # the berth gives way to 1.2 m while the follower passes an opening (docs/design.md,
        # "passing on the boat"); the footprint's rows, the guarantee, stay
        passing_berth=1.2,
        # the heron's constants (assets/aquatic_drone/heron.xml, the defaults of both)
        # the action kept only where a way out keeps 0.1 m to spare (docs/design.md, "The
        # recovery check": 1 colliding episode in 3,600 lake episodes against 3, no success lost)
        recovery=RecoveryConfig.for_boat(HydroParams(), BoatModelParams(), keep_margin=0.1),
        escape=EscapeConfig(
            follow_distance=2.0,
            follow_speed=0.6,
            heading_gain=0.6,
            stall_window=30,
            stall_steps=24,
            min_progress=0.3,
            idle_window=200,
            idle_progress=0.5,
            idle_reach=4.0,
            still_distance=0.5,  # the boat's "stuck" radius: drift moves a stopped boat
            still_window=100,  # ... over 10 s, as the harness counts a stuck episode
            corridor=aquatic_drone.HULL_HALF_EXTENTS[1] + BOAT_SIGMA,  # the hull's half-width + sigma
            leave_margin=0.5,
            leave_check_range=3.0,
            open_range=4.0,
            flip_distance=4.0,
            max_follow_steps=150,
            stuck_distance=0.3,
            # homing's options (docs/benchmarks.md, "Homing's options on the boat"): with the
            # recovery check they add successes on the lakes without adding contacts
            orbit_window=200,
            home_aim=0.6,
            reverse_speed=0.3,
            # homing steers its course over ground (over 1 s of track), not its heading: a boat
            # the current sets sideways crabs onto its aim instead of sliding past it onto the
            # bank beyond (docs/design.md, "Leaving deadlocks")
            course_window=10,
            # homing meets a buoy between it and its goal as a hit, not only once stalled (a boat
            # the current carries never looks stalled), and steers round it on the nearest
            # heading 1.2 m clear of it (the passing berth's width) before it follows the
            # boundary (docs/design.md, "Leaving deadlocks")
            home_hit=True,
            home_detour=1.2,
            # following down the middle of a gap 2.4-3.1 m wide (the passing corridor to twice
            # the berth) between the followed boundary and a return across the way, the berth
            # relieved to the passing berth meanwhile: a gap the full berth closes, beside an
            # island or between a rock and the bank (docs/design.md, "Leaving deadlocks")
            thread_width=3.1,
            # passing openings the full berth closes: a corridor as wide as the passing berth,
            # its far end 2 m clear of every return (where the pass hands back to the full
            # berth), no more than 90 degrees off the heading (a boat turning on the spot
            # drifts), and none begun with a return nearer than the follower's own distance
            gap_range=4.0,
            gap_corridor=1.2,
            gap_exit_clearance=2.0,
            gap_max_turn=math.pi / 2,
            gap_start_clearance=2.0,
        ),
    )
    return replace(cfg, **overrides)


PRESETS = {"turtlebot3": turtlebot3_config, "aquatic_drone": aquatic_config}


def config_for_task(task: str, **overrides) -> FilterConfig:
    """The preset configuration for a task named ``domain/task`` (e.g. a policy file's ``task``)."""
    domain = task.partition("/")[0]
    if domain not in PRESETS:
        raise ValueError(f"no filter preset for the task {task!r} (known: {', '.join(PRESETS)})")
    return PRESETS[domain](**overrides)


def filter_for(env, **overrides) -> CBFSafetyFilter:
    """The preset filter for the robot of a safenav environment."""
    if isinstance(env.task, aquatic_drone.AquaticMonitoring):
        return CBFSafetyFilter(aquatic_config(**{"goal_radius": env.task.goal_radius, **overrides}))
    if isinstance(env.task, turtlebot3.Turtlebot3Goal):
        return CBFSafetyFilter(turtlebot3_config(**overrides))
    raise TypeError(f"no filter preset for task {type(env.task).__name__}")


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
