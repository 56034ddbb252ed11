"""Parallel jobs, shared by the evaluation harness and by training: local processes or Ray tasks.

:func:`completed` runs ``fn(*args)`` for every job and yields ``(index, result)`` as each one
finishes, in completion order. A job's own exception is re-raised as it is; a worker that dies
(a killed process, a lost Ray node) raises :class:`WorkerLost`, so the caller can say what was
saved and how to resume. Remaining jobs are cancelled when the caller stops iterating. Local
jobs may have a time limit, after which the worker is replaced and the job reported failed.
"""

from __future__ import annotations

import atexit
import itertools
import math
import time
import traceback
import weakref
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from multiprocessing import connection as mp_connection
from typing import Any

from safenav.tasks.checks import number

EXECUTORS = ("local", "ray")


class WorkerLost(RuntimeError):
    """A worker process or Ray worker died before its job returned."""


def check_timeout(value, name: str) -> None:
    """Refuse a time limit that is not None or a positive, finite number of seconds."""
    if value is not None:
        number(f"{name} (seconds, or None)", value, low=0.0, low_open=True)


def completed(
    fn: Callable[..., Any],
    jobs: Iterable[tuple],
    *,
    executor: str = "local",
    workers: int = 1,
    in_process: bool = False,
    context=None,
    initializer: Callable[[], None] | None = None,
    ray_address: str | None = None,
    tick: Callable[[], None] | None = None,
    tick_every: float = 1.0,
    timeout: float | None = None,
    on_lost: str = "raise",
) -> Iterator[tuple[int, Any]]:
    """Yield ``(index, fn(*jobs[index]))`` as jobs finish; ``tick()`` runs about every ``tick_every`` s.

    ``executor="local"`` runs ``workers`` processes made by ``context`` (in this process when
    ``in_process``); ``executor="ray"`` submits Ray tasks of one CPU each to a local Ray
    instance of ``workers`` CPUs, or to the cluster at ``ray_address``. In local processes a
    job running longer than ``timeout`` seconds has its worker killed and replaced and yields
    a :class:`JobFailure`; so does a job whose worker dies when ``on_lost="report"`` (with
    ``"raise"``, :class:`WorkerLost` is raised). In this process and on Ray no time limit applies.
    """
    if executor not in EXECUTORS:
        raise ValueError(f"executor must be one of {', '.join(EXECUTORS)}, got {executor!r}")
    if on_lost not in ("raise", "report"):
        raise ValueError(f"on_lost must be 'raise' or 'report', got {on_lost!r}")
    check_timeout(timeout, "timeout")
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
        yield from _local(fn, jobs, workers, context, initializer, tick, tick_every, timeout, on_lost)


class JobFailure:
    """What a job yields instead of its result when it ran past its time limit or its worker died."""

    def __init__(self, reason: str, job: tuple):
        self.reason = reason
        self.job = job  # the job's arguments

    def __repr__(self) -> str:
        return f"JobFailure({self.reason!r})"


def _serve(conn, fn, initializer) -> None:
    """A worker: run each ``(index, args)`` received, send back ``(index, ok, result or error)``."""
    if initializer is not None:
        initializer()
    while True:
        try:
            job = conn.recv()
        except EOFError:
            return
        if job is None:
            return
        index, args = job
        try:
            message = (index, True, fn(*args))
        except BaseException as err:  # noqa: BLE001 - handed to the parent, which re-raises it
            err.add_note("in the worker process:\n" + traceback.format_exc().rstrip())
            message = (index, False, err)
        try:
            conn.send(message)
        except Exception as err:  # an unpicklable result or exception
            conn.send((index, False, RuntimeError(f"job {index}: its outcome could not be sent back ({err})")))


_LIVE: weakref.WeakSet = weakref.WeakSet()  # workers not yet stopped, killed at interpreter exit


@atexit.register
def _kill_live_workers() -> None:
    # registered after multiprocessing's own exit handler, so it runs first: that one joins
    # non-daemonic children, which would wait forever on a worker still waiting for a job
    for worker in list(_LIVE):
        worker.kill()


class _Worker:
    """One worker process, its end of the pipe, and the job it runs.

    Not daemonic, so a policy may start processes of its own; a worker left behind by a caller
    that stopped iterating is killed when the interpreter exits.
    """

    def __init__(self, context, fn, initializer):
        parent, child = context.Pipe()
        self.process = context.Process(target=_serve, args=(child, fn, initializer))
        self.process.start()
        _LIVE.add(self)
        child.close()
        self.conn = parent
        self.job: int | None = None
        self.args: tuple = ()
        self.deadline = float("inf")

    def give(self, index: int, args: tuple, timeout: float | None) -> None:
        self.conn.send((index, args))
        self.job, self.args = index, args
        self.deadline = time.monotonic() + timeout if timeout is not None else float("inf")

    def kill(self) -> None:
        if self.process.is_alive():
            self.process.kill()
        self.process.join(5)
        self.conn.close()
        _LIVE.discard(self)

    def stop(self) -> None:
        try:
            self.conn.send(None)
        except OSError:
            pass
        self.process.join(2)
        self.kill()


def _local(fn, jobs, workers, context, initializer, tick, tick_every, timeout, on_lost):
    if context is None:
        import multiprocessing

        context = multiprocessing.get_context()
    pending = enumerate(jobs)  # lazily: a run may plan more jobs than fit in memory
    queue = deque(itertools.islice(pending, max(1, workers)))
    if not queue:
        return
    pool = [_Worker(context, fn, initializer) for _ in range(len(queue))]
    # without a tick nothing wakes the loop but the workers and the deadlines (a past wake-up
    # time would make every wait return at once: a busy loop stealing a worker's core)
    next_tick = time.monotonic() + tick_every if tick is not None else float("inf")
    try:
        while True:
            for w in pool:
                if w.job is None:
                    queue.extend(itertools.islice(pending, 1))
                    if queue:
                        w.give(*queue.popleft(), timeout)
            busy = [w for w in pool if w.job is not None]
            if not busy:
                return
            now = time.monotonic()
            wake = min([next_tick] + [w.deadline for w in busy])
            handles = [w.conn for w in busy] + [w.process.sentinel for w in busy]
            # no tick and no deadline: wait for the workers alone (an infinite timeout is None)
            ready = set(mp_connection.wait(handles, None if math.isinf(wake) else max(0.0, wake - now)))
            for k, w in enumerate(pool):
                if w.job is None:
                    continue
                failure = None
                if w.conn in ready:
                    try:
                        index, ok, value = w.conn.recv()
                    except (EOFError, OSError):
                        ok = None
                    except Exception as err:  # an outcome that does not unpickle here
                        raise RuntimeError(
                            f"job {w.job}: its outcome could not be read back from the worker "
                            f"({type(err).__name__}: {err})"
                        ) from None
                    if ok is not None:
                        w.job = None
                        if not ok:
                            raise value
                        # the next job goes out before the caller handles this result (writes it,
                        # fsyncs it), so the worker never waits on the caller
                        queue.extend(itertools.islice(pending, 1))
                        if queue:
                            w.give(*queue.popleft(), timeout)
                        yield index, value
                        continue
                if ready & {w.conn, w.process.sentinel} or not w.process.is_alive():
                    w.process.join(1)
                    code = w.process.exitcode
                    if on_lost == "raise":
                        raise WorkerLost(f"a worker process died before its job finished (exit code {code})")
                    failure = f"lost its worker process (exit code {code}) before it finished"
                elif time.monotonic() >= w.deadline:
                    failure = f"ran past its time limit of {timeout:g} s; its worker process was replaced"
                if failure is not None:
                    index = w.job
                    w.kill()
                    pool[k] = _Worker(context, fn, initializer)
                    yield index, JobFailure(failure, w.args)
            if tick is not None and time.monotonic() >= next_tick:
                tick()
                next_tick = time.monotonic() + tick_every
    finally:
        for w in pool:
            if w.job is None:
                w.stop()
            else:
                w.kill()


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
