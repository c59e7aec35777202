"""from_gtsam: GTSAM planar factors -> package factors (measurement, noise, linearization)."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam import symbol

from swf_gtsam.errors import UnsupportedFactorError
from swf_gtsam.factors import (
    BearingFactor,
    BearingRangeFactor,
    OdometryFactor,
    PlanarFactor,
    PriorFactor,
    RangeFactor,
    from_gtsam,
    planar_factor_of,
)
from swf_gtsam.factors.gtsam_factor import GtsamFactor

X0, X1, L2 = symbol("x", 0), symbol("x", 1), symbol("l", 2)


def random_pose(rng: np.random.Generator) -> gtsam.Pose2:
    return gtsam.Pose2(*rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi))


def random_noise(rng: np.random.Generator, dim: int) -> gtsam.noiseModel.Base:
    a = rng.normal(size=(dim, dim))
    return gtsam.noiseModel.Gaussian.Covariance(0.01 * a @ a.T + 0.01 * np.eye(dim))


def covariance(model: gtsam.noiseModel.Base) -> np.ndarray:
    if isinstance(model, gtsam.noiseModel.Robust):
        model = model.noise()
    r = np.asarray(model.R())
    return np.linalg.inv(r.T @ r)


def pose_landmark_values(rng: np.random.Generator) -> gtsam.Values:
    values = gtsam.Values()
    pose = random_pose(rng)
    values.insert(X1, pose)
    values.insert(L2, pose.transformFrom(rng.uniform(-5, 5, 2)))
    return values


def assert_same_linearization(a: PlanarFactor, g: gtsam.NonlinearFactor, v: gtsam.Values) -> None:
    ja, ba = a.as_gtsam().linearize(v).jacobian()
    jg, bg = g.linearize(v).jacobian()
    np.testing.assert_allclose(ja, jg, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(ba, bg, rtol=1e-9, atol=1e-9)
    assert a.error(v) == pytest.approx(g.error(v), rel=1e-9, abs=1e-12)


def make_measurement(
    kind: str, rng: np.random.Generator, model: gtsam.noiseModel.Base | None
) -> gtsam.NonlinearFactor:
    bearing, rng_ = gtsam.Rot2(rng.uniform(-np.pi, np.pi)), rng.uniform(0.5, 8)
    if kind == "bearing":
        return gtsam.BearingFactor2D(X1, L2, bearing, model or random_noise(rng, 1))
    if kind == "range":
        return gtsam.RangeFactor2D(X1, L2, rng_, model or random_noise(rng, 1))
    return gtsam.BearingRangeFactor2D(X1, L2, bearing, rng_, model or random_noise(rng, 2))


@pytest.mark.parametrize(
    ("kind", "cls"),
    [("bearing", BearingFactor), ("range", RangeFactor), ("bearing_range", BearingRangeFactor)],
)
def test_measurement_factors_convert(kind: str, cls: type) -> None:
    rng = np.random.default_rng(20)
    for _ in range(50):
        g = make_measurement(kind, rng, None)
        ours = from_gtsam(g)
        assert type(ours) is cls
        assert ours.keys == (X1, L2)
        m = g.measured()
        if kind == "bearing":
            want = [m.theta()]
        elif kind == "range":
            want = [m]
        else:
            want = [m.bearing().theta(), m.range()]
        np.testing.assert_allclose(ours.measured, want)
        np.testing.assert_allclose(ours.noise.covariance, covariance(g.noiseModel()), rtol=1e-9)
        assert_same_linearization(ours, g, pose_landmark_values(rng))


@pytest.mark.parametrize("robust", ["huber", "cauchy"])
@pytest.mark.parametrize("kind", ["bearing", "range", "bearing_range"])
def test_robust_model_is_kept(kind: str, robust: str) -> None:
    rng = np.random.default_rng(21)
    est = (
        gtsam.noiseModel.mEstimator.Huber.Create(0.5)
        if robust == "huber"
        else gtsam.noiseModel.mEstimator.Cauchy.Create(0.3)
    )
    dim = 2 if kind == "bearing_range" else 1
    model = gtsam.noiseModel.Robust.Create(est, gtsam.noiseModel.Isotropic.Sigma(dim, 0.1))
    g = make_measurement(kind, rng, model)
    ours = from_gtsam(g)
    assert ours.noise.robust is not None
    assert isinstance(ours.as_gtsam().noiseModel(), gtsam.noiseModel.Robust)
    for _ in range(20):
        assert_same_linearization(ours, g, pose_landmark_values(rng))


def test_between_factor_pose2_converts() -> None:
    rng = np.random.default_rng(22)
    for _ in range(20):
        z = random_pose(rng)
        g = gtsam.BetweenFactorPose2(X0, X1, z, random_noise(rng, 3))
        ours = from_gtsam(g)
        assert type(ours) is OdometryFactor and ours.keys == (X0, X1)
        np.testing.assert_allclose(ours.u_measured, [z.x(), z.y(), z.theta()])
        np.testing.assert_allclose(ours.noise.covariance, covariance(g.noiseModel()), rtol=1e-9)


def test_prior_point2_converts_identically() -> None:
    rng = np.random.default_rng(23)
    for _ in range(50):
        g = gtsam.PriorFactorPoint2(L2, rng.uniform(-5, 5, 2), random_noise(rng, 2))
        ours = from_gtsam(g)
        assert type(ours) is PriorFactor and ours.dim == 2
        np.testing.assert_allclose(ours.mean, g.prior())
        np.testing.assert_allclose(ours.noise.covariance, covariance(g.noiseModel()), rtol=1e-9)
        values = gtsam.Values()
        values.insert(L2, rng.uniform(-5, 5, 2))
        assert_same_linearization(ours, g, values)


def test_prior_pose2_agrees_at_zero_residual_and_to_first_order() -> None:
    """Ours: ``[C(phi_0)^T (p - p_0), wrap(phi - phi_0)]``; GTSAM: ``Logmap(prior^-1 x)``.

    What holds: identical A and b (= 0) at the prior mean; elsewhere the residuals differ by
    ``O(|r|^2)`` (GTSAM's ``V(dphi)^-1`` on the translation), so A differs at first order in the
    residual and b at second order.
    """
    rng = np.random.default_rng(24)
    for _ in range(50):
        mean = random_pose(rng)
        g = gtsam.PriorFactorPose2(X1, mean, random_noise(rng, 3))
        ours = from_gtsam(g)
        assert type(ours) is PriorFactor and ours.dim == 3
        np.testing.assert_allclose(ours.mean, [mean.x(), mean.y(), mean.theta()])
        np.testing.assert_allclose(ours.noise.covariance, covariance(g.noiseModel()), rtol=1e-9)
        values = gtsam.Values()
        values.insert(X1, mean)
        assert_same_linearization(ours, g, values)
        d = rng.normal(size=3)
        diffs = []
        for s in (4e-2, 2e-2, 1e-2):
            v = gtsam.Values()
            v.insert(X1, mean.retract(s * d))
            diffs.append(
                np.abs(
                    ours.as_gtsam().linearize(v).jacobian()[1] - g.linearize(v).jacobian()[1]
                ).max()
            )
        slopes = np.log2(np.array(diffs[:-1]) / np.array(diffs[1:]))
        np.testing.assert_allclose(slopes, 2.0, atol=0.1)


def test_other_gtsam_factors_are_wrapped_and_non_factors_named() -> None:
    """Any other GTSAM factor is linearized by GTSAM (tests/test_gtsam_backend.py); one that
    cannot run on planar values is named when it is admitted (tests/test_smoother_errors.py)."""
    g = gtsam.BetweenFactorPose3(X0, X1, gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 1))
    wrapped = from_gtsam(g)
    assert isinstance(wrapped, GtsamFactor) and wrapped.as_gtsam() is g
    assert wrapped.describe() == "GtsamFactor[BetweenFactorPose3](x0, x1)"
    foreign = gtsam.CustomFactor(
        gtsam.noiseModel.Isotropic.Sigma(1, 1), [X0], lambda f, v, h: np.zeros(1)
    )
    assert isinstance(from_gtsam(foreign), GtsamFactor)
    with pytest.raises(UnsupportedFactorError, match="cannot convert a object"):
        from_gtsam(object())


def test_own_customfactor_round_trips() -> None:
    f = BearingRangeFactor(X1, L2, [0.3, 2.0], [0.1, 0.2])
    cf = f.as_gtsam()
    assert cf is f.as_gtsam()
    assert from_gtsam(cf) is f
    assert from_gtsam(f) is f
    assert planar_factor_of(cf) is f
    graph = gtsam.NonlinearFactorGraph()
    graph.add(cf)
    graph.add(OdometryFactor(X0, X1, [1.0, 0.0, 0.1], [0.1] * 3).as_gtsam())
    assert from_gtsam(graph.at(0)) is f
    assert isinstance(from_gtsam(graph.at(1)), OdometryFactor)
    assert (
        planar_factor_of(gtsam.PriorFactorPoint2(L2, np.zeros(2), gtsam.noiseModel.Unit.Create(2)))
        is None
    )
