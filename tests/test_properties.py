"""Property-based checks of the public inputs: every value is either accepted because it is valid,
or refused with a ValueError/TypeError naming it — never an unhandled exception, never a silent
acceptance of an invalid value. Each test states, independently of the code, what is valid."""

from __future__ import annotations

import dataclasses
import json
import math
from numbers import Integral, Real

import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from safenav import tasks
from safenav.agents.policy_file import PolicyFileError, _digest, build_actor, load_policy, save_policy
from safenav.safety.filter import FilterConfig
from safenav.safety.presets import PRESETS

SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# anything a user might pass where a number, a flag or a pair is expected
ANY = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(10**6), 10**6),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-5, 5),
    st.text(max_size=3),
    st.complex_numbers(max_magnitude=10),
    st.lists(st.floats(-5, 5), max_size=3),
)


def real(v) -> bool:
    return isinstance(v, Real) and not isinstance(v, (bool, np.bool_)) and math.isfinite(v)


def whole(v) -> bool:
    return isinstance(v, Integral) and not isinstance(v, (bool, np.bool_))


def outcome(build, valid: bool, name: str):
    """Build; the valid must pass, the invalid must fail with a ValueError/TypeError naming ``name``."""
    try:
        result = build()
    except (ValueError, TypeError) as err:
        assert not valid, f"a valid {name} was refused: {err}"
        assert name in str(err), f"the error does not name {name!r}: {err}"
        return None
    assert valid, f"an invalid {name} was accepted"
    return result


# --- task kwargs ------------------------------------------------------------------------------

TB3_KWARGS = {
    "time_limit": (lambda v: real(v) and v > 0, "time_limit"),
    "goal_radius": (lambda v: real(v) and v > 0, "goal_radius"),
    "terminate_on_collision": (lambda v: isinstance(v, bool), "terminate_on_collision"),
    "randomize_layout": (lambda v: v is None or isinstance(v, bool), "randomize_layout"),
    "reverse": (lambda v: isinstance(v, bool), "reverse"),
    "random": (lambda v: v is None or (whole(v) and 0 <= v < 2**32), "random"),
}


@SETTINGS
@given(key=st.sampled_from(sorted(TB3_KWARGS)), value=ANY)
def test_task_kwargs(key, value):
    valid, name = TB3_KWARGS[key]
    outcome(lambda: tasks.load("turtlebot3", "goal", task_kwargs={key: value}), valid(value), name)


LIDAR = {
    "sectors": lambda v, c: whole(v) and 1 <= v <= 360,
    "rays": lambda v, c: whole(v) and 1 <= v <= 64,
    "range_min": lambda v, c: real(v) and 0 <= v < c["range_max"],
    "range_max": lambda v, c: real(v) and v > c["range_min"],
    "noise_std": lambda v, c: real(v) and v >= 0,
}
SMALL_ANY = st.one_of(ANY.filter(lambda v: not (whole(v) and v > 40)), st.sampled_from([10**6, 361, 0, -1]))


@SETTINGS
@given(key=st.sampled_from(sorted(LIDAR)), value=SMALL_ANY)
def test_lidar_fields(key, value):
    config = {"sectors": 15, "rays": 4, "range_min": 0.12, "range_max": 3.5, "noise_std": 0.01}
    valid = LIDAR[key](value, config)
    outcome(lambda: tasks.load("turtlebot3", "goal", task_kwargs={"lidar": {key: value}}), valid, key)


@SETTINGS
@given(
    field=st.sampled_from(["progress", "success_bonus", "collision_penalty", "bogus"]),
    value=ANY,
)
def test_reward_fields(field, value):
    valid = field != "bogus" and real(value)
    outcome(lambda: tasks.load("turtlebot3", "goal", task_kwargs={"reward": {field: value}}), valid, field)


DISTURBANCES = {
    "gust_time": lambda v: real(v) and v > 0,
    "current_wavelength": lambda v: real(v) and v > 0,
    "gust_force": lambda v: real(v) and v >= 0,
    "current_field": lambda v: real(v) and v >= 0,
    "current_speed": lambda v: (
        isinstance(v, (list, tuple)) and len(v) == 2 and all(real(x) and x >= 0 for x in v) and v[0] <= v[1]
    ),
}


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    key=st.sampled_from(sorted(DISTURBANCES)),
    value=st.one_of(ANY, st.tuples(st.floats(-1, 1), st.floats(-1, 1))),
)
def test_boat_disturbances(key, value):
    valid = DISTURBANCES[key](value)
    outcome(lambda: tasks.load("aquatic_drone", "monitoring", task_kwargs={"disturbances": {key: value}}), valid, key)


# --- actions ----------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def tb3():
    env = tasks.load("turtlebot3", "goal", task_kwargs={"random": 0})
    env.reset()
    return env


ACTIONS = st.one_of(
    st.lists(ANY, min_size=0, max_size=3),
    st.tuples(st.floats(allow_nan=True, allow_infinity=True), st.floats(allow_nan=True, allow_infinity=True)),
    st.tuples(st.integers(-3, 3), st.integers(-3, 3)),
    st.builds(
        lambda a, dt: np.asarray(a, dtype=dt),
        st.lists(st.floats(-2, 2), min_size=1, max_size=3),
        st.sampled_from([np.float32, np.float64, np.int64, np.bool_, np.complex128]),
    ),
    ANY,
)


def valid_action(a) -> bool:
    if isinstance(a, np.ndarray):
        return a.dtype.kind in "iuf" and a.shape == (2,) and bool(np.all(np.isfinite(a)))
    return isinstance(a, (list, tuple)) and len(a) == 2 and all(real(v) for v in a)


@SETTINGS
@given(action=ACTIONS)
def test_actions(tb3, action):
    outcome(lambda: tb3.step(action), valid_action(action), "action")


# --- Gymnasium reset options ------------------------------------------------------------------


@pytest.fixture(scope="module")
def gym_env():
    import gymnasium

    env = gymnasium.make("safenav/Turtlebot3Goal-v0")
    env.reset(seed=0)
    return env


def _episodes(env):
    good = env.unwrapped.task.episode_spec(0, 3).to_dict()
    nan_start = {**good, "start": [math.nan, 0.0, 0.0]}
    far = {**good, "start": [50.0, 50.0, 0.0]}
    missing = {k: v for k, v in good.items() if k != "goal"}
    return [(good, True), (nan_start, False), (far, False), (missing, False), ("spec", False), (None, False)]


@SETTINGS
@given(
    keys=st.sets(st.sampled_from(["episode", "suite_seed", "index", "bogus"]), max_size=3),
    seed=st.one_of(st.integers(0, 10**6), st.integers(-5, -1), st.floats(0, 5), st.text(max_size=2)),
    index=st.one_of(st.integers(0, 50), st.integers(-5, -1), st.floats(0, 5), st.none()),
    which=st.integers(0, 5),
)
def test_reset_options(gym_env, keys, seed, index, which):
    episode, episode_ok = _episodes(gym_env)[which]
    values = {"episode": episode, "suite_seed": seed, "index": index, "bogus": 1}
    options = {k: values[k] for k in keys}
    valid = (
        "bogus" not in keys
        and not ("episode" in keys and ({"suite_seed", "index"} & keys))
        and not ("index" in keys and "suite_seed" not in keys)
        and ("suite_seed" not in keys or (whole(seed) and seed >= 0))
        and ("index" not in keys or (whole(index) and index >= 0))
        and ("episode" not in keys or episode_ok)
    )
    names = sorted(keys - {"bogus"}) + ["options", "episode", "start", "goal", "suite_seed", "index"]
    try:
        gym_env.reset(options=options)
    except (ValueError, TypeError) as err:
        assert not valid, f"valid options {options} refused: {err}"
        assert any(n in str(err) for n in names), err
    else:
        assert valid, f"invalid options {options} accepted"


# --- filter configs ---------------------------------------------------------------------------

POSITIVE = ("safe_distance", "gamma", "horizon")
NON_NEGATIVE = ("lookahead", "drift_margin", "region_margin")


def filter_valid(field: str, value) -> bool:
    if field in POSITIVE:
        return real(value) and value > 0
    if field in NON_NEGATIVE:
        return real(value) and value >= 0
    if field == "lookahead_keepout":
        return value is None or (real(value) and value >= 0)
    if field == "sectors":
        return whole(value) and value >= 1
    if field == "weights":
        return isinstance(value, (list, tuple)) and len(value) == 2 and all(real(v) and v > 0 for v in value)
    raise AssertionError(field)


@settings(max_examples=80, deadline=None)
@given(
    field=st.sampled_from([*POSITIVE, *NON_NEGATIVE, "lookahead_keepout", "sectors", "weights"]),
    value=ANY,
)
def test_filter_configs(field, value):
    base = PRESETS["turtlebot3"]().filter
    outcome(lambda: dataclasses.replace(base, **{field: value}), filter_valid(field, value), field)
    assert isinstance(base, FilterConfig)


# --- policy metadata --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def policy_blob(tmp_path_factory):
    path = tmp_path_factory.mktemp("policy") / "p.pt"
    meta = {"obs_dim": 20, "act_dim": 2, "hidden": [8], "activation": "tanh", "clip_obs": 5.0, "obs_epsilon": 1e-8}
    meta.update(action_low=[0.0, -2.84], action_high=[0.22, 2.84], task="turtlebot3/goal")
    save_policy(path, build_actor(20, 2, [8], "tanh"), meta, np.zeros(20), np.ones(20))
    return torch.load(path, weights_only=True)


def metadata_valid(field: str, value) -> bool:
    if field == "obs_dim":
        return whole(value) and value == 20  # the tensors are 20 wide
    if field == "act_dim":
        return whole(value) and value == 2
    if field == "hidden":
        return isinstance(value, list) and len(value) == 1 and whole(value[0]) and value[0] == 8
    if field == "activation":
        return value in ("tanh", "relu")
    if field == "clip_obs":
        return real(value) and value > 0
    if field == "obs_epsilon":
        return real(value) and 0 <= value <= 1
    if field in ("action_low", "action_high"):
        bounds = {"action_low": [0.0, -2.84], "action_high": [0.22, 2.84], field: value}
        ok = all(
            isinstance(b, list) and len(b) == 2 and all(real(v) for v in b)
            for b in (bounds["action_low"], bounds["action_high"])
        )
        return ok and all(lo <= hi for lo, hi in zip(bounds["action_low"], bounds["action_high"], strict=True))
    raise AssertionError(field)


@settings(max_examples=80, deadline=None)
@given(
    field=st.sampled_from(
        ["obs_dim", "act_dim", "hidden", "activation", "clip_obs", "obs_epsilon", "action_low", "action_high"]
    ),
    value=st.one_of(
        ANY,
        st.sampled_from(["tanh", "relu", "gelu", 20, 2, [8], [20000, 20000], [8, 8], [0.0, 3.0], [1.0, -1.0]]),
    ),
)
def test_policy_metadata(tmp_path_factory, policy_blob, field, value):
    metadata = json.loads(policy_blob["metadata"])
    if isinstance(value, float) and not math.isfinite(value):
        metadata[field] = value  # JSON of NaN/inf: Python writes it, a forger could too
    else:
        metadata[field] = value if not isinstance(value, complex) else str(value)
        value = metadata[field]
    text = json.dumps(metadata, sort_keys=True)
    tensors = {k: v.clone() for k, v in policy_blob["tensors"].items()}
    path = tmp_path_factory.mktemp("forged") / "f.pt"
    torch.save({"metadata": text, "tensors": tensors, "sha256": _digest(text, tensors)}, path)
    try:
        load_policy(path)
    except PolicyFileError as err:
        assert not metadata_valid(field, value), f"valid {field}={value!r} refused: {err}"
        assert field in str(err) or "tensor" in str(err), err
    else:
        assert metadata_valid(field, value), f"invalid {field}={value!r} accepted"
