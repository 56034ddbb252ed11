"""Add unsafe regions to zoo area files from their enumeration runs' boxes (no re-enumeration).

Equivalent to the enumerate stage of `safenav zoo` since format 2 for the default (unsafe-set)
reading: boxes.npz holds every unsafe box of each property, per_property its unsafe share and
sector, the property's name its pair's row in the entry's pairs file.
"""
import json
import sys
from pathlib import Path

import numpy as np

from safenav.agents.policy_file import ZOO
from safenav.safety.presets import config_for_task
from safenav.safety.unsafe_areas import AreaMap, AreaRules
from safenav.safety.unsafe_regions import regions_from_boxes

runs, names = Path(sys.argv[1]), sys.argv[2:]
for name in names:
    path = ZOO / f"{name}.areas.json"
    old = AreaMap.load(path)
    prov = old.provenance
    rules = AreaRules(**prov["rules"])
    assert not rules.include_undecided and prov["enumeration"].get("reading", "unsafe") == "unsafe"
    fc = config_for_task(prov["task"])
    near = fc.horizon / 2
    pairs = np.load(ZOO / f"{name}.pairs.npz")["obs"].astype(np.float64)
    boxes = np.load(runs / name / "boxes.npz")
    obs, sectors, chosen = [], [], []
    for k, p in enumerate(prov["per_property"]):
        if p["unsafe_fraction"] < rules.min_fraction:
            continue
        sel = boxes["property"] == k
        if not sel.any():
            continue
        obs.append(pairs[int(p["property"][4:])])
        sectors.append(p["sector"])
        chosen.append((boxes["low"][sel], boxes["high"][sel]))
    regions = regions_from_boxes(obs, sectors, chosen, fc.odometry_size, near)
    prov = {**prov, "near_range": near, "regions_from": "boxes.npz of the enumeration run (runs/add_regions.py)"}
    AreaMap(old.areas, prov, regions).save(path)
    print(name, len(regions), "regions", regions.boxes, "boxes")
