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

from swf_gtsam.compiled import compiled

__all__ = [
    "J",
    "wrap_angle",
    "rotation",
    "global_D_local",
    "pose_retract",
    "retract_rows",
    "pose_local_coordinates",
]

#: ``J = C(pi/2)``: the derivative of a rotation, ``dC/dphi = J C``.
J = np.array([[0.0, -1.0], [1.0, 0.0]])


def wrap_angle(angle: np.ndarray | float) -> np.ndarray:
    """Wrap angles to ``[-pi, pi)``."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi


def rotation(phi: np.ndarray | float) -> np.ndarray:
    """``C(phi)`` for every entry of ``phi``: shape ``phi.shape + (2, 2)``."""
    phi = np.asarray(phi, dtype=float)
    c, s = np.cos(phi), np.sin(phi)
    out = np.empty(phi.shape + (2, 2))
    out[..., 0, 0] = c
    out[..., 0, 1] = -s
    out[..., 1, 0] = s
    out[..., 1, 1] = c
    return out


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
    out = np.empty(theta.shape + (2, 2))
    out[..., 0, 0] = a
    out[..., 0, 1] = -b
    out[..., 1, 0] = b
    out[..., 1, 1] = a
    return out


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
    formulas, small-turn series below ``1e-8`` rad); rows ``point_rows`` get
    ``x[point_rows, :2] + dx[point_cols]``.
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
        out[i, 2] = (x[i, 2] + vt + np.pi) % (2.0 * np.pi) - np.pi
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
    t = np.einsum(
        "...ji,...j->...i", rotation(pose[..., 2]), other[..., :2] - pose[..., :2]
    )
    v_xy = np.linalg.solve(_se2_v_matrix(theta), t[..., None])[..., 0]
    return np.concatenate([v_xy, theta[..., None]], axis=-1)
