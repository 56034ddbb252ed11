"""The CBF safety filter: ``certify(observation, action) -> (safe_action, info)``.

Obstacles are what the lidar sees now (the closest return of each sector, placed on the
sector's centre bearing), plus, from the enumeration, a wider keep-out for a return whose
situation lies in one of the policy's *unsafe regions* (safety/unsafe_regions.py) or any *unsafe
areas* ``(cx, cy, radius)`` the caller supplies; each becomes one barrier row of the CBF-QP
(safety/barriers.py, safety/cbf_qp.py).

Documented behaviour on bad input and failure, never an exception in the control loop:

* non-finite observation  -> the fallback action, ``info["status"] = "invalid_observation"``;
* non-finite or wrong-shaped action -> corrected as if it were the fallback action
                             (``nominal_invalid``, counted in ``invalid_actions``);
* a zero range (contact)  -> the fallback action (``status = "contact"``, counted);
* infeasible barriers     -> the least-violating action, ``info["slack"] > 0``; a row that no
                             action in the bounds meets asks for the most they give (a
                             return's) or is set aside (an area's), counted in
                             ``stats.unmeetable_rows``, rather than relaxing the rest;
* solver failure          -> the fallback action, counted in ``failures``.

``drift_margin`` makes each barrier robust to an unmodelled drift of that speed (the boat's
current and gusts, which it cannot cancel sideways): ``grad h . (f + G a) + gamma h >=
|grad h| drift_margin``.

Returns are placed where they are: with ``ranges_rays`` (every ray's reading, the task's
``info["ranges_rays"]``) each sector's ray nearest the robot's footprint at its own bearing;
with sector minima only, at the sector's centre. Each return gives two rows: one keeping
``safe_distance`` between it and the robot's footprint (a rectangle, ``footprint``; a point for
a round robot, where it is the paper's barrier on the robot's centre: the guarantee) and one on
the look-ahead point with the largest radius that the first implies (so it never forbids a
state the first allows, turning on the spot included; what lets the QP steer around the return
instead of only braking), or a wider berth (``lookahead_keepout``), longer by
``sway_berth_time`` seconds of the measured sway toward the return (a hull set sideways onto
it), that may give way on the final approach to the goal (``goal_relief``) and while the
boundary follower passes an opening or threads a gap (``passing_berth``). Areas act on the
look-ahead point. Where the task
measures the velocity (``body_velocity``), the sway enters each row, and with ``velocity_lag``
the rows are second order on it (safety/barriers.py).

The fallback stops and turns away from the nearest return. Deadlocks (the QP stopping the
robot in front of an obstacle that the nominal policy keeps aiming at) are left by boundary
following with a leave condition (safety/escape.py), the layer taking over for a while; every
step it does is counted (``stats.follow_steps``) and reported (``info["following"]``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from numbers import Real

import numpy as np

from safenav.safety import _cbfqp
from safenav.safety.barriers import body_rows, footprint_distance, lookahead_point, sector_points
from safenav.safety.cbf_qp import CBFQP, EXACT_STATUS, QPSolution
from safenav.safety.escape import BoundaryFollower, EscapeConfig
from safenav.safety.recovery import RecoveryCheck, RecoveryConfig
from safenav.tasks.lidar import LidarConfig

# the C step's answers (safety/_cbfqp.c): the exact QP's, and 4, the nominal action already safe;
# any other code hands the step to the numpy route
STEP_STATUS = {**EXACT_STATUS, 4: "NominalFeasible"}


@dataclass(frozen=True)
class FilterConfig:
    """Geometry, gains and bounds of a safety filter for one robot."""

    action_low: tuple[float, float]
    action_high: tuple[float, float]
    safe_distance: float  # sigma: distance kept between every lidar return and the footprint (m)
    lookahead: float  # l (m)
    footprint: tuple[float, float] = (0.0, 0.0)  # half-extents of the hull's rectangle, robot frame (m)
    gamma: float = 1.0  # alpha(h) = gamma h
    horizon: float = 1.5  # returns closer than this to the footprint become barriers (m)
    sectors: int = 15
    odometry_size: int = 3  # flat observations: [ranges (sectors), odometry, goal (2)]
    lidar_offset: tuple[float, float] = (0.0, 0.0)  # lidar position in the robot frame (m)
    max_areas: int = 8
    weights: tuple[float, float] = (1.0, 1.0)
    slack_weight: float = 1e4
    fallback_turn: float = 0.5  # rad/s, the fallback's yaw rate
    drift_margin: float = 0.0  # m/s of unmodelled drift (current, gusts) each barrier must withstand
    velocity_lag: tuple[float, float] | None = None  # (tau_v, tau_omega) s: second-order rows
    lookahead_keepout: float | None = None  # m: the look-ahead point's keep-out (None: what the footprint implies)
    goal_relief: float | None = None  # m: that keep-out gives way near the goal down to this (None: never)
    # m: the berth of a robot at rest; it grows by the measured surge times keepout_time up to
    # lookahead_keepout (a second's travel: what it takes to turn away). None: the full berth always
    keepout_at_rest: float | None = None
    keepout_time: float = 1.0  # s
    # s: a return's look-ahead keep-out grows by this times the measured sway toward it (a hull
    # set sideways onto an obstacle, by the current or a skidding turn, which no thrust pushes
    # back: the time it takes to turn away and get clear). None: off
    sway_berth_time: float | None = None
    # (m, s): each return's look-ahead keep-out is base + time x the speed the robot closes on it
    # (the measured surge and sway toward its bearing), at most the berth: a berth for a hull
    # that moves at a return, not for one that lies beside it. None: the berth for every return
    closing_berth: tuple[float, float] | None = None
    # m: the look-ahead keep-out while the boundary follower drives through an opening it found
    # (EscapeConfig.gap_range) or down the middle of a gap (EscapeConfig.thread_width), never
    # under what the footprint implies: a berth wider than half
    # an opening closes it, and the footprint's rows, the guarantee, still hold there. None: the
    # berth holds while passing too
    passing_berth: float | None = None
    goal_radius: float = 0.0  # m, the task's success radius: where the goal relief is measured from
    escape: EscapeConfig | None = None  # boundary following out of deadlocks (None: off)
    # m added to the look-ahead keep-out of a return whose situation lies in an unsafe region
    # of the policy (safety/unsafe_regions.py): the paper's d_safe = max(sigma, ...)
    region_margin: float = 0.1
    # after a step whose lidar rows could not all be met, the QP's target is this share of the
    # way from the policy's action to that step's safe action (0: off, the default; measured
    # both ways in docs/design.md, "What the filter guarantees")
    infeasible_damping: float = 0.0
    # a check on the robot's dynamics that a way out remains after each action (needs the
    # measured body velocity; safety/recovery.py): None, off
    recovery: RecoveryConfig | None = None

    def __post_init__(self):
        # a bad value here would switch safety off silently (a zero slack weight, a NaN horizon):
        # every field is checked once, at construction, with the field and what is allowed named
        def number(name, value, low=0.0, strict=True):
            ok = isinstance(value, Real) and not isinstance(value, (bool, np.bool_)) and math.isfinite(value)
            if not ok or (value <= low if strict else value < low):
                sign = ">" if strict else ">="
                raise ValueError(f"FilterConfig.{name} must be a finite number {sign} {low}, got {value!r}")

        def pair(name, value):
            try:
                real = all(isinstance(v, Real) and not isinstance(v, (bool, np.bool_)) for v in value)
                values = tuple(float(v) for v in value) if real else ()
            except TypeError:
                values = ()
            if len(values) != 2 or not all(math.isfinite(v) for v in values):
                raise ValueError(f"FilterConfig.{name} must be two finite numbers, got {value!r}")
            return values

        low, high = pair("action_low", self.action_low), pair("action_high", self.action_high)
        if any(lo > hi for lo, hi in zip(low, high, strict=True)):
            raise ValueError(f"FilterConfig.action_low {low} must not exceed action_high {high}")
        for name in ("safe_distance", "gamma", "horizon", "slack_weight"):
            number(name, getattr(self, name))
        for name in ("lookahead", "fallback_turn", "drift_margin", "goal_radius", "region_margin"):
            number(name, getattr(self, name), strict=False)
        number("infeasible_damping", self.infeasible_damping, strict=False)
        if self.infeasible_damping >= 1:
            raise ValueError(f"FilterConfig.infeasible_damping must be in [0, 1), got {self.infeasible_damping!r}")
        for name in ("footprint", "weights", "lidar_offset"):
            values = pair(name, getattr(self, name))
            if name == "footprint" and min(values) < 0:
                raise ValueError(f"FilterConfig.footprint half-extents must be >= 0, got {self.footprint!r}")
            if name == "weights" and min(values) <= 0:
                raise ValueError(f"FilterConfig.weights must be > 0, got {self.weights!r}")
        for name, least in (("sectors", 1), ("odometry_size", 3), ("max_areas", 0)):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < least:
                raise ValueError(f"FilterConfig.{name} must be an integer >= {least}, got {value!r}")
        if self.velocity_lag is not None and min(pair("velocity_lag", self.velocity_lag)) <= 0:
            raise ValueError(f"FilterConfig.velocity_lag must be two time constants > 0, got {self.velocity_lag!r}")
        number("keepout_time", self.keepout_time, strict=False)
        for name in ("lookahead_keepout", "goal_relief", "keepout_at_rest", "sway_berth_time", "passing_berth"):
            if getattr(self, name) is not None:
                number(name, getattr(self, name), strict=False)
        if self.closing_berth is not None:
            if min(pair("closing_berth", self.closing_berth)) < 0:
                what = f"(base m, time s), both >= 0, got {self.closing_berth!r}"
                raise ValueError(f"FilterConfig.closing_berth must be {what}")
        if self.escape is not None and not isinstance(self.escape, EscapeConfig):
            raise ValueError(f"FilterConfig.escape must be an EscapeConfig or None, got {type(self.escape).__name__}")
        if self.recovery is not None and not isinstance(self.recovery, RecoveryConfig):
            kind = type(self.recovery).__name__
            raise ValueError(f"FilterConfig.recovery must be a RecoveryConfig or None, got {kind}")
        if self.recovery is not None:
            # a manoeuvre is sent to the robot as it is: it must lie in the action box
            for name, values, lo, hi in (
                ("speeds", self.recovery.speeds, low[0], high[0]),
                ("turns", self.recovery.turns, low[1], high[1]),
            ):
                if min(values) < lo or max(values) > hi:
                    raise ValueError(
                        f"FilterConfig.recovery.{name} {values!r} must lie within the action bounds [{lo}, {hi}]"
                    )

    @property
    def lookahead_radius(self) -> float:
        """The look-ahead point's radius that the footprint's rows imply: the largest disc around
        it inside the footprint grown by ``safe_distance`` (``safe_distance - lookahead`` for a
        point), so that rows of that radius never forbid what the footprint's rows allow."""
        hx, hy = self.footprint
        return max(self.safe_distance + min(hx - self.lookahead, hy), 0.0)

    def berth(self, surge: float | None, passing: bool = False) -> float:
        """The look-ahead point's keep-out before any goal relief: ``lookahead_keepout``, or with
        ``keepout_at_rest`` that plus ``keepout_time`` times the surge ahead, up to it (m; never
        under :attr:`lookahead_radius`). ``surge`` ``None`` (not measured): the full berth;
        ``passing``: the follower drives through an opening (at most ``passing_berth``)."""
        implied = self.lookahead_radius
        keep = max(implied, self.lookahead_keepout if self.lookahead_keepout is not None else implied)
        if passing and self.passing_berth is not None:
            keep = max(implied, min(keep, self.passing_berth))
        if self.keepout_at_rest is None or surge is None:
            return keep
        return max(implied, min(keep, self.keepout_at_rest + self.keepout_time * max(float(surge), 0.0)))

    def lookahead_radii(
        self,
        points: np.ndarray,
        goal: np.ndarray | None,
        robot: tuple[float, float] = (0.0, 0.0),
        surge: float | None = None,
        sway: float = 0.0,
        yaw: float = 0.0,
        passing: bool = False,
    ) -> np.ndarray:
        """The look-ahead point's keep-out from each return: ``lookahead_keepout`` (a wider
        berth that steers early; never under :attr:`lookahead_radius`), with ``sway_berth_time``
        that much longer of the measured ``sway`` toward the return (the robot at ``robot``
        heading ``yaw``), and with ``goal_relief`` less on the final approach —
        ``max(D, d) - goal_radius`` for a return ``D`` from the goal and a robot ``d`` from it,
        what lets the look-ahead point onto the goal's disc beside the return — but never under
        ``goal_relief`` nor :attr:`lookahead_radius`. The footprint's rows, the guarantee, are
        never relieved. ``surge``, ``passing``: for :meth:`berth`."""
        implied = self.lookahead_radius
        keep = self.berth(surge, passing)
        full = np.full(len(points), keep)
        closing_on = self.closing_berth is not None and surge is not None
        sway_on = self.sway_berth_time is not None and sway != 0.0
        if (closing_on or sway_on) and len(points):
            # each return's bearing in the body frame: ahead and lateral (to port) components
            dx, dy = points[:, 0] - robot[0], points[:, 1] - robot[1]
            norm = np.maximum(np.hypot(dx, dy), 1e-9)
            ahead = (math.cos(yaw) * dx + math.sin(yaw) * dy) / norm
            lateral = (-math.sin(yaw) * dx + math.cos(yaw) * dy) / norm
            if closing_on:  # the speed the robot closes on each return: its velocity along the bearing
                base, time_ = self.closing_berth
                full = np.clip(base + time_ * np.maximum(surge * ahead + sway * lateral, 0.0), implied, keep)
            if sway_on:  # the sway's share toward each return
                full = full + self.sway_berth_time * np.maximum(sway * lateral, 0.0)
        if self.goal_relief is None or goal is None or keep <= implied:
            return full
        least = min(max(implied, self.goal_relief), keep)
        # only on the final approach: a return near the goal that the robot passes on its way
        # keeps the full berth until the robot itself is that near the goal
        near = np.hypot(points[:, 0] - goal[0], points[:, 1] - goal[1])
        room = np.maximum(near, math.hypot(robot[0] - goal[0], robot[1] - goal[1])) - self.goal_radius
        return np.clip(room, least, full)

    @property
    def bearings(self) -> np.ndarray:
        """Sector centre bearings (rad)."""
        return np.arange(self.sectors) * (2 * math.pi / self.sectors)


@dataclass
class FilterStats:
    """Counters over the filter's life since the last reset."""

    calls: int = 0
    interventions: int = 0
    infeasible: int = 0
    unmeetable_rows: int = 0  # rows no action in the bounds meets (summed over steps)
    # steps solved again without the unsafe areas' rows, which would have made the QP's single
    # slack relax the lidar's rows: the areas never weaken the collision guarantee
    area_rows_dropped: int = 0
    failures: int = 0
    invalid: int = 0
    invalid_actions: int = 0  # wrong-shaped or non-finite actions, replaced by the fallback
    contacts: int = 0  # steps with a zero range (a return at the lidar): the fallback action
    goal_areas_dropped: int = 0  # steps on which an area holding the goal was left out
    region_steps: int = 0  # steps whose observation lay in an unsafe region of the policy
    region_rows: int = 0  # wider keep-outs those steps gave returns (summed over steps)
    follow_steps: int = 0  # steps on which the boundary follower drove instead of the policy
    escapes: int = 0  # times it took over
    passes: int = 0  # openings it drove through (EscapeConfig.gap_range: a door in the wall it followed)
    recovery_steps: int = 0  # steps whose action the recovery check replaced by a manoeuvre
    unrecoverable: int = 0  # ... of which no manoeuvre kept the check's clearance
    correction_v: float = 0.0  # sum over calls of |safe v - nominal v| (m/s)
    correction_omega: float = 0.0  # sum over calls of |safe omega - nominal omega| (rad/s)
    solve_times: list[float] = field(default_factory=list)


def area_outlines(areas: np.ndarray, safe_distance: float, lookahead: float, samples: int = 24) -> np.ndarray:
    """Points on the areas' keep-out circles, as returns for the boundary follower.

    The circles shrink by the look-ahead (the areas act on the look-ahead point): the follower's
    distance is measured from the robot's centre.
    """
    angles = np.linspace(0.0, 2 * math.pi, samples, endpoint=False)
    radii = np.maximum(np.maximum(areas[:, 2], safe_distance) - lookahead, 0.0)
    ring = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    return (areas[:, None, :2] + radii[:, None, None] * ring[None]).reshape(-1, 2)


def set_aside_unmeetable_rows(a: np.ndarray, b: np.ndarray, low: np.ndarray, high: np.ndarray, hard: np.ndarray):
    """Rows ``a x >= b`` that no ``low <= x <= high`` meets: a ``hard`` row (a lidar return's)
    asks for the most the box gives it, any other (an unsafe area's) is set aside (made to hold
    everywhere).

    Under the QP's single slack one such row (a return beside the hull, which a unicycle cannot
    move away from at once; a robot inside an unsafe area) would relax every other row by as
    much, the ones holding the hull off included; and an area's row asking for the most pushes
    the action to a corner of the box, where the slack is then shared with the returns' rows.
    Returns the new ``b`` and which rows were unmeetable.
    """
    reach = np.maximum(a * low, a * high).sum(axis=1)
    floor = np.minimum(a * low, a * high).sum(axis=1)
    unmeetable = b > reach
    return np.where(unmeetable, np.where(hard, reach, floor - 1.0), b), unmeetable


class CBFSafetyFilter:
    """Corrects ``[v, omega]`` as little as possible to keep the barriers non-negative."""

    def __init__(self, config: FilterConfig, areas=(), compiled: bool = True):
        """``compiled``: check the inputs and place the returns in one C call, build the rows and
        solve in another (safety/_cbfqp.c) where the rows are first order, and the follower's
        geometry in C (safety/_follower.c); ``False`` keeps everything in numpy, the reference the
        tests hold it to."""
        self.config = config
        self.rows = 2 * config.sectors + config.max_areas
        self._c_rows = self.rows <= _cbfqp.MAX_ROWS and config.sectors <= _cbfqp.MAX_ROWS  # the C step holds them
        self.qp = CBFQP(self.rows, weights=config.weights, slack_weight=config.slack_weight)
        self.escape = (
            BoundaryFollower(config.escape, compiled, config.goal_radius) if config.escape is not None else None
        )
        self.recovery = (
            RecoveryCheck(config.recovery, config.footprint, config.weights, compiled)
            if config.recovery is not None
            else None
        )
        self.compiled = compiled
        self._preset_safe_distance = config.safe_distance
        # the C step's parameters; the per-step ones are filled in by _solve_compiled
        self._params = np.zeros(33)
        self._set_params()
        self._rows_a = np.zeros((self.rows, 2))
        self._rows_b = np.zeros(self.rows)
        self._rows_h = np.zeros(self.rows)
        self._active = np.zeros(self.rows, dtype=np.int64)
        self._geometry = np.array([*config.lidar_offset, *config.footprint], dtype=float)
        self._no_areas = np.zeros((0, 3))
        self._low = np.asarray(config.action_low, dtype=float)
        self._high = np.asarray(config.action_high, dtype=float)
        self._box = (*map(float, config.action_low), *map(float, config.action_high))  # floats: clipped per step
        self._offset = np.asarray(config.lidar_offset, dtype=float)
        self._ray_bearings: dict[int, np.ndarray] = {}
        self._routes: dict[int, tuple] = {}  # the C route's per ray count (0: sector centres only)
        self._pose = np.zeros(3)
        self._no_values = np.zeros(0)
        self._bearings = config.bearings
        self.regions = None
        self.set_areas(areas)
        self.reset()

    def _set_params(self) -> None:
        """The C step's parameters that come from the configuration."""
        config = self.config
        self._params[3:9] = (config.horizon, config.safe_distance, config.lookahead, *config.footprint, config.gamma)
        self._params[10] = config.drift_margin
        self._set_berth(None)
        self._params[17] = config.goal_radius
        self._params[28] = config.sway_berth_time or 0.0
        # the closing berth: (base, time), time -1 when off; the look-ahead radius it never goes under
        self._params[30:33] = (*(config.closing_berth or (0.0, -1.0)), config.lookahead_radius)
        self._params[20:28] = (*config.action_low, *config.action_high, *config.weights, config.slack_weight, self.rows)

    def _set_berth(self, surge: float | None, passing: bool = False) -> None:
        """The look-ahead keep-out for this step (:meth:`FilterConfig.berth`) into the C step's
        parameters and the numpy route's."""
        config = self.config
        implied, keep = config.lookahead_radius, config.berth(surge, passing)
        relief = config.goal_relief is not None and keep > implied
        least = min(max(implied, config.goal_relief), keep) if relief else keep
        self._params[11:14] = (keep, least, float(relief))
        self._berth, self._surge, self._passing = keep, surge, passing

    def set_safe_distance(self, safe_distance: float | None) -> None:
        """σ, the distance kept between every return and the footprint (m); ``None``: the one this
        filter was made with (an unsafe-area file may name a smaller σ for its policy)."""
        value = self._preset_safe_distance if safe_distance is None else safe_distance
        if value != self.config.safe_distance:
            self.config = replace(self.config, safe_distance=value)  # checked as any FilterConfig
            self._set_params()

    @property
    def compiled(self) -> bool:
        """Whether the C routes run (the follower's included); ``False``: the numpy reference."""
        return self._compiled

    @compiled.setter
    def compiled(self, value: bool) -> None:
        self._compiled = bool(value)
        # certify's front half and the step in C (first-order rows, all of them in the C step)
        self._fused = self._compiled and self.config.velocity_lag is None and self._c_rows
        if self.escape is not None:
            self.escape.compiled = self._compiled
        if getattr(self, "recovery", None) is not None:
            self.recovery.compiled = self._compiled

    def set_areas(self, areas) -> None:
        """Unsafe areas as rows ``(cx, cy, radius)``, any number: each step uses the nearest
        ``max_areas`` whose edge is within the horizon of the look-ahead point."""
        areas = np.asarray(areas, dtype=float).reshape(-1, 3)
        if not np.all(np.isfinite(areas)) or np.any(areas[:, 2] < 0):
            raise ValueError("unsafe areas must be finite with radius >= 0")
        self.areas = areas

    def set_regions(self, regions) -> None:
        """The policy's unsafe regions (an :class:`~safety.unsafe_regions.UnsafeRegions`, or
        None): where the observation lies in one, its sector's return gets a keep-out wider by
        ``region_margin``."""
        from safenav.safety.unsafe_regions import UnsafeRegions

        if regions is not None and not isinstance(regions, UnsafeRegions):
            raise ValueError(f"regions must be UnsafeRegions or None, got {type(regions).__name__}")
        expected = self.config.sectors + self.config.odometry_size + 2
        if regions is not None and len(regions) and regions.size != expected:
            raise ValueError(f"unsafe regions over {regions.size} inputs; this filter's observations have {expected}")
        self.regions = regions if regions is not None and len(regions) else None

    def region_keepouts(
        self, observation_vector, points: np.ndarray, distance: np.ndarray, look: np.ndarray, goal_xy
    ) -> np.ndarray:
        """Rows ``(cx, cy, radius)`` for the returns whose situation an unsafe region holds."""
        cfg = self.config
        sectors = self.regions.matched_sectors(observation_vector)
        if not len(sectors):
            return self._no_areas
        self.stats.region_steps += 1
        sectors = sectors[distance[sectors] < cfg.horizon]
        keep = self._berth
        # wider by the margin, but never wider than the look-ahead point is from the return now:
        # a keep-out it is already inside could not be met and would be dropped; at most it asks
        # for no further approach while the situation lasts
        centres = points[sectors]
        now = np.hypot(centres[:, 0] - look[0], centres[:, 1] - look[1])
        radii = np.maximum(keep, np.minimum(keep + cfg.region_margin, now))
        rows = np.column_stack([centres, radii])
        if goal_xy is not None and len(rows):
            # a keep-out holding the goal would make it unreachable, as an area's would
            rows = rows[np.hypot(rows[:, 0] - goal_xy[0], rows[:, 1] - goal_xy[1]) >= radii]
        self.stats.region_rows += len(rows)
        return rows

    def nearby_areas(self, point: np.ndarray) -> np.ndarray:
        """The areas that get a barrier row for a look-ahead point at ``point``."""
        if not len(self.areas):
            return self.areas
        radii = np.maximum(self.areas[:, 2], self.config.safe_distance)
        edge = np.hypot(self.areas[:, 0] - point[0], self.areas[:, 1] - point[1]) - radii
        near = np.flatnonzero(edge < self.config.horizon)
        return self.areas[near[np.argsort(edge[near], kind="stable")[: self.config.max_areas]]]

    def reset(self) -> None:
        """Forget the follower's and the recovery check's state and the counters (start of an episode)."""
        self.stats = FilterStats()
        self._prev_slack, self._prev_safe, self._hard_slack = 0.0, None, 0.0
        self._sway = 0.0
        if self._passing:  # an episode cut off while passing an opening starts with the full berth
            self._set_berth(None)
        if self.escape is not None:
            self.escape.reset()
        if self.recovery is not None:
            self.recovery.reset()

    # --- reading observations --------------------------------------------------------------
    def _split(self, observation):
        cfg = self.config
        if isinstance(observation, dict):
            goal = np.asarray(observation["goal"], float)
            return np.asarray(observation["ranges"], float), np.asarray(observation["odometry"], float), goal
        vec = np.asarray(observation, dtype=float).ravel()
        expected = cfg.sectors + cfg.odometry_size + 2
        if vec.shape != (expected,):
            raise ValueError(f"observation must be a dict or a vector of {expected}, got shape {vec.shape}")
        return vec[: cfg.sectors], vec[cfg.sectors : cfg.sectors + cfg.odometry_size], vec[-2:]

    def fallback_action(self, ranges: np.ndarray | None) -> np.ndarray:
        """Stop and turn away from the nearest return (straight ahead: turn left)."""
        v = min(max(0.0, self._low[0]), self._high[0])
        turn = self.config.fallback_turn
        if ranges is not None and np.any(np.isfinite(ranges)):
            bearing = self.config.bearings[int(np.nanargmin(ranges))]
            lateral = math.sin(bearing)
            turn = -math.copysign(turn, lateral) if abs(lateral) > 1e-9 else turn
        return np.array([v, min(max(turn, self._low[1]), self._high[1])])

    def returns(self, x: float, y: float, yaw: float, ranges: np.ndarray, rays: np.ndarray | None):
        """World points of the returns and their footprint distances: (each sector's nearest to
        the footprint, its distance, every ray's range, every ray's point); rays optional."""
        cfg = self.config
        if rays is not None:
            rays = np.asarray(rays, dtype=float).ravel()
            if not np.all(np.isfinite(rays)):
                raise ValueError(f"ranges_rays must be {cfg.sectors} x rays finite readings, got non-finite ones")
        if self.compiled:
            return tuple(part.copy() for part in self._returns(x, y, yaw, ranges, rays))
        return self._returns(x, y, yaw, ranges, rays)

    def _rays_per_sector(self, rays: np.ndarray) -> int:
        cfg = self.config
        per = rays.size // cfg.sectors
        if per < 1 or rays.size != per * cfg.sectors:
            raise ValueError(f"ranges_rays must be {cfg.sectors} x rays finite readings, got {rays.size}")
        if per not in self._ray_bearings:
            self._ray_bearings[per] = LidarConfig(sectors=cfg.sectors, rays=per).bearings().ravel()
        return per

    def _route(self, rays: np.ndarray | None) -> tuple:
        """The C route's rays per sector, each ray's (cos, sin) (no trig per ray in C) and output
        buffers (reused from step to step), made once per ray count."""
        cfg = self.config
        per = 1 if rays is None else self._rays_per_sector(rays)
        bearings = self._bearings if rays is None else self._ray_bearings[per]
        n, k = cfg.sectors * per, cfg.sectors
        buffers = (np.empty((n, 2)), np.empty(n), np.empty((k, 2)), np.empty(k))
        route = (per, np.column_stack([np.cos(bearings), np.sin(bearings)]), buffers)
        self._routes[0 if rays is None else rays.size] = route
        return route

    def _returns(self, x, y, yaw, ranges, rays):
        """:meth:`returns` on finite flat ``rays`` (or None); the C route's arrays are buffers
        that the next call overwrites."""
        cfg = self.config
        if self.compiled:
            values = np.ascontiguousarray(ranges if rays is None else rays, dtype=np.float64)
            route = self._routes.get(0 if rays is None else rays.size)  # 0: the sector centres
            if route is None:
                route = self._route(rays)
            per, directions, (every, every_dist, points, distance) = route
            pose = self._pose
            pose[0], pose[1], pose[2] = x, y, yaw
            _cbfqp.returns(pose, values, directions, self._geometry, per, every, every_dist, points, distance)
            return points, distance, values, every
        per = 1 if rays is None else self._rays_per_sector(rays)
        if rays is None:
            points = sector_points(x, y, yaw, ranges, cfg.bearings, self._offset)
            return points, footprint_distance(x, y, yaw, cfg.footprint, points), ranges, points
        every = sector_points(x, y, yaw, rays, self._ray_bearings[per], self._offset)
        distance = footprint_distance(x, y, yaw, cfg.footprint, every)
        pick = np.arange(cfg.sectors) * per + np.argmin(distance.reshape(cfg.sectors, per), axis=1)
        return every[pick], distance[pick], rays, every

    def _input_flags(self, ranges, odometry, goal, rays, velocity, nominal) -> int:
        """The inputs' checks as :func:`_cbfqp.check`'s flags: 1 not finite (ranges, odometry,
        rays, velocity), 2 a range <= 0, 4 the goal not finite, 8 the action not two finite values."""
        if self.compiled:
            try:
                empty = self._no_values
                return _cbfqp.check(ranges, odometry, goal, empty if rays is None else rays,
                                    empty if velocity is None else velocity, nominal)  # fmt: skip
            except (BufferError, TypeError, ValueError):  # an array C cannot read as it is: numpy below
                pass
        finite = np.isfinite(ranges).all() and np.isfinite(odometry).all()
        finite = finite and (rays is None or np.isfinite(rays).all())
        finite = finite and (velocity is None or np.isfinite(velocity).all())
        flags = 0 if finite else 1
        if (ranges <= 0.0).any():
            flags |= 2
        if not np.isfinite(goal).all():
            flags |= 4
        if not (nominal.shape == (2,) and np.isfinite(nominal).all()):
            flags |= 8
        return flags

    def _prepare(self, ranges, odometry, goal, rays, velocity, nominal) -> tuple | None:
        """:func:`_cbfqp.prepare` (the checks' flags, the clipped action, pose and goal; the
        returns left in :attr:`_prepared`); ``None`` for arrays C cannot read as they are."""
        route = self._routes.get(0 if rays is None else rays.size)  # 0: the sector centres
        try:
            if route is None:
                route = self._route(rays)
            per, directions, (every, every_dist, points, distance) = route
            empty = self._no_values
            result = _cbfqp.prepare(
                self._params, ranges, odometry, goal, empty if rays is None else rays,
                empty if velocity is None else velocity, nominal, directions, self._geometry, per, every, every_dist,
                points, distance,
            )  # fmt: skip
        except (BufferError, TypeError, ValueError):  # the checks and numpy say what is wrong
            return None
        self._prepared = (points, distance, ranges if rays is None else rays, every)
        return result

    # --- the filter -------------------------------------------------------------------------
    def certify(
        self, observation, action, ranges_min=None, areas=None, ranges_rays=None, body_velocity=None
    ) -> tuple[np.ndarray, dict]:
        """The safe action for ``action`` given ``observation`` (and optionally the per-sector
        minima ``ranges_min``, every ray's reading ``ranges_rays`` and the measured
        ``body_velocity`` ``(surge, sway, yaw rate)``, as the task's ``info``)."""
        cfg = self.config
        self.stats.calls += 1
        ranges, odometry, goal = self._split(observation)
        seen_ranges = ranges  # what the policy sees: what its unsafe regions are over
        if ranges_min is not None:
            ranges = np.asarray(ranges_min, dtype=float)
        if ranges.shape != (cfg.sectors,) or odometry.shape != (cfg.odometry_size,) or goal.shape != (2,):
            # a wiring error (another lidar, another robot's odometry): bearings would land on the
            # wrong sectors
            source = "ranges_min" if ranges_min is not None else "observation['ranges']"
            raise ValueError(
                f"{source} must hold {cfg.sectors} ranges, odometry {cfg.odometry_size} values and goal 2, "
                f"got {ranges.shape}, {odometry.shape}, {goal.shape}"
            )
        if areas is not None:
            self.set_areas(areas)
        try:
            nominal = np.asarray(action, dtype=float).ravel()
        except (TypeError, ValueError):  # not numbers at all: replaced and counted below, never raised
            nominal = np.full(1, np.nan)
        info = {"nominal": nominal.copy(), "fallback": False, "following": False, "slack": 0.0}
        velocity = None
        if body_velocity is not None:
            velocity = np.asarray(body_velocity, dtype=float).ravel()
            if velocity.shape != (3,):
                raise ValueError(f"body_velocity must be (surge, sway, yaw rate), got shape {velocity.shape}")
        elif cfg.velocity_lag is not None or cfg.recovery is not None:
            what = "velocity_lag" if cfg.velocity_lag is not None else "recovery"
            raise ValueError(f"FilterConfig.{what} needs body_velocity (surge, sway, yaw rate) on every call")
        rays = None if ranges_rays is None else np.asarray(ranges_rays, dtype=float).ravel()
        if cfg.keepout_at_rest is not None or cfg.closing_berth is not None:
            surge = None if velocity is None or not np.isfinite(velocity[0]) else float(velocity[0])
            self._set_berth(surge, self._passing)
        # the measured sway, for the numpy route's berth (the C step reads it from its parameters)
        self._sway = float(velocity[1]) if velocity is not None and np.isfinite(velocity[1]) else 0.0
        # the C step's route: the checks, the clipped action, the pose, the goal and the returns in
        # one call, which also leaves them in the step's parameters
        prepared = self._prepare(ranges, odometry, goal, rays, velocity, nominal) if self._fused else None
        flags = (
            prepared[0] if prepared is not None else self._input_flags(ranges, odometry, goal, rays, velocity, nominal)
        )
        if flags & 1:
            self.stats.invalid += 1
            safe = self.fallback_action(np.where(np.isfinite(ranges), ranges, np.inf) if ranges.size else None)
            return safe, self._fallback_report(info, safe, "invalid_observation", float("nan"))
        if flags & 2:
            # a zero range is a return at the lidar itself: contact, not free space
            self.stats.contacts += 1
            safe = self.fallback_action(ranges)
            return safe, self._fallback_report(info, safe, "contact", float("-inf"))
        nominal_ok = not flags & 8
        if not nominal_ok:
            info["nominal_invalid"] = True
            self.stats.invalid_actions += 1
            nominal = self._clip(*self.fallback_action(ranges).tolist())
        if prepared is not None:
            _, nominal_v, nominal_w, x, y, yaw, goal_distance, goal_bearing, goal_x, goal_y = prepared
            if nominal_ok:
                nominal = np.array((nominal_v, nominal_w))
            points, distance, every_range, every = self._prepared
        else:
            if nominal_ok:
                nominal = self._clip(*nominal.tolist())
            x, y, yaw = float(odometry[0]), float(odometry[1]), float(odometry[-1])
            goal_distance, goal_bearing = float(goal[0]), float(goal[1])
            points, distance, every_range, every = self._returns(x, y, yaw, ranges, rays)
        look = lookahead_point(x, y, yaw, cfg.lookahead) if len(self.areas) or self.regions is not None else None
        areas = self.nearby_areas(look) if len(self.areas) else self.areas
        goal_ok = not flags & 4
        goal_xy = None
        if goal_ok:
            if prepared is not None:
                goal_xy = (goal_x, goal_y)
            else:
                heading = yaw + goal_bearing
                goal_xy = (x + goal_distance * math.cos(heading), y + goal_distance * math.sin(heading))
        if len(areas) and goal_xy is not None:
            # an area holding the goal would make it unreachable: it is left out (counted); the
            # lidar's barriers, which are the collision guarantee, stay
            holds = np.hypot(areas[:, 0] - goal_xy[0], areas[:, 1] - goal_xy[1]) < np.maximum(
                areas[:, 2], cfg.safe_distance
            )
            if np.any(holds):
                self.stats.goal_areas_dropped += 1
                areas = areas[~holds]
        target = nominal
        if self.escape is not None and goal_ok:
            esc = self.escape.config

            def seen() -> np.ndarray:  # built only on the steps the follower looks at the returns
                # no-hit rays excluded; as far as an opening's far end is checked for returns
                reach = max(esc.leave_check_range, esc.open_range, esc.gap_range + esc.gap_exit_clearance)
                near = every[every_range < reach]
                if len(areas):  # the follower goes round areas as it goes round obstacles
                    near = np.vstack([near, area_outlines(areas, cfg.safe_distance, cfg.lookahead)])
                return near

            proposal = self.escape.update(x, y, yaw, goal_distance, goal_bearing, seen, nominal)
            # ... and while it follows down the middle of a gap the full berth closes (thread_width)
            relieved = self.escape.passing or (self.escape.threading and self.escape.following)
            passing = cfg.passing_berth is not None and relieved
            if passing != self._passing:  # the berth gives way while the follower passes an opening
                self._set_berth(self._surge, passing)
            if proposal is not None:
                target = self._clip(*proposal.tolist())
                info["following"] = True
                self.stats.follow_steps += 1
                self.stats.escapes = self.escape.entries
                self.stats.passes = self.escape.passes
        if self.regions is not None and goal_ok:
            extra = self.region_keepouts(np.concatenate([seen_ranges, odometry, goal]), points, distance, look, goal_xy)
            if len(extra):
                areas = np.vstack([areas, extra]) if len(areas) else extra
        damping = cfg.infeasible_damping
        if damping and self._prev_slack > 1e-7 and self._prev_safe is not None and not info["following"]:
            # the lidar's rows could not all be met last step: lean on the last safe action, so
            # that the least-violating answer does not flip between the box's corners from step to
            # step (the boat's thrust reversing every 0.1 s while the drift pushes it on). An
            # unsafe region's or area's row set aside does not count: leaning on the last action
            # there kept the robot on a course into the obstacle the lidar's rows then met late
            target = (1.0 - damping) * target + damping * np.array(self._prev_safe)
        solved = None
        if prepared is not None:  # the pose, sway and goal already in the step's parameters
            solved = self._step_compiled(points, distance, areas, target)
        elif self.compiled and cfg.velocity_lag is None:
            solved = self._solve_compiled(x, y, yaw, points, distance, areas, target, velocity, goal_xy)
        if solved is None:  # the numpy route: second-order rows, the reference, or no answer in C
            centres = points[distance < cfg.horizon]
            radii = cfg.lookahead_radii(
                centres,
                None if goal_xy is None else np.array(goal_xy),
                (x, y),
                self._surge,
                self._sway,
                yaw,
                self._passing,
            )
            solved = self._solve(x, y, yaw, centres, radii, areas, target, velocity)
        safe, sol, min_h, count = solved
        safe_v, safe_w = safe.tolist()
        following = info["following"]
        if self.escape is not None and (not following or self.escape.homing or self.escape.passing):
            # homing and passing stall as a policy does: against the barriers, then the boundary is followed
            self.escape.note(float(target[0] if following else nominal[0]), safe_v)
        stats = self.stats
        stats.solve_times.append(sol.solve_time)
        if not sol.ok:
            stats.failures += 1
            safe = self.fallback_action(ranges)
            safe_v, safe_w = safe.tolist()
            info["fallback"] = True
        if self.recovery is not None:
            seen = every[every_range < cfg.recovery.range]  # rays that hit something
            safe, report = self.recovery.check((x, y, yaw), velocity, seen, safe)
            info.update(report)
            if report["recovery_replaced"]:
                stats.recovery_steps += 1
                stats.unrecoverable += report["recovery_unrecoverable"]
                safe_v, safe_w = safe.tolist()
        if nominal_ok:
            asked_v, asked_w = info["nominal"].tolist()  # as the policy gave it, before clipping to the bounds
            dv, dw = abs(safe_v - asked_v), abs(safe_w - asked_w)
            intervened = dv > 1e-6 or dw > 1e-6
            if intervened:
                stats.correction_v += dv
                stats.correction_omega += dw
        else:
            intervened = True
        stats.interventions += intervened
        if sol.ok and sol.slack > 1e-7:
            stats.infeasible += 1
        self._prev_slack = self._hard_slack if sol.ok else 0.0
        self._prev_safe = (safe_v, safe_w)
        info.update(
            action=safe.copy(),
            status=sol.status,
            intervened=intervened,
            slack=float(sol.slack) if sol.ok else float("nan"),
            active=sol.active,
            min_h=min_h,
            solve_time=sol.solve_time,
            constraints=count,
        )
        return safe, info

    @staticmethod
    def _fallback_report(info: dict, safe: np.ndarray, status: str, min_h: float) -> dict:
        """The report of a step that skipped the QP for the fallback action."""
        info.update(
            status=status,
            fallback=True,
            intervened=True,
            min_h=min_h,
            active=np.zeros(0, int),
            solve_time=0.0,
            action=safe.copy(),
        )
        return info

    def _solve_compiled(self, x, y, yaw, points, distance, areas, nominal, velocity, goal_xy):
        """:meth:`_solve` (with the horizon and the look-ahead radii) in one C call; ``None``
        where C cannot answer (the numpy route then solves, Clarabel behind it)."""
        if not self._c_rows:
            return None  # more rows than the C step holds: the numpy route takes them
        p = self._params
        p[0], p[1], p[2] = x, y, yaw
        p[9] = 0.0 if velocity is None else float(velocity[1])
        p[29] = math.nan if self._surge is None else self._surge
        p[14] = goal_xy is not None
        if goal_xy is not None:
            p[15], p[16] = goal_xy
        return self._step_compiled(points, distance, areas, nominal)

    def _step_compiled(self, points, distance, areas, nominal):
        """The C step on the parameters as they stand (pose, sway, goal), for ``nominal``."""
        if len(areas) and 2 * len(points) + len(areas) > 2 * _cbfqp.MAX_ROWS:
            return None  # more rows than the C step holds: the numpy route takes them
        p = self._params
        nominal_v, nominal_w = nominal.tolist()
        p[18], p[19] = nominal_v, nominal_w
        areas = np.ascontiguousarray(areas, dtype=np.float64) if len(areas) else self._no_areas
        t0 = time.perf_counter()
        code, dv, dw, slack, rows, unmeetable, active, dropped, min_h, hard_slack = _cbfqp.step(
            p, points, distance, areas, self._rows_a, self._rows_b, self._rows_h, self._active
        )
        elapsed = time.perf_counter() - t0
        status = STEP_STATUS.get(code)
        if status is None:
            return None
        if unmeetable or dropped:
            self.stats.unmeetable_rows += unmeetable
            self.stats.area_rows_dropped += dropped
        sol = QPSolution(np.array((dv, dw)), slack, self._active[:active].copy(), status, elapsed, True)
        self._hard_slack = hard_slack
        return self._clip(nominal_v + dv, nominal_w + dw), sol, min_h, rows

    def _clip(self, v: float, w: float) -> np.ndarray:
        """``[v, omega]`` clipped to the action box."""
        lo_v, lo_w, hi_v, hi_w = self._box
        return np.array((min(max(v, lo_v), hi_v), min(max(w, lo_w), hi_w)))

    def _solve(self, x, y, yaw, centres, radii, areas, nominal, velocity):
        cfg = self.config
        # the look-ahead point's rows steer (radii: cfg.lookahead_radii); the footprint's rows
        # hold the hull off
        look_centres, look_radii = centres, radii
        if len(areas):
            look_centres = np.vstack([centres, areas[:, :2]])
            look_radii = np.concatenate([look_radii, np.maximum(areas[:, 2], cfg.safe_distance)])
        motion = dict(velocity=velocity, lag=cfg.velocity_lag, drift=cfg.drift_margin)
        a_look, b_look, h_look, _ = body_rows(
            x, y, yaw, look_centres, look_radii, nominal, cfg.gamma, offset=cfg.lookahead, **motion
        )
        a_hull, b_hull, h_hull, _ = body_rows(
            x, y, yaw, centres, cfg.safe_distance, nominal, cfg.gamma, half_extents=cfg.footprint, **motion
        )
        a_rows, b_rows = np.vstack([a_look, a_hull]), np.concatenate([b_look, b_hull])
        h = np.concatenate([h_look, h_hull])
        hard = np.ones(len(h), bool)
        hard[len(centres) : len(h_look)] = False  # the unsafe areas' rows
        k = len(a_rows)
        if k > self.rows:  # more rows than the QP holds: keep the most constraining (smallest h)
            keep = np.argsort(h, kind="stable")[: self.rows]
            a_rows, b_rows, h, hard = a_rows[keep], b_rows[keep], h[keep], hard[keep]
            k = self.rows
        low, high = self._low - nominal, self._high - nominal
        asked = b_rows
        b_rows, unmeetable = set_aside_unmeetable_rows(a_rows, b_rows, low, high, hard)
        self.stats.unmeetable_rows += int(unmeetable.sum())
        a = np.zeros((self.rows, 2))
        b = np.full(self.rows, -1.0)
        a[:k], b[:k] = a_rows, b_rows
        sol = self.qp.solve(a, b, low, high)
        if sol.ok and sol.slack > 1e-9 and not hard.all():
            # the single slack would relax the lidar's rows for an unsafe area's: solved again
            # without the areas, which are caution on top of the guarantee, never against it
            self.stats.area_rows_dropped += 1
            a_rows, b_rows, h, asked, hard = a_rows[hard], b_rows[hard], h[hard], asked[hard], hard[hard]
            k = len(a_rows)
            a, b = np.zeros((self.rows, 2)), np.full(self.rows, -1.0)
            a[:k], b[:k] = a_rows, b_rows
            sol = self.qp.solve(a, b, low, high)
        self._hard_slack = max(float(sol.slack), 0.0) if sol.ok else 0.0
        if sol.ok and k:
            # the slack reported is what the rows asked and did not get, the set-aside ones included
            short = asked - a_rows @ sol.correction
            sol.slack = max(float(sol.slack), float(np.max(short)), 0.0)
            if hard.any():  # the lidar's rows alone: what the damping after an infeasible step reads
                self._hard_slack = max(self._hard_slack, float(np.max(short[hard])))
        safe = nominal + sol.correction if sol.ok else nominal
        min_h = float(h.min()) if len(h) else float("inf")
        return np.minimum(np.maximum(safe, self._low), self._high), sol, min_h, len(h)
