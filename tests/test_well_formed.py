"""``admission._all_well_formed`` against the version it replaced (kept here as the reference).

The fast test of an update's factors must give the reference's answer on good factors and on
factors spoiled after construction in every way the checks look at (parameters, noise, keys),
and ``check_factors`` must then raise exactly what ``check_factor`` one by one raises.
A planted bug (the noise left out of the finiteness test) must be caught by the comparison.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
import pytest

from swf_gtsam.factors import (
    BearingFactor,
    BearingRangeFactor,
    OdometryFactor,
    PriorFactor,
    RangeFactor,
)
from swf_gtsam.factors.base import PlanarFactor
from swf_gtsam.keys import MAX_KEY, is_key
from swf_gtsam.window import admission

pytestmark = [
    pytest.mark.filterwarnings("ignore::PendingDeprecationWarning"),  # np.matrix
    pytest.mark.filterwarnings("ignore::numpy.exceptions.ComplexWarning"),
]


def reference_all_well_formed(factors: Sequence[PlanarFactor]) -> bool:
    """The replaced ``_all_well_formed`` (main 587d599), verbatim."""
    try:
        arrays: list[np.ndarray] = []
        for f in factors:
            R = f.noise.sqrt_information
            if R.shape != (f.dim, f.dim) or not all(map(is_key, f.keys)):
                return False
            arrays.extend(np.ravel(value) for value in f.parameters().values())
            arrays.append(np.ravel(R))
        return bool(np.isfinite(np.concatenate(arrays)).all())
    except Exception:  # noqa: BLE001
        return False


def planted_all_well_formed(factors: Sequence[PlanarFactor]) -> bool:
    """A planted bug: the noise's entries are not tested for finiteness."""
    try:
        arrays: list[Any] = []
        for f in factors:
            R = f.noise.sqrt_information
            if R.shape != (f.dim, f.dim) or not all(map(is_key, f.keys)):
                return False
            arrays.extend(f.parameters().values())
        return bool(np.isfinite(np.concatenate(arrays, axis=None)).all())
    except Exception:  # noqa: BLE001
        return False


def _fresh(rng: np.random.Generator) -> PlanarFactor:
    k = int(rng.integers(0, 1000))
    x, lm = 8646911284551352320 + k, 7782220156096217088 + k  # gtsam symbols 'x' and 'l'
    choice = int(rng.integers(0, 6))
    if choice == 0:
        return OdometryFactor(x, x + 1, rng.normal(size=3), np.abs(rng.normal(size=3)) + 0.1)
    if choice == 1:
        return BearingFactor(x, lm, [rng.normal()], [0.05])
    if choice == 2:
        return BearingRangeFactor(x, lm, [rng.normal(), 1.0 + rng.random()], [0.05, 0.1])
    if choice == 3:
        return RangeFactor(x, lm, [1.0 + rng.random()], [0.1], sensor_offset=[0.2, 0.0])
    if choice == 4:
        return PriorFactor(lm, rng.normal(size=2), [0.1, 0.1])
    return PriorFactor(x, rng.normal(size=3), [0.1, 0.1, 0.05])


def _noise(f: PlanarFactor, R: Any) -> None:
    f.noise = dataclasses.replace(f.noise, sqrt_information=R)


#: Ways to spoil (or oddly rewrite) a factor after construction.
SPOILS: dict[str, Callable[[PlanarFactor, np.random.Generator], None]] = {
    "param nan": lambda f, r: _set_param(f, lambda a: np.where(r.random(a.shape) < 2, np.nan, a)),
    "param inf": lambda f, r: _set_param(f, lambda a: np.full_like(a, np.inf)),
    "param -inf last": lambda f, r: _set_param(f, lambda a: np.concatenate([a[:-1], [-np.inf]])),
    "param list": lambda f, r: _set_param(f, lambda a: a.tolist()),
    "param ragged": lambda f, r: _set_param(f, lambda a: [a.tolist(), [1.0]]),
    "param 0-d": lambda f, r: _set_param(f, lambda a: np.float64(a.ravel()[0])),
    "param 2-d": lambda f, r: _set_param(f, lambda a: a.reshape(1, -1)),
    "param str": lambda f, r: _set_param(f, lambda a: "abc"),
    "param object": lambda f, r: _set_param(f, lambda a: np.array([object()] * a.size)),
    "param bool": lambda f, r: _set_param(f, lambda a: np.ones(a.shape, dtype=bool)),
    "param complex": lambda f, r: _set_param(f, lambda a: a + 1j),
    "param complex nan": lambda f, r: _set_param(f, lambda a: a + complex(0, np.nan)),
    "param matrix": lambda f, r: _set_param(f, lambda a: np.matrix(a.reshape(1, -1))),
    "param none": lambda f, r: _set_param(f, lambda a: None),
    "param empty": lambda f, r: _set_param(f, lambda a: np.zeros(0)),
    "noise nan": lambda f, r: _noise(f, np.where(np.eye(f.dim) > 0, np.nan, 0.0)),
    "noise inf off-diagonal": lambda f, r: _noise(f, np.where(np.eye(f.dim) > 0, 1.0, np.inf)),
    "noise shape": lambda f, r: _noise(f, np.eye(f.dim + 1)),
    "noise flat": lambda f, r: _noise(f, np.ones(f.dim)),
    "noise list": lambda f, r: _noise(f, np.eye(f.dim).tolist()),
    "key negative": lambda f, r: _set_key(f, -5),
    "key bool": lambda f, r: _set_key(f, True),
    "key float": lambda f, r: _set_key(f, 3.0),
    "key numpy int": lambda f, r: _set_key(f, np.int64(17)),
    "key numpy uint": lambda f, r: _set_key(f, np.uint64(2**63 + 1)),
    "key at MAX_KEY": lambda f, r: _set_key(f, MAX_KEY),
    "key below MAX_KEY": lambda f, r: _set_key(f, MAX_KEY - 1),
    "key zero": lambda f, r: _set_key(f, 0),
    "key str": lambda f, r: _set_key(f, "x1"),
    "key int subclass": lambda f, r: _set_key(f, _IntLike(5)),
    "keys not iterable": lambda f, r: setattr(f, "keys", 7),
    "parameters raise": lambda f, r: setattr(f, "parameters", _raise),
    "no noise": lambda f, r: setattr(f, "noise", None),
}


#: Spoils the fast test refuses although the reference's passes them: it then leaves the
#: decision to the one-by-one checks (``np.concatenate(..., axis=None)`` fails on a matrix).
FALLS_BACK = {"param matrix"}


class _IntLike(int):
    """An ``int`` subclass (``is_key`` takes it; ``type(k) is int`` does not)."""


def _raise() -> Any:
    raise RuntimeError("parameters() failed")


def _set_param(f: PlanarFactor, how: Callable[[np.ndarray], Any]) -> None:
    params = f.parameters()
    name = sorted(params)[0]
    value = how(np.asarray(params[name], dtype=float))
    attr = {"z": "measured", "offset": "sensor_offset", "u": "measured", "prior": "prior"}
    target = attr.get(name, name)
    if not hasattr(f, target):  # a factor type storing its parameter under another name
        f.parameters = lambda: {**params, name: value}  # type: ignore[method-assign]
        return
    setattr(f, target, value)


def _set_key(f: PlanarFactor, key: Any) -> None:
    keys = list(f.keys)
    keys[-1] = key
    f.keys = tuple(keys)


def _outcome(check: Callable[[PlanarFactor], None], factors: Sequence[PlanarFactor]) -> Any:
    for f in factors:
        try:
            check(f)
        except Exception as exc:  # noqa: BLE001 - the two ways must agree on any exception
            return type(exc), str(exc)
    return None


def _cases(seed: int, n: int) -> list[list[PlanarFactor]]:
    rng = np.random.default_rng(seed)
    names = sorted(SPOILS)
    out = []
    for i in range(n):
        factors = [_fresh(rng) for _ in range(int(rng.integers(1, 12)))]
        for _ in range(int(rng.integers(0, 3)) if i % 3 else 0):
            target = factors[int(rng.integers(len(factors)))]
            try:
                SPOILS[names[int(rng.integers(len(names)))]](target, rng)
            except Exception:  # noqa: BLE001 - an earlier spoil
                # (of the same factor) made this one impossible
                pass
        out.append(factors)
    return out


def _mismatches(candidate: Callable[[Sequence[PlanarFactor]], bool], cases: Any) -> int:
    """Cases where ``candidate`` passes and the reference does not, or fails a case that holds
    no spoil of :data:`FALLS_BACK` and the reference passes."""
    bad = 0
    for fs in cases:
        got, want = candidate(fs), reference_all_well_formed(fs)
        if got and not want:
            bad += 1
        elif want and not got and not any(isinstance(_param0(f), np.matrix) for f in fs):
            bad += 1
    return bad


def _param0(f: PlanarFactor) -> Any:
    try:
        params = f.parameters()
        return params[sorted(params)[0]]
    except Exception:  # noqa: BLE001
        return None


@pytest.mark.parametrize("how", sorted(SPOILS))
@pytest.mark.parametrize("where", [0, 3, -1])
def test_each_spoil_as_the_reference(how: str, where: int) -> None:
    rng = np.random.default_rng(len(how))
    factors = [_fresh(rng) for _ in range(5)]
    SPOILS[how](factors[where], rng)
    fast = admission._all_well_formed(factors)
    if how in FALLS_BACK:
        assert not fast
    else:
        assert fast == reference_all_well_formed(factors)
    if fast:  # the one-by-one checks pass whenever the fast test does
        assert _outcome(admission.check_factor, factors) is None
    # check_factors: the one-by-one outcome, the first bad factor named
    together = _outcome(lambda _: admission.check_factors(factors), [factors[0]])
    assert together == _outcome(admission.check_factor, factors)


def test_random_updates_as_the_reference() -> None:
    cases = _cases(seed=1, n=3000)
    assert sum(reference_all_well_formed(fs) for fs in cases) > 1000  # good ones are tested
    assert sum(not reference_all_well_formed(fs) for fs in cases) > 500  # and spoiled ones
    assert _mismatches(admission._all_well_formed, cases) == 0
    for fs in cases[:600]:
        together = _outcome(lambda _, fs=fs: admission.check_factors(fs), [fs[0]])
        assert together == _outcome(admission.check_factor, fs)


def test_planted_bug_is_caught() -> None:
    assert _mismatches(planted_all_well_formed, _cases(seed=1, n=3000)) > 0
