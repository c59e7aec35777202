"""The one decorator for the package's compiled (numba) loops.

``compiled(fn)`` is ``numba.njit(cache=True, nogil=True, error_model="numpy")``: machine code
is cached next to the module (or in numba's user cache directory) so that a fresh process
loads it instead of compiling again; division by zero gives ``inf`` / ``nan`` as numpy does.
Where no cache location is writable (a read-only install without a home directory), numba
raises at decoration time; the function is then compiled without a cache, in every process.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numba

__all__ = ["compiled"]

F = TypeVar("F", bound=Callable[..., Any])

_OPTIONS: dict[str, Any] = {"nogil": True, "error_model": "numpy"}


def compiled(fn: F) -> F:
    """``fn`` compiled by numba, with an on-disk cache when one can be written."""
    try:
        return numba.njit(cache=True, **_OPTIONS)(fn)  # type: ignore[no-any-return]
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return numba.njit(cache=False, **_OPTIONS)(fn)  # type: ignore[no-any-return]
