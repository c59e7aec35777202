"""Dense Cholesky solves of the window's small symmetric positive-definite systems."""

from __future__ import annotations

import numpy as np
import scipy.linalg

__all__ = ["cholesky_factor", "cholesky_solve", "factored_solve"]


def cholesky_factor(H: np.ndarray) -> np.ndarray:
    """Upper Cholesky factor of ``H`` by ``dpotrf`` (lower triangle left as it was).

    Raises:
        ValueError: ``H`` is not finite (as ``cho_factor``'s ``check_finite``).
        numpy.linalg.LinAlgError: ``H`` is not positive definite.
    """
    if not np.isfinite(H).all():
        raise ValueError("array must not contain infs or NaNs")
    c, info = scipy.linalg.lapack.dpotrf(H, lower=False, clean=False)
    if info > 0:
        raise np.linalg.LinAlgError(f"{info}-th leading minor not positive definite")
    if info < 0:
        raise ValueError(f"illegal value in argument {-info} of dpotrf")
    return np.asarray(c)


def cholesky_solve(H: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``scipy.linalg.cho_solve(scipy.linalg.cho_factor(H), rhs)`` by the same LAPACK calls.

    ``dpotrf`` (upper) then ``dpotrs``, as ``cho_factor``/``cho_solve`` do (bitwise the same
    result) without their wrappers' per-call overhead, which dominated on small windows.

    Raises:
        ValueError: ``H`` or ``rhs`` is not finite (as ``cho_factor``'s ``check_finite``).
        numpy.linalg.LinAlgError: ``H`` is not positive definite.
    """
    if not np.isfinite(rhs).all():
        raise ValueError("array must not contain infs or NaNs")
    return factored_solve(cholesky_factor(H), rhs)


def factored_solve(c: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``H^-1 rhs`` from the upper factor ``c`` of :func:`cholesky_factor` (``dpotrs``)."""
    x, info = scipy.linalg.lapack.dpotrs(c, rhs, lower=False)
    if info != 0:
        raise ValueError(f"illegal value in argument {-info} of dpotrs")
    return np.asarray(x)
