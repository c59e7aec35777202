"""Robustness: every listed bad input is a named error that loses nothing; GTSAM regressions.

Extends ``test_smoother_errors.py`` (which covers the common cases with a shallow snapshot):
here the *whole* state is compared exactly (estimate, both marginal priors with information,
gradient, expansion point, prior estimates and constant, window keys, timestamps, factor slots
and objects, every bookkeeping map), the inputs arrive in GTSAM form too, and failures in the
middle of an update (solve, marginalization) are rolled back. A smoother that failed continues
bit-identically to one that never saw the bad input.

The ``test_gtsam_issue_*`` tests replay the situations of GTSAM's fixed-lag smoother issues
(borglab/gtsam #1638, #1976, #1935, #2567, #1956) on this smoother.
"""

from __future__ import annotations

import copy
from typing import Any

import gtsam
import numpy as np
import pytest
from _streams import Driver, L, X, make_smoother, small_stream

import swf_gtsam.window.marginalization as marginalization_module
import swf_gtsam.window.smoother as smoother_module
import swf_gtsam.window.solver as solver_module
from swf_gtsam import SwfError
from swf_gtsam.errors import (
    DegenerateGeometryError,
    DuplicateKeyError,
    FactorIndexError,
    MarginalizedKeyError,
    NoiseModelError,
    NonFiniteError,
    SolverError,
    TimestampError,
    UnknownKeyError,
    UnsupportedFactorError,
    ValueTypeError,
)
from swf_gtsam.factors import (
    BearingFactor,
    BearingRangeFactor,
    OdometryFactor,
    PriorFactor,
)
from swf_gtsam.window import SlidingWindowSmoother
from swf_gtsam.window.marginal_prior import MarginalPrior

N = gtsam.noiseModel
ODO = [0.05, 0.05, 0.02]


# ----------------------------------------------------------------------------- full state


def _prior_picture(p: MarginalPrior | None) -> Any:
    if p is None:
        return None
    return (
        p.keys,
        p.kinds,
        p.information.tobytes(),
        p.gradient.tobytes(),
        p.constant,
        [(k, v.tobytes()) for k, v in p.expansion_point.items()],
        [(k, v.tobytes()) for k, v in p.prior_estimates.items()],
    )


def full_state(sm: SlidingWindowSmoother, identity: bool = True) -> dict[str, Any]:
    """Every field of the smoother's state, as exactly comparable plain data (bytes, order).

    ``identity``: factors compared as the same objects (else by type, keys and parameters).
    """
    st = sm.state
    return {
        "estimate": [(k, v.tobytes()) for k, v in st.estimate.items()],
        "kinds": list(st.kinds.items()),
        "timestamps": list(st.timestamps.items()),
        "factors": [
            (s, id(f) if identity else type(f).__name__, f.keys)
            + tuple(v.tobytes() for v in f.parameters().values())
            for s, f in st.factors.items()
        ],
        "next_slot": st.next_slot,
        "prior": _prior_picture(st.prior),
        "prior_free": _prior_picture(st.prior_free),
        "marginalized": list(st.marginalized.items()),
        "tracks": list(st.tracks.items()),
        "held_out": sorted(st.held_out),
        "last_seen": list(st.last_seen.items()),
        "entry_order": list(st.entry_order.items()),
        "pose_order": list(st.pose_order.items()),
        "sequence": st.sequence,
        "delta": [(k, v.tobytes()) for k, v in st.delta.items()],
        "lag": sm.smootherLag(),
    }


@pytest.fixture()
def running() -> Driver:
    d = Driver(small_stream(40, seed=2), make_smoother("oc"))
    d.run(35)
    assert d.smoother.marginal_prior() is not None
    return d


def _graph(*factors: Any) -> gtsam.NonlinearFactorGraph:
    g = gtsam.NonlinearFactorGraph()
    for f in factors:
        g.push_back(f)
    return g


def _newest(sm: SlidingWindowSmoother) -> int:
    poses = [k for k in sm.state.kinds if sm.state.kinds[k].value == "pose"]
    return max(poses, key=lambda k: gtsam.Symbol(k).index())


def _active_landmark(sm: SlidingWindowSmoother) -> int:
    return next(
        k
        for k in sm.state.kinds
        if sm.state.kinds[k].value == "point" and k not in sm.state.held_out
    )


def _cases(sm: SlidingWindowSmoother) -> list[tuple[str, type, str, dict[str, Any]]]:
    newest = _newest(sm)
    nxt = X(int(gtsam.Symbol(newest).index()) + 1)
    lm = _active_landmark(sm)
    p = sm.calculateEstimatePose2(newest)
    good = gtsam.Pose2(p.x() + 0.5, p.y(), p.theta())
    name = gtsam.DefaultKeyFormatter

    def between(model: Any, z: Any = None) -> Any:
        z = gtsam.Pose2(0.5, 0, 0) if z is None else z
        return gtsam.BetweenFactorPose2(newest, nxt, z, model)

    def move(*extra: Any, **kw: Any) -> dict[str, Any]:
        return dict(newFactors=list(extra), newTheta={nxt: good}, timestamps={nxt: 1e6}, **kw)

    odo = OdometryFactor(newest, nxt, [0.5, 0, 0], ODO)
    mutated = BearingFactor(newest, lm, 0.1, [0.1])
    mutated.measured = np.array([np.nan])
    inf_noise = OdometryFactor(newest, nxt, [0.5, 0, 0], ODO)
    object.__setattr__(inf_noise, "noise", copy.copy(inf_noise.noise))
    object.__setattr__(inf_noise.noise, "sqrt_information", np.full((3, 3), np.inf))
    wrong_shape = BearingFactor(newest, lm, 0.1, [0.1])
    object.__setattr__(wrong_shape, "noise", copy.copy(wrong_shape.noise))
    object.__setattr__(wrong_shape.noise, "sqrt_information", np.eye(2))
    gone = next(k for k, kind in sm.state.marginalized.items() if kind.value == "pose")
    return [
        # non-finite measurement or value
        (
            "NaN odometry (GTSAM)",
            NonFiniteError,
            name(nxt),
            dict(
                newFactors=_graph(between(N.Diagonal.Sigmas(ODO), gtsam.Pose2(np.nan, 0, 0))),
                newTheta={nxt: good},
                timestamps={nxt: 1e6},
            ),
        ),
        (
            "NaN bearing (GTSAM)",
            NonFiniteError,
            name(lm),
            dict(
                newFactors=_graph(
                    gtsam.BearingFactor2D(newest, lm, gtsam.Rot2(np.nan), N.Isotropic.Sigma(1, 0.1))
                )
            ),
        ),
        (
            "inf range (GTSAM)",
            NonFiniteError,
            name(lm),
            dict(
                newFactors=_graph(
                    gtsam.RangeFactor2D(newest, lm, np.inf, N.Isotropic.Sigma(1, 0.1))
                )
            ),
        ),
        ("factor mutated to NaN after construction", NonFiniteError, name(lm), move(mutated)),
        ("NaN value", NonFiniteError, name(nxt), move(odo) | {"newTheta": {nxt: [np.nan, 0, 0]}}),
        # noise
        (
            "NaN sigma (GTSAM)",
            NoiseModelError,
            name(nxt),
            move(between(N.Diagonal.Sigmas([np.nan, 1, 1]))),
        ),
        (
            "zero sigma (GTSAM)",
            NoiseModelError,
            name(nxt),
            move(between(N.Diagonal.Sigmas([0.0, 1, 1]))),
        ),
        (
            "infinite sigma (GTSAM)",
            NoiseModelError,
            name(nxt),
            move(between(N.Diagonal.Sigmas([np.inf, 1, 1]))),
        ),
        (
            "NaN covariance (GTSAM)",
            NoiseModelError,
            name(nxt),
            move(between(N.Gaussian.Covariance(np.full((3, 3), np.nan)))),
        ),
        (
            "robust around a NaN model",
            NoiseModelError,
            name(nxt),
            move(
                between(
                    N.Robust.Create(
                        N.mEstimator.Huber.Create(1.0), N.Diagonal.Sigmas([np.nan, 1, 1])
                    )
                )
            ),
        ),
        ("wrong-shape information set on a factor", NoiseModelError, name(lm), move(wrong_shape)),
        ("infinite information set on a factor", NoiseModelError, name(nxt), move(inf_noise)),
        # keys
        (
            "factor on an unknown key",
            UnknownKeyError,
            name(L(777)),
            dict(newFactors=[BearingFactor(newest, L(777), 0.1, [0.1])]),
        ),
        (
            "factor on a marginalized pose",
            MarginalizedKeyError,
            name(gone),
            dict(newFactors=[OdometryFactor(gone, newest, [1, 0, 0], ODO)]),
        ),
        (
            "value for an existing key",
            DuplicateKeyError,
            name(newest),
            dict(newTheta={newest: p}, timestamps={newest: 1e6}),
        ),
        (
            "value for an existing key (GTSAM Values)",
            DuplicateKeyError,
            name(lm),
            dict(newTheta=_values(lm, np.array([1.0, 2.0]))),
        ),
        ("negative key", ValueTypeError, "-5", dict(newTheta={-5: np.array([1.0, 2.0])})),
        ("float key", ValueTypeError, "1.5", dict(newTheta={1.5: np.array([1.0, 2.0])})),
        ("key too large", ValueTypeError, str(2**64), dict(newTheta={2**64: np.array([1.0, 2.0])})),
        # timestamps
        ("timestamp backwards", TimestampError, name(nxt), move(odo) | {"timestamps": {nxt: -1.0}}),
        ("timestamp not a number", TimestampError, name(newest), dict(timestamps={newest: "soon"})),
        ("timestamp NaN", TimestampError, name(nxt), move(odo) | {"timestamps": {nxt: np.nan}}),
        ("timestamps not a mapping", TimestampError, "int", dict(timestamps=17)),
        (
            "timestamp for a key without value",
            UnknownKeyError,
            name(X(9999)),
            dict(timestamps={X(9999): 1e7}),
        ),
        # types
        (
            "Point2 for a pose key",
            ValueTypeError,
            name(nxt),
            move(odo) | {"newTheta": {nxt: np.array([1.0, 2.0])}},
        ),
        (
            "Pose3 in GTSAM Values",
            ValueTypeError,
            name(nxt),
            move(odo) | {"newTheta": _values(nxt, gtsam.Pose3())},
        ),
        ("values not a mapping", ValueTypeError, "int", dict(newTheta=5)),
        (
            "unknown factor type (GTSAM)",
            UnsupportedFactorError,
            "BetweenFactorPose3",
            # a GTSAM factor the window linearizes through GTSAM, on values it cannot run on
            move(gtsam.BetweenFactorPose3(newest, nxt, gtsam.Pose3(), N.Isotropic.Sigma(6, 0.1))),
        ),
        (
            "unknown factor type (object)",
            UnsupportedFactorError,
            "str",
            dict(newFactors=["not a factor"]),
        ),
        ("newFactors not iterable", UnsupportedFactorError, "int", dict(newFactors=3)),
        (
            "factorsToRemove entry not an index",
            FactorIndexError,
            "'a'",
            dict(factorsToRemove=["a"]),
        ),
        (
            "factorsToRemove unknown index",
            FactorIndexError,
            "424242",
            dict(factorsToRemove=[424242]),
        ),
        # solve
        ("pose without any factor: indeterminate", SolverError, name(nxt), move()),
        (
            "diverging value",
            SolverError,
            "key",
            move(odo) | {"newTheta": {nxt: [1e300, 1e300, 0.0]}},
        ),
    ]


def _values(key: int, value: Any) -> gtsam.Values:
    v = gtsam.Values()
    v.insert(key, value)
    return v


def test_every_listed_error_is_named_and_loses_nothing(running: Driver) -> None:
    sm = running.smoother
    before = full_state(sm)
    cov_before = sm.marginalCovariance(_newest(sm)).tobytes()
    reference = copy.deepcopy(sm)
    failures = []
    for name, exc, needle, kwargs in _cases(sm):
        try:
            sm.update(**kwargs)
        except SwfError as e:
            if not isinstance(e, exc):
                failures.append((name, f"{type(e).__name__} instead of {exc.__name__}: {e}"))
            elif needle not in str(e):
                failures.append((name, f"message does not name {needle!r}: {e}"))
        except Exception as e:  # noqa: BLE001 - collected for the report below
            failures.append((name, f"unnamed {type(e).__name__}: {e}"))
        else:
            failures.append((name, "no error"))
        if full_state(sm) != before:
            failures.append((name, "state changed"))
            break
    assert failures == []
    # a wrong-dimension model never gets that far: GTSAM's constructor or ours rejects it
    with pytest.raises(NoiseModelError, match="expected 1"):
        BearingFactor(_newest(sm), _active_landmark(sm), 0.1, N.Isotropic.Sigma(2, 0.1))
    assert sm.marginalCovariance(_newest(sm)).tobytes() == cov_before
    # and the smoother that saw all of this continues exactly like one that did not
    twin = copy.copy(running)
    twin.front_end = copy.deepcopy(running.front_end)
    twin.smoother = reference
    running.run()
    twin.run()
    assert full_state(running.smoother, False) == full_state(reference, False)


def test_results_do_not_depend_on_the_cache() -> None:
    d = Driver(small_stream(60, seed=3), make_smoother("oc"))
    d.run(30)
    twin = copy.copy(d)
    twin.front_end = copy.deepcopy(d.front_end)
    twin.smoother = copy.deepcopy(d.smoother)  # same state, fresh cache
    d.run(1)
    twin.run(1)
    assert full_state(d.smoother, False) == full_state(twin.smoother, False)


def test_failure_during_marginalization_rolls_back_the_whole_update(
    running: Driver, monkeypatch: pytest.MonkeyPatch
) -> None:
    sm = running.smoother
    before = full_state(sm)
    step = running.stream.steps[running.k]
    factors, values, stamps = copy.deepcopy(running).inputs(step)

    def broken(*args: Any, **kwargs: Any) -> Any:
        raise np.linalg.LinAlgError("simulated breakdown")

    # every Schur complement the fold takes (the leading one is the usual fold's)
    monkeypatch.setattr(marginalization_module, "schur_complement", broken)
    monkeypatch.setattr(marginalization_module, "schur_complement_leading", broken)
    with pytest.raises(SolverError, match="rolled back"):
        sm.update(factors, values, stamps)  # the solve succeeded, marginalization failed
    assert full_state(sm) == before
    monkeypatch.undo()
    sm.update(factors, values, stamps)  # the caller retries: it works
    assert full_state(sm) != before


def test_degenerate_geometry_during_the_solve_is_named_and_rolled_back(running: Driver) -> None:
    sm = running.smoother
    newest = _newest(sm)
    p = sm.calculateEstimatePose2(newest)
    before = full_state(sm)
    with pytest.raises(DegenerateGeometryError, match=gtsam.DefaultKeyFormatter(L(600))):
        sm.update(
            [BearingRangeFactor(newest, L(600), [0.0, 1.0], [0.1, 0.1])],
            {L(600): np.array([p.x(), p.y()])},  # landmark exactly at the sensor
        )
    assert full_state(sm) == before


def test_non_finite_solution_is_a_solver_error(monkeypatch: pytest.MonkeyPatch) -> None:
    sm = SlidingWindowSmoother(max_poses=5)
    sm.update([PriorFactor(X(0), [0, 0, 0], [0.1] * 3)], {X(0): gtsam.Pose2()})
    before = full_state(sm)
    real = solver_module.optimize

    def diverging(config: Any, policy: Any, st: Any, *args: Any, **kw: Any) -> Any:
        result = real(config, policy, st, *args, **kw)
        st.estimate[X(1)] = np.array([np.inf, 0.0, 0.0])  # a solve that ran away
        return result

    monkeypatch.setattr(solver_module, "optimize", diverging)
    with pytest.raises(SolverError, match="x1.*diverged"):
        sm.update([OdometryFactor(X(0), X(1), [1, 0, 0], ODO)], {X(1): gtsam.Pose2(1, 0, 0)})
    assert full_state(sm) == before


# ----------------------------------------------------------------------------- GTSAM issues


def _invariants(sm: SlidingWindowSmoother) -> None:
    """No dangling references (the root of GTSAM's map::at / VariableIndex crashes)."""
    st = sm.state
    active = set(st.kinds)
    for f in st.factors.values():
        assert set(f.keys) <= active, f.describe()
    for prior in (st.prior, st.prior_free):
        if prior is not None:
            assert set(prior.keys) <= active
            assert set(prior.expansion_point) == set(prior.keys)
    assert not (set(st.marginalized) & active)
    assert set(st.timestamps) <= active and st.held_out <= active
    est = sm.calculateEstimate()
    assert {int(k) for k in est.keys()} == active
    for k in active - st.held_out:
        c = sm.marginalCovariance(k)
        assert np.all(np.isfinite(c)) and np.all(np.linalg.eigvalsh(c) > 0)


def _odo_step(
    sm: SlidingWindowSmoother,
    k: int,
    t: float,
    extra: list[Any] | None = None,
    values: dict[int, Any] | None = None,
    stamps: dict[int, float] | None = None,
) -> Any:
    vals = {X(k): gtsam.Pose2(float(k), 0.0, 0.0)} | (values or {})
    return sm.update(
        [OdometryFactor(X(k - 1), X(k), [1.0, 0, 0], ODO), *(extra or [])],
        vals,
        {X(k): t} | (stamps or {}),
    )


def _anchored(lag: float | None = None, **kw: Any) -> SlidingWindowSmoother:
    sm = SlidingWindowSmoother(lag, **kw)
    sm.update([PriorFactor(X(0), [0, 0, 0], [1e-3] * 3)], {X(0): gtsam.Pose2()}, {X(0): 0.0})
    return sm


def test_gtsam_issue_1638_marginalizing_a_key_in_the_middle() -> None:
    """#1638 / PR #1890: a marginalizable key that is not at the end of the elimination order.

    A landmark whose timestamp is not refreshed expires while the poses that observe it (older
    and newer) stay; then a pose in the middle is given an old timestamp's worth of lag.
    """
    sm = _anchored(4.0)
    br = [0.05, 0.1]
    for k in range(1, 4):
        extra = [
            BearingRangeFactor(X(k), L(1), [np.arctan2(2.0, 3.0 - k), np.hypot(2.0, 3.0 - k)], br)
        ]
        vals = {L(1): np.array([3.0, 2.0])} if k == 1 else {}
        _odo_step(sm, k, float(k), extra, vals, {L(1): 1.0} if k == 1 else None)
    for k in range(4, 7):
        r = _odo_step(
            sm,
            k,
            float(k),
            [BearingRangeFactor(X(k), L(2), [0.5, 2.0], br)],
            {L(2): np.array([k + 1.7, 1.1])} if k == 4 else {},
            {L(2): float(k)},
        )
        if L(1) in r.marginalized_keys:
            # the landmark left while poses observing it (x2, x3) are still active
            assert not sm.is_marginalized(X(3))
    assert sm.is_marginalized(L(1))
    _invariants(sm)
    with pytest.raises(MarginalizedKeyError, match="l1"):
        sm.update([BearingRangeFactor(X(6), L(1), [0.1, 3.0], br)])
    _invariants(sm)


def test_gtsam_issue_1976_multi_key_landmark_factors_when_a_pose_leaves() -> None:
    """#1976 (smart factors): a landmark seen by every pose; poses leave one by one."""
    sm = _anchored(max_poses=3)
    for k in range(1, 12):
        extra = [
            BearingRangeFactor(
                X(k), L(0), [np.arctan2(5.0, 10.0 - k), np.hypot(5.0, 10.0 - k)], [0.05, 0.1]
            )
        ]
        r = _odo_step(sm, k, float(k), extra, {L(0): np.array([10.0, 5.0])} if k == 1 else {})
        assert not any(key == L(0) for key in r.marginalized_keys)
        _invariants(sm)
    # a pose with only a prior factor leaves too (PR #1795's SEGV case)
    assert sm.is_marginalized(X(0))
    np.testing.assert_allclose(sm.calculateEstimatePoint2(L(0)), [10.0, 5.0], atol=1e-6)


def test_gtsam_issues_1935_2567_keys_beyond_the_lag() -> None:
    """#1935 / #2567: map::at when timestamps exceed the lag.

    A landmark that arrives already older than the lag leaves in the same update; a time jump
    expires every state but the newest; the window then continues.
    """
    sm = _anchored(2.0)
    for k in range(1, 4):
        _odo_step(sm, k, float(k))
    r = _odo_step(
        sm,
        4,
        4.0,
        [BearingRangeFactor(X(4), L(5), [0.3, 2.0], [0.05, 0.1])],
        {L(5): np.array([4.0 + 2.0 * np.cos(0.3), 2.0 * np.sin(0.3)])},
        {L(5): -100.0},
    )
    assert L(5) in r.marginalized_keys
    _invariants(sm)
    r = _odo_step(sm, 5, 1000.0)  # a jump: everything but x5 expires
    assert set(sm.timestamps()) == {X(5)}
    _invariants(sm)
    for k in range(6, 10):
        _odo_step(sm, k, 1000.0 + k)
        _invariants(sm)
    with pytest.raises(MarginalizedKeyError, match="x3"):
        sm.update([OdometryFactor(X(3), X(9), [6, 0, 0], ODO)])


def test_gtsam_issue_1956_stationary_robot() -> None:
    """#1956: a robot that stands still; old factors leave, few constraints remain.

    Bearings from one spot give no parallax: the landmarks are held out (not an error) and
    leave with the poses that saw them; the window stays solvable; when the robot moves, new
    landmarks enter.
    """
    sm = _anchored(max_poses=4)
    for k in range(1, 15):
        extra = [BearingFactor(X(k), L(0), np.arctan2(3.0, 4.0), [0.02])]
        again = k == 1 or sm.is_marginalized(L(0))
        vals = {X(k): gtsam.Pose2(0, 0, 0)} | ({L(0): np.array([4.2, 2.9])} if again else {})
        r = sm.update(
            [OdometryFactor(X(k - 1), X(k), [0, 0, 0], ODO), *extra], vals, {X(k): float(k)}
        )
        assert L(0) in r.held_out_keys or sm.is_marginalized(L(0))
        _invariants(sm)
    # the landmark left with the pose that first saw it, and was re-admitted as a new track
    tracks = sm.track(L(0))
    assert tracks >= 2
    for k in range(15, 20):
        z = np.arctan2(3.0, 4.0 - (k - 14))
        extra = [BearingFactor(X(k), L(0), z, [0.02])]
        vals = {L(0): np.array([4.2, 2.9])} if sm.is_marginalized(L(0)) else {}
        sm.update(
            [OdometryFactor(X(k - 1), X(k), [1.0, 0, 0], ODO), *extra],
            {X(k): gtsam.Pose2(k - 14.0, 0, 0)} | vals,
            {X(k): float(k)},
        )
        _invariants(sm)
    assert sm.held_out_keys() == [] and sm.track(L(0)) >= tracks
    np.testing.assert_allclose(sm.calculateEstimatePoint2(L(0)), [4.0, 3.0], atol=0.05)


def test_missing_timestamp_in_a_time_window_loses_nothing() -> None:
    sm = _anchored(3.0)
    for k in range(1, 6):
        _odo_step(sm, k, float(k))
    before = full_state(sm)
    assert sm.state.prior is not None
    cases = [
        dict(
            newFactors=[OdometryFactor(X(5), X(6), [1, 0, 0], ODO)],
            newTheta={X(6): gtsam.Pose2(6, 0, 0)},
        ),
        dict(
            newFactors=[
                OdometryFactor(X(5), X(6), [1, 0, 0], ODO),
                BearingRangeFactor(X(6), L(1), [0.1, 2.0], [0.05, 0.1]),
            ],
            newTheta={X(6): gtsam.Pose2(6, 0, 0), L(1): np.array([8.0, 0.2])},
            timestamps={L(1): 6.0},  # a landmark may go without one (tests/test_dropin.py)
        ),
    ]
    for kwargs, missing in zip(cases, ("x6", "x6"), strict=True):
        with pytest.raises(TimestampError, match=f"{missing}: timestamp missing"):
            sm.update(**kwargs)
        assert full_state(sm) == before


def test_failure_after_marginalization_rolls_back_the_run_long_maps(
    running: Driver, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The marginalized kinds and track counts are shared with the update's working state
    (staged writes, not copied): a failure after marginalization wrote them restores them."""
    sm = running.smoother
    before = full_state(sm)
    step = running.stream.steps[running.k]
    factors, values, stamps = copy.deepcopy(running).inputs(step)
    check = smoother_module.check_finite_state
    seen: list[int] = []

    def failing_after_marginalization(st: Any, when: str, **kw: Any) -> None:
        check(st, when, **kw)
        if when == "after marginalization":
            seen.extend(k for k in st.marginalized if k not in sm_before_marginalized)
            raise SolverError("simulated divergence after marginalization")

    sm_before_marginalized = set(sm.state.marginalized)
    monkeypatch.setattr(smoother_module, "check_finite_state", failing_after_marginalization)
    with pytest.raises(SolverError, match="simulated"):
        sm.update(factors, values, stamps)
    assert seen, "the update marginalized nothing: the test would not test the rollback"
    assert full_state(sm) == before
    monkeypatch.undo()
    result = sm.update(factors, values, stamps)
    assert set(result.marginalized_keys) == set(seen)
    assert all(sm.is_marginalized(k) for k in seen)


def test_an_update_shares_the_run_long_maps_instead_of_copying_them(running: Driver) -> None:
    """The marginalized kinds and track counts grow with the run; an update works on them in
    place (staged), so its cost does not grow with the length of the run."""
    sm = running.smoother
    marginalized, tracks = sm.state.marginalized, sm.state.tracks
    n_before = len(marginalized)
    running.run(3)
    assert sm.state.marginalized is marginalized and sm.state.tracks is tracks
    assert len(marginalized) > n_before and not marginalized.pending and not tracks.pending
    twin = copy.deepcopy(sm)  # a copy is independent
    assert twin.state.marginalized is not marginalized
    assert dict(twin.state.marginalized) == dict(marginalized)
