"""Parallel jobs, shared by the evaluation harness and by training: local processes or Ray tasks.

:func:`completed` runs ``fn(*args)`` for every job and yields ``(index, result)`` as each one
finishes, in completion order. A job's own exception is re-raised as it is; a worker that dies
(a killed process, a lost Ray node) raises :class:`WorkerLost`, so the caller can say what was
saved and how to resume. Remaining jobs are cancelled when the caller stops iterating.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from typing import Any

EXECUTORS = ("local", "ray")


class WorkerLost(RuntimeError):
    """A worker process or Ray worker died before its job returned."""


def completed(
    fn: Callable[..., Any],
    jobs: Sequence[tuple],
    *,
    executor: str = "local",
    workers: int = 1,
    in_process: bool = False,
    context=None,
    initializer: Callable[[], None] | None = None,
    ray_address: str | None = None,
    tick: Callable[[], None] | None = None,
    tick_every: float = 1.0,
) -> Iterator[tuple[int, Any]]:
    """Yield ``(index, fn(*jobs[index]))`` as jobs finish; ``tick()`` runs about every ``tick_every`` s.

    ``executor="local"`` runs ``workers`` processes made by ``context`` (in this process when
    ``in_process``); ``executor="ray"`` submits Ray tasks of one CPU each to a local Ray
    instance of ``workers`` CPUs, or to the cluster at ``ray_address``.
    """
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    if executor == "ray":
        yield from _ray(fn, jobs, workers, initializer, ray_address, tick, tick_every)
    elif in_process:
        if initializer is not None:
            initializer()
        for index, args in enumerate(jobs):
            yield index, fn(*args)
            if tick is not None:
                tick()
    else:
        yield from _local(fn, jobs, workers, context, initializer, tick, tick_every)


def _local(fn, jobs, workers, context, initializer, tick, tick_every):
    pool = ProcessPoolExecutor(max(1, min(workers, len(jobs) or 1)), mp_context=context, initializer=initializer)
    try:
        pending = {pool.submit(fn, *args): index for index, args in enumerate(jobs)}
        while pending:
            done, _ = wait(pending, timeout=tick_every, return_when=FIRST_COMPLETED)
            for future in done:
                index = pending.pop(future)
                try:
                    result = future.result()
                except BrokenProcessPool:
                    raise WorkerLost("a worker process died before its job finished") from None
                yield index, result
            if tick is not None:
                tick()
    finally:
        pool.shutdown(wait=True, cancel_futures=True)


def _ray(fn, jobs, workers, initializer, address, tick, tick_every):
    try:
        import ray
    except ImportError:
        raise RuntimeError("the ray executor needs Ray: pip install 'safenav[ray]'") from None
    started = not ray.is_initialized()
    if started:
        ray.init(
            address=address,
            num_cpus=None if address else workers,
            include_dashboard=False,
            log_to_driver=False,
            configure_logging=False,
        )

    @ray.remote(num_cpus=1, max_retries=0)
    def call(args):
        if initializer is not None:
            initializer()
        return fn(*args)

    refs: dict = {}
    try:
        refs = {call.remote(args): index for index, args in enumerate(jobs)}
        while refs:
            done, _ = ray.wait(list(refs), num_returns=1, timeout=tick_every)
            for ref in done:
                index = refs.pop(ref)
                try:
                    result = ray.get(ref)
                except ray.exceptions.RayTaskError as err:
                    raise err.as_instanceof_cause() from None
                except ray.exceptions.RayError as err:
                    raise WorkerLost(f"a Ray worker died before its job finished ({type(err).__name__})") from None
                yield index, result
            if tick is not None:
                tick()
    finally:
        for ref in refs:
            ray.cancel(ref, force=True)
        if started:
            ray.shutdown()
