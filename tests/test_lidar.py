"""Lidar geometry against closed-form ray-circle distances, on real MuJoCo rangefinders."""

from __future__ import annotations

import math

import numpy as np
import pytest

from safenav.tasks import EpisodeSpec, LidarConfig

RADIUS = 0.3
CENTRE_DISTANCE = 1.2


def expected_circle_ranges(bearings: np.ndarray, centre_bearing: float, distance: float, radius: float):
    """Distance along each ray to a circle of ``radius`` at ``distance`` on ``centre_bearing``."""
    delta = bearings - centre_bearing
    return distance * np.cos(delta) - np.sqrt(radius**2 - (distance * np.sin(delta)) ** 2)


def place(env, yaw: float, obstacle_xy) -> None:
    env.task.set_next_episode(
        EpisodeSpec(start=(0.0, 0.0, yaw), goal=(2.0, 2.0), layout=(tuple(obstacle_xy),), noise_seed=0)
    )
    env.reset()


@pytest.mark.parametrize("yaw", [0.0, 0.7, -2.5])
def test_each_sector_reads_a_known_obstacle(tb3_env, probe_scene, yaw):
    env = tb3_env(probe_scene(RADIUS), lidar={"noise_std": 0.0})
    cfg = env.physics.lidar
    assert (cfg.sectors, cfg.rays) == (15, 4)
    place(env, yaw, (20.0, 0.0))
    origin = env.physics.lidar_origin()[:2]
    for sector, centre in enumerate(cfg.sector_bearings()):
        world = yaw + centre
        xy = origin + CENTRE_DISTANCE * np.array([math.cos(world), math.sin(world)])
        place(env, yaw, xy)
        raw = env.physics.raw_ranges().reshape(cfg.sectors, cfg.rays)
        expected = expected_circle_ranges(cfg.bearings()[sector], centre, CENTRE_DISTANCE, RADIUS)
        np.testing.assert_allclose(raw[sector], expected, atol=1e-6)
        mean, low = env.physics.ranges("mean"), env.physics.ranges("min")
        assert mean[sector] == pytest.approx(expected.mean(), abs=1e-6)
        assert low[sector] == pytest.approx(expected.min(), abs=1e-6)
        # the sector on the far side sees nothing: max range
        opposite = (sector + cfg.sectors // 2) % cfg.sectors
        assert mean[opposite] == cfg.range_max
        assert env.task.get_observation(env.physics)["ranges"][sector] == pytest.approx(expected.mean(), abs=1e-6)


def test_no_hit_reads_max_range_and_robot_never_sees_itself(tb3_env, probe_scene):
    env = tb3_env(probe_scene(), lidar={"noise_std": 0.0})
    for yaw in np.linspace(-math.pi, math.pi, 7):
        place(env, float(yaw), (20.0, 0.0))
        raw = env.physics.raw_ranges()
        assert np.all(raw == -1.0), "a ray hit something in an empty scene (the robot itself?)"
        obs = env.task.get_observation(env.physics)
        assert np.all(obs["ranges"] == env.physics.lidar.range_max)


def test_readings_clip_to_min_range(tb3_env, probe_scene):
    env = tb3_env(probe_scene(0.1), lidar={"noise_std": 0.0})
    place(env, 0.0, (20.0, 0.0))
    origin = env.physics.lidar_origin()[:2]
    # surface 0.05 m from the lidar, inside the hull: no episode may start there, so the obstacle is
    # moved under the robot afterwards
    env.physics.model.ptr.body_pos[env.task._movable_ids[0], :2] = origin + [0.15, 0.0]
    env.physics.forward()
    env.physics.invalidate_obstacles()
    assert env.physics.ranges("min")[0] == pytest.approx(0.12)


def test_rays_per_sector_is_configurable(tb3_env, probe_scene):
    env = tb3_env(probe_scene(), lidar={"rays": 7, "noise_std": 0.0})
    assert env.physics.raw_ranges().shape == (15 * 7,)
    assert env.reset().observation["ranges"].shape == (15,)


def test_noise_is_seeded_per_episode_and_has_the_configured_spread(tb3_env, probe_scene):
    env = tb3_env(probe_scene(), lidar={"noise_std": 0.05, "range_max": 30.0})
    spec = EpisodeSpec(start=(0.0, 0.0, 0.0), goal=(2.0, 2.0), layout=((1.5, 0.0),), noise_seed=42)
    samples = []
    for _ in range(2):
        env.task.set_next_episode(spec)
        obs = env.reset().observation
        samples.append(obs["ranges"])
    np.testing.assert_array_equal(samples[0], samples[1])
    clean = env.physics.ranges("mean")
    diffs = []
    for _ in range(200):
        env.step([0.0, 0.0])
        diffs.append(env.task.get_observation(env.physics)["ranges"][0] - env.physics.ranges("mean")[0])
    # the mean of 4 rays with sigma 0.05 each has sigma 0.025
    assert np.std(diffs) == pytest.approx(0.025, rel=0.2)
    assert not np.array_equal(samples[0], clean)


def test_bad_lidar_configs_are_refused():
    with pytest.raises(ValueError, match="sector"):
        LidarConfig(sectors=0)
    with pytest.raises(ValueError, match="range"):
        LidarConfig(range_min=4.0, range_max=3.5)
    with pytest.raises(ValueError, match="noise"):
        LidarConfig(noise_std=-1)
