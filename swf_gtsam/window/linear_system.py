"""Vectorized Gauss-Newton system of a set of factors at policy-chosen Jacobian points.

The window's inner loop: factors are grouped by type (:class:`FactorGroup`), each group is
evaluated in one numpy call with residuals at ``x_hat`` and Jacobians at ``x*`` (global error
state), whitened (``e = R r``, robust models reweighted by ``sqrt(w(|e|))``) and accumulated
into the dense normal equations ``H = sum J^T J``, ``g = sum J^T e`` (design page section 2).
With ``local=True`` the pose Jacobians are converted to GTSAM's increment at the current
estimate, ``J_local = J_global(x*) blockdiag(C(phi_hat), 1)`` (design page section 6).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.sparse

from swf_gtsam.factors.base import PlanarFactor, StateKind, stack_parameters
from swf_gtsam.geometry import global_D_local
from swf_gtsam.noise import robust_sqrt_weights

__all__ = [
    "StateLayout",
    "FactorGroup",
    "group_factors",
    "evaluate_whitened",
    "accumulate",
    "accumulate_sparse",
]


@dataclass(frozen=True)
class StateLayout:
    """Order, kinds and column offsets of the states of a linear system."""

    keys: tuple[int, ...]
    kinds: tuple[StateKind, ...]

    def __post_init__(self) -> None:
        dims = np.array([k.dim for k in self.kinds], dtype=int)
        object.__setattr__(self, "dims", dims)
        object.__setattr__(self, "offsets", np.concatenate([[0], np.cumsum(dims)[:-1]]).astype(int))
        object.__setattr__(self, "index", {k: i for i, k in enumerate(self.keys)})
        object.__setattr__(self, "is_pose", np.array([k is StateKind.POSE for k in self.kinds]))

    dims: np.ndarray = None  # type: ignore[assignment]
    offsets: np.ndarray = None  # type: ignore[assignment]
    index: Mapping[int, int] = None  # type: ignore[assignment]
    is_pose: np.ndarray = None  # type: ignore[assignment]

    @property
    def size(self) -> int:
        """Total tangent dimension."""
        return int(self.dims.sum())

    def columns(self, key: int) -> slice:
        """Columns of one state."""
        i = self.index[key]
        return slice(int(self.offsets[i]), int(self.offsets[i] + self.dims[i]))

    def stack(self, states: Mapping[int, np.ndarray]) -> np.ndarray:
        """``(n, 3)`` array of the states (points padded with a zero third column)."""
        out = np.zeros((len(self.keys), 3))
        for i, (key, kind) in enumerate(zip(self.keys, self.kinds, strict=True)):
            out[i, : kind.dim] = states[key]
        return out


@dataclass
class FactorGroup:
    """All factors of one signature, stacked for vectorized evaluation."""

    cls: type[PlanarFactor]
    factors: list[PlanarFactor]
    kinds: tuple[StateKind, ...]
    params: dict[str, np.ndarray]
    keys: np.ndarray
    node: np.ndarray
    sqrt_information: np.ndarray
    robust: list[Any]

    def columns(self, layout: StateLayout) -> list[np.ndarray]:
        """Per key slot, the ``(N, dim)`` column indices in the layout."""
        return [
            layout.offsets[self.node[:, j]][:, None] + np.arange(kind.dim)[None, :]
            for j, kind in enumerate(self.kinds)
        ]


def group_factors(factors: Sequence[PlanarFactor], layout: StateLayout) -> list[FactorGroup]:
    """Stack factors by signature (type and residual dimension)."""
    by_sig: dict[tuple[type, int, tuple[StateKind, ...]], list[PlanarFactor]] = {}
    for f in factors:
        by_sig.setdefault((*f.signature, f.state_kinds), []).append(f)
    groups = []
    for (cls, _, kinds), members in by_sig.items():
        keys = np.array([f.keys for f in members], dtype=np.int64)
        node = np.vectorize(layout.index.__getitem__, otypes=[np.int64])(keys)
        groups.append(
            FactorGroup(
                cls=cls,
                factors=members,
                kinds=kinds,
                params=stack_parameters(members),
                keys=keys,
                node=node.reshape(keys.shape),
                sqrt_information=np.stack([f.noise.sqrt_information for f in members]),
                robust=[f.noise.robust for f in members],
            )
        )
    return groups


def evaluate_whitened(
    group: FactorGroup, x_hat: np.ndarray, x_star: np.ndarray, *, local: bool
) -> tuple[np.ndarray, list[np.ndarray], np.ndarray]:
    """Whitened residuals ``(N, d)``, Jacobians per slot, and per-factor errors ``(N,)``."""
    hat = [x_hat[group.node[:, j], : kind.dim] for j, kind in enumerate(group.kinds)]
    star = [x_star[group.node[:, j], : kind.dim] for j, kind in enumerate(group.kinds)]
    r, jacs = group.cls.evaluate(group.params, hat, star, group.keys)
    assert jacs is not None
    e = np.einsum("nij,nj->ni", group.sqrt_information, r)
    jw = [np.einsum("nij,njk->nik", group.sqrt_information, jac) for jac in jacs]
    if local:
        for j, kind in enumerate(group.kinds):
            if kind is StateKind.POSE:
                jw[j] = jw[j] @ global_D_local(hat[j][:, 2])
    sqrt_w = robust_sqrt_weights(group.robust, e)
    if sqrt_w is None:
        errors = 0.5 * np.einsum("ni,ni->n", e, e)
    else:
        norms = np.linalg.norm(e, axis=1)
        errors = np.array(
            [
                0.5 * norms[i] ** 2 if rob is None else float(rob.loss(float(norms[i])))
                for i, rob in enumerate(group.robust)
            ]
        )
        e = e * sqrt_w[:, None]
        jw = [j * sqrt_w[:, None, None] for j in jw]
    return e, jw, errors


def _normal_blocks(
    groups: Sequence[FactorGroup],
    layout: StateLayout,
    x_hat: np.ndarray,
    x_star: np.ndarray,
    local: bool,
) -> tuple[list[tuple[np.ndarray, np.ndarray, np.ndarray]], np.ndarray, float]:
    """``(rows, cols, blocks)`` of ``H = sum J^T J``, the dense ``g = sum J^T e`` and the error."""
    g = np.zeros(layout.size)
    error = 0.0
    terms = []
    for group in groups:
        e, jw, errors = evaluate_whitened(group, x_hat, x_star, local=local)
        cols = group.columns(layout)
        error += float(errors.sum())
        for a, (ca, ja) in enumerate(zip(cols, jw, strict=True)):
            np.add.at(g, ca, np.einsum("nda,nd->na", ja, e))
            for b in range(a, len(cols)):
                block = np.einsum("nda,ndb->nab", ja, jw[b])
                terms.append((ca, cols[b], block))
                if b != a:
                    terms.append((cols[b], ca, np.swapaxes(block, 1, 2)))
    return terms, g, error


def accumulate(
    groups: Sequence[FactorGroup],
    layout: StateLayout,
    x_hat: np.ndarray,
    x_star: np.ndarray,
    *,
    local: bool,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Dense ``H``, ``g`` and the total error of the groups.

    Args:
        groups: stacked factors.
        layout: the states and their columns.
        x_hat: ``(n, 3)`` current estimates (residual point, and the increment's base point).
        x_star: ``(n, 3)`` Jacobian points.
        local: Jacobians for GTSAM's local increments (True) or in the global error state.
    """
    terms, g, error = _normal_blocks(groups, layout, x_hat, x_star, local)
    H = np.zeros((layout.size, layout.size))
    for rows, cols, block in terms:
        np.add.at(H, (rows[:, :, None], cols[:, None, :]), block)
    return H, g, error


def accumulate_sparse(
    groups: Sequence[FactorGroup],
    layout: StateLayout,
    x_hat: np.ndarray,
    x_star: np.ndarray,
    *,
    local: bool,
) -> tuple[scipy.sparse.csc_matrix, np.ndarray, float]:
    """As :func:`accumulate` with a sparse ``H`` (the batch reference over a whole run)."""
    terms, g, error = _normal_blocks(groups, layout, x_hat, x_star, local)
    if not terms:
        return scipy.sparse.csc_matrix((layout.size, layout.size)), g, error
    rows = np.concatenate([np.broadcast_to(r[:, :, None], b.shape).ravel() for r, _, b in terms])
    cols = np.concatenate([np.broadcast_to(c[:, None, :], b.shape).ravel() for _, c, b in terms])
    vals = np.concatenate([b.ravel() for _, _, b in terms])
    H = scipy.sparse.coo_matrix((vals, (rows, cols)), shape=(layout.size, layout.size)).tocsc()
    return H, g, error
