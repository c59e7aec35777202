"""Dense Cholesky solves of the window's small symmetric positive-definite systems."""

from __future__ import annotations

import numpy as np
import scipy.linalg

from swf_gtsam.compiled import compiled

__all__ = [
    "cholesky_factor",
    "cholesky_solve",
    "factored_solve",
    "damped_factor",
    "finite_factor_and_step",
    "to_local",
    "scatter_add",
]


def cholesky_factor(H: np.ndarray, *, check_finite: bool = True) -> np.ndarray:
    """Upper Cholesky factor of ``H`` by ``dpotrf`` (lower triangle left as it was).

    Raises:
        ValueError: ``H`` is not finite (as ``cho_factor``'s ``check_finite``; skipped with
            ``check_finite=False`` for a caller that checked).
        numpy.linalg.LinAlgError: ``H`` is not positive definite.
    """
    if check_finite and not np.isfinite(H).all():
        raise ValueError("array must not contain infs or NaNs")
    c, info = scipy.linalg.lapack.dpotrf(H, lower=False, clean=False)
    if info > 0:
        raise np.linalg.LinAlgError(f"{info}-th leading minor not positive definite")
    if info < 0:
        raise ValueError(f"illegal value in argument {-info} of dpotrf")
    return np.asarray(c)


def damped_factor(H: np.ndarray, lam: float) -> np.ndarray | None:
    """Upper Cholesky factor of ``H + lam I`` (``H`` square, C order); None if ``dpotrf`` fails.

    The damped copy is made in Fortran order, the order ``dpotrf`` reads, and factored in
    place: :func:`cholesky_factor` of the C-order ``H + lam I`` hands ``dpotrf`` a Fortran
    copy of the same entries, so the factor is the same, bit for bit. Each diagonal entry
    is ``H_ii + lam``, one addition, as ``H.copy(); diagonal += lam``.
    """
    n = H.shape[0]
    work = H.T.copy()  # C order of H^T: H itself in Fortran order (``work.T``)
    work.reshape(-1)[:: n + 1] += lam
    c, info = scipy.linalg.lapack.dpotrf(work.T, lower=False, clean=False, overwrite_a=True)
    if info != 0:
        return None
    return c  # type: ignore[no-any-return]


@compiled
def finite_factor_and_step(c: np.ndarray, x: np.ndarray) -> bool:
    """Whether the diagonal of the factor ``c`` and every entry of the step ``x`` are finite."""
    for i in range(c.shape[0]):
        if not np.isfinite(c[i, i]):
            return False
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            return False
    return True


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


@compiled
def to_local(
    A: np.ndarray, grad: np.ndarray, pose_offsets: np.ndarray, phis: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(T^T A T, T^T grad)`` for ``T = blockdiag(..., C(phi_p), 1, ..., I, ...)``.

    ``C(phi_p)`` sits at rows/columns ``o_p, o_p + 1`` of every pose ``p`` (``pose_offsets``);
    ``T`` is the identity elsewhere. The rotations are applied to the row and column pairs
    directly (``O(m)`` per pose instead of two dense products).
    """
    out = A.copy()
    g = grad.copy()
    m = out.shape[0]
    for p in range(pose_offsets.shape[0]):
        o = pose_offsets[p]
        c, s = np.cos(phis[p]), np.sin(phis[p])
        # rows: (T^T X)[o:o+2] = C^T X[o:o+2]
        for j in range(m):
            a, b = out[o, j], out[o + 1, j]
            out[o, j] = c * a + s * b
            out[o + 1, j] = -s * a + c * b
        a, b = g[o], g[o + 1]
        g[o] = c * a + s * b
        g[o + 1] = -s * a + c * b
    for p in range(pose_offsets.shape[0]):
        o = pose_offsets[p]
        c, s = np.cos(phis[p]), np.sin(phis[p])
        # columns: (X T)[:, o:o+2] = X[:, o:o+2] C
        for i in range(m):
            a, b = out[i, o], out[i, o + 1]
            out[i, o] = a * c + b * s
            out[i, o + 1] = -a * s + b * c
    return out, g


@compiled
def scatter_add(
    H: np.ndarray, g: np.ndarray, cols: np.ndarray, A: np.ndarray, b: np.ndarray
) -> None:
    """``H[cols, cols] += A`` and ``g[cols] += b`` in place."""
    for i in range(cols.shape[0]):
        g[cols[i]] += b[i]
        for j in range(cols.shape[0]):
            H[cols[i], cols[j]] += A[i, j]
