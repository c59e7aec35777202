"""Compiled (numba) loops of the invariant policy's coordinate maps (:mod:`.invariant`).

Each kernel does in one call what the numpy functions of :mod:`swf_gtsam.window.invariant` do
in several, with the same operations in the same order (bitwise the same results; the tests
check each against its numpy twin). Dense products go through ``np.dot``, which numba hands
to BLAS with the layouts of the numpy expression; the products of 2-vectors by ``C(phi)``
that numpy writes as ``einsum`` are written out as ``C00 w0 + C01 w1`` (einsum's order).
``C(phi) = [[cos phi, -sin phi], [sin phi, cos phi]]``.

A flat tangent vector ``v`` holds each pose at ``pose[i] .. pose[i] + 2`` (heading last) and
each landmark at ``point[j] .. point[j] + 1``; ``anchor`` is the anchor pose's heading column
(-1: none), ``c`` the centre (design page section 10).
"""

from __future__ import annotations

import numpy as np

from swf_gtsam.compiled import compiled
from swf_gtsam.geometry import wrap_angle_scalar

__all__ = [
    "flat_states",
    "stacked_states",
    "lever_columns",
    "transform_hessian",
    "prior_difference",
    "add_prior_terms",
    "chart_retract",
]


@compiled
def flat_states(
    x: np.ndarray,
    pose_rows: np.ndarray,
    pose_cols: np.ndarray,
    point_rows: np.ndarray,
    point_cols: np.ndarray,
    size: int,
) -> np.ndarray:
    """The ``(n, 3)`` stacked states ``x`` as one flat vector of length ``size``.

    ``v[pose_cols[i, k]] = x[pose_rows[i], k]`` (``k < 3``), ``v[point_cols[j, k]] =
    x[point_rows[j], k]`` (``k < 2``), zero elsewhere (:func:`.invariant.layout_flat`).
    """
    v = np.zeros(size)
    for i in range(pose_rows.shape[0]):
        for k in range(3):
            v[pose_cols[i, k]] = x[pose_rows[i], k]
    for j in range(point_rows.shape[0]):
        for k in range(2):
            v[point_cols[j, k]] = x[point_rows[j], k]
    return v


@compiled
def stacked_states(
    v: np.ndarray,
    like: np.ndarray,
    pose_rows: np.ndarray,
    pose_cols: np.ndarray,
    point_rows: np.ndarray,
    point_cols: np.ndarray,
) -> np.ndarray:
    """:func:`flat_states` undone: a copy of ``like`` ``(n, 3)`` with the entries of ``v``.

    A landmark's third column keeps ``like``'s value (:func:`.invariant._unflat`).
    """
    out = like.copy()
    for i in range(pose_rows.shape[0]):
        for k in range(3):
            out[pose_rows[i], k] = v[pose_cols[i, k]]
    for j in range(point_rows.shape[0]):
        for k in range(2):
            out[point_rows[j], k] = v[point_cols[j, k]]
    return out


@compiled
def lever_columns(
    pose: np.ndarray,
    point: np.ndarray,
    anchor: int,
    size: int,
    v: np.ndarray,
    centre: np.ndarray,
) -> np.ndarray:
    """``E_h`` ``(n, P)`` of ``M = I + E`` at ``v``: ``J (p - c) = (-(y - c_y), x - c_x)``.

    Column ``i`` (pose ``i``'s heading) holds that pose's lever in its position rows, and the
    anchor's column every landmark's lever (:func:`.invariant.levers`).
    """
    E_h = np.zeros((size, pose.shape[0]))
    a = -1
    for i in range(pose.shape[0]):
        o = pose[i]
        E_h[o, i] = -(v[o + 1] - centre[1])
        E_h[o + 1, i] = v[o] - centre[0]
        if o + 2 == anchor:
            a = i
    if a >= 0:
        for j in range(point.shape[0]):
            o = point[j]
            E_h[o, a] = -(v[o + 1] - centre[1])
            E_h[o + 1, a] = v[o] - centre[0]
    return E_h


@compiled
def transform_hessian(H: np.ndarray, heading: np.ndarray, E_h: np.ndarray) -> np.ndarray:
    """``M^T H M`` for ``M = I + E`` (``E`` in the ``heading`` columns), symmetrized.

    ``H + E^T H + H E + E^T H E`` with ``HE = H E_h``: ``HE`` added into the heading columns,
    its transpose into the heading rows, ``E_h^T HE`` into their crossings; then
    ``0.5 (out + out^T)`` (:func:`.invariant.transform_system`).
    """
    HE = np.dot(H, E_h)
    EHE = np.dot(E_h.T, HE)
    n, m = H.shape[0], heading.shape[0]
    out = H.copy()
    for i in range(n):
        for j in range(m):
            out[i, heading[j]] += HE[i, j]
    for i in range(n):
        for j in range(m):
            out[heading[j], i] += HE[i, j]
    for j in range(m):
        for k in range(m):
            out[heading[j], heading[k]] += EHE[j, k]
    sym = np.empty_like(out)
    for i in range(n):  # 0.5 (a + b) = 0.5 (b + a) exactly: one half, mirrored
        for k in range(i, n):
            sym[i, k] = 0.5 * (out[i, k] + out[k, i])
            sym[k, i] = sym[i, k]
    return sym


@compiled(inline=True)
def _turn_points(out: np.ndarray, w: np.ndarray, point: np.ndarray, cos: float, sin: float) -> None:
    """``out[point rows] = w @ C^T`` for the ``(Q, 2)`` rows ``w`` (numpy's product by BLAS)."""
    R = np.empty((2, 2))
    R[0, 0], R[0, 1], R[1, 0], R[1, 1] = cos, -sin, sin, cos
    turned = np.dot(w, R.T)
    for j in range(point.shape[0]):
        out[point[j]] = turned[j, 0]
        out[point[j] + 1] = turned[j, 1]


@compiled
def prior_difference(
    v: np.ndarray,
    v_e: np.ndarray,
    pose: np.ndarray,
    point: np.ndarray,
    anchor: int,
    centre: np.ndarray,
    mean_headings: np.ndarray,
) -> np.ndarray:
    """``eps~``: the chart difference of ``v`` from ``v_e``, turned about ``mean_headings``.

    :func:`.invariant.chart_difference` (``dtheta = wrap(phi - phi_e)``, ``rho = p - c -
    C(dtheta) (p_e - c)``, landmarks with the anchor's ``dtheta_a``), then
    :func:`.invariant.about_mean` (positions turned by ``C(-wrap(dtheta - mean_headings))``,
    the pose's own or the anchor's; the prior passes zeros, its ``turn_headings``).
    """
    c0, c1 = centre[0], centre[1]
    eps = v - v_e
    n_pose, n_point = pose.shape[0], point.shape[0]
    a = -1
    for i in range(n_pose):  # chart difference, poses
        o = pose[i]
        if o + 2 == anchor:
            a = i
        dth = wrap_angle_scalar(eps[o + 2])
        eps[o + 2] = dth
        ct, st = np.cos(dth), np.sin(dth)
        w0, w1 = v_e[o] - c0, v_e[o + 1] - c1
        eps[o] = v[o] - c0 - (ct * w0 + (-st) * w1)
        eps[o + 1] = v[o + 1] - c1 - (st * w0 + ct * w1)
    points = n_point > 0 and anchor >= 0
    if points:  # chart difference, landmarks (the anchor's dtheta)
        dth_a = wrap_angle_scalar(v[anchor] - v_e[anchor])
        w = np.empty((n_point, 2))
        for j in range(n_point):
            w[j, 0] = v_e[point[j]] - c0
            w[j, 1] = v_e[point[j] + 1] - c1
        _turn_points(eps, w, point, np.cos(dth_a), np.sin(dth_a))
        for j in range(n_point):
            o = point[j]
            eps[o] = v[o] - c0 - eps[o]
            eps[o + 1] = v[o + 1] - c1 - eps[o + 1]
    if n_pose == 0:
        return eps
    ca, sa = 0.0, 0.0
    for i in range(n_pose):  # about mean_headings
        o = pose[i]
        turn = -wrap_angle_scalar(eps[o + 2] - mean_headings[i])
        ct, st = np.cos(turn), np.sin(turn)
        if i == a:
            ca, sa = ct, st
        e0, e1 = eps[o], eps[o + 1]
        eps[o] = ct * e0 + (-st) * e1
        eps[o + 1] = st * e0 + ct * e1
    if points:
        w = np.empty((n_point, 2))
        for j in range(n_point):
            w[j, 0] = eps[point[j]]
            w[j, 1] = eps[point[j] + 1]
        _turn_points(eps, w, point, ca, sa)
    return eps


@compiled
def add_prior_terms(
    H: np.ndarray,
    g: np.ndarray,
    cols: np.ndarray,
    constant: float,
    b: np.ndarray,
    A: np.ndarray,
    eps: np.ndarray,
) -> float:
    """``H[cols, cols] += A``, ``g[cols] += b + A eps`` in place; returns the prior's cost.

    The cost is ``c + b^T eps + 0.5 eps^T A eps``
    (:meth:`.invariant.InvariantPrior.add_invariant_to`).
    """
    grad = b + np.dot(A, eps)
    for i in range(cols.shape[0]):
        g[cols[i]] += grad[i]
        for j in range(cols.shape[0]):
            H[cols[i], cols[j]] += A[i, j]
    return constant + np.dot(b, eps) + 0.5 * np.dot(np.dot(eps, A), eps)


@compiled
def chart_retract(
    v: np.ndarray,
    eps: np.ndarray,
    pose: np.ndarray,
    point: np.ndarray,
    anchor: int,
    centre: np.ndarray,
) -> np.ndarray:
    """``v (+) eps``: ``phi + dtheta`` (wrapped), ``c + C(dtheta) (p - c) + rho``.

    Landmarks turn with the anchor's ``dtheta`` (:func:`.invariant.chart_retract`).
    """
    c0, c1 = centre[0], centre[1]
    out = v + eps
    for i in range(pose.shape[0]):
        o = pose[i]
        dth = eps[o + 2]
        out[o + 2] = wrap_angle_scalar(v[o + 2] + dth)
        ct, st = np.cos(dth), np.sin(dth)
        w0, w1 = v[o] - c0, v[o + 1] - c1
        out[o] = c0 + (ct * w0 + (-st) * w1) + eps[o]
        out[o + 1] = c1 + (st * w0 + ct * w1) + eps[o + 1]
    if point.shape[0] and anchor >= 0:
        w = np.empty((point.shape[0], 2))
        for j in range(point.shape[0]):
            w[j, 0] = v[point[j]] - c0
            w[j, 1] = v[point[j] + 1] - c1
        _turn_points(out, w, point, np.cos(eps[anchor]), np.sin(eps[anchor]))
        for j in range(point.shape[0]):
            o = point[j]
            out[o] = c0 + out[o] + eps[o]
            out[o + 1] = c1 + out[o + 1] + eps[o + 1]
    return out
