"""Unsafe regions: the enumeration's boxes over the situation inputs, matched online by the filter."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from torch import nn

from safenav.safety import CBFSafetyFilter, turtlebot3_config
from safenav.safety.enumeration import EnumerationConfig, Network, Property, enumerate_unsafe
from safenav.safety.unsafe_areas import AreaMap, regions_from_results
from safenav.safety.unsafe_regions import UnsafeRegions, regions_from_boxes, situation_inputs

SECTORS, ODOMETRY = 15, 3
SIZE = SECTORS + ODOMETRY + 2


def linear_net(w) -> Network:
    mlp = nn.Sequential(nn.Linear(len(w), 1))
    with torch.no_grad():
        mlp[0].weight[:] = torch.tensor(np.asarray([w]), dtype=torch.float32)
        mlp[0].bias[:] = 0.0
    return Network.from_sequential(mlp)


def flat(ranges, x=0.0, y=0.0, yaw=0.0, goal=(2.0, 0.0)) -> np.ndarray:
    return np.concatenate([ranges, [x, y, yaw], goal])


def pair_observation() -> np.ndarray:
    ranges = np.full(SECTORS, 3.5)
    ranges[0], ranges[1] = 0.3, 0.45  # an obstacle ahead, a little to the left
    return flat(ranges, x=1.0, y=2.0, yaw=0.5, goal=(1.5, 0.1))


def one_region(obs: np.ndarray, near_range: float = 0.5) -> UnsafeRegions:
    """The whole ±0.1 m / ±0.2 rad neighbourhood of ``obs`` unsafe: one box."""
    widths = np.r_[np.full(SECTORS, 0.1), 0.25, 0.25, 0.2, 0.25, 0.2]
    return regions_from_boxes([obs], [0], [(obs - widths, obs + widths)], ODOMETRY, near_range)


def test_the_situation_is_the_near_sectors_and_the_goal_bearing():
    obs = pair_observation()
    assert situation_inputs(obs, SECTORS, ODOMETRY, 0.5, 0).tolist() == [0, 1, SIZE - 1]
    assert situation_inputs(obs, SECTORS, ODOMETRY, 0.4, 0).tolist() == [0, SIZE - 1]
    # the closest return's sector counts even beyond near_range
    assert situation_inputs(obs, SECTORS, ODOMETRY, 0.1, 1).tolist() == [1, SIZE - 1]


def test_a_region_matches_the_situation_anywhere_and_nothing_else():
    obs = pair_observation()
    regions = one_region(obs)
    assert len(regions) == 1 and regions.boxes == 1
    assert regions.match(obs).tolist() == [0]
    # another place, heading, goal distance and far view: the same situation
    elsewhere = obs.copy()
    elsewhere[SECTORS : SECTORS + 3] = (-7.0, 4.0, -2.0)
    elsewhere[SIZE - 2] = 9.0
    elsewhere[5:12] = 1.2
    assert regions.matched_sectors(elsewhere).tolist() == [0]
    # the obstacle farther than the box allows, or the goal on the other side: not the situation
    for index, value in ((0, 0.45), (1, 0.6), (SIZE - 1, -0.2)):
        other = obs.copy()
        other[index] = value
        assert regions.match(other).size == 0, index
    with pytest.raises(ValueError, match="20 values"):
        regions.match(obs[:-1])


def test_regions_keep_only_the_unsafe_boxes_of_properties_found_unsafe():
    # a linear "policy" unsafe where the goal bearing (the last input) exceeds 0.1: half its box
    obs = pair_observation()
    weights = np.zeros(SIZE)
    weights[-1] = 1.0
    low, high = obs - 0.2, obs + 0.2
    prop = Property(low, high, [[1.0]], [0.1], meta={"sector": 0})
    result = enumerate_unsafe(linear_net(weights), prop, EnumerationConfig(samples=300, max_depth=6))
    regions = regions_from_results([result], [obs], ODOMETRY, 0.5)
    assert len(regions) == 1 and regions.inputs[0].tolist() == [0, 1, SIZE - 1]
    assert regions.low[0][:, -1].min() >= 0.1 - 0.05  # only the unsafe half of the bearing
    inside, outside = obs.copy(), obs.copy()
    inside[-1], outside[-1] = 0.25, -0.05
    assert regions.match(inside).size == 1 and regions.match(outside).size == 0
    never = Property(low, high, [[1.0]], [5.0], meta={"sector": 0})  # nowhere unsafe
    none = enumerate_unsafe(linear_net(weights), never, EnumerationConfig(samples=300, max_depth=4))
    assert len(regions_from_results([none], [obs], ODOMETRY, 0.5)) == 0


def test_the_filter_widens_the_keep_out_of_the_return_in_the_matched_situation():
    obs = pair_observation()
    ranges, odometry, goal = obs[:SECTORS], obs[SECTORS : SECTORS + 3], obs[-2:]
    observation = {"ranges": ranges, "odometry": odometry, "goal": goal}
    lidar_only, with_regions = CBFSafetyFilter(turtlebot3_config().filter), CBFSafetyFilter(turtlebot3_config().filter)
    with_regions.set_regions(one_region(obs))
    action = [0.22, 0.0]
    plain, _ = lidar_only.certify(observation, action)
    safe, info = with_regions.certify(observation, action)
    assert with_regions.stats.region_steps == 1 and with_regions.stats.region_rows == 1
    assert safe[0] < plain[0] - 1e-3  # slower towards the obstacle the property is about
    assert info["constraints"] == 2 * 2 + 1  # two returns in the horizon, two rows each, one region row
    wider = CBFSafetyFilter(turtlebot3_config(region_margin=0.2).filter)
    wider.set_regions(one_region(obs))
    widest, _ = wider.certify(observation, action)
    assert widest[0] < safe[0] - 1e-3  # the margin is what acts
    # the same situation in another scene (the robot elsewhere, turned): the same correction
    moved = {"ranges": ranges, "odometry": np.array([-5.0, 3.0, -1.0]), "goal": goal}
    again, _ = with_regions.certify(moved, action)
    np.testing.assert_allclose(again, safe, atol=1e-9)
    # out of the situation: the region gives nothing, the action is the lidar-only one
    away = {"ranges": np.where(np.arange(SECTORS) == 0, 0.5, ranges), "odometry": odometry, "goal": goal}
    np.testing.assert_allclose(
        with_regions.certify(away, action)[0], CBFSafetyFilter(turtlebot3_config().filter).certify(away, action)[0]
    )
    assert with_regions.stats.region_steps == 2
    # the numpy route agrees with the C step
    reference = CBFSafetyFilter(turtlebot3_config().filter, compiled=False)
    reference.set_regions(one_region(obs))
    np.testing.assert_allclose(reference.certify(observation, action)[0], safe, atol=1e-7)
    with pytest.raises(ValueError, match="over 21 inputs"):
        with_regions.set_regions(UnsafeRegions(21, [0], [[0]], [[[0.0]]], [[[1.0]]]))


def test_the_map_format_is_versioned_and_applies_its_translation(tmp_path):
    obs = pair_observation()
    regions = one_region(obs)
    areas = np.array([[1.0, 2.0, 0.35]])
    saved = AreaMap(areas, {"policy_sha256": "x"}, regions).save(tmp_path / "areas.json")
    again = AreaMap.load(saved)
    assert again.translation == "regions" and len(again.regions) == 1 and again.provenance == {"policy_sha256": "x"}
    np.testing.assert_array_equal(again.regions.low[0], regions.low[0])
    np.testing.assert_array_equal(again.areas, areas)
    filt = CBFSafetyFilter(turtlebot3_config().filter, areas=areas)
    again.apply(filt)
    assert len(filt.areas) == 0 and filt.regions is not None
    AreaMap(areas, {}, regions, "areas").apply(filt)
    assert len(filt.areas) == 1 and filt.regions is None
    # a format-1 file (areas only) still reads, as the areas translation
    record = {"format": "safenav-unsafe-areas-1", "areas": areas.tolist(), "provenance": {}}
    (tmp_path / "v1.json").write_text(json.dumps(record))
    old = AreaMap.load(tmp_path / "v1.json")
    assert old.translation == "areas" and old.regions is None
    with pytest.raises(ValueError, match="needs regions"):
        AreaMap(areas, {}, None, "regions")
    with pytest.raises(ValueError, match="translation must be one of"):
        AreaMap(areas, {}, regions, "places")
    (tmp_path / "bad.json").write_text(json.dumps({**record, "format": "safenav-unsafe-areas-2", "regions": {}}))
    with pytest.raises(ValueError, match="not a safenav-unsafe-regions-1 record"):
        AreaMap.load(tmp_path / "bad.json")
