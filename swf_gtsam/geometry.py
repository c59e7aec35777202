"""Planar geometry in the paper's notation, vectorized over leading axes.

``C(phi)`` is the 2x2 rotation and ``J = [[0, -1], [1, 0]]`` so that ``dC/dphi = J C``
(design page section 1). Poses are ``[x, y, phi]`` arrays in the global frame.

Two tangent spaces meet in this package:

- the paper's **global additive** error state ``dx = [dp; dphi]`` (all Jacobians are written
  in it, at a linearization point);
- GTSAM's **local** increment of ``Pose2.retract(v) = compose(Expmap(v))`` at the current
  estimate, in which the solver steps and covariances are reported.

To first order ``dp = C(phi_hat) v_xy`` and ``dphi = v_phi``, so a global Jacobian becomes the
Jacobian for the increment as ``H_global @ global_D_local(phi_hat)`` (design page section 6).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from swf_gtsam.compiled import compiled

__all__ = [
    "J",
    "wrap_angle",
    "wrap_angle_scalar",
    "apply_odometry",
    "rotation",
    "global_D_local",
    "pose_retract",
    "retract_rows",
    "pose_local_coordinates",
]

#: ``J = C(pi/2)``: the derivative of a rotation, ``dC/dphi = J C``.
J = np.array([[0.0, -1.0], [1.0, 0.0]])


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Angles wrapped to ``[-pi, pi)``: ``w = (a + pi) mod 2 pi - pi`` (elementwise).

    The package's one convention: ``+pi`` comes back as ``-pi``. The rounding of
    ``a + pi`` can make ``w`` exactly ``+pi`` (for ``a`` within an ulp below ``-pi``); that
    is mapped to ``-pi`` too, so ``-pi <= w < pi`` always holds. The result carries an
    absolute rounding error of up to about ``4e-16`` (an ulp of ``pi``), also for ``a``
    already in range. :func:`wrap_angle_scalar` is the compiled twin for numba loops, bit for
    bit the same.
    """
    w = (np.asarray(angle, dtype=float) + np.pi) % (2.0 * np.pi) - np.pi
    return np.where(w >= np.pi, -np.pi, w)


@compiled(inline=True)
def wrap_angle_scalar(angle: float) -> float:
    """:func:`wrap_angle` of one float, for compiled (numba) loops (inlined into them).

    Numba's on-disk cache of a caller in another module (the factor kernels, the bearing
    triangulation) does not notice an edit here: after one, delete their cached ``*.nbi`` /
    ``*.nbc`` files (in ``__pycache__`` or ``NUMBA_CACHE_DIR``).
    """
    w = (angle + np.pi) % (2.0 * np.pi) - np.pi
    return -np.pi if w >= np.pi else w


def apply_odometry(pose: ArrayLike, u: ArrayLike) -> np.ndarray:
    """Dead reckoning: odometry ``u`` applied to ``pose`` with the motion model (paper eq. 2-4).

    ``p_k = p_(k-1) + C(phi_(k-1)) u_p``, ``phi_k = phi_(k-1) + u_phi``. The heading is
    returned unwrapped (``phi_(k-1) + u_phi``). Broadcasts over leading axes. The
    estimators' initial values of new poses and the benchmarks' dead-reckoned tracks come from
    it; the front end's recursion (:func:`~swf_gtsam.dead_reckoning.poses_in_newest_frame`)
    writes the same step out term by term, tested bitwise against it.
    """
    start = np.asarray(pose, dtype=float)
    inc = np.asarray(u, dtype=float)
    cos_phi, sin_phi = np.cos(start[..., 2]), np.sin(start[..., 2])
    return np.stack(
        [
            start[..., 0] + cos_phi * inc[..., 0] - sin_phi * inc[..., 1],
            start[..., 1] + sin_phi * inc[..., 0] + cos_phi * inc[..., 1],
            start[..., 2] + inc[..., 2],
        ],
        axis=-1,
    )


def _scaled_rotation(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``[[a, -b], [b, a]]`` for every entry of ``a`` and ``b``: shape ``a.shape + (2, 2)``."""
    out = np.empty(a.shape + (2, 2))
    out[..., 0, 0] = a
    out[..., 0, 1] = -b
    out[..., 1, 0] = b
    out[..., 1, 1] = a
    return out


def rotation(phi: np.ndarray | float) -> np.ndarray:
    """``C(phi)`` for every entry of ``phi``: shape ``phi.shape + (2, 2)``."""
    phi = np.asarray(phi, dtype=float)
    return _scaled_rotation(np.cos(phi), np.sin(phi))


def global_D_local(phi: np.ndarray | float) -> np.ndarray:
    """``blockdiag(C(phi), 1)``: global additive error of a pose per GTSAM local increment.

    Exact at a zero increment: ``d/dv [p, phi] o Expmap(v) |_(v=0)``.
    """
    phi = np.asarray(phi, dtype=float)
    out = np.zeros(phi.shape + (3, 3))
    out[..., :2, :2] = rotation(phi)
    out[..., 2, 2] = 1.0
    return out


def _se2_v_matrix(theta: np.ndarray) -> np.ndarray:
    """``V(theta)`` of the SE(2) exponential: translation part is ``V(theta) v_xy``."""
    theta = np.asarray(theta, dtype=float)
    small = np.abs(theta) < 1e-8
    safe = np.where(small, 1.0, theta)
    a = np.where(small, 1.0 - theta**2 / 6.0, np.sin(safe) / safe)
    # 1 - cos(t) = 2 sin^2(t/2): the plain form cancels (b = 0 at t ~ 1e-8, 2% off at 1e-7).
    b = np.where(small, theta / 2.0, 2.0 * np.sin(0.5 * safe) ** 2 / safe)
    return _scaled_rotation(a, b)


def pose_retract(pose: np.ndarray, v: np.ndarray) -> np.ndarray:
    """GTSAM's ``Pose2.retract(v) = pose.compose(Expmap(v))``, vectorized."""
    pose = np.asarray(pose, dtype=float)
    v = np.asarray(v, dtype=float)
    t_local = np.einsum("...ij,...j->...i", _se2_v_matrix(v[..., 2]), v[..., :2])
    p = pose[..., :2] + np.einsum("...ij,...j->...i", rotation(pose[..., 2]), t_local)
    phi = wrap_angle(pose[..., 2] + v[..., 2])
    return np.concatenate([p, phi[..., None]], axis=-1)


@compiled
def retract_rows(
    x: np.ndarray,
    dx: np.ndarray,
    pose_rows: np.ndarray,
    pose_cols: np.ndarray,
    point_rows: np.ndarray,
    point_cols: np.ndarray,
) -> np.ndarray:
    """The window's retract of stacked states, in one compiled loop (a new ``(n, 3)`` array).

    Rows ``pose_rows`` of ``x`` are :func:`pose_retract` ed by ``dx[pose_cols]`` (the same
    formulas, small-turn series below ``1e-8`` rad, headings wrapped by
    :func:`wrap_angle_scalar`); rows ``point_rows`` get ``x[point_rows, :2] + dx[point_cols]``.
    """
    out = x.copy()
    for k in range(pose_rows.shape[0]):
        i = pose_rows[k]
        vx, vy, vt = dx[pose_cols[k, 0]], dx[pose_cols[k, 1]], dx[pose_cols[k, 2]]
        if abs(vt) < 1e-8:
            a, b = 1.0 - vt * vt / 6.0, vt / 2.0
        else:
            a = np.sin(vt) / vt
            b = 2.0 * np.sin(0.5 * vt) ** 2 / vt
        tx, ty = a * vx - b * vy, b * vx + a * vy
        c, s = np.cos(x[i, 2]), np.sin(x[i, 2])
        out[i, 0] = x[i, 0] + (c * tx - s * ty)
        out[i, 1] = x[i, 1] + (s * tx + c * ty)
        out[i, 2] = wrap_angle_scalar(x[i, 2] + vt)
    for k in range(point_rows.shape[0]):
        i = point_rows[k]
        out[i, 0] = x[i, 0] + dx[point_cols[k, 0]]
        out[i, 1] = x[i, 1] + dx[point_cols[k, 1]]
    return out


def pose_local_coordinates(pose: np.ndarray, other: np.ndarray) -> np.ndarray:
    """GTSAM's ``pose.localCoordinates(other) = Logmap(pose.between(other))``, vectorized."""
    pose = np.asarray(pose, dtype=float)
    other = np.asarray(other, dtype=float)
    theta = wrap_angle(other[..., 2] - pose[..., 2])
    t = np.einsum("...ji,...j->...i", rotation(pose[..., 2]), other[..., :2] - pose[..., :2])
    v_xy = np.linalg.solve(_se2_v_matrix(theta), t[..., None])[..., 0]
    return np.concatenate([v_xy, theta[..., None]], axis=-1)
