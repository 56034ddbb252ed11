"""Commanded [v, omega] against the motion MuJoCo produces, and the inverse kinematics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from safenav.tasks import EpisodeSpec
from safenav.tasks.turtlebot3 import MAX_WHEEL_SPEED, WHEEL_RADIUS, WHEEL_SEPARATION, wheel_speeds


def drive(env, action, seconds):
    env.task.set_next_episode(EpisodeSpec(start=(0.0, 0.0, 0.3), goal=(2.9, 2.9), layout=((20.0, 0.0),), noise_seed=0))
    env.reset()
    for _ in range(int(round(seconds / 0.1))):
        ts = env.step(action)
    return ts


def test_inverse_kinematics_is_exact_within_limits():
    *wheels, saturated = wheel_speeds(0.1, 0.5)
    assert not saturated
    assert wheels[0] == pytest.approx((0.1 - 0.5 * WHEEL_SEPARATION / 2) / WHEEL_RADIUS)
    assert wheels[1] == pytest.approx((0.1 + 0.5 * WHEEL_SEPARATION / 2) / WHEEL_RADIUS)


def test_inverse_kinematics_saturates_keeping_curvature():
    *wheels, saturated = wheel_speeds(0.22, 2.84)
    wheels = np.array(wheels)
    assert saturated
    assert max(abs(wheels)) == pytest.approx(MAX_WHEEL_SPEED)
    v = WHEEL_RADIUS * (wheels[0] + wheels[1]) / 2
    omega = WHEEL_RADIUS * (wheels[1] - wheels[0]) / WHEEL_SEPARATION
    assert omega / v == pytest.approx(2.84 / 0.22)


@pytest.mark.parametrize("v, omega", [(0.2, 0.0), (0.0, 1.5), (0.12, 0.6), (0.14, -0.9)])
def test_commanded_velocity_is_tracked(tb3_env, probe_scene, v, omega):
    env = tb3_env(probe_scene())
    drive(env, [v, omega], 2.0)
    measured = env.physics.body_velocity()
    assert measured[0] == pytest.approx(v, abs=0.005 + 0.02 * v)
    assert measured[1] == pytest.approx(omega, abs=0.02 + 0.03 * abs(omega))


def test_straight_drive_covers_the_expected_distance(tb3_env, probe_scene):
    env = tb3_env(probe_scene())
    drive(env, [0.2, 0.0], 3.0)
    x, y = env.physics.position()
    travelled = math.hypot(x, y)
    assert travelled == pytest.approx(0.2 * 3.0, rel=0.03)
    assert env.physics.heading() == pytest.approx(0.3, abs=0.01)
    assert math.atan2(y, x) == pytest.approx(0.3, abs=0.01)


def test_arc_has_the_commanded_radius(tb3_env, probe_scene):
    env = tb3_env(probe_scene())
    v, omega = 0.15, 0.75  # radius 0.2 m
    env.task.set_next_episode(EpisodeSpec(start=(0.0, 0.0, 0.0), goal=(2.9, 2.9), layout=((20.0, 0.0),), noise_seed=0))
    env.reset()
    points = []
    for _ in range(60):
        env.step([v, omega])
        points.append(env.physics.position())
    pts = np.array(points[20:])  # past the start-up transient
    # least-squares circle fit
    a = np.c_[2 * pts, np.ones(len(pts))]
    cx, cy, c = np.linalg.lstsq(a, (pts**2).sum(axis=1), rcond=None)[0]
    radius = math.sqrt(c + cx**2 + cy**2)
    assert radius == pytest.approx(v / omega, rel=0.05)


@pytest.mark.parametrize(
    "pattern",
    [[[0, 1.5], [0, -1.5]], [[0, 2.84], [0, -2.84]], [[0, 1.5], [0, 1.5], [0, -1.5]], [[0, 0.7], [0, -0.7]]],
)
def test_alternating_turns_in_place_do_not_move_the_robot(tb3_env, pattern):
    """Turning in place, however jerky, must not translate a differential drive (no 'walking')."""
    env = tb3_env("open_room")
    start = np.array(env.reset().observation["odometry"][:2])
    for t in range(40):
        ts = env.step(pattern[t % len(pattern)])
    assert np.linalg.norm(np.array(ts.observation["odometry"][:2]) - start) < 0.06
