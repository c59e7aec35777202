"""The paper's odometry (motion) factor in the frame of the earlier pose.

Motion model [2-4]: ``p_k = p_(k-1) + C(phi_(k-1)) u_p``, ``phi_k = phi_(k-1) + u_phi`` with
``u = u_m + w``, ``w ~ N(0, Q)``. The residual written in the frame of pose k-1
(design page section 1),

    r_p   = C(phi_(k-1))^T (p_k - p_(k-1)) - u_p
    r_phi = wrap(phi_k - phi_(k-1) - u_phi)

has noise covariance ``Q`` itself (no ``G Q G^T``). Its exact Jacobian in the global additive
error state at a linearization point ``x*`` is ``C(phi*_(k-1))^T`` times the position rows of the
paper's ``[Phi_(k-1), I]`` [5-7], with ``Phi_(k-1) = -[[I2, J (p*_k - p*_(k-1))], [0, 1]]``:

    r_D_pose_from = [[-C*^T, -C*^T J (p*_k - p*_(k-1))], [0 0 -1]]
    r_D_pose_to   = [[ C*^T, 0], [0 0 1]]
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from swf_gtsam.errors import NonFiniteError
from swf_gtsam.factors import kernels
from swf_gtsam.factors.base import PlanarFactor, StateKind, key_name
from swf_gtsam.geometry import J, rotation, wrap_angle
from swf_gtsam.noise import covariance_noise

__all__ = ["OdometryFactor", "odometry_residual", "unicycle_increment"]


def odometry_residual(pose_from: np.ndarray, pose_to: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``[C(phi_from)^T (p_to - p_from) - u_p, wrap(phi_to - phi_from - u_phi)]``, vectorized."""
    r_p = np.einsum("nji,nj->ni", rotation(pose_from[:, 2]), pose_to[:, :2] - pose_from[:, :2])
    r_p -= u[:, :2]
    r_phi = wrap_angle(pose_to[:, 2] - pose_from[:, 2] - u[:, 2])
    return np.concatenate([r_p, r_phi[:, None]], axis=1)


def unicycle_increment(v: float, omega: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact unicycle motion over ``dt`` in the frame of the start pose, and its Jacobian.

    ``u = [sin(w dt)/w, (1 - cos(w dt))/w, w dt] v`` for the position (arc), ``w dt`` for the
    heading. Returns ``u`` and ``u_D_(v, omega)`` (3x2), small-turn safe.
    """
    th = omega * dt
    if abs(th) < 1e-2:
        # Taylor series (truncation < 1e-16 relative): the closed forms below cancel for small
        # turns (their derivatives lose ~eps/th^2 relative accuracy).
        t2 = th * th
        a = dt * (1.0 - t2 / 6.0 * (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0)))  # sin(th)/omega
        b = dt * th * (0.5 - t2 / 24.0 * (1.0 - t2 / 30.0 * (1.0 - t2 / 56.0)))  # (1-cos)/omega
        a_D_w = dt * dt * th * (-1.0 / 3.0 + t2 / 30.0 * (1.0 - t2 / 28.0))
        b_D_w = dt * dt * (0.5 - t2 / 8.0 * (1.0 - t2 / 18.0 * (1.0 - t2 / 40.0)))
    else:
        a = np.sin(th) / omega
        b = 2.0 * np.sin(0.5 * th) ** 2 / omega  # (1 - cos(th))/omega without cancellation
        a_D_w = (dt * np.cos(th) - a) / omega
        b_D_w = (dt * np.sin(th) - b) / omega
    u = np.array([v * a, v * b, th])
    u_D_vw = np.array([[a, v * a_D_w], [b, v * b_D_w], [0.0, dt]])
    return u, u_D_vw


class OdometryFactor(PlanarFactor):
    """Odometry between two ``Pose2`` s: the paper's motion model, residual in frame k-1."""

    state_kinds = (StateKind.POSE, StateKind.POSE)

    def __init__(self, key_from: int, key_to: int, u_measured: Any, Q: Any) -> None:
        u = np.asarray(u_measured, dtype=float).reshape(-1)
        if u.shape != (3,) or not np.isfinite(u).all():
            raise NonFiniteError(
                f"OdometryFactor({key_name(key_from)}, {key_name(key_to)}): measurement must be "
                f"3 finite numbers, got {u.tolist()}"
            )
        self.u_measured = u
        super().__init__((key_from, key_to), Q, 3)

    @classmethod
    def from_unicycle(
        cls,
        key_from: int,
        key_to: int,
        v: float,
        omega: float,
        dt: float,
        var_v: float,
        var_omega: float,
        lateral_sigma: float = 1e-3,
    ) -> OdometryFactor:
        """From measured ``(v, omega)`` over ``dt`` with their variances (UTIAS-style).

        ``Q = U diag(var_v, var_omega) U^T + lateral_sigma^2 n n^T`` with ``U = u_D_(v, omega)``
        and ``n`` the lateral unit vector: ``(v, omega)`` only give a rank-2 ``Q``.
        """
        u, u_D_vw = unicycle_increment(v, omega, dt)
        q = u_D_vw @ np.diag([var_v, var_omega]) @ u_D_vw.T
        q[1, 1] += lateral_sigma**2
        what = f"OdometryFactor({key_name(key_from)}, {key_name(key_to)})"
        return cls(key_from, key_to, u, covariance_noise(q, 3, what))

    @classmethod
    def from_wheel_speeds(
        cls,
        key_from: int,
        key_to: int,
        v_right: float,
        v_left: float,
        axle: float,
        dt: float,
        wheel_sigma: float,
        lateral_sigma: float = 1e-3,
    ) -> OdometryFactor:
        """From measured wheel speeds of a differential drive (design page section 8).

        ``v = (v_r + v_l)/2``, ``omega = (v_r - v_l)/a``, so ``var_v = sigma^2/2`` and
        ``var_omega = 2 sigma^2 / a^2``; ``v`` and ``omega`` are uncorrelated for equal wheel
        sigmas.
        """
        v = 0.5 * (v_right + v_left)
        omega = (v_right - v_left) / axle
        return cls.from_unicycle(
            key_from,
            key_to,
            v,
            omega,
            dt,
            wheel_sigma**2 / 2.0,
            2.0 * wheel_sigma**2 / axle**2,
            lateral_sigma,
        )

    def parameters(self) -> dict[str, np.ndarray]:
        """The measured ``u``."""
        return {"u": self.u_measured}

    @classmethod
    def kernel_inputs(
        cls, params: dict[str, np.ndarray], kinds: tuple[StateKind, ...]
    ) -> tuple[int, np.ndarray] | None:
        """``ODOMETRY`` with ``u`` (see :mod:`swf_gtsam.factors.kernels`).

        None for a subclass with its own :meth:`evaluate`: the kernel computes this class's.
        """
        if not cls.inherits(OdometryFactor, "evaluate"):
            return None
        return kernels.ODOMETRY, np.ascontiguousarray(params["u"], dtype=float)

    @classmethod
    def evaluate(
        cls,
        params: dict[str, np.ndarray],
        states_hat: Sequence[np.ndarray],
        states_star: Sequence[np.ndarray] | None,
        keys: np.ndarray,
    ) -> tuple[np.ndarray, list[np.ndarray] | None]:
        """Residual (design page section 1) and the Jacobians of the module docstring."""
        r = odometry_residual(states_hat[0], states_hat[1], params["u"])
        if states_star is None:
            return r, None
        a, b = states_star
        n = a.shape[0]
        c_t = np.swapaxes(rotation(a[:, 2]), 1, 2)
        r_D_from = np.zeros((n, 3, 3))
        r_D_to = np.zeros((n, 3, 3))
        r_D_from[:, :2, :2] = -c_t
        r_D_from[:, :2, 2] = -np.einsum("nij,jk,nk->ni", c_t, J, b[:, :2] - a[:, :2])
        r_D_from[:, 2, 2] = -1.0
        r_D_to[:, :2, :2] = c_t
        r_D_to[:, 2, 2] = 1.0
        return r, [r_D_from, r_D_to]
