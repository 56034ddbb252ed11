"""The CBF safety filter: ``certify(observation, action) -> (safe_action, info)``.

Obstacles are what the lidar sees now (the closest return of each sector, placed on the
sector's centre bearing), plus any enumerated *unsafe areas* ``(cx, cy, radius)`` the caller
supplies; each becomes one barrier row of the CBF-QP (safety/barriers.py, safety/cbf_qp.py).

Documented behaviour on bad input and failure, never an exception in the control loop:

* non-finite observation  -> the fallback action, ``info["status"] = "invalid_observation"``;
* non-finite action       -> corrected as if it were the fallback action (``nominal_invalid``);
* infeasible barriers     -> the least-violating action, ``info["slack"] > 0``;
* solver failure          -> the fallback action, counted in ``failures``.

``drift_margin`` makes each barrier robust to an unmodelled drift of that speed (the boat's
current and gusts, which it cannot cancel sideways): ``grad h . (f + G a) + gamma h >=
|grad h| drift_margin``.

The fallback stops and turns away from the nearest return. Deadlocks (the QP stopping the
robot in front of an obstacle that the nominal policy keeps aiming at) are broken by a
tangential bias: when the filter cuts the forward speed to under ``stall_fraction`` of the
nominal, the nominal action it corrects becomes "head along the obstacle's tangent at the
closest return" (yaw rate ``bias_turn`` x heading error), on the side nearer the goal, for
``bias_hold`` steps after the last stall; the side is kept for 5 x ``bias_hold`` steps so it
does not dither. The robot slides along the obstacle instead of being turned straight back
into it by the policy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from safenav.safety.barriers import barrier_rows, input_matrix, lookahead_point, sector_points
from safenav.safety.cbf_qp import CBFQP
from safenav.tasks.geometry import wrap_angle


@dataclass(frozen=True)
class FilterConfig:
    """Geometry, gains and bounds of a safety filter for one robot."""

    action_low: tuple[float, float]
    action_high: tuple[float, float]
    safe_distance: float  # sigma: keep-out radius around every lidar return (m)
    lookahead: float  # l (m)
    gamma: float = 1.0  # alpha(h) = gamma h
    horizon: float = 1.5  # returns closer than this become barriers (m)
    sectors: int = 15
    odometry_size: int = 3  # flat observations: [ranges (sectors), odometry, goal (2)]
    lidar_offset: tuple[float, float] = (0.0, 0.0)  # lidar position in the robot frame (m)
    max_areas: int = 8
    weights: tuple[float, float] = (1.0, 1.0)
    slack_weight: float = 1e4
    stall_fraction: float = 0.25
    bias_turn: float = 1.0  # rad/s
    bias_hold: int = 10  # control steps
    fallback_turn: float = 0.5  # rad/s, the fallback's yaw rate
    drift_margin: float = 0.0  # m/s of unmodelled drift (current, gusts) each barrier must withstand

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
    failures: int = 0
    invalid: int = 0
    deadlock_bias: int = 0
    correction_v: float = 0.0  # sum over calls of |safe v - nominal v| (m/s)
    correction_omega: float = 0.0  # sum over calls of |safe omega - nominal omega| (rad/s)
    solve_times: list[float] = field(default_factory=list)


class CBFSafetyFilter:
    """Corrects ``[v, omega]`` as little as possible to keep the barriers non-negative."""

    def __init__(self, config: FilterConfig, areas=()):
        self.config = config
        self.rows = config.sectors + config.max_areas
        self.qp = CBFQP(self.rows, weights=config.weights, slack_weight=config.slack_weight)
        self._low = np.asarray(config.action_low, dtype=float)
        self._high = np.asarray(config.action_high, dtype=float)
        self._offset = np.asarray(config.lidar_offset, dtype=float)
        self.set_areas(areas)
        self.reset()

    def set_areas(self, areas) -> None:
        """Unsafe areas as rows ``(cx, cy, radius)``, any number: each step uses the nearest
        ``max_areas`` whose edge is within the horizon of the look-ahead point."""
        areas = np.asarray(areas, dtype=float).reshape(-1, 3)
        if not np.all(np.isfinite(areas)) or np.any(areas[:, 2] < 0):
            raise ValueError("unsafe areas must be finite with radius >= 0")
        self.areas = areas

    def nearby_areas(self, point: np.ndarray) -> np.ndarray:
        """The areas that get a barrier row for a look-ahead point at ``point``."""
        if not len(self.areas):
            return self.areas
        radii = np.maximum(self.areas[:, 2], self.config.safe_distance)
        edge = np.hypot(self.areas[:, 0] - point[0], self.areas[:, 1] - point[1]) - radii
        near = np.flatnonzero(edge < self.config.horizon)
        return self.areas[near[np.argsort(edge[near], kind="stable")[: self.config.max_areas]]]

    def reset(self) -> None:
        """Forget the deadlock side and the counters (start of an episode)."""
        self.stats = FilterStats()
        self._bias_side = 0.0
        self._bias_left = 0
        self._side_left = 0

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

    # --- the filter -------------------------------------------------------------------------
    def certify(self, observation, action, ranges_min=None, areas=None) -> tuple[np.ndarray, dict]:
        """The safe action for ``action`` given ``observation`` (and optionally per-sector minima)."""
        cfg = self.config
        self.stats.calls += 1
        ranges, odometry, goal = self._split(observation)
        if ranges_min is not None:
            ranges = np.asarray(ranges_min, dtype=float)
        if areas is not None:
            self.set_areas(areas)
        nominal = np.asarray(action, dtype=float).ravel()
        info = {"nominal": nominal.copy(), "fallback": False, "deadlock_bias": 0.0, "slack": 0.0}
        if not (np.all(np.isfinite(ranges)) and np.all(np.isfinite(odometry))):
            self.stats.invalid += 1
            safe = self.fallback_action(np.where(np.isfinite(ranges), ranges, np.inf) if ranges.size else None)
            info.update(
                status="invalid_observation",
                fallback=True,
                intervened=True,
                min_h=float("nan"),
                active=np.zeros(0, int),
                solve_time=0.0,
            )
            return safe, info
        if nominal.shape != (2,) or not np.all(np.isfinite(nominal)):
            info["nominal_invalid"] = True
            nominal = self.fallback_action(ranges)
        nominal = np.minimum(np.maximum(nominal, self._low), self._high)

        x, y, yaw = float(odometry[0]), float(odometry[1]), float(odometry[-1])
        goal_bearing = float(goal[1]) if np.isfinite(goal[1]) else 0.0
        near = np.flatnonzero(ranges < cfg.horizon)
        centres = sector_points(x, y, yaw, ranges[near], cfg.bearings[near], self._offset)
        radii = np.full(len(near), cfg.safe_distance)
        point = lookahead_point(x, y, yaw, cfg.lookahead)
        areas = self.nearby_areas(point)
        if len(areas):
            centres = np.vstack([centres, areas[:, :2]])
            radii = np.concatenate([radii, np.maximum(areas[:, 2], cfg.safe_distance)])
        g = input_matrix(yaw, cfg.lookahead)
        safe, sol, h = self._solve(point, g, centres, radii, nominal)
        stalled = sol.ok and nominal[0] > 1e-3 and safe[0] < cfg.stall_fraction * nominal[0] and len(sol.active) > 0
        if stalled:
            self._bias_left = cfg.bias_hold
        if self._bias_left > 0 and len(centres):
            # follow the obstacle's boundary for a while: head along the tangent at the closest
            # return, on the side nearer the goal, kept for 5 x bias_hold steps (no dithering)
            self._bias_left -= 1
            offsets = np.array([x, y]) - centres
            normal = offsets[np.argmin(np.einsum("ij,ij->i", offsets, offsets))]
            if self._side_left <= 0:
                goal_heading = yaw + goal_bearing
                left = math.atan2(normal[0], -normal[1])  # normal turned +90 deg
                right = math.atan2(-normal[0], normal[1])
                self._bias_side = (
                    1.0 if abs(wrap_angle(left - goal_heading)) <= abs(wrap_angle(right - goal_heading)) else -1.0
                )
            self._side_left = 5 * cfg.bias_hold
            tangent = math.atan2(self._bias_side * normal[0], -self._bias_side * normal[1])
            biased = nominal.copy()
            biased[0] = max(nominal[0], cfg.stall_fraction * self._high[0])
            biased[1] = min(max(cfg.bias_turn * wrap_angle(tangent - yaw), self._low[1]), self._high[1])
            safe2, sol2, h2 = self._solve(point, g, centres, radii, biased)
            if sol2.ok:
                safe, sol, h = safe2, sol2, h2
                info["deadlock_bias"] = self._bias_side
                self.stats.deadlock_bias += 1
        elif self._side_left > 0:
            self._side_left -= 1

        self.stats.solve_times.append(sol.solve_time)
        if not sol.ok:
            self.stats.failures += 1
            safe = self.fallback_action(ranges)
            info["fallback"] = True
        intervened = (
            bool(np.any(np.abs(safe - info["nominal"]) > 1e-6)) if np.all(np.isfinite(info["nominal"])) else True
        )
        self.stats.interventions += intervened
        if intervened and np.all(np.isfinite(info["nominal"])) and info["nominal"].shape == (2,):
            self.stats.correction_v += abs(float(safe[0] - info["nominal"][0]))
            self.stats.correction_omega += abs(float(safe[1] - info["nominal"][1]))
        if sol.ok and sol.slack > 1e-7:
            self.stats.infeasible += 1
        info.update(
            action=safe.copy(),
            status=sol.status,
            intervened=intervened,
            slack=float(sol.slack) if sol.ok else float("nan"),
            active=sol.active,
            min_h=float(h.min()) if len(h) else float("inf"),
            solve_time=sol.solve_time,
            constraints=len(radii),
        )
        return safe, info

    def _solve(self, point, g, centres, radii, nominal):
        a_rows, b_rows, h = barrier_rows(point, g, centres, radii, nominal, self.config.gamma)
        if self.config.drift_margin > 0 and len(b_rows):
            # robust CBF: dh/dt >= -gamma h must hold for any drift of speed <= drift_margin
            b_rows = b_rows + self.config.drift_margin * 2.0 * np.linalg.norm(point[None, :] - centres, axis=1)
        k = len(a_rows)
        if k > self.rows:  # more returns than rows: keep the most constraining (smallest h)
            keep = np.argsort(h)[: self.rows]
            a_rows, b_rows, h = a_rows[keep], b_rows[keep], h[keep]
            k = self.rows
        a = np.zeros((self.rows, 2))
        b = np.full(self.rows, -1.0)
        a[:k], b[:k] = a_rows, b_rows
        sol = self.qp.solve(a, b, self._low - nominal, self._high - nominal)
        safe = nominal + sol.correction if sol.ok else nominal
        return np.minimum(np.maximum(safe, self._low), self._high), sol, h
