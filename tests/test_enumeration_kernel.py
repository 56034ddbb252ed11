"""The enumeration's compiled sampling (safety/_enumeration.c) against its numpy/torch reference."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from safenav.safety import _enumeration
from safenav.safety.enumeration import (
    EnumerationConfig,
    Network,
    Property,
    _split,
    _split_compiled,
    enumerate_unsafe,
)


def exact_margins(net: Network, prop: Property, x: np.ndarray) -> np.ndarray:
    """The property's margin with the network evaluated in float64 throughout."""
    z = np.clip((np.asarray(x, np.float64) - net.mean) * net.scale, -net.clip_obs, net.clip_obs)
    for i, (w, b) in enumerate(zip(net.weights, net.biases, strict=True)):
        z = z @ w.T + b
        if i < len(net.activations):
            z = net.activations[i](z)
    return prop.margin(net._clip_action(z))


def kernel_margins(net: Network, prop: Property, x: np.ndarray) -> np.ndarray:
    out = np.empty(len(x))
    _enumeration.margins(*net.kernel_args(prop), np.ascontiguousarray(x, dtype=np.float32), out)
    return out


def random_net(d, act, seed, hidden=(48, 40), **kwargs) -> Network:
    torch.manual_seed(seed)
    layers, width = [], d
    for h in hidden:
        layers += [nn.Linear(width, h), act()]
        width = h
    layers.append(nn.Linear(width, 2))
    return Network.from_sequential(nn.Sequential(*layers), **kwargs)


def two_rows(net: Network, x: np.ndarray) -> Property:
    """An unsafe set of two rows around the median actions (about a quarter of the inputs)."""
    med = np.median(net(x), axis=0)
    return Property(x.min(axis=0), x.max(axis=0), [[1.0, 0.0], [0.0, -1.0]], [med[0], -med[1]])


@pytest.mark.parametrize(
    "act, hidden", [(nn.Tanh, (48, 40)), (nn.ReLU, (48, 40)), (nn.Identity, (48, 40)), (nn.Tanh, (13, 7))]
)
def test_the_kernel_margins_are_the_float64_network_s(act, hidden):
    """(13, 7): widths that leave the kernel's four- and two-output loops a remainder."""
    rng = np.random.default_rng(1)
    d = 7
    net = random_net(
        d,
        act,
        seed=3,
        hidden=hidden,
        mean=rng.normal(size=d),
        scale=rng.uniform(0.5, 2, size=d),
        clip_obs=1.5,
        low=[-0.3, -0.4],
        high=[0.3, 0.2],
    )
    x = rng.normal(size=(5000, d)) * 2  # the observation clip and the action clip both act
    prop = two_rows(net, x)
    got, exact = kernel_margins(net, prop, x), exact_margins(net, prop, x)
    np.testing.assert_allclose(got, exact, atol=2e-6)
    torch_margin = prop.margin(net(x))  # the deployed float32 network: the same labels off the boundary
    clear = np.abs(exact) > 1e-5
    assert np.array_equal(got[clear] > 0, torch_margin[clear] > 0) and clear.mean() > 0.5  # clipped: exactly 0
    assert 0.1 < np.mean(got > 0) < 0.9


@pytest.mark.parametrize("vector", [True, False])
def test_the_kernel_tanh_is_within_4e_7(vector):
    """Both the AVX2 path (where the CPU has one) and the generic one."""
    _enumeration.vector_path(vector)
    mlp = nn.Sequential(nn.Linear(1, 1), nn.Tanh(), nn.Linear(1, 1))
    with torch.no_grad():
        for layer in (mlp[0], mlp[2]):
            layer.weight[:] = 1.0
            layer.bias[:] = 0.0
    net = Network.from_sequential(mlp)
    prop = Property([-12.0], [12.0], [[1.0]], [0.0])
    x = np.linspace(-12, 12, 200_001, dtype=np.float32)[:, None]
    try:
        err = np.abs(kernel_margins(net, prop, x) - np.tanh(x[:, 0].astype(np.float64)))
    finally:
        _enumeration.vector_path(True)
    assert err.max() < 4e-7


def seeds(k, first):
    return np.arange(first, first + k, dtype=np.uint64)


def draw(net, prop, lo, hi, count, seed):
    points = np.empty((len(lo), count, net.input_dim), np.float32)
    flags = np.empty((len(lo), count), np.uint8)
    tally = np.empty((len(lo), 2), np.int64)
    start = np.zeros(len(lo), np.int64)
    _enumeration.draw(*net.kernel_args(prop), lo, hi, seeds(len(lo), seed), start, points, flags, tally)
    assert np.array_equal(tally[:, 0], flags.sum(axis=1)) and np.array_equal(tally[:, 1], flags.sum(axis=1))
    return points, flags.view(bool)


def test_draws_are_uniform_in_their_boxes_labelled_by_the_kernel_and_repeat_by_seed():
    rng = np.random.default_rng(2)
    net = random_net(5, nn.Tanh, seed=4)
    lo = rng.normal(size=(6, 5))
    hi = lo + rng.uniform(0.1, 2.0, size=(6, 5))
    hi[2, 3] = lo[2, 3]  # a fixed input stays fixed
    prop = two_rows(net, lo[0] + (hi[0] - lo[0]) * rng.random((2000, 5)))
    points, unsafe = draw(net, prop, lo, hi, 1000, 7)  # 1000: not a whole number of 32-sample blocks
    rel = (points - lo[:, None]) / np.where(hi > lo, hi - lo, 1.0)[:, None]
    assert rel.min() >= 0 and rel.max() <= 1 and np.all(points[2, :, 3] == np.float32(lo[2, 3]))
    free = rel[[0, 1, 3, 4, 5]].reshape(-1, 5)  # the boxes without a fixed input
    assert np.all(np.abs(free.mean(axis=0) - 0.5) < 0.02) and np.all(np.abs(free.var(axis=0) - 1 / 12) < 0.005)
    assert abs(np.corrcoef(free[:, 0], free[:, 1])[0, 1]) < 0.03  # the lanes and the inputs are independent
    flat = points.reshape(-1, 5)
    assert np.array_equal(unsafe.ravel(), kernel_margins(net, prop, flat) > 0)
    again, _ = draw(net, prop, lo, hi, 1000, 7)
    other, _ = draw(net, prop, lo, hi, 1000, 8)
    assert np.array_equal(points, again) and not np.array_equal(points, other)


def test_until_stops_at_the_first_dissenter_once_the_kept_points_are_drawn():
    net = random_net(3, nn.Tanh, seed=5)
    rng = np.random.default_rng(3)
    lo, hi = np.full((60, 3), -1.0), np.full((60, 3), 1.0)
    actions = net(lo[0] + 2 * rng.random((20_000, 3)))
    prop = Property(lo[0], hi[0], [[1.0, 0.0]], [np.quantile(actions[:, 0], 0.01)])  # 99 % unsafe
    keep, count = 20, 3000
    points = np.zeros((60, keep, 3), np.float32)
    flags = np.zeros((60, keep), np.uint8)
    drawn, agree = np.empty(60, np.int64), np.empty(60, np.int64)
    counts = np.full(60, count, np.int64)
    _enumeration.until(*net.kernel_args(prop), lo, hi, counts, seeds(60, 11), 1, keep, points, flags, drawn, agree)
    assert np.array_equal(flags.astype(bool), kernel_margins(net, prop, points.reshape(-1, 3)).reshape(60, keep) > 0)
    assert np.all(drawn >= keep)
    at_keep, late, full = drawn == keep, (drawn > keep) & (drawn < count), drawn == count
    # a safe point among the kept ones: it stops once they are drawn
    assert np.all(flags[at_keep].min(axis=1) == 0) and np.array_equal(agree[at_keep], flags[at_keep].sum(axis=1))
    # none among them: it stops at the first safe point after them
    assert late.sum() > 30 and np.all(flags[late] == 1) and np.array_equal(agree[late], drawn[late] - 1)
    assert np.array_equal(agree[full] >= count - 1, np.ones(full.sum(), bool))
    # a box where every point agrees draws them all
    everywhere = Property([-1.0] * 3, [1.0] * 3, [[1.0, 0.0]], [-10.0])
    _enumeration.until(*net.kernel_args(everywhere), lo, hi, counts, seeds(60, 11), 1, 0,
                       np.zeros((60, 0, 3), np.float32), np.zeros((60, 0), np.uint8), drawn, agree)  # fmt: skip
    assert np.all(drawn == count) and np.all(agree == count)


def test_a_child_inherits_exactly_its_parent_s_fresh_points_inside_it():
    net = random_net(4, nn.Tanh, seed=7)
    rng = np.random.default_rng(6)
    k, m = 8, 300
    lo = rng.normal(size=(k, 4))
    hi = lo + rng.uniform(0.5, 2.0, size=(k, 4))
    prop = two_rows(net, lo[0] + (hi[0] - lo[0]) * rng.random((2000, 4)))
    # parents: the first 40 points of each inherited from elsewhere, the rest drawn from its seed
    start = np.full(k, 40, np.int64)
    points = np.zeros((k, m, 4), np.float32)
    flags = np.zeros((k, m), np.uint8)
    flags[:, :40] = np.arange(40) % 3 == 0  # labels of points inherited from elsewhere
    tally = np.empty((k, 2), np.int64)
    _enumeration.draw(*net.kernel_args(prop), lo, hi, seeds(k, 3), start, points, flags, tally)
    assert np.all(points[:, :40] == 0) and np.all(flags[:, :40] == (np.arange(40) % 3 == 0))  # left alone
    assert np.array_equal(tally[:, 0], flags[:, 40:].sum(axis=1)) and np.array_equal(tally[:, 1], flags.sum(axis=1))
    dim, cut = 2, 0.3
    at = lo[:, dim] + cut * (hi[:, dim] - lo[:, dim])
    left_hi, right_lo = hi.copy(), lo.copy()
    left_hi[:, dim], right_lo[:, dim] = at, at
    fresh_flags = flags[:, 40:]
    fresh, offset = np.full(k, m - 40, np.int64), np.full(k, 40, np.int64)
    for c_lo, c_hi, inside in (
        (lo, left_hi, points[:, 40:, dim] < at[:, None]),
        (right_lo, hi, points[:, 40:, dim] >= at[:, None]),
    ):
        for cap in (m, 25):
            got = np.zeros((k, m, 4), np.float32)
            got_flags = np.zeros((k, m), np.uint8)
            inherited = np.zeros(k, np.int64)
            _enumeration.inherit(
                4, c_lo, c_hi, lo, hi, seeds(k, 3), fresh, offset, flags, cap, got, got_flags, inherited
            )
            for b in range(k):
                expect = points[b, 40:][inside[b]][:cap]
                assert inherited[b] == len(expect) > 0
                np.testing.assert_array_equal(got[b, : len(expect)], expect)
                np.testing.assert_array_equal(got_flags[b, : len(expect)], fresh_flags[b][inside[b]][:cap])
    # a second ancestor's points go after those already there, up to the cap
    inherited = np.full(k, 5, np.int64)
    got[:, :5] = 7.0
    _enumeration.inherit(4, lo, left_hi, lo, hi, seeds(k, 3), fresh, offset, flags, 30, got, got_flags, inherited)
    assert np.all(inherited == 30) and np.all(got[:, :5] == 7.0)
    left = points[0, 40:][points[0, 40:, dim] < at[0]]
    np.testing.assert_array_equal(got[0, 5:30], left[:25])
    inherited[:] = 0
    with pytest.raises(ValueError, match="cap"):
        _enumeration.inherit(4, lo, hi, lo, hi, seeds(k, 3), fresh, offset, flags, m + 1, got, got_flags, inherited)
    with pytest.raises(ValueError, match="offset"):
        _enumeration.inherit(4, lo, hi, lo, hi, seeds(k, 3), fresh, offset + 1, flags, m, got, got_flags, inherited)


def test_the_compiled_split_is_the_numpy_split():
    rng = np.random.default_rng(4)
    for trial in range(30):
        k, n, d = 12, int(rng.integers(1, 400)), int(rng.integers(1, 9))
        lo = rng.normal(size=(k, d))
        hi = lo + rng.uniform(0.0, 2.0, size=(k, d)) * (rng.random((k, d)) > 0.15)  # some fixed inputs
        points = (lo[:, None] + (hi - lo)[:, None] * rng.random((k, n, d))).astype(np.float32)
        rel = (points - lo[:, None]) / np.where(hi > lo, hi - lo, 1.0)[:, None]
        kind = trial % 3
        if kind == 0:  # unsafe in a corner: the gap rule
            unsafe = rel[:, :, 0] < rng.uniform(0.2, 0.8)
        elif kind == 1:  # unsafe along a side: the separation rule
            unsafe = rng.random((k, n)) < 0.3 + 0.4 * rel[:, :, -1]
        else:  # scattered, and some boxes with no unsafe sample at all
            unsafe = rng.random((k, n)) < 0.5
            unsafe[::4] = False
        a_lo, a_hi = _split(lo, hi, points, unsafe)
        b_lo, b_hi = _split_compiled(lo, hi, points, unsafe)
        np.testing.assert_array_equal(a_lo, b_lo)
        np.testing.assert_array_equal(a_hi, b_hi)


@pytest.mark.parametrize("inherit", [0, 1, 2])
def test_compiled_and_reference_enumerations_find_the_same_set(inherit):
    """x0 + x1 > 0.6 on the unit square: unsafe area 0.08, both ways within sampling error."""
    mlp = nn.Sequential(nn.Linear(2, 1))
    with torch.no_grad():
        mlp[0].weight[:] = torch.tensor([[1.0, 1.0]])
        mlp[0].bias[:] = 0.0
    net = Network.from_sequential(mlp)
    prop = Property([0.0, 0.0], [1.0, 1.0], [[1.0]], [1.6])
    results = [
        enumerate_unsafe(net, prop, EnumerationConfig(interval_bounds=False, max_depth=14, compiled=c, inherit=inherit))
        for c in (True, False)
    ]
    for r in results:
        assert r.stopped_by == "done" and 0.05 < r.unsafe_fraction <= 0.08 + 1e-9
        x = np.random.default_rng(5).random((50_000, 2))
        for lo, hi in zip(r.unsafe_low, r.unsafe_high, strict=True):
            box = lo + (hi - lo) * x[:4000]
            assert np.mean(box.sum(axis=1) > 0.6) >= 0.995
    assert results[0].unsafe_fraction == pytest.approx(results[1].unsafe_fraction, abs=0.01)


def test_inheritance_lowers_the_fresh_samples_a_box_costs(monkeypatch):
    """With inheritance a box draws fewer fresh samples and finds the same set; without, all 500."""
    drawn = []
    real = _enumeration.draw

    def counting(*args):
        start, unsafe = args[6], args[8]
        drawn.append(int((unsafe.shape[1] - start).sum()) / len(start))
        return real(*args)

    monkeypatch.setattr(_enumeration, "draw", counting)
    net = random_net(4, nn.Tanh, seed=8)
    x = np.random.default_rng(7).uniform(-1, 1, size=(4000, 4))
    prop = two_rows(net, x)
    fresh, results = {}, {}
    for generations in (0, 2):
        drawn.clear()
        results[generations] = enumerate_unsafe(net, prop, EnumerationConfig(max_boxes=600, inherit=generations))
        fresh[generations] = np.mean(drawn)
    assert fresh[0] == 500 and fresh[2] < 400
    assert results[2].unsafe_fraction == pytest.approx(results[0].unsafe_fraction, abs=0.05)
    with pytest.raises(ValueError, match="inherit"):
        EnumerationConfig(inherit=True)


def test_packed_networks_that_do_not_match_are_refused():
    net = random_net(3, nn.Tanh, seed=6)
    prop = Property([-1.0] * 3, [1.0] * 3, [[1.0, 0.0]], [0.0])
    dims, params, cond = net.kernel_args(prop)
    out = np.empty(4)
    x = np.zeros((4, 3), np.float32)
    with pytest.raises(ValueError, match="params"):
        _enumeration.margins(dims, params[:-4], cond, x, out)
    with pytest.raises(ValueError, match="cond"):
        _enumeration.margins(dims, params, cond[:-8], x, out)
    bad = np.frombuffer(dims, np.int32).copy()
    bad[-1] = 7
    with pytest.raises(ValueError, match="activation"):
        _enumeration.margins(bad.tobytes(), params, cond, x, out)
    with pytest.raises(ValueError, match="x"):
        _enumeration.margins(dims, params, cond, np.zeros((4, 2), np.float32), out)
    deep = Network.from_sequential(nn.Sequential(*[nn.Linear(3, 3) for _ in range(17)]))
    with pytest.raises(ValueError, match="compiled=False"):
        enumerate_unsafe(deep, Property([-1.0] * 3, [1.0] * 3, [[1.0, 0.0, 0.0]], [0.0]))
