"""Dead-reckoned relative geometry of a short span of poses, with its uncertainty.

The front end decides on a landmark from the poses that observed it, expressed relative to one
of them (the *anchor*, the newest pose of the span), by composing the odometry between them
(paper eq. 2-4). Over a short span (the window, 20 steps) dead reckoning is accurate; a
dead-reckoned *world* position is not (it drifts without bound), so no world position is formed.

Pose composition and inverse (design page section 1, ``C(phi)`` the 2x2 rotation)::

    a (+) b = [p_a + C(phi_a) p_b, phi_a + phi_b],      u^-1 = [-C(phi_u)^T p_u, -phi_u],

(``a (+) b`` is :func:`~swf_gtsam.geometry.apply_odometry`).

Odometry ``u_(j+1)`` is the motion from pose ``j`` to ``j+1`` in the frame of pose ``j``, so
``T_j = T_(j+1) (+) u_(j+1)^-1``; expressed in the anchor's frame (``T_anchor = 0``)::

    T_anchor_j = T_anchor_(j+1) (+) u_(j+1)^-1,
    Sigma_j = A Sigma_(j+1) A^T + B I Q_(j+1) I^T B^T,

with ``A = d(a (+) b)/da``, ``B = d(a (+) b)/db`` at ``a = T_anchor_(j+1)``, ``b = u^-1`` and
``I = d u^-1 / du`` (first-order propagation of independent odometry noise ``Q``, in the
paper's global additive error state of the anchor frame).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["compose_D", "inverse", "inverse_D_pose", "poses_in_newest_frame"]

FloatArray = NDArray[np.float64]


def compose_D(a: ArrayLike, b: ArrayLike) -> tuple[FloatArray, FloatArray]:
    """``(d(a (+) b)/da, d(a (+) b)/db)`` in the global additive error state (3x3 each)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    c, s = math.cos(a[2]), math.sin(a[2])
    composed_D_a = np.array(
        [[1.0, 0.0, -s * b[0] - c * b[1]], [0.0, 1.0, c * b[0] - s * b[1]], [0.0, 0.0, 1.0]]
    )
    composed_D_b = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return composed_D_a, composed_D_b


def inverse(u: ArrayLike) -> FloatArray:
    """``u^-1 = [-C(phi_u)^T p_u, -phi_u]``."""
    u = np.asarray(u, dtype=float)
    c, s = math.cos(u[2]), math.sin(u[2])
    return np.array([-c * u[0] - s * u[1], s * u[0] - c * u[1], -u[2]])


def inverse_D_pose(u: ArrayLike) -> FloatArray:
    """``d u^-1 / du`` (3x3)."""
    u = np.asarray(u, dtype=float)
    c, s = math.cos(u[2]), math.sin(u[2])
    return np.array([[-c, -s, s * u[0] - c * u[1]], [s, -c, c * u[0] + s * u[1]], [0.0, 0.0, -1.0]])


def poses_in_newest_frame(
    increments: Sequence[ArrayLike], covariances: Sequence[ArrayLike]
) -> tuple[FloatArray, FloatArray]:
    """Poses ``0..m`` of a span in the frame of pose ``m``, and their covariances.

    Args:
        increments: ``m`` odometry increments, ``increments[j]`` from pose ``j`` to ``j+1``.
        covariances: their 3x3 covariances ``Q``.

    Returns:
        ``(poses (m+1, 3), covariances (m+1, 3, 3))``; row ``m`` is the anchor itself (zero pose,
        zero covariance). See the module docstring for the recursion.
    """
    m = len(increments)
    poses = np.zeros((m + 1, 3))
    cov = np.zeros((m + 1, 3, 3))
    for j in range(m - 1, -1, -1):
        # inverse, compose_D, inverse_D_pose and apply_odometry inlined, term by term the same
        u = np.asarray(increments[j], dtype=float)
        u0, u1, u2 = u[0], u[1], u[2]
        c_u, s_u = math.cos(u2), math.sin(u2)
        b0, b1 = -c_u * u0 - s_u * u1, s_u * u0 - c_u * u1
        a = poses[j + 1]
        c_a, s_a = math.cos(a[2]), math.sin(a[2])
        composed_D_a = np.array(
            [[1.0, 0.0, -s_a * b0 - c_a * b1], [0.0, 1.0, c_a * b0 - s_a * b1], [0.0, 0.0, 1.0]]
        )
        composed_D_b = np.array([[c_a, -s_a, 0.0], [s_a, c_a, 0.0], [0.0, 0.0, 1.0]])
        u_inv_D_u = np.array(
            [[-c_u, -s_u, s_u * u0 - c_u * u1], [s_u, -c_u, c_u * u0 + s_u * u1], [0.0, 0.0, -1.0]]
        )
        noise_D_u = composed_D_b @ u_inv_D_u
        cos_phi, sin_phi = np.cos(a[..., 2]), np.sin(a[..., 2])
        poses[j, 0] = a[0] + cos_phi * b0 - sin_phi * b1
        poses[j, 1] = a[1] + sin_phi * b0 + cos_phi * b1
        poses[j, 2] = a[2] + -u2
        cov[j] = (
            composed_D_a @ cov[j + 1] @ composed_D_a.T
            + noise_D_u @ np.asarray(covariances[j], dtype=float) @ noise_D_u.T
        )
    return poses, cov
