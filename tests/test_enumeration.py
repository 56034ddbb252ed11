"""Probabilistic enumeration: interval bounds, the ε-ProVe loop, its guarantee and budgets."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from safenav.safety.enumeration import EnumerationConfig, Network, Property, _split, enumerate_unsafe


def linear_net(w, b=0.0):
    mlp = nn.Sequential(nn.Linear(len(w), 1))
    with torch.no_grad():
        mlp[0].weight[:] = torch.tensor([w], dtype=torch.float32)
        mlp[0].bias[:] = b
    return Network.from_sequential(mlp)


def random_net(d, act=nn.Tanh, seed=0, **kwargs):
    torch.manual_seed(seed)
    mlp = nn.Sequential(nn.Linear(d, 32), act(), nn.Linear(32, 32), act(), nn.Linear(32, 2))
    return mlp, Network.from_sequential(mlp, **kwargs)


def inside(points, lows, highs):
    """(points, boxes) membership."""
    return np.all((points[:, None, :] >= lows[None]) & (points[:, None, :] <= highs[None]), axis=2)


@pytest.mark.parametrize("act", [nn.Tanh, nn.ReLU])
def test_interval_bounds_contain_every_sampled_action(act):
    rng = np.random.default_rng(0)
    mean, scale = rng.normal(size=6), rng.uniform(0.5, 2.0, size=6)
    _, net = random_net(6, act, mean=mean, scale=scale, clip_obs=2.0, low=[-0.5, -1.0], high=[0.5, 1.0])
    centres = rng.normal(size=(50, 6)) * 2
    widths = rng.uniform(0.0, 1.5, size=(50, 6))
    lo, hi = centres - widths, centres + widths
    a_lo, a_hi = net.bounds(lo, hi)
    for k in range(50):
        x = lo[k] + (hi[k] - lo[k]) * rng.random((2000, 6))
        a = net(x)
        assert np.all(a >= a_lo[k] - 1e-5) and np.all(a <= a_hi[k] + 1e-5)
    point = net.bounds(centres, centres)  # a box of one point is bounded by its own action
    np.testing.assert_allclose(point[0], net(centres), atol=1e-5)
    np.testing.assert_allclose(point[1], net(centres), atol=1e-5)


def test_network_reads_a_torch_mlp_and_a_policy_file(tmp_path):
    from safenav.agents.policy_file import build_actor, load_policy, save_policy

    mlp, net = random_net(5)
    x = np.random.default_rng(1).normal(size=(100, 5))
    with torch.no_grad():
        np.testing.assert_allclose(net(x), mlp(torch.as_tensor(x, dtype=torch.float32)).numpy(), atol=1e-6)
    torch.manual_seed(2)
    actor = build_actor(20, 2, [16, 16], "tanh")
    meta = {"obs_dim": 20, "act_dim": 2, "hidden": [16, 16], "activation": "tanh", "clip_obs": 3.0}
    meta.update(action_low=[0.0, -2.84], action_high=[0.22, 2.84], task="turtlebot3/goal")
    rng = np.random.default_rng(3)
    save_policy(tmp_path / "p.pt", actor, meta, rng.normal(size=20), rng.uniform(0.2, 3.0, size=20))
    policy = load_policy(tmp_path / "p.pt")
    net = Network.from_policy(policy)
    x = policy.obs_mean + 4 * np.sqrt(policy.obs_var) * rng.normal(size=(200, 20))
    np.testing.assert_allclose(net(x), np.stack([policy(row) for row in x]), atol=1e-5)
    with pytest.raises(ValueError, match="cannot enumerate through"):
        Network.from_sequential(nn.Sequential(nn.Linear(3, 3), nn.Softmax(dim=-1), nn.Linear(3, 1)))
    with pytest.raises(ValueError, match="ends with an activation"):
        Network.from_sequential(nn.Sequential(nn.Linear(3, 3), nn.Tanh()))


def test_a_half_plane_is_enumerated_soundly_and_covered():
    net = linear_net([1.0, 1.0])  # unsafe where x0 + x1 > 1 on the unit square: half of it
    prop = Property([0, 0], [1, 1], [[1.0]], [1.0], name="diagonal")
    result = enumerate_unsafe(net, prop, EnumerationConfig(samples=800, max_depth=12))
    assert result.stopped_by == "done" and result.proven.any()
    proven_low = result.unsafe_low[result.proven]  # linear: the box minimum is its low corner
    assert np.all(proven_low.sum(axis=1) > 1.0)  # proven boxes are wholly unsafe
    rng = np.random.default_rng(4)
    for lo, hi in zip(result.unsafe_low, result.unsafe_high, strict=True):  # sampled ones at least R
        assert np.mean((lo + (hi - lo) * rng.random((20_000, 2))).sum(axis=1) > 1.0) >= 0.995
    assert 0.4 < result.unsafe_fraction <= 0.5
    x = np.random.default_rng(5).random((50_000, 2))
    truly = x.sum(axis=1) > 1.0
    listed = inside(x, np.concatenate([result.unsafe_low, result.undecided_low]),
                    np.concatenate([result.unsafe_high, result.undecided_high])).any(axis=1)  # fmt: skip
    missed = np.mean(truly & ~listed)  # unsafe points in boxes dropped as < p_min unsafe
    assert missed < 0.01
    assert np.mean((~truly) & inside(x, result.unsafe_low, result.unsafe_high).any(axis=1)) < 0.005 * 0.5


def test_sampled_boxes_meet_the_guarantee_on_a_curved_boundary():
    _, net = random_net(2, seed=4)
    prop = Property([-2, -2], [2, 2], [[0.0, 1.0]], [0.0], name="second output positive")
    result = enumerate_unsafe(net, prop, EnumerationConfig(max_depth=10, interval_bounds=False))
    assert len(result.unsafe_low) > 5 and not result.proven.any()
    assert result.confidence == pytest.approx(1 - len(result.unsafe_low) * 0.995**3500)
    rng = np.random.default_rng(6)
    for lo, hi in zip(result.unsafe_low, result.unsafe_high, strict=True):
        x = lo + (hi - lo) * rng.random((20_000, 2))
        assert np.mean(prop.margin(net(x)) > 0) >= 0.995
    with_ibp = enumerate_unsafe(net, prop, EnumerationConfig(max_depth=10))
    assert with_ibp.unsafe_fraction == pytest.approx(result.unsafe_fraction, abs=0.05)
    for lo, hi in zip(with_ibp.unsafe_low[with_ibp.proven], with_ibp.unsafe_high[with_ibp.proven], strict=True):
        assert np.all(prop.margin(net(lo + (hi - lo) * rng.random((5000, 2)))) > 0)


def test_boxes_are_disjoint_inside_the_property_and_fixed_inputs_stay_fixed():
    _, net = random_net(4, seed=7)
    x = np.random.default_rng(0).uniform(-1, 1, size=(10_000, 4))
    x[:, 2] = 0.5
    prop = Property([-1, -1, 0.5, -1], [1, 1, 0.5, 1], [[1.0, 0.0]], [np.median(net(x)[:, 0])])
    result = enumerate_unsafe(net, prop, EnumerationConfig(samples=400, max_depth=8))
    lows = np.concatenate([result.unsafe_low, result.undecided_low])
    highs = np.concatenate([result.unsafe_high, result.undecided_high])
    assert len(lows) > 2
    assert np.all(lows >= prop.low) and np.all(highs <= prop.high)
    assert np.all(lows[:, 2] == 0.5) and np.all(highs[:, 2] == 0.5)
    free = [0, 1, 3]
    top = np.minimum(highs[:, None, free], highs[None, :, free])
    bottom = np.maximum(lows[:, None, free], lows[None, :, free])
    overlap = np.prod(np.clip(top - bottom, 0, None), axis=2)
    np.fill_diagonal(overlap, 0)
    assert overlap.max() < 1e-12
    assert 0 < result.unsafe_fraction + result.undecided_volume <= 1


def test_the_distr_rule_cuts_where_the_unsafe_samples_stop():
    rng = np.random.default_rng(8)
    lows, highs = np.zeros((1, 3)), np.ones((1, 3))
    points = rng.random((1, 1000, 3))
    unsafe = points[:, :, 1] < 0.3  # unsafe only in the lower 30 % of dimension 1
    new_lows, new_highs = _split(lows, highs, points, unsafe)
    assert new_highs[0, 1] == pytest.approx(points[0, unsafe[0], 1].max()) and new_lows[1, 1] == new_highs[0, 1]
    mixed = rng.random((1, 1000)) < 0.5  # unsafe samples everywhere: halve the widest side at their median
    wide = np.array([[1.0, 2.0, 1.0]])
    new_lows, new_highs = _split(lows, wide, points * wide, mixed)
    assert new_highs[0, 1] == pytest.approx(np.median(points[0, mixed[0], 1] * 2)) and new_highs[0, 0] == 1.0


def test_budgets_leave_the_rest_undecided_and_results_repeat_by_seed():
    _, net = random_net(3, seed=9)
    prop = Property([-2] * 3, [2] * 3, [[0.0, 1.0]], [0.0])
    small = enumerate_unsafe(net, prop, EnumerationConfig(samples=300, max_boxes=20))
    assert small.stopped_by == "max_boxes" and small.boxes_examined <= 20 and small.undecided_volume > 0
    # mostly undecided: it says so, and bounds the fraction instead of claiming it
    assert not small.conclusive and small.summary()["conclusive"] is False
    assert small.unsafe_fraction_upper == pytest.approx(small.unsafe_fraction + small.undecided_volume)
    a = enumerate_unsafe(net, prop, EnumerationConfig(samples=300, max_depth=6, seed=1))
    b = enumerate_unsafe(net, prop, EnumerationConfig(samples=300, max_depth=6, seed=1))
    assert np.array_equal(a.unsafe_low, b.unsafe_low) and np.array_equal(a.undecided_high, b.undecided_high)
    timed = enumerate_unsafe(net, prop, EnumerationConfig(samples=300, max_depth=30, time_budget=0.0))
    assert timed.stopped_by == "time_budget"
    assert set(a.summary()) >= {"unsafe_boxes", "unsafe_fraction", "confidence", "undecided_fraction"}


def test_bad_properties_are_refused():
    net = linear_net([1.0, 1.0])
    with pytest.raises(ValueError, match="low <= high"):
        Property([0, 1], [1, 0], [[1.0]], [0.0])
    with pytest.raises(ValueError, match="finite"):
        Property([0, np.nan], [1, 1], [[1.0]], [0.0])
    with pytest.raises(ValueError, match="3 inputs"):
        enumerate_unsafe(net, Property([0, 0, 0], [1, 1, 1], [[1.0]], [0.0]))
    with pytest.raises(ValueError, match="constrains 2 outputs"):
        enumerate_unsafe(net, Property([0, 0], [1, 1], [[1.0, 0.0]], [0.0]))
    with pytest.raises(ValueError):
        EnumerationConfig(R=1.0)


TB3_RANGES = (0.12, 3.5)


def test_approach_properties_flag_moving_towards_the_closest_return():
    from safenav.safety.presets import turtlebot3_config
    from safenav.safety.properties import approach_property

    cfg = turtlebot3_config().filter
    ahead = np.r_[0.3, np.full(14, 3.5), 1.0, 2.0, 0.0, 2.0, 0.0]
    prop = approach_property(ahead, cfg, TB3_RANGES)
    assert prop.margin(np.array([[0.2, 0.0]]))[0] > 0 and prop.margin(np.array([[0.0, 0.0]]))[0] < 0
    assert np.all(prop.low <= ahead) and np.all(ahead <= prop.high)
    assert prop.low[0] == pytest.approx(0.2) and prop.high[1] == 3.5  # ranges kept within the lidar's limits
    left = np.r_[np.full(15, 3.5), 1.0, 2.0, 0.0, 2.0, 0.0]
    left[4] = 0.3  # sector 4: 96 degrees, on the left
    prop = approach_property(left, cfg, TB3_RANGES)
    assert prop.margin(np.array([[0.0, 2.0]]))[0] > 0 > prop.margin(np.array([[0.0, -2.0]]))[0]
    with pytest.raises(ValueError, match="20 finite values"):
        approach_property(np.zeros(19), cfg, TB3_RANGES)


def test_boat_properties_keep_the_boats_lidar_range():
    from safenav.safety.presets import aquatic_config
    from safenav.safety.properties import approach_property
    from safenav.unsafe_area_jobs import range_limits

    limits = range_limits({"task": "aquatic_drone/monitoring", "scene": "lake_buoys"})
    assert limits == (0.2, 8.0)  # read off the task, not the TurtleBot3's 0.12-3.5 m
    cfg = aquatic_config().filter
    far = np.r_[1.0, np.full(14, 8.0), np.zeros(6), 6.0, 0.0]  # an obstacle 1 m ahead, nothing else within 8 m
    far[5] = 6.5  # and one at 6.5 m, beyond the TurtleBot3's range
    prop = approach_property(far, cfg, limits)
    assert np.all(prop.low <= far) and np.all(far <= prop.high)  # the box holds the observation it came from
    assert prop.high[1] == 8.0 and prop.low[5] == pytest.approx(6.4)


def test_pairs_are_thinned_to_one_per_cell_and_sector():
    from safenav.safety.presets import turtlebot3_config
    from safenav.safety.properties import properties_from_pairs, representative_pairs

    cfg = turtlebot3_config().filter
    base = np.r_[0.3, np.full(14, 3.5), 1.0, 2.0, 0.0, 2.0, 0.0]
    pairs = np.array([base, base + np.r_[np.zeros(15), 0.05, 0, 0, 0, 0], base + np.r_[np.zeros(15), 1.0, 0, 0, 0, 0]])
    other_sector = base.copy()
    other_sector[[0, 7]] = 3.5, 0.3
    pairs = np.vstack([pairs, other_sector, np.full(20, np.nan)])
    chosen = representative_pairs(pairs, cfg)
    assert len(chosen) == 3 and chosen[0] in (0, 1) and list(chosen[1:]) == [2, 3]  # pairs 0 and 1 share a cell
    assert len(representative_pairs(pairs, cfg, max_properties=2)) == 2
    names = [p.name for p in properties_from_pairs(pairs, cfg, TB3_RANGES)]
    assert names == [f"pair{i}" for i in chosen]
    # drawn uniformly, not the first in training order: over many pairs in one group, both halves
    many = np.repeat(base[None], 1000, axis=0)
    picks = [representative_pairs(many, cfg, seed=k)[0] for k in range(40)]
    assert min(picks) < 500 < max(picks)
    spread = np.vstack([base + np.r_[np.zeros(15), 0.3 * k, 0, 0, 0, 0] for k in range(100)])  # 100 cells
    kept = representative_pairs(spread, cfg, max_properties=10)
    assert len(kept) == 10 and kept.max() > 50  # not the first ten


def test_areas_cover_the_unsafe_positions_and_merge_when_they_overlap(tmp_path):
    from safenav.safety.unsafe_areas import AreaMap, AreaRules, _merge, areas_from_results

    net = linear_net([1.0, 0.0])  # unsafe where x > 1.5 inside x in [1, 2], y in [0, 1]
    prop = Property([1.0, 0.0], [2.0, 1.0], [[1.0]], [1.5])
    result = enumerate_unsafe(net, prop, EnumerationConfig(samples=500, max_depth=10))
    (area,) = areas_from_results([result], 0, 1)
    corners = np.concatenate([result.unsafe_low, result.unsafe_high])
    assert np.all(np.hypot(corners[:, 0] - area[0], corners[:, 1] - area[1]) <= area[2] + 1e-9)
    assert 1.5 <= area[0] <= 2.0 and area[2] < 0.75
    assert len(areas_from_results([result], 0, 1, AreaRules(min_fraction=0.9))) == 0
    merged = _merge(np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 1.0], [10.0, 0.0, 0.5]]), 0.5)
    assert len(merged) == 2 and merged[0] == pytest.approx([0.5, 0.0, 1.5])
    saved = AreaMap(merged, {"policy_sha256": "x"}).save(tmp_path / "areas.json")
    again = AreaMap.load(saved)
    assert np.array_equal(again.areas, merged) and again.provenance == {"policy_sha256": "x"}
    (tmp_path / "bad.json").write_text('{"format": "something else"}')
    with pytest.raises(ValueError, match="not an unsafe-area file"):
        AreaMap.load(tmp_path / "bad.json")


def test_the_split_finds_the_inputs_that_matter_in_many_dimensions():
    # 23 inputs, the unsafe set a union over two of them (min(x5, x9) < 0.3: no side bounds it, so
    # no gap cut), the irrelevant inputs twice as wide: a side chosen by relative or absolute
    # width never reaches the two that matter within the depth budget
    d = 23
    mlp = nn.Sequential(nn.Linear(d, 2), nn.ReLU(), nn.Linear(2, 1))
    with torch.no_grad():
        mlp[0].weight.zero_()
        mlp[0].bias.zero_()
        mlp[0].weight[0, 5], mlp[0].weight[0, 9] = 1.0, -1.0  # relu(x5 - x9)
        mlp[0].weight[1, 5] = 1.0  # relu(x5) = x5 on the box
        mlp[2].weight[:] = torch.tensor([[1.0, -1.0]])
        mlp[2].bias[:] = 0.3  # 0.3 - min(x5, x9) > 0: unsafe
    net = Network.from_sequential(mlp)
    high = np.full(d, 2.0)
    high[[5, 9]] = 1.0
    prop = Property(np.zeros(d), high, [[1.0]], [0.0], name="front")
    result = enumerate_unsafe(net, prop, EnumerationConfig(samples=500, max_depth=18, time_budget=60))
    assert result.unsafe_fraction > 0.35 and result.undecided_volume < 0.2  # truly 1 - 0.7^2 = 0.51
    assert result.unsafe_fraction <= 0.51 + 0.02


def test_the_conservative_reading_keeps_an_unsafe_sliver_the_unsafe_reading_drops():
    """Unsafe where x0 > 0.996: 0.4 % of the box, under p_min at the root. Enumerating the
    unsafe set drops the root as safe (fraction 0, conclusive); the conservative reading
    enumerates the safe set and keeps the sliver as unsafe or undecided."""
    from safenav.safety.unsafe_areas import AreaRules, areas_from_results

    net = linear_net([1.0, 0.0])
    prop = Property([0.0, 0.0], [1.0, 1.0], [[1.0]], [0.996], name="sliver")
    plain = enumerate_unsafe(net, prop, EnumerationConfig(interval_bounds=False))
    assert plain.unsafe_fraction_upper == 0.0 and plain.safe_fraction == 0.0
    config = EnumerationConfig(interval_bounds=False, reading="conservative", max_depth=12)
    result = enumerate_unsafe(net, prop, config)
    assert result.summary()["reading"] == "conservative"
    # safe, unsafe and undecided boxes partition the property's box
    total = result.safe_fraction + result.unsafe_fraction + result.undecided_volume
    assert total == pytest.approx(1.0, abs=1e-9)
    # truly 0.004; a safe box may reach a little past 0.996 (it is accepted as at least R safe)
    assert 0.002 <= result.unsafe_fraction_upper < 0.02
    x = np.random.default_rng(3).random((200_000, 2))
    unsafe = (
        np.concatenate([result.unsafe_low, result.undecided_low]),
        np.concatenate([result.unsafe_high, result.undecided_high]),
    )
    truly = x[:, 0] > 0.996
    missed = np.mean(truly & ~inside(x, *unsafe).any(axis=1))
    # the sliver is kept: what is missed lies inside boxes accepted as at least R safe
    assert missed < 0.5 * np.mean(truly) and missed <= (1 - config.R) * result.safe_fraction
    rng = np.random.default_rng(6)
    for lo, hi in zip(result.safe_low, result.safe_high, strict=True):  # safe boxes at least R safe
        assert np.mean(lo[0] + (hi[0] - lo[0]) * rng.random(20_000) > 0.996) <= 0.005
    rules = AreaRules(min_fraction=0.001)
    assert len(areas_from_results([plain], 0, 1, rules)) == 0 and len(areas_from_results([result], 0, 1, rules)) == 1
    with pytest.raises(ValueError, match="reading must be one of"):
        EnumerationConfig(reading="optimistic")


def test_accepted_boxes_keep_their_promise_on_exactly_known_sets():
    """The small version of benchmarks/enumeration_guarantee.py: on nets whose sets are known,
    every accepted box's exact share is at least R; a 40-sample control breaks the promise (the
    check can see it), and the published algorithm's transcription runs on the same sets."""
    from benchmarks.enumeration_guarantee import R
    from benchmarks.eprove_reference import eprove
    from benchmarks.exact_sets import exact_set

    broken, checked = 0, 0
    for kind, seed in (("linear2d", 0), ("linear2d", 1), ("diamond", 0), ("diamond", 1)):
        ex = exact_set(kind, seed)
        prop = Property(ex.low, ex.high, [[1.0]], [0.0], name=kind)
        ours = enumerate_unsafe(ex.network, prop, EnumerationConfig(seed=seed))
        shares = np.array([ex.share(lo, hi) for lo, hi in zip(ours.unsafe_low, ours.unsafe_high, strict=True)])
        assert np.all(shares[ours.proven] == pytest.approx(1.0))  # interval bounds are exact claims
        assert np.all(shares[~ours.proven] >= R)
        checked += int((~ours.proven).sum())
        weak = enumerate_unsafe(ex.network, prop, EnumerationConfig(seed=seed, samples=40))
        sampled = zip(weak.unsafe_low[~weak.proven], weak.unsafe_high[~weak.proven], strict=True)
        broken += sum(ex.share(lo, hi) < R for lo, hi in sampled)
        ref = eprove(lambda x, ex=ex: ex.network(x)[:, 0], ex.low, ex.high, samples=1000, seed=seed)
        accepted = float(np.sum(np.prod((ref.high - ref.low) / 2.0, axis=1)))  # share of the [-1, 1]^2 box
        assert ref.stopped_by == "coverage" and accepted >= 0.74 * ex.share(ex.low, ex.high)  # its 75 % stop
    assert checked > 10 and broken > 0


def test_the_exact_shares_are_the_sampled_ones():
    """benchmarks/exact_sets.py's areas and closed form against 200,000 samples per box."""
    from benchmarks.exact_sets import KINDS, exact_set

    rng = np.random.default_rng(9)
    for kind in KINDS:
        ex = exact_set(kind, 3)
        d = len(ex.low)
        for _ in range(4):
            lo = rng.uniform(-1, 0.4, d)
            hi = lo + rng.uniform(0.05, 0.6, d)
            x = lo + (hi - lo) * rng.random((200_000, d))
            assert ex.share(lo, hi) == pytest.approx(np.mean(ex.network(x)[:, 0] > 0), abs=0.005)


def test_the_sigma_experiment_reads_the_smallest_collision_free_sigma_from_the_top():
    """benchmarks/enumeration_value.py's summary: σ_min is where the sweep, from its largest σ
    down, first has a colliding episode (a lucky clean cell below a colliding one does not count),
    and one real episode of each kind plays."""
    from types import SimpleNamespace

    from benchmarks.enumeration_value import _job, summarize

    def episode(sigma, regions, collided):
        return {"robot": "turtlebot3", "scene": "cluttered_room", "algo": "ppo", "seed": 0, "sigma": sigma,
                "regions": regions, "index": 0, "success": not collided, "collided": collided, "stuck": False,
                "steps": 10, "collision_steps": int(collided)}  # fmt: skip

    records = [episode(None, False, True)]
    for sigma, lidar_hits, region_hits in ((0.06, False, False), (0.04, True, False), (0.02, False, False),
                                           (0.01, False, True)):  # fmt: skip
        records += [episode(sigma, False, lidar_hits), episode(sigma, True, region_hits)]
    row = summarize(records, SimpleNamespace(episodes=1, seeds=[0]))["robots"]["turtlebot3"]["ppo"]
    assert row["sigma_min_lidar"] == 0.06 and row["sigma_min_areas"] == 0.02
    assert row["success_at_sigma_min_areas"] == 100.0 and row["cells"]["raw"]["both"]["collision"] == 100.0
    assert "sigma_min_written" not in row  # no written-property cells: no such key
    # the written properties' regions (--written) are a third kind, read the same way
    records += [episode(0.06, "written", False), episode(0.04, "written", False), episode(0.02, "written", True),
                episode(0.01, "written", False)]  # fmt: skip
    row = summarize(records, SimpleNamespace(episodes=1, seeds=[0]))["robots"]["turtlebot3"]["ppo"]
    assert row["sigma_min_written"] == 0.04 and row["sigma_min_areas"] == 0.02 and "written@0.04" in row["cells"]
    played = _job("turtlebot3", "cluttered_room", "ppo", 0, 0.02, True, 0, 1)
    assert played["sigma"] == 0.02 and played["regions"] and played["steps"] > 0
