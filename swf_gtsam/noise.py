"""Noise models: validated GTSAM models with the square-root information the solver needs.

Every factor keeps a ``gtsam.noiseModel`` (so it drops into any GTSAM graph) together with the
upper-triangular square-root information ``R`` of its Gaussian part (``R^T R = Sigma^-1``,
GTSAM's ``noiseModel.R()``) and, for ``gtsam.noiseModel.Robust``, the M-estimator. Robust models
are applied as GTSAM does: the whitened residual ``e = R r`` and Jacobian are scaled by
``sqrt(w(|e|))`` (iteratively reweighted least squares).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import gtsam
import numpy as np

from swf_gtsam.errors import NoiseModelError, NonFiniteError, SingularNoiseError

__all__ = ["Noise", "as_noise", "covariance_noise", "robust_sqrt_weights"]


@dataclass(frozen=True, eq=False)
class Noise:
    """A validated noise model.

    Attributes:
        model: the GTSAM noise model, possibly ``Robust``.
        sqrt_information: ``R`` (d x d) of the Gaussian part, ``R^T R = Sigma^-1``.
        robust: the GTSAM M-estimator, or ``None`` for a plain Gaussian.
    """

    model: Any
    sqrt_information: np.ndarray
    robust: Any | None = None

    @property
    def dim(self) -> int:
        """Dimension of the residual."""
        return int(self.sqrt_information.shape[0])

    @property
    def covariance(self) -> np.ndarray:
        """``Sigma`` of the Gaussian part."""
        r_inv = np.linalg.inv(self.sqrt_information)
        return r_inv @ r_inv.T


def covariance_noise(covariance: Any, dim: int, what: str) -> gtsam.noiseModel.Gaussian:
    """A GTSAM Gaussian model from a covariance matrix (or a vector of variances).

    Raises:
        NoiseModelError: wrong shape, non-finite, non-symmetric or negative.
        SingularNoiseError: positive semi-definite but singular (GTSAM would give a zero
            variance infinite weight silently).
    """
    cov = np.asarray(covariance, dtype=float)
    if cov.ndim == 1:
        cov = np.diag(cov)
    if cov.shape != (dim, dim):
        raise NoiseModelError(f"{what}: covariance must be {dim}x{dim}, got shape {cov.shape}")
    if not np.isfinite(cov).all():
        raise NoiseModelError(f"{what}: covariance has non-finite entries: {cov.tolist()}")
    # np.allclose(cov, cov.T, rtol=1e-9, atol) for finite entries, written out: np.allclose's
    # broadcasting and NaN handling cost more than the test itself on a 3x3 matrix
    atol = 1e-12 * max(1.0, float(np.abs(cov).max()))
    if not (np.abs(cov - cov.T) <= atol + 1e-9 * np.abs(cov.T)).all():
        raise NoiseModelError(f"{what}: covariance is not symmetric: {cov.tolist()}")
    eig = np.linalg.eigvalsh(cov)
    if eig[0] < 0.0 and eig[0] < -1e-12 * eig[-1]:
        raise NoiseModelError(f"{what}: covariance is not positive semi-definite (eig {eig})")
    if eig[0] <= 1e-14 * max(eig[-1], 1e-300) or eig[-1] <= 0.0:
        raise SingularNoiseError(
            f"{what}: covariance is singular (eigenvalues {eig}); add a small variance "
            "(e.g. lateral_sigma for odometry)"
        )
    return gtsam.noiseModel.Gaussian.Covariance(cov)


#: Validated noise models by input (array bytes, or the GTSAM model object itself), so that the
#: many factors built from the same covariance share one validated ``Noise`` (a stream repeats a
#: few covariances thousands of times). Bounded; ``Noise`` is immutable, sharing is safe. The
#: bound holds the ~1000 odometry covariances of a 1000-step simulated run several times over:
#: the four estimators of a Monte Carlo run build their factors from the same stream.
_NOISE_CACHE: dict[Any, tuple[Any, Noise]] = {}
_NOISE_CACHE_SIZE = 8192


def as_noise(model: Any, dim: int, what: str | Callable[[], str]) -> Noise:
    """Validate a GTSAM noise model, a covariance matrix or a sigma vector.

    A 1-D array is read as standard deviations, a 2-D array as a covariance. Inputs that were
    validated before (same array contents, or the same GTSAM model object) return the cached
    result; invalid inputs are never cached, so they raise every time. ``what`` names the owner
    in error messages (a callable is only called for a model that is validated).
    """
    if isinstance(model, Noise):
        model = model.model
    if isinstance(model, gtsam.noiseModel.Base):
        key: Any = ("model", id(model), dim)
    else:
        try:
            arr = np.asarray(model, dtype=float)
        except (TypeError, ValueError):
            return _validate_noise(model, dim, _name(what))  # raises as it always did
        key = ("array", arr.shape, arr.tobytes(), dim)
    hit = _NOISE_CACHE.get(key)
    if hit is not None and (key[0] == "array" or hit[0] is model):
        return hit[1]
    noise = _validate_noise(model, dim, _name(what))
    if len(_NOISE_CACHE) >= _NOISE_CACHE_SIZE:
        _NOISE_CACHE.clear()
    _NOISE_CACHE[key] = (model, noise)  # the model is kept alive: its id is not reused
    return noise


def _name(what: str | Callable[[], str]) -> str:
    return what if isinstance(what, str) else what()


def _validate_noise(model: Any, dim: int, what: str) -> Noise:
    """The validation of :func:`as_noise`, uncached."""
    if not isinstance(model, gtsam.noiseModel.Base):
        arr = np.asarray(model, dtype=float)
        if arr.ndim == 0:
            arr = arr.reshape(1)
        if arr.ndim == 1:
            if arr.shape != (dim,):
                raise NoiseModelError(f"{what}: expected {dim} sigmas, got shape {arr.shape}")
            if not np.isfinite(arr).all() or np.any(arr <= 0.0):
                raise NoiseModelError(f"{what}: sigmas must be finite and > 0, got {arr.tolist()}")
            arr = np.diag(arr**2)
        model = covariance_noise(arr, dim, what)
    robust = None
    base = model
    if isinstance(model, gtsam.noiseModel.Robust):
        robust = model.robust()
        base = model.noise()
    if base.dim() != dim:
        raise NoiseModelError(f"{what}: noise model has dimension {base.dim()}, expected {dim}")
    if isinstance(base, gtsam.noiseModel.Constrained):
        raise NoiseModelError(f"{what}: constrained (zero-sigma) noise models are not supported")
    # C order: GTSAM returns a column-major R, and a mixed-layout stack changes the last bit of
    # the whitened sums (results would depend on which factors were stacked together before).
    sqrt_info = np.ascontiguousarray(base.R(), dtype=float)
    if not np.isfinite(sqrt_info).all():
        raise NoiseModelError(f"{what}: noise model has non-finite information")
    if abs(np.linalg.det(sqrt_info)) <= 0.0:
        raise SingularNoiseError(f"{what}: noise model has singular information")
    if isinstance(base, gtsam.noiseModel.Diagonal):
        sigmas = np.asarray(base.sigmas(), dtype=float)
        if not np.isfinite(sigmas).all() or np.any(sigmas <= 0.0):
            raise NoiseModelError(f"{what}: sigmas must be finite and > 0, got {sigmas.tolist()}")
    return Noise(model=model, sqrt_information=sqrt_info, robust=robust)


def robust_sqrt_weights(robusts: list[Any], whitened: np.ndarray) -> np.ndarray | None:
    """``sqrt(w(|e_i|))`` per factor for the robust ones (1 for Gaussian), or None if none.

    ``whitened`` is ``(N, d)``; GTSAM's ``Robust::WhitenSystem`` reweights the whole factor by
    the weight of its whitened residual norm.
    """
    if all(r is None for r in robusts):
        return None
    norms = np.linalg.norm(whitened, axis=1)
    weights = np.ones(len(robusts))
    for i, rob in enumerate(robusts):
        if rob is not None:
            weights[i] = rob.weight(float(norms[i]))
    if not np.isfinite(weights).all():
        raise NonFiniteError("robust weight is not finite")
    return np.sqrt(weights)
