"""``BatchMap.add`` checks each factor key against the known and the new values (no set copy)."""

from __future__ import annotations

import numpy as np
import pytest

from swf_gtsam.batch import BatchMap
from swf_gtsam.errors import DuplicateKeyError, UnknownKeyError
from swf_gtsam.factors import BearingFactor, OdometryFactor, PlanarFactor, StateKind


def _reference_check(batch: BatchMap, factors: list[PlanarFactor], new: list) -> str | None:  # type: ignore[type-arg]
    """The rule as written before: the message of the first bad key, or None."""
    for key, _, _ in new:
        if key in batch.kinds:
            return "duplicate"
    known = set(batch.kinds) | {k for k, _, _ in new}
    for f in factors:
        for k in f.keys:
            if k not in known:
                return f"{f.describe()}: key"
    return None


def _random_step(rng: np.random.Generator, n_known: int) -> tuple[list[PlanarFactor], list]:  # type: ignore[type-arg]
    fresh = [
        (n_known + j, StateKind.POSE, rng.normal(size=3)) for j in range(int(rng.integers(0, 3)))
    ]
    if rng.random() < 0.1 and n_known:  # a key given a value twice
        fresh.append((int(rng.integers(n_known)), StateKind.POSE, rng.normal(size=3)))
    top = n_known + len(fresh) + 2  # keys up to 2 past the values: some have none
    factors: list[PlanarFactor] = []
    for _ in range(int(rng.integers(0, 4))):
        a, b = (int(k) for k in rng.integers(0, top, size=2))
        if a == b:
            continue
        if rng.random() < 0.5:
            factors.append(OdometryFactor(a, b, rng.normal(size=3), np.eye(3)))
        else:
            factors.append(BearingFactor(a, b, rng.normal(size=1), np.eye(1)))
    return factors, fresh


@pytest.mark.parametrize("seed", range(4))
def test_add_raises_exactly_where_the_set_rule_did(seed: int) -> None:
    rng = np.random.default_rng(seed)
    batch = BatchMap()
    batch.add([], [(0, StateKind.POSE, np.zeros(3))])
    outcomes = set()
    for _ in range(300):
        factors, fresh = _random_step(rng, len(batch.kinds))
        want = _reference_check(batch, factors, fresh)
        before = (dict(batch.kinds), len(batch.factors), len(batch._pending))
        if want is None:
            batch.add(factors, fresh)
            outcomes.add("added")
            continue
        error = DuplicateKeyError if want == "duplicate" else UnknownKeyError
        with pytest.raises(error) as info:
            batch.add(factors, fresh)
        if want != "duplicate":
            assert str(info.value).startswith(want)  # the same first factor named
        assert (dict(batch.kinds), len(batch.factors), len(batch._pending)) == before
        outcomes.add(want if want == "duplicate" else "unknown")
    assert outcomes == {"added", "duplicate", "unknown"}
