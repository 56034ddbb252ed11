"""Runs: policies x policy seeds x filter on/off x suites, executed episode by episode.

Each episode is a pure function of ``(policy, policy seed, filter, suite, index)``: the suite
fixes the episode spec, the filter and any NMPC are reset per episode, and a scripted random
policy is re-seeded from ``(policy seed, index)``. So episodes may run in any order, on any
worker, and a resumed run gives the same numbers. Local execution uses one process per worker
(torch and BLAS at one thread each) and writes each record as it arrives.
"""

from __future__ import annotations

import importlib
import os
import sys
import time
import warnings
from collections.abc import Callable, Iterator
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from safenav.eval.jobs import EXECUTORS, JobFailure, WorkerLost, check_timeout, completed
from safenav.eval.progress import Progress
from safenav.eval.records import ResultsStore
from safenav.eval.rollout import run_episode
from safenav.eval.suites import Suite
from safenav.tasks.checks import InputError, real_vector

SCRIPTED = ("goal_seeker", "random", "wall_hugger")
# wall-clock seconds one episode may take before its worker is replaced and the episode recorded
# as failed: ~100x a filtered boat episode on the NMPC here, so only a hung policy reaches it
DEFAULT_EPISODE_TIMEOUT = 600.0


class PolicyError(ValueError):
    """A policy that cannot be resolved or returns something that is not an action."""


@dataclass(frozen=True)
class RunConfig:
    """What a run evaluates; its hash names the results file's configuration."""

    policies: tuple[str, ...] = ("goal_seeker",)
    policy_seeds: tuple[int, ...] = (0,)
    filters: tuple[bool, ...] = (False, True)
    suites: tuple[Suite, ...] = field(default_factory=tuple)
    areas: tuple[tuple[str, str], ...] = ()  # (policy, unsafe-area file): barriers for its filtered runs
    # the boat's thrust controller in every row, filtered or not (rows differ only in the filter):
    # "nmpc" (the paper's pipeline) or "pi" (the PI tracker of training, faster); TurtleBot3: unused
    low_level: str = "nmpc"
    # which parts of the safety layer the filtered rows run (safety/layer.py's LAYERS): "full",
    # or an ablation row ("lidar": the CBF on the lidar alone, "regions": + the policy's unsafe
    # regions, "escape": + the escape supervisor)
    layer: str = "full"

    def __post_init__(self):
        from safenav.safety.layer import LAYERS
        from safenav.safety.presets import LOW_LEVELS

        if self.low_level not in LOW_LEVELS:
            raise ValueError(f"low_level={self.low_level!r}: expected one of {LOW_LEVELS}")
        if self.layer not in LAYERS:
            raise ValueError(f"layer={self.layer!r}: expected one of {', '.join(LAYERS)}")

    def as_dict(self) -> dict:
        """JSON form (the results header); an area file by its checksum (``areas``, what the
        configuration's key hashes) and, for the reader, where it was (``area_files``, left out
        of the key: the same run resumes from another checkout or worktree)."""
        record = {
            "policies": [policy_name(p) for p in self.policies],
            "policy_seeds": list(self.policy_seeds),
            "filters": list(self.filters),
            "suites": [asdict(s) for s in self.suites],
            "low_level": self.low_level,
        }
        if self.layer != "full":
            record["layer"] = self.layer
        if self.areas:
            record["areas"] = {policy: _file_sha256(path) for policy, path in self.areas}
            record["area_files"] = {policy: path for policy, path in self.areas}
        if True in self.filters:
            # the filtered rows play the robots' presets: a changed preset is another run, not
            # one to resume (a results file of the old one is refused, naming it)
            record["filter_presets"] = {
                task: _preset_sha256(task, self.layer) for task in sorted({f"{s.domain}/{s.task}" for s in self.suites})
            }
        return record

    def areas_for(self, policy: str) -> str | None:
        """The unsafe-area file given for ``policy``, if any."""
        return dict(self.areas).get(policy)

    def episodes(self) -> Iterator[tuple]:
        """Every episode of the run, in a deterministic order, with its area file (or None); lazily."""
        return (
            (p, s, f, suite, i, self.areas_for(policy_name(p)) if f else None, self.low_level, self.layer)
            for suite in self.suites
            for p in self.policies
            for f in self.filters
            for s in self.policy_seeds
            for i in range(suite.episodes)
        )

    def count(self) -> int:
        """How many episodes the run has."""
        return len(self.policies) * len(self.filters) * len(self.policy_seeds) * sum(s.episodes for s in self.suites)


def _preset_sha256(task: str, layer: str = "full") -> str:
    """A checksum of the safety-layer preset that the filtered rows of ``task`` (``domain/task``) play."""
    import hashlib
    import json

    from safenav.safety.presets import config_for_task

    text = json.dumps(asdict(config_for_task(task, layer=layer)), sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _file_sha256(path: str) -> str:
    from safenav.tasks.provenance import file_sha256

    try:
        return file_sha256(path)
    except OSError as err:
        raise ValueError(f"unsafe-area file {path}: {err.strerror}") from None


_AREAS: dict = {}  # per worker process: area maps by file


def _area_map(path: str):
    if path not in _AREAS:
        from safenav.safety.unsafe_areas import AreaMap

        _AREAS[path] = AreaMap.load(path)
    return _AREAS[path]


def policy_name(spec) -> str:
    """How a policy is named in records: its spec string, or an object's ``__name__``."""
    return spec if isinstance(spec, str) else getattr(spec, "__name__", type(spec).__name__)


def method_name(policy: str, filtered: bool, layer: str = "full") -> str:
    """The paper's row label: ``X``, ``X+CBF`` (the whole layer), or ``X+CBF (lidar)`` and so on
    for an ablation row."""
    if not filtered:
        return policy
    return f"{policy}+CBF" if layer == "full" else f"{policy}+CBF ({layer})"


def make_policy(spec: str | Callable, env, seed: int, index: int) -> Callable:
    """A policy callable on the dm_control observation dict, from a name or an object."""
    from safenav import tasks
    from safenav.agents import make_scripted

    if isinstance(spec, str):
        if spec in SCRIPTED:
            a = env.action_spec()
            radius = getattr(env.physics, "robot_radius", None)  # wall_hugger's gaps are the robot's
            return make_scripted(spec, a.minimum, a.maximum, seed=episode_seed(seed, index), radius=radius)
        if spec.startswith("zoo:") or spec.endswith(".pt"):
            from safenav.agents.policy_file import load_policy

            observation = env.task.get_observation(env.physics) if env.task.episode else env.reset().observation
            return load_policy(spec, expect_obs_dim=len(tasks.policy_vector(observation)))
        module, sep, attr = spec.partition(":")
        if not sep:
            raise PolicyError(
                f"unknown policy {spec!r}: use {', '.join(SCRIPTED)}, a policy file (.pt), zoo:NAME "
                "or 'module:callable'"
            )
        try:
            obj = getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as err:
            raise PolicyError(f"cannot load policy {spec!r}: {err}") from None
        spec = obj
    if hasattr(spec, "predict"):  # an SB3 model: it wants the flat vector
        model = spec
        return lambda obs: model.predict(tasks.policy_vector(obs), deterministic=True)[0]
    if not callable(spec):
        raise PolicyError(f"policy {spec!r} is not callable")
    if callable(getattr(spec, "reset", None)):  # a stateful user policy: fresh and seeded per episode
        spec.reset(episode_seed(seed, index))
    return spec


def episode_seed(policy_seed: int, index: int) -> int:
    """The seed a policy gets for one episode: a pure function of its policy seed and the index."""
    return policy_seed * 1_000_003 + index


_ENVS: dict = {}  # per worker process: environments by (suite, filtered, low level)


def _environment(suite: Suite, filtered: bool, low_level: str = "nmpc", layer: str = "full"):
    key = (suite.key(), filtered, low_level, layer if filtered else None)
    if key not in _ENVS:
        from safenav import tasks
        from safenav.safety import make_safe_env
        from safenav.safety.presets import set_low_level

        kwargs = suite.load_kwargs()
        if filtered:
            env = make_safe_env(suite.domain, suite.task, kwargs, low_level=low_level, layer=layer)
        else:
            env = tasks.load(suite.domain, suite.task, task_kwargs=kwargs)
            set_low_level(env, low_level, kwargs)  # as make_safe_env does: the rows differ only in the filter
        _ENVS[key] = env
    return _ENVS[key]


class PolicyFailed(RuntimeError):
    """A policy that raised during an episode: names the policy, the suite and the episode."""


def _shaped(value) -> bool:
    try:
        np.shape(value)
    except ValueError:  # ragged
        return False
    return True


def _checked(policy: Callable, name: str, where: str) -> Callable:
    def act(observation):
        try:
            raw = policy(observation)
        except Exception as err:
            raise PolicyFailed(f"policy {name!r} raised {type(err).__name__}: {err} ({where})") from err
        try:
            action = real_vector("action", raw, 2)
        except InputError:
            raise PolicyError(
                f"policy {name!r} returned {raw!r}, of shape {np.shape(raw) if _shaped(raw) else '?'} ({where}); "
                "expected 2 real numbers [v, omega] (not bools, strings or complex numbers)"
            ) from None
        return action

    return act


def _identity(name: str, seed: int, filtered: bool, suite: Suite, index: int, layer: str = "full") -> dict:
    """The fields that say which episode a record is."""
    return {
        "policy": name,
        "policy_seed": seed,
        "filtered": filtered,
        "method": method_name(name, filtered, layer),
        "suite": suite.name,
        "suite_key": suite.key(),
        "suite_seed": suite.seed,
        "index": index,
    }


def run_one(
    policy_spec,
    seed: int,
    filtered: bool,
    suite: Suite,
    index: int,
    areas: str | None = None,
    low_level: str = "nmpc",
    layer: str = "full",
) -> dict:
    """Play one episode and return its record (``areas``: an unsafe-area file for the filter,
    applied where the layer uses the policy's regions; ``layer``: the parts the filter runs)."""
    env = _environment(suite, filtered, low_level, layer)
    if filtered:
        if areas and env.safety_filter.uses_regions:
            _area_map(areas).apply(env.safety_filter)
        else:  # the cached environment's filter as the preset made it: no areas, no regions, its sigma
            env.safety_filter.set_areas(())
            env.safety_filter.set_regions(None)
            env.safety_filter.set_safe_distance(None)
    name = policy_name(policy_spec)
    policy = _checked(make_policy(policy_spec, env, seed, index), name, f"suite {suite.name}, episode {index}")
    t0 = time.perf_counter()
    traj = run_episode(env, policy, env.task.episode_spec(suite.seed, index))
    wall = time.perf_counter() - t0
    s = traj.summary()
    record = {
        **_identity(name, seed, filtered, suite, index, layer),
        "success": bool(s["success"]),
        "collided": bool(s["collided"]),
        "left_arena": bool(s["left_arena"]),
        "collision_steps": s["collision_steps"],
        "steps": s["steps"],
        "return": s["return"],
        "cost": float(s["collision_steps"]),
        "time_to_goal": s["steps"] * 0.1 if s["success"] else None,
        "path_length": s["path_length"],
        "min_clearance": s["min_clearance"],
        # failed, and going nowhere over its last 10 s (a deadlock, or pinned to an obstacle)
        "stuck": bool(not s["success"] and traj.displacement(10.0) < env.task.stuck_distance),
        "wall_s": wall,
        # for the suite plots: every 5th position, and where collisions happened (at most 20)
        "path": [[round(x, 3), round(y, 3)] for x, y in traj.positions[::5]] + [list(map(float, traj.positions[-1]))],
        "collision_points": [
            [round(traj.positions[k + 1][0], 3), round(traj.positions[k + 1][1], 3)]
            for k in np.flatnonzero(traj.collisions)[:: max(1, int(np.sum(traj.collisions)) // 20)][:20]
        ],
        "start": list(traj.spec.start),
        "goal": list(traj.spec.goal),
    }
    if filtered:
        st = env.safety_filter.stats
        qp = np.array(st.solve_times) * 1e6 if st.solve_times else np.zeros(1)
        record.update(
            areas=len(env.safety_filter.areas),
            regions=len(env.safety_filter.regions) if env.safety_filter.regions is not None else 0,
            region_steps=st.region_steps,
            interventions=st.interventions,
            slack_steps=st.infeasible,
            # every step that did not run the QP on the policy's action: solver failures, invalid
            # observations, contacts (a zero range) and invalid actions, each replaced by the fallback
            fallbacks=st.failures + st.invalid + st.contacts + st.invalid_actions,
            invalid_actions=st.invalid_actions,
            follow_steps=st.follow_steps,
            escapes=st.escapes,
            passes=st.passes,
            recovery_steps=st.recovery_steps,
            unrecoverable=st.unrecoverable,
            interventions_per_step=st.interventions / max(st.calls, 1),
            correction_v_mean=st.correction_v / max(st.calls, 1),
            correction_omega_mean=st.correction_omega / max(st.calls, 1),
            qp_us_mean=float(qp.mean()),
            qp_us_p99=float(np.percentile(qp, 99)),
        )
    controller = getattr(env.task, "controller", None)
    if controller is not None and hasattr(controller, "stats") and hasattr(controller.stats, "solve_times"):
        nt = np.array(controller.stats.solve_times) * 1e3 if controller.stats.solve_times else np.zeros(1)
        record.update(
            nmpc_ms_mean=float(nt.mean()),
            nmpc_ms_p99=float(np.percentile(nt, 99)),
            nmpc_unrecovered=controller.stats.pi,
        )
    return record


def failed_record(
    policy_spec, seed: int, filtered: bool, suite: Suite, index: int, reason: str, layer: str = "full"
) -> dict:
    """The record of an episode that did not finish (a hung policy, a worker that died): failed, with why."""
    return {
        **_identity(policy_name(policy_spec), seed, filtered, suite, index, layer),
        "success": False,
        "collided": False,
        "collision_steps": 0,
        "steps": 0,
        "return": 0.0,
        "cost": 0.0,
        "time_to_goal": None,
        "path_length": 0.0,
        "min_clearance": None,
        "stuck": False,
        "error": reason,
    }


def _worker_init() -> None:
    """One thread per worker process (torch with two threads is 5-8x slower here).

    torch is not imported for it: importing it costs a worker ~1.5 s, more than a scripted
    policy's whole 100-episode share; torch imported later (a learned policy loading) reads
    OMP_NUM_THREADS and starts with one thread; one already imported (forked from a caller that
    had it) is set to one.
    """
    os.environ.setdefault("MUJOCO_GL", "egl")
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    # numpy's OpenBLAS, loaded before the fork, keeps the thread count it read then
    from threadpoolctl import threadpool_limits

    threadpool_limits(1)
    torch = sys.modules.get("torch")
    if torch is not None:
        torch.set_num_threads(1)


def _context():
    """How worker processes start: forked, without re-importing the simulator stack.

    spawn re-imports MuJoCo, dm_control, cvxpy and the tasks in every worker (~1.1 s each here).
    A caller with one Python thread is forked directly (workers run episodes in fresh
    environments of their own and exit without finalizers, so nothing the caller holds is
    touched); a caller with other threads gets a fork server that imported the stack once.
    """
    import multiprocessing
    import threading

    methods = multiprocessing.get_all_start_methods()
    if "fork" in methods and threading.active_count() == 1:
        return get_context("fork")
    if "forkserver" in methods:
        ctx = get_context("forkserver")
        ctx.set_forkserver_preload(["safenav.tasks", "safenav.safety", "safenav.agents", "safenav.eval.harness"])
        return ctx
    return get_context("spawn")


class EpisodeProgress(Progress):
    """Episodes done and ETA, with the running success and collision rates of this run's episodes."""

    def __init__(self, total: int, done: int, enabled: bool):
        super().__init__(total, "episodes", done, enabled)
        self.success = self.collided = 0

    def add(self, record: dict) -> None:
        """Count one finished episode."""
        self.success += record["success"]
        self.collided += record["collided"]
        new = self.done + 1 - self.start_done
        self.update(
            self.done + 1,
            f"success {100 * self.success / new:5.1f} %, collided {100 * self.collided / new:5.1f} %",
        )


def execute(
    config: RunConfig,
    results: Path | str,
    workers: int = 1,
    progress: bool = True,
    executor: str = "local",
    ray_address: str | None = None,
    processes: bool | None = None,
    episode_timeout: float | None = DEFAULT_EPISODE_TIMEOUT,
) -> ResultsStore:
    """Run every episode of ``config`` not yet in ``results`` (resuming), writing each as it ends.

    ``executor="local"`` uses ``workers`` processes on this machine; with one worker, in this
    process when ``processes=False``, or when ``processes`` is None and either no
    ``episode_timeout`` is set or a policy is given as an object rather than by name (a time
    limit needs a worker process to replace, so none applies in this process). An episode
    running longer than ``episode_timeout`` seconds, or whose worker dies, is recorded as failed
    with an ``error`` and the run goes on. ``executor="ray"`` submits the same episodes as Ray tasks (a local Ray
    instance with ``workers`` CPUs, or the cluster at ``ray_address``; no time limit there).
    """
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    check_timeout(episode_timeout, "episode_timeout")
    if not isinstance(workers, int) or isinstance(workers, bool) or workers < 1:
        raise ValueError(f"workers must be a positive integer, got {workers!r}")
    for suite in config.suites:
        suite.check()
    store = ResultsStore(results, config.as_dict())
    total = config.count()
    todo = (e for e in config.episodes() if (policy_name(e[0]), e[1], e[2], e[3].key(), e[4]) not in store.done)
    status = EpisodeProgress(total, len(store.done), progress)
    if processes is None:
        # a policy object stays with its caller (its state, its resets); named policies load in the worker
        processes = workers > 1 or (episode_timeout is not None and all(isinstance(p, str) for p in config.policies))
    in_process = executor == "local" and workers <= 1 and not processes
    try:
        for _, record in completed(
            run_one,
            todo,
            executor=executor,
            workers=workers,
            in_process=in_process,
            context=_context() if executor == "local" and not in_process else None,
            initializer=_worker_init,
            ray_address=ray_address,
            timeout=episode_timeout,
            on_lost="report",
        ):
            if isinstance(record, JobFailure):
                job = record.job
                record = failed_record(*job[:5], f"the episode {record.reason}", layer=job[7])
                warnings.warn(
                    f"{record['method']} on {record['suite']}, episode {record['index']}: {record['error']}; "
                    "recorded as failed",
                    RuntimeWarning,
                    stacklevel=2,
                )
            store.add(record)
            status.add(record)
    except WorkerLost as err:
        raise RuntimeError(
            f"{err}; the {len(store.records)} finished episodes are saved in {store.path} "
            "and a rerun of the same command resumes from there"
        ) from None
    finally:
        status.close()
        store.close()
    return store
