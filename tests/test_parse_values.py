"""``admission.parse_values`` against the version it replaced (kept here as the reference).

The module sizes a mapping's value once (``np.size``) where the reference sized it twice. On
random mappings of every value form (numpy vectors of 1-12 entries, lists, tuples, GTSAM
values, floats, ints, strings, objects, NaNs, bad keys) and on ``gtsam.Values`` both must give
the same result (keys, order, kinds, arrays: dtype, shape, bytes) or the same exception and
message. A planted bug (a 2-vector read as a pose) must be caught.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

import gtsam
import numpy as np

from swf_gtsam import value_types
from swf_gtsam.errors import ValueTypeError
from swf_gtsam.factors.base import StateKind, state_from_value
from swf_gtsam.keys import MAX_KEY, parse_key
from swf_gtsam.window import admission
from swf_gtsam.window.admission import read_gtsam_value


def reference_parse_values(new_theta: Any) -> dict[int, tuple[StateKind, np.ndarray]]:
    """The replaced ``parse_values``, verbatim."""
    out: dict[int, tuple[StateKind, np.ndarray]] = {}
    if new_theta is None:
        return out
    if isinstance(new_theta, gtsam.Values):
        for raw in new_theta.keys():
            key = int(raw)
            if key >= MAX_KEY:
                parse_key(key, "newTheta")
            out[key] = read_gtsam_value(new_theta, key)
        return out
    if not isinstance(new_theta, Mapping):
        raise ValueTypeError(
            f"newTheta must be a gtsam.Values or a mapping key -> value, got "
            f"{type(new_theta).__name__}"
        )
    for raw_key, value in new_theta.items():
        key = parse_key(raw_key, "newTheta")
        if isinstance(value, gtsam.Pose3 | gtsam.Rot2 | gtsam.Rot3) or np.size(value) not in (2, 3):
            out[key] = value_types.from_gtsam_value(value, key)
            continue
        kind = (
            StateKind.POSE
            if isinstance(value, gtsam.Pose2) or np.size(value) == 3
            else (StateKind.POINT)
        )
        out[key] = (kind, state_from_value(value, kind, key))
    return out


def planted_parse_values(new_theta: Any) -> dict[int, tuple[StateKind, np.ndarray]]:
    """A planted bug: every mapping entry of 2 or 3 numbers read as a pose."""
    out = reference_parse_values(new_theta)
    if isinstance(new_theta, dict):
        for key, value in new_theta.items():
            if np.size(value) == 2 and not isinstance(value, gtsam.Rot2):
                try:
                    out[int(key)] = (StateKind.POSE, state_from_value(value, StateKind.POSE, 0))
                except Exception:  # noqa: BLE001
                    out[int(key)] = (StateKind.POSE, np.zeros(3))
    return out


class _Sized:
    """An object numpy sizes as 3 entries that are not numbers."""

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        return np.array(["a", "b", "c"])


class _Unsizable:
    """An object whose conversion to an array fails."""

    def __array__(self, dtype: Any = None, copy: Any = None) -> np.ndarray:
        raise RuntimeError("no array")


def _value(rng: np.random.Generator) -> Any:
    n = int(rng.integers(1, 13))
    choice = int(rng.integers(16))
    x = rng.normal(size=n)
    if choice < 4:
        return rng.normal(size=int(rng.choice([2, 3])))
    if choice == 4:
        return x
    if choice == 5:
        return x.tolist()
    if choice == 6:
        return tuple(rng.normal(size=int(rng.choice([2, 3]))).tolist())
    if choice == 7:
        return gtsam.Pose2(*rng.normal(size=3))
    if choice == 8:
        return gtsam.Point2(*rng.normal(size=2))
    if choice == 9:
        return [gtsam.Pose3(), gtsam.Rot2(0.3), gtsam.Rot3(), gtsam.Point3(1.0, 2.0, 3.0)][
            int(rng.integers(4))
        ]
    if choice == 10:
        return float(rng.normal())
    if choice == 11:
        bad = rng.normal(size=int(rng.choice([2, 3])))
        bad[int(rng.integers(bad.size))] = [np.nan, np.inf][int(rng.integers(2))]
        return bad
    if choice == 12:
        return ["a", "b", "c"][: int(rng.integers(1, 4))]
    if choice == 13:
        return [_Sized(), _Unsizable(), object(), None][int(rng.integers(4))]
    if choice == 14:
        return rng.normal(size=(1, int(rng.choice([2, 3]))))
    return rng.integers(-5, 5, size=int(rng.choice([2, 3])))


def _key(rng: np.random.Generator) -> Any:
    if rng.random() < 0.95:
        return int(rng.integers(0, 2**62))
    return [-1, 2**63, 1.5, "x1", True, np.int64(7)][int(rng.integers(6))]


def _outcome(parse: Callable[[Any], Any], theta: Any) -> Any:
    try:
        got = parse(theta)
    except Exception as exc:  # noqa: BLE001 - the two must agree on any exception
        return ("raised", type(exc), str(exc))
    return [(k, kind, x.dtype.str, x.shape, x.tobytes()) for k, (kind, x) in got.items()]


def _mismatches(parse: Callable[[Any], Any], n: int) -> int:
    rng = np.random.default_rng(9)
    bad = 0
    for _ in range(n):
        theta = {_key(rng): _value(rng) for _ in range(int(rng.integers(0, 5)))}
        bad += _outcome(parse, theta) != _outcome(reference_parse_values, theta)
    return bad


def test_mappings_as_the_reference() -> None:
    assert _mismatches(admission.parse_values, 6000) == 0


def test_the_mappings_are_varied() -> None:
    """Good mappings and every failure are among the cases."""
    rng = np.random.default_rng(9)
    kinds, errors = set(), set()
    for _ in range(6000):
        theta = {_key(rng): _value(rng) for _ in range(int(rng.integers(0, 5)))}
        out = _outcome(reference_parse_values, theta)
        if out and out[0] == "raised":
            errors.add(out[1].__name__)
        else:
            kinds.update(kind for _, kind, *_ in out)
    assert {StateKind.POSE, StateKind.POINT, StateKind.POSE3, StateKind.ROT2} <= kinds
    assert {"ValueTypeError", "NonFiniteError"} <= errors


def test_values_and_other_inputs_as_the_reference() -> None:
    values = gtsam.Values()
    values.insert(1, gtsam.Pose2(1.0, 2.0, 0.3))
    values.insert(2, gtsam.Point2(3.0, 4.0))
    values.insert(3, gtsam.Pose3())
    for theta in (values, None, {}, [1, 2], 5, "abc"):
        assert _outcome(admission.parse_values, theta) == _outcome(reference_parse_values, theta)


def test_planted_bug_is_caught() -> None:
    assert _mismatches(planted_parse_values, 6000) > 0
