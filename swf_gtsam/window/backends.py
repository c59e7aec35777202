"""Linearization backends: how one factor group is evaluated and linearized.

A backend answers three questions about a :class:`~swf_gtsam.window.groups.FactorGroup` (all
in the paper's global error state; ``local=True`` converts the pose Jacobians to GTSAM's
increment at the estimate, ``J_local = J_global(x*) blockdiag(C(phi_hat), 1)``, design page
section 6): the per-factor errors at ``x_hat`` (:meth:`errors`), the per-factor ``J^T e`` and
``J^T J`` with residuals at ``x_hat`` and Jacobians at ``x*`` (:meth:`blocks`), and the same
summed straight into a dense ``H``, ``g`` (:meth:`add_to_dense`).

- :data:`REFERENCE` (:class:`ReferenceBackend`): numpy, through the factor type's vectorized
  ``evaluate``; works for every type, and raises the named error of a degenerate geometry.
- :data:`COMPILED` (:class:`CompiledBackend`): the package's planar factor types through the
  compiled kernels of :mod:`swf_gtsam.factors.kernels`; it returns None where it does not
  apply (a type without kernels, a robust model for the dense sum, a degenerate geometry) and
  the caller falls back to the reference. Its results equal the reference's (the kernel tests).

- :data:`~swf_gtsam.window.gtsam_backend.GTSAM` (:mod:`swf_gtsam.window.gtsam_backend`): any
  group through GTSAM's ``linearize``; groups of a ``GtsamFactor`` (a GTSAM factor the package
  has no kernel for) take that path through the reference backend's ``evaluate``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from swf_gtsam import value_types
from swf_gtsam.factors import kernels
from swf_gtsam.factors.base import StateKind
from swf_gtsam.geometry import global_D_local
from swf_gtsam.noise import robust_sqrt_weights
from swf_gtsam.window.groups import FactorGroup, block_positions, slot_columns, slot_dims
from swf_gtsam.window.layout import StateLayout

__all__ = [
    "GroupBlocks",
    "ReferenceBackend",
    "CompiledBackend",
    "REFERENCE",
    "COMPILED",
    "evaluate_whitened",
    "robust_errors",
]


class GroupBlocks(NamedTuple):
    """One group's scatter indices and values of ``g`` and ``H`` (factor-major), its error."""

    g_idx: np.ndarray
    g_val: np.ndarray
    h_idx: np.ndarray
    h_val: np.ndarray
    error: float


def _whiten(sqrt_information: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``R_i x_i`` for stacked ``R`` ``(N, d, d)`` and ``x`` ``(N, d)`` or ``(N, d, k)``."""
    if sqrt_information.shape[1] == 1:  # scalar measurements (bearings): a plain product
        s = sqrt_information[:, 0, 0]
        return x * (s[:, None] if x.ndim == 2 else s[:, None, None])
    if x.ndim == 2:
        return np.matmul(sqrt_information, x[:, :, None])[:, :, 0]
    return np.matmul(sqrt_information, x)


def robust_errors(group: FactorGroup, e: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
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


def evaluate_whitened(
    group: FactorGroup, x_hat: np.ndarray, x_star: np.ndarray, *, local: bool
) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """Whitened residuals ``(N, d)``, Jacobians per slot, and per-factor errors ``(N,)``."""
    hat = [x_hat[group.node[:, j], : kind.width] for j, kind in enumerate(group.kinds)]
    star = (
        hat
        if x_star is x_hat
        else [x_star[group.node[:, j], : kind.width] for j, kind in enumerate(group.kinds)]
    )
    r, jacs = group.cls.evaluate(group.params, hat, star, group.keys)
    assert jacs is not None
    e = _whiten(group.sqrt_information, r)
    jw = [_whiten(group.sqrt_information, jac) for jac in jacs]
    if local:
        for j, kind in enumerate(group.kinds):
            if kind is StateKind.POSE:
                jw[j] = jw[j] @ global_D_local(hat[j][:, 2])
            elif not kind.planar:
                jw[j] = jw[j] @ value_types.global_D_local_rows(kind, hat[j])
    errors, sqrt_w = robust_errors(group, e)
    if sqrt_w is not None:
        e = e * sqrt_w[:, None]
        jw = [j * sqrt_w[:, None, None] for j in jw]
    return e, jw, errors


class ReferenceBackend:
    """numpy evaluation through the factor type's vectorized ``evaluate`` (every type)."""

    def errors(self, group: FactorGroup, x_hat: np.ndarray) -> np.ndarray:
        """Per-factor errors ``(N,)`` at ``x_hat`` (residuals only)."""
        hat = [x_hat[group.node[:, j], : kind.width] for j, kind in enumerate(group.kinds)]
        r, _ = group.cls.evaluate(group.params, hat, None, group.keys)
        return robust_errors(group, _whiten(group.sqrt_information, r))[0]

    def blocks(
        self,
        group: FactorGroup,
        layout: StateLayout,
        x_hat: np.ndarray,
        x_star: np.ndarray,
        local: bool,
    ) -> GroupBlocks:
        """The per-factor ``J^T e`` and ``J^T J`` (``J = [J_0 ... J_k]`` per factor)."""
        g_idx, h_idx = group.scatter(layout)
        e, jw, errors = evaluate_whitened(group, x_hat, x_star, local=local)
        jac = jw[0] if len(jw) == 1 else np.concatenate(jw, axis=2)  # (N, d, D)
        g_val = np.matmul(e[:, None, :], jac)
        h_val = np.matmul(np.swapaxes(jac, 1, 2), jac)
        return GroupBlocks(g_idx, g_val.ravel(), h_idx, h_val.ravel(), float(errors.sum()))


class CompiledBackend:
    """The compiled planar kernels (:mod:`swf_gtsam.factors.kernels`); None: not applicable."""

    def errors(self, group: FactorGroup, x_hat: np.ndarray) -> np.ndarray | None:
        """:meth:`ReferenceBackend.errors` by the kernels."""
        if group.kernel is None:
            return None
        code, packed = group.kernel
        e, errors, bad = kernels.group_errors(
            code, packed, group.node, group.sqrt_information, x_hat, group.pose_columns
        )
        if bad >= 0:
            return None
        return errors if group.gaussian else robust_errors(group, e)[0]

    def blocks(
        self,
        group: FactorGroup,
        layout: StateLayout,
        x_hat: np.ndarray,
        x_star: np.ndarray,
        local: bool,
        with_h: bool = True,
    ) -> GroupBlocks | None:
        """:meth:`ReferenceBackend.blocks` by the kernels (``with_h=False``: no ``J^T J``)."""
        if group.kernel is None:
            return None
        g_idx, h_idx = group.scatter(layout)
        code, packed = group.kernel
        e, g_val, h_val, errors, bad = kernels.group_blocks(
            code, packed, group.node, group.sqrt_information, x_hat, x_star,
            group.pose_columns, local, with_h,
        )  # fmt: skip
        if bad >= 0:
            return None
        if not group.gaussian:
            errors, sqrt_w = robust_errors(group, e)
            if sqrt_w is not None:
                w = sqrt_w * sqrt_w
                g_val *= w[:, None]
                h_val *= w[:, None, None]
        return GroupBlocks(g_idx, g_val.ravel(), h_idx, h_val.ravel(), float(errors.sum()))

    def row_blocks(
        self,
        group: FactorGroup,
        rows: np.ndarray,
        layout: StateLayout,
        x_hat: np.ndarray,
        x_star: np.ndarray,
        local: bool,
    ) -> GroupBlocks | None:
        """:meth:`blocks` of ``group.subset(rows, layout)`` for a Gaussian group.

        ``group`` belongs to another layout; its rows are evaluated on ``layout`` without
        building the subset group.
        """
        if group.kernel is None or not group.gaussian:
            return None
        code, packed = group.kernel
        node = layout.nodes(group.keys[rows])
        _, g_val, h_val, errors, bad = kernels.group_blocks(
            code, packed[rows], node, group.sqrt_information[rows], x_hat, x_star,
            group.pose_columns, local, True,
        )  # fmt: skip
        if bad >= 0:
            return None
        cols = slot_columns(node, layout.offsets, slot_dims(group.kinds))
        h_idx = block_positions(cols, layout.size)
        return GroupBlocks(cols.ravel(), g_val.ravel(), h_idx, h_val.ravel(), float(errors.sum()))

    def add_to_dense(
        self,
        picks: Sequence[tuple[FactorGroup, np.ndarray | None]],
        layout: StateLayout,
        x_hat: np.ndarray,
        x_star: np.ndarray,
        local: bool,
        column_map: np.ndarray | None = None,
        size: int | None = None,
        *,
        gradient: bool = True,
    ) -> tuple[np.ndarray, np.ndarray, float] | None:
        """Rows ``i`` of each ``(group, i)`` (None: all) summed straight into a dense ``H``, ``g``.

        Group after group. ``column_map`` (with ``size``): the system is summed into ``size``
        columns, layout column ``c`` going to ``column_map[c]`` (each entry receives the same
        terms in the same order as its column of the full system). None if a group is not
        compiled and Gaussian, its geometry is degenerate, or a row touches a column that
        ``column_map`` leaves out (-1). ``gradient=False``: ``H`` alone (bitwise the same),
        ``g`` left zero and the error 0.
        """
        if not all(g.kernel is not None and g.gaussian for g, _ in picks):
            return None
        n = layout.size if size is None else size
        H = np.zeros((n, n))
        g_vec = np.zeros(n)
        error = 0.0
        for group, rows in picks:
            assert group.kernel is not None
            code, packed = group.kernel
            node, sqrt_info, cols = group.node, group.sqrt_information, group.column_block(layout)
            if rows is not None:
                packed, node, sqrt_info, cols = (
                    packed[rows],
                    node[rows],
                    sqrt_info[rows],
                    cols[rows],
                )
            if column_map is not None:
                cols = column_map[cols]
                if cols.size and cols.min() < 0:
                    return None  # a row touches a column left out
            err, bad = kernels.group_accumulate(
                code, packed, node, sqrt_info, x_hat, x_star, group.pose_columns, local, cols, H,
                g_vec, gradient,
            )  # fmt: skip
            if bad >= 0:
                return None
            error += err
        return H, g_vec, error


#: The numpy reference backend.
REFERENCE = ReferenceBackend()
#: The compiled planar backend.
COMPILED = CompiledBackend()
