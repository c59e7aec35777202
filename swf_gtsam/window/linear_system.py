"""Gauss-Newton system of a set of factors at policy-chosen Jacobian points.

The window's inner loop: factors are grouped by type (:class:`FactorGroup`), each group is
evaluated in one call with residuals at ``x_hat`` and Jacobians at ``x*`` (global error
state), whitened (``e = R r``, robust models reweighted by ``sqrt(w(|e|))``) and accumulated
into the dense normal equations ``H = sum J^T J``, ``g = sum J^T e`` (design page section 2).
With ``local=True`` the pose Jacobians are converted to GTSAM's increment at the current
estimate, ``J_local = J_global(x*) blockdiag(C(phi_hat), 1)`` (design page section 6).

The package's factor types are evaluated by the compiled kernels of
:mod:`swf_gtsam.factors.kernels`; other types (a user's own) by their vectorized ``evaluate``
(:func:`evaluate_whitened`), which is also the reference the kernels are tested against.
"""

from __future__ import annotations

import functools
import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
import scipy.sparse

from swf_gtsam.compiled import compiled
from swf_gtsam.factors import kernels
from swf_gtsam.factors.base import PlanarFactor, StateKind, stack_parameters
from swf_gtsam.geometry import global_D_local
from swf_gtsam.noise import robust_sqrt_weights

__all__ = [
    "StateLayout",
    "FactorGroup",
    "GroupCache",
    "group_factors",
    "extend_groups",
    "evaluate_whitened",
    "whitened_errors",
    "accumulate",
    "accumulate_sparse",
    "accumulate_gradient",
    "accumulate_subsets",
    "accumulate_row_subsets",
    "accumulate_rows",
    "SparsePattern",
]


@dataclass(frozen=True)
class StateLayout:
    """Order, kinds and column offsets of the states of a linear system."""

    keys: tuple[int, ...]
    kinds: tuple[StateKind, ...]

    # Derived data is built on first use: a layout is made for every solve, fold and
    # covariance, and most of them use only a part of it.

    @functools.cached_property
    def _bounds(self) -> list[int]:
        """Column offsets of the states and the total size, as plain ints."""
        return list(itertools.accumulate((k.dim for k in self.kinds), initial=0))

    @functools.cached_property
    def index(self) -> Mapping[int, int]:
        """Row of each key."""
        return {k: i for i, k in enumerate(self.keys)}

    @functools.cached_property
    def dims(self) -> np.ndarray:
        """Tangent dimension of each state."""
        return np.array([k.dim for k in self.kinds], dtype=int)

    @functools.cached_property
    def offsets(self) -> np.ndarray:
        """First column of each state."""
        return np.array(self._bounds[:-1], dtype=int)

    @functools.cached_property
    def is_pose(self) -> np.ndarray:
        """Whether each state is a pose."""
        return np.array([k is StateKind.POSE for k in self.kinds])

    @functools.cached_property
    def _sorted(self) -> tuple[np.ndarray, np.ndarray]:
        """The keys in ascending order and their rows (for :meth:`nodes`)."""
        key_array = np.array(self.keys, dtype=np.int64)
        order = key_array.argsort(kind="stable")
        return key_array[order], order

    @property
    def size(self) -> int:
        """Total tangent dimension."""
        return self._bounds[-1]

    def nodes(self, keys: np.ndarray) -> np.ndarray:
        """Layout indices of an integer array of keys; ``KeyError`` names a key not here."""
        flat = keys.astype(np.int64, copy=False).reshape(-1)
        rows, missing = _find_keys(*self._sorted, flat)
        if missing >= 0:
            raise KeyError(int(flat[missing]))
        return rows.reshape(keys.shape)

    @functools.cached_property
    def pose_point_columns(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(pose rows, their (N, 3) columns, point rows, their (M, 2) columns)``."""
        poses = np.flatnonzero(self.is_pose)
        points = np.flatnonzero(~self.is_pose)
        return (
            poses,
            self.offsets[poses][:, None] + np.arange(3),
            points,
            self.offsets[points][:, None] + np.arange(2),
        )

    def column_indices(self, keys: Sequence[int]) -> np.ndarray:
        """The columns of the states ``keys``, one after the other."""
        spans = [self.columns(k) for k in keys]
        return np.array([c for span in spans for c in range(span.start, span.stop)], dtype=np.int64)

    def columns(self, key: int) -> slice:
        """Columns of one state."""
        i = self.index[key]
        return slice(self._bounds[i], self._bounds[i + 1])

    def stack(self, states: Mapping[int, np.ndarray]) -> np.ndarray:
        """``(n, 3)`` array of the states (points padded with a zero third column)."""
        out = np.zeros((len(self.keys), 3))
        for i, (key, kind) in enumerate(zip(self.keys, self.kinds, strict=True)):
            out[i, : kind.dim] = states[key]
        return out


@compiled
def _find_keys(
    sorted_keys: np.ndarray, order: np.ndarray, keys: np.ndarray
) -> tuple[np.ndarray, int]:
    """``(rows, missing)``: ``order`` at each key's place in ``sorted_keys`` (binary search).

    ``missing`` is the position of the first key not there, -1 when all are.
    """
    rows = np.zeros(keys.size, dtype=np.int64)
    n = sorted_keys.size
    for i in range(keys.size):
        j = np.searchsorted(sorted_keys, keys[i])
        if j >= n or sorted_keys[j] != keys[i]:
            return rows, i
        rows[i] = order[j]
    return rows, -1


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
            cached = _slot_columns(self.node, layout.offsets, _slot_dims(self.kinds))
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
            cached = (cols.ravel(), _block_positions(cols, n))
            self._scatter[n] = cached
        return cached


def _no_robust(robust: list[Any]) -> bool:
    """Every entry is None (plain Gaussian errors)."""
    # list.count compares by identity first: no robust model's __eq__ is called for None
    return robust.count(None) == len(robust)


@functools.cache
def _slot_dims(kinds: tuple[StateKind, ...]) -> np.ndarray:
    out = np.array([kind.dim for kind in kinds], dtype=np.int64)
    out.setflags(write=False)
    return out


@compiled
def _slot_columns(node: np.ndarray, offsets: np.ndarray, slot_dims: np.ndarray) -> np.ndarray:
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
def _block_positions(cols: np.ndarray, n: int) -> np.ndarray:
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
        self._stacks: dict[
            tuple[Any, ...], tuple[dict[int, int], list[PlanarFactor], _Stack]
        ] = {}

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


def extend_groups(
    kept: Sequence[tuple[FactorGroup, np.ndarray]],
    new: Sequence[PlanarFactor],
    layout: StateLayout,
) -> list[FactorGroup]:
    """:func:`group_factors` of the ``kept`` rows of earlier groups followed by ``new``.

    ``kept`` pairs groups (one per signature, as :func:`group_factors` made them) with boolean
    row masks. Bitwise the groups that :func:`group_factors` builds from those factors in that
    order, without stacking the kept factors again (the new ones are stacked and appended).
    """
    parts: dict[tuple[Any, ...], list[tuple[FactorGroup | _Stack, np.ndarray | None]]] = {}
    for group, rows in kept:
        if rows.any():
            parts.setdefault(group.signature, []).append((group, np.flatnonzero(rows)))
    fresh = _by_signature(new)
    for sig, members in fresh.items():
        stack = _finish_stack(sig, members, *_stack_group(members))
        parts.setdefault(sig, []).append((stack, None))
    out = []
    for sig in sorted(parts, key=_signature_order):
        items = parts[sig]
        first = items[0][0]
        if isinstance(first, FactorGroup):
            out.append(_rows_of(first, items, layout))
        else:  # new factors only
            out.append(_group_of(sig, fresh[sig], first, layout))
    return out


def _rows_of(
    first: FactorGroup,
    picks: Sequence[tuple[FactorGroup | _Stack, np.ndarray | None]],
    layout: StateLayout,
) -> FactorGroup:
    """The rows ``i`` of each ``(source, i)`` (same signature as ``first``) in order, as one group.

    A source is a group, or the :class:`_Stack` of new factors with ``i = None`` (all its rows).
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


def _whiten(sqrt_information: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``R_i x_i`` for stacked ``R`` ``(N, d, d)`` and ``x`` ``(N, d)`` or ``(N, d, k)``."""
    if sqrt_information.shape[1] == 1:  # scalar measurements (bearings): a plain product
        s = sqrt_information[:, 0, 0]
        return x * (s[:, None] if x.ndim == 2 else s[:, None, None])
    if x.ndim == 2:
        return np.matmul(sqrt_information, x[:, :, None])[:, :, 0]
    return np.matmul(sqrt_information, x)


def _errors(group: FactorGroup, e: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """Per-factor errors of whitened residuals, and the robust ``sqrt(w)`` (None if Gaussian)."""
    if group.gaussian:
        return 0.5 * np.einsum("ni,ni->n", e, e), None
    sqrt_w = robust_sqrt_weights(group.robust, e)
    if sqrt_w is None:
        return 0.5 * np.einsum("ni,ni->n", e, e), None
    norms = np.linalg.norm(e, axis=1)
    errors = np.array(
        [
            0.5 * norms[i] ** 2 if rob is None else float(rob.loss(float(norms[i])))
            for i, rob in enumerate(group.robust)
        ]
    )
    return errors, sqrt_w


def whitened_errors(group: FactorGroup, x_hat: np.ndarray) -> np.ndarray:
    """Per-factor errors ``(N,)`` at ``x_hat`` (residuals only, no Jacobians)."""
    if group.kernel is not None:
        code, packed = group.kernel
        e, errors, bad = kernels.group_errors(
            code, packed, group.node, group.sqrt_information, x_hat, group.pose_columns
        )
        if bad < 0:
            return errors if group.gaussian else _errors(group, e)[0]
        # degenerate geometry: the reference evaluation raises the named error
    hat = [x_hat[group.node[:, j], : kind.dim] for j, kind in enumerate(group.kinds)]
    r, _ = group.cls.evaluate(group.params, hat, None, group.keys)
    return _errors(group, _whiten(group.sqrt_information, r))[0]


def evaluate_whitened(
    group: FactorGroup, x_hat: np.ndarray, x_star: np.ndarray, *, local: bool
) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """Whitened residuals ``(N, d)``, Jacobians per slot, and per-factor errors ``(N,)``."""
    hat = [x_hat[group.node[:, j], : kind.dim] for j, kind in enumerate(group.kinds)]
    star = (
        hat
        if x_star is x_hat
        else [x_star[group.node[:, j], : kind.dim] for j, kind in enumerate(group.kinds)]
    )
    r, jacs = group.cls.evaluate(group.params, hat, star, group.keys)
    assert jacs is not None
    e = _whiten(group.sqrt_information, r)
    jw = [_whiten(group.sqrt_information, jac) for jac in jacs]
    if local:
        for j, kind in enumerate(group.kinds):
            if kind is StateKind.POSE:
                jw[j] = jw[j] @ global_D_local(hat[j][:, 2])
    errors, sqrt_w = _errors(group, e)
    if sqrt_w is not None:
        e = e * sqrt_w[:, None]
        jw = [j * sqrt_w[:, None, None] for j in jw]
    return e, jw, errors


class _Blocks(NamedTuple):
    """One group's scatter indices and values of ``g`` and ``H`` (factor-major), its error."""

    g_idx: np.ndarray
    g_val: np.ndarray
    h_idx: np.ndarray
    h_val: np.ndarray
    error: float


def _group_blocks(
    group: FactorGroup,
    layout: StateLayout,
    x_hat: np.ndarray,
    x_star: np.ndarray,
    local: bool,
    with_h: bool = True,
) -> _Blocks:
    """The per-factor ``J^T e`` and ``J^T J`` of one group (``J = [J_0 ... J_k]`` per factor).

    The package's factor types go through the compiled :func:`kernels.group_blocks`; other
    types (and a degenerate geometry, so that the named error is raised) through the
    vectorized :func:`evaluate_whitened`. ``with_h=False``: the compiled path leaves ``J^T J``
    out (``h_val`` empty).
    """
    g_idx, h_idx = group.scatter(layout)
    if group.kernel is not None:
        code, packed = group.kernel
        e, g_val, h_val, errors, bad = kernels.group_blocks(
            code, packed, group.node, group.sqrt_information, x_hat, x_star,
            group.pose_columns, local, with_h,
        )
        if bad < 0:
            if not group.gaussian:
                errors, sqrt_w = _errors(group, e)
                if sqrt_w is not None:
                    w = sqrt_w * sqrt_w
                    g_val *= w[:, None]
                    h_val *= w[:, None, None]
            return _Blocks(g_idx, g_val.ravel(), h_idx, h_val.ravel(), float(errors.sum()))
    e, jw, errors = evaluate_whitened(group, x_hat, x_star, local=local)
    jac = jw[0] if len(jw) == 1 else np.concatenate(jw, axis=2)  # (N, d, D)
    g_val = np.matmul(e[:, None, :], jac)
    h_val = np.matmul(np.swapaxes(jac, 1, 2), jac)
    return _Blocks(g_idx, g_val.ravel(), h_idx, h_val.ravel(), float(errors.sum()))


def _summed(
    blocks: Sequence[_Blocks], n: int
) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray], float]:
    """Dense ``g``, the flat ``H`` indices and values, and the error of groups' blocks."""
    error = 0.0
    for b in blocks:
        error += b.error
    if not blocks:
        return np.zeros(n), [], [], error
    g = np.bincount(
        np.concatenate([b.g_idx for b in blocks]),
        np.concatenate([b.g_val for b in blocks]),
        minlength=n,
    )
    return g, [b.h_idx for b in blocks], [b.h_val for b in blocks], error


def _scattered_blocks(
    groups: Sequence[FactorGroup],
    layout: StateLayout,
    x_hat: np.ndarray,
    x_star: np.ndarray,
    local: bool,
) -> tuple[np.ndarray, list[np.ndarray], list[np.ndarray], float]:
    """``g`` (dense), the flat ``H`` indices and values per block, and the total error."""
    blocks = [_group_blocks(group, layout, x_hat, x_star, local) for group in groups]
    return _summed(blocks, layout.size)


def _dense(
    g: np.ndarray, h_idx: list[np.ndarray], h_val: list[np.ndarray], error: float, n: int
) -> tuple[np.ndarray, np.ndarray, float]:
    if not h_idx:
        return np.zeros((n, n)), g, error
    H = np.bincount(np.concatenate(h_idx), np.concatenate(h_val), minlength=n * n)
    return H.reshape(n, n), g, error


def accumulate_gradient(
    groups: Sequence[FactorGroup], layout: StateLayout, x_hat: np.ndarray, *, local: bool
) -> tuple[np.ndarray, float]:
    """The gradient ``g`` and the error of :func:`accumulate` at ``x* = x_hat``, without ``H``.

    ``g`` is bitwise the one :func:`accumulate_sparse` gives (same values, same order).
    """
    blocks = [_group_blocks(group, layout, x_hat, x_hat, local, False) for group in groups]
    g, _, _, error = _summed(blocks, layout.size)
    return g, error


def accumulate_subsets(
    groups: Sequence[FactorGroup],
    layout: StateLayout,
    x_hat: np.ndarray,
    x_star: np.ndarray,
    subsets: Sequence[Sequence[bool]],
    *,
    local: bool,
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """:func:`accumulate` of several subsets of the groups, each group evaluated once.

    ``subsets[i][j]`` says whether group ``j`` is in subset ``i``. Each result is bitwise what
    :func:`accumulate` gives for that subset's groups (same values, same summation order).
    """
    blocks = [_group_blocks(group, layout, x_hat, x_star, local) for group in groups]
    return _subset_systems(blocks, subsets, layout.size)


def accumulate_row_subsets(
    picks: Sequence[tuple[FactorGroup, np.ndarray]],
    layout: StateLayout,
    x_hat: np.ndarray,
    x_star: np.ndarray,
    subsets: Sequence[Sequence[bool]],
    *,
    local: bool,
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """:func:`accumulate_subsets` of ``[group.subset(mask, layout) for group, mask in picks]``.

    The groups belong to another layout (the window's); their rows ``mask`` are linearized on
    ``layout`` without building the subset groups (bitwise the same blocks, summed in the same
    order). A group that is not compiled and Gaussian, or whose rows have a degenerate
    geometry, is taken through its subset group (which names the error).
    """
    blocks = []
    for group, mask in picks:
        block = _row_blocks(group, np.flatnonzero(mask), layout, x_hat, x_star, local)
        if block is None:
            block = _group_blocks(group.subset(mask, layout), layout, x_hat, x_star, local)
        blocks.append(block)
    return _subset_systems(blocks, subsets, layout.size)


def _subset_systems(
    blocks: Sequence[_Blocks], subsets: Sequence[Sequence[bool]], n: int
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Dense ``(H, g, error)`` of each subset of the groups' blocks."""
    return [
        _dense(*_summed([b for b, keep in zip(blocks, mask, strict=True) if keep], n), n)
        for mask in subsets
    ]


def _row_blocks(
    group: FactorGroup,
    rows: np.ndarray,
    layout: StateLayout,
    x_hat: np.ndarray,
    x_star: np.ndarray,
    local: bool,
) -> _Blocks | None:
    """:func:`_group_blocks` of ``group.subset(rows, layout)`` for a compiled Gaussian group.

    None for other groups and for a degenerate geometry.
    """
    if group.kernel is None or not group.gaussian:
        return None
    code, packed = group.kernel
    node = layout.nodes(group.keys[rows])
    _, g_val, h_val, errors, bad = kernels.group_blocks(
        code, packed[rows], node, group.sqrt_information[rows], x_hat, x_star,
        group.pose_columns, local, True,
    )
    if bad >= 0:
        return None
    cols = _slot_columns(node, layout.offsets, _slot_dims(group.kinds))
    h_idx = _block_positions(cols, layout.size)
    return _Blocks(cols.ravel(), g_val.ravel(), h_idx, h_val.ravel(), float(errors.sum()))


def accumulate(
    groups: Sequence[FactorGroup],
    layout: StateLayout,
    x_hat: np.ndarray,
    x_star: np.ndarray,
    *,
    local: bool,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Dense ``H``, ``g`` and the total error of the groups.

    The per-factor blocks ``J_a^T J_b`` and ``J_a^T e`` are summed into ``H`` and ``g`` with one
    ``np.bincount`` each over scatter indices cached on the groups (:meth:`FactorGroup.scatter`).

    Args:
        groups: stacked factors.
        layout: the states and their columns.
        x_hat: ``(n, 3)`` current estimates (residual point, and the increment's base point).
        x_star: ``(n, 3)`` Jacobian points.
        local: Jacobians for GTSAM's local increments (True) or in the global error state.
    """
    summed = _compiled_dense([(g, None) for g in groups], layout, x_hat, x_star, local)
    if summed is None:  # the reference path (it raises the named error of a degenerate case)
        return _dense(*_scattered_blocks(groups, layout, x_hat, x_star, local), layout.size)
    return summed


def accumulate_rows(
    picks: Sequence[tuple[FactorGroup, np.ndarray]],
    layout: StateLayout,
    x_hat: np.ndarray,
    x_star: np.ndarray,
    *,
    local: bool,
) -> tuple[np.ndarray, np.ndarray, float] | None:
    """:func:`accumulate` of the rows ``mask`` of each ``(group, mask)``, on the groups' layout.

    Bitwise what :func:`accumulate` gives for ``[group.subset(mask, layout) ...]``, without
    building those groups. None if a group is not compiled and Gaussian, or its geometry is
    degenerate: the caller then takes the general path (which names the error).
    """
    rows = [(g, np.flatnonzero(mask)) for g, mask in picks]
    return _compiled_dense(rows, layout, x_hat, x_star, local)


def _compiled_dense(
    picks: Sequence[tuple[FactorGroup, np.ndarray | None]],
    layout: StateLayout,
    x_hat: np.ndarray,
    x_star: np.ndarray,
    local: bool,
) -> tuple[np.ndarray, np.ndarray, float] | None:
    """Rows ``i`` of each ``(group, i)`` (None: all) summed straight into a dense ``H``, ``g``.

    By the compiled kernel, group after group. None if a group is not compiled and Gaussian, or
    its geometry is degenerate.
    """
    if not all(g.kernel is not None and g.gaussian for g, _ in picks):
        return None
    n = layout.size
    H = np.zeros((n, n))
    g_vec = np.zeros(n)
    error = 0.0
    for group, rows in picks:
        assert group.kernel is not None
        code, packed = group.kernel
        node, sqrt_info, cols = group.node, group.sqrt_information, group.column_block(layout)
        if rows is not None:
            packed, node, sqrt_info, cols = packed[rows], node[rows], sqrt_info[rows], cols[rows]
        err, bad = kernels.group_accumulate(
            code, packed, node, sqrt_info, x_hat, x_star, group.pose_columns, local, cols, H, g_vec
        )
        if bad >= 0:
            return None
        error += err
    return H, g_vec, error


#: CSC keys of ``H`` entries are ``column * _KEY_BASE + row``, whatever the layout's size.
_KEY_BASE = 1 << 32


def _csc_keys(h_idx: np.ndarray, n: int) -> np.ndarray:
    """CSC keys of flat ``row * n + col`` positions (:meth:`FactorGroup.scatter`)."""
    return (h_idx % n) * _KEY_BASE + h_idx // n  # type: ignore[no-any-return]


class SparsePattern:
    """The CSC structure of ``H`` for fixed groups and layout, computed once and reused.

    The flat indices ``row * n + col`` of every block entry (:meth:`FactorGroup.scatter`) are
    mapped once to the sorted CSC positions; each iteration then sums its values into
    ``H.data`` with one ``np.bincount``, without building and sorting a COO matrix.
    :meth:`extended` gives the pattern after factors and states were appended, sorting only
    the new entries.
    """

    def __init__(self, groups: Sequence[FactorGroup], layout: StateLayout) -> None:
        n = layout.size
        keys = [_csc_keys(group.scatter(layout)[1], n) for group in groups]
        if keys:
            unique, inverse = np.unique(np.concatenate(keys), return_inverse=True)
        else:
            unique = inverse = np.zeros(0, dtype=np.int64)
        self._set(unique, inverse, groups, layout)

    def _set(
        self,
        unique: np.ndarray,
        inverse: np.ndarray,
        groups: Sequence[FactorGroup],
        layout: StateLayout,
    ) -> None:
        n = layout.size
        self._unique = unique
        self.inverse = inverse
        self.indices = (unique % _KEY_BASE).astype(np.int32)
        self.indptr = np.searchsorted(unique // _KEY_BASE, np.arange(n + 1)).astype(np.int32)
        self.shape = (n, n)
        self._keys = layout.keys
        self._rows = {g.signature: len(g.factors) for g in groups}
        sizes = [g.scatter(layout)[1].size for g in groups]
        bounds = np.cumsum([0] + sizes)
        self._segments = {
            g.signature: inverse[bounds[i] : bounds[i + 1]] for i, g in enumerate(groups)
        }

    def extended(self, groups: Sequence[FactorGroup], layout: StateLayout) -> SparsePattern:
        """The pattern of ``groups`` on ``layout``: this one's with factors and states appended.

        ``layout`` starts with this pattern's states in their order; every group holds this
        pattern's factors of its signature (if any) first, new factors after them. Bitwise the
        pattern that ``SparsePattern(groups, layout)`` builds; only the new entries are sorted
        and merged into the known ones.
        """
        if layout.keys[: len(self._keys)] != self._keys:
            raise ValueError("the layout does not extend the pattern's layout")
        rows = {g.signature: len(g.factors) for g in groups}
        for sig, n_known in self._rows.items():
            if rows.get(sig, 0) < n_known:
                name = sig[0].__name__
                raise ValueError(f"the groups do not extend the pattern's groups ({name})")
        n = layout.size
        tails = []
        for g in groups:
            h_idx = g.scatter(layout)[1]
            known_rows = self._rows.get(g.signature, 0)
            tails.append(_csc_keys(h_idx[known_rows * (h_idx.size // len(g.factors)) :], n))
        fresh = np.unique(np.concatenate(tails)) if tails else np.zeros(0, dtype=np.int64)
        pos = np.searchsorted(self._unique, fresh)
        known = pos < self._unique.size
        known[known] = self._unique[pos[known]] == fresh[known]
        at = pos[~known]
        unique = np.insert(self._unique, at, fresh[~known])
        # an old entry moves down by the number of new entries inserted before it
        old_bins = np.arange(self._unique.size)
        moved = old_bins + np.searchsorted(at, old_bins, side="right")
        parts = []
        for g, tail in zip(groups, tails, strict=True):
            old = self._segments.get(g.signature)
            if old is not None:
                parts.append(moved[old])
            parts.append(np.searchsorted(unique, tail))
        inverse = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
        out = SparsePattern.__new__(SparsePattern)
        out._set(unique, inverse, groups, layout)
        return out

    def matrix(self, h_val: Sequence[np.ndarray]) -> scipy.sparse.csc_matrix:
        """``H`` from block values in scatter order."""
        data = (
            np.bincount(self.inverse, np.concatenate(h_val), minlength=self.indices.size)
            if h_val
            else np.zeros(0)
        )
        return scipy.sparse.csc_matrix((data, self.indices, self.indptr), shape=self.shape)


def accumulate_sparse(
    groups: Sequence[FactorGroup],
    layout: StateLayout,
    x_hat: np.ndarray,
    x_star: np.ndarray,
    *,
    local: bool,
    pattern: SparsePattern | None = None,
) -> tuple[scipy.sparse.csc_matrix, np.ndarray, float]:
    """As :func:`accumulate` with a sparse ``H`` (the batch reference over a whole run).

    ``pattern`` (a :class:`SparsePattern` of the same groups and layout) skips recomputing the
    sparsity structure.
    """
    g, _, h_val, error = _scattered_blocks(groups, layout, x_hat, x_star, local)
    pattern = pattern or SparsePattern(groups, layout)
    return pattern.matrix(h_val), g, error
