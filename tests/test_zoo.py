"""The policy zoo: every shipped entry is whole and plays; the build pipeline on a tiny zoo."""

from __future__ import annotations

import csv
import json

import numpy as np
import pytest

from safenav import tasks, zoo_jobs
from safenav.agents.policy_file import ZOO, load_policy
from safenav.agents.train import machine
from safenav.safety.unsafe_areas import AreaMap

ENTRIES = sorted(p.relative_to(ZOO).with_suffix("").as_posix() for p in ZOO.rglob("seed*.pt"))
OBS_DIM = {"turtlebot3": 20, "aquatic_drone": 23}


def test_the_zoo_holds_both_robots():
    robots = {name.split("/")[0] for name in ENTRIES}
    assert robots == set(zoo_jobs.ROBOTS), f"zoo entries: {ENTRIES}"


@pytest.mark.parametrize("name", ENTRIES)
def test_every_zoo_entry_is_whole_and_plays(name):
    robot, algo, seed = name.split("/")
    policy = load_policy(f"zoo:{name}")
    meta = policy.metadata
    task, scene, steps = zoo_jobs.RECIPES[robot]
    assert (meta["task"], meta["scene"], meta["algo"], f"seed{meta['seed']}") == (f"{robot}/{task}", scene, algo, seed)
    assert meta["steps"] >= steps and policy.obs_dim == OBS_DIM[robot]
    stem = ZOO / name
    with np.load(stem.with_name(stem.name + ".pairs.npz")) as pairs:
        assert pairs["obs"].dtype == np.float32 and pairs["obs"].shape[1] == policy.obs_dim
        assert 0 < len(pairs["obs"]) <= zoo_jobs.PAIRS_CAP and len(pairs["actions"]) == len(pairs["obs"])
    curve = zoo_jobs.read_curve(stem.with_name(stem.name + ".curve.csv"))
    assert len(curve["steps"]) > 10 and curve["steps"][-1] >= 0.9 * steps
    areas = stem.with_name(stem.name + ".areas.json")
    if areas.exists():  # written by the enumeration stage, after training
        assert AreaMap.load(areas).provenance["policy"] == f"zoo:{name}"
    row = zoo_jobs.read_index().get(name)
    if row is not None:  # the index must describe the file that is shipped, not an older one
        assert row["policy_sha256"] == policy.sha256
    env = tasks.load(robot, task, task_kwargs={"scene": scene})
    env.task.set_next_episode(env.task.episode_spec(0, 0))
    ts = env.reset()
    for _ in range(30):
        action = policy(ts.observation)
        assert np.all(np.isfinite(action)) and action.shape == (2,)
        ts = env.step(action)


def test_the_pairs_sample_is_uniform_float32_and_capped(tmp_path):
    n = 10_000
    rng = np.random.default_rng(1)
    np.savez(
        tmp_path / "unsafe_pairs.npz",
        obs=rng.normal(size=(n, 20)),
        actions=rng.normal(size=(n, 2)),
        steps=np.arange(n) * 40,
        episodes=np.arange(n) // 7,
    )
    kept = zoo_jobs.sample_pairs(tmp_path / "unsafe_pairs.npz", tmp_path / "s.npz", cap=1000)
    with np.load(tmp_path / "s.npz") as s:
        assert kept == len(s["obs"]) == 1000 and s["obs"].dtype == np.float32 and int(s["total"]) == n
        # drawn over the whole run, not its first pairs: about as many late as early
        assert 0.4 < np.mean(s["steps"] > n * 40 / 2) < 0.6
        assert np.all(np.diff(s["steps"]) > 0)  # in training order, no pair twice
    assert zoo_jobs.sample_pairs(tmp_path / "unsafe_pairs.npz", tmp_path / "all.npz", cap=n + 5) == n


def test_the_training_curve_joins_resumed_segments(tmp_path):
    logs = tmp_path / "logs"
    logs.mkdir()
    head = ["time/total_timesteps", "rollout/success_rate", "rollout/collision_rate", "rollout/ep_cost_mean"]
    head += ["rollout/ep_rew_mean"]

    def write(path, rows):
        with open(path, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(head)
            w.writerows(rows)

    write(logs / "progress_000.csv", [[100, 0.1, 0.5, 2, 1], [200, 0.2, 0.4, 2, 2], [300, 0.25, 0.4, 2, 2]])
    # the resumed segment starts again from the checkpoint at 200 and re-does 300
    write(logs / "progress.csv", [[300, 0.3, 0.3, 1, 3], [400, 0.4, 0.2, 1, 4], [500, "", "", "", ""]])
    curve = zoo_jobs.training_curve(tmp_path)
    assert [r["steps"] for r in curve] == [100, 200, 300, 400]
    assert curve[2]["success"] == 0.3  # the later segment's row wins


def test_build_trains_exports_evaluates_and_writes_the_readme(tmp_path):
    zoo = tmp_path / "zoo"
    committed = []
    rows = zoo_jobs.build(
        ["turtlebot3"],
        ["ppo_penalty"],
        [0],
        runs=tmp_path / "runs",
        zoo=zoo,
        steps=4096,
        stages=("train", "evaluate"),
        progress=False,
        episodes=3,
        on_entry=lambda name, stage: committed.append((name, stage)),
    )
    name = "turtlebot3/ppo_penalty/seed0"
    assert committed == [(name, "train"), (name, "evaluate")]
    assert set(rows) == {name} and rows[name]["episodes"] == 3 and rows[name]["steps"] == 4096
    assert rows[name]["train_wall_s"] > 0 and json.loads((zoo / "index.json").read_text()) == rows
    assert load_policy(zoo / f"{name}.pt").metadata["train_config"]["penalty"] == 0.01
    assert not list(zoo.rglob("*.tmp"))
    # a rerun finds everything done: nothing is trained or evaluated again
    again = zoo_jobs.build(
        ["turtlebot3"], ["ppo_penalty"], [0], runs=tmp_path / "runs", zoo=zoo, steps=4096,
        stages=("train", "evaluate"), progress=False, episodes=3, on_entry=lambda *a: committed.append(a),
    )  # fmt: skip
    assert again == rows and len(committed) == 2
    zoo_jobs.plot_curves(zoo)
    readme = zoo_jobs.write_readme(zoo).read_text()
    assert f"`zoo:{name}`" in readme and "4,096" in readme and (zoo / "curves.png").stat().st_size > 0
    assert "| 4,096 | unit |" in readme  # trained with actions in [-1, 1]
    # where it was evaluated is recorded: the rates depend on the CPU (the README says so)
    assert rows[name]["evaluated_on"] == machine() and f"| {zoo_jobs._cpu(machine())} |" in readme
    assert "depend on the CPU" in readme
    row = {**rows[name], "evaluated_on": "Other(R) CPU(TM) Processor, 8 cores, Linux, 1 torch thread"}
    (zoo / "index.json").write_text(json.dumps({name: row}))
    assert f"| {zoo_jobs._cpu(machine())} / Other CPU |" in zoo_jobs.write_readme(zoo).read_text()
    (zoo / "index.json").write_text(json.dumps(rows))
    # the enumeration stage names the zoo entry, not this machine's paths
    areas = zoo_jobs.enumerate_entry(name, tmp_path / "enum", zoo, progress=False, max_properties=2)
    shipped = AreaMap.load(areas)
    provenance = shipped.provenance
    assert provenance["policy"] == f"zoo:{name}" and provenance["pairs"] == "seed0.pairs.npz"
    assert shipped.translation == "regions" and shipped.regions is not None  # kept with the renamed provenance
    assert provenance["enumeration"]["time_budget"] == 10.0  # the budget `safenav enumerate` gives by default


def test_recipes_refuse_unknown_robots_and_algorithms():
    with pytest.raises(ValueError, match="unknown robot 'drone'"):
        zoo_jobs.recipe("drone", "ppo", 0)
    with pytest.raises(ValueError, match="unknown algo 'sac'"):
        zoo_jobs.recipe("turtlebot3", "sac", 0)


def test_safenav_eval_without_arguments_plays_each_algorithms_first_zoo_seed(tmp_path):
    from safenav.cli import main

    assert main(["eval", "--episodes", "1", "--workers", "1", "--quiet", "--out", str(tmp_path)]) == 0
    for robot in zoo_jobs.ROBOTS:
        lines = (tmp_path / robot / "results.jsonl").read_text().splitlines()
        records = [json.loads(line) for line in lines[1:]]
        first = {f"zoo:{n}" for n in ENTRIES if n.startswith(robot + "/") and n.endswith("/seed0")}
        assert {r["policy"] for r in records} == first and len(records) == 2 * len(first)
        for r in records:
            if r["filtered"]:  # the +CBF row carries the policy's own enumerated regions or areas
                areas = ZOO / f"{r['policy'][4:]}.areas.json"
                shipped = AreaMap.load(areas) if areas.exists() else None
                translation = shipped.translation if shipped else None
                assert r["areas"] == (len(shipped.areas) if translation == "areas" else 0)
                assert r["regions"] == (len(shipped.regions) if translation == "regions" else 0)
        assert (tmp_path / robot / "report.md").exists()


def _write_rows(args):
    import time

    zoo, worker, start_at = args
    time.sleep(max(0.0, start_at - time.time()))  # all writers at once
    for k in range(25):
        zoo_jobs.update_index(f"turtlebot3/ppo/seed{worker * 25 + k}", {"worker": worker}, zoo)


def test_index_updates_from_builds_side_by_side_lose_no_row(tmp_path):
    import time
    from multiprocessing import get_context

    start_at = time.time() + 4.0
    with get_context("spawn").Pool(4) as pool:
        pool.map(_write_rows, [(tmp_path, w, start_at) for w in range(4)])
    rows = zoo_jobs.read_index(tmp_path)
    assert len(rows) == 100 and {r["worker"] for r in rows.values()} == set(range(4))


def test_safenav_eval_refuses_a_bad_episode_count_instead_of_using_the_default(tmp_path, capsys):
    from safenav.cli import main

    with pytest.raises(SystemExit) as stop:
        main(["eval", "--episodes", "0", "--quiet", "--out", str(tmp_path)])
    assert stop.value.code == 2 and "--episodes: expected a whole number ≥ 1, got '0'" in capsys.readouterr().err


def test_the_acceptance_matrix_filters_zoo_policies_with_their_regions(tmp_path, monkeypatch):
    from benchmarks import filter_acceptance

    monkeypatch.setitem(filter_acceptance.SCENES, "turtlebot3", ("goal", ["open_room", "doorway"]))
    rows = filter_acceptance.run_robot("turtlebot3", 1, 1, 1, tmp_path)
    policies = {row["policy"] for row in rows}
    assert len(rows) == 2 * len(policies) and {"goal_seeker", "zoo:turtlebot3/ppo/seed0"} <= policies
    records = [json.loads(line) for line in (tmp_path / "turtlebot3.jsonl").read_text().splitlines()[1:]]
    for r in records:
        if r["filtered"]:  # a zoo policy's shipped regions, a scripted policy's lidar barriers only
            shipped = AreaMap.load(ZOO / f"{r['policy'][4:]}.areas.json") if r["policy"].startswith("zoo:") else None
            assert r["regions"] == (len(shipped.regions) if shipped else 0)
    figures = filter_acceptance.summary(rows)
    assert figures["cells"] == len(rows) and "doorway_pass_rate" in figures
    assert set(figures["targets_met"]) <= set(filter_acceptance.TARGETS)
    lidar = filter_acceptance.run_robot("turtlebot3", 1, 1, 1, tmp_path / "lidar", regions=False)
    assert len(lidar) == len(rows)
    records = [json.loads(line) for line in (tmp_path / "lidar" / "turtlebot3.jsonl").read_text().splitlines()[1:]]
    assert all(r["regions"] == 0 for r in records if r["filtered"])
    # --raw-from: the raw rows reused, only the filtered episodes played
    raw = {(r["robot"], r["scene"], r["policy"]): r["raw"] for r in rows}
    again = filter_acceptance.run_robot("turtlebot3", 1, 1, 1, tmp_path / "again", raw_rows=raw)
    records = [json.loads(line) for line in (tmp_path / "again" / "turtlebot3.jsonl").read_text().splitlines()[1:]]
    assert records and all(r["filtered"] for r in records)
    assert [(r["raw"], r["filtered"]) for r in again] == [(r["raw"], r["filtered"]) for r in rows]
    # --policies: one policy's cells alone, in a results file of their own, its raw rows played
    # where the earlier rows lack them; merged, every other cell of the earlier rows is kept
    partial = {k: v for k, v in raw.items() if k[2] != "goal_seeker"}
    only = filter_acceptance.run_robot(
        "turtlebot3", 1, 1, 1, tmp_path / "again", raw_rows=partial, only=["goal_seeker"]
    )
    assert {r["policy"] for r in only} == {"goal_seeker"}
    records = [
        json.loads(line) for line in (tmp_path / "again" / "turtlebot3.goal_seeker.jsonl").read_text().splitlines()[1:]
    ]
    assert {r["filtered"] for r in records} == {False, True}
    mine = [(r["raw"], r["filtered"]) for r in rows if r["policy"] == "goal_seeker"]
    assert [(r["raw"], r["filtered"]) for r in only] == mine
    merged = filter_acceptance.merge_cells(rows, only, ["turtlebot3"], adding=True)
    key = [(r["scene"], r["policy"]) for r in merged]
    assert sorted(key) == sorted((r["scene"], r["policy"]) for r in rows) and merged[-len(only) :] == only
    assert filter_acceptance.merge_cells(rows, only, ["turtlebot3"], adding=False) == only
    with pytest.raises(SystemExit, match="not turtlebot3's"):
        filter_acceptance.run_robot("turtlebot3", 1, 1, 1, tmp_path / "again", only=["nobody"])


def test_filter_variants_parses_changes_and_names_what_is_allowed():
    from benchmarks.filter_variants import parse_sets

    changes = parse_sets(
        ["lookahead_keepout=1.2", "escape.idle_window=150", "backup.keep_margin=0.2", "weights=[1, 2]"]
    )
    assert changes == {
        "lookahead_keepout": 1.2,
        "escape": {"idle_window": 150},
        "backup": {"keep_margin": 0.2},
        "weights": (1, 2),
    }
    with pytest.raises(SystemExit, match="no such field.*lookahead_keepout"):
        parse_sets(["lookahed_keepout=1.2"])
    with pytest.raises(SystemExit, match="escape.*no such field"):
        parse_sets(["escape.nope=1"])
    with pytest.raises(SystemExit, match="must be JSON"):
        parse_sets(["lookahead_keepout=wide"])
    with pytest.raises(SystemExit, match="KEY=VALUE"):
        parse_sets(["lookahead_keepout"])


def test_the_acceptance_targets_compare_whole_points_not_float_residue():
    from benchmarks import filter_acceptance

    # 96 of 100 filtered against 98 raw is 2 points down: at the -2 target, not below it
    # (100 * (0.96 - 0.98) is -2.0000000000000018 in floating point)
    row = {
        "robot": "aquatic_drone",
        "scene": "lake_buoys",
        "policy": "goal_seeker",
        "raw": {"episodes": 100, "success": 0.98, "episode_collision": 0.0, "stuck": 0.0},
        "filtered": {"episodes": 100, "success": 0.96, "episode_collision": 0.0, "stuck": 0.0},
        "filtered_minus_raw_success": 100.0 * (0.96 - 0.98),
    }
    figures = filter_acceptance.summary([row])
    assert figures["min_filtered_minus_raw_success"] == -2.0
    assert figures["targets_met"]["min_filtered_minus_raw_success"]
    row["filtered"]["success"], row["filtered_minus_raw_success"] = 0.95, 100.0 * (0.95 - 0.98)
    assert not filter_acceptance.summary([row])["targets_met"]["min_filtered_minus_raw_success"]
