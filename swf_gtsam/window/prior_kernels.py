"""Compiled evaluation of a planar marginal prior (its cost, and its terms added into ``H``, ``g``).

The prior is ``c + b_p^T d + 0.5 d^T A_p d`` with ``d = x - x_lin`` in the global additive error
state, a pose's heading difference wrapped (design page section 3, paper eq. 21-23). Its terms
at ``x_hat`` are ``A_p`` and ``b_p + A_p d``, converted to GTSAM's local increments by
``T = blockdiag(C(phi_hat), 1, ..., I2, ...)`` (design page section 6). These loops do in one
call what :class:`~swf_gtsam.window.marginal_prior.MarginalPrior`'s numpy path does in several
(the same operations in the same order; the products by ``np.dot``, which numba hands to BLAS).
"""

from __future__ import annotations

import math

import numpy as np

from swf_gtsam.compiled import compiled
from swf_gtsam.geometry import wrap_angle_scalar
from swf_gtsam.window.dense import scatter_add, to_local

__all__ = [
    "all_finite",
    "finite_terms",
    "flat_index",
    "prior_difference",
    "prior_cost",
    "add_prior_terms",
    "add_prior_terms_delta",
    "add_prior_hessian",
]


@compiled
def _finite_matrix(M: np.ndarray) -> bool:
    for i in range(M.shape[0]):
        for j in range(M.shape[1]):
            if not math.isfinite(M[i, j]):
                return False
    return True


@compiled
def _finite_vector(v: np.ndarray) -> bool:
    for i in range(v.shape[0]):
        if not math.isfinite(v[i]):
            return False
    return True


@compiled
def _finite_terms(A: np.ndarray, b: np.ndarray) -> bool:
    return _finite_matrix(A) and _finite_vector(b)


def _float(a: object, ndim: int) -> bool:
    return isinstance(a, np.ndarray) and a.dtype == np.float64 and a.ndim == ndim


def finite_terms(A: np.ndarray, b: np.ndarray) -> bool:
    """``bool(np.isfinite(A).all() and np.isfinite(b).all())``: one compiled scan.

    For a prior's information and gradient (a float64 matrix and vector; numpy otherwise).
    """
    if _float(A, 2) and _float(b, 1):
        return bool(_finite_terms(A, b))
    return all_finite(A) and all_finite(b)


def all_finite(a: np.ndarray) -> bool:
    """``bool(np.isfinite(a).all())``: a compiled scan for a float64 vector or matrix."""
    if isinstance(a, np.ndarray) and a.dtype == np.float64:
        if a.ndim == 2:
            return bool(_finite_matrix(a))
        if a.ndim == 1:
            return bool(_finite_vector(a))
    return bool(np.isfinite(a).all())


@compiled
def flat_index(codes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(pose offsets, element -> (state, offset in state))`` of states stacked in order.

    ``codes[i] = 2 dim_i + is_pose_i`` (``dim_i``: state ``i``'s tangent dimension;
    ``is_pose_i``: whether it is a ``Pose2``). The offsets of the ``Pose2`` states in the
    stacked tangent vector, and a ``(2, sum dim_i)`` array whose column ``e`` is the state of
    entry ``e`` and the entry's offset within that state.
    """
    n = codes.shape[0]
    total = 0
    n_poses = 0
    for i in range(n):
        total += codes[i] // 2
        n_poses += codes[i] % 2
    pose_offsets = np.empty(n_poses, dtype=np.int64)
    index = np.empty((2, total), dtype=np.int64)
    at = 0
    p = 0
    for i in range(n):
        dim = codes[i] // 2
        if codes[i] % 2:
            pose_offsets[p] = at
            p += 1
        for j in range(dim):
            index[0, at + j] = i
            index[1, at + j] = j
        at += dim
    return pose_offsets, index


@compiled(inline=True)
def prior_difference(x: np.ndarray, x_lin: np.ndarray, pose_offsets: np.ndarray) -> np.ndarray:
    """``d = x - x_lin``, each pose's heading (at its offset + 2) wrapped."""
    d = x - x_lin
    for p in range(pose_offsets.shape[0]):
        h = pose_offsets[p] + 2
        d[h] = wrap_angle_scalar(d[h])
    return d


@compiled(inline=True)
def _headings(x: np.ndarray, pose_offsets: np.ndarray) -> np.ndarray:
    """The poses' headings in the stacked tangent entries ``x`` (at each offset + 2)."""
    headings = np.empty(pose_offsets.shape[0])
    for p in range(pose_offsets.shape[0]):
        headings[p] = x[pose_offsets[p] + 2]
    return headings


@compiled(inline=True)
def _cost(constant: float, b: np.ndarray, A: np.ndarray, d: np.ndarray) -> float:
    return constant + np.dot(b, d) + 0.5 * np.dot(np.dot(d, A), d)


@compiled
def prior_cost(
    x: np.ndarray,
    x_lin: np.ndarray,
    pose_offsets: np.ndarray,
    constant: float,
    b: np.ndarray,
    A: np.ndarray,
) -> float:
    """``c + b^T d + 0.5 d^T A d`` at the stacked tangent entries ``x``."""
    return _cost(constant, b, A, prior_difference(x, x_lin, pose_offsets))


@compiled
def add_prior_terms(
    H: np.ndarray,
    g: np.ndarray,
    cols: np.ndarray,
    x: np.ndarray,
    x_lin: np.ndarray,
    pose_offsets: np.ndarray,
    constant: float,
    b: np.ndarray,
    A: np.ndarray,
    local: bool,
) -> float:
    """``H[cols, cols] += A'``, ``g[cols] += g'`` in place; returns the prior's cost.

    ``A' = A``, ``g' = b + A d`` in the global error state; with ``local`` ``T^T A T`` and
    ``T^T (b + A d)`` (:func:`~swf_gtsam.window.dense.to_local`, ``T`` at the headings of ``x``).
    """
    return add_prior_terms_delta(H, g, cols, x, x_lin, pose_offsets, constant, b, A, local)[0]


@compiled
def add_prior_terms_delta(
    H: np.ndarray,
    g: np.ndarray,
    cols: np.ndarray,
    x: np.ndarray,
    x_lin: np.ndarray,
    pose_offsets: np.ndarray,
    constant: float,
    b: np.ndarray,
    A: np.ndarray,
    local: bool,
) -> tuple[float, np.ndarray]:
    """:func:`add_prior_terms` and the difference ``d`` (:func:`prior_difference`) it used."""
    d = prior_difference(x, x_lin, pose_offsets)
    grad = b + np.dot(A, d)
    cost = _cost(constant, b, A, d)
    if local:
        A_local, grad_local = to_local(A, grad, pose_offsets, _headings(x, pose_offsets))
        scatter_add(H, g, cols, A_local, grad_local)
    else:
        scatter_add(H, g, cols, A, grad)
    return cost, d


@compiled
def add_prior_terms_mapped(
    H: np.ndarray,
    g: np.ndarray,
    column_map: np.ndarray,
    source_cols: np.ndarray,
    x: np.ndarray,
    x_lin: np.ndarray,
    pose_offsets: np.ndarray,
    constant: float,
    b: np.ndarray,
    A: np.ndarray,
    local: bool,
) -> tuple[bool, float, np.ndarray, np.ndarray]:
    """:func:`add_prior_terms_delta` into the columns ``column_map[source_cols]``.

    ``(added, cost, cols, d)``: ``cols = column_map[source_cols]`` (numpy's gather); when one
    of them is negative (a state without a column in ``H``) nothing is added (``added``
    False, ``cost`` 0, ``d`` empty), else the terms are added as
    :func:`add_prior_terms_delta` adds them into ``cols``.
    """
    m = source_cols.shape[0]
    cols = np.empty(m, dtype=column_map.dtype)
    for i in range(m):
        cols[i] = column_map[source_cols[i]]
    for i in range(m):
        if cols[i] < 0:
            return False, 0.0, cols, np.zeros(0)
    cost, d = add_prior_terms_delta(H, g, cols, x, x_lin, pose_offsets, constant, b, A, local)
    return True, cost, cols, d


@compiled
def add_prior_hessian(
    H: np.ndarray,
    cols: np.ndarray,
    x: np.ndarray,
    pose_offsets: np.ndarray,
    A: np.ndarray,
    local: bool,
) -> None:
    """``H[cols, cols] += A'`` in place: the ``H`` of :func:`add_prior_terms` alone, bitwise.

    ``A' = A``; with ``local`` ``T^T A T`` (``T`` at the headings of ``x``). No gradient, no cost.
    """
    m = cols.shape[0]
    if local:
        A, _ = to_local(A, np.zeros(m), pose_offsets, _headings(x, pose_offsets))
    for i in range(m):
        for j in range(m):
            H[cols[i], cols[j]] += A[i, j]
