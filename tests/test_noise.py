"""Noise models: validation, square-root information, robust weights."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from swf_gtsam.errors import NoiseModelError, NonFiniteError, SingularNoiseError
from swf_gtsam.noise import Noise, as_noise, covariance_noise, robust_sqrt_weights


def test_sigmas_and_covariance_give_sqrt_information() -> None:
    rng = np.random.default_rng(40)
    a = rng.normal(size=(3, 3))
    cov = a @ a.T + 0.1 * np.eye(3)
    for spec, want in [
        (cov, cov),
        (np.array([0.1, 0.2, 0.3]), np.diag([0.01, 0.04, 0.09])),
        (gtsam.noiseModel.Gaussian.Covariance(cov), cov),
        (gtsam.noiseModel.Isotropic.Sigma(3, 0.5), 0.25 * np.eye(3)),
    ]:
        n = as_noise(spec, 3, "t")
        r = n.sqrt_information
        np.testing.assert_allclose(r.T @ r, np.linalg.inv(want), rtol=1e-9)
        np.testing.assert_allclose(n.covariance, want, rtol=1e-9)
        assert n.dim == 3 and n.robust is None
        assert np.allclose(np.tril(r, -1), 0.0)
    assert as_noise(0.2, 1, "t").covariance[0, 0] == pytest.approx(0.04)
    n = as_noise(np.array([0.1, 0.2]), 2, "t")
    assert as_noise(n, 2, "t").model is n.model
    assert isinstance(n, Noise)


@pytest.mark.parametrize("bad", [0.0, -1.0, np.nan, np.inf])
def test_bad_sigmas(bad: float) -> None:
    with pytest.raises(NoiseModelError, match=r"what.*sigmas"):
        as_noise(np.array([0.1, bad]), 2, "what")


def test_bad_shapes_and_models() -> None:
    with pytest.raises(NoiseModelError, match=r"expected 3 sigmas"):
        as_noise(np.array([0.1, 0.2]), 3, "w")
    with pytest.raises(NoiseModelError, match=r"3x3.*\(2, 2\)"):
        as_noise(np.eye(2), 3, "w")
    with pytest.raises(NoiseModelError, match="dimension 2"):
        as_noise(gtsam.noiseModel.Isotropic.Sigma(2, 1.0), 3, "w")
    with pytest.raises(NoiseModelError, match="constrained"):
        as_noise(gtsam.noiseModel.Diagonal.Sigmas(np.array([0.0, 1.0])), 2, "w")
    with pytest.raises(NoiseModelError, match="not symmetric"):
        covariance_noise(np.array([[1.0, 0.5], [0.0, 1.0]]), 2, "w")
    with pytest.raises(NoiseModelError, match="non-finite"):
        covariance_noise(np.array([[1.0, np.nan], [np.nan, 1.0]]), 2, "w")
    with pytest.raises(NoiseModelError, match="positive semi-definite"):
        covariance_noise(np.diag([1.0, -1.0]), 2, "w")


def test_singular_covariance() -> None:
    with pytest.raises(SingularNoiseError, match="singular"):
        covariance_noise(np.diag([1.0, 0.0]), 2, "w")
    v = np.array([1.0, 2.0, 3.0])
    with pytest.raises(SingularNoiseError):
        covariance_noise(np.outer(v, v), 3, "w")
    with pytest.raises(SingularNoiseError):
        covariance_noise(np.zeros((2, 2)), 2, "w")
    assert issubclass(SingularNoiseError, NoiseModelError)


@pytest.mark.parametrize("name", ["huber", "cauchy", "tukey"])
def test_robust_models(name: str) -> None:
    est = {
        "huber": gtsam.noiseModel.mEstimator.Huber.Create(1.0),
        "cauchy": gtsam.noiseModel.mEstimator.Cauchy.Create(0.5),
        "tukey": gtsam.noiseModel.mEstimator.Tukey.Create(2.0),
    }[name]
    base = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.1, 0.3]))
    n = as_noise(gtsam.noiseModel.Robust.Create(est, base), 2, "w")
    assert n.robust is not None
    np.testing.assert_allclose(n.sqrt_information, np.diag([10.0, 1 / 0.3]))
    rng = np.random.default_rng(41)
    e = rng.normal(size=(20, 2)) * 3
    w = robust_sqrt_weights([n.robust, None] * 10, e)
    assert w is not None
    for i in range(20):
        want = np.sqrt(est.weight(float(np.linalg.norm(e[i])))) if i % 2 == 0 else 1.0
        assert w[i] == pytest.approx(want, rel=1e-12)
    assert robust_sqrt_weights([None, None], e[:2]) is None


def test_robust_weight_non_finite() -> None:
    est = gtsam.noiseModel.mEstimator.Huber.Create(1.0)
    with pytest.raises(NonFiniteError):
        robust_sqrt_weights([est], np.array([[np.nan, 0.0]]))
