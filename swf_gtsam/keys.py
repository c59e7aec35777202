"""GTSAM keys as people write them: ``x0``, ``l12`` (a symbol's character and index).

A ``gtsam.symbol("x", 0)`` key is the integer ``8646911284551352320``; messages and printed
results show it the GTSAM way, through ``gtsam.DefaultKeyFormatter``. A key that is not a
symbol (a plain small integer) prints as that integer.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import gtsam
import numpy as np

from swf_gtsam.errors import ValueTypeError

__all__ = ["MAX_KEY", "is_key", "parse_key", "format_key", "format_keys"]

#: GTSAM keys are unsigned 64-bit integers.
MAX_KEY = 2**64


def is_key(key: Any) -> bool:
    """Whether ``key`` is a GTSAM key: an integer in ``[0, 2^64)`` (not a bool, not a float)."""
    return (
        not isinstance(key, bool) and isinstance(key, int | np.integer) and 0 <= int(key) < MAX_KEY
    )


def parse_key(key: Any, where: str) -> int:
    """A GTSAM key as an ``int``; ``ValueTypeError`` naming ``where`` for anything else."""
    if not is_key(key):
        raise ValueTypeError(f"{where}: {key!r} is not a GTSAM key (an integer in [0, 2^64))")
    return int(key)


def format_key(key: int) -> str:
    """``key`` in GTSAM's symbol form, e.g. ``x0`` or ``l12``; a plain integer otherwise.

    Anything that is not a key (a negative integer, a float) prints as its ``repr``, so that
    the message about a bad key can be written.
    """
    if not is_key(key):
        return repr(key)
    return str(gtsam.DefaultKeyFormatter(int(key)))


def format_keys(keys: Iterable[int]) -> str:
    """Several keys as ``(x0, x1, l3)``."""
    return "(" + ", ".join(format_key(k) for k in keys) + ")"
