"""The runaway guard (opt-in, ``SmootherConfig.runaway_guard``): a landmark must not drag a window.

A landmark *runs away* when the solve keeps pushing it in one direction and cannot bring its
measurements in: seen in issue 18 as a landmark that moved out along its ray by the step limit
in every iteration while the window's cost grew. :class:`RunawayWatch` watches the accepted
iterations of one update's solve; a landmark is a runaway when, for
:data:`RUNAWAY_ITERATIONS` consecutive iterations,

- its step hits the per-state step limit (``max_step``; :func:`~swf_gtsam.window.solver.
  limit_step_per_state`), or
- its whitened residuals fail the chi-square gate: ``r^T r`` summed over the factors on it
  (``2 x`` their errors; a robust factor's robust loss, which is at most its Gaussian one)
  exceeds the :data:`RESIDUAL_QUANTILE` quantile of a chi-square with as many degrees of freedom
  as those factors have residual rows. Under the noise model that sum at the true states is
  exactly such a chi-square; at the estimate, which fits the landmark's two coordinates and the
  poses, it is smaller, so the gate is conservative.

Why these numbers (chosen from the model, not tuned to a study): the step limit is a 1 m trust
region; a landmark admitted by the front end's 99% tests starts within a metre or so of its
estimate, so needing the full limit three iterations in a row (3 m and still going) is not a
correction but a drift. 0.999 is the usual gate for a consistency test run at every step of a
filter (one false alarm per thousand landmark-updates at most, fewer at the estimate); three
consecutive iterations make a landmark that the solve is already bringing in pass.

:func:`drop_landmarks` takes the runaways out of the window: their factors are removed, their
block is marginalized out of the marginal prior (a Schur complement of the prior alone: what
the prior knew about the other states is kept, no key of the dropped landmark is left behind),
and the key may come back later with a new value as a new track.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np
from scipy.stats import chi2

from swf_gtsam.factors.base import StateKind
from swf_gtsam.window.groups import FactorGroup
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.linear_system import whitened_errors
from swf_gtsam.window.marginal_prior import MarginalPrior, schur_complement
from swf_gtsam.window.state import WindowState

__all__ = [
    "RUNAWAY_ITERATIONS",
    "RESIDUAL_QUANTILE",
    "RunawayWatch",
    "landmark_chi_square",
    "drop_landmarks",
    "prior_without",
]

#: Consecutive iterations a test must fail before a landmark counts as a runaway (K).
RUNAWAY_ITERATIONS = 3
#: The chi-square gate on a landmark's whitened residuals.
RESIDUAL_QUANTILE = 0.999
#: A step entry within this relative distance of ``max_step`` was cut by the limit.
_AT_LIMIT = 1.0 - 1e-9


def landmark_chi_square(
    groups: Sequence[FactorGroup], n_states: int, x_hat: np.ndarray
) -> np.ndarray:
    """Per state of the layout: ``r^T r`` of the whitened residuals of the factors on its points.

    A factor's sum is counted once for every point it touches; poses get 0.
    """
    out = np.zeros(n_states)
    for group in groups:
        slots = [j for j, kind in enumerate(group.kinds) if kind is StateKind.POINT]
        if not slots:
            continue
        twice = 2.0 * whitened_errors(group, x_hat)
        for j in slots:
            np.add.at(out, group.node[:, j], twice)
    return out


class RunawayWatch:
    """The two runaway tests over the accepted iterations of one solve (module docstring)."""

    def __init__(
        self, layout: StateLayout, groups: Sequence[FactorGroup], max_step: float | None
    ) -> None:
        n = len(layout.keys)
        self.layout = layout
        self.groups = groups
        self.max_step = max_step
        self.is_point = np.array([k is StateKind.POINT for k in layout.kinds], dtype=bool)
        dof = np.zeros(n)
        for group in groups:
            rows = int(group.sqrt_information.shape[1])
            for j, kind in enumerate(group.kinds):
                if kind is StateKind.POINT:
                    np.add.at(dof, group.node[:, j], rows)
        self.gate = np.where(dof > 0, chi2.ppf(RESIDUAL_QUANTILE, np.maximum(dof, 1)), np.inf)
        self.at_limit = np.zeros(n, dtype=int)
        self.above_gate = np.zeros(n, dtype=int)
        self.flagged = np.zeros(n, dtype=bool)

    def observe(self, dx: np.ndarray, x_new: np.ndarray) -> None:
        """One accepted iteration: its (limited) step ``dx`` and the estimate it led to."""
        if self.max_step is not None and dx.size:
            worst = np.maximum.reduceat(np.abs(dx), self.layout.offsets)
            limited = worst >= self.max_step * _AT_LIMIT
        else:
            limited = np.zeros(len(self.layout.keys), dtype=bool)
        above = landmark_chi_square(self.groups, len(self.layout.keys), x_new) > self.gate
        self.at_limit = np.where(limited, self.at_limit + 1, 0)
        self.above_gate = np.where(above, self.above_gate + 1, 0)
        self.flagged |= self.is_point & (
            (self.at_limit >= RUNAWAY_ITERATIONS) | (self.above_gate >= RUNAWAY_ITERATIONS)
        )

    def runaways(self) -> tuple[int, ...]:
        """The landmarks that failed a test for :data:`RUNAWAY_ITERATIONS` iterations, ascending."""
        return tuple(sorted(self.layout.keys[i] for i in np.flatnonzero(self.flagged)))


def prior_without(prior: MarginalPrior | None, keys: Iterable[int]) -> MarginalPrior | None:
    """``prior`` with the states ``keys`` marginalized out of it (None if nothing is left).

    The Schur complement of the prior's own quadratic (same expansion point; the constant
    changes by ``-0.5 b_M^T A_MM^-1 b_M``); the other states keep their prior estimates.
    """
    if prior is None:
        return None
    drop = set(keys).intersection(prior.keys)
    if not drop:
        return prior
    cols = np.cumsum([0, *prior.dims])
    keep_cols: list[int] = []
    drop_cols: list[int] = []
    for i, key in enumerate(prior.keys):
        (drop_cols if key in drop else keep_cols).extend(range(cols[i], cols[i + 1]))
    kept = tuple(k for k in prior.keys if k not in drop)
    if not kept:
        return None
    A_p, b_p, dc = schur_complement(
        prior.information, prior.gradient, np.array(keep_cols), np.array(drop_cols)
    )
    return MarginalPrior(
        keys=kept,
        kinds=tuple(kind for k, kind in zip(prior.keys, prior.kinds, strict=True) if k not in drop),
        information=A_p,
        gradient=b_p,
        expansion_point={k: prior.expansion_point[k] for k in kept},
        prior_estimates={k: prior.prior_estimates[k] for k in kept if k in prior.prior_estimates},
        constant=prior.constant + dc,
    )


def drop_landmarks(st: WindowState, keys: Sequence[int]) -> list[int]:
    """Take the landmarks ``keys`` out of the window, in place; the removed factors' indices.

    Their factors go, their block is marginalized out of both priors (:func:`prior_without`)
    and they are recorded as having left (``st.marginalized``): a later value for the key
    re-admits the landmark as a new track, a factor without one is a ``MarginalizedKeyError``.
    """
    gone = set(keys)
    slots = [s for s, f in st.factors.items() if not gone.isdisjoint(f.keys)]
    for s in slots:
        del st.factors[s]
    st.prior = prior_without(st.prior, gone)
    st.prior_free = prior_without(st.prior_free, gone)
    for k in keys:
        st.leave(k)
    return slots
