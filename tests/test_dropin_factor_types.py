"""Every GTSAM factor type a planar or 3D user adds to ``gtsam.BatchFixedLagSmoother`` runs in ours.

Issue 20's target, as a list: each case builds a small graph around one GTSAM factor type (plus
weak priors on every value, so that any factor gives a well-posed problem), hands the same
graph, values and timestamps to ours and to ``gtsam.BatchFixedLagSmoother`` (same lag, LM, nothing
marginalized), and compares the estimates in GTSAM's local coordinates. The value types the
window does not hold (a ``Cal3_S2`` calibration) raise a named
``ValueTypeError`` and leave the smoother as it was (:data:`REFUSED`); the README's "Your own
factors, 3D values" section lists both.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import gtsam
import numpy as np
import pytest

from swf_gtsam.errors import ValueTypeError
from swf_gtsam.window import SlidingWindowSmoother
from tests._streams import L, X, gps_error

N = gtsam.noiseModel
V = gtsam.symbol_shorthand.V


def _weak(key: int, value: Any) -> gtsam.NonlinearFactor:
    """A weak prior of the value's own type (sigma 10)."""
    if isinstance(value, float):
        return gtsam.PriorFactorDouble(key, value, N.Isotropic.Sigma(1, 10.0))
    if isinstance(value, gtsam.imuBias.ConstantBias):
        return gtsam.PriorFactorConstantBias(key, value, N.Isotropic.Sigma(6, 10.0))
    if isinstance(value, gtsam.Pose2):
        return gtsam.PriorFactorPose2(key, value, N.Isotropic.Sigma(3, 10.0))
    if isinstance(value, gtsam.Pose3):
        return gtsam.PriorFactorPose3(key, value, N.Isotropic.Sigma(6, 10.0))
    if isinstance(value, gtsam.Rot2):
        return gtsam.PriorFactorRot2(key, value, N.Isotropic.Sigma(1, 10.0))
    if isinstance(value, gtsam.Rot3):
        return gtsam.PriorFactorRot3(key, value, N.Isotropic.Sigma(3, 10.0))
    if isinstance(value, gtsam.SO3):
        return gtsam.PriorFactorSO3(key, value, N.Isotropic.Sigma(3, 10.0))
    if isinstance(value, gtsam.NavState):
        return gtsam.PriorFactorNavState(key, value, N.Isotropic.Sigma(9, 10.0))
    if isinstance(value, gtsam.Unit3):
        return gtsam.PriorFactorUnit3(key, value, N.Isotropic.Sigma(2, 10.0))
    v = np.asarray(value, dtype=float)
    if v.size == 2:
        return gtsam.PriorFactorPoint2(key, v, N.Isotropic.Sigma(2, 10.0))
    if v.size == 3:
        return gtsam.PriorFactorPoint3(key, v, N.Isotropic.Sigma(3, 10.0))
    return gtsam.PriorFactorVector(key, v, N.Isotropic.Sigma(v.size, 10.0))


P2A, P2B = gtsam.Pose2(0.0, 0.0, 0.1), gtsam.Pose2(1.2, 0.3, 0.4)
PT2A, PT2B = np.array([2.0, 1.5]), np.array([2.5, 0.5])
R2A, R2B = gtsam.Rot2.fromAngle(0.1), gtsam.Rot2.fromAngle(0.6)
P3A = gtsam.Pose3(gtsam.Rot3.Ypr(0.1, 0.05, -0.02), np.array([0.0, 0.0, 0.0]))
P3B = gtsam.Pose3(gtsam.Rot3.Ypr(0.3, -0.1, 0.08), np.array([1.0, 0.4, -0.2]))
PT3A, PT3B = np.array([2.0, 1.0, 0.5]), np.array([2.5, 0.2, 1.0])
R3A, R3B = gtsam.Rot3.Ypr(0.1, 0.0, 0.05), gtsam.Rot3.Ypr(0.4, -0.1, 0.1)
VA, VB = np.array([1.0, 2.0, 3.0, 4.0]), np.array([0.5, 0.0, -1.0, 2.0])
S1, S2, S3 = N.Isotropic.Sigma(1, 0.1), N.Isotropic.Sigma(2, 0.1), N.Isotropic.Sigma(3, 0.1)
S4, S6 = N.Isotropic.Sigma(4, 0.1), N.Isotropic.Sigma(6, 0.1)
T2, T3 = P2B.translation(), P3B.translation()
SO3A, SO3B = gtsam.SO3(R3A.matrix()), gtsam.SO3(R3B.matrix())
NSA = gtsam.NavState(R3A, np.array([0.0, 0.5, 0.2]), np.array([1.0, 0.0, 0.1]))
NSB = gtsam.NavState(R3B, np.array([1.0, 0.6, 0.0]), np.array([0.9, 0.2, 0.0]))
S9 = N.Isotropic.Sigma(9, 0.1)
S5 = N.Isotropic.Sigma(5, 0.1)
UA = gtsam.Unit3(np.array([0.2, -0.1, 1.0]))
BA = gtsam.imuBias.ConstantBias(np.array([0.01, -0.02, 0.03]), np.array([0.001, 0.002, -0.001]))
BB = gtsam.imuBias.ConstantBias(np.array([0.02, -0.01, 0.03]), np.array([0.0, 0.002, 0.001]))

#: name -> (the factors under test, the true values of their keys). Measurements are exact at
#: the true values, the solve starts from perturbed ones (:func:`_perturbed`).
CASES: dict[str, Callable[[], tuple[list[Any], dict[int, Any]]]] = {
    "BetweenFactorPose2": lambda: (
        [gtsam.BetweenFactorPose2(X(0), X(1), P2A.between(P2B), S3)],
        {X(0): P2A, X(1): P2B},
    ),
    "BetweenFactorPoint2": lambda: (
        [gtsam.BetweenFactorPoint2(L(0), L(1), PT2B - PT2A, S2)],
        {L(0): PT2A, L(1): PT2B},
    ),
    "BetweenFactorRot2": lambda: (
        [gtsam.BetweenFactorRot2(V(0), V(1), R2A.between(R2B), S1)],
        {V(0): R2A, V(1): R2B},
    ),
    "PriorFactorPose2": lambda: ([gtsam.PriorFactorPose2(X(0), P2A, S3)], {X(0): P2A}),
    "PriorFactorPoint2": lambda: ([gtsam.PriorFactorPoint2(L(0), PT2A, S2)], {L(0): PT2A}),
    "PriorFactorRot2": lambda: ([gtsam.PriorFactorRot2(V(0), R2A, S1)], {V(0): R2A}),
    "RangeFactor2D": lambda: (
        [gtsam.RangeFactor2D(X(0), L(0), P2A.range(PT2A), S1)],
        {X(0): P2A, L(0): PT2A},
    ),
    "RangeFactorPose2": lambda: (
        [gtsam.RangeFactorPose2(X(0), X(1), P2A.range(T2), S1)],
        {X(0): P2A, X(1): P2B},
    ),
    "BearingFactor2D": lambda: (
        [gtsam.BearingFactor2D(X(0), L(0), P2A.bearing(PT2A), S1)],
        {X(0): P2A, L(0): PT2A},
    ),
    "BearingFactorPose2": lambda: (
        [gtsam.BearingFactorPose2(X(0), X(1), P2A.bearing(T2), S1)],
        {X(0): P2A, X(1): P2B},
    ),
    "BearingRangeFactor2D": lambda: (
        [gtsam.BearingRangeFactor2D(X(0), L(0), P2A.bearing(PT2A), P2A.range(PT2A), S2)],
        {X(0): P2A, L(0): PT2A},
    ),
    "BearingRangeFactorPose2": lambda: (
        [gtsam.BearingRangeFactorPose2(X(0), X(1), P2A.bearing(T2), P2A.range(T2), S2)],
        {X(0): P2A, X(1): P2B},
    ),
    "CustomFactor (planar GPS)": lambda: (
        [gtsam.CustomFactor(S2, [X(1)], gps_error(np.asarray(T2)))],
        {X(1): P2B},
    ),
    "BetweenFactorPose3": lambda: (
        [gtsam.BetweenFactorPose3(X(0), X(1), P3A.between(P3B), S6)],
        {X(0): P3A, X(1): P3B},
    ),
    "BetweenFactorPoint3": lambda: (
        [gtsam.BetweenFactorPoint3(L(0), L(1), PT3B - PT3A, S3)],
        {L(0): PT3A, L(1): PT3B},
    ),
    "BetweenFactorRot3": lambda: (
        [gtsam.BetweenFactorRot3(V(0), V(1), R3A.between(R3B), S3)],
        {V(0): R3A, V(1): R3B},
    ),
    "PriorFactorPose3": lambda: ([gtsam.PriorFactorPose3(X(0), P3A, S6)], {X(0): P3A}),
    "PriorFactorPoint3": lambda: ([gtsam.PriorFactorPoint3(L(0), PT3A, S3)], {L(0): PT3A}),
    "PriorFactorRot3": lambda: ([gtsam.PriorFactorRot3(V(0), R3A, S3)], {V(0): R3A}),
    "PriorFactorUnit3": lambda: ([gtsam.PriorFactorUnit3(V(0), UA, S2)], {V(0): UA}),
    "RangeFactor3D": lambda: (
        [gtsam.RangeFactor3D(X(0), L(0), P3A.range(PT3A), S1)],
        {X(0): P3A, L(0): PT3A},
    ),
    "RangeFactorPose3": lambda: (
        [gtsam.RangeFactorPose3(X(0), X(1), P3A.range(T3), S1)],
        {X(0): P3A, X(1): P3B},
    ),
    "BearingFactor3D": lambda: (
        [gtsam.BearingFactor3D(X(0), L(0), P3A.bearing(PT3A), S2)],
        {X(0): P3A, L(0): PT3A},
    ),
    "BearingRangeFactor3D": lambda: (
        [gtsam.BearingRangeFactor3D(X(0), L(0), P3A.bearing(PT3A), P3A.range(PT3A), S3)],
        {X(0): P3A, L(0): PT3A},
    ),
    "BearingRangeFactorPose3": lambda: (
        [gtsam.BearingRangeFactorPose3(X(0), X(1), P3A.bearing(T3), P3A.range(T3), S3)],
        {X(0): P3A, X(1): P3B},
    ),
    "GPSFactor": lambda: ([gtsam.GPSFactor(X(0), P3A.translation(), S3)], {X(0): P3A}),
    "PriorFactorVector": lambda: ([gtsam.PriorFactorVector(V(0), VA, S4)], {V(0): VA}),
    "BetweenFactorVector": lambda: (
        [gtsam.BetweenFactorVector(V(0), V(1), VB - VA, S4)],
        {V(0): VA, V(1): VB},
    ),
    "PriorFactorSO3": lambda: ([gtsam.PriorFactorSO3(V(0), SO3A, S3)], {V(0): SO3A}),
    "BetweenFactorSO3": lambda: (
        [gtsam.BetweenFactorSO3(V(0), V(1), SO3A.between(SO3B), S3)],
        {V(0): SO3A, V(1): SO3B},
    ),
    "PriorFactorNavState": lambda: ([gtsam.PriorFactorNavState(X(0), NSA, S9)], {X(0): NSA}),
    "BetweenFactorNavState": lambda: (
        [gtsam.BetweenFactorNavState(X(0), X(1), NSA.between(NSB), S9)],
        {X(0): NSA, X(1): NSB},
    ),
    "PriorFactorDouble": lambda: ([gtsam.PriorFactorDouble(V(0), 1.0, S1)], {V(0): 1.0}),
    "BetweenFactorDouble": lambda: (
        [gtsam.BetweenFactorDouble(V(0), V(1), 0.75, S1)],
        {V(0): 1.0, V(1): 1.75},
    ),
    "PriorFactorConstantBias": lambda: ([gtsam.PriorFactorConstantBias(V(0), BA, S6)], {V(0): BA}),
    "BetweenFactorConstantBias": lambda: (
        [gtsam.BetweenFactorConstantBias(V(0), V(1), BB - BA, S6)],
        {V(0): BA, V(1): BB},
    ),
}


def _imu_case() -> tuple[list[Any], dict[int, Any]]:
    """An ``ImuFactor`` (Pose3, velocity, Pose3, velocity, bias) exact at its true values."""
    params = gtsam.PreintegrationParams.MakeSharedU(9.81)
    params.setAccelerometerCovariance(1e-4 * np.eye(3))
    params.setGyroscopeCovariance(1e-5 * np.eye(3))
    params.setIntegrationCovariance(1e-8 * np.eye(3))
    pim = gtsam.PreintegratedImuMeasurements(params, BA)
    for k in range(20):
        pim.integrateMeasurement(
            np.array([0.3, 0.1 * np.sin(k / 5.0), 9.81]), np.array([0.01, -0.02, 0.05]), 0.01
        )
    v0 = np.array([0.5, 0.1, 0.0])
    state_j = pim.predict(gtsam.NavState(P3A, v0), BA)
    factor = gtsam.ImuFactor(X(0), V(0), X(1), V(1), V(2), pim)
    return [factor], {
        X(0): P3A, V(0): v0, X(1): state_j.pose(), V(1): state_j.velocity(), V(2): BA
    }  # fmt: skip


def _perturbed(value: Any, rng: np.random.Generator) -> Any:
    """``value`` moved by a seeded random increment of 0.1 in its own chart."""
    if isinstance(value, np.ndarray):
        return value + 0.1 * rng.normal(size=value.size)
    if isinstance(value, float):
        return value + 0.1 * float(rng.normal())
    return value.retract(0.1 * rng.normal(size=value.localCoordinates(value).size))


#: name -> (factors, values) whose value types the window does not hold: ``ValueTypeError``.
REFUSED: dict[str, Callable[[], tuple[list[Any], dict[int, Any]]]] = {
    "PriorFactorCal3_S2": lambda: (
        [gtsam.PriorFactorCal3_S2(V(0), gtsam.Cal3_S2(500.0, 500.0, 0.0, 320.0, 240.0), S5)],
        {V(0): gtsam.Cal3_S2(510.0, 495.0, 0.0, 322.0, 238.0)},
    ),
}


def _graph(factors: list[Any], truth: dict[int, Any]) -> tuple[Any, gtsam.Values]:
    """The factors, a weak prior at the truth on every key, values perturbed from the truth."""
    rng = np.random.default_rng(20)
    graph, theta = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for f in factors:
        graph.add(f)
    for key, value in truth.items():
        theta.insert(key, _perturbed(value, rng))
        graph.add(_weak(key, value))
    return graph, theta


def _tight() -> gtsam.LevenbergMarquardtParams:
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-14)
    params.setAbsoluteErrorTol(1e-14)
    params.setMaxIterations(100)
    return params


@pytest.mark.parametrize("name", sorted(CASES))
def test_factor_type_runs_unchanged_and_matches_batch_fixed_lag_smoother(name: str) -> None:
    """Both converge to the truth (every residual zero there): equal to 1e-6."""
    factors, truth = CASES[name]()
    graph, theta = _graph(factors, truth)
    gtsam_stamps = gtsam.FixedLagSmootherKeyTimestampMap()
    for key in truth:
        gtsam_stamps.insert((key, 0.0))
    theirs = gtsam.BatchFixedLagSmoother(10.0, _tight())
    theirs.update(graph, theta, gtsam_stamps)
    ours = SlidingWindowSmoother(10.0, _tight(), linearization="std")
    ours.update(graph, theta, {key: 0.0 for key in truth})
    ref = theirs.calculateEstimate()
    assert ref.localCoordinates(theta).norm() > 1e-2  # the solve moved the values
    assert ref.localCoordinates(ours.calculateEstimate()).norm() < 1e-6, name


@pytest.mark.parametrize("name", sorted(REFUSED))
def test_value_types_the_window_does_not_hold_are_refused_by_name(name: str) -> None:
    factors, values = REFUSED[name]()
    graph, theta = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for f in factors:
        graph.add(f)
    for key, value in values.items():
        theta.insert(key, value)
    ours = SlidingWindowSmoother(10.0, linearization="std")
    with pytest.raises(ValueTypeError, match=gtsam.DefaultKeyFormatter(V(0))):
        ours.update(graph, theta, {V(0): 0.0})
    assert ours.active_keys() == [] and ours.factor_indices() == []


def test_imu_factor_runs_and_reaches_the_minimum_gtsams_levenberg_marquardt_approaches() -> None:
    """An ``ImuFactor`` with its ``ConstantBias`` key: ours reaches the exact minimum (the true
    values: every residual zero there); GTSAM's LM approaches the same point.

    ``gtsam.BatchFixedLagSmoother`` itself raises an indeterminate system on this graph (GTSAM
    4.3), so the comparison is with ``gtsam.LevenbergMarquardtOptimizer``, which converges
    slowly on it (the velocities and the bias are weakly observed over 0.2 s): its error is
    7.6e-5 after 100 iterations and 1.3e-12 after 1000, 1.6e-5 from the truth.
    """
    factors, truth = _imu_case()
    graph, theta = _graph(factors, truth)
    at_truth = gtsam.Values()
    for key, value in truth.items():
        at_truth.insert(key, value)
    assert graph.error(at_truth) < 1e-20
    ours = SlidingWindowSmoother(10.0, _tight(), linearization="std")
    ours.update(graph, theta, {key: 0.0 for key in truth})
    estimate = ours.calculateEstimate()
    assert at_truth.localCoordinates(theta).norm() > 1e-2  # the solve moved the values
    assert at_truth.localCoordinates(estimate).norm() < 1e-6
    params = _tight()
    params.setMaxIterations(1000)
    ref = gtsam.LevenbergMarquardtOptimizer(graph, theta, params).optimize()
    assert ref.localCoordinates(estimate).norm() < 1e-4
    assert graph.error(estimate) <= graph.error(ref)
    assert estimate.atConstantBias(V(2)).vector().shape == (6,)
