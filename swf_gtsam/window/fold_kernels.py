"""Compiled element loops of the fold's Schur complement and of the map's gain update.

The fold eliminates the leading ``n_m`` columns of ``0.5 x^T H x + g^T x`` (paper eq. 21-23):
``A_p = sym(H_RR - H_MR^T A_MM^-1 H_MR)``, ``b_p = g_R - H_MR^T A_MM^-1 g_M``, and carries the
map's gain through it (:func:`~swf_gtsam.window.map_conditional.fold_map`): ``G' = G_R - G_M
S``, ``h' = h - G_M s``. The products stay numpy's (BLAS) and the factorization LAPACK's; these
loops do the element work around them (gathers, differences, symmetrization, finiteness)
that numpy does in several calls, with the same operations on the same operands: bitwise the
same arrays (``sym(M) = 0.5 (M + M^T)`` entry by entry; no product is fused into a sum).
"""

from __future__ import annotations

import math

import numpy as np

from swf_gtsam.compiled import compiled

__all__ = [
    "rows_touching",
    "mapped_columns",
    "dropped_rhs",
    "symmetrized_difference",
    "schur_terms",
    "symmetrized",
    "map_columns",
    "gain_rows",
    "gain_update",
]


@compiled
def dropped_rhs(H: np.ndarray, g: np.ndarray, n_m: int) -> tuple[np.ndarray, bool]:
    """``([H_MR, g_M], finite)``: the right-hand side of ``A_MM^-1 [H_MR, g_M]``.

    ``H_MR = H[:n_m, n_m:]``, ``g_M = g[:n_m]`` side by side (``np.column_stack``'s array);
    ``finite``: whether ``H[:n_m]`` (``A_MM`` and ``H_MR``) and ``g_M`` are finite.
    """
    n = H.shape[0]
    k = n - n_m
    rhs = np.empty((n_m, k + 1))
    finite = True
    for i in range(n_m):
        for j in range(n_m):
            if not math.isfinite(H[i, j]):
                finite = False
        for j in range(k):
            v = H[i, n_m + j]
            if not math.isfinite(v):
                finite = False
            rhs[i, j] = v
        v = g[i]
        if not math.isfinite(v):
            finite = False
        rhs[i, k] = v
    return rhs, finite


@compiled
def symmetrized_difference(H: np.ndarray, n_m: int, X: np.ndarray) -> np.ndarray:
    """``0.5 (D + D^T)`` with ``D = H[n_m:, n_m:] - X`` (numpy's ``A - X``, then ``sym``)."""
    k = H.shape[0] - n_m
    out = np.empty((k, k))
    for i in range(k):
        for j in range(k):
            a = H[n_m + i, n_m + j] - X[i, j]
            b = H[n_m + j, n_m + i] - X[j, i]
            out[i, j] = 0.5 * (a + b)
    return out


@compiled
def schur_terms(
    H: np.ndarray, g: np.ndarray, n_m: int, X: np.ndarray, v: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(0.5 (D + D^T), g[n_m:] - v)`` with ``D = H[n_m:, n_m:] - X``.

    :func:`symmetrized_difference` and numpy's ``g_R - v``: the Schur complement's ``A_p``
    and ``b_p`` for ``X = H_MR^T S``, ``v = H_MR^T s``.
    """
    k = H.shape[0] - n_m
    out = np.empty((k, k))
    for i in range(k):
        for j in range(k):
            a = H[n_m + i, n_m + j] - X[i, j]
            b = H[n_m + j, n_m + i] - X[j, i]
            out[i, j] = 0.5 * (a + b)
    b_p = np.empty(k)
    for i in range(k):
        b_p[i] = g[n_m + i] - v[i]
    return out, b_p


@compiled
def symmetrized(M: np.ndarray) -> tuple[np.ndarray, bool]:
    """``(0.5 (M + M^T), finite)``: the symmetric part and whether it is finite."""
    n = M.shape[0]
    out = np.empty((n, n))
    finite = True
    for i in range(n):
        for j in range(n):
            v = 0.5 * (M[i, j] + M[j, i])
            if not math.isfinite(v):
                finite = False
            out[i, j] = v
    return out, finite


@compiled
def map_columns(gain: np.ndarray, cols: np.ndarray, n: int, n_m: int) -> tuple[np.ndarray, bool]:
    """``(G_all, finite)``: the gain's columns ``gain[:, :-1]`` at columns ``cols`` of ``n``.

    ``G_all`` is zero elsewhere (numpy's ``G_all[:, cols] = gain[:, :-1]`` into zeros);
    ``finite``: whether ``G_all[:, :n_m]`` (the leaving columns) is finite.
    """
    rows = gain.shape[0]
    G_all = np.zeros((rows, n))
    for i in range(rows):
        for j in range(cols.shape[0]):
            G_all[i, cols[j]] = gain[i, j]
    finite = True
    for i in range(rows):
        for j in range(n_m):
            if not math.isfinite(G_all[i, j]):
                finite = False
    return G_all, finite


@compiled
def gain_rows(G_all: np.ndarray, n_m: int, M: np.ndarray, h: np.ndarray) -> np.ndarray:
    """``[G_all[:, n_m:] - M, h]``: the new gain (numpy's difference, then ``column_stack``)."""
    rows = G_all.shape[0]
    k = G_all.shape[1] - n_m
    out = np.empty((rows, k + 1))
    for i in range(rows):
        for j in range(k):
            out[i, j] = G_all[i, n_m + j] - M[i, j]
        out[i, k] = h[i]
    return out


@compiled
def gain_update(
    G_all: np.ndarray, n_m: int, M: np.ndarray, gain: np.ndarray, v: np.ndarray, w: np.ndarray
) -> np.ndarray:
    """``[G_all[:, n_m:] - M, (gain[:, -1] + v) - w]``: the map's new gain at once.

    numpy's ``h = gain[:, -1] + v``, ``h - w`` and :func:`gain_rows` entry by entry, for the
    fold's ``v = G delta`` (the old gain at the fold's point), ``w = G_M s``, ``M = G_M S``.
    """
    rows = G_all.shape[0]
    k = G_all.shape[1] - n_m
    last = gain.shape[1] - 1
    out = np.empty((rows, k + 1))
    for i in range(rows):
        for j in range(k):
            out[i, j] = G_all[i, n_m + j] - M[i, j]
        out[i, k] = (gain[i, last] + v[i]) - w[i]
    return out


@compiled
def rows_touching(node: np.ndarray, leaving: np.ndarray) -> np.ndarray:
    """Per row of ``node``, whether it touches a ``leaving`` row: ``leaving[node].any(axis=1)``.

    ``node``: a group's factors' layout rows (one row per factor, one column per slot).
    """
    out = np.zeros(node.shape[0], dtype=np.bool_)
    for i in range(node.shape[0]):
        for j in range(node.shape[1]):
            if leaving[node[i, j]]:
                out[i] = True
                break
    return out


@compiled
def mapped_columns(
    block: np.ndarray, rows: np.ndarray, column_map: np.ndarray
) -> tuple[np.ndarray, bool]:
    """``(column_map[block[rows]], inside)``: the rows' columns mapped, and whether all are >= 0.

    ``block``: a group's ``(N, D)`` layout columns (:meth:`FactorGroup.column_block`);
    ``rows``: the rows taken; ``column_map``: each layout column's column elsewhere, -1 for
    none (:meth:`StateLayout.columns_in`). ``out`` equals ``column_map[block[rows]]`` and
    ``inside`` its ``min() >= 0`` (an empty selection counts as inside).
    """
    n, d = rows.shape[0], block.shape[1]
    out = np.empty((n, d), dtype=np.int64)
    inside = True
    for i in range(n):
        for j in range(d):
            c = column_map[block[rows[i], j]]
            out[i, j] = c
            if c < 0:
                inside = False
    return out, inside
