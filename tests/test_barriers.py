"""Barrier rows in the robot frame: the paper's barrier for a point, a hull's footprint, the
measured sway, second-order rows on a lagging velocity, and rows no action can meet."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from safenav.safety import CBFQP, aquatic_config
from safenav.safety.barriers import barrier_rows, body_rows, input_matrix, lookahead_point
from safenav.safety.filter import set_aside_unmeetable_rows
from safenav.tasks.aquatic_model import rk4

HULL = (0.675, 0.51)


def test_point_rows_are_the_papers_barrier_on_the_centre_and_the_lookahead_point():
    rng = np.random.default_rng(0)
    for _ in range(50):
        x, y, yaw = rng.uniform(-2, 2), rng.uniform(-2, 2), rng.uniform(-math.pi, math.pi)
        points, radii, nominal = rng.uniform(-3, 3, (6, 2)), rng.uniform(0.1, 0.6, 6), rng.uniform(-1, 1, 2)
        for offset in (0.0, 0.3):
            ref = barrier_rows(
                lookahead_point(x, y, yaw, offset), input_matrix(yaw, offset), points, radii, nominal, 1.5
            )
            mine = body_rows(x, y, yaw, points, radii, nominal, 1.5, offset=offset)
            for r, m in zip(ref, mine[:3], strict=True):
                np.testing.assert_allclose(m, r, atol=1e-12)


def test_the_footprint_keeps_the_margin_from_each_side_of_the_hull():
    # heading +y: a return 0.8 m to the robot's right is 0.29 m from the hull's side, one 0.8 m
    # ahead 0.125 m from its bow; a disc round the 0.84 m half-diagonal would call both inside
    points = np.array([[0.8, 0.0], [0.0, 0.8]])
    _, _, h, dist = body_rows(0.0, 0.0, math.pi / 2, points, 0.1, np.zeros(2), 1.0, half_extents=HULL)
    np.testing.assert_allclose(dist, [0.8 - 0.51, 0.8 - 0.675], atol=1e-12)
    np.testing.assert_allclose(h, dist**2 - 0.01, atol=1e-12)


def test_measured_sway_toward_a_return_tightens_its_row():
    point = np.array([[0.0, 1.0]])  # on the left of a robot heading +x
    _, still, _, _ = body_rows(0.0, 0.0, 0.0, point, 0.3, np.zeros(2), 1.0, half_extents=HULL)
    _, toward, _, _ = body_rows(0, 0, 0, point, 0.3, np.zeros(2), 1.0, half_extents=HULL, velocity=(0, 0.2, 0))
    _, away, _, _ = body_rows(0, 0, 0, point, 0.3, np.zeros(2), 1.0, half_extents=HULL, velocity=(0, -0.2, 0))
    gap = 1.0 - 0.51
    np.testing.assert_allclose([toward[0] - still[0], away[0] - still[0]], [2 * gap * 0.2, -2 * gap * 0.2])


def _lag_model(state, action, tau):
    x, y, yaw, u, w, r = state
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([u * c - w * s, u * s + w * c, r, (action[0] - u) / tau[0], 0.0, (action[1] - r) / tau[1]])


def _flow(state, action, tau, t, n=50):
    return rk4(_lag_model, state, action, tau, t / n, substeps=n)


def test_a_row_no_action_meets_does_not_relax_the_others():
    qp = CBFQP(2)
    a = np.array([[0.0, 0.0], [-1.0, 0.0]])  # 0 >= 0.5: nothing meets it; dv <= -0.3: brake
    b = np.array([0.5, 0.3])
    low, high = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    new_b, unmeetable = set_aside_unmeetable_rows(a, b, low, high, np.array([True, True]))
    assert unmeetable.tolist() == [True, False] and new_b[0] == 0.0  # asks for the most: 0
    sol = qp.solve(a, new_b, low, high)
    assert sol.ok and sol.correction[0] <= -0.3 + 1e-6  # the brake row holds
    uncapped = qp.solve(a, b, low, high)  # the single slack of 0.5 would have excused it
    assert uncapped.correction[0] > -0.3 + 1e-3


def test_an_unmeetable_area_row_is_set_aside_rather_than_pushing_into_a_return():
    # an area's row wants full speed ahead (dv >= 1.5: more than the box's 1.0 gives), a
    # return's row wants braking (dv <= -0.3); asked for the most, the area's row would pull
    # the action forward and share the slack with the return's row
    qp = CBFQP(2)
    a, b = np.array([[1.0, 0.0], [-1.0, 0.0]]), np.array([1.5, 0.3])
    low, high = np.array([-1.0, -1.0]), np.array([1.0, 1.0])
    capped_b, _ = set_aside_unmeetable_rows(a, b, low, high, np.array([True, True]))
    assert qp.solve(a, capped_b, low, high).correction[0] > -0.3 + 1e-3  # the brake row gives
    soft_b, unmeetable = set_aside_unmeetable_rows(a, b, low, high, np.array([False, True]))
    assert unmeetable.tolist() == [True, False]
    assert qp.solve(a, soft_b, low, high).correction[0] <= -0.3 + 1e-6  # the brake row holds


def test_goal_relief_lets_the_berth_give_way_near_the_goal_and_nowhere_else():
    cfg = aquatic_config().filter
    implied, keep = cfg.lookahead_radius, cfg.lookahead_keepout
    assert implied < keep
    goal = np.array([0.0, 0.0])
    points = np.array([[0.8, 0.0], [1.6, 0.0], [5.0, 0.0]])  # 0.8 m, 1.6 m and 5 m from the goal
    # the return beside the goal keeps only what the footprint's rows imply, one 1.6 m off what
    # leaves the look-ahead point on the goal's disc (1.6 - 0.5), the far one the full berth
    np.testing.assert_allclose(cfg.lookahead_radii(points, goal, goal_radius=0.5), [implied, 1.6 - 0.5, keep])
    assert np.all(cfg.lookahead_radii(points, None, goal_radius=0.5) == keep)  # no goal: no relief
    # only on the final approach: a robot 5 m from the goal passes those returns at full berth
    assert np.all(cfg.lookahead_radii(points, goal, robot=(5.0, 0.0), goal_radius=0.5) == keep)
    # no berth wider than the footprint implies (the TurtleBot3's): nothing to relieve
    narrow = replace(cfg, lookahead_keepout=None)
    assert np.all(narrow.lookahead_radii(points, goal, goal_radius=0.5) == narrow.lookahead_radius)


def test_the_footprint_rows_are_never_relieved_and_imply_the_least_berth():
    # a goal 0.6 m from a wall: the relieved look-ahead rows let the boat's centre onto the
    # goal's disc beside the wall, and the footprint's rows (0.35 m from the hull's side) too
    cfg = aquatic_config().filter
    wall = np.array([[x, 0.6] for x in np.linspace(-3, 3, 13)])
    radii = cfg.lookahead_radii(wall, np.zeros(2), goal_radius=0.5)
    _, _, h_look, _ = body_rows(0.0, -0.45, 0.0, wall, radii, np.zeros(2), 1.0, offset=cfg.lookahead)
    assert h_look.min() >= 0
    _, _, h_full, _ = body_rows(0.0, -0.45, 0.0, wall, cfg.lookahead_keepout, np.zeros(2), 1.0, offset=cfg.lookahead)
    assert h_full.min() < 0  # the unrelieved berth would forbid it
    _, _, h_hull, dist = body_rows(
        0.0, -0.45, 0.0, wall, cfg.safe_distance, np.zeros(2), 1.0, half_extents=cfg.footprint
    )
    assert h_hull.min() >= 0 and dist.min() > cfg.safe_distance
    # and every return the footprint's rows allow (at least safe_distance from the hull) is at
    # least the implied radius from the look-ahead point: those rows forbid nothing more
    hx, hy = cfg.footprint
    for angle in np.linspace(0, 2 * np.pi, 72, endpoint=False):
        direction = np.array([np.cos(angle), np.sin(angle)])
        corner = np.clip(direction * 10, [-hx, -hy], [hx, hy])  # nearest hull point that way
        p = corner + cfg.safe_distance * direction
        _, _, _, d = body_rows(0.0, 0.0, 0.0, p[None], 0.0, np.zeros(2), 1.0, half_extents=cfg.footprint)
        assert d[0] <= cfg.safe_distance + 1e-9  # on or inside the grown rectangle's edge
        assert np.hypot(p[0] - cfg.lookahead, p[1]) >= cfg.lookahead_radius - 1e-9


def test_goal_reach_finds_the_best_hull_clearance_on_the_goal_s_disc():
    """A buoy (r = 0.3) and a goal 0.4 m off its surface: the best pose on the 0.5 m disc lies
    side-on, 0.9 m from the surface, its 0.51 m half-width leaving 0.39 m; a goal 0.2 m off
    leaves 0.19 m, under the boat's σ; a box wall is measured as well as a disc."""
    from benchmarks.goal_reach import best_clearance
    from safenav.tasks.geometry import Footprints

    half = (0.675, 0.51)

    def buoy(x, y, r=0.3):
        return Footprints(np.array([[x, y]]), np.array([[1.0, 0.0]]), np.zeros((1, 2)), np.array([r]), np.array([0]))

    assert best_clearance(buoy(0.0, 0.0), np.array([0.7, 0.0]), 0.5, half) == pytest.approx(0.39, abs=0.005)
    assert best_clearance(buoy(0.0, 0.0), np.array([0.5, 0.0]), 0.5, half) == pytest.approx(0.19, abs=0.005)
    wall = Footprints(
        np.array([[0.0, -1.0]]), np.array([[1.0, 0.0]]), np.array([[3.0, 0.25]]), np.zeros(1), np.array([0])
    )
    # the wall's face at y = -0.75, the goal 0.3 above it: the centre 0.8 above, 0.29 m left side-on
    assert best_clearance(wall, np.array([0.0, -0.45]), 0.5, half) == pytest.approx(0.29, abs=0.005)
