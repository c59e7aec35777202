"""Drop-in API of gtsam.BatchFixedLagSmoother, covariances, re-observation."""

from __future__ import annotations

import copy
import io
from contextlib import redirect_stdout

import gtsam
import numpy as np
import pytest
from _streams import Driver, L, X, make_smoother, small_stream

from swf_gtsam.errors import MarginalizedKeyError
from swf_gtsam.factors import BearingRangeFactor, OdometryFactor, PriorFactor
from swf_gtsam.window import SlidingWindowSmoother


def test_fixed_lag_smoother_example() -> None:
    """GTSAM's test_FixedLagSmootherExample with our class swapped in (tolerance 1e-4)."""
    lag = 2.0
    smoother_batch = SlidingWindowSmoother(lag)
    new_factors = gtsam.NonlinearFactorGraph()
    new_values = gtsam.Values()
    new_timestamps = {}
    prior_mean = gtsam.Pose2(0, 0, 0)
    prior_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.3, 0.3, 0.1]))
    X1 = 0
    new_factors.push_back(gtsam.PriorFactorPose2(X1, prior_mean, prior_noise))
    new_values.insert(X1, prior_mean)
    new_timestamps[X1] = 0.0
    delta_time = 0.25
    time = 0.25
    i = 0
    ground_truth = [
        gtsam.Pose2(0.99582398, 0.02346882, 0.03),
        gtsam.Pose2(1.49335993, 0.04640298, 0.045),
        gtsam.Pose2(1.99049591, 0.07679732, 0.06),
        gtsam.Pose2(2.48712007, 0.11464500, 0.075),
        gtsam.Pose2(2.98312067, 0.15993750, 0.09),
        gtsam.Pose2(3.47838610, 0.21266464, 0.105),
        gtsam.Pose2(3.97280494, 0.27281455, 0.12),
        gtsam.Pose2(4.46626594, 0.34037370, 0.135),
        gtsam.Pose2(4.95865808, 0.41532689, 0.15),
        gtsam.Pose2(5.44987057, 0.49765724, 0.165),
        gtsam.Pose2(5.93979289, 0.58734625, 0.18),
    ]
    while time <= 3.0:
        previous_key = int(1000 * (time - delta_time))
        current_key = int(1000 * time)
        new_timestamps[current_key] = time
        new_values.insert(current_key, gtsam.Pose2(time * 2, 0, 0))
        new_factors.push_back(
            gtsam.BetweenFactorPose2(
                previous_key,
                current_key,
                gtsam.Pose2(0.61, -0.08, 0.02),
                gtsam.noiseModel.Diagonal.Sigmas(np.array([0.1, 0.1, 0.05])),
            )
        )
        new_factors.push_back(
            gtsam.BetweenFactorPose2(
                previous_key,
                current_key,
                gtsam.Pose2(0.47, 0.03, 0.01),
                gtsam.noiseModel.Diagonal.Sigmas(np.array([0.05, 0.05, 0.05])),
            )
        )
        if time >= 0.50:
            smoother_batch.update(new_factors, new_values, new_timestamps)
            estimate = smoother_batch.calculateEstimatePose2(current_key)
            assert estimate.equals(ground_truth[i], 1e-4)
            i += 1
            new_timestamps.clear()
            new_values.clear()
            new_factors.resize(0)
        time += delta_time
    assert i == len(ground_truth)


def _landmark_problem(n: int = 12) -> list[tuple[gtsam.NonlinearFactorGraph, gtsam.Values, dict]]:
    """Per step: GTSAM factors (BetweenFactorPose2, BearingRangeFactor2D), values, stamps."""
    rng = np.random.default_rng(0)
    lms = {i: np.array([2.0 * i, 3.0 * (-1) ** i]) for i in range(n // 2 + 3)}
    odo_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.02, 0.02, 0.01]))
    br_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.01, 0.05]))
    truth = [gtsam.Pose2(1.0 * k, 0.0, 0.02 * k) for k in range(n)]
    steps = []
    seen: set[int] = set()
    for k in range(n):
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        stamps = {X(k): float(k)}
        if k == 0:
            graph.push_back(gtsam.PriorFactorPose2(X(0), truth[0], odo_noise))
        else:
            odo = truth[k - 1].between(truth[k])
            noisy = gtsam.Pose2(
                odo.x() + 0.01 * rng.normal(), odo.y() + 0.01 * rng.normal(), odo.theta()
            )
            graph.push_back(gtsam.BetweenFactorPose2(X(k - 1), X(k), noisy, odo_noise))
        values.insert(X(k), gtsam.Pose2(truth[k].x() + 0.05, truth[k].y() - 0.05, truth[k].theta()))
        for i, p in lms.items():
            rel = truth[k].transformTo(p)
            if np.linalg.norm(rel) < 5.0:
                bearing = gtsam.Rot2(np.arctan2(rel[1], rel[0]) + 0.005 * rng.normal())
                graph.push_back(
                    gtsam.BearingRangeFactor2D(X(k), L(i), bearing, np.linalg.norm(rel), br_noise)
                )
                stamps[L(i)] = float(k)  # refreshed on every observation
                if L(i) not in seen:
                    seen.add(L(i))
                    values.insert(L(i), p + 0.1)
        steps.append((graph, values, stamps))
    return steps


def test_matches_gtsam_batch_fixed_lag_smoother_with_landmarks() -> None:
    lag = 3.0
    ours = SlidingWindowSmoother(lag, gtsam.GaussNewtonParams(), linearization="std")
    theirs = gtsam.BatchFixedLagSmoother(lag)
    for graph, values, stamps in _landmark_problem():
        ts = gtsam.FixedLagSmootherKeyTimestampMap()
        for k, t in stamps.items():
            ts.insert((k, t))
        theirs.update(graph, values, ts)
        ours.update(graph, values, ts)
        est = theirs.calculateEstimate()
        # landmarks: GTSAM refreshes their timestamps on every observation only if given; both
        # use the same timestamps, so the same keys are active
        ours_keys = set(ours.calculateEstimate().keys())
        assert ours_keys == set(est.keys())
        for key in est.keys():
            ref = est.atPose2(key) if chr(gtsam.Symbol(key).chr()) == "x" else None
            if ref is not None:
                np.testing.assert_allclose(
                    ours.calculateEstimateVector(key), [ref.x(), ref.y(), ref.theta()], atol=1e-4
                )
            else:
                np.testing.assert_allclose(
                    ours.calculateEstimatePoint2(key), est.atPoint2(key), atol=1e-4
                )


def test_accessors() -> None:
    smoother = SlidingWindowSmoother(10.0, gtsam.LevenbergMarquardtParams(), max_poses=50)
    steps = _landmark_problem(6)
    for graph, values, stamps in steps:
        result = smoother.update(graph, values, stamps)
        assert result.getIterations() >= 1 and np.isfinite(result.getError())
    est = smoother.calculateEstimate()
    lin = smoother.getLinearizationPoint()
    assert est.equals(lin, 1e-12)
    keys = list(est.keys())
    assert smoother.active_keys() == sorted(keys)
    assert set(smoother.timestamps()) == set(keys)
    assert smoother.timestamps()[X(5)] == 5.0
    ordering = smoother.getOrdering()
    assert sorted(ordering.at(i) for i in range(ordering.size())) == sorted(keys)
    delta = smoother.getDelta()
    assert all(delta.exists(k) for k in keys)
    assert np.max(np.abs(delta.at(X(5)))) < 1e-3
    assert smoother.smootherLag() == 10.0
    smoother.setSmootherLag(2.5)
    assert smoother.smootherLag() == 2.5
    sub = smoother.calculateEstimate([X(1), L(0)])
    assert sub.size() == 2
    assert isinstance(smoother.calculateEstimatePose2(X(1)), gtsam.Pose2)
    assert smoother.calculateEstimatePoint2(L(0)).shape == (2,)
    assert smoother.calculateEstimateVector(X(1)).shape == (3,)
    assert isinstance(smoother.params(), gtsam.LevenbergMarquardtParams)
    assert smoother.getFactors().size() == sum(g.size() for g, _, _ in steps)
    buf = io.StringIO()
    with redirect_stdout(buf):
        smoother.print("w: ")
    assert "w: " in buf.getvalue() and "poses" in buf.getvalue()
    import copy

    other = copy.deepcopy(smoother)
    assert smoother.equals(other) and other.equals(smoother)
    other.update(None, None, {X(5): 5.0})  # the same update on both: still equal
    smoother.update(None, None, {X(5): 5.0})
    assert smoother.equals(other, 1e-12)
    other.update(None, gtsam.Values(), {X(5): 5.0})
    state = other.state.copy()
    state.estimate[X(5)] = state.estimate[X(5)] + 1e-3
    moved = SlidingWindowSmoother.from_state(other.config, state)
    assert not other.equals(moved, 1e-6) and other.equals(moved, 1e-2)
    assert not smoother.equals(SlidingWindowSmoother(10.0, max_poses=50))


def test_marginal_covariance_equals_gtsam_marginals() -> None:
    smoother = SlidingWindowSmoother(100.0, max_poses=100)
    for graph, values, stamps in _landmark_problem(8):
        smoother.update(graph, values, stamps)
    graph = smoother.getFactors()  # our factors as CustomFactors: same model
    marginals = gtsam.Marginals(graph, smoother.calculateEstimate())
    for key in smoother.calculateEstimate().keys():
        ref = marginals.marginalCovariance(key)
        np.testing.assert_allclose(
            smoother.marginalCovariance(key), ref, atol=1e-8 * np.abs(ref).max() + 1e-14
        )


def test_marginal_covariances_are_the_single_key_blocks() -> None:
    stream = small_stream(40, seed=2)
    d = Driver(stream, make_smoother("oc"))
    d.run()
    sm = d.smoother
    keys = [k for k in sm.active_keys() if k not in sm.held_out_keys()]
    picked = [keys[-1], keys[0], keys[len(keys) // 2]]
    joint = copy.deepcopy(sm).marginal_covariances(picked)  # no whole inverse cached yet
    assert list(joint) == picked
    for key in picked:
        # the same blocks of H^-1, from fewer right-hand sides (bitwise equal with this BLAS;
        # a BLAS whose kernels depend on the number of columns may differ in the last bit)
        ref = sm.marginalCovariance(key)
        np.testing.assert_allclose(joint[key], ref, rtol=1e-12, atol=1e-15 * np.abs(ref).max())
        assert np.array_equal(joint[key], joint[key].T)
    assert sm.marginal_covariances([]) == {}
    with pytest.raises(MarginalizedKeyError):
        sm.marginal_covariances([picked[0], next(iter(sm.state.marginalized))])


def test_reobservation_readmits_landmark_as_new_track() -> None:
    stream = small_stream(60, seed=1)
    d = Driver(stream, make_smoother("oc"))
    d.run()
    sm = d.smoother
    gone = [k for r in d.results for k in r.marginalized_keys if chr(gtsam.Symbol(k).chr()) == "l"]
    key = next(k for k in gone if sm.is_marginalized(k))
    pose = max(k for k in sm.calculateEstimate().keys() if chr(gtsam.Symbol(k).chr()) == "x")
    p = sm.calculateEstimatePose2(pose)
    noise = np.array([0.05, 0.1])
    f1 = BearingRangeFactor(pose, key, [0.3, 4.0], noise)
    # without a value: named error, nothing changes
    with pytest.raises(MarginalizedKeyError, match=gtsam.DefaultKeyFormatter(key)):
        sm.update([f1], {})
    prior_before = sm.marginal_prior()
    track_before = sm.track(key)
    value = p.transformFrom(np.array([4.0 * np.cos(0.3), 4.0 * np.sin(0.3)]))
    sm.update([f1], {key: value}, {})
    assert sm.track(key) == track_before + 1
    assert not sm.is_marginalized(key)
    np.testing.assert_allclose(sm.calculateEstimatePoint2(key), value, atol=1e-3)
    # the old information stays in the prior, untouched: nothing double counted
    prior_after = sm.marginal_prior()
    if prior_after is prior_before or prior_after.keys == prior_before.keys:
        np.testing.assert_array_equal(prior_after.information, prior_before.information)
    assert key not in prior_after.keys
    # the new track carries only the new measurement's information: its covariance is that of
    # a range-bearing landmark seen once from the (uncertain) pose, not tighter
    cov = sm.marginalCovariance(key)
    assert np.linalg.eigvalsh(cov).min() > 0.05**2 * 4.0**2 * 0.5


def test_small_problem_without_marginalization_matches_gtsam() -> None:
    smoother = SlidingWindowSmoother(None, max_poses=100)
    factors = [PriorFactor(X(0), [0, 0, 0], [0.1, 0.1, 0.05])]
    factors += [
        OdometryFactor(X(k), X(k + 1), [1.0, 0.0, 0.1], [0.05, 0.05, 0.02]) for k in range(3)
    ]
    values = {X(k): gtsam.Pose2(k * 1.1, 0.1, 0.08 * k) for k in range(4)}
    smoother.update(factors, values, {X(k): float(k) for k in range(4)})
    init = gtsam.Values()
    for k, v in values.items():
        init.insert(k, v)
    graph = gtsam.NonlinearFactorGraph()
    for f in factors:
        graph.push_back(f.as_gtsam())
    res = gtsam.LevenbergMarquardtOptimizer(graph, init).optimize()
    for k in values:
        assert smoother.calculateEstimatePose2(k).equals(res.atPose2(k), 1e-6)


@pytest.mark.parametrize(("excess", "solves"), [(1e-9, 1), (0.5, 11)])
def test_lm_lambda_search_stops_as_gtsams(
    monkeypatch: pytest.MonkeyPatch, excess: float, solves: int
) -> None:
    """A rejected LM step ends the lambda search if it changes the error by < relTol * error.

    Every trial error is made ``(1 + excess)`` times the current one: a tiny excess stops after
    one solve (GTSAM's rule); a large one raises lambda from 1e-5 by 10x up to its bound 1e5,
    i.e. 11 solves. Either way the estimate stays where it was.
    """
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-6)
    smoother = SlidingWindowSmoother(10.0, params, max_poses=50)
    steps = _landmark_problem(4)
    for graph, values, stamps in steps[:-1]:
        smoother.update(graph, values, stamps)
    before = {k: smoother.calculateEstimateVector(k) for k in smoother.active_keys()}
    import swf_gtsam.window.solver as solver_module

    real_system = solver_module.window_system
    last_error: list[float] = []

    def system_at(*args: object, **kwargs: object) -> object:
        H, g, error, x_star = real_system(*args, **kwargs)  # type: ignore[arg-type]
        last_error.append(error)
        return H, g, error, x_star

    def worse(*args: object) -> float:
        return float(last_error[-1]) * (1.0 + excess)

    monkeypatch.setattr(solver_module, "window_system", system_at)
    monkeypatch.setattr(solver_module, "window_error", worse)
    graph, values, stamps = gtsam.NonlinearFactorGraph(), gtsam.Values(), {X(2): 2.0}
    result = smoother.update(graph, values, stamps)
    assert result.getIterations() == 1 and result.getIntermediateSteps() == solves
    for k, x in before.items():
        assert np.array_equal(smoother.calculateEstimateVector(k), x)
