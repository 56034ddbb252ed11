"""The compiled hot path agrees with its numpy reference implementations."""

from __future__ import annotations

import numpy as np
import pytest

from safenav.tasks import _hotpath
from safenav.tasks.geometry import Footprints
from safenav.tasks.lidar import LidarConfig, process_rays_numpy, reduce_rays, reduce_rays_numpy


@pytest.mark.parametrize("rays", [1, 4, 7])
def test_lidar_reduce_matches_numpy(rays):
    rng = np.random.default_rng(rays)
    cfg = LidarConfig(rays=rays)
    for _ in range(200):
        raw = rng.uniform(-0.5, 4.5, cfg.sectors * rays)
        raw[rng.random(raw.shape) < 0.2] = -1.0  # no-hit rays
        noise = rng.normal(0, 0.05, raw.shape) if rng.random() < 0.7 else None
        each = np.full(raw.shape, np.nan)
        for got, want in zip(reduce_rays(raw, cfg, noise, each), reduce_rays_numpy(raw, cfg, noise), strict=True):
            np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(each, process_rays_numpy(raw, cfg, noise))


def test_lidar_reduce_refuses_mismatched_buffers():
    with pytest.raises(ValueError, match="divide"):
        _hotpath.lidar_reduce(np.zeros(10), None, 4, 0.1, 3.5, np.empty(2), np.empty(2))
    with pytest.raises(ValueError, match="mean_out"):
        _hotpath.lidar_reduce(np.zeros(8), None, 4, 0.1, 3.5, np.empty(3), np.empty(2))
    with pytest.raises(ValueError, match="noise"):
        _hotpath.lidar_reduce(np.zeros(8), np.zeros(4), 4, 0.1, 3.5, np.empty(2), np.empty(2))
    with pytest.raises(ValueError, match="rays_out"):
        _hotpath.lidar_reduce(np.zeros(8), None, 4, 0.1, 3.5, np.empty(2), np.empty(2), np.empty(7))


def test_footprint_distance_matches_numpy():
    rng = np.random.default_rng(0)
    for _ in range(100):
        k = int(rng.integers(1, 30))
        yaw = rng.uniform(-np.pi, np.pi, k)
        boxes = rng.random(k) < 0.5
        fp = Footprints(
            centres=rng.uniform(-3, 3, (k, 2)),
            axes=np.c_[np.cos(yaw), np.sin(yaw)],
            half=np.where(boxes[:, None], rng.uniform(0.05, 1.0, (k, 2)), 0.0),
            radius=np.where(boxes, 0.0, rng.uniform(0.05, 0.4, k)),
            geom_ids=np.arange(k),
        )
        points = rng.uniform(-4, 4, (50, 2))
        want = fp.distance(points)
        got = np.array([fp.distance_to(x, y) for x, y in points])
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)


def _random_footprints(rng, k):
    yaw = rng.uniform(-np.pi, np.pi, k)
    half = rng.uniform(0.0, 1.5, (k, 2))
    half[rng.random(k) < 0.3] = 0.0  # discs
    radius = np.where(rng.random(k) < 0.5, rng.uniform(0.0, 0.4, k), 0.0)
    return Footprints(rng.uniform(-3, 3, (k, 2)), np.c_[np.cos(yaw), np.sin(yaw)], half, radius, np.arange(k))


def test_rectangle_distance_matches_numpy_and_dense_sampling():
    """The hull rectangle's signed distance to the nearest footprint: C against numpy, and both
    against outlines sampled every centimetre (apart: the sampled distance, a little above;
    overlapping exactly when a sampled point of one lies inside the other)."""
    rng = np.random.default_rng(3)
    hx, hy = 0.675, 0.51
    t = np.linspace(-1.0, 1.0, 200)
    unit = np.concatenate(
        [np.c_[t, np.ones_like(t)], np.c_[t, -np.ones_like(t)], np.c_[np.ones_like(t), t], np.c_[-np.ones_like(t), t]]
    )
    apart = overlapping = 0
    for _ in range(400):
        fp = _random_footprints(rng, 1)
        x, y, yaw = *rng.uniform(-3, 3, 2), rng.uniform(-np.pi, np.pi)
        got = fp.rectangle_distance_to(x, y, yaw, hx, hy)
        assert got == pytest.approx(fp.rectangle_distance(x, y, yaw, hx, hy), abs=1e-12)
        c, s = np.cos(yaw), np.sin(yaw)
        hull = (unit * (hx, hy)) @ np.array([[c, s], [-s, c]]) + (x, y)
        sampled = fp.distance(hull).min()  # from the hull's outline to the (rounded) footprint
        if sampled > 0:  # the hull's outline outside: apart, unless the footprint lies inside the hull
            a = fp.axes[0]
            inner = (unit * fp.half[0]) @ np.array([[a[0], a[1]], [-a[1], a[0]]]) + fp.centres[0]
            rel = inner - (x, y)
            inside = (np.abs(rel @ (c, s)) <= hx) & (np.abs(rel @ (-s, c)) <= hy)
            if not inside.any():
                apart += 1
                assert got > 0 and sampled - 0.011 <= got <= sampled + 1e-9
                continue
        overlapping += 1
        assert got <= 1e-9
    assert apart > 100 and overlapping > 50


def test_a_thin_wall_across_the_hull_is_an_overlap():
    # no corner of either inside the other: the separating axes still see the overlap
    wall = Footprints(np.zeros((1, 2)), np.array([[0.0, 1.0]]), np.array([[3.0, 0.05]]), np.zeros(1), np.zeros(1, int))
    assert wall.rectangle_distance_to(0.0, 0.0, 0.0, 0.675, 0.51) == pytest.approx(-(0.675 + 0.05))
    assert wall.rectangle_distance_to(1.0, 0.0, 0.0, 0.675, 0.51) == pytest.approx(1.0 - 0.675 - 0.05)


def test_footprint_distance_of_nothing_is_infinite():
    empty = Footprints(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0, int))
    assert empty.distance_to(0.0, 0.0) == np.inf
    assert empty.rectangle_distance_to(0.0, 0.0, 0.0, 1.0, 1.0) == np.inf == empty.rectangle_distance(0, 0, 0, 1, 1)


def test_collision_check_matches_numpy(tb3_env):
    env = tb3_env("cluttered_room")
    seen = set()
    for episode in range(4):
        env.task.set_next_episode(env.task.episode_spec(0, episode))
        env.reset()
        for _ in range(150):
            env.step([0.22, 0.4 * np.sin(env.physics.data.time)])
            fast = env.physics.in_collision()
            assert fast == env.physics.in_collision_numpy()
            seen.add(fast)
    assert seen == {True, False}, "the episodes must exercise both answers"


def test_the_boat_s_hull_clearance_skips_the_contact_scan_only_where_nothing_touches(boat_env):
    """The boat's clearance is its hull rectangle's (every collision geom inside it): driven at
    the buoys and banks, the contact check given that clearance answers as the full scan does on
    every step, with contacts and near misses both seen; it reads at least the old disc's (less
    the 6 mm by which the rectangle's corners, 0.846 m out, pass that 0.84 m disc)."""
    env = boat_env("lake_buoys", disturbances="moderate")
    seen, near = set(), 0
    for episode in range(3):
        env.task.set_next_episode(env.task.episode_spec(0, episode))
        env.reset()
        for _ in range(300):
            env.step([1.2, 0.5 * np.sin(0.3 * env.physics.data.time + episode)])
            physics = env.physics
            clearance = env.task.info["clearance"]
            x, y = physics.planar_state()[:2]
            assert clearance >= physics.obstacle_footprints().distance_to(x, y) - physics.robot_radius - 0.007
            hit = physics.in_collision(clearance)
            assert hit == physics.in_collision_numpy()
            seen.add(hit)
            near += 0.0 < clearance < 0.1
    assert seen == {True, False} and near > 0
