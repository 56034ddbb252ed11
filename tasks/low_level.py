"""Low-level controllers of the aquatic drone: reference ``[v1, omega3]`` -> thrusts ``(left, right)``.

Any object with ``reset(physics)`` and ``__call__(physics, v_ref, omega_ref) -> (left, right)``
plugs into the monitoring task (``controller=...``); the default is the PI tracker below, and
the NMPC of ``safety/`` implements the same protocol.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from safenav.tasks.hydrodynamics import HydroParams

THRUST_MAX = 33.6  # N per thruster, forward
THRUST_MIN = -19.9  # N per thruster, reverse


class ThrustController(Protocol):
    """Turns a velocity reference into thruster commands once per control step."""

    def reset(self, physics) -> None:
        """Forget internal state (start of an episode)."""

    def __call__(self, physics, v_ref: float, omega_ref: float) -> tuple[float, float]:
        """Thrust commands ``(left, right)`` in N."""


@dataclass
class PIThrustController:
    """Drag feedforward plus PI on surge speed and yaw rate, with anti-windup.

    Surge: ``T_left + T_right = ff(v_ref) + kp_v e_v + ki_v int(e_v)``; yaw: the thrust
    difference ``T_right - T_left`` likewise on the yaw-rate error, with moment arm ``d / 2``.
    """

    params: HydroParams
    motor_distance: float = 0.756
    dt: float = 0.1
    kp_v: float = 60.0
    ki_v: float = 20.0
    kp_r: float = 80.0
    ki_r: float = 30.0

    def __post_init__(self):
        self.reset(None)

    def reset(self, physics) -> None:
        """Zero the integrators."""
        self._iv = 0.0
        self._ir = 0.0

    def _surge_feedforward(self, v: float) -> float:
        p = self.params
        return 0.5 * p.rho * p.drag[0] * p.area[0] * v * abs(v) + p.linear[0] * v

    def _yaw_feedforward(self, r: float) -> float:
        p = self.params
        moment = 0.5 * p.rho * p.drag[5] * p.area[5] * r * abs(r) + p.linear[5] * r
        return moment * 2.0 / self.motor_distance

    def __call__(self, physics, v_ref: float, omega_ref: float) -> tuple[float, float]:
        """Thrusts for the reference, from the measured body-frame surge speed and yaw rate."""
        u, r = physics.surge_and_yaw_rate()
        ev, er = v_ref - u, omega_ref - r
        total = self._surge_feedforward(v_ref) + self.kp_v * ev + self.ki_v * self._iv
        diff = self._yaw_feedforward(omega_ref) + self.kp_r * er + self.ki_r * self._ir
        left, right = 0.5 * (total - diff), 0.5 * (total + diff)
        cl = min(max(left, THRUST_MIN), THRUST_MAX)
        cr = min(max(right, THRUST_MIN), THRUST_MAX)
        if cl == left and cr == right:  # integrate only while unsaturated
            self._iv += ev * self.dt
            self._ir += er * self.dt
        return cl, cr
