"""Training on stable-baselines3: PPO, PPO_penalty and PPO-Lagrangian (agents/ppo_lag.py).

A run folder holds ``config.json`` (config, seed, package version, git commit), the training
log in ``logs/`` as CSV and TensorBoard events (reward, cost, success and collision rates, and
λ for PPOLag), periodic checkpoints with the observation normalisation, ``unsafe_pairs.npz``,
``status.json`` (steps done, for progress bars) and, at the end, ``policy.pt`` (a policy file).
A run that is started again in the same folder resumes from its last checkpoint; nothing in
the folder is unpickled on resuming (agents/checkpoints.py).
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import gymnasium
import numpy as np

ALGOS = ("ppo", "ppo_penalty", "ppo_lag")
GYM_IDS = {
    ("turtlebot3", "goal"): "safenav/Turtlebot3Goal-v0",
    ("aquatic_drone", "monitoring"): "safenav/AquaticMonitoring-v0",
}


@dataclass(frozen=True)
class TrainConfig:
    """One training run."""

    domain: str = "turtlebot3"
    task: str = "goal"
    scene: str | None = None
    algo: str = "ppo"
    seed: int = 0
    steps: int = 200_000
    n_envs: int = 4
    n_steps: int = 512
    batch_size: int = 256
    learning_rate: float = 3e-4
    gamma: float = 0.99
    penalty: float = 0.01  # ppo_penalty: reward - penalty * reward_scale * cost (agents/wrappers.py)
    cost_limit: float = 0.0  # ppo_lag: per-episode cost limit
    # metres: a step costs where the hull's clearance is below this, contact or not
    # (agents/wrappers.py NearCollisionCost); 0: contact only, the paper's indicator
    cost_margin: float = 0.0
    time_limit: float | None = 40.0
    checkpoint_every: int = 20_000
    hidden: tuple[int, ...] = (64, 64)
    # the policy acts in [-1, 1] per dimension, rescaled to the task's bounds: SB3's Gaussian
    # starts at std 1 whatever the units, which on v in [0, 0.22] m/s is noise of 4x the range
    unit_actions: bool = True
    # keyword arguments of the task (tasks.load's task_kwargs), e.g. {"reverse": True}
    task_kwargs: dict = field(default_factory=dict, hash=False)  # configs are dict keys: hashed without it

    def __post_init__(self):
        from safenav.tasks.checks import InputError, flag, number

        if self.algo not in ALGOS:
            raise InputError(f"algo must be one of {', '.join(ALGOS)}, got {self.algo!r}")
        number("seed", self.seed, low=0, high=2**31 - 1, integer=True)
        for name in ("steps", "n_envs", "n_steps", "batch_size", "checkpoint_every"):
            number(name, getattr(self, name), low=1, integer=True)
        number("learning_rate", self.learning_rate, low=0.0, low_open=True)
        number("gamma", self.gamma, low=0.0, low_open=True, high=1.0)
        number("penalty", self.penalty, low=0.0)
        number("cost_limit", self.cost_limit, low=0.0)
        number("cost_margin", self.cost_margin, low=0.0)
        if self.time_limit is not None:
            number("time_limit", self.time_limit, low=0.0, low_open=True)
        if not (isinstance(self.hidden, (tuple, list)) and self.hidden):
            raise InputError(f"hidden must be a non-empty tuple of layer widths, got {self.hidden!r}")
        for width in self.hidden:
            number("hidden layer width", width, low=1, high=4096, integer=True)
        flag("unit_actions", self.unit_actions)
        if not (isinstance(self.task_kwargs, dict) and all(isinstance(k, str) for k in self.task_kwargs)):
            raise InputError(f"task_kwargs must be a dict of keyword arguments, got {self.task_kwargs!r}")


#: fields added after runs were made, with the value those runs used: a run folder whose
#: config predates a field is read as having had the old behaviour
LEGACY_VALUES = {"unit_actions": False, "task_kwargs": {}, "cost_margin": 0.0}


def _gym_ids() -> dict[tuple[str, str], str]:
    from safenav.tasks.gym_env import GYM_IDS

    return {pair: gym_id for gym_id, pair in GYM_IDS.items()}


def _make_env(cfg: TrainConfig, rank: int):
    from safenav.agents.wrappers import CostPenaltyWrapper, NearCollisionCost

    def make():
        kwargs = dict(cfg.task_kwargs)
        if cfg.scene:
            kwargs["scene"] = cfg.scene
        if cfg.time_limit is not None:
            kwargs["time_limit"] = cfg.time_limit
        env = gymnasium.make(_gym_ids()[(cfg.domain, cfg.task)], **kwargs)
        if cfg.unit_actions:
            shape = env.action_space.shape
            env = gymnasium.wrappers.RescaleAction(env, np.full(shape, -1, np.float32), np.full(shape, 1, np.float32))
        if cfg.cost_margin > 0:
            env = NearCollisionCost(env, cfg.cost_margin)
        if cfg.algo == "ppo_penalty":
            env = CostPenaltyWrapper(env, cfg.penalty)
        env.reset(seed=cfg.seed * 1000 + rank)
        return env

    return make


def train(cfg: TrainConfig, run_dir: Path | str) -> Path:
    """Train (or resume) one run; returns the path of the exported policy file."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.logger import configure
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

    from safenav import tasks  # noqa: F401  (registers the Gymnasium ids)
    from safenav.agents.callbacks import EpisodeStatsCallback, RunStatusCallback, read_status, write_status
    from safenav.agents.checkpoints import CheckpointCallback, latest_checkpoint, load_checkpoint, save_checkpoint
    from safenav.agents.unsafe_pairs import UnsafePairLogger
    from safenav.tasks.provenance import git_commit, version

    if cfg.algo not in ALGOS:
        raise ValueError(f"unknown algo {cfg.algo!r}; available: {', '.join(ALGOS)}")
    if (cfg.domain, cfg.task) not in _gym_ids():
        raise ValueError(f"no Gymnasium id for {cfg.domain}/{cfg.task}")
    if cfg.scene is not None:  # a scene that cannot load is named before the run folder is made
        from safenav.tasks.scene import load_scene

        load_scene(cfg.scene)
    if cfg.task_kwargs:  # so is a keyword or value the task refuses
        from safenav.tasks.registry import check_task_kwargs

        check_task_kwargs(cfg.domain, cfg.task, {**cfg.task_kwargs, **({"scene": cfg.scene} if cfg.scene else {})})
    torch.set_num_threads(1)
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    config_path = run_dir / "config.json"
    record = {"config": json.loads(json.dumps(asdict(cfg))), "safenav": version(), "commit": git_commit()}
    if config_path.exists():
        previous = json.loads(config_path.read_text())
        if {**LEGACY_VALUES, **previous["config"]} != record["config"]:
            raise ValueError(f"{run_dir} holds a run of another config: {previous['config']}")
    else:
        config_path.write_text(json.dumps(record, indent=2))

    venv = VecMonitor(
        DummyVecEnv([_make_env(cfg, i) for i in range(cfg.n_envs)]), info_keywords=("success", "collision")
    )
    from safenav.agents.ppo_lag import PPOLag

    algo_class = PPOLag if cfg.algo == "ppo_lag" else PPO
    extra = {"cost_limit": cfg.cost_limit} if cfg.algo == "ppo_lag" else {}
    latest = latest_checkpoint(run_dir)
    venv = VecNormalize(venv, norm_obs=True, norm_reward=True, gamma=cfg.gamma)
    model = algo_class(
        "MlpPolicy",
        venv,
        n_steps=cfg.n_steps,
        batch_size=cfg.batch_size,
        learning_rate=cfg.learning_rate,
        gamma=cfg.gamma,
        seed=cfg.seed,
        device="cpu",
        policy_kwargs={"net_arch": {"pi": list(cfg.hidden), "vf": list(cfg.hidden)}},
        **extra,
    )
    if latest:  # built afresh from the config, then given the checkpoint's state: nothing is unpickled
        load_checkpoint(model, venv, latest)
    remaining = cfg.steps - model.num_timesteps
    if remaining <= 0:  # finished already: keep its logs as they are
        write_status(run_dir, model.num_timesteps, cfg.steps, (read_status(run_dir) or {}).get("wall_s"))
        return export_policy(model, venv, cfg, run_dir / "policy.pt")
    logs = run_dir / "logs"
    if (logs / "progress.csv").exists():  # SB3 rewrites progress.csv: keep each segment's log
        segment = len(list(logs.glob("progress_*.csv")))
        (logs / "progress.csv").rename(logs / f"progress_{segment:03d}.csv")
    model.set_logger(configure(str(logs), ["csv", "tensorboard"]))
    callbacks = CallbackList(
        [
            CheckpointCallback(max(cfg.checkpoint_every // cfg.n_envs, 1), run_dir, record),
            UnsafePairLogger(
                run_dir / "unsafe_pairs.npz", action_bounds=native_action_bounds(venv) if cfg.unit_actions else None
            ),
            EpisodeStatsCallback(),
            RunStatusCallback(run_dir, cfg.steps),
        ]
    )
    model.learn(remaining, callback=callbacks, reset_num_timesteps=False)
    # the last rollout ends past the last periodic checkpoint: without this one a finished run
    # started again would resume from that checkpoint and export another policy
    save_checkpoint(model, venv, run_dir, record)
    return export_policy(model, venv, cfg, run_dir / "policy.pt")


def run_folder(out: Path | str, cfg: TrainConfig) -> Path:
    """Where ``safenav train`` keeps a run: ``<out>/<domain>_<scene>_<algo>_seed<N>``."""
    return Path(out) / f"{cfg.domain}_{cfg.scene or 'default'}_{cfg.algo}_seed{cfg.seed}"


def train_job(cfg: TrainConfig, out: str) -> str:
    """One job of ``safenav train``: train ``cfg`` in its run folder under ``out``; the policy path."""
    os.environ.setdefault("MUJOCO_GL", "egl")
    return str(train(cfg, run_folder(out, cfg)))


def machine() -> str:
    """What trained a policy: CPU model, core count, OS, one torch thread per run."""
    import platform

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()}, 1 torch thread"


def native_action_bounds(venv) -> tuple[np.ndarray, np.ndarray]:
    """The task's own action bounds under any rescaling wrapper of the training envs."""
    space = venv.unwrapped.envs[0].unwrapped.action_space
    return np.asarray(space.low, dtype=np.float64), np.asarray(space.high, dtype=np.float64)


def export_policy(model, venv, cfg: TrainConfig, path: Path) -> Path:
    """Write the trained actor and its observation normalisation as a policy file."""
    from safenav.agents.callbacks import read_status
    from safenav.agents.policy_file import build_actor, save_policy
    from safenav.tasks.provenance import git_commit, version

    policy = model.policy
    obs_dim = int(np.prod(venv.observation_space.shape))
    act_dim = int(np.prod(venv.action_space.shape))
    actor = build_actor(obs_dim, act_dim, list(cfg.hidden), "tanh")
    linears = [m for m in policy.mlp_extractor.policy_net if hasattr(m, "weight")] + [policy.action_net]
    ours = [m for m in actor if hasattr(m, "weight")]
    for src, dst in zip(linears, ours, strict=True):
        dst.load_state_dict(src.state_dict())
    low, high = native_action_bounds(venv)
    if cfg.unit_actions:
        # the rescaling u -> low + (u + 1)(high - low)/2 is affine and increasing, so it folds into
        # the last layer and clipping u to [-1, 1] becomes clipping the action to [low, high]:
        # the policy file holds an actor in the task's units, like any other
        import torch

        half, mid = torch.as_tensor((high - low) / 2), torch.as_tensor((high + low) / 2)
        last = ours[-1]
        with torch.no_grad():
            weight, bias = last.weight.double(), last.bias.double()
            last.weight.copy_(weight * half[:, None])
            last.bias.copy_(bias * half + mid)
    metadata = {
        "obs_dim": obs_dim,
        "act_dim": act_dim,
        "hidden": list(cfg.hidden),
        "activation": "tanh",
        "observation_layout": ["ranges", "odometry", "goal"],
        "action_low": low.tolist(),
        "action_high": high.tolist(),
        "clip_obs": float(venv.clip_obs),
        "obs_epsilon": float(venv.epsilon),
        "task": f"{cfg.domain}/{cfg.task}",
        "scene": cfg.scene,
        "algo": cfg.algo,
        "seed": cfg.seed,
        "steps": int(model.num_timesteps),
        "train_wall_s": (read_status(path.parent) or {}).get("wall_s"),
        "machine": machine(),
        "train_config": json.loads(json.dumps(asdict(cfg))),
        "safenav": version(),
        "commit": git_commit(),
    }
    return save_policy(path, actor, metadata, venv.obs_rms.mean, venv.obs_rms.var)
