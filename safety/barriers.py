"""Barrier geometry: the look-ahead point and one linear QP row per circular keep-out zone.

For a point ``p_l = p + l [cos(theta), sin(theta)]`` ahead of a unicycle (or of the boat, on
the kinematic part of the paper's model), ``dp_l/dt = f + G(theta) [v, omega]`` with
``G = [[cos, -l sin], [sin, l cos]]`` (the unicycle's kinematics; the boat's sway and drift are
not modelled here: the filter's ``drift_margin`` makes each row robust to them instead). Each
zone (centre ``c``, radius ``r``) gives ``h = |p_l - c|^2 - r^2`` and the CBF condition
``dh/dt + gamma h >= 0``, linear in the correction ``x`` of the nominal action:

    2 (p_l - c)^T G x  >=  -gamma h - 2 (p_l - c)^T G a_nom

(docs/design.md, "The look-ahead CBF": the look-ahead point is what lets omega act on h.)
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
