"""The window's Hessian at the current estimate: covariances, nullspace and spectrum.

:class:`WindowDiagnostics` answers for one window state (it is rebuilt after every update):
the Gauss-Newton Hessian of prior + active factors in local increments with the policy's
Jacobian points, with (``anchor=True``) or without (the anchor-free prior chain, no active
``PriorFactor``, design page section 3) the anchoring terms; its inverse blocks (the marginal
covariances NEES is computed from); the diagonally scaled spectrum and the nullspace dimension
(design page section 7). Map landmarks are eliminated from the prior of that Hessian; their
covariances are the blocks of the inverse of the full (window + prior) Hessian
(:func:`~swf_gtsam.window.map.map_covariances`).
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, NamedTuple

import numpy as np

from swf_gtsam.errors import ConfigurationError, SolverError
from swf_gtsam.factors.gtsam_factor import is_anchoring
from swf_gtsam.window.dense import cholesky_solve
from swf_gtsam.window.groups import GroupCache, group_factors
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.linear_system import accumulate_rows_hessian
from swf_gtsam.window.map import map_covariances
from swf_gtsam.window.policies import LinearizationPolicy
from swf_gtsam.window.solver import KeptRows, window_system
from swf_gtsam.window.state import WindowState

__all__ = ["WindowSystem", "WindowDiagnostics", "inverse_columns", "scaled_spectrum"]


class WindowSystem(NamedTuple):
    """The window's normal equations and the Jacobian points they were built at.

    ``g`` is None where the system was summed from the kept rows (:meth:`WindowDiagnostics.
    kept_system`): its users need ``H`` only.
    """

    layout: StateLayout
    H: np.ndarray
    g: np.ndarray | None
    x_star: np.ndarray


class WindowDiagnostics:
    """Hessian, covariances and spectrum of one window state (results cached).

    Args:
        policy: the smoother's linearization policy.
        state: the window (not changed).
        group_cache: the smoother's stacked factors (reused for the anchored system).
        kept: the last update's kept rows; the anchored system is summed from them without
            regrouping when possible (:meth:`kept_system`).
        anchor_free_prior: whether the state carries the anchor-free prior.
    """

    def __init__(
        self,
        policy: LinearizationPolicy,
        state: WindowState,
        group_cache: GroupCache | None = None,
        kept: KeptRows | None = None,
        *,
        anchor_free_prior: bool = False,
    ) -> None:
        self.policy = policy
        self.state = state
        self.group_cache = group_cache
        self.kept = kept
        self.anchor_free_prior = anchor_free_prior
        self._systems: dict[bool, WindowSystem] = {}
        self._covariance: tuple[StateLayout, np.ndarray] | None = None
        self._layout: StateLayout | None = None
        #: The rows of :attr:`layout`'s states in the kept rows' layout (set with the layout).
        self._in_solve: np.ndarray | None = None

    @property
    def layout(self) -> StateLayout:
        """The window's solve layout (:meth:`WindowState.solve_layout`, built once).

        After an update it is the last solve's layout less the states the fold took out (it
        adds none and reorders none), read off the kept rows' layout without sorting anew.
        """
        if self._layout is None:
            st = self.state
            if self.kept is None:
                self._layout = st.solve_layout()
            else:
                kinds, in_map, held = st.kinds, st.map_keys, st.held_out
                solved = self.kept.layout
                here = [
                    i
                    for i, k in enumerate(solved.keys)
                    if k in kinds and k not in in_map and k not in held
                ]
                self._layout = StateLayout(
                    tuple(solved.keys[i] for i in here), tuple(solved.kinds[i] for i in here)
                )
                self._in_solve = np.array(here, dtype=np.int64)
        return self._layout

    def system(self, *, anchor: bool) -> WindowSystem:
        """The window system (cached); ``anchor=False`` needs the anchor-free prior."""
        if not anchor and not self.anchor_free_prior:
            raise ConfigurationError(
                "the anchor-free window (anchor=False) needs the anchor-free prior: construct "
                "the smoother with anchor_free_prior=True"
            )
        if anchor not in self._systems and anchor:
            from_kept = self.kept_system()
            if from_kept is not None:
                self._systems[anchor] = from_kept
        if anchor not in self._systems:
            st = self.state
            layout = self.layout
            factors = st.solve_factors()
            if not anchor:
                factors = [f for f in factors if not is_anchoring(f)]
            groups = group_factors(factors, layout, self.group_cache if anchor else None)
            labels = self.policy.components(len(layout.keys), [g.node for g in groups])
            x_hat = layout.stack(st.estimate)
            H, g, _, x_star = window_system(
                self.policy, st, layout, groups, labels, x_hat, anchor=anchor
            )
            self._systems[anchor] = WindowSystem(layout, H, g, x_star)
        return self._systems[anchor]

    def kept_system(self) -> WindowSystem | None:
        """The anchored window system from the last solve's kept rows, without regrouping them.

        The kept factors touch no marginalized state, so they are linearized on the solve's
        layout and summed straight into the window's columns; the same sums in the same order
        as linearizing the kept factors regrouped for the window. Only ``H = sum J^T J`` (plus
        the prior's ``A``) is formed (:func:`accumulate_rows_hessian`,
        :meth:`MarginalPrior.add_hessian_to`; bitwise the ``H`` of the full system): the
        system's ``g`` is None, its users (covariances, Hessian, Jacobian points) need none.
        None where that does not apply (no solve to start from, robust or non-compiled groups,
        a degenerate geometry): the window is then grouped anew.
        """
        if self.kept is None:
            return None
        kept, solve_layout = self.kept.rows, self.kept.layout
        st = self.state
        layout = self.layout
        if self.policy.window_chart(st, layout) is not None:
            return None  # a policy with its own increments builds its system itself
        in_solve = self._in_solve  # layout.keys' rows in solve_layout, read off with them
        assert in_solve is not None
        to_window = np.full(len(solve_layout.keys), -1, dtype=np.int64)
        to_window[in_solve] = np.arange(len(layout.keys))
        labels = None  # the constraint graph's components, for a policy that uses them
        if self.policy.uses_components:
            labels = self.policy.components(
                len(layout.keys), [to_window[g.node[rows]] for g, rows in kept]
            )
        # the window's states are the solve's final estimate (the fold moves none of them)
        x_solve = self.kept.x_hat
        x_hat = (
            layout.stack(st.estimate) if x_solve is None else layout.gather_rows(in_solve, x_solve)
        )
        x_star = self.policy.jacobian_points(x_hat, st.solve_prior(), layout, labels)
        solve_hat = np.zeros((len(solve_layout.keys), x_hat.shape[1]))
        solve_hat[in_solve] = x_hat
        solve_star = solve_hat
        if x_star is not x_hat:
            solve_star = np.zeros_like(solve_hat)
            solve_star[in_solve] = x_star
        cols = solve_layout.row_columns(in_solve)
        H = accumulate_rows_hessian(
            kept, solve_layout, solve_hat, solve_star, local=True, columns=cols
        )
        if H is None:
            return None
        prior = st.solve_prior()
        if prior is not None:
            prior.add_hessian_to(
                H, layout, x_hat, local=True,
                chart_at_estimate=self.policy.prior_chart_at_estimate,
            )  # fmt: skip
        return WindowSystem(layout, H, None, x_star)

    def jacobian_points(self) -> dict[int, np.ndarray]:
        """The policy's ``x*`` of the solve's states at the current estimate."""
        layout, _, _, x_star = self.system(anchor=True)
        return {k: x_star[i, : layout.kinds[i].width].copy() for i, k in enumerate(layout.keys)}

    def hessian(self, *, anchor: bool) -> tuple[np.ndarray, list[int]]:
        """A copy of the window Hessian and its key order."""
        layout, H, _, _ = self.system(anchor=anchor)
        return H.copy(), list(layout.keys)

    def covariance(self, key: int) -> np.ndarray:
        """The ``key`` block of ``H^-1`` (anchored; the whole inverse is cached).

        For a policy with its own increments ``eps`` (``inv``) the block of ``K H^-1 K^T``
        with ``K`` GTSAM's local increment per ``eps`` (:meth:`chart_covariances`).
        """
        if key in self.state.map_keys:
            return self.map_covariances([key])[key]
        if self.chart() is not None:
            return self.chart_covariances([key])[key]
        if self._covariance is None:
            layout, H, _, _ = self.system(anchor=True)
            cov = inverse_columns(H, np.eye(layout.size))
            self._covariance = (layout, 0.5 * (cov + cov.T))
        layout, cov = self._covariance
        cols = layout.columns(key)
        return cov[cols, cols].copy()

    def covariances(self, keys: Iterable[int]) -> dict[int, np.ndarray]:
        """:meth:`covariance` of several keys, solved for their columns only.

        Unless the whole inverse is at hand already, when its blocks are returned.
        """
        wanted = list(keys)
        in_map = [k for k in wanted if k in self.state.map_keys]
        if in_map:
            from_map = self.map_covariances(in_map)
            rest = self.covariances(k for k in wanted if k not in from_map)
            return {k: from_map[k] if k in from_map else rest[k] for k in wanted}
        if self._covariance is not None or not wanted:
            return {key: self.covariance(key) for key in wanted}
        if self.chart() is not None:
            return self.chart_covariances(wanted)
        layout, H, _, _ = self.system(anchor=True)
        picked = layout.column_indices(wanted)
        rhs = np.zeros((layout.size, picked.size))
        rhs[picked, np.arange(picked.size)] = 1.0
        return self._diagonal_blocks(inverse_columns(H, rhs)[picked], wanted)

    def _diagonal_blocks(self, cov: np.ndarray, keys: list[int]) -> dict[int, np.ndarray]:
        """The symmetrized diagonal blocks ``0.5 (B + B^T)`` of the states ``keys``.

        ``cov`` is the stacked (square) covariance of ``keys``. It is symmetrized at once,
        ``0.5 (C + C^T)``, whose diagonal blocks are entry for entry the blocks'
        ``0.5 (B + B^T)``; each block is returned as a copy (C order).
        """
        kinds = self.state.kinds
        symmetric = 0.5 * (cov + cov.T)
        blocks: dict[int, np.ndarray] = {}
        start = 0
        for key in keys:
            stop = start + kinds[key].dim
            blocks[key] = symmetric[start:stop, start:stop].copy()
            start = stop
        return blocks

    def chart(self) -> Any:
        """The policy's chart of the solve layout (None: GTSAM's local increments)."""
        return self.policy.window_chart(self.state, self.layout)

    def chart_covariances(self, keys: list[int]) -> dict[int, np.ndarray]:
        """Covariances in GTSAM's local frame of a window solved in a chart's increments.

        ``K_w H^-1 K_w^T`` with ``K_w`` the rows of ``K`` of ``keys``: the full conversion
        (a landmark's block needs its cross terms with the anchor's heading, design page 10).
        """
        layout, H, _, _ = self.system(anchor=True)
        K_w = self.chart().local_rows(layout.stack(self.state.estimate), keys)
        return self._diagonal_blocks(K_w @ inverse_columns(H, K_w.T), keys)

    def map_covariances(self, keys: list[int]) -> dict[int, np.ndarray]:
        """Covariances of map landmarks: blocks of the full (window + prior) Hessian's inverse."""
        st = self.state
        eliminated = st.window_elimination()
        assert eliminated is not None
        layout, H, _, _ = self.system(anchor=True)
        cols = layout.column_indices(eliminated.prior.keys)

        def covariance_times(rhs: np.ndarray) -> np.ndarray:
            full = np.zeros((layout.size, rhs.shape[1]))
            full[cols] = rhs
            return inverse_columns(H, full)[cols]

        lever_of = getattr(eliminated.source, "map_lever", None)
        lever = None if lever_of is None else lever_of(eliminated.prior.keys, keys, st.estimate)
        try:
            return map_covariances(eliminated, st.estimate, keys, covariance_times, lever)
        except np.linalg.LinAlgError as exc:
            raise SolverError("map block of the prior is singular: covariance undefined") from exc


def inverse_columns(H: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``H^-1 rhs`` for the window's covariance; ``SolverError`` if ``H`` is singular."""
    try:
        return cholesky_solve(H, rhs)
    except np.linalg.LinAlgError as exc:
        raise SolverError("window Hessian is singular: covariance undefined") from exc


def scaled_spectrum(H: np.ndarray) -> np.ndarray:
    """Ascending eigenvalues of ``D^-1/2 H D^-1/2`` (``D = diag(H)``)."""
    d = np.sqrt(np.clip(np.diag(H), 1e-300, None))
    return np.linalg.eigvalsh(H / d[:, None] / d[None, :])
