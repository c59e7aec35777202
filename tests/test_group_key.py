"""``PlanarFactor.group_key`` (a :class:`~swf_gtsam.derived.derived` attribute) against its
definition.

The window groups each new factor by its stacking key, computed once per factor and kept in
its ``__dict__``. For every factor type (the package's, a wrapped GTSAM factor whose key
changes when its kinds are bound or its relativity is set, subclasses that define the key
otherwise), read once or twice and again after the key is dropped, the key must be its
definition's (``(*signature, state_kinds)``, or the subclass's), and the grouping of random
factor lists must be the definition's. A planted bug (the class's own definition ignored)
must be caught.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import gtsam
import numpy as np

from swf_gtsam.factors import (
    BearingFactor,
    BearingRangeFactor,
    OdometryFactor,
    PriorFactor,
    RangeFactor,
)
from swf_gtsam.factors.base import PlanarFactor, StateKind
from swf_gtsam.factors.gtsam_factor import GtsamFactor


class _OwnKey(BearingFactor):
    """A factor type whose stacking key is a plain property (not cached)."""

    @property
    def group_key(self) -> tuple[Any, ...]:  # type: ignore[override]
        return (type(self), "own", self.state_kinds)


class _OtherCached(BearingFactor):
    """A factor type whose stacking key is its own cached property."""

    @functools.cached_property
    def group_key(self) -> tuple[Any, ...]:
        return (type(self), "other", self.state_kinds)


class _Inherits(OdometryFactor):
    """A subclass that keeps the package's cached key."""


def planted_group_key(f: PlanarFactor) -> tuple[Any, ...]:
    """A planted bug: the base class's function for every factor."""
    store = f.__dict__
    if "group_key" not in store:
        store["group_key"] = vars(PlanarFactor)["group_key"].func(f)
    return store["group_key"]  # type: ignore[no-any-return]


def _definition(f: PlanarFactor) -> tuple[Any, ...]:
    """The stacking key as each class defines it, computed afresh."""
    if isinstance(f, _OwnKey):
        return (_OwnKey, "own", f.state_kinds)
    if isinstance(f, _OtherCached):
        return (_OtherCached, "other", f.state_kinds)
    return (*f.signature, f.state_kinds)


def _generic(rng: np.random.Generator) -> GtsamFactor:
    noise = gtsam.noiseModel.Isotropic.Sigma(6, 0.1)
    return GtsamFactor(gtsam.PriorFactorPose3(int(rng.integers(1000)), gtsam.Pose3(), noise))


def _factor(rng: np.random.Generator) -> PlanarFactor:
    a, b = (int(k) for k in rng.integers(0, 1000, size=2))
    makers: list[Callable[[], PlanarFactor]] = [
        lambda: OdometryFactor(a, b, rng.normal(size=3), [0.1, 0.1, 0.02]),
        lambda: BearingFactor(a, b, [0.1], [0.05]),
        lambda: BearingRangeFactor(a, b, [0.1, 2.0], [0.05, 0.1]),
        lambda: RangeFactor(a, b, [2.0], [0.1]),
        lambda: PriorFactor(a, rng.normal(size=3), [0.1, 0.1, 0.05]),
        lambda: PriorFactor(b, rng.normal(size=2), [0.1, 0.1]),
        lambda: _OwnKey(a, b, [0.1], [0.05]),
        lambda: _OtherCached(a, b, [0.1], [0.05]),
        lambda: _Inherits(a, b, rng.normal(size=3), [0.1, 0.1, 0.02]),
        lambda: _generic(rng),
    ]
    return makers[int(rng.integers(len(makers)))]()


def _grouping(key: Callable[[PlanarFactor], Any], factors: list[PlanarFactor]) -> Any:
    """The factors' positions by key, in order (the stacking of ``_by_signature``)."""
    out: dict[Any, list[int]] = {}
    for i, f in enumerate(factors):
        out.setdefault(key(f), []).append(i)
    return list(out.items())


def _mismatches(key: Callable[[PlanarFactor], Any], n: int) -> int:
    """Random factor lists made twice (equal, separate objects), keyed both ways."""
    rng_a, rng_b, order = (np.random.default_rng(12), np.random.default_rng(12),
                           np.random.default_rng(13))  # fmt: skip
    bad = 0
    for _ in range(n):
        size = int(order.integers(1, 8))
        mine = [_factor(rng_a) for _ in range(size)]
        theirs = [_factor(rng_b) for _ in range(size)]
        for f in mine[: int(order.integers(size + 1))]:  # some read once before
            _ = key(f)
        bad += _grouping(key, mine) != _grouping(_definition, theirs)
        for f, g in zip(mine, theirs, strict=True):  # a wrapped factor's key changes
            if isinstance(f, GtsamFactor) and isinstance(g, GtsamFactor):
                f.bind((StateKind.POSE3,))
                g.bind((StateKind.POSE3,))
                bad += key(f) != _definition(g)
                f.set_relative(not bool(f.relative), "declared")
                g.set_relative(not bool(g.relative), "declared")
                bad += key(f) != _definition(g)
    return bad


def test_group_key_is_its_definition() -> None:
    assert _mismatches(lambda f: f.group_key, 3000) == 0


def test_stored_in_the_factor_and_read_from_there() -> None:
    f = BearingFactor(1, 2, [0.1], [0.05])
    key = f.group_key
    assert f.__dict__["group_key"] is key and f.group_key is key
    g = _OwnKey(1, 2, [0.1], [0.05])
    assert g.group_key == (_OwnKey, "own", g.state_kinds) and "group_key" not in g.__dict__


def test_planted_bug_is_caught() -> None:
    assert _mismatches(planted_group_key, 3000) > 0
