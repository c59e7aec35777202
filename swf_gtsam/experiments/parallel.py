"""Independent runs in worker processes, with BLAS pinned to one thread per worker.

Workers are *spawned* (not forked) after the BLAS thread variables are set, so each child reads
them before importing numpy; results do not depend on the number of workers.
"""

from __future__ import annotations

import multiprocessing as mp
import os
from collections.abc import Callable, Iterator, Sequence
from typing import TypeVar

__all__ = ["BLAS_ENV", "pin_blas_threads", "map_unordered"]

T = TypeVar("T")
R = TypeVar("R")

#: The thread-count variables of the BLAS builds numpy may use.
BLAS_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")


def pin_blas_threads() -> None:
    """Set every BLAS thread variable to 1 (worker initializer)."""
    for name in BLAS_ENV:
        os.environ[name] = "1"


def map_unordered(func: Callable[[T], R], tasks: Sequence[T], jobs: int) -> Iterator[R]:
    """``func`` over ``tasks``: in this process for ``jobs == 1``, else in ``jobs`` workers.

    Results arrive in completion order; the parent's environment is restored afterwards.
    """
    if jobs == 1 or len(tasks) <= 1:
        for task in tasks:
            yield func(task)
        return
    saved = {name: os.environ.get(name) for name in BLAS_ENV}
    pin_blas_threads()  # spawned children read the environment before importing numpy
    try:
        with mp.get_context("spawn").Pool(jobs, initializer=pin_blas_threads) as pool:
            yield from pool.imap_unordered(func, tasks)
    finally:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value
