"""Factors stacked by signature for vectorized evaluation (:class:`FactorGroup`).

A window's factors are grouped by type, residual dimension and state kinds; each group holds
the stacked measurement parameters, square-root informations and keys of its factors and their
rows in a :class:`~swf_gtsam.window.layout.StateLayout`. :class:`GroupCache` and
:func:`extend_groups` reuse the stacks of the factors that stay from one update to the next.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from swf_gtsam.compiled import compiled
from swf_gtsam.factors.base import PlanarFactor, StateKind, stack_parameters
from swf_gtsam.window.layout import StateLayout

__all__ = [
    "FactorGroup",
    "GroupCache",
    "group_factors",
    "extend_groups",
    "slot_dims",
    "slot_columns",
    "block_positions",
]


@dataclass
class FactorGroup:
    """All factors of one signature, stacked for vectorized evaluation.

    ``node`` holds the layout indices of the keys, so a group belongs to the layout it was
    built for; the scatter indices of its normal-equation blocks are computed once per group
    (:meth:`scatter`) and reused by every iteration.
    """

    cls: type[PlanarFactor]
    factors: list[PlanarFactor]
    kinds: tuple[StateKind, ...]
    params: dict[str, np.ndarray]
    keys: np.ndarray
    node: np.ndarray
    sqrt_information: np.ndarray
    robust: list[Any]
    _scatter: dict[int, tuple[np.ndarray, np.ndarray]] = field(
        default_factory=dict, repr=False, compare=False
    )
    _columns: dict[int, np.ndarray] = field(default_factory=dict, repr=False, compare=False)
    #: No robust model in the group (plain Gaussian errors).
    gaussian: bool = field(init=False, default=True, repr=False)
    #: Type code and packed parameters for :mod:`swf_gtsam.factors.kernels`, or None
    #: (:meth:`PlanarFactor.kernel_inputs`).
    kernel: tuple[int, np.ndarray] | None = field(default=None, repr=False)
    #: The factors' stacking key (``PlanarFactor.group_key``); None: derived from the group.
    sig: tuple[Any, ...] | None = field(default=None, repr=False)
    #: Column offset in the per-factor ``J`` of each pose slot (-1 for a point).
    pose_columns: np.ndarray = field(init=False, default=None, repr=False)  # type: ignore
    #: ``(buffer, lo, hi)``: the stacked arrays are rows ``lo:hi`` of ``buffer``, which has
    #: room to append (:func:`extend_groups`); None: the arrays are not a buffer's views.
    #: Not an init field, so a ``dataclasses.replace`` of the group (other arrays) drops it.
    backing: tuple[_RowBuffer, int, int] | None = field(
        init=False, default=None, repr=False, compare=False
    )

    def __post_init__(self) -> None:
        self.gaussian = _no_robust(self.robust)
        self.pose_columns = _pose_columns(self.kinds)

    @property
    def signature(self) -> tuple[Any, ...]:
        """The stacking key of its factors (``PlanarFactor.group_key``)."""
        if self.sig is not None:
            return self.sig
        return (self.cls, int(self.sqrt_information.shape[1]), self.kinds)

    def subset(self, rows: np.ndarray, layout: StateLayout) -> FactorGroup:
        """The factors selected by the boolean mask ``rows``, in order, for ``layout``.

        The same group (same stacked values) that :func:`group_factors` builds from them.
        """
        return _rows_of(self, [(self, np.flatnonzero(rows))], layout)

    def columns(self, layout: StateLayout) -> list[np.ndarray]:
        """Per key slot, the ``(N, dim)`` column indices in the layout."""
        return [
            layout.offsets[self.node[:, j]][:, None] + np.arange(kind.dim)[None, :]
            for j, kind in enumerate(self.kinds)
        ]

    def column_block(self, layout: StateLayout) -> np.ndarray:
        """``(N, D)``: the layout columns of each factor's slots side by side (cached).

        :meth:`columns` concatenated, by one compiled loop.
        """
        cached = self._columns.get(layout.size)
        if cached is None:
            cached = slot_columns(self.node, layout.offsets, slot_dims(self.kinds))
            self._columns[layout.size] = cached
        return cached

    def scatter(self, layout: StateLayout) -> tuple[np.ndarray, np.ndarray]:
        """``(g_idx, h_idx)``: flat positions in ``g`` and ``H.ravel()`` of the group's blocks.

        Per factor ``i`` the slots' columns side by side (``D`` of them) index its ``J_i^T e_i``
        (``D``) and ``J_i^T J_i`` (``D x D``), flattened factor-major. Computed once per
        layout size and reused by every iteration.
        """
        n = layout.size
        cached = self._scatter.get(n)
        if cached is None:
            cols = self.column_block(layout)  # (N, D)
            cached = (cols.ravel(), block_positions(cols, n))
            self._scatter[n] = cached
        return cached


def _no_robust(robust: list[Any]) -> bool:
    """Every entry is None (plain Gaussian errors)."""
    # list.count compares by identity first: no robust model's __eq__ is called for None
    return robust.count(None) == len(robust)


@functools.cache
def slot_dims(kinds: tuple[StateKind, ...]) -> np.ndarray:
    """Tangent dimension of each key slot of a signature (read-only, cached)."""
    out = np.array([kind.dim for kind in kinds], dtype=np.int64)
    out.setflags(write=False)
    return out


@compiled
def slot_columns(node: np.ndarray, offsets: np.ndarray, slot_dims: np.ndarray) -> np.ndarray:
    """``(N, D)``: per factor (row of ``node``), the columns of its slots side by side."""
    n, k = node.shape
    out = np.empty((n, slot_dims.sum()), dtype=np.int64)
    for i in range(n):
        c = 0
        for j in range(k):
            start = offsets[node[i, j]]
            for t in range(slot_dims[j]):
                out[i, c] = start + t
                c += 1
    return out


@compiled
def block_positions(cols: np.ndarray, n: int) -> np.ndarray:
    """Flat positions in ``H.ravel()`` of the factors' ``D x D`` blocks, factor-major.

    ``cols[i, a] * n + cols[i, b]`` for every factor ``i`` and slot columns ``a, b``.
    """
    m, d = cols.shape
    out = np.empty(m * d * d, dtype=np.int64)
    p = 0
    for i in range(m):
        for a in range(d):
            row = cols[i, a] * n
            for b in range(d):
                out[p] = row + cols[i, b]
                p += 1
    return out


@functools.cache
def _pose_columns(kinds: tuple[StateKind, ...]) -> np.ndarray:
    dims = [kind.dim for kind in kinds]
    offsets = np.concatenate([[0], np.cumsum(dims)[:-1]]).astype(np.int64)
    is_pose = np.array([kind is StateKind.POSE for kind in kinds])
    out = np.where(is_pose, offsets, -1).astype(np.int64)
    out.setflags(write=False)
    return out


class _Stack(NamedTuple):
    """Stacked data of same-signature factors (:func:`group_factors`)."""

    params: dict[str, np.ndarray]
    sqrt_information: np.ndarray
    keys: np.ndarray
    robust: list[Any]
    kernel: tuple[int, np.ndarray] | None
    factors: Sequence[PlanarFactor]

    @property
    def gaussian(self) -> bool:
        """No robust model among the factors."""
        return _no_robust(self.robust)


def _stack_group(
    members: Sequence[PlanarFactor],
) -> tuple[dict[str, np.ndarray], np.ndarray, np.ndarray]:
    """``(params, sqrt_information, keys)`` of same-signature factors, stacked."""
    params = stack_parameters(members)
    sqrt_info = np.array([f.noise.sqrt_information for f in members])
    keys = np.array([f.keys for f in members], dtype=np.int64).reshape(len(members), -1)
    return params, sqrt_info, keys


def _finish_stack(
    sig: tuple[Any, ...],
    members: Sequence[PlanarFactor],
    params: dict[str, np.ndarray],
    sqrt_info: np.ndarray,
    keys: np.ndarray,
) -> _Stack:
    cls, _, kinds = sig
    robust = [f.noise.robust for f in members]
    return _Stack(params, sqrt_info, keys, robust, cls.kernel_inputs(params, kinds), members)


class GroupCache:
    """Stacked parameters of factors kept across calls of :func:`group_factors`.

    A window changes by a few factors per update; the stacked measurement parameters, square-root
    informations, keys and robust models of the factors that stay are reused (rows gathered from
    the previous stack by factor identity), only the new factors are stacked. Holds strong
    references to the factors it has stacked, so identities are not reused while cached.
    """

    def __init__(self) -> None:
        self._stacks: dict[tuple[Any, ...], tuple[dict[int, int], list[PlanarFactor], _Stack]] = {}

    def clear(self) -> None:
        """Forget everything."""
        self._stacks.clear()

    def stacked(self, sig: tuple[Any, ...], members: list[PlanarFactor]) -> _Stack:
        """The stacked data of ``members``, reusing the last stack's rows."""
        old = self._stacks.get(sig)
        if old is not None and old[1] == members:
            return old[2]
        rows: list[int] = []
        fresh: list[PlanarFactor] = []
        if old is not None:
            # the cache holds its members, so a live member's id is never another factor's
            where = old[0]
            rows = [where.get(id(f), -1) for f in members]
            fresh = [f for f, i in zip(members, rows, strict=True) if i < 0]
        if old is None or len(fresh) == len(members):
            params, sqrt_info, keys = _stack_group(members)
        else:
            idx = np.array(rows)
            new_rows = idx < 0
            kept = idx[~new_rows]

            def gather(previous: np.ndarray, fresh_rows: np.ndarray | None) -> np.ndarray:
                out = np.empty((len(members),) + previous.shape[1:], dtype=previous.dtype)
                out[~new_rows] = previous[kept]
                if fresh_rows is not None:
                    out[new_rows] = fresh_rows
                return out

            prev = old[2]
            f_params, f_info, f_keys = _stack_group(fresh) if fresh else ({}, None, None)
            params = {name: gather(arr, f_params.get(name)) for name, arr in prev.params.items()}
            sqrt_info = gather(prev.sqrt_information, f_info)
            keys = gather(prev.keys, f_keys)
        stack = _finish_stack(sig, members, params, sqrt_info, keys)
        where = dict(zip(map(id, members), range(len(members)), strict=True))
        self._stacks[sig] = (where, list(members), stack)
        return stack


@functools.cache
def _signature_order(sig: tuple[Any, ...]) -> tuple[str, str, int, tuple[str, ...]]:
    cls, dim, kinds = sig
    return (cls.__module__, cls.__qualname__, dim, tuple(k.value for k in kinds))


def group_factors(
    factors: Sequence[PlanarFactor], layout: StateLayout, cache: GroupCache | None = None
) -> list[FactorGroup]:
    """Stack factors by signature (type, residual dimension and state kinds).

    Groups come in a canonical order (by type name and signature) and keep the order of
    ``factors`` within, so any subset of factors groups the same way as
    :meth:`FactorGroup.subset` of the whole. With a :class:`GroupCache`, the stacked
    parameters of factors seen in the previous call are reused (same values, less work).
    """
    by_sig = _by_signature(factors)
    groups = []
    for sig in sorted(by_sig, key=_signature_order):
        members = by_sig[sig]
        stack = (
            _finish_stack(sig, members, *_stack_group(members))
            if cache is None
            else cache.stacked(sig, members)
        )
        groups.append(_group_of(sig, members, stack, layout))
    return groups


def _by_signature(factors: Sequence[PlanarFactor]) -> dict[tuple[Any, ...], list[PlanarFactor]]:
    """The factors by stacking key (``PlanarFactor.group_key``), in order within each."""
    by_sig: dict[tuple[Any, ...], list[PlanarFactor]] = {}
    for f in factors:
        by_sig.setdefault(f.group_key, []).append(f)
    return by_sig


def _group_of(
    sig: tuple[Any, ...], members: list[PlanarFactor], stack: _Stack, layout: StateLayout
) -> FactorGroup:
    """The group of ``members`` (signature ``sig``) from their stacked data, for ``layout``."""
    cls, _, kinds = sig
    return FactorGroup(
        cls=cls,
        factors=members,
        kinds=kinds,
        params=stack.params,
        keys=stack.keys,
        node=layout.nodes(stack.keys),
        sqrt_information=stack.sqrt_information,
        robust=stack.robust,
        kernel=stack.kernel,
        sig=sig,
    )


class _RowBuffer:
    """Preallocated rows of one signature's stacked arrays, viewed by successive groups.

    ``arrays`` maps a name (:func:`_row_arrays`) to an array of ``capacity`` rows; rows
    ``0:used`` have been written and are never written again, so every group viewing rows
    below ``used`` keeps its values; appending writes rows ``used:`` only.
    """

    __slots__ = ("arrays", "used")

    def __init__(self, arrays: dict[str, np.ndarray], used: int) -> None:
        self.arrays = arrays
        self.used = used

    @property
    def capacity(self) -> int:
        """Rows each array has room for."""
        return int(next(iter(self.arrays.values())).shape[0])


def _row_arrays(source: FactorGroup | _Stack) -> dict[str, np.ndarray]:
    """The stacked per-factor arrays of a group or a stack, by name."""
    out = {"keys": source.keys, "sqrt_information": source.sqrt_information}
    if source.kernel is not None:
        out["kernel"] = source.kernel[1]
    for name, a in source.params.items():
        out["param:" + name] = a
    return out


def _buffered(arrays: dict[str, np.ndarray], n: int) -> tuple[_RowBuffer, dict[str, np.ndarray]]:
    """A buffer with room for about as many rows again holding ``arrays`` (``n`` rows each).

    Returns the buffer and the views of its first ``n`` rows (the same values).
    """
    capacity = 2 * n + 16
    stored = {}
    for name, a in arrays.items():
        buf = np.empty((capacity,) + a.shape[1:], dtype=a.dtype)
        buf[:n] = a
        stored[name] = buf
    return _RowBuffer(stored, n), {name: buf[:n] for name, buf in stored.items()}


def _group_from_arrays(
    first: FactorGroup,
    factors: list[PlanarFactor],
    robust: list[Any],
    arrays: dict[str, np.ndarray],
    layout: StateLayout,
) -> FactorGroup:
    """A group of ``first``'s signature with the stacked ``arrays`` (:func:`_row_arrays`)."""
    keys = arrays["keys"]
    packed = arrays.get("kernel")
    return FactorGroup(
        cls=first.cls,
        factors=factors,
        kinds=first.kinds,
        params={name: arrays["param:" + name] for name in first.params},
        keys=keys,
        node=layout.nodes(keys),
        sqrt_information=arrays["sqrt_information"],
        robust=robust,
        kernel=None if packed is None else (first.kernel[0], packed),  # type: ignore[index]
        sig=first.sig,
    )


def _appended(
    group: FactorGroup, start: int, stack: _Stack | None, layout: StateLayout
) -> FactorGroup | None:
    """Rows ``start:`` of ``group`` followed by ``stack``'s, as views of ``group``'s buffer.

    None (the caller concatenates) unless ``group`` views the end of a buffer's written rows,
    the new rows fit and have the same arrays, dtypes and row shapes. Bitwise the group
    :func:`_rows_of` builds: the same values, only not copied.
    """
    if group.backing is None:
        return None
    buffer, lo, hi = group.backing
    m = 0 if stack is None else len(stack.factors)
    if hi != buffer.used or hi + m > buffer.capacity:
        return None
    if stack is not None:
        fresh = _row_arrays(stack)
        if fresh.keys() != buffer.arrays.keys():
            return None
        for name, a in fresh.items():
            buf = buffer.arrays[name]
            if a.dtype != buf.dtype or a.shape[1:] != buf.shape[1:]:
                return None
        for name, a in fresh.items():
            buffer.arrays[name][hi : hi + m] = a
        buffer.used = hi + m
    views = {name: buf[lo + start : hi + m] for name, buf in buffer.arrays.items()}
    factors = group.factors[start:]
    if stack is None:
        robust = group.robust[start:]
    else:
        factors = factors + list(stack.factors)
        robust = group.robust[start:] + list(stack.robust)
    out = _group_from_arrays(group, factors, robust, views, layout)
    out.backing = (buffer, lo + start, hi + m)
    return out


@compiled
def mask_tail(mask: np.ndarray) -> tuple[int, int]:
    """``(count, s)`` of a boolean row mask: rows selected, and the start of their tail.

    ``s`` if the selected rows are ``s, ..., N - 1``, -1 otherwise or when none is. One pass
    instead of ``mask.any()`` and ``np.flatnonzero`` (whose first and last index tell whether
    the rows are a tail).
    """
    n = mask.shape[0]
    count = 0
    first = -1
    for i in range(n):
        if mask[i]:
            if first < 0:
                first = i
            count += 1
    if count and first == n - count:
        return count, first
    return count, -1


def extend_groups(
    kept: Sequence[tuple[FactorGroup, np.ndarray]],
    new: Sequence[PlanarFactor],
    layout: StateLayout,
) -> list[FactorGroup]:
    """:func:`group_factors` of the ``kept`` rows of earlier groups followed by ``new``.

    ``kept`` pairs groups (one per signature, as :func:`group_factors` made them) with boolean
    row masks. Bitwise the groups that :func:`group_factors` builds from those factors in that
    order, without stacking the kept factors again (the new ones are stacked and appended).

    The groups' arrays are views of buffers with room to grow (:class:`_RowBuffer`): when a
    group's kept rows are its last ones (a window drops its oldest factors) and the buffer has
    room, the new factors' rows are written after the last written row and the new group views
    the kept and new rows, so a step costs the new factors, not the window's; otherwise the
    rows are gathered into a new buffer with room for about as many again (amortized growth).
    """
    # per signature: (source, row mask or None for all rows of a stack, tail start or -1)
    parts: dict[tuple[Any, ...], list[tuple[FactorGroup | _Stack, np.ndarray | None, int]]] = {}
    for group, rows in kept:
        count, tail = mask_tail(rows)
        if count:
            parts.setdefault(group.signature, []).append((group, rows, tail))
    fresh = _by_signature(new)
    for sig, members in fresh.items():
        stack = _finish_stack(sig, members, *_stack_group(members))
        parts.setdefault(sig, []).append((stack, None, -1))
    out = []
    for sig in sorted(parts, key=_signature_order):
        items = parts[sig]
        first = items[0][0]
        if isinstance(first, FactorGroup):
            extended: FactorGroup | None = None
            if len(items) <= 2 and (len(items) == 1 or items[1][1] is None):
                start = items[0][2]
                appended = items[1][0] if len(items) == 2 else None
                if start >= 0:
                    extended = _appended(first, start, appended, layout)  # type: ignore[arg-type]
            if extended is None:
                extended = _gathered(first, [(g, m) for g, m, _ in items], layout)
            if extended is None:
                picks = [(g, None if m is None else np.flatnonzero(m)) for g, m, _ in items]
                extended = _rows_of(first, picks, layout, buffered=True)
            out.append(extended)
        else:  # new factors only
            out.append(_group_of(sig, fresh[sig], first, layout))
    return out


def _gathered(
    first: FactorGroup,
    picks: Sequence[tuple[FactorGroup | _Stack, np.ndarray | None]],
    layout: StateLayout,
) -> FactorGroup | None:
    """:func:`_rows_of` ``(first, picks, layout, buffered=True)`` with row masks, not indices.

    ``picks`` pairs each source with a row mask (None: all its rows). The selected rows are
    copied straight into a new :class:`_RowBuffer` (``take`` into its rows, then each next
    source's rows after them) instead of being taken, concatenated and copied again: the
    same values in the same rows. None (the caller gathers as before) when the sources'
    arrays differ in names, dtypes or row shapes (a concatenation would promote them) or a
    mask's length is not its source's row count.
    """
    sources = [(_row_arrays(g), None if m is None else np.flatnonzero(m)) for g, m in picks]
    names = sources[0][0].keys()
    for (arrays, _), (g, m) in zip(sources, picks, strict=True):
        if arrays.keys() != names or (m is not None and m.shape != (len(g.factors),)):
            return None
    sizes = [len(g.factors) for g, _ in picks]
    counts = [size if i is None else len(i) for size, (_, i) in zip(sizes, sources, strict=True)]
    n = sum(counts)
    capacity = 2 * n + 16  # as _buffered: room for about as many rows again
    stored = {}
    first_arrays, rest = sources[0][0], list(zip(sources[1:], sizes[1:], strict=True))
    for name in names:
        head = first_arrays[name]
        if head.shape[0] != sizes[0]:
            return None
        dtype, row = head.dtype, head.shape[1:]
        for (arrays, _), size in rest:
            a = arrays[name]
            if a.dtype != dtype or a.shape != (size, *row):
                return None
        buf = np.empty((capacity, *row), dtype=dtype)
        at = 0
        for (arrays, rows), count in zip(sources, counts, strict=True):
            if rows is None:
                buf[at : at + count] = arrays[name]
            else:  # the rows are in range (a mask's nonzeros): "clip" moves none of them
                arrays[name].take(rows, axis=0, out=buf[at : at + count], mode="clip")
            at += count
        stored[name] = buf
    masks = [None if m is None else m.tolist() for _, m in picks]
    factors: list[PlanarFactor] = []
    for (g, _), mask in zip(picks, masks, strict=True):
        factors.extend(g.factors if mask is None else itertools.compress(g.factors, mask))
    if all(g.gaussian for g, _ in picks):
        robust: list[Any] = [None] * n
    else:
        robust = []
        for (g, _), mask in zip(picks, masks, strict=True):
            robust.extend(g.robust if mask is None else itertools.compress(g.robust, mask))
    out = _group_from_arrays(
        first, factors, robust, {name: buf[:n] for name, buf in stored.items()}, layout
    )
    out.backing = (_RowBuffer(stored, n), 0, n)
    return out


def _rows_of(
    first: FactorGroup,
    picks: Sequence[tuple[FactorGroup | _Stack, np.ndarray | None]],
    layout: StateLayout,
    *,
    buffered: bool = False,
) -> FactorGroup:
    """The rows ``i`` of each ``(source, i)`` (same signature as ``first``) in order, as one group.

    A source is a group, or the :class:`_Stack` of new factors with ``i = None`` (all its rows).
    ``buffered``: the arrays are views of a new :class:`_RowBuffer` with room to append.
    """

    def take(a: np.ndarray, i: np.ndarray | None) -> np.ndarray:
        return a if i is None else a[i]

    def rows(items: Sequence[Any], i: np.ndarray | None) -> list[Any]:
        return list(items) if i is None else [items[j] for j in i.tolist()]

    keys = np.concatenate([take(g.keys, i) for g, i in picks])
    kernel = None
    if all(g.kernel is not None for g, _ in picks):
        packed = np.concatenate([take(g.kernel[1], i) for g, i in picks])  # type: ignore[index]
        kernel = (first.kernel[0], packed)  # type: ignore[index]
    factors = [f for g, i in picks for f in rows(g.factors, i)]
    if all(g.gaussian for g, _ in picks):
        robust: list[Any] = [None] * len(factors)
    else:
        robust = [r for g, i in picks for r in rows(g.robust, i)]
    if buffered:
        sources = [(_row_arrays(g), i) for g, i in picks]
        names = sources[0][0].keys()
        if all(a.keys() == names for a, _ in sources):
            gathered = {
                name: np.concatenate([take(a[name], i) for a, i in sources]) for name in names
            }
            buffer, views = _buffered(gathered, len(factors))
            out = _group_from_arrays(first, factors, robust, views, layout)
            out.backing = (buffer, 0, len(factors))
            return out
    return FactorGroup(
        cls=first.cls,
        factors=factors,
        kinds=first.kinds,
        params={
            name: np.concatenate([take(g.params[name], i) for g, i in picks])
            for name in first.params
        },
        keys=keys,
        node=layout.nodes(keys),
        sqrt_information=np.concatenate([take(g.sqrt_information, i) for g, i in picks]),
        robust=robust,
        kernel=kernel,
        sig=first.sig,
    )
