"""The window's nonlinear solve: Gauss-Newton or Levenberg-Marquardt on its normal equations.

Every iteration builds ``H``, ``g`` of the marginal prior and the active factors with
residuals at the current estimate ``x_hat`` and Jacobians at the policy's points ``x*``
(design page sections 2 and 5; :class:`~swf_gtsam.window.policies.LinearizationPolicy`),
solves ``H dx = -g`` by Cholesky (LM: ``(H + lambda I) dx = -g``), and retracts the local
increment onto the estimate (GTSAM's ``Pose2`` retraction, design page section 6).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import gtsam
import numpy as np

from swf_gtsam import value_types
from swf_gtsam.compiled import compiled
from swf_gtsam.errors import SolverError
from swf_gtsam.factors.base import PlanarFactor, key_name
from swf_gtsam.factors.kernels import errors_loop
from swf_gtsam.geometry import retract_rows, wrap_angle, wrap_angle_scalar
from swf_gtsam.window.config import SmootherConfig, Solver
from swf_gtsam.window.dense import cholesky_factor, factored_solve
from swf_gtsam.window.groups import FactorGroup, GroupCache, extend_groups, group_factors
from swf_gtsam.window.guard import RunawayWatch
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.linear_system import accumulate, whitened_errors
from swf_gtsam.window.map import back_substitute
from swf_gtsam.window.marginal_prior import MarginalPrior
from swf_gtsam.window.policies import LinearizationPolicy
from swf_gtsam.window.state import WindowState
from swf_gtsam.window.trial_kernel import damped_step

__all__ = [
    "UpdateResult",
    "Solved",
    "KeptRows",
    "optimize",
    "solve_groups",
    "predicted_decrease",
    "window_system",
    "window_error",
    "solve_step",
    "solve_damped",
    "limit_step_per_state",
    "cap_update_step",
    "update_change",
    "check_system",
    "check_touched",
    "check_window",
    "WindowTerms",
    "window_terms",
    "cholesky_or_raise",
    "key_of_column",
    "retract",
    "damped",
    "zero_delta",
]


@dataclass
class UpdateResult:
    """What one update did, with the accessors of ``gtsam.FixedLagSmootherResult``."""

    iterations: int = 0
    error: float = 0.0
    nonlinear_variables: int = 0
    intermediate_steps: int = 0
    marginalized_keys: tuple[int, ...] = ()
    held_out_keys: tuple[int, ...] = ()
    #: landmarks that left the window for the map in this update (ascending)
    map_entered_keys: tuple[int, ...] = ()
    #: map landmarks a factor of this update re-activated (ascending)
    reactivated_keys: tuple[int, ...] = ()
    #: per re-activated landmark: distance (m) from its current estimate to its prior estimate
    #: ``x_breve``, the Jacobian point PL and OC use for it (design page section 9)
    reactivated_prior_offsets: dict[int, float] = field(default_factory=dict)
    deleted_factor_indices: tuple[int, ...] = ()
    expired_pending_keys: tuple[int, ...] = ()
    marginal_factor_indices: tuple[int, ...] = ()
    #: landmarks the runaway guard took out of the window with their factors in this update
    #: (ascending; ``SmootherConfig.runaway_guard``, :mod:`swf_gtsam.window.guard`)
    dropped_keys: tuple[int, ...] = ()
    #: whether the solve met its tolerances (GTSAM's convergence test, a rejected LM step
    #: whose error change is below ``relative_error_tol * error``, or one of the stopping
    #: rules of :class:`~swf_gtsam.window.config.SmootherConfig`); False when it stopped at
    #: ``max_iterations``, at ``lambda_upper_bound`` or at a runaway
    converged: bool = False
    #: the stopping rule that ended the solve early: ``"predicted_decrease"``
    #: (``SmootherConfig.stop_on_predicted_decrease``), ``"model_agreement"``
    #: (``SmootherConfig.stop_on_model_agreement``), ``"max_update_step"`` (the update's change
    #: reached ``SmootherConfig.update_step_cap``; unconverged) or ``""`` (none)
    stop_rule: str = ""
    #: whether the solve was skipped (``SmootherConfig.skip_solve_for_odometry``,
    #: :mod:`swf_gtsam.window.odometry_shortcut`): the new pose composed from its odometry
    solve_skipped: bool = False
    #: LM's lambda where the solve ended: the next iteration's (after an accepted step the
    #: reduced one, after a rejected last trial that trial's); the start lambda for a skipped
    #: solve, 0 for Gauss-Newton (``SmootherConfig.carry_lambda`` starts the next update there)
    lambda_final: float = 0.0

    def getIterations(self) -> int:  # noqa: N802 - GTSAM's name
        """Gauss-Newton / LM iterations."""
        return self.iterations

    def getError(self) -> float:  # noqa: N802
        """Total error (active factors + marginal prior) at the new estimate."""
        return self.error

    def getNonlinearVariables(self) -> int:  # noqa: N802
        """Number of states in the solve."""
        return self.nonlinear_variables

    def getLinearVariables(self) -> int:  # noqa: N802
        """Always 0: every state is relinearized (GTSAM's meaning)."""
        return 0

    def getIntermediateSteps(self) -> int:  # noqa: N802
        """Linear solves, LM retries included."""
        return self.intermediate_steps

    def __repr__(self) -> str:
        """The fields, keys written the GTSAM way (``x0``, ``l12``)."""
        from swf_gtsam.keys import format_keys

        dropped = f", dropped_keys={format_keys(self.dropped_keys)}" if self.dropped_keys else ""
        return (
            f"UpdateResult(iterations={self.iterations}, error={self.error:.6g}, "
            f"nonlinear_variables={self.nonlinear_variables}, "
            f"intermediate_steps={self.intermediate_steps}, "
            f"marginalized_keys={format_keys(self.marginalized_keys)}, "
            f"held_out_keys={format_keys(self.held_out_keys)}{dropped})"
        )

    def getDeletedFactorIndices(self) -> list[int]:  # noqa: N802
        """Indices of the removed factors: ``factorsToRemove``, then those marginalized."""
        return list(self.deleted_factor_indices)

    def getKeysOfDeletedNodes(self) -> gtsam.KeySet:  # noqa: N802
        """The keys marginalized by this update (:attr:`marginalized_keys`)."""
        return gtsam.KeySet(list(self.marginalized_keys))

    def getExpiredPendingKeys(self) -> gtsam.KeySet:  # noqa: N802
        """Held-out landmarks (not yet in the solve) that left with the poses observing them."""
        return gtsam.KeySet(list(self.expired_pending_keys))

    def getMarginalFactorIndices(self) -> list[int]:  # noqa: N802
        """Position in ``getFactors()`` of the marginal prior this update made (none: [])."""
        return list(self.marginal_factor_indices)

    def print(self) -> None:  # noqa: A003 - GTSAM's name
        """Print the counts, as ``gtsam.FixedLagSmootherResult.print``."""
        print(
            f"Nr iterations: {self.iterations}\n"
            f"Nr intermediateSteps: {self.intermediate_steps}\n"
            f"Nr nonlinear variables: {self.nonlinear_variables}\n"
            f"Nr linear variables: 0\n"
            f"error: {self.error}\n"
            f"Nr keys of deleted nodes: {len(self.marginalized_keys)}\n"
            f"Nr expired pending keys: {len(self.expired_pending_keys)}"
        )


class Solved(NamedTuple):
    """The window as :func:`optimize` left it (same keys and factors)."""

    layout: StateLayout
    labels: np.ndarray | None
    x_hat: np.ndarray
    groups: list[FactorGroup]


@dataclass
class KeptRows:
    """The active factors after an update, as rows of that update's solve groups.

    ``rows`` pairs each group with a boolean mask of the factors that stayed; ``layout`` is
    the solve's layout the groups belong to. The next update groups its window from them
    without stacking those factors again (:func:`~swf_gtsam.window.groups.extend_groups`).
    ``x_hat``: the solve's final estimate stacked on ``layout`` (None: not known), which the
    window's covariance reads its states from.
    """

    rows: list[tuple[FactorGroup, np.ndarray]]
    layout: StateLayout
    x_hat: np.ndarray | None = None


class WindowTerms(NamedTuple):
    """What the window's system reads from the state besides the groups (fixed in a solve).

    ``chart``: the policy's increments (:meth:`LinearizationPolicy.window_chart`; None:
    GTSAM's local ones); ``prior``: the prior the window is solved with
    (:meth:`WindowState.solve_prior`). Neither changes while :func:`optimize` iterates (the
    estimate moves, the prior and the map do not), so it asks once.
    """

    chart: Any
    prior: MarginalPrior | None


def window_terms(policy: LinearizationPolicy, st: WindowState, layout: StateLayout) -> WindowTerms:
    """The :class:`WindowTerms` of ``st`` on ``layout`` (the prior with its anchor)."""
    return WindowTerms(policy.window_chart(st, layout), st.solve_prior())


def window_system(
    policy: LinearizationPolicy,
    st: WindowState,
    layout: StateLayout,
    groups: Sequence[FactorGroup],
    labels: np.ndarray | None,
    x_hat: np.ndarray,
    *,
    anchor: bool = True,
    terms: WindowTerms | None = None,
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
    """Window ``H``, ``g`` (local increments), error and the Jacobian points used.

    ``anchor=False`` adds the anchor-free prior instead of the prior (design page section 3).
    Map landmarks are eliminated from the prior (:meth:`WindowState.solve_prior`). A policy
    with its own increments (:meth:`LinearizationPolicy.window_chart`) builds the system in them.
    ``terms``: :func:`window_terms` of the same state and layout, if the caller has them.
    """
    if terms is None:
        terms = window_terms(policy, st, layout)
    chart = terms.chart
    if chart is not None:
        return chart.system(st, groups, x_hat, anchor=anchor)  # type: ignore[no-any-return]
    x_star = policy.jacobian_points(x_hat, terms.prior, layout, labels)
    groups = policy.at_absolute_points(groups, x_hat, terms.prior, layout)
    H, g, error = accumulate(groups, layout, x_hat, x_star, local=True)
    prior = terms.prior if anchor else st.solve_prior(anchor=False)
    if prior is not None:
        error += prior.add_to(
            H, g, layout, x_hat, local=True, chart_at_estimate=policy.prior_chart_at_estimate
        )
    return H, g, error, x_star


#: :func:`window_error`'s default: read the prior from the state.
_FROM_STATE: Any = object()


def window_error(
    st: WindowState,
    layout: StateLayout,
    groups: Sequence[FactorGroup],
    x_hat: np.ndarray,
    prior: MarginalPrior | None = _FROM_STATE,
) -> float:
    """Total error of the groups and the marginal prior at ``x_hat`` (no Jacobians).

    ``prior``: the state's :meth:`~WindowState.solve_prior`, if the caller has it.
    """
    error = 0.0
    for group in groups:
        kernel = group.kernel
        if kernel is not None and group.gaussian:
            # whitened_errors' compiled path, called directly; a degenerate geometry
            # (bad >= 0) goes through whitened_errors, which names it
            _, errors, bad = errors_loop(kernel[0])(
                kernel[1], group.node, group.sqrt_information, x_hat
            )
            if bad < 0:
                error += float(errors.sum())
                continue
        error += float(whitened_errors(group, x_hat).sum())
    if prior is _FROM_STATE:
        prior = st.solve_prior()
    if prior is not None and prior.keys:
        error += prior.cost_at(layout, x_hat)
    return error


def optimize(
    config: SmootherConfig,
    policy: LinearizationPolicy,
    st: WindowState,
    group_cache: GroupCache | None = None,
    kept: KeptRows | None = None,
    new: Sequence[PlanarFactor] = (),
    *,
    skip_solve: bool = False,
    added_pose: int | None = None,
    lambda_start: float | None = None,
) -> tuple[UpdateResult, Solved | None]:
    """Solve the window in place (estimates and ``delta`` of ``st``); also the solved window.

    ``kept``: the factors before this update's ``new`` ones, as rows of the last solve's
    groups; used to group the window without stacking them again when the solve's factors
    are exactly those followed by the new ones (no landmark left the held-out set).
    With LM a weakly anchored or gauge-free window is damped through as GTSAM's LM does
    (a failed damped solve raises lambda); a state that no factor and no prior touches
    raises ``SolverError`` naming it (:func:`check_touched`).
    After the solve the map landmarks are moved to the minimum of the prior given the window
    (:func:`~swf_gtsam.window.map.back_substitute`).
    With ``config.runaway_guard`` the accepted iterations are watched
    (:class:`~swf_gtsam.window.guard.RunawayWatch`); the solve stops at the first runaway and
    ``result.dropped_keys`` names the runaways (the caller takes them out and solves again).
    ``config.stop_on_predicted_decrease`` / ``config.stop_on_model_agreement`` end the solve
    by the model's predicted decrease (:func:`predicted_decrease`; ``result.stop_rule``).
    ``skip_solve``: the caller established that the estimate already is the window's solution
    (:mod:`~swf_gtsam.window.odometry_shortcut`); only the error is evaluated, the estimate,
    the map landmarks and ``delta`` (zero) are not solved for. ``added_pose``: with
    ``skip_solve`` and ``kept``, the update's new pose, the only state of the solve that
    ``kept.layout`` lacks: the layout and the stacked estimate are then read off ``kept``'s
    (:meth:`~WindowState.solve_layout_after`; bitwise :meth:`~WindowState.solve_layout` and
    its stack of the estimate: the last solve's ``x_hat`` is what it wrote to the estimate).
    ``lambda_start``: LM's first lambda if above ``config.lambda_initial``
    (``SmootherConfig.carry_lambda``); ``result.lambda_final`` is where the solve ended.
    ``config.update_step_cap`` (``max_update_step``, else the policy's cap: ``inv``'s 0.5)
    bounds the solve's total change from its start (:func:`cap_update_step`); the solve ends
    after the first accepted step it shortened.
    """
    after = None
    if skip_solve and kept is not None and added_pose is not None:
        after = st.solve_layout_after(kept.layout, added_pose)
    layout = st.solve_layout() if after is None else after[0]
    factors = st.solve_factors()
    result = UpdateResult(nonlinear_variables=len(layout.keys))
    if not layout.keys:
        return result, None
    groups = solve_groups(st, layout, factors, group_cache, kept, new)
    labels = policy.components(len(layout.keys), [g.node for g in groups])
    if after is None or kept is None or kept.x_hat is None:
        x_hat = layout.stack(st.estimate)
    else:
        x_hat = _stacked_after(layout, after[1], kept.x_hat, st.estimate, added_pose)
    is_lm = config.solver is Solver.LM
    max_iter = int(config.max_iterations)
    rel_tol = float(config.relative_error_tol)
    abs_tol = float(config.absolute_error_tol)
    lam_initial = float(config.lambda_initial) if is_lm else 0.0
    lam = lam_initial
    if is_lm and lambda_start is not None and lambda_start > lam:
        lam = float(lambda_start)
    if skip_solve:
        result.lambda_final = lam
        return _skipped(st, layout, groups, labels, x_hat, result)
    lam_factor = float(config.lambda_factor) if is_lm else 1.0
    lam_max = float(config.lambda_upper_bound) if is_lm else 0.0
    terms = window_terms(policy, st, layout)
    chart, prior = terms  # chart None: GTSAM's local increments
    H, g, error, _ = window_system(policy, st, layout, groups, labels, x_hat, terms=terms)
    watch = RunawayWatch(layout, groups, config.max_step) if config.runaway_guard else None
    if is_lm:
        # as GTSAM's LM, damping carries a weakly anchored or gauge-free window through; a
        # state that no factor and no prior touches is still named
        check_window(layout, H, g)
    neg_g = -g  # the right-hand side of every trial at this system
    dx = np.zeros(layout.size)
    x_base = x_start = x_hat
    cap = config.update_step_cap
    move = (lambda x, d: retract(layout, x, d)) if chart is None else chart.retract
    # the stopping rules need whether a limit acted on the step
    by_prediction = config.stop_on_predicted_decrease or config.stop_on_model_agreement
    for it in range(max_iter):
        result.iterations += 1
        rule = ""
        while True:
            result.intermediate_steps += 1
            try:
                full = solve_damped(layout, H, lam, g, neg_g) if is_lm else solve_step(layout, H, g)
            except SolverError:
                if not is_lm or lam >= lam_max:
                    raise
                lam *= lam_factor  # as GTSAM's LM: a failed damped solve raises lambda
                continue
            # the step limit (solve_step's, or the policy's chart's), applied here to see it act
            if config.max_step is None:
                dx = full
            elif chart is None:
                dx = limit_step_per_state(layout.offsets, full, config.max_step)[0]
            else:
                dx = chart.limit_step(x_hat, full, config.max_step)
            moved = None  # the capped step's retraction, if the cap was checked
            capped = False
            if cap is not None:
                dx, moved, capped = cap_update_step(layout, x_start, x_hat, dx, cap, move)
            limited = dx is not full
            x_base = x_hat
            predicted = predicted_decrease(H, g, dx) if by_prediction else 0.0
            if config.stop_on_predicted_decrease and predicted <= rel_tol * error:
                rule = "predicted_decrease"
                break
            x_new = moved if moved is not None else move(x_hat, dx)
            new_error = window_error(st, layout, groups, x_new, prior)
            if not math.isfinite(new_error):
                raise SolverError(f"error became non-finite after a step; {_worst_key(layout, dx)}")
            if not is_lm or new_error <= error or lam >= lam_max:
                break
            if abs(error - new_error) < rel_tol * error:
                # as GTSAM's LevenbergMarquardtOptimizer: a rejected step that changes the
                # error by less than relativeErrorTol * error ends the lambda search
                result.converged = True
                break
            lam *= lam_factor
        if rule:
            # the step is not taken: it would change the error by at most the tolerance
            result.converged, result.stop_rule = True, rule
            break
        if is_lm and new_error > error:
            break
        result.converged = False
        lam_used = lam
        if is_lm:
            lam = max(lam / lam_factor, 1e-12)
        x_hat = x_new
        if watch is not None:
            watch.observe(dx, x_hat)
            if watch.flagged.any():
                result.dropped_keys = watch.runaways()
                error = new_error
                break
        if capped:
            # the update's change reached max_update_step: the next update continues
            error = new_error
            result.stop_rule = "max_update_step"
            break
        decrease = error - new_error
        if (
            config.stop_on_model_agreement
            and not limited
            and lam_used <= lam_initial
            and abs(decrease - predicted) <= rel_tol * error
        ):
            error = new_error
            result.converged, result.stop_rule = True, "model_agreement"
            break
        # new_error is bitwise the error the system at x_hat would report (same residuals,
        # same sums), so convergence is decided before building a system that would go unused
        error = new_error
        converged = (
            np.max(np.abs(dx)) < 1e-10
            or abs(decrease) <= rel_tol * max(abs(error + decrease), 1e-300)
            or error <= abs_tol
        )
        if converged or it == max_iter - 1:
            result.converged = bool(converged)
            break
        H, g, error, _ = window_system(policy, st, layout, groups, labels, x_hat, terms=terms)
        neg_g = -g
    result.lambda_final = lam
    st.estimate.update(layout.unstack(x_hat))
    if chart is not None:
        dx = chart.local_step(x_base, dx)  # getDelta: GTSAM's local increments
    st.delta = layout.split(dx)
    eliminated = st.window_elimination()
    if eliminated is not None:
        dx_w = _prior_delta(eliminated.prior, layout, x_hat)
        st.estimate.update(back_substitute(eliminated, st.estimate, dx_w))
    result.error = error
    return result, Solved(layout, labels, x_hat, groups)


def _stacked_after(
    layout: StateLayout,
    rows: list[int],
    x_previous: np.ndarray,
    estimate: dict[int, np.ndarray],
    added: int | None,
) -> np.ndarray:
    """``layout.stack(estimate)`` from an earlier solve's stacked estimate ``x_previous``.

    ``rows``: per state its row in ``x_previous`` (-1: ``added``, read from ``estimate``).
    Bitwise the stack when the earlier solve's states still hold the estimates it stacked
    (:meth:`StateLayout.gather_rows` copies their rows, zeros beyond each state's width).
    """
    new_row = rows.index(-1)
    where = np.array(rows, dtype=np.int64)
    where[new_row] = 0  # a placeholder row, overwritten below
    out = layout.gather_rows(where, x_previous)
    value = estimate[added]  # type: ignore[index]
    out[new_row, : value.size] = value
    return out


def _prior_delta(prior: MarginalPrior, layout: StateLayout, x_hat: np.ndarray) -> np.ndarray | None:
    """``prior.delta(estimate)`` read from the solve's ``x_hat`` (:meth:`MarginalPrior.delta_in`).

    ``x_hat`` holds the same values as the estimate it was unstacked into, so the difference
    is the same; None when the layout lacks a state of the prior (the caller reads the
    estimate mapping).
    """
    try:
        return prior.delta_in(layout, x_hat)[1]
    except KeyError:
        return None


def solve_groups(
    st: WindowState,
    layout: StateLayout,
    factors: Sequence[PlanarFactor],
    group_cache: GroupCache | None,
    kept: KeptRows | None,
    new: Sequence[PlanarFactor],
) -> list[FactorGroup]:
    """The solve's factor groups: ``kept`` extended by ``new`` when they are the solve's factors.

    ``kept`` (the factors before this update, as rows of the last solve's groups) is used when
    the solve's factors are exactly those followed by the new ones (no landmark left the
    held-out set); otherwise the factors are grouped anew (:func:`group_factors`).
    """
    if kept is not None:
        new_solve = [f for f in new if st.held_out.isdisjoint(f.keys)]
        n_kept = sum(int(np.count_nonzero(rows)) for _, rows in kept.rows)
        if len(factors) == n_kept + len(new_solve) and factors[n_kept:] == new_solve:
            return extend_groups(kept.rows, new_solve, layout)
    return group_factors(factors, layout, group_cache)


def predicted_decrease(H: np.ndarray, g: np.ndarray, dx: np.ndarray) -> float:
    """The error decrease the window's quadratic model predicts for the step ``dx``.

    With the error ``e(x) = 1/2 sum |r|^2`` and ``g = J^T r``, ``H = J^T J`` (undamped) at the
    current estimate, ``e(x + dx) ~ e + g.dx + 1/2 dx.H.dx``, so the decrease is
    ``-g.dx - 1/2 dx.H.dx``: GTSAM's ``linearizedCostChange`` of
    ``LevenbergMarquardtOptimizer::tryLambda``, free once the step is solved (no error
    evaluation). Non-negative for an LM step ``-(H + lambda I)^-1 g`` up to rounding.
    """
    return float(-(g @ dx) - 0.5 * (dx @ (H @ dx)))


def _skipped(
    st: WindowState,
    layout: StateLayout,
    groups: list[FactorGroup],
    labels: np.ndarray | None,
    x_hat: np.ndarray,
    result: UpdateResult,
) -> tuple[UpdateResult, Solved]:
    """:func:`optimize`'s result when the estimate already is the solution (no solve).

    The error at ``x_hat``, no iteration, ``delta`` zero; the map landmarks stay where the
    last solve put them (the window did not move, and the fold that followed that solve keeps
    its stationary point: :mod:`~swf_gtsam.window.odometry_shortcut`).
    """
    result.error = window_error(st, layout, groups, x_hat, st.solve_prior())
    result.converged, result.solve_skipped = True, True
    st.delta = zero_delta(layout)
    return result, Solved(layout, labels, x_hat, groups)


def zero_delta(layout: StateLayout) -> dict[int, np.ndarray]:
    """``layout.split(np.zeros(layout.size))`` as read-only zero blocks shared per dimension.

    The same values (``delta`` is only read: :meth:`getDelta` copies it into a
    ``gtsam.VectorValues``, a checkpoint writes it), without one array per state.
    """
    return dict(zip(layout.keys, layout.zero_blocks, strict=True))


def check_system(layout: StateLayout, H: np.ndarray, g: np.ndarray) -> None:
    """``SolverError`` naming the first state whose rows of ``H`` or ``g`` are not finite."""
    if not (np.isfinite(H).all() and np.isfinite(g).all()):
        bad = np.flatnonzero(~np.isfinite(g) | ~np.all(np.isfinite(H), axis=1))
        raise _not_finite(layout, int(bad[0]))


def _not_finite(layout: StateLayout, row: int) -> SolverError:
    """The error of :func:`check_system` and :func:`check_window` for a non-finite row."""
    return SolverError(f"linear system is not finite at {key_of_column(layout, row)}")


def _unconstrained(layout: StateLayout, state: int) -> SolverError:
    """The error of :func:`check_touched` and :func:`check_window` for an untouched state."""
    return SolverError(
        f"indeterminate system: {key_of_column(layout, int(layout.offsets[state]))} "
        "is not constrained (no factor or prior touches it)"
    )


def check_window(layout: StateLayout, H: np.ndarray, g: np.ndarray) -> None:
    """:func:`check_system` then :func:`check_touched`, in one compiled pass over ``H``.

    The same errors, with the same messages, in the same order of precedence.
    """
    if not layout.keys:
        return
    bad, untouched = _faults(H, g, layout.offsets)
    if bad >= 0:
        raise _not_finite(layout, bad)
    if untouched >= 0:
        raise _unconstrained(layout, untouched)


@compiled
def _faults(H: np.ndarray, g: np.ndarray, offsets: np.ndarray) -> tuple[int, int]:
    """``(row, state)``: the first non-finite row of ``H`` or entry of ``g``, or a zero state.

    ``row``: the first row of ``H`` or entry of ``g`` that is not finite (-1: none); ``state``,
    when all are finite, the first state whose rows of ``H`` are all zero (-1: none).
    """
    n = H.shape[0]
    for i in range(n):
        if not np.isfinite(g[i]):
            return i, -1
        for j in range(n):
            if not np.isfinite(H[i, j]):
                return i, -1
    n_states = offsets.shape[0]
    for s in range(n_states):
        start = offsets[s]
        stop = offsets[s + 1] if s + 1 < n_states else n
        touched = False
        for i in range(start, stop):
            for j in range(n):
                if H[i, j] != 0.0:
                    touched = True
                    break
            if touched:
                break
        if not touched:
            return -1, s
    return -1, -1


def check_touched(layout: StateLayout, H: np.ndarray) -> None:
    """``SolverError`` naming the first state whose diagonal block of ``H`` is zero.

    Such a state is touched by no factor and no prior: even a damped solve leaves it where
    it was, and GTSAM's optimizers would not have it in their ordering.
    """
    if not layout.keys:
        return
    # per state: whether any of its rows of H is nonzero
    touched = np.logical_or.reduceat(np.any(H != 0.0, axis=1), layout.offsets)
    untouched = np.flatnonzero(~touched)
    if untouched.size:
        raise _unconstrained(layout, int(untouched[0]))


def cholesky_or_raise(layout: StateLayout, H: np.ndarray) -> np.ndarray:
    """Cholesky factor of a finite ``H``; ``SolverError`` naming an unconstrained state."""
    try:
        return cholesky_factor(H, check_finite=False)
    except (np.linalg.LinAlgError, ValueError) as exc:
        eig, vec = np.linalg.eigh(H)
        col = int(np.argmax(np.abs(vec[:, 0])))
        raise SolverError(
            f"indeterminate system (smallest eigenvalue {eig[0]:.3g}): "
            f"{key_of_column(layout, col)} is not constrained"
        ) from exc


def solve_step(
    layout: StateLayout, H: np.ndarray, g: np.ndarray, max_step: float | None = None
) -> np.ndarray:
    """The Gauss-Newton step ``H^-1 (-g)``, each state's block limited to ``max_step``.

    The limit is per state (:func:`limit_step_per_state`): a state whose step exceeds it is
    scaled down alone; every other state keeps its full step.

    ``H`` and ``g`` are checked for non-finite entries only when the solve fails: a
    non-finite ``H`` either fails the factorization or leaves a non-finite diagonal in the
    factor, a non-finite ``g`` gives a non-finite step; each then raises the named error of
    :func:`check_system`.
    """
    try:
        factor = cholesky_factor(H, check_finite=False)
    except (np.linalg.LinAlgError, ValueError):
        factor = None
    if factor is None or not np.isfinite(factor.diagonal()).all():
        check_system(layout, H, g)
        factor = cholesky_or_raise(layout, H)
    dx = factored_solve(factor, -g)
    if not np.isfinite(dx).all():
        check_system(layout, H, g)
        raise SolverError(f"step is not finite; {_worst_key(layout, dx)}")
    if max_step is not None:
        dx = limit_step_per_state(layout.offsets, dx, max_step)[0]
    return dx


def solve_damped(
    layout: StateLayout, H: np.ndarray, lam: float, g: np.ndarray, neg_g: np.ndarray
) -> np.ndarray:
    """``solve_step(layout, damped(H, lam), g)``: the LM step ``-(H + lam I)^-1 g``.

    ``neg_g`` is ``-g``. One compiled call builds the damped matrix in the column order
    ``dpotrf`` works in and runs ``dpotrf`` and ``dpotrs``
    (:func:`~swf_gtsam.window.trial_kernel.damped_step`), so the same factor and step as
    :func:`solve_step`'s result; when the factorization fails or the factor's diagonal or
    the step is not finite, :func:`solve_step` itself gives the result or raises its named
    error.
    """
    x, ok = damped_step(H, lam, neg_g)
    if ok:
        return x
    return solve_step(layout, damped(H, lam), g)


def limit_step_per_state(
    offsets: np.ndarray, dx: np.ndarray, max_step: float
) -> tuple[np.ndarray, np.ndarray]:
    """``dx`` with each state's block scaled by ``min(1, max_step / max_j |dx_state,j|)``.

    ``offsets`` are the first columns of the states (ascending, contiguous blocks). No entry
    of the result exceeds ``max_step`` (m for positions, rad for headings) and a state whose
    step is within the limit keeps it exactly, whatever another state's step (design page
    section 8's "no position moves more than 1 m per iteration", per state). Returns the
    limited step and which states were limited; ``dx`` itself when none was.
    """
    if not dx.size:
        return dx, np.zeros(0, dtype=bool)
    limited = np.zeros(offsets.size, dtype=bool)
    out = _limited_rows(dx, offsets, float(max_step), limited)
    return (out if limited.any() else dx), limited


@compiled
def _limited_rows(
    dx: np.ndarray, offsets: np.ndarray, max_step: float, limited: np.ndarray
) -> np.ndarray:
    """:func:`limit_step_per_state`'s scaled step, ``limited`` set in place (one pass).

    A state's block is multiplied by ``max_step / max_j |dx_j|`` when that maximum exceeds
    ``max_step`` (a NaN maximum as ``np.maximum`` gives it: not limited), else left as it is.
    """
    out = dx.copy()
    n = offsets.shape[0]
    for s in range(n):
        start = offsets[s]
        stop = offsets[s + 1] if s + 1 < n else dx.shape[0]
        worst = np.abs(dx[start])
        for j in range(start + 1, stop):
            a = np.abs(dx[j])
            if a > worst or np.isnan(a):
                worst = a
        if worst > max_step:
            limited[s] = True
            scale = max_step / worst
            for j in range(start, stop):
                out[j] = dx[j] * scale
    return out


def update_change(layout: StateLayout, x_from: np.ndarray, x_to: np.ndarray) -> np.ndarray:
    """The additive change ``x_to - x_from`` of the planar states, flat.

    Pose rows give ``(dx, dy, dtheta)`` (``dtheta`` wrapped to ``[-pi, pi)``), point rows
    ``(dx, dy)``; states of other kinds are left out. Positions in m, headings in rad.
    """
    poses, _, points, _ = layout.pose_point_columns
    d_pose = x_to[poses, :3] - x_from[poses, :3]
    d_pose[:, 2] = wrap_angle(d_pose[:, 2])
    return np.concatenate((d_pose.ravel(), (x_to[points, :2] - x_from[points, :2]).ravel()))


@compiled
def _largest_change(
    x_from: np.ndarray, x_to: np.ndarray, poses: np.ndarray, points: np.ndarray
) -> float:
    """``max |update_change(x_from, x_to)|`` (0 without states; NaN if an entry is NaN).

    The same differences and the same wrap (:func:`~swf_gtsam.geometry.wrap_angle_scalar`,
    bit for bit :func:`~swf_gtsam.geometry.wrap_angle`) in one compiled loop: the test every
    trial of a capped solve makes, without the change vector.
    """
    worst = 0.0
    for i in poses:
        for j in range(3):
            d = x_to[i, j] - x_from[i, j]
            if j == 2:
                d = wrap_angle_scalar(d)
            d = abs(d)
            if np.isnan(d):
                return np.nan
            worst = max(worst, d)
    for i in points:
        for j in range(2):
            d = abs(x_to[i, j] - x_from[i, j])
            if np.isnan(d):
                return np.nan
            worst = max(worst, d)
    return worst


def cap_update_step(
    layout: StateLayout,
    x_start: np.ndarray,
    x_hat: np.ndarray,
    dx: np.ndarray,
    cap: float,
    move: Any,
) -> tuple[np.ndarray, np.ndarray, bool]:
    """``(s dx, move(x_hat, s dx), s < 1)``: the step scaled to keep the update within ``cap``.

    ``x_start``: the estimate the update started from, ``x_hat`` the current one (within the
    cap), ``move(x, dx)`` the solve's retraction. With ``t = x_hat - x_start`` and
    ``d = move(x_hat, dx) - x_hat`` (additive, :func:`update_change`), ``s = 1`` if
    ``max |t + d| <= cap``; else the largest ``s`` with ``|t_j + s d_j| <= cap`` for every
    entry, ``s_j = (sign(d_j) cap - t_j) / d_j`` over the entries beyond it. The retraction is
    not linear in ``s`` (a heading step turns a pose's translation increment), so the scaled
    step is checked on ``move``'s result and ``s`` recomputed from the change it made, a few
    times; if that fails the step is zero. One ``s`` for the whole step: its direction (a
    descent direction of the model) is kept, unlike a per-state limit.
    """
    x_new = move(x_hat, dx)
    t = None  # the change so far, needed only once the step is over the cap
    s = 1.0
    poses, _, points, _ = layout.pose_point_columns
    for _ in range(8):
        if _largest_change(x_start, x_new, poses, points) <= cap:
            return (dx, x_new, False) if s == 1.0 else (s * dx, x_new, True)
        if s <= 0.0:
            break
        if t is None:
            t = update_change(layout, x_start, x_hat)
        d = update_change(layout, x_hat, x_new) / s  # the change per unit of s, at s
        over = np.abs(t + s * d) > cap
        if not over.any():  # a heading change wrapped differently: halve
            s *= 0.5
        else:
            bound = (np.copysign(cap, d[over]) - t[over]) / d[over]
            s = max(0.0, min(s * (1.0 - 1e-9), float(np.min(bound))))
        x_new = move(x_hat, s * dx)
    zero = np.zeros_like(dx)
    return zero, move(x_hat, zero), True


def key_of_column(layout: StateLayout, col: int) -> str:
    """``"key x3"``: the state a column of the layout belongs to."""
    i = int(np.searchsorted(layout.offsets, col, side="right") - 1)
    return f"key {key_name(layout.keys[i])}"


def _worst_key(layout: StateLayout, dx: np.ndarray) -> str:
    bad = np.where(np.isfinite(dx), np.abs(dx), np.inf)
    return f"largest step at {key_of_column(layout, int(np.argmax(bad)))}"


def retract(layout: StateLayout, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
    """The stacked states ``x`` moved by the local increment ``dx`` (GTSAM's retraction).

    Planar states by one compiled loop, the others (``Pose3``, ...) by GTSAM's ``retract``
    (:func:`swf_gtsam.value_types.retract`).
    """
    poses, pose_cols, points, point_cols = layout.pose_point_columns
    out = retract_rows(x, dx, poses, pose_cols, points, point_cols)
    for i in layout.generic_rows.tolist():
        kind = layout.kinds[i]
        cols = layout.columns(layout.keys[i])
        out[i, : kind.width] = value_types.retract(kind, x[i, : kind.width], dx[cols])
    return out


def damped(H: np.ndarray, lam: float) -> np.ndarray:
    """``H + lam I`` (Levenberg-Marquardt's damping, as GTSAM's without diagonal damping)."""
    out = H.copy()
    out.flat[:: H.shape[0] + 1] += lam
    return out
