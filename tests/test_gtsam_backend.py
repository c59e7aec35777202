"""The generic GTSAM backend (issue 20, deliverable 1, planar value types).

Any ``gtsam.NonlinearFactor`` on ``Pose2`` / ``Point2`` states is linearized by GTSAM and
converted into the window's coordinates; on the package's own types it agrees with the compiled
kernels; a planar stream of GTSAM factors matches ``gtsam.BatchFixedLagSmoother``.
"""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np
import pytest

from swf_gtsam.errors import CheckpointError
from swf_gtsam.factors import (
    BearingFactor,
    BearingRangeFactor,
    OdometryFactor,
    PriorFactor,
    RangeFactor,
    StateKind,
)
from swf_gtsam.factors.convert import from_gtsam
from swf_gtsam.factors.gtsam_factor import GtsamFactor
from swf_gtsam.window import SlidingWindowSmoother
from swf_gtsam.window.backends import COMPILED, REFERENCE
from swf_gtsam.window.groups import group_factors
from swf_gtsam.window.gtsam_backend import GTSAM
from swf_gtsam.window.layout import StateLayout
from tests._streams import L, X, gps_error

N = gtsam.noiseModel
ODO = N.Diagonal.Sigmas([0.05, 0.05, 0.02])
BR = N.Diagonal.Sigmas([0.05, 0.1])


def _window(rng: np.random.Generator) -> tuple[StateLayout, np.ndarray, np.ndarray, dict]:
    """Three poses, three landmarks: estimates x_hat and other Jacobian points x*."""
    keys = (X(0), X(1), X(2), L(0), L(1), L(2))
    kinds = (StateKind.POSE,) * 3 + (StateKind.POINT,) * 3
    layout = StateLayout(keys, kinds)
    est = {X(k): np.array([k, 0.3 * k, 3.0 - 2.5 * k]) + 0.1 * rng.normal(size=3) for k in range(3)}
    est |= {L(i): np.array([2.0 * i, 3.0]) + rng.normal(size=2) for i in range(3)}
    star = {k: v + 0.2 * rng.normal(size=v.size) for k, v in est.items()}
    return layout, layout.stack(est), layout.stack(star), est


def _package_factors() -> list[Any]:
    return [
        OdometryFactor(X(0), X(1), [1.0, 0.2, -0.3], ODO),
        OdometryFactor(X(1), X(2), [0.9, -0.1, 0.4], ODO),
        BearingFactor(X(0), L(0), 0.4, [0.05]),
        BearingFactor(X(2), L(1), -1.2, [0.05]),
        RangeFactor(X(1), L(2), 3.0, [0.1]),
        BearingRangeFactor(X(2), L(0), [0.3, 2.5], BR),
        PriorFactor(X(0), [0.1, -0.1, 0.2], ODO),
        PriorFactor(L(1), [2.0, 3.5], N.Isotropic.Sigma(2, 0.3)),
    ]


def _native_twins() -> list[tuple[Any, Any]]:
    """GTSAM factors whose error is the converted type's (same residual definition)."""
    return [
        (gtsam.BearingFactor2D(X(0), L(0), gtsam.Rot2(0.4), N.Isotropic.Sigma(1, 0.05)), None),
        (gtsam.RangeFactor2D(X(1), L(2), 3.0, N.Isotropic.Sigma(1, 0.1)), None),
        (gtsam.BearingRangeFactor2D(X(2), L(0), gtsam.Rot2(0.3), 2.5, BR), None),
        (gtsam.PriorFactorPoint2(L(1), np.array([2.0, 3.5]), N.Isotropic.Sigma(2, 0.3)), None),
    ]


def _assert_same_blocks(a: Any, b: Any, what: str) -> None:
    np.testing.assert_array_equal(a.g_idx, b.g_idx, err_msg=what)
    np.testing.assert_array_equal(a.h_idx, b.h_idx, err_msg=what)
    scale = max(np.abs(a.h_val).max(), 1.0)
    np.testing.assert_allclose(b.g_val, a.g_val, rtol=0, atol=1e-9 * scale, err_msg=what)
    np.testing.assert_allclose(b.h_val, a.h_val, rtol=0, atol=1e-9 * scale, err_msg=what)
    assert b.error == pytest.approx(a.error, rel=1e-9, abs=1e-12), what


@pytest.mark.parametrize("same_point", [False, True])
@pytest.mark.parametrize("local", [True, False])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gtsam_backend_equals_compiled_on_the_package_types(
    local: bool, seed: int, same_point: bool
) -> None:
    """Through each factor's CustomFactor (GTSAM's chart at x*, converted) = the kernels; at
    ``x* = x_hat`` (std) one GTSAM call gives residual and Jacobian."""
    layout, x_hat, x_star, _ = _window(np.random.default_rng(seed))
    if same_point:
        x_star = x_hat
    for group in group_factors(_package_factors(), layout):
        compiled = COMPILED.blocks(group, layout, x_hat, x_star, local)
        assert compiled is not None
        _assert_same_blocks(
            compiled, GTSAM.blocks(group, layout, x_hat, x_star, local), str(group.cls)
        )
        np.testing.assert_allclose(
            GTSAM.errors(group, x_hat), COMPILED.errors(group, x_hat), rtol=1e-12
        )


@pytest.mark.parametrize("local", [True, False])
def test_native_gtsam_factors_linearized_by_gtsam_equal_their_converted_twins(local: bool) -> None:
    layout, x_hat, x_star, _ = _window(np.random.default_rng(7))
    for native, _ in _native_twins():
        generic = GtsamFactor(native)
        converted = from_gtsam(native)
        generic.bind(converted.state_kinds)
        (g_generic,) = group_factors([generic], layout)
        (g_converted,) = group_factors([converted], layout)
        assert g_generic.kernel is None  # the reference path: GtsamFactor.evaluate
        _assert_same_blocks(
            COMPILED.blocks(g_converted, layout, x_hat, x_star, local),
            REFERENCE.blocks(g_generic, layout, x_hat, x_star, local),
            type(native).__name__,
        )


def _between_point2_error(z: np.ndarray) -> Any:
    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: Any) -> np.ndarray:
        a, b = values.atPoint2(this.keys()[0]), values.atPoint2(this.keys()[1])
        if H is not None:
            H[0], H[1] = -np.eye(2), np.eye(2)
        return b - a - z

    return error


@pytest.mark.parametrize("same_point", [False, True])
@pytest.mark.parametrize("robust", [False, True])
def test_a_custom_factor_equals_gtsams_twin(robust: bool, same_point: bool) -> None:
    """A CustomFactor (GTSAM cannot clone it: its whitened Jacobian is un-whitened, robust
    weight included) and ``BetweenFactorPoint2`` (a unit-noise clone) give the same blocks."""
    layout, x_hat, x_star, _ = _window(np.random.default_rng(3))
    if same_point:
        x_star = x_hat
    z = np.array([1.5, -0.5])
    noise: Any = N.Diagonal.Sigmas([0.2, 0.4])
    if robust:
        noise = N.Robust.Create(N.mEstimator.Huber.Create(0.5), noise)
    custom = GtsamFactor(gtsam.CustomFactor(noise, [L(0), L(2)], _between_point2_error(z)))
    twin = from_gtsam(gtsam.BetweenFactorPoint2(L(0), L(2), z, noise))
    assert isinstance(twin, GtsamFactor)
    for f in (custom, twin):
        f.bind((StateKind.POINT, StateKind.POINT))
    (a,) = group_factors([custom], layout)
    (b,) = group_factors([twin], layout)
    assert a.gaussian is not robust
    _assert_same_blocks(
        REFERENCE.blocks(b, layout, x_hat, x_star, True),
        REFERENCE.blocks(a, layout, x_hat, x_star, True),
        "CustomFactor vs BetweenFactorPoint2",
    )


def _mixed_stream(
    n: int, seed: int = 1
) -> list[tuple[gtsam.NonlinearFactorGraph, gtsam.Values, float, int]]:
    """Odometry, bearing-range (converted), a user's GPS CustomFactor every third pose,
    RangeFactorPose2 between poses and BetweenFactorPoint2 between landmarks (generic)."""
    rng = np.random.default_rng(seed)
    steps = []
    for k in range(n):
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        if k == 0:
            graph.add(gtsam.PriorFactorPose2(X(0), gtsam.Pose2(), ODO))
        else:
            u = gtsam.Pose2(1.0 + 0.05 * rng.normal(), 0.02 * rng.normal(), 0.01 * rng.normal())
            graph.add(gtsam.BetweenFactorPose2(X(k - 1), X(k), u, ODO))
        if k % 3 == 0:
            gps = np.array([k, 0.3 * np.sin(k)]) + 0.2 * rng.normal(size=2)
            graph.add(gtsam.CustomFactor(N.Isotropic.Sigma(2, 0.3), [X(k)], gps_error(gps)))
        values.insert(X(k), gtsam.Pose2(k + 0.1, 0.1, 0.0))
        if k % 2 == 0:
            values.insert(L(k), np.array([k, 2.0]) + 0.1)
            graph.add(gtsam.BearingRangeFactor2D(X(k), L(k), gtsam.Rot2(np.pi / 2), 2.0, BR))
            if k:
                graph.add(gtsam.RangeFactorPose2(X(k), X(k - 1), 1.0, N.Isotropic.Sigma(1, 0.1)))
            if k >= 2:
                graph.add(
                    gtsam.BetweenFactorPoint2(
                        L(k - 2), L(k), np.array([2.0, 0.0]), N.Isotropic.Sigma(2, 0.1)
                    )
                )
        steps.append((graph, values, float(k), X(k)))
    return steps


def _vector(values: gtsam.Values, key: int) -> np.ndarray:
    try:
        p = values.atPose2(key)
        return np.array([p.x(), p.y(), p.theta()])
    except RuntimeError:
        return np.asarray(values.atPoint2(key), dtype=float)


@pytest.mark.parametrize("policy", ["std", "pl", "oc"])
def test_mixed_stream_matches_batch_fixed_lag_smoother(policy: str) -> None:
    """Nothing marginalized: every policy is GTSAM's batch solution of the same graph (the
    converted odometry residual agrees with BetweenFactorPose2 to first order only)."""
    lag = 100.0
    ours = SlidingWindowSmoother(lag, linearization=policy)
    theirs = gtsam.BatchFixedLagSmoother(lag)
    for graph, values, t, key in _mixed_stream(12):
        stamps = gtsam.FixedLagSmootherKeyTimestampMap()
        stamps.insert((key, t))
        result = ours.update(graph, values, {key: t})
        theirs.update(graph, values, stamps)
        assert result.marginalized_keys == ()
    kinds = {type(f).__name__ for f in ours.state.factors.values()}
    assert {"GtsamFactor", "OdometryFactor", "BearingRangeFactor", "PriorFactor"} <= kinds
    generic = {
        type(f.as_gtsam()).__name__
        for f in ours.state.factors.values()
        if isinstance(f, GtsamFactor)
    }
    assert generic == {"CustomFactor", "RangeFactorPose2", "BetweenFactorPoint2"}
    ref = theirs.calculateEstimate()
    for key in ref.keys():
        np.testing.assert_allclose(ours.calculateEstimateVector(key), _vector(ref, key), atol=1e-5)


def test_marginals_with_generic_factors_and_a_prior_for_std() -> None:
    """getFactors() hands GTSAM the user's own factors back; with the prior container,
    GTSAM's Marginals reproduce the window's covariance."""
    sm = SlidingWindowSmoother(3.5, linearization="std")
    users = []
    for graph, values, t, key in _mixed_stream(12):
        users += [graph.at(i) for i in range(graph.size())]
        sm.update(graph, values, {key: t})
    assert sm.marginal_prior() is not None
    graph = sm.getFactors()
    mine = [graph.at(i) for i in range(graph.size() - 1)]
    assert any(any(f is u for u in users) for f in mine if isinstance(f, gtsam.CustomFactor))
    marginals = gtsam.Marginals(graph, sm.calculateEstimate())
    for key in sm.active_keys():
        ref = marginals.marginalCovariance(key)
        np.testing.assert_allclose(
            sm.marginalCovariance(key), ref, rtol=0, atol=1e-9 * np.abs(ref).max()
        )


def test_a_checkpoint_of_a_custom_factor_is_refused(tmp_path: Any) -> None:
    sm = SlidingWindowSmoother(100.0)
    for graph, values, t, key in _mixed_stream(4):
        sm.update(graph, values, {key: t})
    with pytest.raises(CheckpointError, match=r"GtsamFactor\[CustomFactor\]\(x0\)"):
        sm.save(tmp_path / "w.npz")
