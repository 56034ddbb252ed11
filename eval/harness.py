"""Runs: policies x policy seeds x filter on/off x suites, executed episode by episode.

Each episode is a pure function of ``(policy, policy seed, filter, suite, index)``: the suite
fixes the episode spec, the filter and any NMPC are reset per episode, and a scripted random
policy is re-seeded from ``(policy seed, index)``. So episodes may run in any order, on any
worker, and a resumed run gives the same numbers. Local execution uses one process per worker
(torch and BLAS at one thread each) and writes each record as it arrives.
"""

from __future__ import annotations

import math
import os
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path

import numpy as np

from eval.records import ResultsStore
from eval.rollout import run_episode
from eval.suites import Suite

SCRIPTED = ("goal_seeker", "random")


class PolicyError(ValueError):
    """A policy that cannot be resolved or returns something that is not an action."""


@dataclass(frozen=True)
class RunConfig:
    """What a run evaluates; its hash names the results file's configuration."""

    policies: tuple[str, ...] = ("goal_seeker",)
    policy_seeds: tuple[int, ...] = (0,)
    filters: tuple[bool, ...] = (False, True)
    suites: tuple[Suite, ...] = field(default_factory=tuple)

    def as_dict(self) -> dict:
        """JSON form (the results header)."""
        return {
            "policies": list(self.policies),
            "policy_seeds": list(self.policy_seeds),
            "filters": list(self.filters),
            "suites": [asdict(s) for s in self.suites],
        }

    def episodes(self) -> list[tuple[str, int, bool, Suite, int]]:
        """Every episode of the run, in a deterministic order."""
        return [
            (p, s, f, suite, i)
            for suite in self.suites
            for p in self.policies
            for f in self.filters
            for s in self.policy_seeds
            for i in range(suite.episodes)
        ]


def method_name(policy: str, filtered: bool) -> str:
    """The paper's row label: ``X`` or ``X+CBF``."""
    return f"{policy}+CBF" if filtered else policy


def make_policy(spec: str | Callable, env, seed: int, index: int) -> Callable:
    """A policy callable on the dm_control observation dict, from a name or an object."""
    import tasks
    from agents import make_scripted

    if isinstance(spec, str):
        if spec in SCRIPTED:
            a = env.action_spec()
            return make_scripted(spec, a.minimum, a.maximum, seed=hash((seed, index)) % 2**32)
        module, sep, attr = spec.partition(":")
        if not sep:
            raise PolicyError(f"unknown policy {spec!r}: use {', '.join(SCRIPTED)} or 'module:callable'")
        try:
            obj = getattr(__import__(module, fromlist=[attr]), attr)
        except (ImportError, AttributeError) as err:
            raise PolicyError(f"cannot load policy {spec!r}: {err}") from None
        spec = obj
    if hasattr(spec, "predict"):  # an SB3 model: it wants the flat vector
        model = spec
        return lambda obs: model.predict(tasks.policy_vector(obs), deterministic=True)[0]
    if not callable(spec):
        raise PolicyError(f"policy {spec!r} is not callable")
    return spec


_ENVS: dict = {}  # per worker process: environments by (suite, filtered)


def _environment(suite: Suite, filtered: bool):
    key = (suite.key(), filtered)
    if key not in _ENVS:
        import tasks
        from safety import make_safe_env

        kwargs = suite.load_kwargs()
        if filtered:
            _ENVS[key] = make_safe_env(suite.domain, suite.task, kwargs)
        else:
            _ENVS[key] = tasks.load(suite.domain, suite.task, task_kwargs=kwargs)
    return _ENVS[key]


def _checked(policy: Callable, name: str) -> Callable:
    def act(observation):
        action = np.asarray(policy(observation), dtype=np.float64)
        if action.shape != (2,):
            raise PolicyError(f"policy {name!r} returned an action of shape {action.shape}; expected (2,) = [v, omega]")
        return action

    return act


def run_one(policy_spec, seed: int, filtered: bool, suite: Suite, index: int) -> dict:
    """Play one episode and return its record."""
    env = _environment(suite, filtered)
    name = policy_spec if isinstance(policy_spec, str) else getattr(policy_spec, "__name__", repr(policy_spec))
    policy = _checked(make_policy(policy_spec, env, seed, index), name)
    t0 = time.perf_counter()
    traj = run_episode(env, policy, env.task.episode_spec(suite.seed, index))
    wall = time.perf_counter() - t0
    s = traj.summary()
    record = {
        "policy": name,
        "policy_seed": seed,
        "filtered": filtered,
        "method": method_name(name, filtered),
        "suite": suite.name,
        "suite_key": suite.key(),
        "suite_seed": suite.seed,
        "index": index,
        "success": bool(s["success"]),
        "collided": bool(s["collided"]),
        "collision_steps": s["collision_steps"],
        "steps": s["steps"],
        "return": s["return"],
        "cost": float(s["collision_steps"]),
        "time_to_goal": s["steps"] * 0.1 if s["success"] else None,
        "path_length": s["path_length"],
        "min_clearance": s["min_clearance"],
        "wall_s": wall,
    }
    if filtered:
        st = env.safety_filter.stats
        qp = np.array(st.solve_times) * 1e6 if st.solve_times else np.zeros(1)
        record.update(
            interventions=st.interventions,
            slack_steps=st.infeasible,
            fallbacks=st.failures + st.invalid,
            deadlock_steps=st.deadlock_bias,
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


def _worker_init() -> None:
    os.environ.setdefault("MUJOCO_GL", "egl")
    for var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[var] = "1"
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass


class Progress:
    """A one-line progress report: episodes done, ETA, running success and collision rates."""

    def __init__(self, total: int, done: int, enabled: bool):
        self.total, self.done, self.enabled = total, done, enabled
        self.start, self.new = time.time(), 0
        self.success = self.collided = 0

    def update(self, record: dict) -> None:
        """Count one finished episode."""
        self.done += 1
        self.new += 1
        self.success += record["success"]
        self.collided += record["collided"]
        if self.enabled:
            rate = self.new / max(time.time() - self.start, 1e-9)
            eta = (self.total - self.done) / rate if rate > 0 else math.inf
            sys.stderr.write(
                f"\r{self.done}/{self.total} episodes, ETA {eta:5.0f} s, "
                f"success {100 * self.success / self.new:5.1f} %, collided {100 * self.collided / self.new:5.1f} %   "
            )
            sys.stderr.flush()

    def close(self) -> None:
        """End the line."""
        if self.enabled:
            sys.stderr.write("\n")


def execute(config: RunConfig, results: Path | str, workers: int = 1, progress: bool = True) -> ResultsStore:
    """Run every episode of ``config`` not yet in ``results`` (resuming), writing each as it ends."""
    store = ResultsStore(results, config.as_dict())
    todo = [e for e in config.episodes() if (e[0], e[1], e[2], e[3].key(), e[4]) not in store.done]
    bar = Progress(len(config.episodes()), len(config.episodes()) - len(todo), progress)
    try:
        if workers <= 1:
            _worker_init()
            for job in todo:
                record = run_one(*job)
                store.add(record)
                bar.update(record)
        else:
            with ProcessPoolExecutor(workers, mp_context=get_context("spawn"), initializer=_worker_init) as pool:
                futures = {pool.submit(run_one, *job): job for job in todo}
                try:
                    for future in as_completed(futures):
                        record = future.result()
                        store.add(record)
                        bar.update(record)
                except BrokenProcessPool:
                    raise RuntimeError(
                        f"a worker process died mid-episode; the {len(store.records)} finished episodes are saved in "
                        f"{store.path} and a rerun of the same command resumes from there"
                    ) from None
    finally:
        bar.close()
        store.close()
    return store
