"""The drop-in gaps of issue 20: what a ``gtsam.BatchFixedLagSmoother`` user relies on.

``getFactors()`` carries the marginal prior, the default constructor, landmarks without
timestamps under a lag, the ``FixedLagSmootherResult`` accessors, and LM on a weakly anchored
or gauge-free window.
"""

from __future__ import annotations

import io
from contextlib import redirect_stdout
from typing import Any

import gtsam
import numpy as np
import pytest

from swf_gtsam.errors import ConfigurationError, SolverError
from swf_gtsam.factors import BearingFactor, BearingRangeFactor, OdometryFactor, PriorFactor
from swf_gtsam.window import SlidingWindowSmoother, SmootherConfig
from tests._streams import Driver, L, X, make_smoother, small_stream

ODO = [0.05, 0.05, 0.02]
BR = [0.05, 0.1]


def _run(policy: str, n: int = 40, seed: int = 3, **kw: Any) -> SlidingWindowSmoother:
    d = Driver(small_stream(n, seed=seed), make_smoother(policy, **kw))
    d.run()
    assert d.smoother.marginal_prior() is not None  # something was marginalized
    return d.smoother


def _solved_keys(sm: SlidingWindowSmoother) -> list[int]:
    return [k for k in sm.active_keys() if k not in sm.held_out_keys()]


# ----------------------------------------------------------------------------- getFactors


def test_marginals_of_get_factors_are_the_marginal_covariances_for_std() -> None:
    sm = _run("std")
    graph, est = sm.getFactors(), sm.calculateEstimate()
    last = graph.at(graph.size() - 1)
    assert isinstance(last, gtsam.LinearContainerFactor)
    assert graph.size() == len(sm.factor_indices()) + 1
    assert set(last.keys()) == set(sm.marginal_prior().keys)
    marginals = gtsam.Marginals(graph, est)
    for key in _solved_keys(sm):
        ref = marginals.marginalCovariance(key)
        np.testing.assert_allclose(
            sm.marginalCovariance(key), ref, rtol=0, atol=1e-9 * np.abs(ref).max()
        )
    # its error is the prior's cost at the estimate: the graph's error is the window's
    prior_cost = sm.marginal_prior().linearize(sm.state.estimate, local=True)[2]
    assert last.error(est) == pytest.approx(prior_cost, rel=1e-12)
    active = sum(sm.state.factors[s].error(est) for s in sm.factor_indices())
    assert graph.error(est) == pytest.approx(active + prior_cost, rel=1e-12)


@pytest.mark.parametrize("policy", ["std", "pl", "oc"])
def test_the_container_is_the_windows_prior_at_the_estimate(policy: str) -> None:
    """For every policy the container's Hessian and gradient at the estimate are the prior's
    in GTSAM's local chart (``T^T A_p T``, ``T^T grad``); only the active factors' Jacobian
    points differ from std."""
    sm = _run(policy)
    prior = sm.marginal_prior()
    A, grad, _ = prior.linearize(sm.state.estimate, local=True)
    container = sm.getFactors().at(sm.getFactors().size() - 1)
    lin = gtsam.GaussianFactorGraph()
    lin.push_back(container.linearize(sm.calculateEstimate()))
    ordering = gtsam.Ordering()
    for key in prior.keys:
        ordering.push_back(key)
    H, eta = lin.hessian(ordering)
    np.testing.assert_allclose(H, A, rtol=0, atol=1e-12 * np.abs(A).max())
    np.testing.assert_allclose(eta, -grad, rtol=0, atol=1e-12 * np.abs(A).max())


def test_get_factors_without_a_prior_has_no_container() -> None:
    sm = SlidingWindowSmoother(None, max_poses=50)
    sm.update([PriorFactor(X(0), [0, 0, 0], [0.1] * 3)], {X(0): gtsam.Pose2()})
    graph = sm.getFactors()
    assert graph.size() == 1
    assert not isinstance(graph.at(0), gtsam.LinearContainerFactor)


# ----------------------------------------------------------------------------- constructor


def test_default_constructor_is_gtsams() -> None:
    ours, theirs = SlidingWindowSmoother(), gtsam.BatchFixedLagSmoother()
    assert ours.smootherLag() == theirs.smootherLag() == 0.0
    assert isinstance(ours.params(), gtsam.LevenbergMarquardtParams)
    assert ours.params().getMaxIterations() == theirs.params().getMaxIterations()
    with pytest.raises(ConfigurationError, match="lag, max_poses"):
        SmootherConfig()  # the config still wants a window; only the facade defaults to lag 0
    # lag 0: everything older than the newest pose leaves, as in GTSAM
    noise = gtsam.noiseModel.Diagonal.Sigmas(ODO)
    for k in range(4):
        graph = gtsam.NonlinearFactorGraph()
        if k == 0:
            graph.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(), noise))
        else:
            graph.add(gtsam.BetweenFactorPose2(X(k - 1), X(k), gtsam.Pose2(1, 0, 0), noise))
        values = gtsam.Values()
        values.insert(X(k), gtsam.Pose2(k, 0, 0))
        stamps = gtsam.FixedLagSmootherKeyTimestampMap()
        stamps.insert((X(k), float(k)))
        ours.update(graph, values, {X(k): float(k)})
        theirs.update(graph, values, stamps)
        assert sorted(ours.calculateEstimate().keys()) == sorted(theirs.calculateEstimate().keys())
    np.testing.assert_allclose(
        ours.calculateEstimateVector(X(3)),
        [theirs.calculateEstimatePose2(X(3)).x(), 0.0, 0.0],
        atol=1e-9,
    )


# ----------------------------------------------------------------------------- timestamps


def test_landmarks_without_timestamps_stay_under_a_lag_as_in_gtsam() -> None:
    """GTSAM marginalizes no key without a timestamp: a landmark given none outlives the
    poses that saw it (held by the prior alone), in ours as in GTSAM's smoother; the key sets
    agree after every update."""
    lag = 2.5
    ours = SlidingWindowSmoother(lag, linearization="std")
    theirs = gtsam.BatchFixedLagSmoother(lag)
    odo = gtsam.noiseModel.Diagonal.Sigmas(ODO)
    br = gtsam.noiseModel.Diagonal.Sigmas(BR)
    landmarks = {0: np.array([2.0, 3.0]), 1: np.array([5.0, -2.0])}
    for k in range(8):
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        pose = gtsam.Pose2(float(k), 0.0, 0.0)
        if k == 0:
            graph.add(gtsam.PriorFactorPose2(X(0), pose, odo))
        else:
            graph.add(gtsam.BetweenFactorPose2(X(k - 1), X(k), gtsam.Pose2(1, 0, 0), odo))
        values.insert(X(k), pose)
        for i, p in landmarks.items():
            if (i == 0 and k <= 3) or (i == 1 and 2 <= k <= 6):
                d = p - [k, 0.0]
                z = gtsam.BearingRange2D(gtsam.Rot2(np.arctan2(d[1], d[0])), float(np.hypot(*d)))
                graph.add(gtsam.BearingRangeFactor2D(X(k), L(i), z.bearing(), z.range(), br))
                if k == (0 if i == 0 else 2):
                    values.insert(L(i), p + 0.1)
        stamps = gtsam.FixedLagSmootherKeyTimestampMap()
        stamps.insert((X(k), float(k)))
        ours.update(graph, values, {X(k): float(k)})  # no landmark timestamps
        theirs.update(graph, values, stamps)
        assert sorted(ours.calculateEstimate().keys()) == sorted(theirs.calculateEstimate().keys())
    assert ours.is_marginalized(X(0)) and not ours.is_marginalized(L(0))
    assert L(0) in ours.marginal_prior().keys  # held only by the prior now
    assert not any(L(0) in ours.state.factors[s].keys for s in ours.factor_indices())


# ----------------------------------------------------------------------------- UpdateResult


def _chain(
    sm: SlidingWindowSmoother, k: int, extra: list[Any] | None = None, values: Any = None
) -> Any:
    vals = {X(k): gtsam.Pose2(float(k), 0.0, 0.0)} | (values or {})
    factors = [OdometryFactor(X(k - 1), X(k), [1.0, 0.0, 0.0], ODO)] + (extra or [])
    return sm.update(factors, vals, {X(k): float(k)})


def test_update_result_accessors() -> None:
    sm = SlidingWindowSmoother(None, max_poses=3)
    r = sm.update([PriorFactor(X(0), [0, 0, 0], [1e-2] * 3)], {X(0): gtsam.Pose2()}, {X(0): 0.0})
    assert r.getDeletedFactorIndices() == [] and r.getMarginalFactorIndices() == []
    assert r.getKeysOfDeletedNodes().size() == 0 and r.getExpiredPendingKeys().size() == 0
    _chain(sm, 1)
    # one bearing to a new landmark from x2: it is held out (pending) ...
    r = _chain(sm, 2, [BearingFactor(X(2), L(7), 0.5, [0.05])], {L(7): np.array([3.0, 1.0])})
    assert r.held_out_keys == (L(7),)
    slots = sm.factor_indices()  # [0 prior, 1 odo, 2 odo, 3 bearing]
    assert slots == [0, 1, 2, 3]
    # ... remove odometry x1-x2 (index 2) and add another: x0 leaves with prior and odo 0-1
    r = sm.update(
        [
            OdometryFactor(X(1), X(2), [1.0, 0.0, 0.0], ODO),
            OdometryFactor(X(2), X(3), [1, 0, 0], ODO),
        ],
        {X(3): gtsam.Pose2(3, 0, 0)},
        {X(3): 3.0},
        factorsToRemove=[2],
    )
    assert r.marginalized_keys == (X(0),)
    assert r.getDeletedFactorIndices() == [2, 0, 1]
    assert list(r.getKeysOfDeletedNodes()) == [X(0)]
    graph = sm.getFactors()
    (pos,) = r.getMarginalFactorIndices()
    assert pos == graph.size() - 1 and isinstance(graph.at(pos), gtsam.LinearContainerFactor)
    assert r.getExpiredPendingKeys().size() == 0
    # two more poses: x2 leaves, and the still-pending landmark L(7) with it
    _chain(sm, 4)
    r = _chain(sm, 5)
    assert X(2) in r.marginalized_keys and L(7) in r.marginalized_keys
    assert list(r.getExpiredPendingKeys()) == [L(7)]
    assert 3 in r.getDeletedFactorIndices()  # the bearing left with them
    buf = io.StringIO()
    with redirect_stdout(buf):
        r.print()
    text = buf.getvalue()
    assert f"Nr iterations: {r.getIterations()}" in text
    assert f"Nr keys of deleted nodes: {len(r.marginalized_keys)}" in text
    assert "Nr expired pending keys: 1" in text


# ----------------------------------------------------------------------------- LM damping


def _gauge_free_graph(n: int = 8) -> tuple[list[Any], dict[int, Any]]:
    """Odometry and bearing-range only (no absolute factor): the window has nullity 3."""
    landmarks = {i: np.array([1.5 * i, 3.0 - i % 2 * 6.0]) for i in range(n // 2 + 2)}
    factors: list[Any] = []
    values: dict[int, Any] = {}
    rng = np.random.default_rng(5)
    for k in range(n):
        values[X(k)] = gtsam.Pose2(
            k + 0.05 * rng.normal(), 0.05 * rng.normal(), 0.02 * rng.normal()
        )
        if k:
            factors.append(OdometryFactor(X(k - 1), X(k), [1.0, 0.0, 0.0], ODO))
        for i in (k // 2, k // 2 + 1):
            d = landmarks[i] - [k, 0.0]
            z = [np.arctan2(d[1], d[0]) + 0.01 * rng.normal(), np.hypot(*d) + 0.02 * rng.normal()]
            factors.append(BearingRangeFactor(X(k), L(i), z, BR))
            values.setdefault(L(i), landmarks[i] + 0.2)
    return factors, values


@pytest.mark.parametrize("policy", ["std", "pl", "oc"])
@pytest.mark.parametrize("anchor", [None, 1e5])
def test_lm_damps_a_weakly_anchored_or_gauge_free_window_as_gtsam(
    policy: str, anchor: float | None
) -> None:
    """GTSAM's LM solves these (damping); so does ours, to GTSAM's own minimum."""
    factors, values = _gauge_free_graph()
    if anchor is not None:
        factors.insert(0, PriorFactor(X(0), [0.0, 0.0, 0.0], [anchor] * 3))
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-12)
    params.setAbsoluteErrorTol(1e-14)
    params.setMaxIterations(100)
    sm = SlidingWindowSmoother(None, params, max_poses=50, linearization=policy)
    result = sm.update(factors, values)  # the undamped window is singular: no SolverError
    assert sm.held_out_keys() == []
    graph = sm.getFactors()
    initial = gtsam.Values()
    for key, v in values.items():
        initial.insert(key, v)
    ref = gtsam.LevenbergMarquardtOptimizer(graph, initial, params).optimize()
    assert result.getError() == pytest.approx(graph.error(ref), rel=1e-6, abs=1e-9)
    # gauge-invariant quantities agree: relative poses and landmarks in the first pose's frame
    est = sm.calculateEstimate()
    frame_ours, frame_ref = est.atPose2(X(0)), ref.atPose2(X(0))
    for key in values:
        if key == X(0):
            continue
        if isinstance(values[key], gtsam.Pose2):
            a = frame_ours.between(est.atPose2(key))
            b = frame_ref.between(ref.atPose2(key))
            np.testing.assert_allclose(b.localCoordinates(a), 0.0, atol=1e-5)
        else:
            a = frame_ours.transformTo(est.atPoint2(key))
            b = frame_ref.transformTo(ref.atPoint2(key))
            np.testing.assert_allclose(a, b, atol=1e-5)


def test_lm_still_names_an_untouched_state_and_holds_out_an_unfixed_landmark() -> None:
    factors, values = _gauge_free_graph()
    sm = SlidingWindowSmoother(None, max_poses=50)
    sm.update(factors, values)
    # a new landmark seen by one bearing: held out, not damped into the solve
    r = sm.update([BearingFactor(X(7), L(40), 0.3, [0.05])], {L(40): np.array([9.0, 1.0])})
    assert r.held_out_keys == (L(40),)
    # a pose that nothing touches: named, nothing changed
    before = sm.calculateEstimate()
    with pytest.raises(SolverError, match=r"x8 is not constrained"):
        sm.update(None, {X(8): gtsam.Pose2(8, 0, 0)})
    assert sm.calculateEstimate().equals(before, 0.0)
    with pytest.raises(SolverError, match="indeterminate"):
        SlidingWindowSmoother(None, gtsam.GaussNewtonParams(), max_poses=50).update(
            factors, values
        )  # Gauss-Newton, as GTSAM's, does not damp
