"""The generic linearization backend: any factor group linearized by GTSAM.

:data:`GTSAM` answers the questions of :mod:`swf_gtsam.window.backends` (``errors``,
``blocks``) for any group by handing each factor to GTSAM: a
:class:`~swf_gtsam.factors.gtsam_factor.GtsamFactor` (a factor the package has no kernel for)
as it is, one of the package's own factors through its ``CustomFactor`` (:meth:`as_gtsam`).
Residuals at ``x_hat``, Jacobians from ``linearize`` at ``x*`` in GTSAM's chart at ``x*``,
converted into the global error state (design page section 6) and then, like every backend's,
to the increment at ``x_hat``; whitening and robust weights at ``x_hat`` are the window's.

The window routes groups of :class:`GtsamFactor` here by itself (they have no kernels, and the
reference backend's ``evaluate`` of that type is this linearization); the package's own types
stay on the compiled kernels. For those types the two backends agree to 1e-9
(``tests/test_gtsam_backend.py``), which checks the chart conversion against analytic Jacobians.
"""

from __future__ import annotations

import dataclasses
import weakref
from collections.abc import Mapping

import numpy as np

from swf_gtsam.factors.base import PlanarFactor
from swf_gtsam.factors.gtsam_factor import PINNED_POINTS, GtsamFactor
from swf_gtsam.window.backends import REFERENCE, GroupBlocks
from swf_gtsam.window.groups import FactorGroup
from swf_gtsam.window.layout import StateLayout

__all__ = ["GtsamBackend", "GTSAM", "is_absolute", "pin_points", "pin_points_by_key"]


def is_absolute(group: FactorGroup) -> bool:
    """A group of :class:`GtsamFactor` s classified absolute (``relative`` False)."""
    return group.cls is GtsamFactor and getattr(group.factors[0], "relative", None) is False


def pin_points(group: FactorGroup, x_star: np.ndarray) -> FactorGroup:
    """``group`` evaluating its Jacobians at its rows of ``x_star`` (its layout's stack).

    The points ride in the stacked parameters (:data:`PINNED_POINTS`), so row subsets and
    regrouping carry them; :meth:`GtsamFactor.evaluate` uses them instead of the window's.
    """
    rows = [x_star[group.node[:, j], : kind.width] for j, kind in enumerate(group.kinds)]
    return _pinned(group, rows)


def pin_points_by_key(group: FactorGroup, points: Mapping[int, np.ndarray]) -> FactorGroup:
    """:func:`pin_points` from points by key (any layout)."""
    rows = [
        np.array([points[k][: kind.width] for k in group.keys[:, j].tolist()]).reshape(
            len(group.factors), kind.width
        )
        for j, kind in enumerate(group.kinds)
    ]
    return _pinned(group, rows)


def _pinned(group: FactorGroup, rows: list[np.ndarray]) -> FactorGroup:
    params = dict(group.params)
    for j, x in enumerate(rows):
        params[f"{PINNED_POINTS}{j}"] = np.ascontiguousarray(x, dtype=float)
    return dataclasses.replace(
        group, params=params, _scatter=group._scatter, _columns=group._columns
    )


class GtsamBackend:
    """Every group through GTSAM's ``linearize`` (see the module docstring)."""

    def __init__(self) -> None:
        # a package factor -> its GtsamFactor (kept as long as the factor lives)
        self._wrapped: weakref.WeakKeyDictionary[PlanarFactor, GtsamFactor] = (
            weakref.WeakKeyDictionary()
        )

    def _through_gtsam(self, f: PlanarFactor) -> GtsamFactor:
        if isinstance(f, GtsamFactor):
            return f
        wrapped = self._wrapped.get(f)
        if wrapped is None:
            wrapped = GtsamFactor(f.as_gtsam())
            wrapped.bind(f.state_kinds)
            self._wrapped[f] = wrapped
        return wrapped

    def group_of(self, group: FactorGroup) -> FactorGroup:
        """``group`` with its factors handed to GTSAM (same rows, keys and noise)."""
        wrapped = [self._through_gtsam(f) for f in group.factors]
        handles = np.array([[float(w.handle)] for w in wrapped])
        pinned = {k: v for k, v in group.params.items() if k.startswith(PINNED_POINTS)}
        return dataclasses.replace(
            group,
            cls=GtsamFactor,
            factors=list(wrapped),
            params={"handle": handles, **pinned},
            kernel=None,
            sig=None,
            _scatter={},
            _columns={},
        )

    def errors(self, group: FactorGroup, x_hat: np.ndarray) -> np.ndarray:
        """Per-factor errors ``(N,)`` at ``x_hat``."""
        return REFERENCE.errors(self.group_of(group), x_hat)

    def blocks(
        self,
        group: FactorGroup,
        layout: StateLayout,
        x_hat: np.ndarray,
        x_star: np.ndarray,
        local: bool,
    ) -> GroupBlocks:
        """The per-factor ``J^T e`` and ``J^T J`` (residuals at ``x_hat``, ``J`` at ``x*``)."""
        return REFERENCE.blocks(self.group_of(group), layout, x_hat, x_star, local)


#: The GTSAM backend.
GTSAM = GtsamBackend()
