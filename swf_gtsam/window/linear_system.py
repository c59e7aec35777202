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

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
import scipy.sparse

from swf_gtsam.factors import kernels
from swf_gtsam.factors.base import StateKind
from swf_gtsam.geometry import global_D_local
from swf_gtsam.noise import robust_sqrt_weights
from swf_gtsam.window.groups import (
    FactorGroup,
    GroupCache,
    block_positions,
    extend_groups,
    group_factors,
    slot_columns,
    slot_dims,
)
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.sparse import SparsePattern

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
    cols = slot_columns(node, layout.offsets, slot_dims(group.kinds))
    h_idx = block_positions(cols, layout.size)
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
