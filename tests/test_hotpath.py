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


def test_footprint_distance_of_nothing_is_infinite():
    empty = Footprints(np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0), np.zeros(0, int))
    assert empty.distance_to(0.0, 0.0) == np.inf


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
