"""GTSAM keys as people write them: ``x0``, ``l12`` (a symbol's character and index).

A ``gtsam.symbol("x", 0)`` key is the integer ``8646911284551352320``; messages and printed
results show it the GTSAM way, through ``gtsam.DefaultKeyFormatter``. A key that is not a
symbol (a plain small integer) prints as that integer.
"""

from __future__ import annotations

from collections.abc import Iterable

import gtsam

__all__ = ["format_key", "format_keys"]


def format_key(key: int) -> str:
    """``key`` in GTSAM's symbol form, e.g. ``x0`` or ``l12``; a plain integer otherwise."""
    return str(gtsam.DefaultKeyFormatter(int(key)))


def format_keys(keys: Iterable[int]) -> str:
    """Several keys as ``(x0, x1, l3)``."""
    return "(" + ", ".join(format_key(k) for k in keys) + ")"
