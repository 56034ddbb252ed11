"""Properties written by hand (safety/property_files.py): the format, its errors, the shipped
examples, and `safenav enumerate --properties` end to end."""

from __future__ import annotations

import json

import numpy as np
import pytest

from safenav.agents.policy_file import load_policy
from safenav.safety.enumeration import EnumerationConfig, Network, enumerate_unsafe
from safenav.safety.property_files import EXAMPLES, FORMAT, load_properties, parse_condition, properties_from_record

TB3 = ("x", "y", "yaw")
LOW = np.array([0.12] * 15 + [-2.0, -2.0, -np.pi, 0.0, -np.pi])
HIGH = np.array([3.5] * 15 + [2.0, 2.0, np.pi, 5.0, np.pi])


def record(**entry) -> dict:
    return {"format": FORMAT, "properties": [{"unsafe": ["v > 0.1"], **entry}]}


@pytest.mark.parametrize(
    ("text", "a", "b"),
    [
        ("v > 0.1", [1, 0], 0.1),
        ("omega < -0.5", [0, -1], 0.5),
        ("0.5 * v - omega >= 0.2", [0.5, -1], 0.2),
        ("-v + 2omega <= 1e-1", [1, -2], -0.1),
        ("  omega+v>0  ", [1, 1], 0.0),
    ],
)
def test_conditions_read_as_rows_of_a_dot_action_above_b(text, a, b):
    row, bound = parse_condition(text)
    np.testing.assert_allclose(row, a)
    assert bound == pytest.approx(b)


@pytest.mark.parametrize("text", ["v", "v > fast", "speed > 0.1", "v omega > 0", "0.5 > 0.1", "v >> 1"])
def test_unreadable_conditions_are_refused_naming_them(text):
    with pytest.raises(ValueError, match="unsafe condition"):
        parse_condition(text)


def test_inputs_narrow_the_box_and_the_rest_spans_what_the_policy_sees():
    (prop,) = properties_from_record(
        record(name="ahead", inputs={"ranges[14]": [0.12, 0.3], "ranges[0:2]": [0.12, 0.25], "goal_bearing": 0.5}),
        15, TB3, LOW, HIGH,
    )  # fmt: skip
    assert prop.name == "ahead" and prop.low.shape == (20,)
    np.testing.assert_allclose(prop.high[[14, 0, 1]], [0.3, 0.25, 0.25])
    np.testing.assert_allclose(prop.low[2:14], 0.12)
    np.testing.assert_allclose(prop.high[2:14], 3.5)
    assert prop.low[-1] == prop.high[-1] == 0.5  # a number fixes the input
    assert prop.meta["sector"] == 0  # the constrained sector with the nearest upper bound
    np.testing.assert_allclose(prop.A, [[1.0, 0.0]])
    np.testing.assert_allclose(prop.b, [0.1])
    np.testing.assert_allclose(prop.meta["centre"], (prop.low + prop.high) / 2)


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        ({"format": "other"}, "not a safenav-properties-1"),
        ({"format": FORMAT, "properties": []}, "non-empty list"),
        (record(inputs={"speed": [0, 1]}), "unknown input 'speed'.*goal_distance"),
        (record(inputs={"ranges[3]": [0.05, 0.3]}), r"within what the policy sees, \[0.12, 3.5\]"),
        (record(inputs={"ranges[3]": [0.3, 0.2]}), "low <= high"),
        (record(inputs={"ranges[3:16]": [0.2, 0.3]}), "sectors run 0 to 14"),
        (record(inputs={"x": "near"}), r"must be \[low, high\] or a number"),
        (record(inputs={"x": [0, 1]}), "name the 'sector'"),
        (record(inputs={"ranges[3]": [0.2, 0.3]}, sector=15), "sector index 0 to 14"),
        (record(inputs={"ranges[3]": [0.2, 0.3]}, unsafe=["v > quick"]), "property 0.*unsafe condition"),
        ({"format": FORMAT, "properties": [{"inputs": {}}]}, "needs 'unsafe'"),
    ],
)
def test_bad_files_are_refused_naming_what_is_wrong(bad, message):
    with pytest.raises(ValueError, match=message):
        properties_from_record(bad, 15, TB3, LOW, HIGH, "file.json")


@pytest.mark.parametrize("robot", ["turtlebot3", "aquatic_drone"])
def test_the_shipped_examples_load_for_the_zoo_s_policies_and_enumerate(robot):
    policy = load_policy(f"zoo:{robot}/ppo/seed0")
    props = load_properties(EXAMPLES / f"{robot}.json", policy)
    assert len(props) == 3 and all(np.all(np.isfinite(p.low)) and np.all(np.isfinite(p.high)) for p in props)
    net = Network.from_policy(policy)
    result = enumerate_unsafe(net, props[0], EnumerationConfig(max_boxes=300, samples=500))
    assert result.boxes_examined > 1
    rng = np.random.default_rng(0)
    for lo, hi in zip(result.unsafe_low[:20], result.unsafe_high[:20], strict=True):
        actions = net(lo + (hi - lo) * rng.random((200, len(lo))))
        assert np.mean(props[0].margin(actions) > 0) > 0.9  # where it says unsafe, the action is
    with pytest.raises(ValueError, match="written for"):
        other = "aquatic_drone" if robot == "turtlebot3" else "turtlebot3"
        load_properties(EXAMPLES / f"{other}.json", policy)


def test_safenav_enumerate_takes_a_property_file(tmp_path):
    from safenav.cli import main
    from safenav.safety.unsafe_areas import AreaMap

    path = tmp_path / "mine.json"
    path.write_text(json.dumps(record(name="wall ahead", inputs={"ranges[0]": [0.12, 0.3]})))
    argv = ["enumerate", "zoo:turtlebot3/ppo/seed0", "--properties", str(path), "--out", str(tmp_path / "enum")]
    assert main([*argv, "--time-budget", "1", "--workers", "1", "--quiet"]) == 0
    area_map = AreaMap.load(tmp_path / "enum" / "areas.json")
    (row,) = area_map.provenance["per_property"]
    assert row["property"] == "wall ahead" and row["sector"] == 0 and area_map.provenance["properties_file"]
    assert area_map.translation == "regions"
    path.write_text(json.dumps(record(inputs={"ranges[0]": [0.0, 0.3]})))
    assert main([*argv, "--quiet"]) == 2  # a clear error, no output
