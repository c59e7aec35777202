"""Batch MAP reference: all data, Gauss-Newton to convergence, marginal covariances.

Minimises the sum of the prior, odometry and measurement terms [12-20] with the same factors as
the window (all Jacobians at the current estimate), on a sparse normal system
``A dx = -b`` (``A = sum H^T R^-1 H + ...``). Marginal covariances are columns of ``A^-1``
from the sparse factorization, in GTSAM's local tangent space (as ``gtsam.Marginals``).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any, NamedTuple

import numpy as np
import scipy.sparse
import scipy.sparse.linalg

from swf_gtsam.errors import ConfigurationError, DuplicateKeyError, SolverError, UnknownKeyError
from swf_gtsam.factors.base import PlanarFactor, StateKind, key_name
from swf_gtsam.window.linear_system import (
    FactorGroup,
    SparsePattern,
    StateLayout,
    accumulate_gradient,
    accumulate_sparse,
    evaluate_whitened,
    extend_groups,
    group_factors,
)
from swf_gtsam.window.solver import limit_step_per_state, retract

__all__ = ["BatchMap", "CHORD_BELOW", "CONVERGE_ITERATIONS", "converge"]

#: Largest step (m / rad) after which the batch solve keeps its factorization (chord steps).
CHORD_BELOW = 1e-3
#: Gauss-Newton iterations at most for a final solve to convergence (:func:`converge`).
CONVERGE_ITERATIONS = 100


class BatchMap:
    """Full-smoothing batch MAP over every state and factor added so far.

    Args:
        max_iterations: Gauss-Newton iterations per :meth:`optimize`.
        tolerance: stop when no increment component exceeds this.
        max_step: optional step limit per iteration and per state (no component of a state's
            increment above it; a state over it is scaled down alone, see
            :func:`~swf_gtsam.window.solver.limit_step_per_state`).
    """

    def __init__(
        self, max_iterations: int = 50, tolerance: float = 1e-9, max_step: float | None = None
    ) -> None:
        if max_iterations < 1:
            raise ConfigurationError(f"max_iterations must be >= 1, got {max_iterations}")
        self.max_iterations = max_iterations
        self.tolerance = tolerance
        self.max_step = max_step
        self.estimate: dict[int, np.ndarray] = {}
        self.kinds: dict[int, StateKind] = {}
        self.factors: list[PlanarFactor] = []
        self._groups: tuple[StateLayout, list[FactorGroup], SparsePattern] | None = None
        self._factor: _Factor | None = None
        self._ordering: tuple[SparsePattern, _Ordering] | None = None
        self._pending: list[PlanarFactor] = []  # factors added since the groups were built
        #: Whether the last :meth:`optimize` ended on a step below ``tolerance``.
        self.converged = False

    def add(
        self, factors: Sequence[PlanarFactor], values: Iterable[tuple[int, StateKind, np.ndarray]]
    ) -> None:
        """Add factors and initial values (a key may be given a value once)."""
        new = list(values)
        for key, _, _ in new:
            if key in self.kinds:
                raise DuplicateKeyError(f"key {key_name(key)} already has a value")
        added = {k for k, _, _ in new}  # (not a copy of every known key: one per step)
        for f in factors:
            for k in f.keys:
                if k not in self.kinds and k not in added:
                    raise UnknownKeyError(f"{f.describe()}: key {key_name(k)} has no value")
        for key, kind, x in new:
            self.kinds[key] = kind
            self.estimate[key] = np.asarray(x, dtype=float).copy()
        self.factors.extend(factors)
        self._pending.extend(factors)
        self._factor = None

    def _layout_groups(self) -> tuple[StateLayout, list[FactorGroup], SparsePattern]:
        """Layout, factor groups and sparsity pattern of everything added so far.

        States and factors only ever get appended, so after the first solve the groups are
        extended by the factors added since (:func:`extend_groups`) and the pattern by their
        entries (:meth:`SparsePattern.extended`): bitwise what building them anew gives.
        """
        if self._groups is None or self._pending or len(self._groups[0].keys) != len(self.kinds):
            keys = tuple(self.kinds)
            layout = StateLayout(keys, tuple(self.kinds[k] for k in keys))
            if self._groups is None:
                groups = group_factors(self.factors, layout)
                pattern = SparsePattern(groups, layout)
            else:
                _, known, known_pattern = self._groups
                kept = [(g, np.ones(len(g.factors), dtype=bool)) for g in known]
                groups = extend_groups(kept, self._pending, layout)
                pattern = known_pattern.extended(groups, layout)
            self._groups = (layout, groups, pattern)
            self._pending = []
        return self._groups

    def _system(self, x: np.ndarray) -> tuple[scipy.sparse.csc_matrix, np.ndarray]:
        layout, groups, pattern = self._layout_groups()
        H, g, _ = accumulate_sparse(groups, layout, x, x, local=True, pattern=pattern)
        return H, g

    def _gradient(self, x: np.ndarray) -> np.ndarray:
        layout, groups, _ = self._layout_groups()
        return accumulate_gradient(groups, layout, x, local=True)[0]

    def error(self) -> float:
        """Total error at the current estimate."""
        layout, groups, _ = self._layout_groups()
        x = layout.stack(self.estimate)
        return float(sum(evaluate_whitened(g, x, x, local=False)[2].sum() for g in groups))

    def optimize(self) -> int:
        """Gauss-Newton from the current estimate; returns the iterations used.

        :attr:`converged` says whether it stopped on a step below ``tolerance`` (else at
        ``max_iterations``).

        Once a step is below :data:`CHORD_BELOW`, the factorization of ``H`` is kept for the
        following iterations (chord iterations: ``H_k0 dx = -g(x_k)``) while they contract by
        at least half per iteration; else ``H`` is factored again. The gradient is exact at
        every iterate, so the solution (``max |dx| < tolerance``) is the same; only the
        sparse factorizations of the tail of a solve are saved.
        """
        layout, _, _ = self._layout_groups()
        x = layout.stack(self.estimate)
        it = 0
        lu: _Factor | None = None
        stale = False  # lu was factored at an earlier iterate
        previous = np.inf
        self.converged = False
        for it in range(1, self.max_iterations + 1):  # noqa: B007
            if lu is None:
                H, g = self._system(x)
                lu, stale = self._factorize(H), False
            else:  # a chord step needs only the gradient
                g = self._gradient(x)
            dx, worst = _step(lu, g)
            if stale and not worst <= 0.5 * previous:
                H, g = self._system(x)
                lu, stale = self._factorize(H), False
                dx, worst = _step(lu, g)
            if not np.isfinite(dx).all():
                raise SolverError("batch step is not finite")
            if self.max_step is not None and worst > self.max_step:
                dx = limit_step_per_state(layout.offsets, dx, self.max_step)[0]
            x = retract(layout, x, dx)
            if worst < self.tolerance:
                self.converged = True
                break
            if worst < CHORD_BELOW:
                stale = True
            else:
                lu = None
            previous = worst
        for i, key in enumerate(layout.keys):
            self.estimate[key] = x[i, : layout.kinds[i].dim].copy()
        self._factor = None
        return it

    def _factorize(self, H: scipy.sparse.csc_matrix) -> _Factor:
        """:func:`_factorize`, reusing the fill-reducing order of the current pattern."""
        pattern = self._layout_groups()[2]
        if self._ordering is not None and self._ordering[0] is pattern:
            return _factorize(H, self._ordering[1])
        factor = _factorize(H)
        self._ordering = (pattern, _ordering_of(H, factor))
        return factor

    def marginal_covariances(self, keys: Sequence[int]) -> dict[int, np.ndarray]:
        """Marginal covariance blocks of ``keys`` at the current estimate (local tangent space)."""
        layout, _, _ = self._layout_groups()
        if self._factor is None:
            self._factor = self._factorize(self._system(layout.stack(self.estimate))[0])
        out = {}
        for key in keys:
            cols = layout.columns(key)
            rhs = np.zeros((layout.size, cols.stop - cols.start))
            rhs[cols, :] = np.eye(cols.stop - cols.start)
            sol = self._factor.solve(rhs)
            block = sol[cols, :]
            out[key] = 0.5 * (block + block.T)
        return out


def converge(batch: BatchMap, max_iterations: int = CONVERGE_ITERATIONS) -> int:
    """Solve to convergence (a reference's final solve); returns the iterations used.

    Gauss-Newton runs until no step component exceeds ``batch.tolerance``.

    Gauss-Newton on the full problem converges only from a good start: from dead reckoning over
    Victoria Park's first half (step-limited, 1 m) 520 iterations leave it at a cost of 16331
    against the minimum's 1685, 48 m off (``benchmarks/results/reference_check/``). The start
    that works is the one the tools build: the batch re-solved every few steps while the data
    is added (each re-solve starts next to the previous minimum), then this solve. It is the
    same loop as :meth:`BatchMap.optimize` with a larger cap, so a solve that converged within
    a smaller cap gives bitwise the same estimate.
    ``batch.max_iterations`` is restored afterwards.

    Raises:
        SolverError: no convergence within ``max_iterations`` (the estimate is the last
            iterate; it is not a reference).
    """
    cap = batch.max_iterations
    batch.max_iterations = max(max_iterations, 1)
    try:
        iterations = batch.optimize()
    finally:
        batch.max_iterations = cap
    if not batch.converged:
        raise SolverError(
            f"batch MAP did not converge in {iterations} Gauss-Newton iterations "
            f"(tolerance {batch.tolerance:g})"
        )
    return iterations


class _Ordering(NamedTuple):
    """A fill-reducing symmetric order of one sparsity pattern of ``H``.

    ``H[perm][:, perm]`` is what gets factored; its CSC structure is ``(indices, indptr)`` and
    its values are ``H.data[gather]``.
    """

    perm: np.ndarray
    gather: np.ndarray
    indices: np.ndarray
    indptr: np.ndarray


class _Factor:
    """A sparse LU of ``H``, of ``H`` permuted by an :class:`_Ordering` if it has one."""

    def __init__(self, lu: scipy.sparse.linalg.SuperLU, perm: np.ndarray | None) -> None:
        self.lu = lu
        self.perm = perm

    def solve(self, rhs: np.ndarray) -> np.ndarray:
        """``H^-1 rhs`` (``rhs`` a vector or a matrix of columns)."""
        if self.perm is None:
            return np.asarray(self.lu.solve(rhs))
        # H[p][:, p] y = rhs[p] with y = x[p]
        out = np.empty_like(rhs)
        out[self.perm] = self.lu.solve(rhs[self.perm])
        return out


def _step(lu: _Factor, g: np.ndarray) -> tuple[np.ndarray, float]:
    """The Gauss-Newton step ``-H^-1 g`` from a factorization, and its largest component."""
    dx = lu.solve(-g)
    return dx, float(np.max(np.abs(dx))) if dx.size else 0.0


_SPLU_OPTIONS: dict[str, Any] = {"diag_pivot_thresh": 0.0, "options": {"SymmetricMode": True}}


def _factorize(H: scipy.sparse.csc_matrix, ordering: _Ordering | None = None) -> _Factor:
    """Sparse LU of the symmetric positive (semi-)definite ``H`` in symmetric mode.

    Minimum-degree ordering on ``H + H^T`` and no pivoting (diagonal pivots of an SPD matrix
    are positive): about 4x faster than SuperLU's default COLAMD with partial pivoting on a
    1000-step run, and as accurate (residual 3e-7 against 1e-6). With the ``ordering`` of an
    earlier factorization of the same pattern (:func:`_ordering_of`) the minimum-degree order
    is not computed again: ``H`` permuted by it is factored in its natural order, with the same
    fill in about 60% of the time (solutions agree to about 1e-10 relative; ``H`` is
    ill-conditioned). A singular ``H`` raises ``SolverError``.
    """
    try:
        if ordering is None:
            lu = scipy.sparse.linalg.splu(H, permc_spec="MMD_AT_PLUS_A", **_SPLU_OPTIONS)
            return _Factor(lu, None)
        permuted = scipy.sparse.csc_matrix(
            (H.data[ordering.gather], ordering.indices, ordering.indptr), shape=H.shape
        )
        lu = scipy.sparse.linalg.splu(permuted, permc_spec="NATURAL", **_SPLU_OPTIONS)
        return _Factor(lu, ordering.perm)
    except RuntimeError as exc:
        raise SolverError(f"batch system is singular: {exc}") from exc


def _ordering_of(H: scipy.sparse.csc_matrix, factor: _Factor) -> _Ordering:
    """The symmetric order SuperLU chose for ``H`` (``perm_c``), ready for :func:`_factorize`."""
    perm = np.argsort(factor.lu.perm_c)
    # permute a matrix of entry numbers to find where each entry of H lands
    marker = scipy.sparse.csc_matrix(
        (np.arange(1, H.nnz + 1, dtype=float), H.indices, H.indptr), shape=H.shape
    )
    permuted = marker[perm][:, perm].tocsc()
    permuted.sort_indices()
    return _Ordering(perm, permuted.data.astype(np.int64) - 1, permuted.indices, permuted.indptr)
