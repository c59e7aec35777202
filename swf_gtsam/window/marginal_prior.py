"""The marginal prior: the Schur complement of the dropped states, with its two points.

At step k_o the states ``x_M`` that leave, every factor touching them and the previous prior are
linearised (residuals at the current estimate, Jacobians at the policy's points, in the paper's
global additive error state) into ``[[A_MM, A_MR], [A_RM, A_RR]]``, ``[b_M; b_R]``, and kept as
(design page section 3, paper eq. 21-23)

    A_p = A_RR - A_RM A_MM^-1 A_MR,      b_p = b_R - A_RM A_MM^-1 b_M.

Two points belong to a prior and are kept apart:

- the **expansion point** ``x_lin`` (current estimate at k_o): later its gradient is
  ``b_p + A_p (x_hat - x_lin)``, a plain difference in the global error state (heading wrapped),
  so its chart does not depend on the estimate (unlike ``gtsam.LinearContainerFactor`` for a
  ``Pose2``, design page section 6);
- the **prior estimates** ``x_breve`` of its states, which PL and OC use as Jacobian points.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from swf_gtsam import value_types
from swf_gtsam.derived import derived
from swf_gtsam.factors.base import StateKind
from swf_gtsam.geometry import rotation, wrap_angle
from swf_gtsam.window.dense import cholesky_factor, factored_solve, scatter_add, to_local
from swf_gtsam.window.fold_kernels import dropped_rhs, schur_terms
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.prior_kernels import (
    add_prior_hessian,
    add_prior_terms,
    add_prior_terms_mapped,
    finite_terms,
    flat_index,
    prior_cost,
)

__all__ = [
    "MarginalPrior",
    "schur_complement",
    "schur_complement_with_gain",
    "schur_complement_with_covariance",
    "schur_complement_leading",
    "solve_dropped",
    "global_difference",
]


def global_difference(x: np.ndarray, x_lin: np.ndarray, kind: StateKind) -> np.ndarray:
    """``x - x_lin`` in the global additive error state (heading wrapped)."""
    d = np.asarray(x, dtype=float) - np.asarray(x_lin, dtype=float)
    if kind is StateKind.POSE:
        d[2] = wrap_angle(d[2])
    return d


def _block(H: np.ndarray, rows: np.ndarray | slice, cols: np.ndarray | slice) -> np.ndarray:
    if isinstance(rows, slice) and isinstance(cols, slice):
        return H[rows, cols]
    # index arrays (or a slice) gathered by one fancy index (a copy, as np.ix_ gives)
    r = np.arange(H.shape[0])[rows] if isinstance(rows, slice) else rows
    c = np.arange(H.shape[1])[cols] if isinstance(cols, slice) else cols
    return H[r[:, None], c]


def schur_complement(
    H: np.ndarray, g: np.ndarray, keep: np.ndarray | slice, drop: np.ndarray | slice
) -> tuple[np.ndarray, np.ndarray, float]:
    """Marginalize the ``drop`` columns of the quadratic ``0.5 x^T H x + g^T x``.

    Returns ``(A_p, b_p, dc)`` with ``dc = -0.5 g_M^T A_MM^-1 g_M`` the change of the constant.
    ``A_MM`` is factored by Cholesky; if it is only positive semi-definite (a direction that no
    dropped term constrains) its pseudo-inverse is used, which is exact because ``A_MR`` and
    ``b_M`` lie in its range (both are ``J_M^T`` times something). ``keep`` and ``drop`` are
    index arrays or slices (the marginalization's contiguous blocks: no copies).
    """
    return schur_complement_with_gain(H, g, keep, drop)[:3]


def schur_complement_with_gain(
    H: np.ndarray, g: np.ndarray, keep: np.ndarray | slice, drop: np.ndarray | slice
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """:func:`schur_complement` and ``A_MM^-1 [A_MR, b_M]`` (the back-substitution gain).

    The minimiser of the dropped states given the kept ones is
    ``dx_M = -A_MM^-1 (b_M + A_MR dx_R)``: the last column of the gain is ``A_MM^-1 b_M``.
    """
    return _schur(H, g, keep, drop, with_covariance=False)[:4]


def schur_complement_with_covariance(
    H: np.ndarray, g: np.ndarray, keep: np.ndarray | slice, drop: np.ndarray | slice
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray]:
    """:func:`schur_complement_with_gain` and ``Sigma_M = A_MM^-1`` (the dropped covariance).

    ``Sigma_M`` is ``solve_dropped(A_MM, I)``, bitwise: the Cholesky factor of the gain's solve
    is used for it too (the same ``dpotrf`` of the same block), the pseudo-inverse if there was
    none.
    """
    return _schur(H, g, keep, drop, with_covariance=True)  # type: ignore[return-value]


def _schur(
    H: np.ndarray,
    g: np.ndarray,
    keep: np.ndarray | slice,
    drop: np.ndarray | slice,
    *,
    with_covariance: bool,
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray | None]:
    """``(A_p, b_p, dc, gain, Sigma_M or None)`` (:func:`schur_complement_with_covariance`)."""
    H_mm = _block(H, drop, drop)
    if H_mm.shape[0] == 0:
        # nothing to eliminate (a fold that only sends landmarks to the map): the terms as they are
        A = _block(H, keep, keep)
        return (
            0.5 * (A + A.T),
            np.array(g[keep], dtype=float),
            0.0,
            np.zeros((0, A.shape[0] + 1)),
            np.zeros((0, 0)) if with_covariance else None,
        )
    H_mr = _block(H, drop, keep)
    sol, factor = _solve_dropped(H_mm, np.column_stack([H_mr, g[drop]]))
    A_p = _block(H, keep, keep) - H_mr.T @ sol[:, :-1]
    b_p = g[keep] - H_mr.T @ sol[:, -1]
    dc = -0.5 * float(g[drop] @ sol[:, -1])
    sigma = None
    if with_covariance:
        eye = np.eye(H_mm.shape[0])
        sigma = _pinv_solve(H_mm, eye) if factor is None else factored_solve(factor, eye)
    return 0.5 * (A_p + A_p.T), b_p, dc, sol, sigma


def schur_complement_leading(
    H: np.ndarray, g: np.ndarray, n_m: int, *, with_covariance: bool
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray | None]:
    """``_schur(H, g, slice(n_m, n), slice(0, n_m))``: the leading ``n_m`` columns eliminated.

    ``(A_p, b_p, dc, A_MM^-1 [H_MR, g_M], Sigma_M or None)`` as
    :func:`schur_complement_with_covariance` (``with_covariance``) or
    :func:`schur_complement_with_gain` (``Sigma_M`` None) return them for those slices, bitwise:
    the same LAPACK and BLAS calls on the same operands, the element work by compiled loops
    (:mod:`~swf_gtsam.window.fold_kernels`); the same checks and errors. ``n_m >= 1``.
    """
    rhs, finite = dropped_rhs(H, g, n_m)
    if not finite:  # _solve_dropped's and cholesky_factor's check (rhs, then A_MM)
        raise ValueError("array must not contain infs or NaNs")
    H_mm = H[:n_m, :n_m]
    try:
        factor: np.ndarray | None = cholesky_factor(H_mm, check_finite=False)
    except np.linalg.LinAlgError:
        factor = None
    sol = _pinv_solve(H_mm, rhs) if factor is None else factored_solve(factor, rhs)
    H_mr = H[:n_m, n_m:]
    A_p, b_p = schur_terms(H, g, n_m, H_mr.T @ sol[:, :-1], H_mr.T @ sol[:, -1])
    dc = -0.5 * float(g[:n_m] @ sol[:, -1])
    sigma = None
    if with_covariance:
        eye = _identity(n_m)
        sigma = _pinv_solve(H_mm, eye) if factor is None else factored_solve(factor, eye)
    return A_p, b_p, dc, sol, sigma


@functools.cache
def _identity(n: int) -> np.ndarray:
    """``np.eye(n)``, read only (kept: the fold asks for the same small sizes every step)."""
    eye = np.eye(n)
    eye.setflags(write=False)
    return eye


def solve_dropped(H_mm: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``A_MM^-1 rhs`` as :func:`schur_complement` takes it: Cholesky, else the pseudo-inverse.

    The pseudo-inverse is exact for right-hand sides in the range of a positive semi-definite
    ``A_MM`` (see :func:`schur_complement`).
    """
    return _solve_dropped(H_mm, rhs)[0]


def _solve_dropped(H_mm: np.ndarray, rhs: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
    """:func:`solve_dropped` and the Cholesky factor it used (None: the pseudo-inverse).

    The steps of :func:`~swf_gtsam.window.dense.cholesky_solve` (the same checks and errors).
    """
    if not np.isfinite(rhs).all():
        raise ValueError("array must not contain infs or NaNs")
    try:
        factor = cholesky_factor(H_mm)
    except np.linalg.LinAlgError:
        return _pinv_solve(H_mm, rhs), None
    return factored_solve(factor, rhs), factor


def _pinv_solve(H_mm: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    return np.linalg.pinv(H_mm, rcond=1e-12, hermitian=True) @ rhs


#: No layout rows (read only): :meth:`MarginalPrior.other_estimates_in` of a planar prior.
_NO_ROWS = np.zeros(0, dtype=np.int64)
_NO_ROWS.setflags(write=False)

#: :func:`flat_index` per kind sequence (cleared when it holds :data:`_FLAT_CACHE_SIZE`).
_FLAT_CACHE: dict[tuple[StateKind, ...], tuple[np.ndarray, np.ndarray]] = {}
_FLAT_CACHE_SIZE = 512


def _flat_index_of(kinds: Sequence[StateKind]) -> tuple[np.ndarray, np.ndarray]:
    """:func:`flat_index` of the codes ``2 dim + is_pose2`` of ``kinds`` (read-only arrays).

    The result depends on the kinds alone, so it is kept per kind sequence: a sliding
    window's priors repeat a few of them.
    """
    if type(kinds) is not tuple:
        kinds = tuple(kinds)
    cached = _FLAT_CACHE.get(kinds)
    if cached is None:
        pose = StateKind.POSE
        codes = np.array([2 * k.dim + (k is pose) for k in kinds], dtype=np.int64)
        pose_offsets, index = flat_index(codes)
        pose_offsets.setflags(write=False)
        index.setflags(write=False)
        if len(_FLAT_CACHE) >= _FLAT_CACHE_SIZE:
            _FLAT_CACHE.clear()
        cached = _FLAT_CACHE[kinds] = (pose_offsets, index)
    return cached


@dataclass(frozen=True)
class MarginalPrior:
    """A Gaussian prior ``c + b_p^T dx + 0.5 dx^T A_p dx`` with ``dx = x - x_lin`` (global)."""

    keys: tuple[int, ...]
    kinds: tuple[StateKind, ...]
    information: np.ndarray
    gradient: np.ndarray
    expansion_point: Mapping[int, np.ndarray]
    prior_estimates: Mapping[int, np.ndarray]
    constant: float = 0.0

    @property
    def dims(self) -> list[int]:
        """Tangent dimension of each state."""
        return [k.dim for k in self.kinds]

    def is_finite(self) -> bool:
        """Whether the information and the gradient are finite (the divergence guard)."""
        return finite_terms(self.information, self.gradient)

    @derived
    def planar(self) -> bool:
        """Whether every state is planar (the paper's additive chart, compiled paths)."""
        return all(k.planar for k in self.kinds)

    @derived
    def _flat(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(x_lin, pose offsets, element -> (state, offset in state))``.

        ``x_lin`` is the expansion point stacked over the states (a pose's heading sits at its
        offset + 2); the last entry is a pair of arrays mapping every tangent entry to its
        state's position in :attr:`keys` and to its offset within that state.
        """
        pose_offsets, index = _flat_index_of(self.kinds)
        return self._stacked_expansion_point(), pose_offsets, index

    def _stacked_expansion_point(self) -> np.ndarray:
        """The expansion point of :attr:`keys` stacked as float64 (``x_lin`` of :attr:`_flat`).

        The states concatenated as they are: when that is float64 (every state float64, or
        promoted there from other real types), its entries are the float64 conversions of the
        states' entries, as converting each state first gives; otherwise each is converted.
        """
        if not self.keys:
            return np.zeros(0)
        point = self.expansion_point
        x_lin = np.concatenate(list(map(point.__getitem__, self.keys)))
        if x_lin.dtype == np.float64:
            return x_lin
        return np.concatenate([np.asarray(point[k], dtype=float) for k in self.keys])

    @derived
    def _compiled_flat(self) -> bool:
        """Whether :meth:`cost_at` and :meth:`add_to` take the compiled loops.

        For planar states in the additive chart of this class (a subclass with its own
        difference or linearization, such as the invariant prior, keeps the numpy path).
        """
        cls = type(self)
        return (
            self.planar
            and cls._delta_flat is MarginalPrior._delta_flat
            and cls._linearize_flat is MarginalPrior._linearize_flat
        )

    def _stacked(self, estimate: Mapping[int, np.ndarray]) -> np.ndarray:
        return np.concatenate([np.asarray(estimate[k], dtype=float) for k in self.keys])

    def _in_layout(self, layout: StateLayout, x_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The layout's columns of every tangent entry, and the entries read from ``x_hat``.

        ``x_hat`` is the layout's ``(n, 3)`` stacked estimate (:meth:`StateLayout.stack`); the
        values are those of the estimate mapping it was stacked from: ``x_hat[nodes, within]``,
        read by the flat positions ``nodes * width + within`` when ``x_hat`` is a C-ordered
        ``(n, width)`` array (the same entries copied), kept with the rows for the last layout.
        """
        cols, nodes, within, flat = self._for_layout("_layout_rows", layout, self._layout_rows_of)
        if flat is not None and x_hat.ndim == 2 and x_hat.shape[1] == flat[0]:
            if x_hat.flags.c_contiguous:
                return cols, x_hat.take(flat[1])
        return cols, x_hat[nodes, within]

    def _layout_rows_of(
        self, layout: StateLayout
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[int, np.ndarray] | None]:
        """``(columns, nodes, within, (width, flat positions) or None)`` of :meth:`_in_layout`.

        The flat positions index a C-ordered ``(n, width)`` array, ``width`` the layout's
        stacked width (at least 3); None if an entry would not lie inside its row there (a
        state of more than 3 tangent entries; a planar state's offsets are 0, 1, 2 at most).
        """
        state, within = self._flat[2]
        nodes = layout.nodes(np.array(self.keys, dtype=np.int64))[state]
        width = layout.width
        flat = None
        if self.planar or within.size == 0 or int(within.max()) < width:
            flat = (width, nodes * width + within)
        return layout.offsets[nodes] + within, nodes, within, flat

    def _for_layout(
        self, name: str, layout: StateLayout, build: Callable[[StateLayout], Any]
    ) -> Any:
        """``build(layout)``, kept for the last layout asked.

        Derived data on a frozen dataclass: every iteration of an update asks with the same
        layout, so its rows are looked up once per update.
        """
        cached = self.__dict__.get(name)
        if cached is None or cached[0] is not layout:
            cached = (layout, build(layout))
            self.__dict__[name] = cached
        return cached[1]

    def estimates_in(
        self, layout: StateLayout
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(pose rows, (P, 3) prior estimates, point rows, (Q, 2) prior estimates)``.

        The layout rows of the prior's states that ``layout`` holds and their ``x_breve``
        (kept for the last layout).
        """
        return self._for_layout("_estimate_rows", layout, self._estimate_rows_of)  # type: ignore[no-any-return]

    def _estimate_rows_of(
        self, layout: StateLayout
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`estimates_in` for ``layout``, not kept."""

        def held(keys: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            here = np.fromiter((k in layout.index for k in keys.tolist()), bool, keys.size)
            return layout.nodes(keys[here]), x[here]

        pose_keys, pose_x, point_keys, point_x = self._estimate_arrays
        try:  # the usual case: the layout holds every state of the prior
            return layout.nodes(pose_keys), pose_x, layout.nodes(point_keys), point_x
        except KeyError:
            return (*held(pose_keys, pose_x), *held(point_keys, point_x))

    @derived
    def _estimate_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(pose keys, (P, 3) prior estimates, point keys, (Q, 2) prior estimates)``."""
        poses: list[int] = []
        points: list[int] = []
        pose, point = StateKind.POSE, StateKind.POINT
        for k, kind in zip(self.keys, self.kinds, strict=True):
            if kind is pose:
                poses.append(k)
            elif kind is point:
                points.append(k)
        out = (
            np.array(poses, dtype=np.int64),
            self._stacked_estimates(poses).reshape(-1, 3),
            np.array(points, dtype=np.int64),
            self._stacked_estimates(points).reshape(-1, 2),
        )
        for a in out:
            a.setflags(write=False)  # handed out to every layout that holds all the states
        return out

    def _stacked_estimates(self, keys: list[int]) -> np.ndarray:
        return np.array([np.asarray(self.prior_estimates[k], dtype=float) for k in keys])

    def _delta_flat(self, x: np.ndarray) -> np.ndarray:
        x_lin, pose_offsets, _ = self._flat
        headings = pose_offsets + 2
        d = x - x_lin
        d[headings] = wrap_angle(d[headings])
        return d

    def other_estimates_in(self, layout: StateLayout) -> tuple[np.ndarray, list[np.ndarray]]:
        """``(rows, prior estimates)`` of the prior's states that are not planar.

        The layout rows of the ``Pose3`` s, ``Point3`` s, ... that ``layout`` holds and their
        stored ``x_breve`` (:meth:`estimates_in` has the planar ones); empty for a planar prior.
        """
        if self.planar:
            return _NO_ROWS, []
        pairs = [
            (k, kind)
            for k, kind in zip(self.keys, self.kinds, strict=True)
            if not kind.planar and k in layout.index
        ]
        rows = np.array([layout.index[k] for k, _ in pairs], dtype=np.int64)
        return rows, [np.asarray(self.prior_estimates[k], dtype=float) for k, _ in pairs]

    def delta(self, estimate: Mapping[int, np.ndarray]) -> np.ndarray:
        """``x_hat - x_lin`` stacked over the prior's states (global error state).

        For a state that is not planar, :func:`~swf_gtsam.value_types.chart_difference`
        (``Log(R R_lin^T)`` for a rotation).
        """
        if not self.keys:
            return np.zeros(0)
        if not self.planar:
            return self._delta_generic([estimate[k] for k in self.keys])
        return self._delta_flat(self._stacked(estimate))

    def delta_in(self, layout: StateLayout, x_hat: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(columns, delta)``: the layout's columns of the prior's states and :meth:`delta`.

        ``x_hat`` is the layout's ``(n, 3)`` stacked estimate (:meth:`StateLayout.stack`) of the
        estimate mapping :meth:`delta` would read: the same values (the columns are
        ``layout.column_indices(self.keys)``). For a planar prior the rows are those of
        :meth:`add_to` (kept for the last layout).
        """
        if not self.planar:
            cols = layout.column_indices(self.keys)
            if not self.keys:
                return cols, np.zeros(0)
            return cols, self._delta_generic(self._states_in(layout, x_hat))
        if not self.keys:
            return np.zeros(0, dtype=np.int64), np.zeros(0)
        cols, x = self._in_layout(layout, x_hat)
        return cols, self._delta_flat(x)

    def linearize(
        self, estimate: Mapping[int, np.ndarray], *, local: bool, chart_at_estimate: bool = True
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """``(A, gradient, cost)`` at the estimate; ``local`` converts to GTSAM's increments.

        The gradient at ``x_hat`` is ``b_p + A_p (x_hat - x_lin)``; in local increments both are
        transformed by ``T = blockdiag(C(phi_hat), 1, ..., I2, ...)``: ``T^T A T``, ``T^T grad``.
        For states that are not planar see :meth:`_linearize_generic` (``chart_at_estimate``).
        """
        if not self.planar:
            states = [np.asarray(estimate[k], dtype=float) for k in self.keys]
            return self._linearize_generic(states, local=local, chart_at_estimate=chart_at_estimate)
        if not self.keys:
            return self._linearize_flat(np.zeros(0), local=local)
        return self._linearize_flat(self._stacked(estimate), local=local)

    def _delta_generic(self, states: list[np.ndarray]) -> np.ndarray:
        return np.concatenate(
            [
                value_types.chart_difference(kind, x, self.expansion_point[k])
                for k, kind, x in zip(self.keys, self.kinds, states, strict=True)
            ]
        )

    def _linearize_generic(
        self, states: list[np.ndarray], *, local: bool, chart_at_estimate: bool
    ) -> tuple[np.ndarray, np.ndarray, float]:
        """``(M^T A_p M, M^T (b_p + A_p d), cost)``, ``d`` the chart difference from ``x_lin``.

        The prior is ``c + b_p^T d + 0.5 d^T A_p d`` in ``d = chart_difference(x, x_lin)``.
        Its Gauss-Newton terms in the global error state at ``x_hat`` take the chart's
        derivative ``D = d d / d global`` (:func:`~swf_gtsam.value_types.chart_difference_D_global`,
        ``J_l^-1`` on SO(3), the identity on the planar and vector parts):

        - ``chart_at_estimate=True`` (std: every Jacobian at the current estimate):
          ``D(x_hat)``, the exact derivative;
        - ``chart_at_estimate=False`` (PL: Jacobians at first estimates): ``D`` at the prior's
          expansion point, where it is the identity. The prior then keeps the nullspace it was
          built with (``A_p`` is its Hessian in the world-frame error state at ``x_lin``);
          ``D(x_hat)`` would turn its rotation directions by ``J_l^-1`` of each state's own
          chart difference and the window would lose them (``tests/test_threed.py``).

        ``local`` multiplies by ``T(x_hat)`` (:func:`~swf_gtsam.value_types.global_D_local`):
        ``M = D T``. For a planar state ``D`` is the identity and ``T`` is the planar one.
        """
        dx = self._delta_generic(states) if self.keys else np.zeros(0)
        grad = self.gradient + self.information @ dx
        cost = self._cost(dx)
        n = len(dx)
        M = np.eye(n)
        start = 0
        for k, kind, x in zip(self.keys, self.kinds, states, strict=True):
            block = slice(start, start + kind.dim)
            start += kind.dim
            if chart_at_estimate:
                M[block, block] = value_types.chart_difference_D_global(
                    kind, x, self.expansion_point[k]
                )
            if local:
                M[block, block] = M[block, block] @ value_types.global_D_local(kind, x)
        return M.T @ self.information @ M, M.T @ grad, cost

    def _linearize_flat(
        self, x: np.ndarray, *, local: bool
    ) -> tuple[np.ndarray, np.ndarray, float]:
        dx = self._delta_flat(x)
        grad = self.gradient + self.information @ dx
        cost = self._cost(dx)
        if not local:
            return self.information, grad, cost
        pose_offsets = self._flat[1]
        A_local, grad_local = to_local(self.information, grad, pose_offsets, x[pose_offsets + 2])
        return A_local, grad_local, cost

    def _cost(self, dx: np.ndarray) -> float:
        return self.constant + float(self.gradient @ dx) + 0.5 * float(dx @ self.information @ dx)

    def cost_at(self, layout: StateLayout, x_hat: np.ndarray) -> float:
        """The prior's cost at the ``(n, 3)`` stacked estimate ``x_hat`` of ``layout``."""
        if not self.keys:
            return self.constant
        if not self.planar:
            return self._cost(self._delta_generic(self._states_in(layout, x_hat)))
        x = self._in_layout(layout, x_hat)[1]
        if self._compiled_flat:
            x_lin, pose_offsets, _ = self._flat
            return float(
                prior_cost(x, x_lin, pose_offsets, self.constant, self.gradient, self.information)
            )
        return self._cost(self._delta_flat(x))

    def _states_in(self, layout: StateLayout, x_hat: np.ndarray) -> list[np.ndarray]:
        """The stored states of the prior's keys, read from the layout's stacked ``x_hat``."""
        nodes = layout.nodes(np.array(self.keys, dtype=np.int64))
        return [x_hat[i, : kind.width] for i, kind in zip(nodes.tolist(), self.kinds, strict=True)]

    def add_to(
        self,
        H: np.ndarray,
        g: np.ndarray,
        layout: StateLayout,
        x_hat: np.ndarray,
        *,
        local: bool,
        chart_at_estimate: bool = True,
    ) -> float:
        """Add this prior's ``A`` and gradient into the system of ``layout``; return its cost.

        ``x_hat`` is the layout's ``(n, 3)`` stacked estimate (:meth:`StateLayout.stack`).
        ``chart_at_estimate``: where the chart derivative of a state that is not planar is
        taken (:meth:`_linearize_generic`); no effect on planar states.
        """
        if not self.keys:
            return 0.0
        if not self.planar:
            cols = layout.column_indices(self.keys)
            A, grad, cost = self._linearize_generic(
                self._states_in(layout, x_hat), local=local, chart_at_estimate=chart_at_estimate
            )
            scatter_add(H, g, cols, A, grad)
            return cost
        cols, x = self._in_layout(layout, x_hat)
        if self._compiled_flat:
            return self._add_compiled(H, g, cols, x, local)
        A, grad, cost = self._linearize_flat(x, local=local)
        scatter_add(H, g, cols, A, grad)
        return cost

    def add_hessian_to(
        self,
        H: np.ndarray,
        layout: StateLayout,
        x_hat: np.ndarray,
        *,
        local: bool,
        chart_at_estimate: bool = True,
    ) -> None:
        """Add this prior's ``A`` alone into ``H``: bitwise the ``H`` of :meth:`add_to`.

        For callers that use only the Hessian (the window's covariance): the compiled path
        forms neither the gradient nor the cost; the others take :meth:`add_to` with a
        scratch gradient.
        """
        if not self.keys:
            return
        if self._compiled_flat:
            cols, x = self._in_layout(layout, x_hat)
            _, pose_offsets, _ = self._flat
            add_prior_hessian(H, cols, x, pose_offsets, self.information, local)
            return
        self.add_to(
            H, np.zeros(H.shape[0]), layout, x_hat, local=local,
            chart_at_estimate=chart_at_estimate,
        )  # fmt: skip

    def add_to_mapped(
        self,
        H: np.ndarray,
        g: np.ndarray,
        source: StateLayout,
        x_source: np.ndarray,
        column_map: np.ndarray,
        *,
        local: bool,
    ) -> float | None:
        """:meth:`add_to` into a system whose columns ``column_map`` maps ``source``'s onto.

        The states are read off ``source``'s stacked ``x_source`` (the same values as that
        system's layout holds); column ``c`` of ``source`` is column ``column_map[c]`` of ``H``
        (:meth:`StateLayout.columns_in`). Bitwise :meth:`add_to` on that layout (the same
        values into the same entries). None (nothing added) unless the prior takes the
        compiled path (planar, this class's chart) and every state has a column there.
        """
        if not self.keys:
            return 0.0
        added = self.add_to_mapped_delta(H, g, source, x_source, column_map, local=local)
        return None if added is None else added[0]

    def add_to_mapped_delta(
        self,
        H: np.ndarray,
        g: np.ndarray,
        source: StateLayout,
        x_source: np.ndarray,
        column_map: np.ndarray,
        *,
        local: bool,
    ) -> tuple[float, np.ndarray, np.ndarray] | None:
        """:meth:`add_to_mapped` and the prior's columns in ``H`` and its difference there.

        ``(cost, columns, delta)``: ``columns`` are ``column_map`` of :meth:`delta_in`'s
        columns on ``source`` and ``delta`` its difference (bitwise: the compiled loop's
        :func:`~swf_gtsam.window.prior_kernels.prior_difference`, numpy's
        :meth:`_delta_flat` entry by entry). None as :meth:`add_to_mapped` (also for a prior
        without states).
        """
        if not self.keys or not self._compiled_flat:
            return None
        try:
            cols, x = self._in_layout(source, x_source)
        except KeyError:  # a state that ``source`` lacks
            return None
        x_lin, pose_offsets, _ = self._flat
        added, cost, mapped, delta = add_prior_terms_mapped(
            H, g, column_map, cols, x, x_lin, pose_offsets,
            self.constant, self.gradient, self.information, local,
        )  # fmt: skip
        if not added:  # a state without a column in H (nothing added)
            return None
        return float(cost), mapped, delta

    def _add_compiled(
        self, H: np.ndarray, g: np.ndarray, cols: np.ndarray, x: np.ndarray, local: bool
    ) -> float:
        """:meth:`add_to`'s compiled path at the stacked states ``x``, into columns ``cols``."""
        x_lin, pose_offsets, _ = self._flat
        return float(
            add_prior_terms(
                H, g, cols, x, x_lin, pose_offsets,
                self.constant, self.gradient, self.information, local,
            )
        )  # fmt: skip

    def global_D_local(self, estimate: Mapping[int, np.ndarray]) -> np.ndarray:
        """Block-diagonal ``T`` of the prior's states at the estimate."""
        return self._global_D_local_flat(self._stacked(estimate))

    def _global_D_local_flat(self, x: np.ndarray) -> np.ndarray:
        x_lin, pose_offsets, _ = self._flat
        T = np.eye(len(x_lin))
        if pose_offsets.size:
            # the C(phi) blocks of geometry.global_D_local, written at every pose's offset
            cols = pose_offsets[:, None, None] + np.arange(2)  # (N, 1, 2): o + j
            rows = np.swapaxes(cols, 1, 2)  # (N, 2, 1): o + i
            T[rows, cols] = rotation(x[pose_offsets + 2])
        return T

    def retract_points(
        self, keys: Sequence[int], dx: np.ndarray, estimate: Mapping[int, np.ndarray]
    ) -> np.ndarray:
        """Landmarks ``keys`` (of this prior) moved from the expansion point by ``dx`` (stacked).

        The inverse of the prior's chart for points: ``x_lin + dx`` in the additive error
        (``estimate`` is read by charts whose landmark error refers to a pose).
        """
        if not keys:
            return np.zeros(0)
        x_lin = np.concatenate([np.asarray(self.expansion_point[k], dtype=float) for k in keys])
        return x_lin + dx
