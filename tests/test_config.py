"""SmootherConfig: validation, GTSAM params and plain-data round trips, use by the smoother."""

from __future__ import annotations

import json

import gtsam
import pytest
from _streams import Driver, make_smoother, small_stream

from swf_gtsam.errors import ConfigurationError
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window import (
    Linearization,
    OldLandmarkRule,
    SlidingWindowSmoother,
    SmootherConfig,
    Solver,
)


def test_strings_become_enums_and_bad_values_are_named() -> None:
    config = SmootherConfig(max_poses=5, linearization="pl", old_landmark_rule="earliest")
    assert config.linearization is Linearization.PL
    assert config.old_landmark_rule is OldLandmarkRule.EARLIEST
    assert config.solver is Solver.LM
    with pytest.raises(ConfigurationError, match="lag, max_poses"):
        SmootherConfig()
    with pytest.raises(ConfigurationError, match="'fej'"):
        SmootherConfig(max_poses=5, linearization="fej")
    with pytest.raises(ConfigurationError, match="'dogleg'"):
        SmootherConfig(max_poses=5, solver="dogleg")
    with pytest.raises(ConfigurationError, match="max_step"):
        SmootherConfig(max_poses=5, max_step=-1.0)
    with pytest.raises(AttributeError):
        config.max_poses = 3  # type: ignore[misc]


@pytest.mark.parametrize("params", [gtsam.GaussNewtonParams(), gtsam.LevenbergMarquardtParams()])
def test_gtsam_params_round_trip(params: gtsam.NonlinearOptimizerParams) -> None:
    params.setMaxIterations(7)
    params.setRelativeErrorTol(1e-7)
    params.setAbsoluteErrorTol(0.0)
    if isinstance(params, gtsam.LevenbergMarquardtParams):
        params.setlambdaInitial(1e-3)
        params.setlambdaFactor(3.0)
        params.setDiagonalDamping(True)
    config = SmootherConfig.from_gtsam_params(params, lag=2.0)
    back = config.gtsam_params()
    assert type(back) is type(params)
    for getter in ("getMaxIterations", "getRelativeErrorTol", "getAbsoluteErrorTol", "getErrorTol"):
        assert getattr(back, getter)() == getattr(params, getter)()
    if isinstance(params, gtsam.LevenbergMarquardtParams):
        for getter in (
            "getlambdaInitial",
            "getlambdaFactor",
            "getlambdaUpperBound",
            "getlambdaLowerBound",
            "getDiagonalDamping",
            "getUseFixedLambdaFactor",
        ):
            assert getattr(back, getter)() == getattr(params, getter)()
    # the plain data survives JSON exactly
    data = json.loads(json.dumps(config.to_dict(), allow_nan=False))
    assert SmootherConfig.from_dict(data) == config
    with pytest.raises(ConfigurationError, match="GaussNewtonParams"):
        SmootherConfig.from_gtsam_params(gtsam.DoglegParams(), lag=2.0)


def test_config_and_keywords_build_the_same_smoother() -> None:
    stream = small_stream(40, seed=4)
    by_keywords = Driver(stream, make_smoother("oc"))
    config = SmootherConfig(max_poses=20, max_landmarks=10, max_step=1.0)
    by_config = Driver(stream, SlidingWindowSmoother(config=config))
    by_keywords.run()
    by_config.run()
    assert by_keywords.smoother.config == config
    a, b = by_keywords.smoother, by_config.smoother
    assert a.active_keys() == b.active_keys()
    for k in a.active_keys():
        assert (a.calculateEstimateVector(k) == b.calculateEstimateVector(k)).all()
    with pytest.raises(ConfigurationError, match="either config"):
        SlidingWindowSmoother(config=config, linearization="std")
    with pytest.raises(ConfigurationError, match="either config"):
        SlidingWindowSmoother(2.0, config=config)


def test_the_runner_window_is_one_smoother_config() -> None:
    window = WindowConfig(solver="gn", old_landmark_rule="earliest")
    assert window.solver is Solver.GN and window.old_landmark_rule is OldLandmarkRule.EARLIEST
    plain = window.as_dict()
    assert plain["solver"] == "gn" and plain["old_landmark_rule"] == "earliest"
    config = window.smoother_config("pl")
    assert config == SmootherConfig(
        max_poses=20,
        max_landmarks=10,
        old_landmark_rule="earliest",
        linearization="pl",
        max_step=1.0,
        solver="gn",
        max_iterations=10,
        relative_error_tol=1e-6,
        absolute_error_tol=0.0,
    )
    with pytest.raises(ConfigurationError, match="solver"):
        WindowConfig(solver="dogleg")
