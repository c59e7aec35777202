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

#: GTSAM keys are unsigned 64-bit integers; the window stores them in ``int64`` arrays, so it
#: takes the keys below ``2^63`` (every symbol whose character is ASCII, ``x0`` to ``\x7f...``).
MAX_KEY = 2**63


def is_key(key: Any) -> bool:
    """Whether ``key`` is a key the window takes: an integer in ``[0, 2^63)``, not a bool or float.

    GTSAM's keys go up to ``2^64``; the upper half (symbols with a character above ``0x7f``)
    does not fit the window's ``int64`` key arrays and is refused by name (:func:`parse_key`).
    """
    return (
        not isinstance(key, bool) and isinstance(key, int | np.integer) and 0 <= int(key) < MAX_KEY
    )


def parse_key(key: Any, where: str) -> int:
    """A key as an ``int``; ``ValueTypeError`` naming ``where`` and the key for anything else."""
    if not is_key(key):
        if not isinstance(key, bool) and isinstance(key, int | np.integer) and 0 <= key < 2**64:
            raise ValueTypeError(
                f"{where}: key {int(key)} is at least 2^63 (a symbol character above 0x7f); "
                "the window stores keys as int64 and takes keys in [0, 2^63)"
            )
        raise ValueTypeError(f"{where}: {key!r} is not a GTSAM key (an integer in [0, 2^64))")
    return int(key)


def format_key(key: int) -> str:
    """``key`` in GTSAM's symbol form, e.g. ``x0`` or ``l12``; a plain integer otherwise.

    Anything that is not a key (a negative integer, a float) prints as its ``repr``, so that
    the message about a bad key can be written.
    """
    if not is_key(key):
        return repr(key)
    try:
        return str(gtsam.DefaultKeyFormatter(int(key)))
    except UnicodeDecodeError:  # a symbol character above 0x7f: GTSAM's text is not UTF-8
        return str(int(key))


def format_keys(keys: Iterable[int]) -> str:
    """Several keys as ``(x0, x1, l3)``."""
    return "(" + ", ".join(format_key(k) for k in keys) + ")"
