"""The one decorator for the package's compiled (numba) loops.

``compiled(fn)`` is ``numba.njit(cache=True, nogil=True, error_model="numpy")``: machine code
is cached next to the module (or in numba's user cache directory) so that a fresh process
loads it instead of compiling again; division by zero gives ``inf`` / ``nan`` as numpy does.
Where no cache location is writable (a read-only install without a home directory), numba
raises at decoration time; the function is then compiled without a cache, in every process.

``compiled(inline=True)`` is for the small helpers of compiled loops: numba inlines them into
their compiled callers (``inline="always"``), so that a call does not pass its array
arguments (which costs more than such a helper's arithmetic); the arithmetic is unchanged,
bit for bit.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numba

__all__ = ["compiled"]

F = TypeVar("F", bound=Callable[..., Any])

_OPTIONS: dict[str, Any] = {"nogil": True, "error_model": "numpy"}


def compiled(fn: F | None = None, *, inline: bool = False) -> Any:
    """``fn`` compiled by numba, with an on-disk cache when one can be written.

    Without ``fn`` (``compiled(inline=True)``), the decorator with those options.
    """
    if fn is None:
        return lambda f: compiled(f, inline=inline)
    options = dict(_OPTIONS, inline="always") if inline else _OPTIONS
    try:
        return numba.njit(cache=True, **options)(fn)  # type: ignore[no-any-return]
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return numba.njit(cache=False, **options)(fn)  # type: ignore[no-any-return]
