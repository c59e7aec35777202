"""Unary priors on a pose or a landmark (the anchoring prior, converted GTSAM priors).

Pose prior in the frame of the prior mean (the odometry residual from a fixed pose, and GTSAM's
``PriorFactorPose2`` to first order):

    r = [C(phi_0)^T (p - p_0), wrap(phi - phi_0)],     r_D_pose = blockdiag(C(phi_0)^T, 1)

Point prior: ``r = p - p_0``, ``r_D_point = I2``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import gtsam
import numpy as np

from swf_gtsam.factors import kernels
from swf_gtsam.factors.base import PlanarFactor, StateKind, state_from_value
from swf_gtsam.geometry import rotation, wrap_angle

__all__ = ["PriorFactor"]


class PriorFactor(PlanarFactor):
    """A Gaussian prior on one ``Pose2`` or ``Point2``."""

    state_kinds: tuple[StateKind, ...] = (StateKind.POSE,)

    def __init__(self, key: int, mean: Any, noise_model: Any) -> None:
        is_pose = isinstance(mean, gtsam.Pose2) or np.size(mean) == 3
        kind = StateKind.POSE if is_pose else StateKind.POINT
        self.state_kinds = (kind,)
        self.mean = state_from_value(mean, kind, key)
        super().__init__((key,), noise_model, kind.dim)

    @property
    def signature(self) -> tuple[type, int]:
        """Pose and point priors stack separately."""
        return (type(self), self.dim)

    def parameters(self) -> dict[str, np.ndarray]:
        """The prior mean."""
        return {"mean": self.mean}

    @classmethod
    def kernel_inputs(
        cls, params: dict[str, np.ndarray], kinds: tuple[StateKind, ...]
    ) -> tuple[int, np.ndarray] | None:
        """``PRIOR_POSE`` or ``PRIOR_POINT`` with the mean (:mod:`swf_gtsam.factors.kernels`).

        None for a subclass with its own :meth:`evaluate`: the kernel computes this class's.
        """
        if not cls.inherits(PriorFactor, "evaluate"):
            return None
        code = kernels.PRIOR_POSE if kinds[0] is StateKind.POSE else kernels.PRIOR_POINT
        return code, np.ascontiguousarray(params["mean"], dtype=float)

    @classmethod
    def evaluate(
        cls,
        params: dict[str, np.ndarray],
        states_hat: Sequence[np.ndarray],
        states_star: Sequence[np.ndarray] | None,
        keys: np.ndarray,
    ) -> tuple[np.ndarray, list[np.ndarray] | None]:
        """Residual and constant Jacobian of the module docstring."""
        mean = params["mean"]
        x = states_hat[0]
        n, d = mean.shape
        if d == 2:
            jac = np.broadcast_to(np.eye(2), (n, 2, 2)).copy()
            return x - mean, None if states_star is None else [jac]
        c0_t = np.swapaxes(rotation(mean[:, 2]), 1, 2)
        r_p = np.einsum("nij,nj->ni", c0_t, x[:, :2] - mean[:, :2])
        r = np.concatenate([r_p, wrap_angle(x[:, 2] - mean[:, 2])[:, None]], axis=1)
        if states_star is None:
            return r, None
        jac = np.zeros((n, 3, 3))
        jac[:, :2, :2] = c0_t
        jac[:, 2, 2] = 1.0
        return r, [jac]
