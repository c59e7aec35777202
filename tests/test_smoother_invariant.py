"""The ``inv`` policy in the smoother (design page section 10): nullity, covariances, the rest.

Nullity 3 of the anchor-free window Hessian at every checked step of a simulated stream with
marginalizations (paper's window, and a map whose landmarks are re-observed) while std's is 2;
covariances in GTSAM's local frame checked against ``gtsam.Marginals`` of the exported graph;
checkpoints, time windows, robust noise, sensor offsets, the step limit.
"""

from __future__ import annotations

import copy

import gtsam
import numpy as np
import pytest
from _streams import Driver, L, X, is_landmark, make_smoother, small_stream

from swf_gtsam.errors import ConfigurationError
from swf_gtsam.factors import MeasurementFactor, StateKind
from swf_gtsam.window import SlidingWindowSmoother
from swf_gtsam.window.invariant import (
    InvariantChart,
    InvariantFrame,
    InvariantPrior,
    additive_D_invariant,
    layout_flat,
)
from swf_gtsam.window.layout import StateLayout

ZERO = 1e-13  # as test_smoother_nullspace: true zeros <= 1e-14 of the largest, std's >= 5e-13


def nullity(eig: np.ndarray) -> int:
    return int(np.sum(eig < ZERO * eig[-1]))


def _spectra(stream, every: int, start: int, **kw) -> dict[str, list[tuple[int, np.ndarray]]]:  # type: ignore[no-untyped-def]
    drivers = {
        p: Driver(stream, make_smoother(p, anchor_free_prior=True, **kw)) for p in ("std", "inv")
    }
    out: dict[str, list[tuple[int, np.ndarray]]] = {p: [] for p in drivers}
    counts = {"marginalized": 0, "reactivated": 0}
    for step in stream.steps:
        results = {p: d.step(step) for p, d in drivers.items()}
        assert results["std"].marginalized_keys == results["inv"].marginalized_keys
        counts["marginalized"] += bool(results["inv"].marginalized_keys)
        counts["reactivated"] += len(results["inv"].reactivated_keys)
        if step.index >= start and step.index % every == 0:
            for p, d in drivers.items():
                eig = d.smoother.scaled_spectrum(anchor=False)
                out[p].append((step.index, eig / eig[-1]))
    out["counts"] = counts  # type: ignore[assignment]
    return out


@pytest.fixture(scope="module")
def paper_window() -> dict:  # type: ignore[type-arg]
    return _spectra(small_stream(100, seed=11), 5, 25)


@pytest.fixture(scope="module")
def with_map() -> dict:  # type: ignore[type-arg]
    return _spectra(small_stream(260, seed=1), 10, 25, map_size=None)


@pytest.mark.parametrize("policy,expected", [("std", 2), ("inv", 3)])
@pytest.mark.parametrize("case", ["paper_window", "with_map"])
def test_nullity_at_every_checked_step(case: str, policy: str, expected: int, request) -> None:  # type: ignore[no-untyped-def]
    spectra = request.getfixturevalue(case)
    counts = spectra["counts"]
    assert counts["marginalized"] >= 60
    if case == "with_map":
        assert counts["reactivated"] > 10  # map landmarks were re-observed (loop closures)
    wrong = [(k, eig[:4]) for k, eig in spectra[policy] if nullity(eig) != expected]
    assert wrong == []
    # a clear spectral gap above the zeros
    gaps = [eig[expected] / max(abs(eig[expected - 1]), 1e-300) for _, eig in spectra[policy]]
    assert min(gaps) > 1e3


def _run(policy: str, n: int, seed: int = 3, **kw) -> Driver:  # type: ignore[no-untyped-def]
    driver = Driver(small_stream(n, seed=seed), make_smoother(policy, **kw))
    driver.run()
    return driver


@pytest.mark.parametrize("map_size", [0, None])
def test_covariances_are_gtsam_marginals_of_the_exported_window(map_size: int | None) -> None:
    """``marginalCovariance`` (``K H^-1 K^T``) is GTSAM's ``Marginals`` of ``getFactors()``.

    The export converts the invariant prior to GTSAM's local chart at the estimate and GTSAM
    linearizes every factor at the estimate, as inv does: an independent solver's covariance.
    """
    sm = _run("inv", 150 if map_size is None else 60, map_size=map_size).smoother
    assert sm.marginal_prior() is not None
    if map_size is None:
        assert sm.map_keys()
    marginals = gtsam.Marginals(sm.getFactors(), sm.calculateEstimate())
    keys = list(sm.state.solve_layout().keys) + sm.map_keys()
    mine = sm.marginal_covariances(keys)
    for key in keys:
        theirs = marginals.marginalCovariance(key)
        np.testing.assert_allclose(mine[key], theirs, rtol=1e-6, atol=1e-9 * np.abs(theirs).max())
        np.testing.assert_allclose(sm.marginalCovariance(key), mine[key], rtol=1e-10, atol=1e-14)


def test_without_marginalization_inv_is_std_to_first_order() -> None:
    """Before the first marginalization inv and std solve the same problem (same Jacobians)."""
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-14)
    params.setAbsoluteErrorTol(1e-14)
    params.setMaxIterations(100)
    a = _run("inv", 15, params=params).smoother
    b = _run("std", 15, params=params).smoother
    assert a.marginal_prior() is None and b.marginal_prior() is None
    for key in a.active_keys():
        np.testing.assert_allclose(
            a.calculateEstimateVector(key), b.calculateEstimateVector(key), atol=1e-8
        )
    for key in (X(14), L(0)) if L(0) in a.active_keys() else (X(14),):
        np.testing.assert_allclose(a.marginalCovariance(key), b.marginalCovariance(key), rtol=1e-5)


def test_the_prior_is_invariant_and_anchored_to_a_window_pose() -> None:
    driver = Driver(small_stream(60, seed=3), make_smoother("inv", anchor_free_prior=True))
    left: list[int] = []
    driver.run(
        callback=lambda k, r: left.extend(key for key in r.marginalized_keys if is_landmark(key))
    )
    sm = driver.smoother
    for prior in (sm.state.prior, sm.state.prior_free):
        assert isinstance(prior, InvariantPrior)
        assert prior.anchor == sm.state.solve_layout().keys[0]  # the oldest pose of the window
        assert prior.anchor in prior.keys
    # the centre: the centroid of the window's states that stayed at the last fold (map
    # landmarks left out) and of every landmark that left, at its position then (issue 19),
    # which left the estimates as they are; away from the anchor
    st = sm.state
    kept = [k for k in st.kinds if k not in st.held_out and k not in st.map_keys]
    for prior in (st.prior, st.prior_free):
        sx, sy, n = prior.departed
        assert n == len(left) > 0  # one entry per landmark that left the window
        total = np.sum([st.estimate[k][:2] for k in kept], axis=0) + np.array([sx, sy])
        centroid = total / (len(kept) + n)
        np.testing.assert_allclose(prior.centre, centroid, rtol=0, atol=1e-12)
    assert np.linalg.norm(centroid - st.estimate[st.prior.anchor][:2]) > 1.0


def test_checkpoint_round_trip_continues_bitwise(tmp_path) -> None:  # type: ignore[no-untyped-def]
    stream = small_stream(90, seed=5)
    driver = Driver(stream, make_smoother("inv", map_size=None, anchor_free_prior=True))
    driver.run(60)
    path = driver.smoother.save(tmp_path / "inv.npz")
    loaded = SlidingWindowSmoother.load(path)
    assert loaded.linearization.value == "inv"
    assert isinstance(loaded.state.prior, InvariantPrior)
    assert loaded.state.prior.frame == driver.smoother.state.prior.frame  # type: ignore[union-attr]
    twin = copy.copy(driver)
    twin.smoother = loaded
    twin.front_end = copy.deepcopy(driver.front_end)
    twin.results = []
    driver.run(30)
    twin.run(30)
    a, b = driver.smoother.state, loaded.state
    assert a.estimate.keys() == b.estimate.keys()
    for k in a.estimate:
        np.testing.assert_array_equal(a.estimate[k], b.estimate[k])
    np.testing.assert_array_equal(a.prior.information, b.prior.information)  # type: ignore[union-attr]


def test_a_state_of_another_policy_is_refused() -> None:
    std = _run("std", 40).smoother
    inv = SlidingWindowSmoother.from_state(std.config.replace(linearization="inv"), std.state)
    with pytest.raises(ConfigurationError, match="invariant coordinates"):
        inv.window_hessian()


def test_time_window_robust_noise_and_sensor_offset() -> None:
    """A lag window, Huber-robust measurements and an offset sensor: runs, nullity 3."""
    stream = small_stream(80, seed=2, sensor_offset=(0.3, 0.1))
    sm = SlidingWindowSmoother(8.0, anchor_free_prior=True, linearization="inv", max_step=1.0)
    driver = Driver(stream, sm, window=8)
    huber = gtsam.noiseModel.mEstimator.Huber.Create(1.345)

    def robust(factors):  # type: ignore[no-untyped-def]
        out = []
        for f in factors:
            if isinstance(f, MeasurementFactor):
                model = gtsam.noiseModel.Robust.Create(
                    huber, gtsam.noiseModel.Gaussian.SqrtInformation(f.noise.sqrt_information)
                )
                f = type(f)(f.keys[0], f.keys[1], f.measured, model, f.sensor_offset)
            out.append(f)
        return out

    marginalized = 0
    for step in stream.steps:
        factors, values, stamps = driver.inputs(step)
        result = sm.update(robust(factors), values, stamps)
        for key in result.marginalized_keys:
            idx = int(gtsam.Symbol(key).index())
            if chr(gtsam.Symbol(key).chr()) == "l" and idx in driver.front_end.active_landmarks:
                driver.front_end.landmark_marginalized(idx)
        marginalized += bool(result.marginalized_keys)
        if step.index > 20 and step.index % 10 == 0:
            assert sm.nullspace_dimension(tol=ZERO) == 3, step.index
    assert marginalized > 40
    latest = max(k for k in sm.active_keys() if chr(gtsam.Symbol(k).chr()) == "x")
    truth = stream.steps[-1].true_pose
    assert np.linalg.norm(sm.calculateEstimateVector(latest)[:2] - truth[:2]) < 3.0


def test_step_limit_acts_on_the_additive_change() -> None:
    rng = np.random.default_rng(0)
    layout = StateLayout((1, 2, 3), (StateKind.POSE, StateKind.POSE, StateKind.POINT))
    chart = InvariantChart(layout, InvariantFrame(1, (0.0, 0.0)))
    x = np.array([[30.0, 0.0, 0.1], [31.0, 1.0, 0.2], [25.0, 5.0, 0.0]])
    eps = rng.normal(0, 0.05, layout.size)
    eps[2] = 0.2  # the anchor's heading turns: its landmark moves by ~|p - c| * 0.2 = 5 m
    limited = chart.limit_step(x, eps, 1.0)
    M = additive_D_invariant(chart.cols, layout_flat(layout, x), chart.centre)  # dense
    assert np.abs(M @ eps).max() > 4
    assert np.abs(M @ limited).max() <= 1.0 + 1e-12
    # a step within the limit is kept exactly
    small = 1e-3 * eps
    np.testing.assert_array_equal(chart.limit_step(x, small, 1.0), small)


def test_window_plus_prior_reproduces_the_batch_solution_and_covariances() -> None:
    """All data in one update, then marginalize: inv keeps the batch optimum and its
    covariances (converted to GTSAM's local frame) are the batch marginals (to 1e-10)."""
    from test_smoother_linear import _batch, _problem, _tight, _vec

    factors, values, stamps = _problem(seed=4)
    sm = SlidingWindowSmoother(None, _tight(), max_poses=5, max_landmarks=4, linearization="inv")
    assert len(sm.update(factors, values, stamps).marginalized_keys) > 5
    sm.update()  # a second solve with the prior in place: nothing may move
    batch, marginals = _batch(factors, values)
    keys = list(sm.state.solve_layout().keys)
    covs = sm.marginal_covariances(keys)
    scale = max(np.abs(marginals.marginalCovariance(k)).max() for k in keys)
    for k in keys:
        np.testing.assert_allclose(sm.calculateEstimateVector(k), _vec(batch, k), atol=1e-10)
        np.testing.assert_allclose(covs[k], marginals.marginalCovariance(k), atol=1e-10 * scale)


def test_noise_free_stream_covariances_equal_the_batch_at_every_step() -> None:
    """Fed pose by pose (every fold re-anchors): each window's covariances are the batch's.

    Skipping the re-anchoring keeps nullity 3 but breaks this (design page section 10)."""
    from test_smoother_linear import _problem, _tight, feed_pose_by_pose

    factors, values, _ = _problem(seed=5, n=14, noise=False)
    sm = SlidingWindowSmoother(None, _tight(), max_poses=4, max_landmarks=3, linearization="inv")
    anchors: list[int | None] = []

    def check(marginals: gtsam.Marginals, alias: dict[int, int]) -> None:
        prior = sm.state.prior
        if isinstance(prior, InvariantPrior) and (not anchors or prior.anchor != anchors[-1]):
            anchors.append(prior.anchor)
        keys = list(sm.state.solve_layout().keys)
        covs = sm.marginal_covariances(keys)
        for q in keys:
            ref = marginals.marginalCovariance(alias.get(q, q))
            np.testing.assert_allclose(covs[q], ref, atol=1e-10 * np.abs(ref).max(), rtol=0)

    n_marg, n_readmitted = feed_pose_by_pose(sm, factors, values, 14, check)
    assert n_marg > 8 and n_readmitted > 0 and len(anchors) > 5
