"""Property tests (hypothesis, derandomized, bounded sizes) on random small streams.

Random odometry and landmark measurements, random garbage updates injected between them:

- the only exceptions are ``SwfError`` subclasses, and a failed update changes nothing;
- estimates stay finite, marginal covariances are symmetric positive definite;
- with a window that marginalizes nothing, std / PL / OC agree exactly with each other and
  with the batch MAP solution.
"""

from __future__ import annotations

import copy
from typing import Any

import gtsam
import numpy as np
from _streams import L, X
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_robustness import full_state

from swf_gtsam import SwfError
from swf_gtsam.batch import BatchMap
from swf_gtsam.errors import SolverError
from swf_gtsam.factors import (
    BearingFactor,
    BearingRangeFactor,
    OdometryFactor,
    PriorFactor,
    RangeFactor,
    StateKind,
)
from swf_gtsam.window import SlidingWindowSmoother

SETTINGS = settings(
    derandomize=True,
    max_examples=15,
    deadline=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)
Q = [0.05, 0.05, 0.02]
GARBAGE = (
    "nan_measurement",
    "unknown_key",
    "duplicate_value",
    "backwards_time",
    "wrong_type",
    "bad_key",
    "nan_value",
    "unknown_factor",
    "bad_noise",
    "free_pose",
    "bad_remove",
    "marginalized_pose",
)


def _compose(p: np.ndarray, u: np.ndarray) -> np.ndarray:
    c, s = np.cos(p[2]), np.sin(p[2])
    return np.array([p[0] + c * u[0] - s * u[1], p[1] + s * u[0] + c * u[1], p[2] + u[2]])


def _measure(kind: str, pose: np.ndarray, lm: np.ndarray, rng: np.random.Generator) -> Any:
    d = lm - pose[:2]
    c, s = np.cos(pose[2]), np.sin(pose[2])
    rel = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
    b = float(np.arctan2(rel[1], rel[0]) + rng.normal(0, 0.01))
    r = float(np.linalg.norm(rel) + rng.normal(0, 0.02))
    return b, max(r, 0.05)


@st.composite
def streams(
    draw: Any, max_steps: int = 8, kinds: tuple[str, ...] = ("bearing", "range", "bearing_range")
) -> dict[str, Any]:
    n = draw(st.integers(3, max_steps))
    n_lm = draw(st.integers(1, 4))
    odo = [
        [draw(st.floats(0.3, 1.5)), draw(st.floats(-0.2, 0.2)), draw(st.floats(-0.4, 0.4))]
        for _ in range(n - 1)
    ]
    lms = [[draw(st.floats(-3, 8)), draw(st.floats(2, 6))] for _ in range(n_lm)]
    lm_kinds = [draw(st.sampled_from(kinds)) for _ in range(n_lm)]
    seen = [[draw(st.booleans()) for _ in range(n_lm)] for _ in range(n)]
    garbage = [draw(st.sampled_from((None, None, *GARBAGE))) for _ in range(n)]
    return {
        "n": n,
        "odo": odo,
        "lms": lms,
        "kinds": lm_kinds,
        "seen": seen,
        "garbage": garbage,
        "seed": draw(st.integers(0, 2**16)),
    }


def _factor(kind: str, k: int, i: int, z: tuple[float, float]) -> Any:
    if kind == "bearing":
        return BearingFactor(X(k), L(i), z[0], [0.02])
    if kind == "range":
        return RangeFactor(X(k), L(i), z[1], [0.05])
    return BearingRangeFactor(X(k), L(i), list(z), [0.02, 0.05])


def _garbage(kind: str, sm: SlidingWindowSmoother, k: int) -> dict[str, Any]:
    newest, nxt = X(k), X(k + 1000)
    est = sm.state.estimate
    if kind == "nan_measurement":
        return dict(
            newFactors=[OdometryFactor(newest, nxt, [np.nan, 0, 0], Q)],
            newTheta={nxt: gtsam.Pose2()},
        )
    if kind == "unknown_key":
        return dict(newFactors=[BearingFactor(newest, L(999), 0.1, [0.1])])
    if kind == "duplicate_value":
        return dict(newTheta={newest: gtsam.Pose2(*est[newest])})
    if kind == "backwards_time":
        return dict(
            newFactors=[OdometryFactor(newest, nxt, [1, 0, 0], Q)],
            newTheta={nxt: gtsam.Pose2()},
            timestamps={nxt: -1.0},
        )
    if kind == "wrong_type":
        return dict(
            newFactors=[OdometryFactor(newest, nxt, [1, 0, 0], Q)],
            newTheta={nxt: np.array([1.0, 2.0])},
        )
    if kind == "bad_key":
        return dict(newTheta={-3: np.array([1.0, 2.0])})
    if kind == "nan_value":
        return dict(
            newFactors=[OdometryFactor(newest, nxt, [1, 0, 0], Q)],
            newTheta={nxt: [np.inf, 0.0, 0.0]},
        )
    if kind == "unknown_factor":
        g = gtsam.NonlinearFactorGraph()
        g.push_back(gtsam.PriorFactorPose3(nxt, gtsam.Pose3(), gtsam.noiseModel.Unit.Create(6)))
        return dict(newFactors=g)
    if kind == "bad_noise":
        g = gtsam.NonlinearFactorGraph()
        g.push_back(
            gtsam.BetweenFactorPose2(
                newest, nxt, gtsam.Pose2(), gtsam.noiseModel.Diagonal.Sigmas([np.nan, 1, 1])
            )
        )
        return dict(newFactors=g, newTheta={nxt: gtsam.Pose2()})
    if kind == "free_pose":
        return dict(newTheta={nxt: gtsam.Pose2()})  # no factor: indeterminate
    if kind == "bad_remove":
        return dict(factorsToRemove=[10**6])
    gone = [q for q, kd in sm.state.marginalized.items() if kd is StateKind.POSE]
    key = gone[0] if gone else X(5000)
    return dict(newFactors=[OdometryFactor(key, newest, [1, 0, 0], Q)])


def _drive(
    case: dict[str, Any], policy: str, max_poses: int, batch: BatchMap | None = None
) -> SlidingWindowSmoother:
    rng = np.random.default_rng(case["seed"])
    sm = SlidingWindowSmoother(max_poses=max_poses, linearization=policy, max_step=1.0)
    truth = [np.zeros(3)]
    for u in case["odo"]:
        truth.append(_compose(truth[-1], np.asarray(u)))
    lms = [np.asarray(p) for p in case["lms"]]
    entered: set[int] = set()
    newest = X(0)  # the newest pose the smoother holds (a failed update adds none)
    for k in range(case["n"]):
        if k == 0:
            factors: list[Any] = [PriorFactor(X(0), [0, 0, 0], [1e-3] * 3)]
            values: dict[int, Any] = {X(0): np.zeros(3)}
        else:
            u = np.asarray(case["odo"][k - 1]) + rng.normal(0, 0.01, 3)
            factors = [OdometryFactor(newest, X(k), u, Q)]
            values = {X(k): _compose(sm.state.estimate[newest], u)}
        for i, lm in enumerate(lms):
            if not case["seen"][k][i]:
                continue
            if i not in entered or sm.is_marginalized(L(i)):
                # a marginalized landmark is re-admitted with a new value, as the API asks
                # (e.g. a held-out landmark that left with its only observing pose)
                values[L(i)] = lm + rng.normal(0, 0.3, 2)
                entered.add(i)
            factors.append(_factor(case["kinds"][i], k, i, _measure("", truth[k], lm, rng)))
        before = full_state(sm)
        try:
            sm.update(factors, values, {X(k): float(k)})
        except SwfError:
            assert full_state(sm) == before
            entered -= {i for i in range(len(lms)) if L(i) in values}
            if k == 0:
                raise
            continue
        newest = X(k)
        if batch is not None:
            batch.add(
                factors,
                [
                    (
                        key,
                        StateKind.POSE if np.size(v) == 3 else StateKind.POINT,
                        np.asarray(v, dtype=float),
                    )
                    for key, v in values.items()
                ],
            )
        _check_sane(sm)
        if case["garbage"][k] is not None:
            before = full_state(sm)
            try:
                sm.update(**_garbage(case["garbage"][k], sm, k))
            except SwfError:
                pass
            else:
                raise AssertionError(f"garbage {case['garbage'][k]} accepted")
            assert full_state(sm) == before
    return sm


def _check_sane(sm: SlidingWindowSmoother) -> None:
    st_ = sm.state
    for x in st_.estimate.values():
        assert np.all(np.isfinite(x))
    for k in st_.kinds:
        if k in st_.held_out:
            continue
        c = sm.marginalCovariance(k)
        assert np.all(np.isfinite(c))
        np.testing.assert_allclose(c, c.T, rtol=0, atol=1e-12 * max(1.0, np.abs(c).max()))
        assert np.linalg.eigvalsh(c)[0] > 0


@SETTINGS
@given(case=streams(), policy=st.sampled_from(["std", "pl", "oc"]), window=st.integers(2, 4))
def test_random_streams_with_garbage_only_raise_named_errors(
    case: dict[str, Any], policy: str, window: int
) -> None:
    _drive(case, policy, window)  # marginalizing window: priors, re-admissions, held-out


@SETTINGS
@given(case=streams(max_steps=6), unique=st.booleans())
def test_policies_agree_with_batch_when_nothing_is_marginalized(
    case: dict[str, Any], unique: bool
) -> None:
    """Exactly equal policies; batch MAP equal where the MAP is unique and well conditioned.

    Bearing-only or range-only landmarks from a short path can have several nearby minima, so
    the batch comparison uses bearing-range landmarks (``unique``); the policy comparison uses
    every kind.
    """
    if unique:
        case = case | {"kinds": ["bearing_range"] * len(case["kinds"])}
    batch = BatchMap(max_iterations=100, tolerance=1e-12)
    results = {}
    for policy in ("std", "pl", "oc"):
        results[policy] = _drive(case, policy, 100, batch if policy == "std" else None)
    a = results["std"].state
    assert a.prior is None and not a.marginalized
    for policy in ("pl", "oc"):
        b = results[policy].state
        assert list(b.estimate) == list(a.estimate)
        for k in a.estimate:
            assert b.estimate[k].tobytes() == a.estimate[k].tobytes(), (policy, k)
    sm = copy.deepcopy(results["std"])
    if a.held_out or not unique:
        return  # batch has no notion of held-out landmarks (they are under-constrained)
    # converge the window fully (the stream's last update may have hit the iteration limit)
    for _ in range(3):
        sm.update([], {})
    try:
        batch.optimize()
    except SolverError:
        return  # nearly degenerate geometry (e.g. two bearings, tiny baseline): no batch MAP
    for k, x in sm.state.estimate.items():
        np.testing.assert_allclose(x, batch.estimate[k], atol=1e-6, rtol=0)
