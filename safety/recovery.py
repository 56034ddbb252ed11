"""A recovery check on the robot's own dynamics: after this action, is there still a way out?

The filter's barrier rows are first order in the velocity: they hold a robot whose velocity
follows the action. A boat's does not at once: it keeps its surge for a few tenths of a second,
slides sideways after a turn (the centripetal term of the sway equation) and is set on by the
current, and a hull sliding sideways onto a bank has no action left that a first-order row
could pick. The check looks ahead instead, on a planar model of the robot's closed loop (the
low-level controller tracking the reference ``[v, omega]``):

    du/dt = clip((v - u) / tau_v, -brake, accel)          surge
    dr/dt = clip((omega - r) / tau_omega, -alpha, alpha)  yaw rate
    dw/dt = -k_w w |w| - u r                              sway: quadratic drag, centripetal
    dp/dt = R(psi) [u, w]

from the measured body velocity ``(u, w, r)``. With ``coupled`` the surge and yaw share the two
thrusters instead of clipping alone: of the accelerations asked, the nearest that both
thrusters' limits allow (each gives between ``-brake / 2`` and ``accel / 2`` of surge and its
share of ``alpha``), so that a hard turn at full differential thrust drives the boat ahead, its
reverse thrust being the weaker. Each manoeuvre of a small set (a constant
reference: astern, stopped, slow or half ahead, turning either way or not) is a way out; a path
keeps ``clearance + drift_speed t`` between the hull's rectangle and every return the lidar
sees now (``drift_speed``: what the model leaves out, the current first). The filter's action
is kept when, after one control step of it, some manoeuvre still keeps that clearance: the
filter stays a filter wherever a way out remains. Otherwise the manoeuvre held from now that
keeps it, nearest the action, replaces it; where none does (no room left to stop or turn),
the manoeuvre whose path lacks least of it, summed over its steps (counted:
``stats.unrecoverable``; a return inside the hull's rectangle counts by its depth, so that of
paths that start against a bank the one that gets off it ranks first). A boat already inside
the clearance (the drift set it on) must come no nearer, on the filter's action as on a
manoeuvre. Options, off by default (docs/design.md, "The recovery check"): an observer of the
sway's unexplained drift fed into the paths (``disturbance_window``), the way out with no
path keeping the clearance taken by its nearest approach instead (``unrecoverable="margin"``),
and the action kept only where a way out keeps ``keep_margin`` more than the clearance (short
of it, the nearest manoeuvre that does replaces it: back from the edge before the model's
errors carry the boat over it).

It is a check on a model (docs/design.md, "The recovery check"): what it guarantees is as
good as the model's prediction over the horizon, and returns the lidar cannot see are not in it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from numbers import Real

import numpy as np

from safenav.safety import _recovery
from safenav.tasks.aquatic_model import COEFFICIENTS, BoatModelParams, planar_coefficients
from safenav.tasks.hydrodynamics import HydroParams
from safenav.tasks.low_level import THRUST_MAX, THRUST_MIN


@dataclass(frozen=True)
class RecoveryConfig:
    """The closed-loop model, the manoeuvres and the clearance of a :class:`RecoveryCheck`."""

    lag: tuple[float, float] = (0.3, 0.25)  # (tau_v, tau_omega) s: how the velocity follows the reference
    accel: tuple[float, float] = (2.0, 1.5)  # m/s^2 the surge can gain / lose
    yaw_accel: float = 3.0  # rad/s^2
    sway_drag: float = 4.8  # 1/m: k_w of dw/dt = -k_w w|w| (1/2 rho C_y A_y / m)
    horizon: float = 2.0  # s a manoeuvre is held on a path
    dt: float = 0.1  # s: the control step (the action is held this long)
    substeps: int = 2
    clearance: float = 0.15  # m kept between the hull and every return along a path
    drift_speed: float = 0.1  # m/s: the clearance grows by this per second ahead (unmodelled drift)
    range: float = 5.0  # m: returns farther from the robot are left out
    speeds: tuple[float, ...] = (-0.5, 0.0, 0.5, 1.0)  # m/s: the manoeuvres' surge references
    turns: tuple[float, ...] = (-1.0, -0.5, -0.2, 0.0, 0.2, 0.5, 1.0)  # rad/s: ... and yaw-rate references
    # surge and yaw from one pair of thrusters, sharing their limits; False (the default):
    # independent limits. The coupled model predicts the heron better and the check with it
    # did worse (docs/design.md, "The recovery check")
    coupled: bool = False
    # the sway's disturbance observer (s): the lateral acceleration the model does not explain
    # (the current, gusts), averaged over this window and fed into the paths; None: off
    disturbance_window: float | None = None
    disturbance_memory: float = 2.0  # s: the estimate fades with this time constant along a path
    # where no manoeuvre keeps the clearance, the way out: "shortfall" (the default), the path
    # that lacks least of it summed over its steps; "margin", the path whose nearest approach
    # is farthest
    unrecoverable: str = "shortfall"
    # m: the filter's action is kept only where a way out keeps this much more than the clearance
    # after it; short of that, the manoeuvre nearest the action that does is taken (where one
    # does): the boat is turned back from the edge of what the check can still get it out of
    # before the model's errors carry it over. 0 (the default): kept wherever a way out remains
    keep_margin: float = 0.0
    # s: an observer of the water current (world frame) from the ground sway that the sway's
    # drag cannot explain — a sway that persists when the model says the water would have damped
    # it is the current — averaged over this window; the paths then start from the velocity
    # through the water and drift with the current. None (the default): off
    current_window: float | None = None
    current_max: float = 0.5  # m/s: an estimate above this is a contact's force, not a current

    def __post_init__(self):
        def positive(name, value, strict=True):
            ok = isinstance(value, Real) and not isinstance(value, bool) and math.isfinite(value)
            if not ok or (value <= 0 if strict else value < 0):
                sign = ">" if strict else ">="
                raise ValueError(f"RecoveryConfig.{name} must be a finite number {sign} 0, got {value!r}")

        for name in ("lag", "accel"):
            values = getattr(self, name)
            if not isinstance(values, tuple) or len(values) != 2:
                raise ValueError(f"RecoveryConfig.{name} must be two numbers, got {values!r}")
            for value in values:
                positive(name, value)
        for name in ("yaw_accel", "horizon", "dt", "range", "disturbance_memory"):
            positive(name, getattr(self, name))
        for name in ("sway_drag", "clearance", "drift_speed", "keep_margin"):
            positive(name, getattr(self, name), strict=False)
        if self.disturbance_window is not None:
            positive("disturbance_window", self.disturbance_window)
        if self.current_window is not None:
            positive("current_window", self.current_window)
        positive("current_max", self.current_max)
        if self.unrecoverable not in ("shortfall", "margin"):
            raise ValueError(
                f"RecoveryConfig.unrecoverable must be 'shortfall' or 'margin', got {self.unrecoverable!r}"
            )
        if not isinstance(self.coupled, bool):
            raise ValueError(f"RecoveryConfig.coupled must be True or False, got {self.coupled!r}")
        if not isinstance(self.substeps, int) or isinstance(self.substeps, bool) or self.substeps < 1:
            raise ValueError(f"RecoveryConfig.substeps must be an integer >= 1, got {self.substeps!r}")
        if self.horizon < self.dt:
            raise ValueError(f"RecoveryConfig.horizon {self.horizon!r} must be at least one step dt {self.dt!r}")
        for name in ("speeds", "turns"):
            values = getattr(self, name)
            if not isinstance(values, tuple) or not values:
                raise ValueError(f"RecoveryConfig.{name} must be a non-empty tuple of numbers, got {values!r}")
            for value in values:
                if not isinstance(value, Real) or isinstance(value, bool) or not math.isfinite(value):
                    raise ValueError(f"RecoveryConfig.{name} must hold finite numbers, got {values!r}")

    @classmethod
    def for_boat(cls, hydro: HydroParams, boat: BoatModelParams = BoatModelParams(), **overrides) -> RecoveryConfig:
        """The model's constants from a boat's hydrodynamics and thrusters: the sway drag
        ``1/2 rho C_y A_y / m``, the surge gained (lost) at full thrust ahead (astern) from rest,
        the yaw acceleration at full differential thrust; ``overrides`` for the rest."""
        theta = dict(zip(COEFFICIENTS, planar_coefficients(hydro, boat), strict=True))
        derived = dict(
            sway_drag=float(theta["k_y"] / theta["mass"]),
            accel=(2.0 * THRUST_MAX / boat.mass, -2.0 * THRUST_MIN / boat.mass),
            yaw_accel=float((THRUST_MAX - THRUST_MIN) * theta["half_motor_distance"] / boat.inertia_z),
        )
        return cls(**{**derived, **overrides})

    @property
    def steps(self) -> int:
        """Control steps on a path after the first."""
        return max(1, int(round(self.horizon / self.dt)))


@dataclass
class RecoveryStats:
    """What the check did, summed over the steps it saw."""

    checks: int = 0  # steps checked
    replaced: int = 0  # actions replaced by a manoeuvre
    unrecoverable: int = 0  # steps on which no manoeuvre kept the clearance


def predict(
    config: RecoveryConfig,
    pose: np.ndarray,
    velocity: np.ndarray,
    first: np.ndarray,
    then: np.ndarray,
    disturbance: tuple[float, float] = (0.0, 0.0),
    current: tuple[float, float] = (0.0, 0.0),
) -> np.ndarray:
    """Poses ``(B, steps + 2, 3)`` of ``B`` paths: reference ``first[b]`` for one step, then ``then[b]``.

    ``pose`` ``(x, y, yaw)`` and ``velocity`` ``(u, w, r)`` (over ground) are where every path
    starts; ``disturbance`` a world-frame acceleration (m/s^2) whose lateral part drives the sway,
    fading with ``config.disturbance_memory``; ``current`` the water's velocity (m/s, world
    frame): the model then runs on the velocity through the water, and the water carries the
    boat.
    """
    lo = -np.asarray([config.accel[1], config.yaw_accel])
    hi = np.asarray([config.accel[0], config.yaw_accel])
    tau = np.asarray(config.lag)
    # per thruster: surge acceleration in [-brake / 2, accel / 2]; the yaw acceleration per unit
    # of their difference, from full differential thrust giving yaw_accel
    low, high = -0.5 * config.accel[1], 0.5 * config.accel[0]
    turn = config.yaw_accel / (high - low)
    count = len(first)
    x = np.full(count, float(pose[0]))
    y = np.full(count, float(pose[1]))
    psi = np.full(count, float(pose[2]))
    cx, cy = float(current[0]), float(current[1])
    c0, s0 = math.cos(float(pose[2])), math.sin(float(pose[2]))
    u = np.full(count, float(velocity[0]) - (c0 * cx + s0 * cy))
    w = np.full(count, float(velocity[1]) - (-s0 * cx + c0 * cy))
    r = np.full(count, float(velocity[2]))
    h = config.dt / config.substeps
    poses = np.empty((count, config.steps + 2, 3))
    poses[:, 0] = x[0], y[0], psi[0]
    gx, gy = float(disturbance[0]), float(disturbance[1])
    for k in range(config.steps + 1):
        ref = first if k == 0 else then
        for sub in range(config.substeps):
            if config.coupled:
                du, dr = _allocate((ref[:, 0] - u) / tau[0], (ref[:, 1] - r) / tau[1], low, high, turn)
            else:
                du = np.clip((ref[:, 0] - u) / tau[0], lo[0], hi[0])
                dr = np.clip((ref[:, 1] - r) / tau[1], lo[1], hi[1])
            c, s = np.cos(psi), np.sin(psi)
            dw = -config.sway_drag * w * np.abs(w) - u * r
            if gx != 0.0 or gy != 0.0:
                fade = math.exp(-(k * config.substeps + sub) * h / config.disturbance_memory)
                dw = dw + fade * (-s * gx + c * gy)
            x = x + h * (c * u - s * w + cx)
            y = y + h * (s * u + c * w + cy)
            psi = psi + h * r
            u, w, r = u + h * du, w + h * dw, r + h * dr
        poses[:, k + 1, 0], poses[:, k + 1, 1], poses[:, k + 1, 2] = x, y, psi
    return poses


def _allocate(surge, yaw, low, high, turn) -> tuple[np.ndarray, np.ndarray]:
    """The accelerations nearest ``(surge, yaw)`` (least squares) that two thrusters give, each
    between ``low`` and ``high`` of surge acceleration, ``turn`` of yaw per unit of their difference."""
    # asked of each: left + right = surge, turn (right - left) = yaw
    left, right = 0.5 * (surge - yaw / turn), 0.5 * (surge + yaw / turn)
    inside = (left >= low) & (left <= high) & (right >= low) & (right <= high)
    if inside.all():
        return surge, yaw
    # outside the box the (convex) least squares' optimum is on an edge: the best of the four
    t2 = turn * turn
    best = np.full(np.shape(surge), np.inf)
    out_l, out_r = left.copy(), right.copy()
    for fixed in (low, high):
        r = np.clip((surge - fixed + t2 * fixed + turn * yaw) / (1.0 + t2), low, high)  # left = fixed
        lf = np.clip((surge - fixed + t2 * fixed - turn * yaw) / (1.0 + t2), low, high)  # right = fixed
        for cl, cr in ((np.full_like(r, fixed), r), (lf, np.full_like(lf, fixed))):
            cost = (cl + cr - surge) ** 2 + (turn * (cr - cl) - yaw) ** 2
            better = cost < best
            best = np.where(better, cost, best)
            out_l, out_r = np.where(better, cl, out_l), np.where(better, cr, out_r)
    return np.where(inside, surge, out_l + out_r), np.where(inside, yaw, turn * (out_r - out_l))


def hull_distances(
    poses: np.ndarray, half_extents: tuple[float, float], points: np.ndarray, signed: bool = False
) -> np.ndarray:
    """Distance ``(..., N)`` from the hull rectangle at each pose ``(..., 3)`` to each point ``(N, 2)``
    (0 inside it; ``signed``: minus the point's depth inside it)."""
    c, s = np.cos(poses[..., 2:3]), np.sin(poses[..., 2:3])
    rx = points[:, 0] - poses[..., 0:1]
    ry = points[:, 1] - poses[..., 1:2]
    ax = np.abs(c * rx + s * ry) - half_extents[0]
    ay = np.abs(-s * rx + c * ry) - half_extents[1]
    outside = np.hypot(np.maximum(ax, 0.0), np.maximum(ay, 0.0))
    if not signed:
        return outside
    return np.where((ax > 0) | (ay > 0), outside, np.maximum(ax, ay))


class RecoveryCheck:
    """Keeps the filter's action where a way out remains after it (module docstring)."""

    def __init__(
        self, config: RecoveryConfig, half_extents: tuple[float, float], weights=(1.0, 1.0), compiled: bool = True
    ):
        """``compiled``: the paths in C (safety/_recovery.c); ``False``, the numpy reference."""
        self.config = config
        self.compiled = compiled
        self.half_extents = (float(half_extents[0]), float(half_extents[1]))
        self.weights = np.asarray(weights, dtype=float)
        speeds, turns = np.meshgrid(np.asarray(config.speeds, float), np.asarray(config.turns, float), indexing="ij")
        self.manoeuvres = np.column_stack([speeds.ravel(), turns.ravel()])
        # the clearance each step of a path keeps: it grows with the time ahead
        times = np.arange(config.steps + 2) * config.dt
        self._required = config.clearance + config.drift_speed * times
        model = (*config.lag, *config.accel, config.yaw_accel, config.sway_drag, config.dt, config.substeps)
        self._params = np.array(
            [*model, config.steps, *self.half_extents, float(config.coupled), 0.0, 0.0, config.disturbance_memory]
            + [0.0, 0.0],
            dtype=float,
        )  # safety/_recovery.c's order; entries 12, 13: the disturbance, 15, 16 the current, set per call
        self._fastest = float(np.abs(self.manoeuvres[:, 0]).max()), float(np.abs(self.manoeuvres[:, 1]).max())
        self.reset()

    def reset(self) -> None:
        """Forget the disturbance estimate and the counters (start of an episode)."""
        self.stats = RecoveryStats()
        self.disturbance = np.zeros(2)  # world-frame acceleration (m/s^2) the sway's model lacks
        self.current = np.zeros(2)  # the water's velocity (m/s, world frame), current_window's estimate
        self._water_sway = 0.0  # the sway through the water, the current observer's other state
        self._previous: tuple[float, float, float, float] | None = None  # yaw, u, w, r of the last call

    def observe(self, yaw: float, velocity: np.ndarray) -> None:
        """Update the observers that are on (``current_window``, ``disturbance_window``) from the
        velocity measured since the last call."""
        cfg = self.config
        if cfg.current_window is not None:
            self._observe_current(yaw, velocity)
        if cfg.disturbance_window is not None:
            self._observe_disturbance(yaw, velocity)
        self._previous = (float(yaw), *(float(value) for value in velocity))

    def _observe_disturbance(self, yaw: float, velocity: np.ndarray) -> None:
        """The disturbance estimate from the sway: what the model's sway equation does not
        explain, averaged over ``disturbance_window``. The sway shows only the lateral part: the
        part along the hull fades as the paths assume a disturbance does (``disturbance_memory``),
        so that what a heading no longer shows is not kept for ever."""
        cfg = self.config
        u, w, r = (float(value) for value in velocity)
        if self._previous is not None:
            yaw0, u0, w0, r0 = self._previous
            nx, ny = -math.sin(yaw0), math.cos(yaw0)  # the hull's lateral axis, world frame
            along = ny * self.disturbance[0] - nx * self.disturbance[1]  # (cos, sin) . g
            self.disturbance -= (1.0 - math.exp(-cfg.dt / cfg.disturbance_memory)) * along * np.array((ny, -nx))
            wm, um, rm = 0.5 * (w + w0), 0.5 * (u + u0), 0.5 * (r + r0)
            explained = -cfg.sway_drag * wm * abs(wm) - um * rm + nx * self.disturbance[0] + ny * self.disturbance[1]
            residual = (w - w0) / cfg.dt - explained
            self.disturbance += min(1.0, cfg.dt / cfg.disturbance_window) * residual * np.array((nx, ny))
            # more than the thrusters can give astern is a contact's force, not a drift to plan on
            size = float(np.hypot(*self.disturbance))
            if size > cfg.accel[1]:
                self.disturbance *= cfg.accel[1] / size

    def _observe_current(self, yaw: float, velocity: np.ndarray) -> None:
        """One step of the current observer: the ground sway is the sway through the water plus
        the current's part across the hull; the first decays under the model's drag (and is
        driven by the centripetal term), so a ground sway that persists is the current. The
        innovation goes mostly to the sway through the water (a gust, a turn) and a
        ``dt / current_window`` share of it to the current, along the hull's lateral axis only
        (the part along the hull is seen as the heading turns)."""
        cfg = self.config
        u, w, r = (float(value) for value in velocity)
        nx, ny = -math.sin(yaw), math.cos(yaw)  # the hull's lateral axis, world frame
        if self._previous is None:
            self._water_sway = w - (nx * self.current[0] + ny * self.current[1])
            return
        yaw0, u0, _, r0 = self._previous
        water_surge = u0 - (math.cos(yaw0) * self.current[0] + math.sin(yaw0) * self.current[1])
        ws = self._water_sway
        h = cfg.dt / cfg.substeps
        for _ in range(cfg.substeps):  # the sway through the water over the step, by the model
            ws = ws + h * (-cfg.sway_drag * ws * abs(ws) - water_surge * r0)
        innovation = w - (ws + nx * self.current[0] + ny * self.current[1])
        gain = min(1.0, cfg.dt / cfg.current_window)
        self._water_sway = ws + (1.0 - gain) * innovation
        self.current += gain * innovation * np.array((nx, ny))
        size = float(np.hypot(*self.current))
        if size > cfg.current_max:
            self.current *= cfg.current_max / size

    def margins(self, pose, velocity, points, first: np.ndarray, then: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each path's least margin over its steps after the start (m; >= 0: the clearance kept),
        and its shortfall: the margin it lacks, summed over its steps (m)."""
        if self.compiled:
            margins, shortfall = np.empty(len(first)), np.empty(len(first))
            self._params[12:14] = self.disturbance
            self._params[15:17] = self.current
            _recovery.margins(
                self._params,
                np.ascontiguousarray(pose, dtype=float),
                np.ascontiguousarray(velocity, dtype=float),
                np.ascontiguousarray(first, dtype=float),
                np.ascontiguousarray(then, dtype=float),
                np.ascontiguousarray(points, dtype=float),
                self._required,
                margins,
                shortfall,
            )
            return margins, shortfall
        poses = predict(self.config, pose, velocity, first, then, tuple(self.disturbance), tuple(self.current))
        if not len(points):
            return np.full(len(first), np.inf), np.zeros(len(first))
        # signed: a point inside the hull's rectangle counts by its depth, so that of paths that
        # start against a bank the one that gets off it ranks above the one that pushes on
        closest = hull_distances(poses, self.half_extents, points, signed=True).min(axis=2)
        start = closest[0, 0]  # the same start for every path
        # a path that starts inside the clearance has only to come no nearer: the filter's own
        # action keeps the say while it does not make things worse
        allowance = min(start - self._required[0], 0.0)
        closest = closest[:, 1:]
        if start > 0.0:
            # contact ends a path: a hull the model drives through a thin line of returns has
            # not got away from it (it keeps the deepest it reached)
            touched = np.logical_or.accumulate(closest <= 0.0, axis=1)
            effective = np.where(touched, np.minimum.accumulate(closest, axis=1), closest)
        else:
            effective = closest
        short = self._required[1:] + allowance - effective
        return (closest - self._required[1:]).min(axis=1) - allowance, np.maximum(short, 0.0).sum(axis=1)

    def check(self, pose, velocity, points: np.ndarray, action: np.ndarray) -> tuple[np.ndarray, dict]:
        """``(action or a manoeuvre, info)`` for the action about to go to the robot."""
        cfg = self.config
        self.stats.checks += 1
        pose = np.asarray(pose, dtype=float)
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        if len(points):
            near = np.hypot(points[:, 0] - pose[0], points[:, 1] - pose[1]) < cfg.range
            points = points[near]
        action = np.asarray(action, dtype=float)
        velocity = np.asarray(velocity, dtype=float)
        self.observe(float(pose[2]), velocity)
        info = {"recovery_margin": math.inf, "recovery_replaced": False, "recovery_unrecoverable": False}
        if not len(points) or self._out_of_reach(pose, velocity, points, action):
            return action, info
        m = self.manoeuvres
        k = len(m)
        after, _ = self.margins(pose, velocity, points, np.repeat(action[None], k, axis=0), m)
        best = float(after.max())
        info["recovery_margin"] = best
        if best >= cfg.keep_margin:
            return action, info
        held, shortfall = self.margins(pose, velocity, points, m, m)
        cost = ((m - action) ** 2 * self.weights).sum(axis=1)
        if best >= 0.0:  # a way out remains, within keep_margin of the edge
            wide = held >= cfg.keep_margin
            if not wide.any():
                return action, info  # no manoeuvre does better by that much: the action stands
            self.stats.replaced += 1
            info["recovery_replaced"] = True
            pick = int(np.argmin(np.where(wide, cost, np.inf)))
            info["recovery_margin"] = float(held[pick])
            return m[pick].copy(), info
        self.stats.replaced += 1
        info["recovery_replaced"] = True
        ok = held >= 0.0
        if ok.any():
            pick = int(np.argmin(np.where(ok, cost, np.inf)))
        else:
            self.stats.unrecoverable += 1
            info["recovery_unrecoverable"] = True
            # the way out: the path that lacks least clearance for least long, or ("margin") the
            # one whose nearest approach is farthest (of equals, the one nearest the action:
            # parallel to a bank, straight on at any speed is one)
            if cfg.unrecoverable == "margin":
                pick = int(np.argmin(np.where(held >= held.max() - 1e-9, cost, np.inf)))
            else:
                pick = int(np.argmin(np.where(shortfall <= shortfall.min() + 1e-9, cost, np.inf)))
        info["recovery_margin"] = float(held[pick])
        return m[pick].copy(), info

    def _out_of_reach(self, pose, velocity, points, action) -> bool:
        """Whether every return is farther from the robot's centre than any path can bring a
        point of the hull (its half-diagonal off the centre): the model's surge and yaw rate stay
        between their start and the references, its sway under what the centripetal term can
        and the disturbance can drive against the drag (10 % on top for the integration). The paths
        are then not run."""
        cfg = self.config
        u0, w0, r0 = (abs(float(value)) for value in velocity)
        u = max(u0, abs(float(action[0])), self._fastest[0])
        r = max(r0, abs(float(action[1])), self._fastest[1])
        duration = cfg.dt * (cfg.steps + 1)
        push = u * r + float(np.hypot(*self.disturbance))  # what drives the sway against its drag
        w = max(w0, math.sqrt(push / cfg.sway_drag)) if cfg.sway_drag > 0 else w0 + push * duration
        reach = 1.1 * (math.hypot(u, w) + float(np.hypot(*self.current))) * duration
        reach += math.hypot(*self.half_extents) + self._required[-1]
        return bool(np.hypot(points[:, 0] - pose[0], points[:, 1] - pose[1]).min() > reach)
