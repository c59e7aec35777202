"""Map landmarks (design page section 9): prior-held states, loop closures, budget, checkpoints."""

from __future__ import annotations

import copy
import hashlib
import math
from pathlib import Path
from typing import Any

import gtsam
import numpy as np
import pytest
from _streams import Driver, L, X, hash_window_step, is_landmark, make_smoother, small_stream

from swf_gtsam.errors import (
    ConfigurationError,
    DuplicateKeyError,
    MarginalizedKeyError,
    TimestampError,
)
from swf_gtsam.factors import BearingRangeFactor, OdometryFactor, PriorFactor, StateKind
from swf_gtsam.window import SlidingWindowSmoother
from swf_gtsam.window.linear_system import StateLayout, accumulate, group_factors
from swf_gtsam.window.map import back_substitute, eliminate_map, parse_map_size, split_leaving
from swf_gtsam.window.marginal_prior import MarginalPrior

POLICIES = ("std", "pl", "oc")
WITH_INV = (*POLICIES, "inv")  # the map tests the invariant policy passes as well


class LagDriver(Driver):
    """A time-lag driver that stamps every landmark it has a factor on with the step's time."""

    def inputs(self, step: Any) -> tuple[list[Any], dict[int, Any], dict[int, float]]:
        factors, values, stamps = super().inputs(step)
        for f in factors:
            for key in f.keys:
                if is_landmark(key):
                    stamps[key] = float(step.time)
        return factors, values, stamps


def _fingerprint(policy: str, lag: bool, **kw: Any) -> tuple[str, int, dict[str, np.ndarray]]:
    """The run's bitwise digest, its marginalization count and the arrays of
    :data:`BEFORE_THE_MAP` (per-step error and newest pose, last estimate, last prior)."""
    stream = small_stream(90, seed=4)
    if lag:
        sm = SlidingWindowSmoother(12.0, linearization=policy, max_step=1.0, **kw)
        driver: Driver = LagDriver(stream, sm, window=10)
    else:
        sm = make_smoother(policy, **kw)
        driver = Driver(stream, sm)
    h = hashlib.sha256()
    marginalized = 0
    errors: list[float] = []
    newest: list[np.ndarray] = []

    def record(_k: int, result: Any) -> None:
        nonlocal marginalized
        marginalized += len(result.marginalized_keys)
        hash_window_step(h, sm, result)
        errors.append(float(result.error))
        newest.append(sm.state.estimate[max(sm.state.estimate)])  # x keys sort after l keys

    driver.run(callback=record)
    st = sm.state
    assert st.prior is not None
    arrays = {
        "err": np.array(errors),
        "newest": np.array(newest),
        "last": np.concatenate([st.estimate[k] for k in sorted(st.estimate)]),
        "prior_information": st.prior.information,
    }
    return h.hexdigest()[:16], marginalized, arrays


#: Per-step error and newest pose, the last estimate and the last prior of the same runs,
#: recorded in ``tests/data/map_size_zero_before_the_map.npz`` by running the code before map
#: landmarks existed (main at a0f506b; issues 18 and 20 changed the window's numbers before
#: it) on the same streams. Bitwise digests of these runs are not portable: a0f506b and the
#: current code give equal digests on one machine and numpy build and other (again equal)
#: digests elsewhere, so the recording is compared to rounding. 77 / 87 marginalizations.
BEFORE_THE_MAP = np.load(Path(__file__).parent / "data" / "map_size_zero_before_the_map.npz")


@pytest.mark.parametrize("policy", POLICIES)
@pytest.mark.parametrize("lag", [False, True])
def test_map_size_zero_is_the_code_before_the_map(policy: str, lag: bool) -> None:
    digest, marginalized, arrays = _fingerprint(policy, lag, map_size=0)
    assert marginalized == (87 if lag else 77)
    tag = f"{policy}_{'lag' if lag else 'count'}"
    for name, value in arrays.items():
        np.testing.assert_allclose(
            value, BEFORE_THE_MAP[f"{tag}_{name}"], rtol=1e-9, atol=1e-12, err_msg=name
        )
    assert _fingerprint(policy, lag)[0] == digest  # the default is 0, bitwise


def test_map_size_is_validated() -> None:
    assert parse_map_size("all") is None and parse_map_size(None) is None
    assert parse_map_size("7") == 7 and parse_map_size(0) == 0
    for bad in (-1, 1.5, "some", True):
        with pytest.raises(ConfigurationError, match="map_size"):
            SlidingWindowSmoother(max_poses=5, map_size=bad)  # type: ignore[arg-type]


def test_split_leaving_keeps_the_most_recently_seen() -> None:
    seen = {1: 5, 2: 9, 3: 1, 4: 7, 5: 9, 6: 3}
    # leaving 1, 2, 6 (6 is held out: not eligible); map holds 3 and 4; budget 2
    to_map, for_good, evicted = split_leaving([6, 2, 1], {1, 2}, {3, 4}, seen, 2)
    assert to_map == [2] and for_good == [6, 1] and evicted == [3]
    assert split_leaving([6, 2, 1], {1, 2}, {3, 4}, seen, None) == ([2, 1], [6], [])
    assert split_leaving([6, 2, 1], {1, 2}, {3, 4}, seen, 0) == ([], [6, 2, 1], [])
    # ties of last_seen: the lowest key leaves first
    assert split_leaving([5, 2], {2, 5}, set(), seen, 1) == ([5], [2], [])


def _random_prior(rng: np.random.Generator) -> MarginalPrior:
    kinds = (StateKind.POSE, StateKind.POINT, StateKind.POSE, StateKind.POINT, StateKind.POINT)
    keys = (10, 11, 12, 13, 14)
    n = sum(k.dim for k in kinds)
    M = rng.normal(size=(n + 4, n))
    x_lin = {k: rng.normal(size=kind.dim) for k, kind in zip(keys, kinds, strict=True)}
    x_lin[10][2] = 3.1
    breve = {k: v + 0.1 for k, v in x_lin.items()}
    return MarginalPrior(keys, kinds, M.T @ M, rng.normal(size=n), x_lin, breve, constant=2.5)


def test_eliminating_the_map_block_is_the_exact_minimum_over_it() -> None:
    rng = np.random.default_rng(5)
    prior = _random_prior(rng)
    wp = eliminate_map(prior, {11, 14})
    assert wp.prior.keys == (10, 12, 13) and wp.map_keys == (11, 14)
    assert wp.prior.prior_estimates[12] is prior.prior_estimates[12]
    estimate = {
        k: v + rng.normal(scale=0.3, size=v.shape) for k, v in prior.expansion_point.items()
    }
    estimate[10][2] = -3.1  # the heading difference wraps
    # the map landmarks that minimise the full prior with the window states fixed
    x_d = back_substitute(wp, estimate)
    cols_d = np.r_[3:5, 10:12]
    cols_w = np.r_[0:3, 5:10]
    dx = prior.delta(estimate)
    A, b = prior.information, prior.gradient
    dx_d = np.linalg.solve(
        A[np.ix_(cols_d, cols_d)], -(b[cols_d] + A[np.ix_(cols_d, cols_w)] @ dx[cols_w])
    )
    np.testing.assert_allclose(x_d[11], prior.expansion_point[11] + dx_d[:2], atol=1e-12, rtol=0)
    np.testing.assert_allclose(x_d[14], prior.expansion_point[14] + dx_d[2:], atol=1e-12, rtol=0)
    # the reduced prior's cost at the window estimate is the full prior's at that minimum
    full = {**estimate, **x_d}
    assert (
        abs(wp.prior.linearize(estimate, local=False)[2] - prior.linearize(full, local=False)[2])
        < 1e-10
    )
    # and its information is the inverse of the window block of the full covariance
    cov = np.linalg.inv(A)
    np.testing.assert_allclose(
        np.linalg.inv(wp.prior.information), cov[np.ix_(cols_w, cols_w)], atol=1e-9, rtol=1e-9
    )


def _window_estimates(sm: SlidingWindowSmoother) -> dict[int, np.ndarray]:
    st = sm.state
    return {k: v.copy() for k, v in st.estimate.items() if k not in st.map_keys}


@pytest.mark.parametrize("policy", WITH_INV)
def test_the_map_changes_no_other_estimate_until_a_map_landmark_is_seen_again(policy: str) -> None:
    stream = small_stream(200, seed=1)
    plain = Driver(stream, make_smoother(policy))
    mapped = Driver(stream, make_smoother(policy, map_size=None))
    worst, steps, entered = 0.0, 0, 0
    for _ in range(len(stream)):
        plain.run(1)
        mapped.run(1)
        result = mapped.results[-1]
        if result.reactivated_keys:
            break
        entered += len(result.map_entered_keys)
        a, b = _window_estimates(plain.smoother), _window_estimates(mapped.smoother)
        assert a.keys() == b.keys()
        worst = max(worst, max(float(np.max(np.abs(a[k] - b[k]))) for k in a))
        steps += 1
        assert plain.results[-1].marginalized_keys == tuple(
            k for k in mapped.results[-1].marginalized_keys
        ) or not set(mapped.results[-1].marginalized_keys) & set(mapped.smoother.map_keys())
    assert steps > 100 and entered > 10  # the comparison covered a long stretch with a map
    assert worst < 1e-8, worst
    # the map landmarks are states: in calculateEstimate, not in active_keys
    sm = mapped.smoother
    keys = set(sm.calculateEstimate().keys())
    assert set(sm.map_keys()) <= keys and not set(sm.map_keys()) & set(sm.active_keys())


def _loop(
    map_size: int | None,
    policy: str = "std",
    steps: int = 27,
    max_update_step: float | None = None,
) -> tuple[SlidingWindowSmoother, dict[str, Any]]:
    """A scripted loop: a landmark seen at the start, lost, and seen again two laps later.

    The robot drives a circle of 12 poses per lap (true turn 30 degrees a step) and its
    odometry overstates every turn by 0.03 rad, so dead reckoning drifts; landmark ``A`` near
    the start is seen at steps 0-2 and again at steps 24-26. Time-lag window of 3 s; ``A`` is
    stamped when seen at 0-2 (and when it needs a new value). ``max_update_step``: the
    smoother's (None: the policy's; inv caps an update's change at 0.5).
    """
    sm = SlidingWindowSmoother(
        3.0, linearization=policy, map_size=map_size, max_update_step=max_update_step
    )
    a = L(0)
    true_a = np.array([5.0, 3.0])
    turn = np.pi / 6
    length = 2 * 8.0 * np.sin(turn / 2)
    truth = []
    pose = np.array([0.0, 0.0, turn / 2])
    for _ in range(steps):
        truth.append(pose.copy())
        c, s = np.cos(pose[2]), np.sin(pose[2])
        pose = np.array([pose[0] + c * length, pose[1] + s * length, pose[2] + turn])
    odo_noise = gtsam.noiseModel.Diagonal.Sigmas([0.05, 0.05, 0.01])
    meas_noise = gtsam.noiseModel.Diagonal.Sigmas([0.01, 0.05])
    estimate = truth[0].copy()
    info: dict[str, Any] = {"truth": truth, "errors": {}, "results": {}}
    for k in range(steps):
        factors: list[Any] = []
        values: dict[int, Any] = {}
        stamps = {X(k): float(k)}
        if k == 0:
            factors.append(PriorFactor(X(0), truth[0], np.full(3, 1e-3)))
        else:
            u = np.array([length, 0.0, turn + 0.03])
            factors.append(OdometryFactor(X(k - 1), X(k), u, odo_noise))
            c, s = np.cos(estimate[2]), np.sin(estimate[2])
            estimate = np.array(
                [estimate[0] + c * length, estimate[1] + s * length, estimate[2] + u[2]]
            )
        values[X(k)] = gtsam.Pose2(*estimate)
        if k <= 2 or k >= 24:
            d = true_a - truth[k][:2]
            z = [np.arctan2(d[1], d[0]) - truth[k][2], float(np.hypot(*d))]
            factors.append(BearingRangeFactor(X(k), a, z, meas_noise))
            if k <= 2:
                stamps[a] = float(k)
            if not sm.holds(a):  # a new value only where the smoother holds no state for A
                cz, sz = np.cos(estimate[2] + z[0]), np.sin(estimate[2] + z[0])
                values[a] = estimate[:2] + z[1] * np.array([cz, sz])
                stamps[a] = float(k)
            elif a in sm.map_keys():
                info["before_closure"] = (
                    sm.calculateEstimatePoint2(a),
                    sm.prior_estimates()[a],
                )
        result = sm.update(factors, values, stamps)
        info["results"][k] = result
        estimate = sm.calculateEstimateVector(X(k))
        info["errors"][k] = float(np.linalg.norm(estimate[:2] - truth[k][:2]))
    return sm, info


@pytest.mark.parametrize("policy", WITH_INV)
def test_a_loop_closure_reactivates_the_same_key_and_lowers_the_error(policy: str) -> None:
    # uncapped (inv's default cap spreads the closure over updates: the next test)
    mapped, with_map = _loop(None, policy, max_update_step=math.inf)
    plain, without = _loop(0, policy, max_update_step=math.inf)
    a = L(0)
    went = [k for k, r in with_map["results"].items() if a in r.map_entered_keys]
    back = [k for k, r in with_map["results"].items() if a in r.reactivated_keys]
    assert went == [6] and back == [24]  # stamped at 2, older than 6 - 3 at step 6
    assert mapped.track(a) == 0 and plain.track(a) == 1  # same key, same track
    assert a in without["results"][6].marginalized_keys
    assert not plain.map_keys() and a not in mapped.map_keys()
    # until the closure the map changes nothing; then the newest pose's error falls
    for k in range(24):
        assert with_map["errors"][k] == pytest.approx(without["errors"][k], abs=1e-8)
    assert with_map["errors"][23] > 2.0
    for k in (24, 25, 26):
        assert with_map["errors"][k] < 0.5 * without["errors"][k]
    # the re-activated landmark's timestamp: the newest pose of its new factors
    assert mapped.timestamps()[a] == 24.0
    # the reported offset of the Jacobian point PL/OC use (x_breve) from the estimate
    estimate, breve = with_map["before_closure"]
    offset = with_map["results"][24].reactivated_prior_offsets[a]
    assert offset == pytest.approx(float(np.linalg.norm(estimate - breve)), rel=0, abs=1e-12)


def test_inv_spreads_the_closure_over_capped_updates() -> None:
    """inv's default cap (0.5 m / rad per update): the closing updates end at the cap, and the
    newest pose's error falls at each of them, below the run without the map."""
    _, with_map = _loop(None, "inv")
    _, without = _loop(0, "inv")
    assert [with_map["results"][k].stop_rule for k in (24, 25, 26)] == ["max_update_step"] * 3
    errors = [with_map["errors"][k] for k in (23, 24, 25, 26)]
    assert all(b < a for a, b in zip(errors, errors[1:], strict=False))
    assert all(with_map["errors"][k] < without["errors"][k] for k in (24, 25, 26))
    _, uncapped = _loop(None, "inv", max_update_step=math.inf)
    assert uncapped["errors"][24] < with_map["errors"][24]  # the cap slows the closure


def test_map_landmark_errors_leave_the_smoother_unchanged() -> None:
    sm, _ = _loop(None, "oc", steps=10)
    a = L(0)
    assert sm.map_keys() == [a] and sm.holds(a) and not sm.is_marginalized(a)
    before = copy.deepcopy(sm.state)
    prior = sm.state.prior
    with pytest.raises(DuplicateKeyError, match="map landmark"):
        sm.update([], {a: np.array([5.0, 3.0])}, {a: 10.0})
    with pytest.raises(TimestampError, match="map landmark"):
        sm.update([], None, {a: 10.5})
    with pytest.raises(MarginalizedKeyError):
        sm.update([], {X(0): gtsam.Pose2()}, {X(0): 11.0})
    st = sm.state
    assert st.estimate.keys() == before.estimate.keys()
    assert all(np.array_equal(st.estimate[k], before.estimate[k]) for k in before.estimate)
    assert st.map_keys == before.map_keys and st.timestamps == before.timestamps
    assert st.prior is prior and st.sequence == before.sequence


def test_beyond_the_budget_the_least_recently_seen_leave_for_good() -> None:
    """Four landmarks seen once each at steps 0-3 expire one a step; the map keeps two."""
    sm = SlidingWindowSmoother(3.0, linearization="std", map_size=2)
    noise = gtsam.noiseModel.Diagonal.Sigmas([0.01, 0.05])
    odo = gtsam.noiseModel.Diagonal.Sigmas([0.05, 0.05, 0.01])
    log = []
    for k in range(9):
        factors: list[Any] = [
            PriorFactor(X(0), [0.0, 0.0, 0.0], np.full(3, 1e-3))
            if k == 0
            else OdometryFactor(X(k - 1), X(k), [1.0, 0.0, 0.0], odo)
        ]
        values: dict[int, Any] = {X(k): gtsam.Pose2(float(k), 0.0, 0.0)}
        stamps = {X(k): float(k)}
        if k <= 3:
            factors.append(BearingRangeFactor(X(k), L(k), [np.pi / 4, np.sqrt(8.0)], noise))
            values[L(k)] = np.array([k + 2.0, 2.0])
            stamps[L(k)] = float(k)
        result = sm.update(factors, values, stamps)
        log.append(
            (result.map_entered_keys, [x for x in result.marginalized_keys if is_landmark(x)])
        )
        assert len(sm.map_keys()) <= 2
    assert log[4] == ((L(0),), [])
    assert log[5] == ((L(1),), [])
    assert log[6] == ((L(2),), [L(0)])  # L0 was seen longest ago
    assert log[7] == ((L(3),), [L(1)])
    assert sm.map_keys() == [L(2), L(3)] and sm.is_marginalized(L(0))
    # an evicted landmark needs a new value (a new track); a map landmark needs none
    k = 9
    step = [OdometryFactor(X(k - 1), X(k), [1.0, 0.0, 0.0], odo)]
    with pytest.raises(MarginalizedKeyError, match="new track"):
        sm.update(
            step + [BearingRangeFactor(X(k), L(0), [2.5, 7.3], noise)],
            {X(k): gtsam.Pose2(9.0, 0.0, 0.0)},
            {X(k): 9.0},
        )
    result = sm.update(
        step
        + [
            BearingRangeFactor(X(k), L(0), [2.5, 7.3], noise),
            BearingRangeFactor(X(k), L(3), [2.6, 6.3], noise),
        ],
        {X(k): gtsam.Pose2(9.0, 0.0, 0.0), L(0): np.array([2.0, 2.0])},
        {X(k): 9.0, L(0): 9.0},
    )
    assert result.reactivated_keys == (L(3),) and sm.track(L(0)) == 1 and sm.track(L(3)) == 0
    assert sm.map_keys() == [L(2)]


@pytest.mark.parametrize("rule", ["with_prior", "earliest"])
def test_the_cap_still_bounds_the_window_landmarks_with_a_map(rule: str) -> None:
    stream = small_stream(300, seed=1)
    sm = make_smoother("oc", map_size=None, old_landmark_rule=rule)
    plain = make_smoother("oc", old_landmark_rule=rule)
    driver, reference = Driver(stream, sm), Driver(stream, plain)
    reactivated = 0
    for _ in range(len(stream)):
        driver.run(1)
        reference.run(1)
        reactivated += len(driver.results[-1].reactivated_keys)
        window = [k for k in sm.active_keys() if is_landmark(k) and k not in sm.held_out_keys()]
        ref = [k for k in plain.active_keys() if is_landmark(k) and k not in plain.held_out_keys()]
        assert len(window) <= 10 and len(ref) <= 10  # map landmarks are not counted
        assert not set(sm.map_keys()) & set(sm.active_keys())
    assert reactivated > 10


def _full_hessian(sm: SlidingWindowSmoother) -> tuple[np.ndarray, StateLayout]:
    """Window factors (policy Jacobian points) + the full marginal prior, map landmarks included."""
    st = sm.state
    solve = sm.getOrdering()
    keys = tuple(int(solve.at(i)) for i in range(solve.size())) + tuple(sorted(st.map_keys))
    layout = StateLayout(keys, tuple(st.kinds[k] for k in keys))
    x_hat = layout.stack(st.estimate)
    points = {**st.estimate, **sm.jacobian_points()}
    x_star = layout.stack(points)
    factors = [f for f in st.factors.values() if st.held_out.isdisjoint(f.keys)]
    H, _, _ = accumulate(group_factors(factors, layout), layout, x_hat, x_star, local=True)
    g = np.zeros(layout.size)
    assert st.prior is not None
    st.prior.add_to(H, g, layout, x_hat, local=True)
    return H, layout


@pytest.mark.parametrize("policy", POLICIES)
def test_map_covariance_is_the_block_of_the_inverse_full_hessian(policy: str) -> None:
    stream = small_stream(140, seed=1)
    sm = make_smoother(policy, map_size=None)
    Driver(stream, sm).run()
    assert len(sm.map_keys()) > 10
    H, layout = _full_hessian(sm)
    cov = np.linalg.inv(H)
    wanted = sm.map_keys()[:5] + [X(139)]
    got = sm.marginal_covariances(wanted)
    for key in wanted:
        cols = layout.columns(key)
        np.testing.assert_allclose(got[key], cov[cols, cols], rtol=1e-7, atol=1e-12)
        np.testing.assert_allclose(sm.marginalCovariance(key), got[key], rtol=1e-9, atol=1e-14)


def test_map_covariance_agrees_with_gtsam_marginals() -> None:
    """GTSAM eliminates the window's factors (linearized by GTSAM) and the full prior itself."""
    sm, _ = _loop(None, "std", steps=10)
    st = sm.state
    assert st.prior is not None and len(st.prior.keys) <= 3 and sm.map_keys() == [L(0)]
    values = sm.calculateEstimate()
    graph = gtsam.GaussianFactorGraph()
    for f in st.factors.values():
        graph.push_back(f.as_gtsam().linearize(values))
    A, grad, _ = st.prior.linearize(st.estimate, local=True)
    R = np.linalg.cholesky(A).T  # A = R^T R
    r = np.linalg.solve(R.T, grad)
    blocks: list[Any] = []
    offset = 0
    for key, kind in zip(st.prior.keys, st.prior.kinds, strict=True):
        blocks += [key, R[:, offset : offset + kind.dim]]
        offset += kind.dim
    graph.push_back(gtsam.JacobianFactor(*blocks, -r, gtsam.noiseModel.Unit.Create(R.shape[0])))
    marginals = gtsam.Marginals(graph, values)
    for key in [L(0), *sm.active_keys()]:
        np.testing.assert_allclose(
            sm.marginalCovariance(key), marginals.marginalCovariance(key), rtol=1e-8, atol=1e-12
        )


def test_a_landmark_can_go_to_the_map_while_no_pose_leaves() -> None:
    """The cap sends a landmark to the map in an update that marginalizes nothing."""
    noise = gtsam.noiseModel.Diagonal.Sigmas([0.01, 0.05])
    odo = gtsam.noiseModel.Diagonal.Sigmas([0.05, 0.05, 0.01])
    smoothers = [
        SlidingWindowSmoother(max_poses=10, max_landmarks=1, linearization="std", map_size=m)
        for m in (0, None)
    ]
    for sm in smoothers:
        for k in range(4):
            factors: list[Any] = [
                PriorFactor(X(0), [0.0, 0.0, 0.0], np.full(3, 1e-3))
                if k == 0
                else OdometryFactor(X(k - 1), X(k), [1.0, 0.0, 0.0], odo)
            ]
            values: dict[int, Any] = {X(k): gtsam.Pose2(float(k), 0.0, 0.0)}
            lm = L(0) if k < 2 else L(1)
            factors.append(BearingRangeFactor(X(k), lm, [np.pi / 4, 3.0], noise))
            if k in (0, 2):
                values[lm] = np.array([k + 2.1, 2.1])
            result = sm.update(factors, values)
        del result
    plain, mapped = smoothers
    assert mapped.map_keys() == [L(0)] and plain.is_marginalized(L(0))
    assert not mapped.is_marginalized(X(0))  # no pose left
    for key in plain.active_keys():
        np.testing.assert_allclose(
            mapped.calculateEstimateVector(key), plain.calculateEstimateVector(key), atol=1e-9
        )
