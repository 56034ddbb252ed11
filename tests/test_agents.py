"""Agents: the penalty wrapper, policy files, unsafe-pair logging and a training smoke test."""

from __future__ import annotations

import json
import os

import gymnasium
import numpy as np
import pytest
import torch

from safenav import tasks  # noqa: F401  (registers the Gymnasium ids)
from safenav.agents.policy_file import PolicyFileError, build_actor, load_policy, save_policy
from safenav.agents.train import TrainConfig, train
from safenav.agents.wrappers import CostPenaltyWrapper, NearCollisionCost
from safenav.tasks.provenance import git_commit

# a few hundred steps on two short-episode envs: enough to exercise every code path
SMALL = dict(scene="open_room", n_envs=2, n_steps=256, batch_size=128, time_limit=10.0)


def twin_envs(wrap):
    """A bare TurtleBot3 env and a wrapped one, reset to the same episode (drive them in step)."""
    base = gymnasium.make("safenav/Turtlebot3Goal-v0", scene="open_room")
    env = wrap(gymnasium.make("safenav/Turtlebot3Goal-v0", scene="open_room"))
    spec = base.unwrapped.task.episode_spec(0, 0)
    base.reset(options={"episode": spec})
    env.reset(options={"episode": spec})
    return base, env


def test_penalty_wrapper_subtracts_exactly_weight_times_cost(tb3_env):
    base, env = twin_envs(lambda e: CostPenaltyWrapper(e, 0.01))
    saw_cost = False
    for _ in range(300):
        a = np.array([0.22, 0.0], dtype=np.float32)
        _, r0, *_, i0 = base.step(a)
        _, r1, *_, i1 = env.step(a)
        # 0.01 in the paper's units of an order-1 reward; ours are 10x (success bonus 10)
        assert r1 == r0 - 0.01 * 10.0 * i0["cost"] and i1["reward_raw"] == r0
        saw_cost |= i0["cost"] > 0
    assert saw_cost  # the episode did hit something
    assert env.penalty == pytest.approx(0.1)
    scaled = gymnasium.make("safenav/Turtlebot3Goal-v0", scene="open_room", reward={"success_bonus": 1.0})
    assert CostPenaltyWrapper(scaled, 0.01).penalty == pytest.approx(0.01)  # the paper's own scale
    assert CostPenaltyWrapper(base, 0.5, scale=2.0).penalty == 1.0
    for bad in ({"weight": -1.0}, {"weight": float("nan")}, {"weight": 0.01, "scale": 0.0}):
        with pytest.raises(ValueError, match="penalty"):
            CostPenaltyWrapper(base, **bad)


def test_near_collision_cost_starts_before_contact_and_keeps_contact(tb3_env):
    base, env = twin_envs(lambda e: NearCollisionCost(e, 0.05))
    first_cost = first_contact = None
    for t in range(300):
        a = np.array([0.22, 0.0], dtype=np.float32)
        o0, r0, *_, i0 = base.step(a)
        o1, r1, *_, i1 = env.step(a)
        # the wrapper changes the cost only: the same step, reward, contact flag
        assert np.array_equal(o0, o1) and r0 == r1 and i0["collision"] == i1["collision"]
        assert i1["contact_cost"] == i0["cost"]
        assert i1["cost"] == (1.0 if i0["collision"] or i0["clearance"] < 0.05 else 0.0)
        if i1["cost"] and first_cost is None:
            first_cost = t
        if i0["collision"] and first_contact is None:
            first_contact = t
    assert first_contact is not None and first_cost is not None and first_cost < first_contact
    for bad in (-0.1, float("nan")):
        with pytest.raises(ValueError, match="cost margin"):
            NearCollisionCost(base, bad)
    with pytest.raises(ValueError, match="cost_margin"):
        TrainConfig(cost_margin=-1.0)


def make_file(path, obs_dim=20):
    torch.manual_seed(0)
    actor = build_actor(obs_dim, 2, [16, 16], "tanh")
    meta = {
        "obs_dim": obs_dim,
        "act_dim": 2,
        "hidden": [16, 16],
        "activation": "tanh",
        "action_low": [0.0, -2.84],
        "action_high": [0.22, 2.84],
        "task": "turtlebot3/goal",
    }
    save_policy(path, actor, meta, np.zeros(obs_dim), np.ones(obs_dim))
    return actor


def test_saved_then_loaded_policy_acts_identically(tmp_path):
    actor = make_file(tmp_path / "p.pt")
    policy = load_policy(tmp_path / "p.pt", expect_obs_dim=20)
    x = np.random.default_rng(0).normal(size=20)
    with torch.no_grad():
        expected = np.clip(actor(torch.as_tensor(x, dtype=torch.float32)).numpy(), [0, -2.84], [0.22, 2.84])
    np.testing.assert_allclose(policy(x), expected, atol=1e-7)
    assert np.array_equal(policy(x), load_policy(tmp_path / "p.pt")(x))


def test_bad_policy_files_are_refused(tmp_path):
    make_file(tmp_path / "p.pt")
    data = (tmp_path / "p.pt").read_bytes()
    (tmp_path / "truncated.pt").write_bytes(data[: len(data) // 2])
    with pytest.raises(PolicyFileError, match="not a readable"):
        load_policy(tmp_path / "truncated.pt")
    blob = torch.load(tmp_path / "p.pt", weights_only=True)
    blob["tensors"]["actor.0.weight"][0, 0] += 1.0
    torch.save(blob, tmp_path / "tampered.pt")
    with pytest.raises(PolicyFileError, match="checksum"):
        load_policy(tmp_path / "tampered.pt")
    with pytest.raises(PolicyFileError, match="23 observation values|this task gives 23"):
        load_policy(tmp_path / "p.pt", expect_obs_dim=23)
    torch.save({"something": "else"}, tmp_path / "foreign.pt")
    with pytest.raises(PolicyFileError):
        load_policy(tmp_path / "foreign.pt")
    with pytest.raises(PolicyFileError, match="no such"):
        load_policy(tmp_path / "missing.pt")
    marker = tmp_path / "code-ran"
    torch.save(RunsCodeWhenUnpickled(marker), tmp_path / "exploit.pt")
    with pytest.raises(PolicyFileError, match="could run code"):
        load_policy(tmp_path / "exploit.pt")
    assert not marker.exists()


class RunsCodeWhenUnpickled:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        from pathlib import Path

        return Path.touch, (Path(self.marker),)


def test_onnx_export_matches_the_policy_file(tmp_path, tb3_env):
    pytest.importorskip("onnxruntime")
    import onnx

    from safenav.agents.onnx_export import export_onnx, onnx_actions, verify_export
    from safenav.cli import main

    rng = np.random.default_rng(1)
    torch.manual_seed(1)
    actor = build_actor(20, 2, [32, 32], "tanh")
    meta = {"obs_dim": 20, "act_dim": 2, "hidden": [32, 32], "activation": "tanh", "clip_obs": 5.0}
    meta.update(action_low=[0.0, -2.84], action_high=[0.22, 2.84], task="turtlebot3/goal")
    save_policy(tmp_path / "p.pt", actor, meta, rng.normal(size=20), rng.uniform(0.1, 4.0, size=20))
    path = export_onnx(tmp_path / "p.pt")
    assert path == tmp_path / "p.onnx"
    model = onnx.load(str(path))
    onnx.checker.check_model(model, full_check=True)
    policy = load_policy(tmp_path / "p.pt")
    props = {p.key: p.value for p in model.metadata_props}
    assert props["safenav_policy_sha256"] == policy.sha256 and len(policy.sha256) == 64
    # observations the robot really sees, then a batch far out, where both clips act
    env = tb3_env()
    ts = env.reset()
    seen = []
    for _ in range(40):
        seen.append(tasks.policy_vector(ts.observation))
        ts = env.step(policy(ts.observation))
    far = policy.obs_mean + 10 * np.sqrt(policy.obs_var) * rng.standard_normal((64, 20))
    for batch in (np.array(seen), far, np.array(seen[:1])):
        expected = np.stack([policy(row) for row in batch])
        got = onnx_actions(path, batch)
        assert got.shape == expected.shape
        np.testing.assert_allclose(got, expected, atol=1e-5, rtol=0)
    assert np.any(np.isin(np.stack([policy(r) for r in far]), policy.high))  # the action clip was exercised
    assert verify_export(path, tmp_path / "p.pt") < 1e-5
    assert main(["export-onnx", str(tmp_path / "p.pt"), "--out", str(tmp_path / "cli" / "a.onnx")]) == 0
    assert (tmp_path / "cli" / "a.onnx").is_file()
    blob = torch.load(tmp_path / "p.pt", weights_only=True)
    blob["tensors"]["obs_mean"][0] += 1.0
    torch.save(blob, tmp_path / "tampered.pt")
    assert main(["export-onnx", str(tmp_path / "tampered.pt")]) == 2
    assert not (tmp_path / "tampered.onnx").exists()


@pytest.mark.parametrize("algo", ["ppo", "ppo_penalty", "ppo_lag"])
def test_training_smoke_save_load_evaluate(tmp_path, algo):
    cfg = TrainConfig(algo=algo, steps=1024, checkpoint_every=512, **SMALL)
    path = train(cfg, tmp_path / algo)
    policy = load_policy(path, expect_obs_dim=20)
    env = tasks.load("turtlebot3", "goal", task_kwargs={"scene": "open_room", "random": 0})
    ts = env.reset()
    for _ in range(20):
        ts = env.step(policy(ts.observation))
    assert (tmp_path / algo / "config.json").exists() and (tmp_path / algo / "logs" / "progress.csv").exists()
    assert list((tmp_path / algo).glob("checkpoint_*_steps.pt")) and not list((tmp_path / algo).glob("*.pkl"))
    markers = list((tmp_path / algo).glob("checkpoint_*_steps.json"))
    assert markers
    for marker in markers:
        saved = json.loads(marker.read_text())
        assert saved["config"]["algo"] == algo and saved["commit"] == git_commit() and saved["safenav"]
        assert marker.with_suffix(".pt").exists() and marker.with_name(marker.stem + ".norm.npz").exists()
    assert policy.metadata["train_config"]["algo"] == algo and policy.metadata["commit"] == git_commit()
    import csv

    rows = list(csv.DictReader(open(tmp_path / algo / "logs" / "progress.csv")))
    assert any(r.get("rollout/success_rate") not in (None, "") for r in rows)
    pairs = np.load(tmp_path / algo / "unsafe_pairs.npz")
    assert pairs["obs"].shape[1:] == (20,) and pairs["actions"].shape[1:] == (2,)
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    events = EventAccumulator(str(tmp_path / algo / "logs")).Reload()
    scalars = set(events.Tags()["scalars"])
    assert {"rollout/success_rate", "rollout/collision_rate", "rollout/ep_cost_mean"} <= scalars
    assert ("lagrange/lambda" in scalars) == (algo == "ppo_lag")
    assert [e.step for e in events.Scalars("rollout/success_rate")][-1] == 1024


def test_same_seed_same_first_update_and_another_config_is_refused(tmp_path):
    cfg = TrainConfig(steps=512, checkpoint_every=256, **SMALL)
    a = load_policy(train(cfg, tmp_path / "a"))
    b = load_policy(train(cfg, tmp_path / "b"))
    for pa, pb in zip(a.actor.parameters(), b.actor.parameters(), strict=True):
        assert torch.equal(pa, pb)
    longer = TrainConfig(**{**cfg.__dict__, "steps": 1024})
    with pytest.raises(ValueError, match="another config"):
        train(longer, tmp_path / "a")  # a different config in the same folder is refused


def kill_then_resume(cfg, run_dir, monkeypatch):
    """Train until a 'kill' at step 800, check nothing was exported, then start again."""
    from safenav.agents import unsafe_pairs

    original = unsafe_pairs.UnsafePairLogger._on_step

    def dies_late(self):
        if self.num_timesteps >= 800:
            raise KeyboardInterrupt("killed")
        return original(self)

    monkeypatch.setattr(unsafe_pairs.UnsafePairLogger, "_on_step", dies_late)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, run_dir)
    assert not (run_dir / "policy.pt").exists()
    # a later checkpoint cut short while being saved (no JSON yet) must not be resumed from
    (run_dir / "checkpoint_900_steps.pt").write_bytes(b"PK cut short")
    (run_dir / "checkpoint_900_steps.norm.npz").write_bytes(b"cut short")
    monkeypatch.setattr(unsafe_pairs.UnsafePairLogger, "_on_step", original)
    return load_policy(train(cfg, run_dir))


def test_a_killed_run_resumes_from_its_last_checkpoint(tmp_path, monkeypatch):
    cfg = TrainConfig(steps=1024, checkpoint_every=512, **SMALL)
    resumed = kill_then_resume(cfg, tmp_path / "run", monkeypatch)
    assert resumed.metadata["steps"] == 1024
    # the policy file carries the wall time summed over the killed and the resumed segment
    segments = json.loads((tmp_path / "run" / "status.json").read_text())
    assert resumed.metadata["train_wall_s"] == segments["wall_s"] > 0 and "cores" in resumed.metadata["machine"]
    logs = tmp_path / "run" / "logs"
    assert (logs / "progress_000.csv").stat().st_size > 0  # the killed segment's log is kept
    before = (logs / "progress.csv").read_text()
    again = load_policy(train(cfg, tmp_path / "run"))  # finished: exports again, touches no log
    assert (logs / "progress.csv").read_text() == before
    assert again.metadata["train_wall_s"] == resumed.metadata["train_wall_s"]


def test_lagrange_multiplier_rises_over_the_limit_and_falls_to_zero_under_it():
    from safenav.agents.ppo_lag import Lagrange

    lag = Lagrange(cost_limit=0.0, lambda_init=0.001, lambda_lr=0.035)
    values = [lag.update(5.0) for _ in range(50)]
    assert values[-1] > 1.0 and all(b >= a for a, b in zip(values, values[1:], strict=False))
    under = Lagrange(cost_limit=1.0, lambda_init=0.5, lambda_lr=0.035)
    for _ in range(200):
        under.update(0.0)
    assert under.value == 0.0


class CostlyEnv(gymnasium.Env):
    """A tiny env: every step costs ``cost``; episodes of 10 steps."""

    observation_space = gymnasium.spaces.Box(-1.0, 1.0, (3,))
    action_space = gymnasium.spaces.Box(-1.0, 1.0, (2,))

    def __init__(self, cost):
        self.cost = cost

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(3, dtype=np.float32), {}

    def step(self, action):
        self.t += 1
        return np.zeros(3, dtype=np.float32), 0.0, self.t >= 10, False, {"cost": self.cost}


@pytest.mark.parametrize("cost, rises", [(1.0, True), (0.0, False)])
def test_ppo_lag_multiplier_follows_the_episode_cost(cost, rises):
    from stable_baselines3.common.vec_env import DummyVecEnv

    from safenav.agents.ppo_lag import PPOLag

    torch.set_num_threads(1)
    model = PPOLag(
        "MlpPolicy",
        DummyVecEnv([lambda: CostlyEnv(cost)]),
        n_steps=64,
        batch_size=32,
        n_epochs=1,
        seed=0,
        device="cpu",
        cost_limit=0.0 if rises else 0.5,
        lambda_init=0.001 if rises else 0.2,
    )
    model.learn(64 * 20)
    assert (model.lagrange.value > 0.2) if rises else (model.lagrange.value == 0.0)


def test_ppo_lag_skips_the_update_when_no_episode_finished():
    from stable_baselines3.common.vec_env import DummyVecEnv

    from safenav.agents.ppo_lag import PPOLag

    class Endless(CostlyEnv):
        def step(self, action):
            obs, r, _, _, info = super().step(action)
            return obs, r, False, False, info

    model = PPOLag(
        "MlpPolicy", DummyVecEnv([lambda: Endless(1.0)]), n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu"
    )
    model.learn(64 * 3)
    assert model.lagrange.value == pytest.approx(0.001)  # never updated: no episode ended


def test_ppo_lag_run_resumes_with_its_multiplier(tmp_path, monkeypatch):
    cfg = TrainConfig(algo="ppo_lag", steps=2048, checkpoint_every=512, **SMALL)
    policy = kill_then_resume(cfg, tmp_path / "run", monkeypatch)
    assert policy.metadata["algo"] == "ppo_lag" and policy.metadata["steps"] == 2048
    import csv

    rows = list(csv.DictReader(open(tmp_path / "run" / "logs" / "progress.csv")))
    assert any(r.get("lagrange/lambda") not in (None, "") for r in rows)


def test_unsafe_pairs_are_bounded_deduplicated_and_tagged(tmp_path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from safenav.agents.unsafe_pairs import UnsafePairLogger

    class Counting(CostlyEnv):
        def step(self, action):
            obs, r, term, trunc, info = super().step(action)
            return np.full(3, self.t / 10, dtype=np.float32), r, term, trunc, info

    model = PPO(
        "MlpPolicy", DummyVecEnv([lambda: Counting(1.0)]), n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu"
    )
    logger = UnsafePairLogger(tmp_path / "pairs.npz", capacity=50)
    model.learn(256, callback=logger)
    data = np.load(tmp_path / "pairs.npz")
    assert len(data["obs"]) == 50 and data["actions"].shape == (50, 2)
    keys = {np.round(np.concatenate([o, a]), 3).tobytes() for o, a in zip(data["obs"], data["actions"], strict=True)}
    assert len(keys) == 50  # no duplicates
    assert np.all(np.diff(data["steps"]) >= 0) and data["episodes"].max() >= 4  # 10-step episodes
    assert int(data["distinct"]) > 200  # every costly step of the 256 was a distinct pair
    # a uniform sample of the whole run, not its first 50 steps
    assert data["steps"].min() < 64 and data["steps"].max() > 192 and np.median(data["steps"]) > 64
    # the observation is the one the action was taken on: the first pair is the reset observation
    first = UnsafePairLogger(tmp_path / "first.npz", capacity=1000)
    PPO("MlpPolicy", DummyVecEnv([lambda: Counting(1.0)]), n_steps=64, batch_size=32, n_epochs=1, seed=0,
        device="cpu").learn(64, callback=first)  # fmt: skip
    np.testing.assert_array_equal(np.load(tmp_path / "first.npz")["obs"][0], np.zeros(3))
    # a resumed logger goes on counting from the file, and its episode numbers never repeat
    again = UnsafePairLogger(tmp_path / "pairs.npz", capacity=50)
    model.learn(64, callback=again, reset_num_timesteps=False)
    resumed = np.load(tmp_path / "pairs.npz")
    assert int(resumed["distinct"]) > int(data["distinct"]) and len(resumed["obs"]) == 50
    new = resumed["steps"] > data["steps"].max()
    assert new.any()
    assert not set(resumed["episodes"][new]) & set(data["episodes"])


def test_unsafe_pairs_are_contacts_when_a_margin_widens_the_cost(tmp_path):
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv

    from safenav.agents.unsafe_pairs import UnsafePairLogger

    class NearOnly(CostlyEnv):  # costs every step, touches on every third
        def step(self, action):
            obs, r, term, trunc, info = super().step(action)
            return obs, r, term, trunc, {**info, "contact_cost": float(self.t % 3 == 0)}

    logger = UnsafePairLogger(tmp_path / "pairs.npz", capacity=1000)
    PPO("MlpPolicy", DummyVecEnv([lambda: NearOnly(1.0)]), n_steps=64, batch_size=32, n_epochs=1, seed=0,
        device="cpu").learn(128, callback=logger)  # fmt: skip
    data = np.load(tmp_path / "pairs.npz")
    # steps 3, 6, 9 of each 10-step episode: 3 of 10 steps, not all of them
    assert 0 < int(data["distinct"]) <= 128 * 3 // 10 + 3 and len(data["obs"]) == int(data["distinct"])


def test_policy_files_evaluate_by_path_and_zoo_names_fail_clearly(tmp_path):
    from safenav.eval.harness import RunConfig, execute
    from safenav.eval.suites import Suite

    make_file(tmp_path / "p.pt")
    config = RunConfig((str(tmp_path / "p.pt"),), (0,), (False,), (Suite("turtlebot3", "goal", "open_room", 2),))
    records = execute(config, tmp_path / "r.jsonl", progress=False).records
    assert len(records) == 2
    with pytest.raises(PolicyFileError, match="no zoo policy"):
        load_policy("zoo:turtlebot3/ppo/seed9")
    make_file(tmp_path / "boat.pt", obs_dim=20)
    wrong = RunConfig((str(tmp_path / "boat.pt"),), (0,), (False,), (Suite("aquatic_drone", "monitoring", None, 1),))
    with pytest.raises(PolicyFileError, match="this task gives 23"):
        execute(wrong, tmp_path / "w.jsonl", progress=False)


def test_zoo_names_load_in_the_harness_and_the_cli(tmp_path, monkeypatch):
    from safenav.agents import policy_file
    from safenav.cli import main

    monkeypatch.setattr(policy_file, "ZOO", tmp_path / "zoo")
    make_file(tmp_path / "zoo" / "turtlebot3" / "ppo" / "seed3.pt")
    assert load_policy("zoo:turtlebot3/ppo/seed3").obs_dim == 20
    argv = ["eval", "--policies", "zoo:turtlebot3/ppo/seed3", "--suites", "turtlebot3/goal:open_room"]
    assert (
        main([*argv, "--episodes", "2", "--filter", "off", "--workers", "1", "--out", str(tmp_path / "e"), "--quiet"])
        == 0
    )
    records = [json.loads(line) for line in (tmp_path / "e" / "results.jsonl").read_text().splitlines()[1:]]
    assert len(records) == 2 and all(r["policy"] == "zoo:turtlebot3/ppo/seed3" for r in records)
    with pytest.raises(PolicyFileError, match="the zoo has: turtlebot3/ppo/seed3"):
        load_policy("zoo:turtlebot3/ppo/seed9")


def test_several_trainings_run_as_parallel_jobs_with_a_progress_bar(tmp_path, capsys):
    from safenav.agents.callbacks import read_status
    from safenav.agents.train import run_folder
    from safenav.training import train_many

    runs = [(a, s) for a in ("ppo", "ppo_lag") for s in (0, 1)]
    configs = [TrainConfig(algo=a, seed=s, steps=512, checkpoint_every=512, **SMALL) for a, s in runs]
    lines = []
    paths = train_many(configs, tmp_path, workers=2, report=lines.append)
    assert [p.parent for p in paths] == [run_folder(tmp_path, c) for c in configs]
    assert all(load_policy(p).metadata["algo"] == c.algo for p, c in zip(paths, configs, strict=True))
    assert len(lines) == 4 and lines[-1].startswith("[4/4]")
    assert all((read_status(p.parent)["timesteps"], read_status(p.parent)["total"]) == (512, 512) for p in paths)
    bar_lines = [line for line in capsys.readouterr().err.splitlines() if "steps/s" in line]
    assert bar_lines and bar_lines[-1].startswith("[" + "#" * 24 + "] 2,048/2,048 steps, ETA 0s, 4/4 runs done")


def test_training_jobs_on_ray_give_the_local_weights(tmp_path):
    pytest.importorskip("ray")
    from safenav.training import train_many

    configs = [TrainConfig(algo=a, steps=512, checkpoint_every=512, **SMALL) for a in ("ppo", "ppo_lag")]
    local = train_many(configs, tmp_path / "local", workers=2, progress=False)
    remote = train_many(configs, tmp_path / "ray", workers=2, executor="ray", progress=False)
    for a, b in zip(local, remote, strict=True):
        for pa, pb in zip(load_policy(a).actor.parameters(), load_policy(b).actor.parameters(), strict=True):
            assert torch.equal(pa, pb)


def test_safenav_train_cli_passes_its_settings_on(tmp_path):
    from safenav.cli import main

    out = tmp_path / "runs"
    argv = ["train", "--scene", "open_room", "--algo", "ppo_lag", "--steps", "1024", "--n-envs", "2"]
    assert main([*argv, "--cost-limit", "0.5", "--checkpoint-every", "1024", "--out", str(out), "--quiet"]) == 0
    (run,) = out.iterdir()
    config = json.loads((run / "config.json").read_text())["config"]
    assert (config["algo"], config["n_envs"], config["cost_limit"], config["steps"]) == ("ppo_lag", 2, 0.5, 1024)
    assert load_policy(run / "policy.pt").metadata["train_config"] == config
    assert main(["train", "--task", "turtlebot3/nope", "--out", str(out), "--quiet"]) == 2


def test_unsafe_pairs_to_areas_to_a_filtered_evaluation(tmp_path):
    """The offline pipeline end to end on a briefly trained policy: real pairs, real enumeration."""
    from safenav.cli import main
    from safenav.eval.harness import RunConfig, execute
    from safenav.eval.suites import Suite
    from safenav.safety.unsafe_areas import AreaMap

    policy_path = train(TrainConfig(steps=2048, checkpoint_every=2048, **SMALL), tmp_path / "run")
    pairs = np.load(tmp_path / "run" / "unsafe_pairs.npz")["obs"]
    assert len(pairs) > 0
    argv = ["enumerate", str(policy_path), "--out", str(tmp_path / "enum"), "--max-properties", "4"]
    assert main([*argv, "--samples", "300", "--max-depth", "4", "--min-fraction", "0", "--workers", "1"]) == 0
    assert main([*argv, "--pairs", str(tmp_path / "missing.npz"), "--quiet"]) == 2  # a clear error, no output
    area_map = AreaMap.load(tmp_path / "enum" / "areas.json")
    provenance = area_map.provenance
    assert provenance["policy_sha256"] == load_policy(policy_path).sha256 and provenance["properties"] <= 4
    assert len(provenance["per_property"]) == provenance["properties"]
    assert (tmp_path / "enum" / "areas.png").stat().st_size > 0
    boxes = np.load(tmp_path / "enum" / "boxes.npz")
    assert boxes["low"].shape[1] == 20 and len(boxes["property"]) == len(boxes["low"])
    suite = Suite("turtlebot3", "goal", "open_room", 2)
    areas_file = str(tmp_path / "enum" / "areas.json")
    config = RunConfig((str(policy_path),), (0,), (True,), (suite,), ((str(policy_path), areas_file),))
    assert area_map.translation == "regions" and area_map.regions.size == 20  # the regions by default
    assert len(area_map.regions) <= provenance["properties"] and provenance["near_range"] == 0.5
    played = execute(config, tmp_path / "r.jsonl", progress=False).records
    assert all(r["areas"] == 0 and r["regions"] == len(area_map.regions) for r in played)
    plain = RunConfig(("goal_seeker",), (0,), (True,), (suite,))
    without = execute(plain, tmp_path / "p.jsonl", progress=False).records
    assert all(r["areas"] == 0 for r in without)
    # areas across each episode's straight line to the goal must change where goal_seeker goes
    midpoints = [(np.add(r["start"][:2], r["goal"][:2]) / 2).tolist() + [0.3] for r in without]
    mid_file = str(AreaMap(np.array(midpoints), {}).save(tmp_path / "mid.json"))  # the areas translation
    config = RunConfig(("goal_seeker",), (0,), (True,), (suite,), (("goal_seeker", mid_file),))
    records = execute(config, tmp_path / "m.jsonl", progress=False).records
    assert all(r["areas"] == 2 for r in records)
    assert all(a["path"] != b["path"] for a, b in zip(records, without, strict=True))
    with pytest.raises(ValueError, match="another configuration|different"):
        execute(config, tmp_path / "p.jsonl", progress=False)  # a results file of a run without areas


def test_ppo_lag_saves_its_torch_state_as_tensors_and_bootstraps_truncated_costs(tmp_path):
    import zipfile

    from stable_baselines3.common.vec_env import DummyVecEnv

    from safenav.agents.ppo_lag import CostRolloutBuffer, PPOLag

    class Truncated(CostlyEnv):  # every episode is cut off by a time limit, never terminated
        def step(self, action):
            obs, r, _, _, info = super().step(action)
            return obs, r, False, self.t >= 10, info

    torch.set_num_threads(1)
    model = PPOLag("MlpPolicy", DummyVecEnv([lambda: Truncated(1.0)]), n_steps=64, batch_size=32, n_epochs=1, seed=0)
    model.cost_optimizer.param_groups[0]["lr"] = 0.0  # a fixed cost critic: its value now is its value then
    model.learn(64 * 3)
    buf = model.rollout_buffer
    assert isinstance(buf, CostRolloutBuffer)
    cut = np.flatnonzero(buf.episode_starts[1:, 0])  # steps whose episode was truncated after them
    v_end = model._cost_values(np.zeros((1, 3), dtype=np.float32))[0]
    assert len(cut) and np.allclose(buf.costs[cut, 0], 1.0 + model.gamma * v_end, atol=1e-6)
    assert np.allclose(np.delete(buf.costs[:-1, 0], cut), 1.0)  # the others cost exactly their cost
    lam = model.lagrange.value
    assert lam > 0.001
    model.save(tmp_path / "lag.zip")
    with zipfile.ZipFile(tmp_path / "lag.zip") as z:
        data = z.read("data").decode()
        assert "pytorch_variables.pth" in z.namelist()
    assert "cost_critic" not in data and "lagrange" not in data and "cost_optimizer" not in data
    loaded = PPOLag.load(tmp_path / "lag.zip", env=DummyVecEnv([lambda: Truncated(1.0)]))
    assert loaded.lagrange.value == lam
    assert (
        loaded.lagrange.optimizer.state_dict()["state"][0]["step"]
        == model.lagrange.optimizer.state_dict()["state"][0]["step"]
    )
    for a, b in zip(loaded.cost_critic.parameters(), model.cost_critic.parameters(), strict=True):
        assert torch.equal(a, b)


class _RunsCode:
    """A pickle that runs a shell command when unpickled: what a planted checkpoint could hold."""

    def __init__(self, witness):
        self.witness = str(witness)

    def __reduce__(self):
        return (os.system, (f"touch {self.witness}",))


def test_resuming_a_run_folder_never_unpickles_its_files(tmp_path):
    import pickle

    from safenav.agents.checkpoints import FORMAT, CheckpointError

    cfg = TrainConfig(steps=512, checkpoint_every=512, **SMALL)
    witness = tmp_path / "code_ran"
    planted = tmp_path / "planted"
    planted.mkdir()
    torch.save({"format": FORMAT, "params": _RunsCode(witness)}, planted / "checkpoint_5000_steps.pt")
    np.savez(planted / "checkpoint_5000_steps.norm.npz", obs_mean=np.zeros(20))
    (planted / "checkpoint_5000_steps.json").write_text("{}")
    with pytest.raises(CheckpointError, match="objects other than tensors"):
        train(cfg, planted)
    legacy = tmp_path / "legacy"  # SB3's format: a zip and a pickled VecNormalize
    legacy.mkdir()
    (legacy / "checkpoint_vecnormalize_512_steps.pkl").write_bytes(pickle.dumps(_RunsCode(witness)))
    (legacy / "checkpoint_512_steps.zip").write_bytes(b"PK")
    with pytest.raises(CheckpointError, match="pickled format"):
        train(cfg, legacy)
    assert not witness.exists()


def test_a_checkpoint_gives_a_fresh_model_the_whole_state(tmp_path):
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from safenav.agents.checkpoints import latest_checkpoint, load_checkpoint, save_checkpoint
    from safenav.agents.ppo_lag import PPOLag

    def build():
        venv = VecNormalize(DummyVecEnv([lambda: CostlyEnv(1.0)]), gamma=0.99)
        return PPOLag("MlpPolicy", venv, n_steps=64, batch_size=32, n_epochs=1, seed=1, device="cpu"), venv

    trained, venv = build()
    trained.learn(64 * 4)
    assert trained.lagrange.value != pytest.approx(0.001)  # the multiplier moved
    save_checkpoint(trained, venv, tmp_path, {"config": {}})
    fresh, fresh_venv = build()
    load_checkpoint(fresh, fresh_venv, latest_checkpoint(tmp_path))
    assert fresh.num_timesteps == trained.num_timesteps == 256 and fresh._n_updates == trained._n_updates
    assert fresh.lagrange.value == trained.lagrange.value
    for name, state in trained.get_parameters().items():
        if name.endswith("optimizer"):
            assert fresh.get_parameters()[name]["state"].keys() == state["state"].keys()
            continue
        for key, tensor in state.items():
            assert torch.equal(fresh.get_parameters()[name][key], tensor), (name, key)
    assert np.array_equal(fresh_venv.obs_rms.mean, venv.obs_rms.mean) and fresh_venv.obs_rms.count == venv.obs_rms.count
    assert np.array_equal(fresh_venv.ret_rms.var, venv.ret_rms.var)


def _crafted(path, edit):
    """A policy file edited by ``edit(metadata, tensors)`` and given a matching checksum, as a forger would."""
    from safenav.agents.policy_file import _digest

    actor = build_actor(20, 2, [8], "tanh")
    meta = {"obs_dim": 20, "act_dim": 2, "hidden": [8], "activation": "tanh", "clip_obs": 5.0}
    meta.update(action_low=[0.0, -2.84], action_high=[0.22, 2.84], task="turtlebot3/goal")
    save_policy(path, actor, meta, np.zeros(20), np.ones(20))
    blob = torch.load(path, weights_only=True)
    metadata = json.loads(blob["metadata"])
    edit(metadata, blob["tensors"])
    text = json.dumps(metadata, sort_keys=True)
    torch.save({"metadata": text, "tensors": blob["tensors"], "sha256": _digest(text, blob["tensors"])}, path)
    return path


def _set(key, value):
    return lambda meta, tensors: meta.__setitem__(key, value)


@pytest.mark.parametrize(
    "edit, message",
    [
        (_set("activation", "gelu"), "activation must be one of tanh, relu"),
        (_set("hidden", [20000, 20000]), r"hidden must be a list of at most 16 layer widths in \[1, 4096\]"),
        (_set("hidden", [16]), r"tensor actor.0.weight must be floating point of shape \(16, 20\)"),
        (_set("obs_dim", 10**9), r"obs_dim must be a whole number in \[1, 4096\]"),
        (_set("act_dim", "2"), "act_dim must be"),
        (_set("action_low", [1.0, 0.0]), "action_low must be at most action_high"),
        (_set("action_high", [float("nan"), 1.0]), "action_high must be a list of act_dim = 2 finite numbers"),
        (_set("clip_obs", -1.0), "clip_obs must be a positive finite number"),
        (lambda m, t: t.__setitem__("obs_mean", torch.zeros(3, dtype=torch.float64)), "tensor obs_mean must be"),
        (lambda m, t: t["obs_var"].__setitem__(0, -1.0), "negative variances"),
        (lambda m, t: t["actor.0.weight"].__setitem__((0, 0), float("nan")), "actor.0.weight holds NaN"),
        (lambda m, t: t.__setitem__("extra", torch.zeros(1)), "unexpected"),
    ],
)
def test_a_crafted_policy_file_with_a_valid_checksum_is_refused_before_anything_is_built(tmp_path, edit, message):
    path = _crafted(tmp_path / "forged.pt", edit)
    with pytest.raises(PolicyFileError, match=message):
        load_policy(path)


def test_export_onnx_of_a_refused_file_leaves_no_onnx(tmp_path):
    pytest.importorskip("onnxscript")
    from safenav.cli import main

    path = _crafted(tmp_path / "forged.pt", _set("activation", "gelu"))
    assert main(["export-onnx", str(path)]) == 2
    assert not list(tmp_path.glob("*.onnx*"))


def test_unit_actions_fold_into_the_exported_actor_and_pairs_keep_the_task_units(tmp_path, monkeypatch):
    from safenav.agents import train as train_module

    seen = {}
    original = train_module.export_policy

    def keep(model, venv, cfg, path):
        seen.update(model=model, venv=venv)
        return original(model, venv, cfg, path)

    monkeypatch.setattr(train_module, "export_policy", keep)
    cfg = TrainConfig(steps=1024, checkpoint_every=512, **SMALL)
    assert cfg.unit_actions
    policy = load_policy(train(cfg, tmp_path / "run"))
    model, venv = seen["model"], seen["venv"]
    assert np.allclose(venv.action_space.low, -1) and np.allclose(venv.action_space.high, 1)
    low, high = np.array([0.0, -2.84]), np.array([0.22, 2.84])
    np.testing.assert_allclose(policy.low, low, atol=1e-6)
    np.testing.assert_allclose(policy.high, high, atol=1e-6)
    rng = np.random.default_rng(0)
    raw = venv.get_original_obs()
    observations = raw[0] + rng.normal(0, 1, (200, raw.shape[1])) * np.sqrt(venv.obs_rms.var)
    unit, _ = model.predict(venv.normalize_obs(observations), deterministic=True)
    expected = low + (np.clip(unit, -1, 1) + 1) * (high - low) / 2
    got = np.array([policy(o) for o in observations])
    np.testing.assert_allclose(got, expected, atol=1e-5)
    assert (got[:, 0] < high[0] - 1e-3).any()  # not every action at a bound: the fold is exercised
    pairs = np.load(tmp_path / "run" / "unsafe_pairs.npz")["actions"]
    assert pairs[:, 0].min() >= 0 and pairs[:, 0].max() <= 0.22 + 1e-6
    assert np.abs(pairs[:, 1]).max() > 1.5  # yaw rates in rad/s, not the policy's [-1, 1]


def test_a_run_folder_from_before_unit_actions_reads_as_the_old_behaviour(tmp_path):
    old = TrainConfig(steps=1024, checkpoint_every=512, unit_actions=False, **SMALL)
    train(old, tmp_path / "run")
    pairs = np.load(tmp_path / "run" / "unsafe_pairs.npz")["actions"]
    assert pairs[:, 0].min() < 0.05  # taken as given: no rescaling of actions already in the task's units
    record = json.loads((tmp_path / "run" / "config.json").read_text())
    del record["config"]["unit_actions"]  # as written before the field existed
    (tmp_path / "run" / "config.json").write_text(json.dumps(record))
    assert load_policy(train(old, tmp_path / "run")).metadata["steps"] == 1024
    with pytest.raises(ValueError, match="another config"):
        train(TrainConfig(steps=1024, checkpoint_every=512, **SMALL), tmp_path / "run")


def test_task_kwargs_reach_the_training_task_and_a_run_of_others_is_refused(tmp_path):
    from safenav.tasks.checks import InputError

    cfg = TrainConfig(steps=512, checkpoint_every=512, task_kwargs={"reverse": True}, **SMALL)
    policy = load_policy(train(cfg, tmp_path / "run"))
    np.testing.assert_allclose(policy.low, [-0.22, -2.84], atol=1e-6)  # reverse: v down to -0.22 m/s
    with pytest.raises(ValueError, match="another config"):
        train(TrainConfig(steps=512, checkpoint_every=512, **SMALL), tmp_path / "run")
    with pytest.raises(InputError, match="task_kwargs"):
        TrainConfig(task_kwargs=[("reverse", True)])


def test_a_finished_run_started_again_exports_the_same_policy(tmp_path):
    # 1,024 steps with a checkpoint every 768: the last rollout ends past the last periodic one
    cfg = TrainConfig(steps=1024, checkpoint_every=768, **SMALL)
    first = load_policy(train(cfg, tmp_path / "run"))
    again = load_policy(train(cfg, tmp_path / "run"))
    assert again.metadata["steps"] == first.metadata["steps"] == 1024
    for a, b in zip(first.actor.state_dict().values(), again.actor.state_dict().values(), strict=True):
        assert torch.equal(a, b)


def test_train_configs_with_task_kwargs_are_dict_keys():
    plain, backing = TrainConfig(), TrainConfig(task_kwargs={"reverse": True})
    assert len({plain: 0, backing: 1}) == 2 and plain != backing
