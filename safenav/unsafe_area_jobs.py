"""From a trained policy and its run's unsafe pairs to an unsafe-area file, as parallel jobs.

The pipeline of the paper's offline step: unsafe (observation, action) pairs logged in
training → one approach property per representative pair (safety/properties.py) → ε-ProVe
enumeration of each property on the policy network (safety/enumeration.py, one job per
property, local processes or Ray) → the unsafe boxes projected on the workspace and merged
into areas (safety/unsafe_areas.py) and kept over the policy's situation inputs as unsafe
regions, which the filter applies (safety/unsafe_regions.py). Writes ``areas.json`` (regions,
areas and provenance, per-property figures), ``boxes.npz`` (every unsafe box, with the index of
its property) and ``areas.png`` (the unsafe pairs, the boxes' positions and the areas over the
map of the policy's training scene).
"""

from __future__ import annotations

import time
from dataclasses import asdict
from pathlib import Path

import numpy as np

from safenav.eval.jobs import completed
from safenav.eval.progress import Progress

#: seconds per property that ``safenav enumerate`` and the zoo give the enumeration by default
DEFAULT_TIME_BUDGET = 10.0


def _enumerate_job(network, prop, config):
    from safenav.safety.enumeration import enumerate_unsafe

    return enumerate_unsafe(network, prop, config)


def range_limits(metadata: dict) -> tuple[float, float]:
    """The lidar's range limits (m) of the task a policy file was trained on, read off the task."""
    from safenav import tasks

    domain, _, task = str(metadata.get("task", "")).partition("/")
    kwargs = {"scene": metadata["scene"]} if metadata.get("scene") else {}
    env = tasks.load(domain, task, task_kwargs=kwargs)
    low, high = env.task.observation_bounds(env.physics)
    return float(low[0]), float(high[0])


def enumerate_policy(
    policy: str | Path,
    pairs: str | Path | None,
    out: str | Path,
    *,
    hood=None,
    config=None,
    rules=None,
    cell: float = 0.25,
    max_properties: int | None = 100,
    workers: int = 1,
    executor: str = "local",
    ray_address: str | None = None,
    progress: bool = True,
    translation: str = "regions",
    properties: str | Path | None = None,
):
    """Enumerate the unsafe regions of ``policy`` around ``pairs``; write and return the AreaMap
    (``translation``: what the filter applies, the regions or the areas). ``properties``: a file
    of properties written by hand (safety/property_files.py), enumerated instead of the pairs'
    automatic ones (``pairs`` may then be None)."""
    from safenav.agents.policy_file import load_policy, resolve_policy_path
    from safenav.eval.harness import _context, _worker_init
    from safenav.safety.enumeration import EnumerationConfig, Network
    from safenav.safety.presets import config_for_task
    from safenav.safety.properties import Neighbourhood, properties_from_pairs
    from safenav.safety.unsafe_areas import TRANSLATIONS, AreaMap, AreaRules, areas_from_results, regions_from_results
    from safenav.tasks.provenance import file_sha256, git_commit, version

    if translation not in TRANSLATIONS:  # before the enumeration's minutes, not after
        raise ValueError(f"translation must be one of {TRANSLATIONS}, got {translation!r}")
    hood, rules = hood or Neighbourhood(), rules or AreaRules()
    config = config or EnumerationConfig(time_budget=DEFAULT_TIME_BUDGET)
    loaded = load_policy(policy)
    task = loaded.metadata.get("task", "")
    filter_config = config_for_task(task).filter
    network = Network.from_policy(loaded)
    observations = np.zeros((0, network.input_dim))
    if pairs is not None:
        pairs = Path(pairs)
        try:
            with np.load(pairs) as data:
                observations = np.asarray(data["obs"], dtype=np.float64)
        except (OSError, KeyError, ValueError) as err:
            raise ValueError(f"{pairs}: not an unsafe_pairs.npz written by training ({err})") from None
        if observations.ndim != 2 or observations.shape[1] != network.input_dim:
            raise ValueError(
                f"{pairs}: observations of shape {observations.shape}, the policy reads {network.input_dim}"
            )
    if properties is not None:
        from safenav.safety.property_files import load_properties

        props = load_properties(properties, loaded)
    elif pairs is None:
        raise ValueError("enumerate_policy needs the unsafe pairs or a property file")
    else:
        props = properties_from_pairs(
            observations, filter_config, range_limits(loaded.metadata), hood, cell, max_properties
        )
        if not props:
            raise ValueError(f"{pairs}: no finite unsafe pair to build a property from")
    line = Progress(len(props), "properties", enabled=progress)
    results = [None] * len(props)
    done = 0
    in_process = executor == "local" and workers <= 1
    for index, result in completed(
        _enumerate_job,
        [(network, prop, config) for prop in props],
        executor=executor,
        workers=workers,
        in_process=in_process,
        context=None if in_process or executor != "local" else _context(),
        initializer=_worker_init,
        ray_address=ray_address,
    ):
        results[index] = result
        done += 1
        line.update(done)
    line.close()
    s = filter_config.sectors
    areas = areas_from_results(results, s, s + 1, rules)
    near_range = rules.near_range if rules.near_range is not None else filter_config.horizon / 2
    # a written property's situation is its box's centre (the sectors it keeps near, the rest far)
    pair_obs = [r.prop.meta.get("centre", None) for r in results]
    pair_obs = [observations[r.prop.meta["pair"]] if c is None else c for r, c in zip(results, pair_obs, strict=True)]
    regions = regions_from_results(results, pair_obs, filter_config.odometry_size, near_range, rules)
    out = Path(out)
    provenance = {
        "policy": str(resolve_policy_path(policy)),
        "policy_sha256": loaded.sha256,
        "task": task,
        "scene": loaded.metadata.get("scene"),
        "pairs": None if pairs is None else str(pairs),
        "pairs_sha256": None if pairs is None else file_sha256(pairs),
        "pairs_total": int(len(observations)),
        "properties_file": None if properties is None else str(properties),
        "properties_sha256": None if properties is None else file_sha256(Path(properties)),
        "properties": len(props),
        "cell": cell,
        "neighbourhood": asdict(hood),
        "enumeration": asdict(config),
        "rules": asdict(rules),
        "near_range": near_range,
        "seconds": time.monotonic() - line.start_time,
        "safenav": version(),
        "commit": git_commit(),
        "per_property": [{**r.summary(), **_json_meta(r.prop.meta)} for r in results],
    }
    area_map = AreaMap(areas, provenance, regions, translation)
    area_map.save(out / "areas.json")
    index = np.concatenate([np.full(len(r.unsafe_low), k) for k, r in enumerate(results)]).astype(int)
    low = np.concatenate([r.unsafe_low for r in results])
    high = np.concatenate([r.unsafe_high for r in results])
    np.savez_compressed(out / "boxes.npz", low=low, high=high, proven=np.concatenate([r.proven for r in results]),
                        property=index)  # fmt: skip
    _plot(task, loaded.metadata.get("scene"), low, high, areas, observations[:, [s, s + 1]], out / "areas.png")
    return area_map


def _json_meta(meta: dict) -> dict:
    """A property's meta as JSON values (a written property's box centre is an array)."""
    return {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in meta.items()}


def _plot(task: str, scene_name: str | None, low, high, areas, pairs_xy, path: Path) -> None:
    """``areas.png``: the results over the map of the scene the policy was trained on."""
    from safenav import tasks
    from safenav.eval.plots import plot_unsafe_areas
    from safenav.safety.presets import config_for_task

    domain, _, name = task.partition("/")
    env = tasks.load(domain, name, task_kwargs={"scene": scene_name} if scene_name else None)
    scene = env.task.scene
    title = f"{task} on {scene.name}: {len(low)} unsafe boxes, {len(areas)} areas"
    s = config_for_task(task).filter.sectors
    plot_unsafe_areas(scene, low, high, areas, pairs_xy, path, title, s, s + 1)
