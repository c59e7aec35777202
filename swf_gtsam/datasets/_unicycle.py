"""Unicycle odometry: one step from ``(v, omega)``, and the composition of several steps.

A step holds speed ``v`` and turn rate ``omega`` constant over ``dt``, so the robot moves on
an arc, the exponential of the twist ``[v, 0, omega] dt``. With ``a = omega dt``:

    u = [v dt sin(a)/a,  v dt (1 - cos a)/a,  a]           (motion in the frame at the start)

Its covariance is first order in the speed and rate noise, plus a lateral-slip variance
``sigma_lat^2`` on ``u_y`` (a unicycle cannot move sideways, so without it ``Q`` has rank 2):

    Q = G diag(var_v, var_omega) G^T + diag(0, sigma_lat^2, 0),    G = du/d[v, omega]

Composition of ``U`` (start -> i) with ``u`` (i -> i+1), both as 3-vectors
(design page section 1: ``p' = p + C(phi) u_p``, ``phi' = phi + u_phi``):

    U' = [U_p + C(U_phi) u_p,  U_phi + u_phi]
    Q_U' = A Q_U A^T + B Q_u B^T,  A = [[I2, J C(U_phi) u_p], [0, 1]],  B = diag(C(U_phi), 1)

with ``J = [[0, -1], [1, 0]]``; the increments are independent, so no cross terms.
"""

from __future__ import annotations

import numpy as np

__all__ = ["arc_increments", "compose_increments", "step_covariances"]

# Below this |omega dt| the arc functions are evaluated by their Taylor series, whose
# truncation error (~a^6 / 5040) is far below double precision there.
_SMALL_ANGLE = 1e-3


def arc_increments(
    v: np.ndarray, omega: np.ndarray, dt: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per-step arc motions ``u`` (n x 3) and their Jacobians ``G = du/d[v, omega]`` (n x 3 x 2)."""
    v, omega, dt = (np.asarray(x, dtype=float).ravel() for x in (v, omega, dt))
    a = omega * dt
    small = np.abs(a) < _SMALL_ANGLE
    safe = np.where(small, 1.0, a)
    a2 = a * a
    # s(a) = sin(a)/a, c(a) = (1 - cos a)/a and their derivatives in a
    s = np.where(small, 1 - a2 / 6 + a2 * a2 / 120, np.sin(safe) / safe)
    c = np.where(small, a / 2 - a * a2 / 24 + a * a2 * a2 / 720, (1 - np.cos(safe)) / safe)
    ds = np.where(small, -a / 3 + a * a2 / 30, (safe * np.cos(safe) - np.sin(safe)) / safe**2)
    dc = np.where(
        small, 0.5 - a2 / 8 + a2 * a2 / 144, (safe * np.sin(safe) - 1 + np.cos(safe)) / safe**2
    )
    u = np.stack([v * dt * s, v * dt * c, a], axis=1)
    jac = np.zeros((len(a), 3, 2))
    jac[:, 0, 0] = dt * s
    jac[:, 1, 0] = dt * c
    jac[:, 0, 1] = v * dt * dt * ds
    jac[:, 1, 1] = v * dt * dt * dc
    jac[:, 2, 1] = dt
    return u, jac


def step_covariances(
    jac: np.ndarray, var_v: float, var_omega: float, lateral_sigma: float
) -> np.ndarray:
    """``Q = G diag(var_v, var_omega) G^T + diag(0, sigma_lat^2, 0)`` for every step (n x 3 x 3)."""
    q = np.einsum("nij,j,nkj->nik", jac, np.array([var_v, var_omega]), jac)
    q[:, 1, 1] += lateral_sigma**2
    return q


def compose_increments(u: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Compose motions ``u[0] (+) u[1] (+) ...`` (n x 3) and propagate their covariances ``q``."""
    total = np.zeros(3)
    cov = np.zeros((3, 3))
    for u_i, q_i in zip(u, q, strict=True):
        c, s = np.cos(total[2]), np.sin(total[2])
        rot = np.array([[c, -s], [s, c]])
        moved = rot @ u_i[:2]
        a = np.eye(3)
        a[:2, 2] = [-moved[1], moved[0]]  # J C(U_phi) u_p
        b = np.eye(3)
        b[:2, :2] = rot
        cov = a @ cov @ a.T + b @ q_i @ b.T
        total = np.array([total[0] + moved[0], total[1] + moved[1], total[2] + u_i[2]])
    return total, cov
