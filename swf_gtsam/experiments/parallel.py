"""Independent runs in worker processes, with BLAS pinned to one thread per worker.

Workers are *spawned* (not forked) after the BLAS thread variables are set, so each child reads
them before importing numpy. With ``jobs == 1`` the runs are made in this process, whose BLAS
has already loaded with its own thread count: they run under :func:`single_blas_thread`
(``threadpoolctl``), so results do not depend on the number of workers. (They would: with two
BLAS threads OpenBLAS splits some products' sums differently, and ``inv`` with the map then
differs in the last bits from the one-thread runs.)

Each worker first runs the caller's ``warm_up`` (so that loading the compiled kernels is not
charged to the first estimator's time), and a task reports progress with :func:`tick`, which
the parent receives while it waits for results (a progress bar that moves per step, not only
per finished run). A worker sums its ticks and sends them at most every
:data:`TICK_INTERVAL` seconds and when a task ends (so all of a task's ticks are sent before
its result): a send is a round trip to the manager process (~80 us), which once per step
would cost more than some steps.

While the tasks run, the objects alive before them (the imported modules, the warm-up's
caches) are frozen out of the cyclic garbage collector (``gc.freeze``): its full collections
would otherwise walk those ~200 000 objects again in every run, and they are never garbage.
"""

from __future__ import annotations

import gc
import multiprocessing as mp
import os
import queue as queue_module
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import AbstractContextManager
from typing import Any, TypeVar

from threadpoolctl import threadpool_limits

__all__ = [
    "BLAS_ENV",
    "TICK_INTERVAL",
    "pin_blas_threads",
    "single_blas_thread",
    "map_unordered",
    "tick",
]

T = TypeVar("T")
R = TypeVar("R")

#: The thread-count variables of the BLAS builds numpy may use.
BLAS_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

#: Seconds between a worker's sends of its summed ticks (a task's last ones go with its end).
TICK_INTERVAL = 0.2

# Where tick() reports: the parent's callback (jobs == 1) or the queue to the parent (worker).
_report: Callable[[int], None] | None = None


def pin_blas_threads() -> None:
    """Set every BLAS thread variable to 1."""
    for name in BLAS_ENV:
        os.environ[name] = "1"


def single_blas_thread() -> AbstractContextManager[Any]:
    """A context in which every BLAS library loaded in this process uses one thread.

    ``threadpoolctl.threadpool_limits(1, "blas")``: numpy's and scipy's OpenBLAS builds alike,
    restored on exit. Entering costs about a millisecond: use it around a run, not a step.
    """
    return threadpool_limits(limits=1, user_api="blas")


def tick(n: int = 1) -> None:
    """Report ``n`` units of progress of the current task (a no-op outside ``map_unordered``)."""
    if _report is not None:
        _report(n)


class _TickSender:
    """A worker's :func:`tick` target: sums ticks, sends the sum at most every ``interval`` s."""

    def __init__(self, put: Callable[[int], Any], interval: float = TICK_INTERVAL) -> None:
        self.put = put
        self.interval = interval
        self.pending = 0
        self.last = time.perf_counter()

    def __call__(self, n: int) -> None:
        self.pending += n
        now = time.perf_counter()
        if now - self.last >= self.interval:
            self.flush(now)

    def flush(self, now: float | None = None) -> None:
        """Send the ticks not sent yet (none: nothing is sent)."""
        if self.pending:
            self.put(self.pending)
            self.pending = 0
        self.last = time.perf_counter() if now is None else now


class _FlushingTask:
    """``func`` in a worker, its ticks not sent yet flushed before its result is returned."""

    def __init__(self, func: Callable[[Any], Any]) -> None:
        self.func = func

    def __call__(self, task: Any) -> Any:
        try:
            return self.func(task)
        finally:
            if isinstance(_report, _TickSender):
                _report.flush()


def _init_worker(ticks: Any, warm_up: Callable[[], Any] | None) -> None:
    global _report
    pin_blas_threads()
    if warm_up is not None:
        warm_up()
    gc.freeze()  # what is alive now lives to the end (module docstring)
    _report = None if ticks is None else _TickSender(ticks.put)


def map_unordered(
    func: Callable[[T], R],
    tasks: Sequence[T],
    jobs: int,
    *,
    warm_up: Callable[[], Any] | None = None,
    progress: Callable[[int], None] | None = None,
) -> Iterator[R]:
    """``func`` over ``tasks``: in this process for ``jobs == 1``, else in ``jobs`` workers.

    ``warm_up`` (picklable) runs once in each worker before its first task (not in this
    process: the caller warms up here itself). ``progress(n)`` receives the tasks'
    :func:`tick` calls. Results arrive in completion order; the parent's environment is
    restored afterwards.
    """
    global _report
    if jobs == 1 or len(tasks) <= 1:
        saved_report, _report = _report, progress
        gc.freeze()  # (module docstring); unfrozen when the tasks are done
        try:
            with single_blas_thread():  # as pinned as a worker (module docstring)
                for task in tasks:
                    yield func(task)
        finally:
            _report = saved_report
            gc.unfreeze()
        return
    saved = {name: os.environ.get(name) for name in BLAS_ENV}
    pin_blas_threads()  # spawned children read the environment before importing numpy
    ctx = mp.get_context("spawn")
    # a manager's queue: a worker's put returns once the item is in the queue, so every tick of
    # a task is there before its result arrives (a plain mp.Queue's feeder thread may lag)
    manager = ctx.Manager() if progress is not None else None
    ticks = manager.Queue() if manager is not None else None
    try:
        with ctx.Pool(jobs, initializer=_init_worker, initargs=(ticks, warm_up)) as pool:
            results = pool.imap_unordered(_FlushingTask(func), tasks)
            remaining = len(tasks)
            while remaining:
                try:
                    item = results.next(timeout=0.2)
                except mp.TimeoutError:
                    _drain(ticks, progress)
                    continue
                _drain(ticks, progress)
                remaining -= 1
                yield item
    finally:
        if manager is not None:
            manager.shutdown()
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value


def _drain(ticks: Any, progress: Callable[[int], None] | None) -> None:
    if ticks is None or progress is None:
        return
    total = 0
    while True:
        try:
            total += ticks.get_nowait()
        except queue_module.Empty:
            break
    if total:
        progress(total)
