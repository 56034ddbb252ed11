"""Safety properties written by hand, as the paper writes them: a situation and an unsafe action.

The automatic properties (safety/properties.py) are built around each unsafe training pair. The
paper's are written by analysing the neighbourhood of a pair: "an obstacle within 0.3 m in
front, and the policy still drives forward faster than 0.1 m/s". A property file says that in
the policy's own inputs (JSON, format ``safenav-properties-1``)::

    {"format": "safenav-properties-1",
     "robot": "turtlebot3",
     "properties": [
       {"name": "wall ahead, still driving on",
        "inputs": {"ranges[14]": [0.12, 0.3], "ranges[0:2]": [0.12, 0.3]},
        "unsafe": ["v > 0.1"]}
     ]}

* ``inputs``: intervals ``[low, high]`` (or one number: the input fixed) of named inputs —
  ``ranges`` (every sector), ``ranges[i]``, ``ranges[i:j]`` (sectors i to j − 1, as a Python
  slice), the odometry by its task's names (TurtleBot3 ``x``, ``y``, ``yaw``; the boat ``x``,
  ``y``, ``z``, ``roll``, ``pitch``, ``yaw``), ``goal_distance`` and ``goal_bearing``. An input
  not named spans what the policy can see: the task's bounds where they are finite (the lidar's
  range limits, angles), else the policy's own observation statistics, its mean ± 3 standard
  deviations (positions over the training scene, the goal's distance);
* ``unsafe``: every condition must hold for the action to be unsafe, each a linear inequality in
  the action's ``v`` (m/s) and ``omega`` (rad/s): ``"v > 0.1"``, ``"omega < -0.5"``,
  ``"0.5 * v - omega >= 0.2"``;
* ``sector`` (optional): the sector whose return the property is about — where the filter's
  unsafe regions widen the keep-out when a situation matches (safety/unsafe_regions.py); by
  default the constrained sector with the nearest upper bound.

:func:`load_properties` reads a file for a policy and returns :class:`~safenav.safety.
enumeration.Property` objects for ``safenav enumerate POLICY --properties FILE``; the
enumeration, the regions and the areas then follow as for the automatic ones. Examples for both
robots ship in ``safety/property_examples/``.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np

from safenav.safety.enumeration import Property

FORMAT = "safenav-properties-1"
OUTPUTS = ("v", "omega")
EXAMPLES = Path(__file__).resolve().parent / "property_examples"

_TERM = re.compile(r"\s*([+-]?)\s*(?:(\d+(?:\.\d*)?|\.\d+)\s*\*?\s*)?(v|omega)\s*")
_CONDITION = re.compile(r"^(.*?)(>=|<=|>|<)\s*([+-]?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][+-]?\d+)?)\s*$")


def input_names(sectors: int, odometry: tuple[str, ...]) -> list[str]:
    """The flat observation's inputs by name: ``ranges[0]`` … , the odometry, the goal."""
    return [f"ranges[{i}]" for i in range(sectors)] + list(odometry) + ["goal_distance", "goal_bearing"]


def parse_condition(text: str) -> tuple[np.ndarray, float]:
    """``"0.5 * v - omega > 0.2"`` as the row ``(a, b)`` of ``a · [v, omega] > b``."""
    match = _CONDITION.match(str(text))
    if not match:
        raise ValueError(f"unsafe condition {text!r}: expected '<linear in v, omega> > <number>' (or >=, <, <=)")
    expr, op, number = match.groups()
    a, pos = np.zeros(2), 0
    expr = expr.strip()
    while pos < len(expr):
        term = _TERM.match(expr, pos)
        if not term or term.end() == pos or (pos and not term.group(1)):
            raise ValueError(f"unsafe condition {text!r}: cannot read {expr[pos:]!r} (terms like 'v', '-0.5 * omega')")
        sign = -1.0 if term.group(1) == "-" else 1.0
        a[OUTPUTS.index(term.group(3))] += sign * (float(term.group(2)) if term.group(2) else 1.0)
        pos = term.end()
    if not np.any(a):
        raise ValueError(f"unsafe condition {text!r}: it names neither v nor omega")
    b = float(number)
    return (a, b) if op in (">", ">=") else (-a, -b)


def _indices(name: str, names: list[str], sectors: int) -> list[int]:
    if name == "ranges":
        return list(range(sectors))
    sliced = re.fullmatch(r"ranges\[(\d+):(\d+)\]", name)
    if sliced:
        start, stop = int(sliced.group(1)), int(sliced.group(2))
        if not 0 <= start < stop <= sectors:
            raise ValueError(f"input {name!r}: sectors run 0 to {sectors - 1}")
        return list(range(start, stop))
    if name not in names:
        raise ValueError(f"unknown input {name!r}; inputs are ranges, ranges[i], ranges[i:j] (i < j <= {sectors}), "
                         f"{', '.join(names[sectors:])}")  # fmt: skip
    return [names.index(name)]


def properties_from_record(
    record: dict,
    sectors: int,
    odometry: tuple[str, ...],
    low: np.ndarray,
    high: np.ndarray,
    source: str = "",
) -> list[Property]:
    """Properties from a parsed file; ``low``/``high``: each input's default span (finite)."""
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        raise ValueError(f"{source or 'property file'}: not a {FORMAT} file (its 'format' must say so)")
    entries = record.get("properties")
    if not isinstance(entries, list) or not entries:
        raise ValueError(f"{source}: 'properties' must be a non-empty list")
    names = input_names(sectors, odometry)
    default_low, default_high = np.asarray(low, float), np.asarray(high, float)
    props = []
    for k, entry in enumerate(entries):
        label = f"{source}: property {k}" + (f" ({entry.get('name')!r})" if isinstance(entry, dict) else "")
        if not isinstance(entry, dict) or not entry.get("unsafe"):
            raise ValueError(f"{label}: needs 'unsafe', a list of conditions on v and omega")
        box_low, box_high = default_low.copy(), default_high.copy()
        narrowed = np.zeros(len(names), dtype=bool)
        for name, span in dict(entry.get("inputs", {})).items():
            values = [span, span] if isinstance(span, (int, float)) else span
            try:
                lo, hi = (float(v) for v in values)
            except (TypeError, ValueError):
                raise ValueError(f"{label}: input {name!r} must be [low, high] or a number, got {span!r}") from None
            for i in _indices(name, names, sectors):
                if not (default_low[i] <= lo <= hi <= default_high[i]):
                    raise ValueError(
                        f"{label}: input {name!r} = [{lo}, {hi}] must have low <= high within what the policy "
                        f"sees, [{default_low[i]:.4g}, {default_high[i]:.4g}]"
                    )
                box_low[i], box_high[i] = lo, hi
                narrowed[i] = True
        conditions = entry["unsafe"] if isinstance(entry["unsafe"], list) else [entry["unsafe"]]
        try:
            rows = [parse_condition(c) for c in conditions]
        except ValueError as err:
            raise ValueError(f"{label}: {err}") from None
        sector = entry.get("sector")
        ranged = np.flatnonzero(narrowed[:sectors])
        if sector is None:
            if not len(ranged):
                raise ValueError(f"{label}: no range sector is constrained; name the 'sector' it is about")
            sector = int(ranged[np.argmin(box_high[ranged])])
        if not isinstance(sector, int) or not 0 <= sector < sectors:
            raise ValueError(f"{label}: 'sector' must be a sector index 0 to {sectors - 1}, got {sector!r}")
        name = str(entry.get("name") or f"property{k}")
        meta = {"sector": sector, "centre": (box_low + box_high) / 2, "source": source, "written": True}
        props.append(Property(box_low, box_high, np.array([r[0] for r in rows]), np.array([r[1] for r in rows]),
                              name=name, meta=meta))  # fmt: skip
    return props


def load_properties(path: str | Path, policy) -> list[Property]:
    """The properties of the file at ``path`` for ``policy`` (a loaded policy file: its task
    names the robot's inputs and bounds, its observation statistics the default spans)."""
    from safenav import tasks
    from safenav.safety.presets import config_for_task

    path = Path(path)
    try:
        record = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"{path}: cannot read a property file ({err})") from None
    task = str(policy.metadata.get("task", ""))
    domain, _, name = task.partition("/")
    robot = record.get("robot") if isinstance(record, dict) else None
    if robot is not None and robot != domain:
        raise ValueError(f"{path}: written for {robot!r}, the policy drives {domain!r}")
    scene = policy.metadata.get("scene")
    env = tasks.load(domain, name, task_kwargs={"scene": scene} if scene else None)
    low, high = env.task.observation_bounds(env.physics)
    mean = np.asarray(policy.obs_mean, float)
    spread = 3.0 * np.sqrt(np.asarray(policy.obs_var, float))
    low = np.where(np.isfinite(low), low, np.maximum(low, mean - spread))
    high = np.where(np.isfinite(high), high, np.minimum(high, mean + spread))
    config = config_for_task(task).filter
    return properties_from_record(record, config.sectors, env.task.odometry_names, low, high, str(path))
