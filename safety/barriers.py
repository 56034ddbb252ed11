"""Barrier geometry: the look-ahead point and one linear QP row per circular keep-out zone.

For a point ``p_l = p + l [cos(theta), sin(theta)]`` ahead of a unicycle (or of the boat, on
the kinematic part of the paper's model), ``dp_l/dt = f + G(theta) [v, omega]`` with
``G = [[cos, -l sin], [sin, l cos]]`` (the unicycle's kinematics; the boat's sway and drift are
not in this form: :func:`body_rows` below takes the measured sway, and the filter's
``drift_margin`` makes each row robust to the rest). Each
zone (centre ``c``, radius ``r``) gives ``h = |p_l - c|^2 - r^2`` and the CBF condition
``dh/dt + gamma h >= 0``, linear in the correction ``x`` of the nominal action:

    2 (p_l - c)^T G x  >=  -gamma h - 2 (p_l - c)^T G a_nom

(docs/design.md, "The look-ahead CBF": the look-ahead point is what lets omega act on h.)

The filter's rows (:func:`body_rows`) are the same barrier written in the robot frame, with the
robot's position replaced by the point of a body rectangle nearest the return: the footprint
(half-extents ``(hx, hy)``; ``(0, 0)`` for a round robot, the paper's
``h = |p - p_obs|^2 - d_safe^2`` exactly), so that a long hull keeps ``d_safe`` from every
side instead of a disc around its half-diagonal, or the look-ahead point. They take the
measured sideways drift.
"""

from __future__ import annotations

import math

import numpy as np


def lookahead_point(x: float, y: float, yaw: float, lookahead: float) -> np.ndarray:
    """``p + l [cos(yaw), sin(yaw)]``."""
    return np.array([x + lookahead * math.cos(yaw), y + lookahead * math.sin(yaw)])


def input_matrix(yaw: float, lookahead: float) -> np.ndarray:
    """``G(yaw)``: how ``[v, omega]`` moves the look-ahead point."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([[c, -lookahead * s], [s, lookahead * c]])


def barrier_rows(
    point: np.ndarray,
    g: np.ndarray,
    centres: np.ndarray,
    radii: np.ndarray,
    nominal: np.ndarray,
    gamma: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """QP rows ``(a, b)`` with ``a x >= b`` for each zone, and the barrier values ``h``."""
    d = point[None, :] - centres
    h = np.einsum("ij,ij->i", d, d) - radii**2
    grad = 2.0 * d
    a = grad @ g
    b = -gamma * h - grad @ (g @ nominal)
    return a, b, h


def sector_points(
    x: float, y: float, yaw: float, ranges: np.ndarray, bearings: np.ndarray, offset: np.ndarray
) -> np.ndarray:
    """World positions of lidar returns: ``ranges`` along ``bearings`` from the lidar at ``offset``."""
    c, s = math.cos(yaw), math.sin(yaw)
    ox = x + c * offset[0] - s * offset[1]
    oy = y + s * offset[0] + c * offset[1]
    angles = yaw + bearings
    return np.column_stack([ox + ranges * np.cos(angles), oy + ranges * np.sin(angles)])


def _body_offsets(x, y, yaw, points, offset, half_extents):
    """Returns in the robot frame ``(q_x, q_y)`` and their offsets ``(e_x, e_y)`` from the body
    rectangle (half-extents ``half_extents``, centred ``offset`` ahead of the robot's origin)."""
    c, s = math.cos(yaw), math.sin(yaw)
    rx, ry = points[:, 0] - x, points[:, 1] - y
    qx, qy = c * rx + s * ry, -s * rx + c * ry
    hx, hy = half_extents
    dx = qx - offset
    ex, ey = dx - np.clip(dx, -hx, hx), qy - np.clip(qy, -hy, hy)
    return qx, qy, ex, ey


def body_rows(
    x: float,
    y: float,
    yaw: float,
    points: np.ndarray,
    margin: float | np.ndarray,
    nominal: np.ndarray,
    gamma: float,
    offset: float = 0.0,
    half_extents: tuple[float, float] = (0.0, 0.0),
    velocity: tuple[float, float, float] | None = None,
    drift: float = 0.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rows ``(a, b)`` with ``a x >= b``, barrier values ``h`` and distances, one per static return.

    The robot's part is a rectangle (``half_extents``; ``(0, 0)``: a point) centred ``offset``
    ahead of its origin: the footprint (offset 0), or the look-ahead point (a point, offset
    ``l``). ``q`` is the return in the robot frame, ``e = q - clip(q)`` its offset from that part
    and ``h = |e|^2 - margin^2``; the return moves in the robot frame as
    ``dq/dt = [q_y r - u, -q_x r - w]`` (surge ``u``, sway ``w``, yaw rate ``r``) and
    ``dh/dt = 2 e . dq/dt`` (the gradient of a squared distance to a convex set is twice the
    offset). The action is the velocity, ``[u, r] = [v, omega]``, ``w`` the measured sway (0
    without ``velocity``), and the row is ``dh/dt >= -gamma h``; ``drift``: a speed of
    unmodelled drift each row withstands. (Second-order rows on a velocity lag were measured and
    not adopted: docs/design.md, "Settings measured and removed".)
    """
    qx, qy, ex, ey = _body_offsets(x, y, yaw, points, offset, half_extents)
    dist = np.hypot(ex, ey)
    h = ex * ex + ey * ey - margin**2
    turn = ex * qy - ey * qx  # d(e . dq/dt) / dr, halved
    sway = 0.0 if velocity is None else float(velocity[1])
    a = np.column_stack([-2.0 * ex, 2.0 * turn])
    b = -gamma * h - a @ nominal + 2.0 * ey * sway + 2.0 * drift * dist
    return a, b, h, dist


def footprint_distance(
    x: float, y: float, yaw: float, half_extents: tuple[float, float], points: np.ndarray
) -> np.ndarray:
    """Distance of each point to the robot's footprint rectangle (0 inside it)."""
    _, _, ex, ey = _body_offsets(x, y, yaw, points, 0.0, half_extents)
    return np.hypot(ex, ey)
