"""Odometry of a differential-drive / unicycle robot: increments ``u`` and their covariance ``Q``.

A unicycle moving with constant linear speed ``v`` and angular speed ``omega`` for ``dt`` seconds
travels along an arc. With ``theta = omega dt`` its motion expressed in the frame of the start
pose (design page section 1, paper eq. 2-4) is exactly

    u_x   = v dt sin(theta) / theta
    u_y   = v dt (1 - cos(theta)) / theta
    u_phi = theta

(the limits ``v dt`` and ``0`` for ``theta -> 0`` are evaluated by Taylor series). Applied with the
motion model ``p_k = p_(k-1) + C(phi_(k-1)) [u_x, u_y]``, ``phi_k = phi_(k-1) + u_phi`` this
reproduces the arc exactly.

A differential drive with axle length ``a`` and wheel speeds ``v_r``, ``v_l`` has
(design page section 8)

    v = (v_r + v_l) / 2,        omega = (v_r - v_l) / a.

All functions broadcast over arrays unless documented otherwise.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swf_gtsam.errors import ConfigurationError, NoiseModelError
from swf_gtsam.stream import Odometry

__all__ = [
    "wheel_speeds_to_unicycle",
    "wheel_noise_to_unicycle_covariance",
    "unicycle_increment",
    "unicycle_increment_jacobian",
    "unicycle_odometry",
    "wheel_odometry",
]

FloatArray = NDArray[np.float64]

# Below this |theta| the arc coefficients are evaluated by their Taylor series (the closed forms
# lose about eps / theta^2 of relative accuracy; the truncated series errs by < theta^6 / 5760).
_SERIES_THRESHOLD = 1e-2


def wheel_speeds_to_unicycle(
    v_r: ArrayLike, v_l: ArrayLike, axle: float
) -> tuple[FloatArray, FloatArray]:
    """Linear and angular speed ``(v, omega)`` of a differential drive.

    ``v = (v_r + v_l) / 2`` and ``omega = (v_r - v_l) / axle`` (design page section 8). Scalars
    come back as 0-d values.
    """
    if not axle > 0.0:
        raise ConfigurationError(f"axle must be positive, got {axle!r}")
    right = np.asarray(v_r, dtype=float)
    left = np.asarray(v_l, dtype=float)
    return 0.5 * (right + left), (right - left) / axle


def wheel_noise_to_unicycle_covariance(
    sigma_r: ArrayLike, sigma_l: ArrayLike, axle: float
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Covariance ``(var_v, var_omega, cov_v_omega)`` from independent wheel-speed noise.

    Linear propagation of ``diag(sigma_r^2, sigma_l^2)`` through the (linear) map of
    :func:`wheel_speeds_to_unicycle`::

        var_v       = (sigma_r^2 + sigma_l^2) / 4
        var_omega   = (sigma_r^2 + sigma_l^2) / axle^2
        cov_v_omega = (sigma_r^2 - sigma_l^2) / (2 axle)

    With equal wheel sigmas ``sigma`` this is ``sigma_v = sigma / sqrt(2)``,
    ``sigma_omega = sqrt(2) sigma / axle`` and no correlation.
    """
    if not axle > 0.0:
        raise ConfigurationError(f"axle must be positive, got {axle!r}")
    var_r = np.square(np.asarray(sigma_r, dtype=float))
    var_l = np.square(np.asarray(sigma_l, dtype=float))
    return (
        0.25 * (var_r + var_l),
        (var_r + var_l) / axle**2,
        (var_r - var_l) / (2.0 * axle),
    )


def _arc_coefficients(theta: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``s = sin(t)/t``, ``c = (1 - cos(t))/t`` and their derivatives ``ds/dt``, ``dc/dt``."""
    small = np.abs(theta) < _SERIES_THRESHOLD
    safe = np.where(small, 1.0, theta)
    t2 = theta * theta
    sin_t, cos_t = np.sin(safe), np.cos(safe)
    s = np.where(small, 1.0 - t2 / 6.0 + t2 * t2 / 120.0 - t2**3 / 5040.0, sin_t / safe)
    c = np.where(small, theta * (0.5 - t2 / 24.0 + t2 * t2 / 720.0), (1.0 - cos_t) / safe)
    ds = np.where(
        small,
        theta * (-1.0 / 3.0 + t2 / 30.0 - t2 * t2 / 840.0),
        (safe * cos_t - sin_t) / (safe * safe),
    )
    dc = np.where(
        small,
        0.5 - t2 / 8.0 + t2 * t2 / 144.0,
        (safe * sin_t - 1.0 + cos_t) / (safe * safe),
    )
    return s, c, ds, dc


def unicycle_increment(v: ArrayLike, omega: ArrayLike, dt: float) -> FloatArray:
    """Exact motion ``u = [u_x, u_y, u_phi]`` over ``dt`` in the frame of the start pose.

    ``u = [v dt s(theta), v dt c(theta), theta]`` with ``theta = omega dt``,
    ``s(t) = sin(t)/t``, ``c(t) = (1 - cos(t))/t`` (see the module docstring). The result has
    shape ``broadcast(v, omega).shape + (3,)``.
    """
    speed = np.asarray(v, dtype=float)
    theta = np.asarray(omega, dtype=float) * dt
    speed, theta = np.broadcast_arrays(speed, theta)
    s, c, _, _ = _arc_coefficients(theta)
    return np.stack([speed * dt * s, speed * dt * c, theta], axis=-1)


def unicycle_increment_jacobian(v: ArrayLike, omega: ArrayLike, dt: float) -> FloatArray:
    """Jacobian ``du/d(v, omega)`` of :func:`unicycle_increment`, shape ``(..., 3, 2)``.

    ::

        du/dv     = [dt s(theta),     dt c(theta),     0 ]
        du/domega = [v dt^2 s'(theta), v dt^2 c'(theta), dt]
    """
    speed = np.asarray(v, dtype=float)
    theta = np.asarray(omega, dtype=float) * dt
    speed, theta = np.broadcast_arrays(speed, theta)
    s, c, ds, dc = _arc_coefficients(theta)
    jac = np.zeros(speed.shape + (3, 2))
    jac[..., 0, 0] = dt * s
    jac[..., 1, 0] = dt * c
    jac[..., 0, 1] = speed * dt * dt * ds
    jac[..., 1, 1] = speed * dt * dt * dc
    jac[..., 2, 1] = dt
    return jac


def unicycle_odometry(
    v: float,
    omega: float,
    dt: float,
    var_v: float,
    var_omega: float,
    lateral_sigma: float,
    *,
    cov_v_omega: float = 0.0,
) -> Odometry:
    """Odometry ``u`` and covariance ``Q`` of one unicycle step from measured ``(v, omega)``.

    ``u = unicycle_increment(v, omega, dt)`` and, with ``J = du/d(v, omega)``
    (:func:`unicycle_increment_jacobian`),

        Q = J [[var_v, cov_v_omega], [cov_v_omega, var_omega]] J^T + diag(0, lateral_sigma^2, 0).

    ``J Sigma J^T`` alone has rank 2 (a unicycle cannot slip sideways), which would make the
    motion factor's covariance singular (design page section 1); the lateral-slip variance
    ``lateral_sigma^2`` (metres per step) makes ``Q`` positive definite. Scalars only.
    """
    if not dt > 0.0:
        raise ConfigurationError(f"dt must be positive, got {dt!r}")
    if not lateral_sigma > 0.0:
        raise ConfigurationError(f"lateral_sigma must be positive, got {lateral_sigma!r}")
    sigma_vw = np.array([[var_v, cov_v_omega], [cov_v_omega, var_omega]], dtype=float)
    if not np.isfinite(sigma_vw).all() or var_v < 0.0 or var_omega < 0.0:
        raise NoiseModelError(
            f"(v, omega) covariance must be finite with non-negative variances, got {sigma_vw}"
        )
    if np.linalg.eigvalsh(sigma_vw)[0] < -1e-12 * max(var_v, var_omega, 1e-300):
        raise NoiseModelError(f"(v, omega) covariance is not positive semidefinite: {sigma_vw}")
    jac = unicycle_increment_jacobian(float(v), float(omega), dt)
    q = jac @ sigma_vw @ jac.T
    q[1, 1] += lateral_sigma**2
    q = 0.5 * (q + q.T)
    return Odometry(u=unicycle_increment(float(v), float(omega), dt), Q=q)


def wheel_odometry(
    v_r: float,
    v_l: float,
    axle: float,
    dt: float,
    sigma_r: float,
    sigma_l: float,
    lateral_sigma: float,
) -> Odometry:
    """Odometry from measured wheel speeds with independent wheel-speed noise.

    Composition of :func:`wheel_speeds_to_unicycle`, :func:`wheel_noise_to_unicycle_covariance`
    and :func:`unicycle_odometry`: ``Q = J_u M diag(sigma_r^2, sigma_l^2) M^T J_u^T`` plus the
    lateral variance, with ``M = [[1/2, 1/2], [1/axle, -1/axle]]``.
    """
    v, omega = wheel_speeds_to_unicycle(v_r, v_l, axle)
    var_v, var_omega, cov = wheel_noise_to_unicycle_covariance(sigma_r, sigma_l, axle)
    return unicycle_odometry(
        float(v),
        float(omega),
        dt,
        float(var_v),
        float(var_omega),
        lateral_sigma,
        cov_v_omega=float(cov),
    )
