"""``admission.check_factors``: one test of all of an update's factors, else one by one.

Its result must be exactly :func:`admission.check_factor` of each factor in order: nothing
for good factors, else the first bad factor's named error (factors mutated after their
construction, wrong noise shapes, bad keys), and an update with such a factor leaves the
smoother as it was.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest
from _streams import Driver, L, X, assert_same_snapshot, make_smoother, small_stream, snapshot

from swf_gtsam.errors import NoiseModelError, NonFiniteError
from swf_gtsam.factors import BearingFactor, BearingRangeFactor, OdometryFactor, PriorFactor
from swf_gtsam.window import admission


def _factors() -> list[Any]:
    return [
        OdometryFactor(X(3), X(4), [0.5, 0.0, 0.1], [0.1, 0.1, 0.05]),
        BearingRangeFactor(X(4), L(1), [0.1, 2.0], [0.05, 0.1]),
        BearingFactor(X(4), L(2), [0.3], [0.05]),
        PriorFactor(L(3), np.array([1.0, 2.0]), [0.1, 0.1]),
        BearingRangeFactor(X(4), L(5), [0.2, 3.0], [0.05, 0.1], sensor_offset=[0.1, 0.0]),
    ]


def _one_by_one(factors: list[Any]) -> tuple[type, str] | None:
    """What the checks one by one raise (any exception: the two ways must agree on it)."""
    for f in factors:
        try:
            admission.check_factor(f)
        except Exception as exc:  # noqa: BLE001
            return type(exc), str(exc)
    return None


def _together(factors: list[Any]) -> tuple[type, str] | None:
    try:
        admission.check_factors(factors)
    except Exception as exc:  # noqa: BLE001
        return type(exc), str(exc)
    return None


def _spoil(f: Any, how: str) -> None:
    if how == "measured nan":
        f.measured = np.full_like(f.measured, np.nan)
    elif how == "offset inf":
        f.sensor_offset = np.array([np.inf, 0.0])
    elif how == "noise nan":  # a copy of the noise: noise models may be shared
        R = f.noise.sqrt_information.copy()
        R[0, 0] = np.nan
        f.noise = dataclasses.replace(f.noise, sqrt_information=R)
    elif how == "noise shape":
        f.noise = dataclasses.replace(f.noise, sqrt_information=np.eye(f.dim + 1))
    elif how == "key":
        f.keys = (f.keys[0], -5)


def test_good_factors_pass() -> None:
    factors = _factors()
    assert _together(factors) is None
    assert _one_by_one(factors) is None


@pytest.mark.parametrize("how", ["measured nan", "offset inf", "noise nan", "noise shape", "key"])
@pytest.mark.parametrize("first", [1, 2, 4])
def test_first_bad_factor_named(how: str, first: int) -> None:
    factors = _factors()
    if how == "offset inf" and not hasattr(factors[first], "sensor_offset"):
        first = 1
    _spoil(factors[first], how)
    if first != 4:
        _spoil(factors[4], "measured nan")  # a later bad one: the first is named
    expected = _one_by_one(factors)
    assert expected is not None
    assert _together(factors) == expected
    if how in ("measured nan", "offset inf"):
        assert expected[0] is NonFiniteError
    elif how.startswith("noise"):
        assert expected[0] is NoiseModelError


def test_update_with_a_mutated_factor_is_rejected_unchanged() -> None:
    driver = Driver(small_stream(30, seed=2), make_smoother("oc"))
    driver.run()
    sm = driver.smoother
    before = snapshot(sm)
    newest = max(sm.state.pose_order, key=lambda k: sm.state.pose_order[k])
    landmark = next(k for k, kind in sm.state.kinds.items() if kind.is_landmark)
    good = BearingRangeFactor(newest, landmark, [0.1, 2.0], [0.05, 0.1])
    bad = BearingRangeFactor(newest, landmark, [0.2, 2.0], [0.05, 0.1])
    bad.measured = np.array([np.nan, 2.0])
    with pytest.raises(NonFiniteError, match="nan"):
        sm.update([good, bad, good])
    assert_same_snapshot(before, snapshot(sm))
