"""``admission.admit`` / ``update_held_out`` against the versions they replaced (kept here).

Every update of real runs (the paper's window, and the map kept: re-activated landmarks,
timestamps) is captured with the state it was admitted on; the reference and the module's
``admit`` then run on copies of that state, on the update as it was and on faulty variants
(an unknown, marginalized or wrongly kinded key, a duplicate value, timestamps that go
backwards or name no value, a bad factor index, two and more new landmarks held out). The
outcome must be the same: the same exception type and message, or the same state, every
dictionary in the same order, the same objects. A planted bug must be caught.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from _streams import Driver, L, X, make_smoother, small_stream

from swf_gtsam.errors import (
    DuplicateKeyError,
    FactorIndexError,
    MarginalizedKeyError,
    TimestampError,
    UnknownKeyError,
    ValueTypeError,
)
from swf_gtsam.factors import BearingFactor, OdometryFactor
from swf_gtsam.factors.base import PlanarFactor, StateKind, key_name
from swf_gtsam.window import admission
from swf_gtsam.window.admission import UNDERCONSTRAINED_RATIO, map_keys_touched, reactivate
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.linear_system import accumulate, group_factors
from swf_gtsam.window.state import WindowState

# -- the replaced code (main 587d599), verbatim ---------------------------------------------


def reference_admit(
    st: WindowState,
    factors: list[PlanarFactor],
    values: dict[int, tuple[StateKind, np.ndarray]],
    stamps: dict[int, float],
    remove: list[int],
    *,
    timestamps_required: bool,
    held_out: Callable[[WindowState], None] | None = None,
) -> dict[int, float]:
    st.sequence += 1
    seq = st.sequence
    kinds = st.kinds
    newest_pose_time = max(
        (
            t
            for k, t in st.timestamps.items()
            if (kind := kinds.get(k)) is not None and kind.is_pose
        ),
        default=-np.inf,
    )
    for key, (kind, _x) in values.items():
        if key in st.kinds:
            where = "as a map landmark" if key in st.map_keys else "in the window"
            raise DuplicateKeyError(f"key {key_name(key)} already has a value {where}")
        if key in st.marginalized and (kind.is_pose or st.marginalized[key].is_pose):
            raise MarginalizedKeyError(
                f"key {key_name(key)}: pose was marginalized and cannot be re-admitted"
            )
        if timestamps_required and kind.is_pose and key not in stamps:
            raise TimestampError(f"key {key_name(key)}: timestamp missing (time-based window)")
        if kind.is_pose and key in stamps and stamps[key] < newest_pose_time:
            raise TimestampError(
                f"key {key_name(key)}: timestamp {stamps[key]} goes backwards (newest pose "
                f"at {newest_pose_time})"
            )
    for key, t in stamps.items():
        if key not in values and key not in st.kinds:
            raise UnknownKeyError(f"timestamp for key {key_name(key)}, which has no value")
        if key in st.timestamps and t < st.timestamps[key]:
            raise TimestampError(
                f"key {key_name(key)}: timestamp {t} goes backwards from {st.timestamps[key]}"
            )
    for slot in remove:
        if int(slot) not in st.factors:
            raise FactorIndexError(f"factorsToRemove: no active factor with index {slot}")
    reactivated = map_keys_touched(st.map_keys, factors)
    for key in stamps:
        if key in st.map_keys and key not in reactivated:
            raise TimestampError(
                f"timestamp for key {key_name(key)}, a map landmark that no factor of this "
                "update re-activates"
            )
    for f in factors:
        for key, kind in zip(f.keys, f.state_kinds, strict=True):
            have = values[key][0] if key in values else st.kinds.get(key)
            if have is None:
                if key in st.marginalized:
                    raise MarginalizedKeyError(
                        f"{f.describe()}: key {key_name(key)} was marginalized"
                        + (
                            " (give a new value to re-admit the landmark as a new track)"
                            if st.marginalized[key].is_landmark
                            else ""
                        )
                    )
                raise UnknownKeyError(f"{f.describe()}: key {key_name(key)} has no value")
            if have is not kind:
                raise ValueTypeError(
                    f"{f.describe()}: key {key_name(key)} is a {have.value}, the factor "
                    f"expects a {kind.value}"
                )
    for slot in remove:
        del st.factors[int(slot)]
    for key, (kind, x) in values.items():
        if key in st.marginalized:
            del st.marginalized[key]
            st.tracks[key] = st.tracks.get(key, 0) + 1
        else:
            st.tracks.setdefault(key, 0)
        st.estimate[key] = x
        st.kinds[key] = kind
        stamp = stamps.get(key)
        if stamp is not None:
            st.timestamps[key] = stamp
        if kind.is_pose:
            st.pose_order[key] = (seq if stamp is None else stamp, seq)
        else:
            st.entry_order[key] = seq
            st.last_seen[key] = seq
            st.held_out.add(key)
    for key, t in stamps.items():
        if key not in values:
            st.timestamps[key] = t
            if st.kinds[key].is_pose:
                st.pose_order[key] = (t, st.pose_order[key][1])
    for f in factors:
        st.factors[st.next_slot] = f
        st.next_slot += 1
        for key, kind in zip(f.keys, f.state_kinds, strict=True):
            if kind.is_landmark:
                st.last_seen[key] = seq
    offsets = reactivate(st, reactivated, factors) if reactivated else {}
    (held_out or reference_update_held_out)(st)
    return offsets


def reference_update_held_out(st: WindowState) -> None:
    if not st.held_out:
        return
    in_prior = set(st.prior.keys) if st.prior is not None else set()
    held = st.held_out
    touching = [f for f in st.factors.values() if not held.isdisjoint(f.keys)]
    keys = tuple(dict.fromkeys(k for f in touching for k in f.keys))
    layout = StateLayout(keys, tuple(st.kinds[k] for k in keys))
    x = layout.stack(st.estimate)
    groups = group_factors(touching, layout)
    for g in groups:
        g.robust, g.gaussian = [None] * len(g.factors), True
    H = accumulate(groups, layout, x, x, local=False)[0]
    for key in list(held):
        if key in layout.index:
            cols = layout.columns(key)
            eig = np.linalg.eigvalsh(H[cols, cols])
        else:
            eig = np.zeros(2)
        if key in in_prior or (eig[-1] > 0 and eig[0] > UNDERCONSTRAINED_RATIO * eig[-1]):
            held.discard(key)


def planted_admit(st: WindowState, *args: Any, **kwargs: Any) -> dict[int, float]:
    """A planted bug: ``last_seen`` of a factor's landmark is not written."""
    before = dict(st.last_seen)
    out = reference_admit(st, *args, **kwargs)
    for key in list(st.last_seen):
        if key in before and key not in args[1]:
            st.last_seen[key] = before[key]
    return out


# -- the captured updates and their faulty variants -----------------------------------------

Update = tuple[WindowState, list[PlanarFactor], dict[int, Any], dict[int, float], list[int], bool]


def _captured(policy: str, steps: int, seed: int, **kw: Any) -> list[Update]:
    out: list[Update] = []
    plain = admission.admit

    def capture(st: WindowState, factors: Any, values: Any, stamps: Any, remove: Any, **kw: Any):  # type: ignore[no-untyped-def]
        out.append((st.copy(), list(factors), dict(values), dict(stamps), list(remove),
                    kw["timestamps_required"]))  # fmt: skip
        return plain(st, factors, values, stamps, remove, **kw)

    mp = pytest.MonkeyPatch()
    mp.setattr(admission, "admit", capture)
    try:
        Driver(small_stream(steps, seed=seed), make_smoother(policy, **kw)).run()
    finally:
        mp.undo()
    return out


def _variants(update: Update, rng: np.random.Generator) -> list[Update]:
    """The update as it was and faulty or unusual variants of it."""
    st, factors, values, stamps, remove, required = update
    out = [update]
    poses = [k for k, kind in st.kinds.items() if kind.is_pose]
    landmarks = [k for k, kind in st.kinds.items() if kind.is_landmark]
    pose = poses[-1] if poses else X(0)
    gone = [k for k in st.marginalized]
    if factors:  # an unknown key, a marginalized key, a wrong kind, in a random place
        i = int(rng.integers(len(factors) + 1))
        out.append((st, factors[:i] + [BearingFactor(pose, L(7777), [0.1], [0.05])]
                    + factors[i:], values, stamps, remove, required))  # fmt: skip
        if gone:
            g = gone[int(rng.integers(len(gone)))]
            bad = (
                BearingFactor(pose, g, [0.1], [0.05])
                if st.marginalized[g].is_landmark
                else OdometryFactor(g, pose, [1.0, 0.0, 0.0], [0.1, 0.1, 0.1])
            )
            out.append((st, factors[:i] + [bad] + factors[i:], values, stamps, remove, required))
        if landmarks:
            lm = landmarks[int(rng.integers(len(landmarks)))]
            wrong = OdometryFactor(pose, lm, [1.0, 0.0, 0.0], [0.1, 0.1, 0.1])
            out.append((st, factors[:i] + [wrong] + factors[i:], values, stamps, remove, required))
    if st.kinds:  # a value for a key that has one (window or map)
        k = list(st.kinds)[int(rng.integers(len(st.kinds)))]
        out.append((st, factors, {**values, k: (st.kinds[k], st.estimate[k])}, stamps, remove,
                    required))  # fmt: skip
    if st.timestamps:  # timestamps that go backwards, a timestamp without a value
        k = next(iter(st.timestamps))
        out.append((st, factors, values, {**stamps, k: st.timestamps[k] - 1.0}, remove, required))
        new_pose = next((k for k, v in values.items() if v[0].is_pose), None)
        if new_pose is not None:
            out.append((st, factors, values, {**stamps, new_pose: -1e9}, remove, required))
            out.append((st, factors, values, {k: t for k, t in stamps.items() if k != new_pose},
                        remove, True))  # fmt: skip
    out.append((st, factors, values, {**stamps, L(8888): 1.0}, remove, required))
    if st.map_keys:  # a timestamp for a map landmark that no factor re-activates
        m = min(st.map_keys)
        out.append((st, factors, values, {**stamps, m: 1.0}, remove, required))
        # map landmarks re-activated (a loop closure), with and without a timestamp
        again = [BearingFactor(pose, k, [0.1], [0.05]) for k in sorted(st.map_keys)[:2]]
        out.append((st, factors + again, values, stamps, remove, required))
        if st.timestamps:
            t = max(st.timestamps.values())
            out.append((st, again + factors, values, {**stamps, m: t}, remove, required))
    if st.factors:  # factor indices: one removed, one that is not there
        slot = list(st.factors)[int(rng.integers(len(st.factors)))]
        out.append((st, factors, values, stamps, [slot], required))
        out.append((st, factors, values, stamps, [st.next_slot + 5], required))
    if poses:  # new landmarks that one bearing each does not fix: held out, several at once
        new = {L(5000 + j): (StateKind.POINT, st.estimate[pose][:2] + [3.0 + j, 1.0])
               for j in range(int(rng.integers(1, 4)))}  # fmt: skip
        extra = [BearingFactor(pose, k, [0.2], [0.05]) for k in new]
        out.append((st, factors + extra, {**values, **new}, stamps, remove, required))
    return out


# -- comparison ------------------------------------------------------------------------------


def _state_items(st: WindowState) -> dict[str, Any]:
    """Every field of a state, dictionaries as ordered item lists, arrays as bytes."""

    def arr(x: np.ndarray) -> tuple[Any, ...]:
        return (x.dtype.str, x.shape, x.tobytes(), id(x))

    return {
        "estimate": [(k, arr(x)) for k, x in st.estimate.items()],
        "kinds": list(st.kinds.items()),
        "timestamps": list(st.timestamps.items()),
        "factors": [(s, id(f)) for s, f in st.factors.items()],
        "next_slot": st.next_slot,
        "prior": (id(st.prior), id(st.prior_free)),
        "marginalized": list(st.marginalized.items()),
        "tracks": list(st.tracks.items()),
        "held_out": sorted(st.held_out),
        "last_seen": list(st.last_seen.items()),
        "entry_order": list(st.entry_order.items()),
        "pose_order": list(st.pose_order.items()),
        "sequence": st.sequence,
        "delta": [(k, arr(x)) for k, x in st.delta.items()],
        "map_keys": sorted(st.map_keys),
        "window_prior": (id(st.window_prior), id(st.window_prior_free)),
    }


def _outcome(admit: Callable[..., Any], update: Update) -> Any:
    st0, factors, values, stamps, remove, required = update
    st = st0.copy()  # fresh maps; estimates, factors and priors shared
    try:
        offsets = admit(st, factors, values, stamps, remove, timestamps_required=required)
    except Exception as exc:  # noqa: BLE001 - the two must agree on any exception
        return ("raised", type(exc), str(exc), _state_items(st))
    return ("admitted", offsets, _state_items(st))


def _mismatches(admit: Callable[..., Any], updates: list[Update]) -> tuple[int, dict[str, int]]:
    rng = np.random.default_rng(3)
    bad = 0
    seen = {"raised": 0, "admitted": 0, "held out": 0, "several held out": 0, "reactivated": 0}
    for update in updates:
        for variant in _variants(update, rng):
            want = _outcome(reference_admit, variant)
            bad += _outcome(admit, variant) != want
            seen[want[0]] += 1
            items = want[-1]
            seen["held out"] += bool(items["held_out"])
            seen["several held out"] += len(items["held_out"]) > 1
            seen["reactivated"] += want[0] == "admitted" and bool(want[1])
    return bad, seen


@pytest.fixture(scope="module")
def updates() -> list[Update]:
    return _captured("oc", 70, seed=3) + _captured("std", 90, seed=3, map_size=None)


def test_admit_as_the_reference(updates: list[Update]) -> None:
    bad, seen = _mismatches(admission.admit, updates)
    assert bad == 0
    # every branch was exercised: errors, admissions, landmarks held out (one and several)
    # and released, map landmarks re-activated
    assert all(n > 5 for n in seen.values()), seen


def test_update_held_out_as_the_reference(updates: list[Update]) -> None:
    """The new ``update_held_out`` inside the reference ``admit``: the same held-out sets."""

    def with_new(st: WindowState, *args: Any, **kwargs: Any) -> Any:
        return reference_admit(st, *args, held_out=admission.update_held_out, **kwargs)

    bad, _ = _mismatches(with_new, updates)
    assert bad == 0


def test_planted_bug_is_caught(updates: list[Update]) -> None:
    bad, _ = _mismatches(planted_admit, updates)
    assert bad > 0


def test_a_point_of_the_pose_kind_is_named() -> None:
    """A factor whose landmark key holds a pose: the same ValueTypeError as before."""
    sm = make_smoother("oc")
    Driver(small_stream(10, seed=1), sm).run()
    st = sm.state
    pose = max(st.pose_order, key=lambda k: st.pose_order[k])
    bad = BearingFactor(pose, pose, [0.1], [0.05])
    for admit in (admission.admit, reference_admit):
        with pytest.raises(ValueTypeError, match="is a pose, the factor expects a point"):
            admit(st.copy(), [bad], {}, {}, [], timestamps_required=False)
