"""Admission: parse and check an update's factors, values and timestamps, then insert them.

Every check runs before anything is written (design page section 4): a bad factor, key, value
or timestamp raises the named :class:`~swf_gtsam.SwfError` and leaves the window as it was.
A new landmark starts *held out* of the solve until its measurements fix it
(:func:`update_held_out`); a marginalized landmark key given a new value is re-admitted as a
new track; a factor on a map landmark re-activates it (:func:`reactivate`, design page 9).
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from typing import Any

import gtsam
import numpy as np

from swf_gtsam import value_types
from swf_gtsam.errors import (
    DuplicateKeyError,
    FactorIndexError,
    MarginalizedKeyError,
    NoiseModelError,
    NonFiniteError,
    TimestampError,
    UnknownKeyError,
    UnsupportedFactorError,
    ValueTypeError,
)
from swf_gtsam.factors.base import PlanarFactor, StateKind, key_name, state_from_value
from swf_gtsam.factors.convert import from_gtsam
from swf_gtsam.keys import MAX_KEY, is_key, parse_key
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.linear_system import accumulate, group_factors
from swf_gtsam.window.state import WindowState

__all__ = [
    "UNDERCONSTRAINED_RATIO",
    "parse_factors",
    "parse_values",
    "parse_timestamps",
    "parse_factor_indices",
    "parse_key",
    "is_key",
    "check_factor",
    "check_factors",
    "read_gtsam_value",
    "admit",
    "update_held_out",
]

#: A landmark is held out of the solve while its measurement information is this close to
#: singular (smallest / largest eigenvalue of its 2x2 block): one bearing gives exactly 0.
UNDERCONSTRAINED_RATIO = 1e-8


def parse_factors(new_factors: Any) -> list[PlanarFactor]:
    """``newFactors`` (a graph, one factor or an iterable) as checked package factors."""
    if new_factors is None:
        return []
    items: list[Any]
    if isinstance(new_factors, gtsam.NonlinearFactorGraph):
        items = [new_factors.at(i) for i in range(new_factors.size())]
    elif isinstance(new_factors, PlanarFactor):
        items = [new_factors]
    else:
        try:
            items = list(new_factors)
        except TypeError as exc:
            raise UnsupportedFactorError(
                f"newFactors must be a NonlinearFactorGraph or an iterable of factors, got "
                f"{type(new_factors).__name__}"
            ) from exc
    out = [from_gtsam(f) for f in items if f is not None]
    check_factors(out)
    return out


#: Value types of 2 or 3 numbers that are not a ``Pose2`` / ``Point2`` (:func:`parse_values`).
_NOT_BY_SIZE = (gtsam.Pose3, gtsam.Rot2, gtsam.Rot3)


def parse_values(new_theta: Any) -> dict[int, tuple[StateKind, np.ndarray]]:
    """``newTheta`` (a ``gtsam.Values`` or a mapping) as key -> (kind, vector)."""
    out: dict[int, tuple[StateKind, np.ndarray]] = {}
    if new_theta is None:
        return out
    if isinstance(new_theta, gtsam.Values):
        for raw in new_theta.keys():
            key = int(raw)
            if key >= MAX_KEY:  # a uint64 from GTSAM: only the upper half can fail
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
        if isinstance(value, _NOT_BY_SIZE) or (size := np.size(value)) not in (2, 3):
            out[key] = value_types.from_gtsam_value(value, key)
            continue
        # as before the generic types: a 3-vector in a mapping is a Pose2 [x, y, phi]
        kind = StateKind.POSE if size == 3 or isinstance(value, gtsam.Pose2) else StateKind.POINT
        out[key] = (kind, state_from_value(value, kind, key))
    return out


def parse_timestamps(timestamps: Any) -> dict[int, float]:
    """``timestamps`` (a mapping or pairs) as key -> finite float."""
    if timestamps is None:
        return {}
    items = timestamps.items() if hasattr(timestamps, "items") else timestamps
    out = {}
    try:
        pairs = [(k, t) for k, t in items]
    except (TypeError, ValueError) as exc:
        raise TimestampError(
            f"timestamps must be a mapping key -> time, got {type(timestamps).__name__}"
        ) from exc
    for raw_key, raw_t in pairs:
        key = parse_key(raw_key, "timestamps")
        if isinstance(raw_t, bool) or not isinstance(raw_t, int | float | np.integer | np.floating):
            raise TimestampError(f"key {key_name(key)}: timestamp must be a number, got {raw_t!r}")
        t = float(raw_t)
        if not np.isfinite(t):
            raise TimestampError(f"key {key_name(key)}: timestamp is not finite ({t})")
        out[key] = t
    return out


def admit(
    st: WindowState,
    factors: list[PlanarFactor],
    values: dict[int, tuple[StateKind, np.ndarray]],
    stamps: dict[int, float],
    remove: list[int],
    *,
    timestamps_required: bool,
) -> dict[int, float]:
    """Check an update's values, timestamps, removals and factors, then insert them.

    Nothing changes unless every check passes (the named error of the first that fails).
    ``timestamps_required``: every new pose needs a timestamp (a time-based window); a
    landmark without one never leaves by the lag (GTSAM marginalizes no key without one).
    New landmarks start held out; :func:`update_held_out` then admits those that are fixed.
    Map landmarks with a new factor are re-activated (:func:`reactivate`); returns, per
    re-activated key, the distance from its estimate to its prior estimate.
    """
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
    kind_of = st.kinds.get  # a key of ``values`` is not in ``kinds`` (checked above)
    seen: list[int] = []  # the landmark keys of the factors, in order (``last_seen``)
    for f in factors:
        for key, kind in zip(f.keys, f.state_kinds, strict=True):
            have = kind_of(key)
            if have is None and (value := values.get(key)) is not None:
                have = value[0]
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
            if kind.is_landmark:
                seen.append(key)
    # -- all checks passed: apply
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
    slot = st.next_slot
    st.factors.update(zip(range(slot, slot + len(factors)), factors, strict=True))
    st.next_slot = slot + len(factors)
    st.last_seen.update(dict.fromkeys(seen, seq))
    offsets = reactivate(st, reactivated, factors) if reactivated else {}
    update_held_out(st)
    return offsets


def map_keys_touched(map_keys: set[int], factors: list[PlanarFactor]) -> list[int]:
    """The map landmarks that ``factors`` touch, ascending."""
    if not map_keys:
        return []
    return sorted({k for f in factors for k in f.keys if k in map_keys})


def reactivate(st: WindowState, keys: list[int], factors: list[PlanarFactor]) -> dict[int, float]:
    """Map landmarks ``keys`` become window landmarks again (a loop closure).

    Same key, same estimate. A timestamp given in the update is kept; otherwise (if any) the
    newest timestamp of the poses of its new factors, so that a time-lag window keeps it as
    long as those poses. Returns, per key, the distance from its estimate to its prior
    estimate ``x_breve`` (PL's and OC's Jacobian point for it).
    """
    assert st.prior is not None
    offsets = {}
    for key in keys:
        st.map_keys.discard(key)
        offsets[key] = float(np.linalg.norm(st.estimate[key] - st.prior.prior_estimates[key]))
        if key in st.timestamps:
            continue
        times = [
            st.timestamps[k]
            for f in factors
            if key in f.keys
            for k, kind in zip(f.keys, f.state_kinds, strict=True)
            if kind.is_pose and k in st.timestamps
        ]
        if times:
            st.timestamps[key] = max(times)
    return offsets


def update_held_out(st: WindowState) -> None:
    """Hold out landmarks whose measurements do not fix them (checked at the estimate).

    A held-out landmark's information is the 2x2 diagonal block of the Gauss-Newton
    Hessian of the factors on it (global error state, at the estimate), without robust
    reweighting: whether measurements fix a landmark does not depend on their residuals.
    """
    if not st.held_out:
        return
    in_prior = set(st.prior.keys) if st.prior is not None else set()
    held = st.held_out
    if len(held) == 1:  # the usual case: a tuple's ``in`` is the cheaper test
        (one,) = held
        touching = [f for f in st.factors.values() if one in f.keys]
    else:
        touching = [f for f in st.factors.values() if not held.isdisjoint(f.keys)]
    keys = tuple(dict.fromkeys(itertools.chain.from_iterable([f.keys for f in touching])))
    layout = StateLayout(keys, tuple(map(st.kinds.__getitem__, keys)))
    x = layout.stack(st.estimate)
    groups = group_factors(touching, layout)
    for g in groups:  # fresh groups (no cache): made Gaussian in place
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


def read_gtsam_value(values: gtsam.Values, key: int) -> tuple[StateKind, np.ndarray]:
    """The kind and stored array of a value in ``values`` (:func:`value_types.read_value`)."""
    return value_types.read_value(values, key)


def parse_factor_indices(indices: Any) -> list[int]:
    """``factorsToRemove`` as integers; ``FactorIndexError`` naming a bad entry."""
    try:
        items = list(indices)
    except TypeError as exc:
        raise FactorIndexError(
            f"factorsToRemove must be a sequence of indices, got {indices!r}"
        ) from exc
    out = []
    for i in items:
        if isinstance(i, bool) or not isinstance(i, int | np.integer):
            raise FactorIndexError(f"factorsToRemove: {i!r} is not a factor index")
        out.append(int(i))
    return out


def check_factors(factors: Sequence[PlanarFactor]) -> None:
    """:func:`check_factor` of every factor, in order: the first failure's named error.

    One test of all the factors' parameters and noise together first (one finiteness test of
    their entries, shapes and keys); only when it fails, or cannot be made, are the factors
    checked one by one, which names the first bad one.
    """
    if len(factors) > 1 and _all_well_formed(factors):
        return
    for f in factors:
        check_factor(f)


def _all_well_formed(factors: Sequence[PlanarFactor]) -> bool:
    """Whether :func:`check_factor` passes for every factor (False: any doubt).

    Every noise is ``dim x dim``, every key an ``int`` in ``[0, MAX_KEY)`` (anything else:
    :func:`is_key`), and the parameters and noise entries, flattened by one concatenation
    (``axis=None``), are finite.
    """
    try:
        arrays: list[Any] = []
        keys: list[Any] = []
        add_arrays, add_array, add_keys = arrays.extend, arrays.append, keys.extend
        for f in factors:
            R = f.noise.sqrt_information
            if R.shape != (f.dim, f.dim):
                return False
            add_arrays(f.parameters().values())
            add_array(R)
            add_keys(f.keys)
        for key in keys:
            if (type(key) is not int or not 0 <= key < MAX_KEY) and not is_key(key):
                return False
        return bool(np.isfinite(np.concatenate(arrays, axis=None)).all())
    except Exception:  # noqa: BLE001 - the one-by-one checks decide and name the error
        return False


def check_factor(f: PlanarFactor) -> None:
    """A factor's measurement and noise are finite and well-shaped (also if mutated later)."""
    for name, value in f.parameters().items():
        if not np.isfinite(value).all():
            raise NonFiniteError(
                f"{f.describe()}: {name} is not finite: {np.asarray(value).tolist()}"
            )
    R = f.noise.sqrt_information
    if R.shape != (f.dim, f.dim) or not np.isfinite(R).all():
        raise NoiseModelError(
            f"{f.describe()}: square-root information must be finite {f.dim}x{f.dim}, got "
            f"{np.asarray(R).tolist()}"
        )
    for key in f.keys:
        if not is_key(key):  # described only when it fails: describing costs more than checking
            parse_key(key, f.describe())
