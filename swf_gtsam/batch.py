"""Batch MAP reference: all data, Gauss-Newton to convergence, marginal covariances.

Minimises the sum of the prior, odometry and measurement terms [12-20] with the same factors as
the window (all Jacobians at the current estimate), on a sparse normal system
``A dx = -b`` (``A = sum H^T R^-1 H + ...``). Marginal covariances are columns of ``A^-1``
from the sparse factorization, in GTSAM's local tangent space (as ``gtsam.Marginals``).
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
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
from swf_gtsam.window.smoother import SlidingWindowSmoother

__all__ = ["BatchMap", "CHORD_BELOW"]

#: Largest step (m / rad) after which the batch solve keeps its factorization (chord steps).
CHORD_BELOW = 1e-3


class BatchMap:
    """Full-smoothing batch MAP over every state and factor added so far.

    Args:
        max_iterations: Gauss-Newton iterations per :meth:`optimize`.
        tolerance: stop when no increment component exceeds this.
        max_step: optional step limit (largest increment component per iteration).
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
        self._factor: scipy.sparse.linalg.SuperLU | None = None
        self._pending: list[PlanarFactor] = []  # factors added since the groups were built

    def add(
        self, factors: Sequence[PlanarFactor], values: Iterable[tuple[int, StateKind, np.ndarray]]
    ) -> None:
        """Add factors and initial values (a key may be given a value once)."""
        new = list(values)
        for key, _, _ in new:
            if key in self.kinds:
                raise DuplicateKeyError(f"key {key_name(key)} already has a value")
        known = set(self.kinds) | {k for k, _, _ in new}
        for f in factors:
            for k in f.keys:
                if k not in known:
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

        Once a step is below :data:`CHORD_BELOW`, the factorization of ``H`` is kept for the
        following iterations (chord iterations: ``H_k0 dx = -g(x_k)``) while they contract by
        at least half per iteration; else ``H`` is factored again. The gradient is exact at
        every iterate, so the solution (``max |dx| < tolerance``) is the same; only the
        sparse factorizations of the tail of a solve are saved.
        """
        layout, _, _ = self._layout_groups()
        x = layout.stack(self.estimate)
        it = 0
        lu: scipy.sparse.linalg.SuperLU | None = None
        stale = False  # lu was factored at an earlier iterate
        previous = np.inf
        for it in range(1, self.max_iterations + 1):  # noqa: B007
            if lu is None:
                H, g = self._system(x)
                lu, stale = _factorize(H), False
            else:  # a chord step needs only the gradient
                g = self._gradient(x)
            dx, worst = _step(lu, g)
            if stale and not worst <= 0.5 * previous:
                H, g = self._system(x)
                lu, stale = _factorize(H), False
                dx, worst = _step(lu, g)
            if not np.isfinite(dx).all():
                raise SolverError("batch step is not finite")
            if self.max_step is not None and worst > self.max_step:
                dx *= self.max_step / worst
            x = SlidingWindowSmoother._retract(layout, x, dx)
            if worst < self.tolerance:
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

    def marginal_covariances(self, keys: Sequence[int]) -> dict[int, np.ndarray]:
        """Marginal covariance blocks of ``keys`` at the current estimate (local tangent space)."""
        layout, _, _ = self._layout_groups()
        if self._factor is None:
            self._factor = _factorize(self._system(layout.stack(self.estimate))[0])
        out = {}
        for key in keys:
            cols = layout.columns(key)
            rhs = np.zeros((layout.size, cols.stop - cols.start))
            rhs[cols, :] = np.eye(cols.stop - cols.start)
            sol = self._factor.solve(rhs)
            block = sol[cols, :]
            out[key] = 0.5 * (block + block.T)
        return out


def _step(lu: scipy.sparse.linalg.SuperLU, g: np.ndarray) -> tuple[np.ndarray, float]:
    """The Gauss-Newton step ``-H^-1 g`` from a factorization, and its largest component."""
    dx = lu.solve(-g)
    return dx, float(np.max(np.abs(dx))) if dx.size else 0.0


def _factorize(H: scipy.sparse.csc_matrix) -> scipy.sparse.linalg.SuperLU:
    """Sparse LU of the symmetric positive (semi-)definite ``H`` in symmetric mode.

    Minimum-degree ordering on ``H + H^T`` and no pivoting (diagonal pivots of an SPD matrix
    are positive): about 4x faster than SuperLU's default COLAMD with partial pivoting on a
    1000-step run, and as accurate (residual 3e-7 against 1e-6). A singular ``H`` raises
    ``SolverError``.
    """
    try:
        return scipy.sparse.linalg.splu(
            H,
            permc_spec="MMD_AT_PLUS_A",
            diag_pivot_thresh=0.0,
            options={"SymmetricMode": True},
        )
    except RuntimeError as exc:
        raise SolverError(f"batch system is singular: {exc}") from exc
