"""Bad input: named errors naming the key; the smoother's state is unchanged."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from _streams import Driver, L, X, assert_same_snapshot, make_smoother, small_stream, snapshot

from swf_gtsam import SwfError
from swf_gtsam.errors import (
    ConfigurationError,
    DuplicateKeyError,
    FactorIndexError,
    MarginalizedKeyError,
    NonFiniteError,
    TimestampError,
    UnknownKeyError,
    UnsupportedFactorError,
    ValueTypeError,
)
from swf_gtsam.factors import BearingFactor, BearingRangeFactor, OdometryFactor, PriorFactor
from swf_gtsam.window import SlidingWindowSmoother

ODO = np.array([0.05, 0.05, 0.02])
BR = np.array([0.02, 0.1])


@pytest.fixture(scope="module")
def running() -> SlidingWindowSmoother:
    d = Driver(small_stream(40, seed=2), make_smoother("oc"))
    d.run()
    assert d.smoother.marginal_prior() is not None
    return d.smoother


def _newest(sm: SlidingWindowSmoother) -> int:
    return max(
        (k for k in sm.calculateEstimate().keys() if chr(gtsam.Symbol(k).chr()) == "x"),
        key=lambda k: gtsam.Symbol(k).index(),
    )


def _cases(sm: SlidingWindowSmoother) -> list[tuple[str, type, str, dict]]:
    newest = _newest(sm)
    k = int(gtsam.Symbol(newest).index())
    active_l = next(q for q in sm.calculateEstimate().keys() if chr(gtsam.Symbol(q).chr()) == "l")
    gone_pose = X(0)
    p = sm.calculateEstimatePose2(newest)
    nxt = X(k + 1)
    good_value = gtsam.Pose2(p.x() + 0.5, p.y(), p.theta())
    odo = OdometryFactor(newest, nxt, [0.5, 0, 0], ODO)
    return [
        (
            "unknown key",
            UnknownKeyError,
            gtsam.DefaultKeyFormatter(L(999)),
            dict(newFactors=[BearingFactor(newest, L(999), 0.1, [0.1])]),
        ),
        (
            "value for an active key",
            DuplicateKeyError,
            gtsam.DefaultKeyFormatter(newest),
            dict(newFactors=[], newTheta={newest: p}, timestamps={newest: 1e6}),
        ),
        (
            "factor on a marginalized pose",
            MarginalizedKeyError,
            gtsam.DefaultKeyFormatter(gone_pose),
            dict(newFactors=[OdometryFactor(gone_pose, newest, [1, 0, 0], ODO)]),
        ),
        (
            "marginalized pose re-given",
            MarginalizedKeyError,
            gtsam.DefaultKeyFormatter(gone_pose),
            dict(
                newFactors=[OdometryFactor(gone_pose, newest, [1, 0, 0], ODO)],
                newTheta={gone_pose: good_value},
                timestamps={gone_pose: 1e6},
            ),
        ),
        (
            "timestamp backwards",
            TimestampError,
            gtsam.DefaultKeyFormatter(nxt),
            dict(newFactors=[odo], newTheta={nxt: good_value}, timestamps={nxt: -5.0}),
        ),
        (
            "timestamp of an active key backwards",
            TimestampError,
            gtsam.DefaultKeyFormatter(newest),
            dict(newFactors=[], timestamps={newest: -5.0}),
        ),
        (
            "wrong value type (Point2 for a pose)",
            ValueTypeError,
            gtsam.DefaultKeyFormatter(nxt),
            dict(newFactors=[odo], newTheta={nxt: np.array([1.0, 2.0])}, timestamps={nxt: 1e6}),
        ),
        (
            "wrong value type (string)",
            ValueTypeError,
            gtsam.DefaultKeyFormatter(nxt),
            dict(newFactors=[odo], newTheta={nxt: "pose"}, timestamps={nxt: 1e6}),
        ),
        (
            "pose value for a landmark factor slot",
            ValueTypeError,
            gtsam.DefaultKeyFormatter(nxt),
            dict(
                newFactors=[odo, BearingRangeFactor(newest, nxt, [0.1, 2.0], BR)],
                newTheta={nxt: good_value},
                timestamps={nxt: 1e6},
            ),
        ),
        (
            "non-finite value",
            NonFiniteError,
            gtsam.DefaultKeyFormatter(nxt),
            dict(
                newFactors=[odo],
                newTheta={nxt: np.array([np.nan, 0.0, 0.0])},
                timestamps={nxt: 1e6},
            ),
        ),
        (
            "non-finite gtsam value",
            NonFiniteError,
            gtsam.DefaultKeyFormatter(nxt),
            dict(
                newFactors=[odo],
                newTheta=_values(nxt, gtsam.Pose2(np.inf, 0, 0)),
                timestamps={nxt: 1e6},
            ),
        ),
        (
            "non-finite timestamp",
            TimestampError,
            gtsam.DefaultKeyFormatter(nxt),
            dict(newFactors=[odo], newTheta={nxt: good_value}, timestamps={nxt: np.nan}),
        ),
        (
            "unknown factor type",
            UnsupportedFactorError,
            "BetweenFactorPose3",
            dict(  # linearized through GTSAM, which cannot run it on the Pose2 values
                newFactors=_graph(
                    gtsam.BetweenFactorPose3(
                        newest, nxt, gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 0.1)
                    )
                ),
                newTheta={nxt: good_value},
                timestamps={nxt: 1e6},
            ),
        ),
        (
            "bad factorsToRemove index",
            FactorIndexError,
            "123456",
            dict(newFactors=[], factorsToRemove=[123456]),
        ),
        (
            "good factors then a bad one",
            UnknownKeyError,
            gtsam.DefaultKeyFormatter(L(998)),
            dict(
                newFactors=[
                    odo,
                    BearingFactor(nxt, active_l, 0.1, [0.1]),
                    BearingFactor(nxt, L(998), 0.1, [0.1]),
                ],
                newTheta={nxt: good_value},
                timestamps={nxt: 1e6},
            ),
        ),
    ]


def _values(key: int, value: object) -> gtsam.Values:
    v = gtsam.Values()
    v.insert(key, value)
    return v


def _graph(factor: object) -> gtsam.NonlinearFactorGraph:
    g = gtsam.NonlinearFactorGraph()
    g.push_back(factor)
    return g


def test_bad_inputs_raise_named_errors_and_change_nothing(running: SlidingWindowSmoother) -> None:
    sm = running
    before = snapshot(sm)
    cov_before = sm.marginalCovariance(_newest(sm))
    failures = []
    for name, exc, needle, kwargs in _cases(sm):
        with pytest.raises(exc) as info:
            sm.update(**kwargs)
        assert isinstance(info.value, SwfError) and isinstance(info.value, ValueError)
        if needle not in str(info.value):
            failures.append((name, str(info.value)))
        assert_same_snapshot(before, snapshot(sm))
    assert failures == [], failures
    np.testing.assert_array_equal(sm.marginalCovariance(_newest(sm)), cov_before)


def test_timestamp_missing_in_time_mode() -> None:
    sm = SlidingWindowSmoother(5.0)
    sm.update([PriorFactor(X(0), [0, 0, 0], [1e-3] * 3)], {X(0): gtsam.Pose2()}, {X(0): 0.0})
    before = snapshot(sm)
    with pytest.raises(TimestampError, match="x1"):
        sm.update([OdometryFactor(X(0), X(1), [1, 0, 0], ODO)], {X(1): gtsam.Pose2(1, 0, 0)}, {})
    assert_same_snapshot(before, snapshot(sm))


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(max_poses=1),
        dict(max_poses=0),
        dict(max_poses=2.5),
        dict(linearization="fej"),
        dict(max_poses=10, old_landmark_rule="oldest"),
        dict(lag=-1.0),
        dict(lag=float("nan")),
        dict(max_poses=10, max_landmarks=-1),
        dict(max_poses=10, params="fast"),
    ],
)
def test_bad_configuration(kwargs: dict) -> None:
    with pytest.raises(ConfigurationError):
        SlidingWindowSmoother(**kwargs)


def test_unconstrained_pose_is_a_solver_error_and_rolled_back() -> None:
    from swf_gtsam.errors import SolverError

    sm = SlidingWindowSmoother(None, max_poses=10)
    before = snapshot(sm)
    with pytest.raises(SolverError, match="x0"):
        sm.update([], {X(0): gtsam.Pose2()}, {X(0): 0.0})
    assert_same_snapshot(before, snapshot(sm))


def test_unknown_policy_name_is_named() -> None:
    with pytest.raises(ConfigurationError, match="fej"):
        SlidingWindowSmoother(max_poses=5, linearization="fej")


def test_accessor_errors_name_the_key(running: SlidingWindowSmoother) -> None:
    with pytest.raises(UnknownKeyError, match="l999"):
        running.calculateEstimatePoint2(L(999))
    with pytest.raises(MarginalizedKeyError, match="x0"):
        running.marginalCovariance(X(0))
    with pytest.raises(ValueTypeError, match="x"):
        running.calculateEstimatePoint2(_newest(running))


def test_underconstrained_landmark_is_held_out_until_parallax() -> None:
    sm = SlidingWindowSmoother(None, max_poses=10)
    sm.update([PriorFactor(X(0), [0, 0, 0], [1e-3] * 3)], {X(0): gtsam.Pose2()}, {X(0): 0.0})
    target = np.array([5.0, 5.0])
    bearing = np.arctan2(5.0, 5.0)
    r = sm.update([BearingFactor(X(0), L(0), bearing, [0.05])], {L(0): target + 0.3}, {})
    assert L(0) in r.held_out_keys and sm.held_out_keys() == [L(0)]
    assert L(0) in sm.active_keys()  # held out of the solve, still in the window
    # a second bearing from the same place: still no parallax
    r = sm.update([BearingFactor(X(0), L(0), bearing, [0.05])], {}, {})
    assert L(0) in r.held_out_keys
    np.testing.assert_allclose(sm.calculateEstimatePoint2(L(0)), target + 0.3)
    with pytest.raises(UnknownKeyError, match="l0"):
        sm.marginalCovariance(L(0))
    # a bearing from a pose 4 m away: enters and is solved
    pose1 = np.array([4.0, 0.0, 0.0])
    r = sm.update(
        [
            OdometryFactor(X(0), X(1), pose1, ODO),
            BearingFactor(X(1), L(0), np.arctan2(5.0, 1.0), [0.05]),
        ],
        {X(1): gtsam.Pose2(*pose1)},
        {X(1): 1.0},
    )
    assert r.held_out_keys == () and sm.held_out_keys() == []
    np.testing.assert_allclose(sm.calculateEstimatePoint2(L(0)), target, atol=1e-3)
    assert np.all(np.isfinite(sm.marginalCovariance(L(0))))


@pytest.mark.parametrize(
    ("where", "message"),
    [
        ("H diagonal inf", "linear system is not finite at key l1"),
        ("H off-diagonal nan", "linear system is not finite at key x1"),
        ("g nan", "linear system is not finite at key l1"),
        ("singular", "l1 is not constrained"),
    ],
)
def test_step_names_the_state_of_a_bad_system(where: str, message: str) -> None:
    """The step's solve checks H and g only when it fails, and still names the bad state."""
    from swf_gtsam.errors import SolverError
    from swf_gtsam.factors.base import StateKind
    from swf_gtsam.window.layout import StateLayout
    from swf_gtsam.window.solver import solve_step

    layout = StateLayout((X(0), X(1), L(1)), (StateKind.POSE, StateKind.POSE, StateKind.POINT))
    rng = np.random.default_rng(0)
    A = rng.normal(size=(8, 8))
    H, g = A @ A.T + np.eye(8), rng.normal(size=8)
    assert np.isfinite(solve_step(layout, H, g)).all()
    if where == "H diagonal inf":  # Cholesky succeeds with an inf pivot
        H[7, 7] = np.inf
    elif where == "H off-diagonal nan":
        H[4, 6] = H[6, 4] = np.nan
    elif where == "g nan":
        g[6] = np.nan
    else:
        H[6:, :] = H[:, 6:] = 0.0
    with pytest.raises(SolverError, match=message):
        solve_step(layout, H, g)


@pytest.mark.parametrize("key", [-1, 3.7, True, 2**64, "x1"])
def test_factor_constructor_refuses_a_non_key_by_name(key: object) -> None:
    # an int() of the key would truncate 3.7 to 3 and keep -1; both must be refused
    with pytest.raises(ValueTypeError, match=r"OdometryFactor: .* is not a GTSAM key"):
        OdometryFactor(key, X(1), [1.0, 0.0, 0.0], [0.1, 0.1, 0.05])  # type: ignore[arg-type]


def test_update_names_a_factor_whose_key_was_mutated_negative(
    running: SlidingWindowSmoother,
) -> None:
    sm = running
    before = snapshot(sm)
    newest = _newest(sm)
    odo = OdometryFactor(newest, X(999), [1.0, 0.0, 0.0], [0.1, 0.1, 0.05])
    odo.keys = (newest, -5)  # after construction: the message must still be written
    with pytest.raises(ValueTypeError, match=r"OdometryFactor\(x\d+, -5\): -5 is not a GTSAM key"):
        sm.update(newFactors=[odo], newTheta={X(999): gtsam.Pose2()}, timestamps={X(999): 1e6})
    assert_same_snapshot(before, snapshot(sm))


@pytest.mark.parametrize("where", ["factor", "newTheta", "timestamps"])
def test_a_key_in_the_upper_half_is_refused_by_name(
    running: SlidingWindowSmoother, where: str
) -> None:
    # GTSAM keys run to 2^64, the window's int64 key arrays to 2^63: a symbol whose character is
    # above 0x7f is refused up front, naming the key, and GTSAM's non-UTF-8 text of it is not
    # needed for the message
    sm = running
    before = snapshot(sm)
    newest = _newest(sm)
    big = 2**63 + 5
    odo_to = big if where == "factor" else X(999)
    graph = gtsam.NonlinearFactorGraph()
    graph.add(
        gtsam.BetweenFactorPose2(
            newest, odo_to, gtsam.Pose2(1.0, 0.0, 0.0), gtsam.noiseModel.Isotropic.Sigma(3, 0.1)
        )
    )
    theta = gtsam.Values()
    theta.insert(big if where == "newTheta" else odo_to, gtsam.Pose2())
    stamps = {(big if where == "timestamps" else odo_to): 1e6}
    with pytest.raises(ValueTypeError, match=rf"key {big} is at least 2\^63"):
        sm.update(graph, theta, stamps)
    assert_same_snapshot(before, snapshot(sm))


def test_format_key_of_an_upper_half_key_is_its_integer() -> None:
    from swf_gtsam.keys import format_key

    assert format_key(2**63 + 5) == str(2**63 + 5)
    assert format_key(X(3)) == "x3"
