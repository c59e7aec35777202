"""The package's one progress bar: a tqdm bar on stderr, or nothing.

:func:`progress_bar` is a context manager that yields ``advance(n=1)``; the studies call it per
step (the Monte Carlo study and the long runs through the workers' tick queue of
:func:`~swf_gtsam.experiments.parallel.map_unordered`).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

__all__ = ["progress_bar", "announce"]


@contextmanager
def progress_bar(
    total: int, desc: str, unit: str = "step", *, enabled: bool = True
) -> Iterator[Callable[[int], None]]:
    """A bar of ``total`` ``unit``s labelled ``desc``; yields ``advance(n)``.

    With ``enabled=False`` ``advance`` does nothing (no output at all).
    """
    if not enabled:
        yield _ignore
        return
    from tqdm import tqdm

    bar = tqdm(total=total, desc=desc, unit=unit, leave=True, dynamic_ncols=True)

    def advance(n: int = 1) -> None:
        bar.update(n)

    try:
        yield advance
    finally:
        bar.close()


def _ignore(n: int = 1) -> None:
    pass


@contextmanager
def announce(message: str, *, enabled: bool = True) -> Iterator[None]:
    """Print ``message ...`` on stderr, then `` done (X s)`` on the same line when it ends."""
    import sys
    import time

    if not enabled:
        yield
        return
    print(f"{message} ...", end="", file=sys.stderr, flush=True)
    start = time.perf_counter()
    try:
        yield
    except BaseException:
        print(" failed", file=sys.stderr, flush=True)
        raise
    print(f" done ({time.perf_counter() - start:.1f} s)", file=sys.stderr, flush=True)
