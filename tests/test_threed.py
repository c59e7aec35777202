"""3D windows (issue 20 part 2): Pose3 / Point3 / Rot2 / Rot3 / SO3 / NavState / vector states.

The chart Jacobians of :mod:`swf_gtsam.value_types` against central differences; GTSAM's
factors on 3D values linearized through GTSAM in the world-frame error state; a Pose3 stream
against ``gtsam.BatchFixedLagSmoother`` with the same lag; the nullspace of the anchor-free
window (6 for PL, FEJ; what std gives); the refusals (OC, map, checkpoints).
"""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np
import pytest

from swf_gtsam import SlidingWindowSmoother, value_types
from swf_gtsam.errors import (
    CheckpointError,
    ConfigurationError,
    MarginalizedKeyError,
    ValueTypeError,
)
from swf_gtsam.factors.base import StateKind
from swf_gtsam.factors.gtsam_factor import GtsamFactor
from swf_gtsam.simulation.pose3 import pose3_stream
from swf_gtsam.window import policies
from swf_gtsam.window.marginal_prior import MarginalPrior

X, L = gtsam.symbol_shorthand.X, gtsam.symbol_shorthand.L
H = 1e-6


def _random_value(kind: StateKind, rng: np.random.Generator, scale: float = 1.0) -> np.ndarray:
    if kind is StateKind.POSE3:
        value: Any = gtsam.Pose3(
            gtsam.Rot3.Expmap(rng.normal(size=3) * scale), rng.normal(size=3) * 3
        )
    elif kind is StateKind.ROT3:
        value = gtsam.Rot3.Expmap(rng.normal(size=3) * scale)
    elif kind is StateKind.SO3:
        value = gtsam.SO3(gtsam.Rot3.Expmap(rng.normal(size=3) * scale).matrix())
    elif kind is StateKind.NAVSTATE:
        value = gtsam.NavState(
            gtsam.Rot3.Expmap(rng.normal(size=3) * scale),
            rng.normal(size=3) * 3,
            rng.normal(size=3),
        )
    elif kind is StateKind.ROT2:
        value = gtsam.Rot2(float(rng.uniform(-np.pi, np.pi)))
    elif kind is StateKind.POSE:
        x, y = rng.normal(size=2)
        value = gtsam.Pose2(float(x), float(y), float(rng.uniform(-np.pi, np.pi)))
    else:
        value = rng.normal(size=kind.dim)
    return value_types.from_gtsam_value(value, 1)[1]


def _retract_global(kind: StateKind, x: np.ndarray, e: np.ndarray) -> np.ndarray:
    """``x`` moved by the global error ``e`` (the definition, not the code under test)."""
    if kind in (StateKind.POSE3, StateKind.ROT3, StateKind.SO3, StateKind.NAVSTATE):
        R = gtsam.Rot3.Expmap(e[:3]).matrix() @ np.reshape(x[:9], (3, 3))
        return np.concatenate([R.ravel(), x[9 : kind.width] + e[3 : kind.dim]])
    return x + e


def _central(f: Any, dim: int) -> np.ndarray:
    return np.column_stack([(f(H * e) - f(-H * e)) / (2 * H) for e in np.eye(dim)])


KINDS_3D = [
    StateKind.POSE3, StateKind.POINT3, StateKind.ROT2, StateKind.ROT3, StateKind.SO3,
    StateKind.NAVSTATE, StateKind.VECTOR6,
]  # fmt: skip


@pytest.mark.parametrize("kind", [*KINDS_3D, StateKind.POSE])
@pytest.mark.parametrize("scale", [1e-7, 0.3, 2.5])
def test_global_D_local_is_the_derivative_of_gtsams_retract(kind: StateKind, scale: float) -> None:
    rng = np.random.default_rng(7)
    for _ in range(3):
        x = _random_value(kind, rng, scale)
        T = value_types.global_D_local(kind, x)
        numeric = _central(
            lambda v, x=x: value_types.chart_difference(kind, value_types.retract(kind, x, v), x),
            kind.dim,
        )
        np.testing.assert_allclose(T, numeric, atol=1e-8)


@pytest.mark.parametrize("kind", [*KINDS_3D, StateKind.POSE])
def test_global_D_local_rows_is_global_D_local_per_row(kind: StateKind) -> None:
    rng = np.random.default_rng(8)
    x = np.zeros((4, 15))  # the widest stored state (a NavState)
    for i in range(4):
        x[i, : kind.width] = _random_value(kind, rng)
    rows = value_types.global_D_local_rows(kind, x)
    for i in range(4):
        np.testing.assert_array_equal(rows[i], value_types.global_D_local(kind, x[i, : kind.width]))


@pytest.mark.parametrize("kind", KINDS_3D)
@pytest.mark.parametrize("scale", [1e-7, 0.4, 3.0])
def test_chart_difference_D_global_is_its_derivative(kind: StateKind, scale: float) -> None:
    """``J_l^-1`` on SO(3), checked against central differences (also near identity and pi)."""
    rng = np.random.default_rng(11)
    for _ in range(3):
        x_e = _random_value(kind, rng, 1.0)
        if kind in (StateKind.POSE3, StateKind.ROT3):
            # x = Exp(w) x_e with |w| = scale: the chart difference is w
            w = rng.normal(size=3)
            w *= scale / np.linalg.norm(w)
            x = _retract_global(kind, x_e, np.concatenate([w, rng.normal(size=3)])[: kind.dim])
        else:
            x = _random_value(kind, rng)
        D = value_types.chart_difference_D_global(kind, x, x_e)
        numeric = _central(
            lambda e, x=x, x_e=x_e: value_types.chart_difference(
                kind, _retract_global(kind, x, e), x_e
            ),
            kind.dim,
        )
        np.testing.assert_allclose(D, numeric, atol=1e-7)
        if kind in (StateKind.POSE3, StateKind.ROT3) and scale > 0.1:
            assert np.abs(D - np.eye(kind.dim)).max() > 0.05  # not the identity


def test_gtsam_factor_global_jacobians_on_pose3_and_point3() -> None:
    """``error_D_global`` of a 3D factor from GTSAM's ``linearize``, against the definition."""
    rng = np.random.default_rng(3)
    noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.1, 0.2, 0.3, 0.4, 0.5, 0.6]))
    measured = gtsam.Pose3(gtsam.Rot3.Expmap([0.3, -0.2, 0.5]), np.array([1.0, 0.5, -0.2]))
    factors = [
        (gtsam.BetweenFactorPose3(1, 2, measured, noise), (StateKind.POSE3, StateKind.POSE3)),
        (
            gtsam.RangeFactor3D(1, 3, 2.0, gtsam.noiseModel.Isotropic.Sigma(1, 0.1)),
            (StateKind.POSE3, StateKind.POINT3),
        ),
        (
            gtsam.BetweenFactorRot3(
                4, 5, gtsam.Rot3.Expmap([0.1, 0.2, 0.3]), gtsam.noiseModel.Isotropic.Sigma(3, 0.1)
            ),
            (StateKind.ROT3, StateKind.ROT3),
        ),  # fmt: skip
    ]
    for factor, kinds in factors:
        wrapped = GtsamFactor(factor)
        wrapped.bind(kinds)
        states = [_random_value(k, rng, 1.0) for k in kinds]
        jacobians = wrapped.jacobians_at(states)
        for j, kind in enumerate(kinds):

            def error(
                e: np.ndarray,
                j: int = j,
                kind: StateKind = kind,
                states: list[np.ndarray] = states,
                wrapped: GtsamFactor = wrapped,
            ) -> np.ndarray:
                moved = list(states)
                moved[j] = _retract_global(kind, states[j], e)
                return wrapped.residual_at(moved)

            np.testing.assert_allclose(jacobians[j], _central(error, kind.dim), atol=1e-6)


def test_gtsam_factor_chart_conversion_inverts_t() -> None:
    """``error_D_global(x) T(x)`` is GTSAM's own ``linearize`` at ``x``, exactly.

    For a factor whose GTSAM Jacobian is not the derivative of its error (GTSAM's
    ``BearingRangeFactor3D``: its ``Unit3`` Jacobian is approximate, 3e-4 off near the
    measurement and 3e-2 far from it, measured in GTSAM's own chart), the window takes GTSAM's
    Jacobian as it is; this checks only the change of chart.
    """
    rng = np.random.default_rng(4)
    factor = gtsam.BearingRangeFactor3D(
        1, 3, gtsam.Unit3(np.array([1.0, 0.2, 0.1])), 2.0, gtsam.noiseModel.Unit.Create(3)
    )
    wrapped = GtsamFactor(factor)
    kinds = (StateKind.POSE3, StateKind.POINT3)
    wrapped.bind(kinds)
    states = [_random_value(k, rng) for k in kinds]
    values = gtsam.Values()
    values.insert(1, value_types.to_gtsam(kinds[0], states[0]))
    values.insert(3, states[1])
    A = factor.linearize(values).jacobian()[0]
    pose_global, point_global = wrapped.jacobians_at(states)
    np.testing.assert_allclose(
        pose_global @ value_types.global_D_local(kinds[0], states[0]), A[:, :6], atol=1e-12
    )
    np.testing.assert_allclose(point_global, A[:, 6:], atol=1e-12)


@pytest.mark.parametrize("chart_at_estimate", [True, False])
def test_prior_on_pose3_gradient_and_hessian_in_local_increments(chart_at_estimate: bool) -> None:
    """The prior's ``M^T (b + A d)`` and ``M^T A M`` against differences of its cost.

    ``chart_at_estimate=True`` (std) is the exact Gauss-Newton system of the prior's cost in
    GTSAM's increments at ``x_hat`` (``M = D(x_hat) T(x_hat)``); ``False`` (PL) uses ``M = T``.
    """
    rng = np.random.default_rng(5)
    keys, kinds = (1, 2), (StateKind.POSE3, StateKind.ROT3)
    x_lin = {k: _random_value(kind, rng) for k, kind in zip(keys, kinds, strict=True)}
    x_hat = {
        k: _retract_global(kind, x_lin[k], rng.normal(size=kind.dim) * 0.4)
        for k, kind in zip(keys, kinds, strict=True)
    }
    root = rng.normal(size=(9, 9))
    prior = MarginalPrior(
        keys, kinds, root @ root.T, rng.normal(size=9), x_lin, dict(x_lin), constant=0.7
    )
    A, grad, cost = prior.linearize(x_hat, local=True, chart_at_estimate=chart_at_estimate)

    def moved(v: np.ndarray) -> dict[int, np.ndarray]:
        return {
            1: value_types.retract(StateKind.POSE3, x_hat[1], v[:6]),
            2: value_types.retract(StateKind.ROT3, x_hat[2], v[6:]),
        }

    d_of_v = _central(lambda v: prior.delta(moved(v)), 9)  # d delta / d v at x_hat
    d_hat = prior.delta(x_hat)
    assert cost == pytest.approx(
        0.7 + prior.gradient @ d_hat + 0.5 * d_hat @ prior.information @ d_hat
    )
    if chart_at_estimate:
        exact_grad = _central(lambda v: np.array([prior.linearize(moved(v), local=True)[2]]), 9)
        np.testing.assert_allclose(grad, exact_grad[0], rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(A, d_of_v.T @ prior.information @ d_of_v, rtol=1e-6, atol=1e-5)
    else:
        T = np.zeros((9, 9))
        T[:6, :6] = value_types.global_D_local(StateKind.POSE3, x_hat[1])
        T[6:, 6:] = value_types.global_D_local(StateKind.ROT3, x_hat[2])
        np.testing.assert_allclose(A, T.T @ prior.information @ T, atol=1e-12)
        np.testing.assert_allclose(grad, T.T @ (prior.gradient + prior.information @ d_hat))


def _gtsam_stamps(stamps: dict[int, float]) -> gtsam.FixedLagSmootherKeyTimestampMap:
    out = gtsam.FixedLagSmootherKeyTimestampMap()
    for k, t in stamps.items():
        out.insert((k, t))
    return out


def _largest_difference(ours: gtsam.Values, theirs: gtsam.Values) -> float:
    worst = 0.0
    for key in theirs.keys():
        try:
            a, b = ours.atPose3(key), theirs.atPose3(key)
            d = np.abs(gtsam.Pose3.Logmap(a.between(b))).max()
        except RuntimeError:
            d = np.abs(ours.atPoint3(key) - theirs.atPoint3(key)).max()
        worst = max(worst, float(d))
    return worst


def _against_batch_fixed_lag(
    policy: str, lag: float, **stream: Any
) -> tuple[list[float], list[bool]]:
    """Per step: largest difference to GTSAM's smoother, and whether ours has a prior yet."""
    data = pose3_stream(**stream)
    ours = SlidingWindowSmoother(lag, gtsam.LevenbergMarquardtParams(), linearization=policy)
    theirs = gtsam.BatchFixedLagSmoother(lag, gtsam.LevenbergMarquardtParams())
    diffs, marginalized = [], []
    for step in data.steps:
        ours.update(step.graph, step.values, step.timestamps)
        theirs.update(step.graph, step.values, _gtsam_stamps(step.timestamps))
        diffs.append(_largest_difference(ours.calculateEstimate(), theirs.calculateEstimate()))
        marginalized.append(ours.marginal_prior() is not None)
    return diffs, marginalized


def test_pose3_stream_matches_batch_fixed_lag_smoother() -> None:
    """Pose3 chain + loop closures + Point3 landmarks, every factor through GTSAM.

    Before any marginalization both solve the same problem with the same LM: equal to 1e-8
    (measured 1.8e-15). After it, GTSAM keeps the separator's linearization point (PL-like) in
    its local chart, ours re-linearizes (std) or keeps first estimates (PL) in the world-frame
    chart. Measured, largest / median difference after marginalization over 25 steps (rad or
    m; seed 0, lag 5.5): std 2.6e-3 / 5.7e-4, PL 1.2e-4 / 3.9e-5 (lag 3.5: std 4.5e-3 / 2.7e-3,
    PL 1.9e-3 / 8.4e-4): PL is the closer one, as on the planar stream. OC (translations
    constrained as the planar positions, rotations at the estimate): 1.1e-4 / 4.5e-5 (lag 3.5:
    2.0e-3 / 9.6e-4), as close as PL.
    """
    results = {}
    for policy in ("std", "pl", "oc"):
        diffs, marginalized = _against_batch_fixed_lag(policy, 5.5, n_steps=25, n_landmarks=8)
        before = [d for d, m in zip(diffs, marginalized, strict=True) if not m]
        after = [d for d, m in zip(diffs, marginalized, strict=True) if m]
        assert len(before) >= 5 and len(after) >= 10
        assert max(before) < 1e-8
        results[policy] = np.array(after)
    assert results["std"].max() < 1e-2
    assert results["pl"].max() < 5e-4
    assert results["oc"].max() < 5e-4
    assert np.median(results["pl"]) < np.median(results["std"])
    assert np.median(results["oc"]) < np.median(results["std"])


def _nullities(policy: str, exact_pl_chart: bool = False) -> list[int]:
    data = pose3_stream(40, seed=3, anchor=False, n_landmarks=6, odometry_sigmas=(0.05,) * 6)
    smoother = SlidingWindowSmoother(
        5.5, gtsam.LevenbergMarquardtParams(), linearization=policy, anchor_free_prior=True
    )
    out = []
    old = policies.PriorLinearizationPolicy.prior_chart_at_estimate
    policies.PriorLinearizationPolicy.prior_chart_at_estimate = exact_pl_chart
    try:
        for step in data.steps:
            smoother.update(step.graph, step.values, step.timestamps)
            if smoother.marginal_prior() is not None:
                out.append(smoother.nullspace_dimension(anchor=False))
    finally:
        policies.PriorLinearizationPolicy.prior_chart_at_estimate = old
    return out


def test_nullspace_of_the_relative_only_3d_window() -> None:
    """Anchor-free window Hessian of a relative-only Pose3 graph after marginalizations.

    The unobservable directions are a global SE(3) motion: ``dtheta_i = w``,
    ``dt_i = w x t_i + v`` in the world-frame error state. PL (FEJ, the prior's chart
    derivative at its expansion point) keeps all 6 at every step. std keeps the 3 translations
    only (``t_i`` differs between the prior's point and the active terms' point), and so does PL
    with the exact chart derivative ``J_l^-1`` at the estimate: it turns each state's rotation
    direction by its own chart difference. At the first checked step the prior was just built
    at the estimate every term uses, so all three have 6 there. OC keeps all 6 as PL: its
    translations keep every edge's prior-estimate difference (the nullspace depends on the
    translations only), its rotations sit at the estimate (``w`` is the same on every one).
    """
    pl = _nullities("pl")
    oc = _nullities("oc")
    std = _nullities("std")
    pl_exact = _nullities("pl", exact_pl_chart=True)
    assert len(pl) >= 30
    assert pl == [6] * len(pl)
    assert oc == [6] * len(oc)
    assert std == [6] + [3] * (len(std) - 1)
    assert pl_exact == [6] + [3] * (len(pl_exact) - 1)


def test_marginals_of_get_factors_equal_marginal_covariance_for_std_in_3d() -> None:
    """The exported prior (chart derivative included) gives GTSAM's Marginals our covariance."""
    data = pose3_stream(15, n_landmarks=6)
    smoother = SlidingWindowSmoother(4.5, gtsam.LevenbergMarquardtParams(), linearization="std")
    for step in data.steps:
        smoother.update(step.graph, step.values, step.timestamps)
    assert smoother.marginal_prior() is not None
    marginals = gtsam.Marginals(smoother.getFactors(), smoother.calculateEstimate())
    for key in smoother.active_keys():
        ours = smoother.marginalCovariance(key)
        theirs = marginals.marginalCovariance(key)
        assert np.abs(ours - theirs).max() <= 1e-9 * np.abs(theirs).max()


def test_other_value_types_match_batch_fixed_lag_smoother() -> None:
    """Rot2, Rot3, Point3 and a vector through their GTSAM factors, before marginalization."""
    rng = np.random.default_rng(2)
    R, T, P, V = (gtsam.symbol_shorthand.R, gtsam.symbol_shorthand.T, gtsam.symbol_shorthand.P,
                  gtsam.symbol_shorthand.V)  # fmt: skip
    iso = gtsam.noiseModel.Isotropic.Sigma
    params = gtsam.LevenbergMarquardtParams()  # converged, so that the two LMs agree
    params.setRelativeErrorTol(1e-14)
    params.setAbsoluteErrorTol(0.0)
    params.setMaxIterations(50)
    ours = SlidingWindowSmoother(100.0, params, linearization="pl")
    theirs = gtsam.BatchFixedLagSmoother(100.0, params)
    for i in range(6):
        g, v, stamps = gtsam.NonlinearFactorGraph(), gtsam.Values(), {}
        rot3 = gtsam.Rot3.Expmap(rng.normal(size=3) * 0.2)
        if i == 0:
            g.add(gtsam.PriorFactorRot2(R(0), gtsam.Rot2(0.1), iso(1, 0.1)))
            g.add(gtsam.PriorFactorRot3(T(0), gtsam.Rot3(), iso(3, 0.1)))
            g.add(gtsam.PriorFactorPoint3(P(0), np.zeros(3), iso(3, 0.1)))
            g.add(gtsam.PriorFactorVector(V(0), np.zeros(4), iso(4, 0.1)))
        else:
            g.add(
                gtsam.BetweenFactorRot2(
                    R(i - 1), R(i), gtsam.Rot2(0.5 + rng.normal() * 0.1), iso(1, 0.1)
                )
            )
            g.add(gtsam.BetweenFactorRot3(T(i - 1), T(i), rot3, iso(3, 0.1)))
            g.add(gtsam.BetweenFactorPoint3(P(i - 1), P(i), rng.normal(size=3), iso(3, 0.1)))
            g.add(gtsam.BetweenFactorVector(V(i - 1), V(i), rng.normal(size=4), iso(4, 0.1)))
        v.insert(R(i), gtsam.Rot2(0.5 * i + 0.3))
        v.insert(T(i), gtsam.Rot3.Expmap(rng.normal(size=3)))
        v.insert(P(i), rng.normal(size=3))
        v.insert(V(i), rng.normal(size=4))
        for key in (R(i), T(i), P(i), V(i)):
            stamps[key] = float(i)
        ours.update(g, v, stamps)
        theirs.update(g, v, _gtsam_stamps(stamps))
    a, b = ours.calculateEstimate(), theirs.calculateEstimate()
    for i in range(6):
        assert abs(a.atRot2(R(i)).between(b.atRot2(R(i))).theta()) < 1e-8
        assert np.abs(gtsam.Rot3.Logmap(a.atRot3(T(i)).between(b.atRot3(T(i))))).max() < 1e-8
        np.testing.assert_allclose(a.atPoint3(P(i)), b.atPoint3(P(i)), atol=1e-8)
        np.testing.assert_allclose(a.atVector(V(i)), b.atVector(V(i)), atol=1e-8)
    assert ours.state.kinds[V(0)] is StateKind.VECTOR4
    assert isinstance(ours.calculateEstimateRot3(T(2)), gtsam.Rot3)
    with pytest.raises(ValueTypeError, match="rot3, not a pose3"):
        ours.calculateEstimatePose3(T(2))


def test_so3_and_navstate_chains_match_batch_fixed_lag_smoother_through_marginalization() -> None:
    """``SO3`` and ``NavState`` chains (between factors, a prior on the first), lag 2.5 over 8
    steps: PL (FEJ) and OC against ``gtsam.BatchFixedLagSmoother`` after every update, to 1e-6.

    Both smoothers marginalize the same states; without landmarks the separator priors of the
    two agree to first order (the Pose3 stream's PL stays within 2e-9 of GTSAM's), so any
    error in the NavState / SO3 chart, its global error state or the fold shows here.
    The NavState factors are absolute for OC (:func:`~swf_gtsam.factors.gtsam_factor.
    classify_relative`): OC gives PL's points for them.
    """
    S, N = gtsam.symbol_shorthand.S, gtsam.symbol_shorthand.N
    iso = gtsam.noiseModel.Isotropic.Sigma
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-14)
    params.setAbsoluteErrorTol(0.0)
    params.setMaxIterations(50)
    for linearization in ("pl", "oc"):
        rng = np.random.default_rng(4)
        ours = SlidingWindowSmoother(2.5, params, linearization=linearization)
        theirs = gtsam.BatchFixedLagSmoother(2.5, params)
        truth_s = gtsam.SO3(gtsam.Rot3.Ypr(0.1, 0.2, -0.1).matrix())
        truth_n = gtsam.NavState(gtsam.Rot3.Ypr(0.3, 0.0, 0.1), np.zeros(3), np.array([1.0, 0, 0]))
        for i in range(8):
            g, v, stamps = gtsam.NonlinearFactorGraph(), gtsam.Values(), {}
            if i == 0:
                g.add(gtsam.PriorFactorSO3(S(0), truth_s, iso(3, 0.05)))
                g.add(gtsam.PriorFactorNavState(N(0), truth_n, iso(9, 0.05)))
            else:
                step_s = gtsam.SO3(gtsam.Rot3.Expmap(rng.normal(size=3) * 0.2).matrix())
                step_n = gtsam.NavState(
                    gtsam.Rot3.Expmap(rng.normal(size=3) * 0.2),
                    rng.normal(size=3),
                    rng.normal(size=3),
                )
                g.add(gtsam.BetweenFactorSO3(S(i - 1), S(i), step_s, iso(3, 0.1)))
                g.add(gtsam.BetweenFactorNavState(N(i - 1), N(i), step_n, iso(9, 0.1)))
                truth_s, truth_n = truth_s.compose(step_s), truth_n.compose(step_n)
            v.insert(S(i), truth_s.retract(rng.normal(size=3) * 0.1))
            v.insert(N(i), truth_n.retract(rng.normal(size=9) * 0.1))
            stamps[S(i)] = stamps[N(i)] = float(i)
            ours.update(g, v, stamps)
            theirs.update(g, v, _gtsam_stamps(stamps))
            a, b = ours.calculateEstimate(), theirs.calculateEstimate()
            assert sorted(a.keys()) == sorted(b.keys())
            assert b.localCoordinates(a).norm() < 1e-6, (linearization, i)
        assert not a.exists(S(0)) and not a.exists(N(4))  # both chains were marginalized
        assert isinstance(ours.calculateEstimateNavState(N(7)), gtsam.NavState)
        assert isinstance(ours.calculateEstimateSO3(S(7)), gtsam.SO3)
        with pytest.raises(ValueTypeError, match="navstate, not a so3"):
            ours.calculateEstimateSO3(N(7))


def test_rotations_vectors_doubles_and_biases_leave_by_their_timestamps() -> None:
    """States that are neither poses nor landmarks leave when their timestamps expire, as in
    ``gtsam.BatchFixedLagSmoother`` (before, they were never marginalized: the window grew).

    Rot2, Rot3, 4-vector, double and bias chains, lag 2.5 over 7 steps, PL: the same keys as
    GTSAM's smoother after every update and the same estimates to 1e-6.
    """
    R, T, V, D, B = (gtsam.symbol_shorthand.R, gtsam.symbol_shorthand.T, gtsam.symbol_shorthand.V,
                     gtsam.symbol_shorthand.D, gtsam.symbol_shorthand.B)  # fmt: skip
    iso = gtsam.noiseModel.Isotropic.Sigma
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-14)
    params.setAbsoluteErrorTol(0.0)
    params.setMaxIterations(50)
    rng = np.random.default_rng(6)
    ours = SlidingWindowSmoother(2.5, params, linearization="pl")
    theirs = gtsam.BatchFixedLagSmoother(2.5, params)
    zero_bias = gtsam.imuBias.ConstantBias()
    for i in range(7):
        g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
        if i == 0:
            g.add(gtsam.PriorFactorRot2(R(0), gtsam.Rot2(0.1), iso(1, 0.1)))
            g.add(gtsam.PriorFactorRot3(T(0), gtsam.Rot3(), iso(3, 0.1)))
            g.add(gtsam.PriorFactorVector(V(0), np.zeros(4), iso(4, 0.1)))
            g.add(gtsam.PriorFactorDouble(D(0), 0.0, iso(1, 0.1)))
            g.add(gtsam.PriorFactorConstantBias(B(0), zero_bias, iso(6, 0.1)))
        else:
            g.add(gtsam.BetweenFactorRot2(R(i - 1), R(i), gtsam.Rot2(0.3), iso(1, 0.1)))
            g.add(
                gtsam.BetweenFactorRot3(
                    T(i - 1), T(i), gtsam.Rot3.Expmap(rng.normal(size=3) * 0.2), iso(3, 0.1)
                )
            )
            g.add(gtsam.BetweenFactorVector(V(i - 1), V(i), rng.normal(size=4), iso(4, 0.1)))
            g.add(gtsam.BetweenFactorDouble(D(i - 1), D(i), float(rng.normal()), iso(1, 0.1)))
            g.add(gtsam.BetweenFactorConstantBias(B(i - 1), B(i), zero_bias, iso(6, 0.1)))
        v.insert(R(i), gtsam.Rot2(0.3 * i + 0.05))
        v.insert(T(i), gtsam.Rot3.Expmap(rng.normal(size=3)))
        v.insert(V(i), rng.normal(size=4))
        v.insert(D(i), float(rng.normal()))
        v.insert(B(i), gtsam.imuBias.ConstantBias(rng.normal(size=3), rng.normal(size=3)))
        stamps = {key: float(i) for key in (R(i), T(i), V(i), D(i), B(i))}
        ours.update(g, v, stamps)
        theirs.update(g, v, _gtsam_stamps(stamps))
        a, b = ours.calculateEstimate(), theirs.calculateEstimate()
        assert sorted(a.keys()) == sorted(b.keys()), i
        assert b.localCoordinates(a).norm() < 1e-6, i
    assert len(a.keys()) == 5 * 3  # three steps of each chain are left


def test_double_and_bias_estimates_have_gtsams_accessors() -> None:
    """``calculateEstimateDouble`` / ``calculateEstimateConstantBias``, as GTSAM's smoother has."""
    B, D = gtsam.symbol_shorthand.B, gtsam.symbol_shorthand.D
    bias = gtsam.imuBias.ConstantBias(np.array([0.1, 0.2, 0.3]), np.array([0.01, 0.02, 0.03]))
    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    g.add(gtsam.PriorFactorConstantBias(B(0), bias, gtsam.noiseModel.Isotropic.Sigma(6, 0.1)))
    g.add(gtsam.PriorFactorDouble(D(0), 2.5, gtsam.noiseModel.Isotropic.Sigma(1, 0.1)))
    v.insert(B(0), gtsam.imuBias.ConstantBias())
    v.insert(D(0), 1.0)
    ours = SlidingWindowSmoother(10.0, linearization="std")
    ours.update(g, v, {B(0): 0.0, D(0): 0.0})
    estimate = ours.calculateEstimate()
    assert isinstance(ours.calculateEstimateDouble(D(0)), float)
    assert ours.calculateEstimateDouble(D(0)) == estimate.atDouble(D(0))
    assert abs(ours.calculateEstimateDouble(D(0)) - 2.5) < 1e-5  # moved from 1.0 to the prior
    got = ours.calculateEstimateConstantBias(B(0))
    assert isinstance(got, gtsam.imuBias.ConstantBias)
    np.testing.assert_array_equal(got.vector(), estimate.atConstantBias(B(0)).vector())
    np.testing.assert_allclose(got.vector(), bias.vector(), atol=1e-5)


def _first_step() -> Any:
    return pose3_stream(3).steps[0]


def test_inv_refuses_a_pose3_value_and_nothing_changes() -> None:
    smoother = SlidingWindowSmoother(5.0, linearization="inv")
    step = _first_step()
    with pytest.raises(
        ConfigurationError, match=r"x0: a pose3 value needs linearization 'std', 'pl' .FEJ. or 'oc'"
    ):
        smoother.update(step.graph, step.values, step.timestamps)
    assert smoother.active_keys() == [] and smoother.factor_indices() == []


def test_map_refuses_a_pose3_value() -> None:
    smoother = SlidingWindowSmoother(5.0, linearization="pl", map_size=None)
    step = _first_step()
    with pytest.raises(ConfigurationError, match="map_size=0"):
        smoother.update(step.graph, step.values, step.timestamps)
    assert smoother.active_keys() == []


def test_a_checkpoint_of_a_3d_window_is_refused(tmp_path: Any) -> None:
    smoother = SlidingWindowSmoother(5.0, linearization="std")
    step = _first_step()
    smoother.update(step.graph, step.values, step.timestamps)
    with pytest.raises(CheckpointError, match="x0: a pose3 state cannot be saved"):
        smoother.save(tmp_path / "w.npz")
    assert not (tmp_path / "w.npz").exists()


def test_a_factor_on_a_marginalized_pose3_names_that_key() -> None:
    """The known keys' kinds are bound first, so admission names the marginalized key."""
    data = pose3_stream(6)
    smoother = SlidingWindowSmoother(3.5, linearization="pl")
    for step in data.steps:
        smoother.update(step.graph, step.values, step.timestamps)
    assert smoother.is_marginalized(X(0))
    late = gtsam.NonlinearFactorGraph()
    late.add(gtsam.BetweenFactorPose3(X(5), X(0), gtsam.Pose3(), gtsam.noiseModel.Unit.Create(6)))
    before = smoother.calculateEstimate()
    with pytest.raises(MarginalizedKeyError, match="key x0 was marginalized"):
        smoother.update(late)
    assert smoother.calculateEstimate().equals(before, 0.0)


def test_a_point3_seen_by_one_bearing_is_held_out_until_a_second() -> None:
    """A Point3 with one ``BearingFactor3D`` (rank 2) waits; a second bearing admits it."""
    smoother = SlidingWindowSmoother(10.0, linearization="pl")
    pose_noise = gtsam.noiseModel.Isotropic.Sigma(6, 0.01)
    bearing_noise = gtsam.noiseModel.Isotropic.Sigma(2, 0.01)
    p0, p1 = gtsam.Pose3(), gtsam.Pose3(gtsam.Rot3(), np.array([1.0, 0.0, 0.0]))
    point = np.array([3.0, 2.0, 1.0])
    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    g.add(gtsam.PriorFactorPose3(X(0), p0, pose_noise))
    g.add(gtsam.BearingFactor3D(X(0), L(0), p0.bearing(point), bearing_noise))
    v.insert(X(0), p0)
    v.insert(L(0), point + 0.3)
    assert smoother.update(g, v, {X(0): 0.0, L(0): 0.0}).held_out_keys == (L(0),)
    np.testing.assert_array_equal(smoother.calculateEstimatePoint3(L(0)), point + 0.3)
    g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
    g.add(gtsam.BetweenFactorPose3(X(0), X(1), p0.between(p1), pose_noise))
    g.add(gtsam.BearingFactor3D(X(1), L(0), p1.bearing(point), bearing_noise))
    v.insert(X(1), p1)
    assert smoother.update(g, v, {X(1): 1.0}).held_out_keys == ()
    np.testing.assert_allclose(smoother.calculateEstimatePoint3(L(0)), point, atol=1e-6)
