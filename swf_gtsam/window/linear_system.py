"""Gauss-Newton system of a set of factors at policy-chosen Jacobian points.

The window's inner loop: factors are grouped by type (:class:`FactorGroup`), each group is
evaluated in one call with residuals at ``x_hat`` and Jacobians at ``x*`` (global error
state), whitened (``e = R r``, robust models reweighted by ``sqrt(w(|e|))``) and accumulated
into the dense normal equations ``H = sum J^T J``, ``g = sum J^T e`` (design page section 2).
With ``local=True`` the pose Jacobians are converted to GTSAM's increment at the current
estimate, ``J_local = J_global(x*) blockdiag(C(phi_hat), 1)`` (design page section 6).

Each group is linearized by a backend (:mod:`swf_gtsam.window.backends`): the package's factor
types by the compiled kernels, other types (a user's own) and degenerate cases by the numpy
reference (:func:`evaluate_whitened`), which the kernels are tested against.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.sparse

from swf_gtsam.factors import kernels
from swf_gtsam.window.backends import COMPILED, REFERENCE, GroupBlocks, evaluate_whitened
from swf_gtsam.window.fold_kernels import mapped_columns
from swf_gtsam.window.groups import FactorGroup, GroupCache, extend_groups, group_factors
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
    "accumulate_row_subsets_on",
    "accumulate_rows",
    "accumulate_rows_hessian",
    "SparsePattern",
]


def whitened_errors(group: FactorGroup, x_hat: np.ndarray) -> np.ndarray:
    """Per-factor errors ``(N,)`` at ``x_hat`` (residuals only, no Jacobians)."""
    errors = COMPILED.errors(group, x_hat)
    # None: no kernel, or a degenerate geometry whose named error the reference raises
    return REFERENCE.errors(group, x_hat) if errors is None else errors


def _group_blocks(
    group: FactorGroup,
    layout: StateLayout,
    x_hat: np.ndarray,
    x_star: np.ndarray,
    local: bool,
    with_h: bool = True,
) -> GroupBlocks:
    """The per-factor ``J^T e`` and ``J^T J`` of one group: compiled, else the reference.

    ``with_h=False``: the compiled backend leaves ``J^T J`` out (``h_val`` empty).
    """
    blocks = COMPILED.blocks(group, layout, x_hat, x_star, local, with_h)
    if blocks is None:
        return REFERENCE.blocks(group, layout, x_hat, x_star, local)
    return blocks


def _summed(
    blocks: Sequence[GroupBlocks], n: int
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
        block = COMPILED.row_blocks(group, np.flatnonzero(mask), layout, x_hat, x_star, local)
        if block is None:
            block = _group_blocks(group.subset(mask, layout), layout, x_hat, x_star, local)
        blocks.append(block)
    return _subset_systems(blocks, subsets, layout.size)


def accumulate_row_subsets_on(
    picks: Sequence[tuple[FactorGroup, np.ndarray]],
    source: StateLayout,
    column_map: np.ndarray,
    size: int,
    x_hat: np.ndarray,
    x_star: np.ndarray,
    subsets: Sequence[Sequence[bool]],
    *,
    local: bool,
) -> list[tuple[np.ndarray, np.ndarray, float]] | None:
    """:func:`accumulate_row_subsets` on another layout, the rows evaluated on their own.

    ``x_hat`` and ``x_star`` are stacked on ``source`` (the groups' layout); the rows are
    linearized there and summed straight into a system of ``size`` columns, column ``c`` of
    ``source`` going to ``column_map[c]`` (:meth:`StateLayout.columns_in` of the other layout),
    so the points are not stacked on the other layout nor the rows' blocks scattered. Bitwise
    the result of :func:`accumulate_row_subsets` there: every entry of ``H`` and ``g`` receives
    the same terms in the same order (group after group, row after row). A group's error is
    its rows' errors summed by ``np.sum`` there; the compiled accumulation sums them in row
    order, which is ``np.sum``'s order below 8 terms (its pairwise sum starts at 8), so with a
    group of 8 or more rows the groups' errors are evaluated once more and summed by ``np.sum``
    (:func:`_row_error`). None (take :func:`accumulate_row_subsets`) if a group is not compiled
    and Gaussian, has a degenerate geometry, or a row touches a column the map leaves out.
    """
    if not local and len(subsets) == 1 and all(subsets[0]):  # one output of every row
        one = _all_rows_on(picks, source, column_map, size, x_hat, x_star)
        if one is not None:
            return [one]
    rows = [(g, np.flatnonzero(mask)) for g, mask in picks]
    out = []
    for subset in subsets:
        chosen = [pick for pick, keep in zip(rows, subset, strict=True) if keep]
        system = COMPILED.add_to_dense(chosen, source, x_hat, x_star, local, column_map, size)
        if system is None:
            return None
        if any(r.size >= 8 for _, r in chosen):
            error = 0.0
            for group, r in chosen:
                error += _row_error(group, r, x_hat)
            system = (system[0], system[1], error)
        out.append(system)
    return out


def _all_rows_on(
    picks: Sequence[tuple[FactorGroup, np.ndarray]],
    source: StateLayout,
    column_map: np.ndarray,
    size: int,
    x_hat: np.ndarray,
    x_star: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, float] | None:
    """:func:`accumulate_row_subsets_on`'s system of one subset holding every row, leaner.

    The rows ``mask`` of each group, linearized on ``source`` and summed into ``size``
    columns through ``column_map``, group after group, by the same compiled accumulation
    on the same rows (a run of consecutive rows passed as a view, not gathered): bitwise its
    ``(H, g, error)``. With a group of 8 rows or more the error is, as there, the groups'
    errors summed group after group, each the ``np.sum`` of its rows' errors: for a group of
    8 rows or more :func:`_row_error`, for a smaller one the compiled accumulation's own sum
    (in row order, which is ``np.sum``'s below 8 terms, of the same per-row errors). None
    (take the general loop) if a group is not compiled and Gaussian, has a degenerate
    geometry, or a row touching a column that ``column_map`` leaves out.
    """
    chosen: list[tuple[FactorGroup, np.ndarray | slice, np.ndarray]] = []
    many = False  # a group of 8 rows or more: the errors summed by np.sum (_row_error)
    for group, mask in picks:  # every group checked before any is evaluated
        if group.kernel is None or not group.gaussian:
            return None
        index = mask.nonzero()[0]  # np.flatnonzero of a 1-D mask
        n = index.size
        many = many or n >= 8
        first, last = int(index[0]), int(index[-1])
        chosen.append((group, slice(first, last + 1) if last - first + 1 == n else index, index))
    H = np.zeros((size, size))
    g = np.zeros(size)
    error = 0.0
    errors = []
    for group, rows, index in chosen:
        assert group.kernel is not None
        code, packed = group.kernel
        # column_map[column_block[index]], and whether none is -1 (a column left out)
        cols, inside = mapped_columns(group.column_block(source), index, column_map)
        if not inside:
            return None
        err, bad = kernels.group_accumulate(
            code, packed[rows], group.node[rows], group.sqrt_information[rows], x_hat, x_star,
            group.pose_columns, False, cols, H, g, True,
        )  # fmt: skip
        if bad >= 0:
            return None
        error += err
        errors.append(err)
    if many:  # every group's error as np.sum of its rows' errors, summed group after group
        error = 0.0
        for (group, rows, index), err in zip(chosen, errors, strict=True):
            error += _row_error(group, rows, x_hat) if index.size >= 8 else err
    return H, g, error


def _row_error(group: FactorGroup, rows: np.ndarray | slice, x_hat: np.ndarray) -> float:
    """The error of the rows ``rows`` of a compiled Gaussian group, summed by ``np.sum``.

    Bitwise the error :meth:`~swf_gtsam.window.backends.CompiledBackend.row_blocks` reports
    (the same per-row errors: the residual kernel shares the linearization's arithmetic).
    """
    assert group.kernel is not None
    code, packed = group.kernel
    _, errors, _ = kernels.group_errors(
        code, packed[rows], group.node[rows], group.sqrt_information[rows], x_hat,
        group.pose_columns,
    )  # fmt: skip
    return float(errors.sum())


def _subset_systems(
    blocks: Sequence[GroupBlocks], subsets: Sequence[Sequence[bool]], n: int
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """Dense ``(H, g, error)`` of each subset of the groups' blocks."""
    return [
        _dense(*_summed([b for b, keep in zip(blocks, mask, strict=True) if keep], n), n)
        for mask in subsets
    ]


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
    summed = COMPILED.add_to_dense([(g, None) for g in groups], layout, x_hat, x_star, local)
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
    columns: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray, float] | None:
    """:func:`accumulate` of the rows ``mask`` of each ``(group, mask)``, on the groups' layout.

    Bitwise what :func:`accumulate` gives for ``[group.subset(mask, layout) ...]``, without
    building those groups. ``columns``: only the system's rows and columns ``columns`` (in that
    order; the rows touch no other column), bitwise ``H[np.ix_(columns, columns)]`` and
    ``g[columns]`` of the full one. None if a group is not compiled and Gaussian, or its
    geometry is degenerate: the caller then takes the general path (which names the error).
    """
    return _rows_dense(picks, layout, x_hat, x_star, local, columns, True)


def accumulate_rows_hessian(
    picks: Sequence[tuple[FactorGroup, np.ndarray]],
    layout: StateLayout,
    x_hat: np.ndarray,
    x_star: np.ndarray,
    *,
    local: bool,
    columns: np.ndarray | None = None,
) -> np.ndarray | None:
    """The ``H`` of :func:`accumulate_rows` alone, bitwise (no gradient, no error summed).

    For callers that use only ``H = sum J^T J`` (the window's covariance); None where
    :func:`accumulate_rows` gives None.
    """
    summed = _rows_dense(picks, layout, x_hat, x_star, local, columns, False)
    return None if summed is None else summed[0]


def _rows_dense(
    picks: Sequence[tuple[FactorGroup, np.ndarray]],
    layout: StateLayout,
    x_hat: np.ndarray,
    x_star: np.ndarray,
    local: bool,
    columns: np.ndarray | None,
    gradient: bool,
) -> tuple[np.ndarray, np.ndarray, float] | None:
    """:func:`accumulate_rows`; ``gradient=False``: ``g`` left zero and the error 0."""
    rows = [(g, np.flatnonzero(mask)) for g, mask in picks]
    if columns is None:
        return COMPILED.add_to_dense(rows, layout, x_hat, x_star, local, gradient=gradient)
    column_map = np.full(layout.size, -1, dtype=np.int64)
    column_map[columns] = np.arange(columns.size)
    return COMPILED.add_to_dense(
        rows, layout, x_hat, x_star, local, column_map, columns.size, gradient=gradient
    )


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
