"""Linearization policies: where the Jacobians of the active terms are evaluated.

All three policies share the window, the marginalization decisions and the data; residuals are
always evaluated at the current estimate ``x_hat``, only the Jacobian points move (design page
section 5):

- ``std``: ``x* = x_hat`` (relinearize everything; the window Hessian loses the rotation
  direction of its nullspace [25-26]);
- ``pl`` (prior linearization, first estimates): ``x* = x_breve``, the prior estimate for states
  of the marginal prior and the current estimate for all others;
- ``oc`` (the paper): positions ``p*`` closest to ``p_hat`` subject to
  ``p*_a - p*_b = p_breve_a - p_breve_b`` for every active two-state factor [27-33], headings at
  their current estimates [42]. With ``B`` the edge-node incidence matrix the Lagrange conditions
  are ``p* = p_hat - B^T lambda / 2`` and ``(B B^T) lambda = 2 B (p_hat - p_breve)`` [34-44];
  ``B B^T`` is singular whenever the graph has a cycle, and the minimum-norm solution is
  ``p_breve`` plus, per connected component of the constraint graph, the mean of
  ``p_hat - p_breve`` (:func:`oc_positions`, linear time). :func:`oc_positions_lagrange` keeps
  the general multiplier solve for tests. In 3D the same rule holds for the translations
  (rotations at their current estimates; :meth:`ObservabilityConstrainedPolicy.jacobian_points`).

OC and ``inv`` choose their points for relative factors; absolute generic factors take PL's
(:meth:`LinearizationPolicy.at_absolute_points`).
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import Enum
from typing import TYPE_CHECKING, Any

import numpy as np

from swf_gtsam.compiled import compiled
from swf_gtsam.errors import ConfigurationError
from swf_gtsam.factors.base import StateKind
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.marginal_prior import MarginalPrior

if TYPE_CHECKING:
    from swf_gtsam.window.groups import FactorGroup
    from swf_gtsam.window.state import WindowState

__all__ = [
    "Linearization",
    "parse_linearization",
    "LinearizationPolicy",
    "StandardPolicy",
    "PriorLinearizationPolicy",
    "ObservabilityConstrainedPolicy",
    "register_policy",
    "policy_for",
    "constraint_components",
    "jacobian_points",
    "oc_positions",
    "oc_positions_lagrange",
]


class Linearization(str, Enum):
    """The linearization policy of the window's active terms."""

    STD = "std"
    PL = "pl"
    OC = "oc"
    #: Invariant error coordinates, every Jacobian at the current estimate (design page
    #: section 10, :mod:`swf_gtsam.window.invariant`).
    INV = "inv"


def parse_linearization(value: Linearization | str) -> Linearization:
    """A :class:`Linearization` from its name; ``ConfigurationError`` naming a bad one."""
    try:
        return Linearization(value)
    except ValueError as exc:
        names = ", ".join(repr(p.value) for p in Linearization)
        raise ConfigurationError(
            f"unknown linearization policy {value!r}; use one of {names}"
        ) from exc


def constraint_components(n_nodes: int, edges: np.ndarray) -> np.ndarray:
    """Connected-component label of every node of the constraint graph (lowest node first).

    ``edges`` is ``(m, 2)`` node indices, one row per active two-state factor. Union-find in a
    compiled loop (tested against scipy's ``connected_components``); labels are numbered in
    the order of each component's lowest node.
    """
    return _components(n_nodes, np.ascontiguousarray(edges, dtype=np.int64).reshape(-1, 2))


@compiled
def _components(n_nodes: int, edges: np.ndarray) -> np.ndarray:
    parent = np.arange(n_nodes)
    for k in range(edges.shape[0]):
        a, b = edges[k, 0], edges[k, 1]
        while parent[a] != a:
            parent[a] = parent[parent[a]]
            a = parent[a]
        while parent[b] != b:
            parent[b] = parent[parent[b]]
            b = parent[b]
        if a < b:
            parent[b] = a
        elif b < a:
            parent[a] = b
    labels = np.empty(n_nodes, dtype=np.int64)
    next_label = 0
    for i in range(n_nodes):  # roots are the lowest node of their component
        root = i
        while parent[root] != root:
            root = parent[root]
        if root == i:
            labels[i] = next_label
            next_label += 1
        else:
            labels[i] = labels[root]
    return labels


def oc_positions(p_hat: np.ndarray, p_breve: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """OC linearization positions in closed form: ``p_breve + mean_component(p_hat - p_breve)``.

    This is the minimum-norm solution of the Lagrange system [34-44]: the constraints fix all
    differences inside a component, so ``p*`` is ``p_breve`` shifted rigidly per component, and
    the shift closest to ``p_hat`` is the component mean of ``p_hat - p_breve``.
    """
    return _oc_positions(
        np.asarray(p_hat, dtype=float),
        np.asarray(p_breve, dtype=float),
        np.ascontiguousarray(labels, dtype=np.int64),
    )


@compiled
def _oc_positions(p_hat: np.ndarray, p_breve: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """:func:`oc_positions` for float arrays (also non-contiguous views of ``(n, 3)`` rows)."""
    diff = np.empty(p_hat.shape)
    for i in range(p_hat.shape[0]):
        for c in range(p_hat.shape[1]):
            diff[i, c] = p_hat[i, c] - p_breve[i, c]
    shift = _component_mean(diff, labels)
    for i in range(p_hat.shape[0]):
        for c in range(p_hat.shape[1]):
            shift[i, c] = p_breve[i, c] + shift[i, c]
    return shift


@compiled
def _component_mean(diff: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Per row, the mean of ``diff`` over the rows of its component (summed in row order)."""
    n_comp = 0
    for i in range(labels.shape[0]):
        n_comp = max(n_comp, labels[i] + 1)
    sums = np.zeros((n_comp, diff.shape[1]))
    counts = np.zeros(n_comp)
    for i in range(labels.shape[0]):
        counts[labels[i]] += 1.0
        for c in range(diff.shape[1]):
            sums[labels[i], c] += diff[i, c]
    out = np.empty_like(diff)
    for i in range(labels.shape[0]):
        for c in range(diff.shape[1]):
            out[i, c] = sums[labels[i], c] / counts[labels[i]]
    return out


def jacobian_points(
    x_hat: np.ndarray,
    pose_rows: np.ndarray,
    pose_x: np.ndarray,
    point_rows: np.ndarray,
    point_x: np.ndarray,
    labels: np.ndarray | None,
) -> np.ndarray:
    """The Jacobian points ``x*`` of the window's ``(n, 3)`` estimate under PL or OC.

    ``pose_rows``/``point_rows`` are the rows of the marginal prior's states and
    ``pose_x`` ``(P, 3)`` / ``point_x`` ``(Q, 2)`` their prior estimates. ``x_breve`` is ``x_hat``
    with those rows replaced. PL (``labels`` None) returns ``x_breve``; OC (``labels``: the
    constraint-graph component of every row) returns ``x_hat`` with the positions of
    :func:`oc_positions` ``(p_hat, p_breve, labels)`` [34-44] and the current headings [42].
    One compiled pass, the same arithmetic as the numpy composition (bitwise).
    """
    oc = labels is not None
    return _jacobian_points(
        x_hat,
        pose_rows,
        pose_x,
        point_rows,
        point_x,
        labels if oc else np.zeros(0, dtype=np.int64),
        oc,
    )


@compiled
def _jacobian_points(
    x_hat: np.ndarray,
    pose_rows: np.ndarray,
    pose_x: np.ndarray,
    point_rows: np.ndarray,
    point_x: np.ndarray,
    labels: np.ndarray,
    oc: bool,
) -> np.ndarray:
    x_breve = x_hat.copy()
    for i in range(pose_rows.shape[0]):
        for c in range(3):
            x_breve[pose_rows[i], c] = pose_x[i, c]
    for i in range(point_rows.shape[0]):
        for c in range(2):
            x_breve[point_rows[i], c] = point_x[i, c]
    if not oc:
        return x_breve
    x_star = x_hat.copy()
    x_star[:, :2] = _oc_positions(x_hat[:, :2], x_breve[:, :2], labels)
    return x_star


def oc_positions_lagrange(p_hat: np.ndarray, p_breve: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """The general Lagrange-multiplier solve of the OC problem (paper eq. 34-44).

    ``minimise sum |p*_n - p_hat_n|^2  s.t.  B p* = B p_breve``; stationarity gives
    ``p* = p_hat - B^T lambda / 2`` and the constraints ``(B B^T) lambda = 2 B (p_hat - p_breve)``,
    solved in the least-squares / minimum-norm sense (``B B^T`` is singular on cycles). Cubic in
    the number of constraints: for tests and small problems.
    """
    n = p_hat.shape[0]
    if edges.size == 0:
        return p_hat.copy()
    incidence = np.zeros((len(edges), n))
    rows = np.arange(len(edges))
    incidence[rows, edges[:, 0]] += 1.0
    incidence[rows, edges[:, 1]] -= 1.0
    gram = incidence @ incidence.T
    lam, *_ = np.linalg.lstsq(gram, 2.0 * incidence @ (p_hat - p_breve), rcond=None)
    return p_hat - 0.5 * incidence.T @ lam


# ----------------------------------------------------------------------------- policy units


class LinearizationPolicy:
    """Where the Jacobians of the window's terms are evaluated: one policy, one instance.

    The solver and the marginalization call only this interface: before every iteration and
    for the dropped terms of a fold they ask :meth:`jacobian_points` for ``x*`` of the
    window's ``(n, 3)`` estimate; :meth:`components` gives the constraint-graph labels a
    policy may need (computed once per window, from the factors' layout rows). What the prior
    records as ``x_breve`` (the first estimate of every state it holds) is the same for all
    policies. A new policy subclasses this, gets a :class:`Linearization` name and is made
    known with :func:`register_policy`; the solver does not change.
    """

    #: The policy's name.
    name: Linearization
    #: Whether :meth:`jacobian_points` reads the constraint-graph components.
    uses_components: bool = False
    #: Whether the policy is defined for planar states only (``Pose2`` / ``Point2``); the
    #: smoother refuses other value types for it with a ``ConfigurationError``.
    planar_only: bool = False
    #: Where the marginal prior's chart derivative of a state that is not planar is taken:
    #: at the current estimate (True) or at the prior's expansion point, the identity (False;
    #: :meth:`MarginalPrior._linearize_generic`). No effect on planar states.
    prior_chart_at_estimate: bool = True
    #: Whether the policy's Jacobian points (or coordinates) are chosen for factors invariant to
    #: a global rigid motion only (OC, ``inv``): absolute generic factors then take PL's points
    #: (:meth:`at_absolute_points`).
    relative_only: bool = False

    def at_absolute_points(
        self,
        groups: Sequence[FactorGroup],
        x_hat: np.ndarray,
        prior: MarginalPrior | None,
        layout: StateLayout,
    ) -> Sequence[FactorGroup]:
        """``groups`` with every absolute generic group pinned to PL's points ``x_breve``.

        OC's constraints [27-33] and ``inv``'s coordinates keep the nullspace of factors
        invariant to a global rigid motion; an absolute factor (prior, GPS-like position,
        world-frame difference: :func:`~swf_gtsam.factors.gtsam_factor.classify_relative`)
        fixes the gauge and is linearized as PL does (design page section 10). ``groups``
        itself (the same object) for the other policies or without absolute groups.
        """
        if not self.relative_only:
            return groups
        from swf_gtsam.window.gtsam_backend import is_absolute, pin_points

        if not any(is_absolute(g) for g in groups):
            return groups
        x_pl = _PL.jacobian_points(x_hat, prior, layout, None)
        return [pin_points(g, x_pl) if is_absolute(g) else g for g in groups]

    def components(self, n_states: int, nodes: Sequence[np.ndarray]) -> np.ndarray | None:
        """Constraint-graph component of every state, or None if the policy does not use it.

        The edges are the two-state rows of ``nodes`` (each factor group's layout rows).
        """
        if not self.uses_components:
            return None
        pairs = [node for node in nodes if node.shape[1] == 2]
        edges = np.concatenate(pairs) if pairs else np.zeros((0, 2), dtype=np.int64)
        return constraint_components(n_states, edges)

    def jacobian_points(
        self,
        x_hat: np.ndarray,
        prior: MarginalPrior | None,
        layout: StateLayout,
        labels: np.ndarray | None,
    ) -> np.ndarray:
        """``x*`` ``(n, 3)`` for the states of ``layout`` at the estimate ``x_hat``."""
        raise NotImplementedError

    def window_chart(self, st: WindowState, layout: StateLayout) -> Any:
        """The solver's increments if they are not GTSAM's local ones; None: GTSAM's.

        A chart (e.g. :class:`~swf_gtsam.window.invariant.InvariantChart`) builds the window
        system, retracts, limits steps and converts covariances in its own coordinates.
        """
        return None

    def fold_frame(self, st: WindowState, x_m: Sequence[int]) -> Any:
        """The coordinates of the next marginal prior if not the global additive error; None."""
        return None


class StandardPolicy(LinearizationPolicy):
    """``std``: ``x* = x_hat`` (relinearize everything)."""

    name = Linearization.STD

    def jacobian_points(
        self,
        x_hat: np.ndarray,
        prior: MarginalPrior | None,
        layout: StateLayout,
        labels: np.ndarray | None,
    ) -> np.ndarray:
        """``x_hat`` itself."""
        return x_hat


class PriorLinearizationPolicy(LinearizationPolicy):
    """``pl`` (first estimates): ``x* = x_breve`` for the prior's states, ``x_hat`` elsewhere.

    For every value type (FEJ in 3D); the prior's own chart derivative is taken at its
    expansion point (:attr:`prior_chart_at_estimate` False).
    """

    name = Linearization.PL
    prior_chart_at_estimate = False

    def jacobian_points(
        self,
        x_hat: np.ndarray,
        prior: MarginalPrior | None,
        layout: StateLayout,
        labels: np.ndarray | None,
    ) -> np.ndarray:
        """:func:`jacobian_points` (with ``labels`` if the policy uses components).

        ``x_hat`` itself while there is no prior.
        """
        if prior is None:
            return x_hat
        assert labels is not None or not self.uses_components
        x_star = jacobian_points(
            x_hat, *prior.estimates_in(layout), labels if self.uses_components else None
        )
        rows, others = prior.other_estimates_in(layout)
        for i, x in zip(rows.tolist(), others, strict=True):  # Pose3, ...: x_breve as stored
            x_star[i, : x.size] = x
        return x_star


class ObservabilityConstrainedPolicy(PriorLinearizationPolicy):
    """``oc`` (the paper): positions of :func:`oc_positions` [34-44], current headings [42].

    PL's prior estimates, with the positions shifted rigidly per constraint-graph component.
    """

    name = Linearization.OC
    uses_components = True
    relative_only = True

    def jacobian_points(
        self,
        x_hat: np.ndarray,
        prior: MarginalPrior | None,
        layout: StateLayout,
        labels: np.ndarray | None,
    ) -> np.ndarray:
        """Planar: :func:`jacobian_points` [34-44]. 3D: the same rule on the translations.

        In the world-frame error state of :mod:`swf_gtsam.value_types` a global rigid motion
        is ``dtheta_i = w``, ``dt_i = w x t_i + v``: like the planar nullspace it depends on
        the positions only. So the planar construction carries over unchanged: translations
        ``t*`` of :func:`oc_positions` ``(t_hat, t_breve, labels)`` (every edge keeps its
        prior-estimate difference, [27-33]), rotations at their current estimates (as the
        headings [42]; ``w`` is the same on every rotation whatever its point). Rows without
        a position (``Rot2``, ``Rot3``, vectors) keep ``x_hat``.
        """
        if prior is None or all(k.planar for k in layout.kinds):
            return super().jacobian_points(x_hat, prior, layout, labels)
        assert labels is not None
        x_breve = _PL.jacobian_points(x_hat, prior, layout, None)
        blocks = _position_columns(layout)
        n = len(layout.keys)
        t_hat, t_breve = np.zeros((n, 3)), np.zeros((n, 3))
        has = np.zeros(n, dtype=bool)
        for rows, cols in blocks:
            t_hat[rows, : cols.size] = x_hat[np.ix_(rows, cols)]
            t_breve[rows, : cols.size] = x_breve[np.ix_(rows, cols)]
            has[rows] = True
        x_star = x_hat.copy()
        if has.any():
            t_star = np.zeros_like(t_hat)
            t_star[has] = oc_positions(t_hat[has], t_breve[has], labels[has])
            for rows, cols in blocks:
                x_star[np.ix_(rows, cols)] = t_star[rows, : cols.size]
        return x_star


def _position_columns(layout: StateLayout) -> list[tuple[np.ndarray, np.ndarray]]:
    """``(rows, stored columns)`` of the positions, per kind that has one.

    ``Pose2`` / ``Point2``: columns 0-1; ``Pose3``: 9-11 (after the rotation); ``Point3``: 0-2.
    """
    where = {
        StateKind.POSE: np.arange(2),
        StateKind.POINT: np.arange(2),
        StateKind.POSE3: np.arange(9, 12),
        StateKind.POINT3: np.arange(3),
    }
    out = []
    for kind, cols in where.items():
        rows = np.array([i for i, k in enumerate(layout.kinds) if k is kind], dtype=np.int64)
        if rows.size:
            out.append((rows, cols))
    return out


_POLICIES: dict[Linearization, LinearizationPolicy] = {}


def register_policy(policy: LinearizationPolicy) -> None:
    """Make ``policy`` the implementation of its :class:`Linearization` name."""
    _POLICIES[policy.name] = policy


def policy_for(value: Linearization | str) -> LinearizationPolicy:
    """The policy unit of a name; ``ConfigurationError`` naming a bad one."""
    name = parse_linearization(value)
    if name not in _POLICIES:  # inv lives in its own module, which registers it on import
        import swf_gtsam.window.invariant  # noqa: F401
    return _POLICIES[name]


_PL = PriorLinearizationPolicy()
for _policy in (StandardPolicy(), _PL, ObservabilityConstrainedPolicy()):
    register_policy(_policy)
