"""OC / ``inv`` on generic factors: relative ones at the policy's points, absolute ones at PL's.

A factor invariant to a global rigid motion (relative) takes OC's constraint-graph points
(``inv``: the current estimate in its coordinates); an absolute one (prior, GPS-like position,
world-frame difference) takes PL's points ``x_breve`` (design page section 10). The rule
(:func:`~swf_gtsam.factors.gtsam_factor.classify_relative`): declared, else by GTSAM type, else
a seeded rigid-motion test at admission. GTSAM priors count as anchoring terms for the
anchor-free prior (design page section 3).
"""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np
import pytest

from swf_gtsam.factors import gtsam_factor
from swf_gtsam.factors.gtsam_factor import GtsamFactor
from swf_gtsam.simulation.pose3 import pose3_stream
from swf_gtsam.window import SlidingWindowSmoother
from tests._streams import L, X

N = gtsam.noiseModel
ODO = N.Diagonal.Sigmas([0.05, 0.05, 0.02])
BR = N.Diagonal.Sigmas([0.05, 0.1])
GPS = N.Isotropic.Sigma(2, 0.3)
#: the GPS antenna in the body frame: its Jacobian on the heading depends on the point
LEVER = np.array([0.5, 0.3])
J = np.array([[0.0, -1.0], [1.0, 0.0]])


def _rotation(phi: float) -> np.ndarray:
    c, s = np.cos(phi), np.sin(phi)
    return np.array([[c, -s], [s, c]])


def _lever_gps(measured: np.ndarray, log: list[np.ndarray] | None = None) -> Any:
    """A user's GPS with a lever arm: ``e = p + C(phi) l - z`` (absolute), GTSAM's chart.

    With ``x Exp([du; dw])``: ``dp = C(phi) du``, ``dphi = dw``, so
    ``e_D_local = [C(phi), C(phi) J l]``. ``log`` gets the pose of every Jacobian request.
    """

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: Any) -> np.ndarray:
        pose = values.atPose2(this.keys()[0])
        R = _rotation(pose.theta())
        if H is not None:
            if log is not None:
                log.append(np.array([pose.x(), pose.y(), pose.theta()]))
            H[0] = np.hstack([R, (R @ J @ LEVER)[:, None]])
        return np.array([pose.x(), pose.y()]) + R @ LEVER - measured

    return error


def _relative_pose(
    a: int, b: int, measured: gtsam.Pose2, log: list[tuple[np.ndarray, np.ndarray]] | None = None
) -> Any:
    """A user's relative-pose factor (a ``CustomFactor``): GTSAM's ``BetweenFactorPose2`` inside."""
    inner = gtsam.BetweenFactorPose2(a, b, measured, N.Unit.Create(3))

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: Any) -> np.ndarray:
        if H is not None:
            if log is not None:
                pa, pb = values.atPose2(a), values.atPose2(b)
                log.append(
                    (np.array([pa.x(), pa.y(), pa.theta()]), np.array([pb.x(), pb.y(), pb.theta()]))
                )
            A = np.asarray(inner.linearize(values).jacobian()[0])
            H[0], H[1] = A[:, :3], A[:, 3:]
        return np.asarray(inner.unwhitenedError(values), dtype=float)

    return error


def test_the_lever_gps_jacobian_is_its_derivative_in_gtsams_chart() -> None:
    z = np.array([1.0, 2.0])
    f = gtsam.CustomFactor(GPS, [X(0)], _lever_gps(z))
    pose = gtsam.Pose2(0.3, -1.2, 0.7)
    values = gtsam.Values()
    values.insert(X(0), pose)
    A = np.linalg.solve(np.eye(2) / 0.3, np.asarray(f.linearize(values).jacobian()[0]))
    numeric = np.zeros((2, 3))
    for i in range(3):
        step = np.zeros(3)
        step[i] = 1e-6
        up, down = gtsam.Values(), gtsam.Values()
        up.insert(X(0), pose.retract(step))
        down.insert(X(0), pose.retract(-step))
        numeric[:, i] = (f.unwhitenedError(up) - f.unwhitenedError(down)) / 2e-6
    np.testing.assert_allclose(A, numeric, atol=1e-8)


def _stream(
    n: int,
    gps_every: int | None,
    gps_log: dict[int, list[np.ndarray]] | None = None,
    rel_log: dict[tuple[int, int], list[tuple[np.ndarray, np.ndarray]]] | None = None,
    seed: int = 4,
) -> list[tuple[gtsam.NonlinearFactorGraph, gtsam.Values, float, int]]:
    """Odometry, bearing-range landmarks, a user's relative-pose CustomFactor per step and (every
    ``gps_every`` poses, or only on ``X(2)`` for ``gps_every=0``) a lever-arm GPS CustomFactor."""
    rng = np.random.default_rng(seed)
    truth = [gtsam.Pose2(0.0, 0.0, 0.0)]
    for _ in range(1, n):
        truth.append(truth[-1].compose(gtsam.Pose2(1.0, 0.0, 0.25)))
    steps = []
    for k in range(n):
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        noisy = gtsam.Pose2(0.05 * rng.normal(), 0.05 * rng.normal(), 0.02 * rng.normal())
        if k == 0:
            graph.add(gtsam.PriorFactorPose2(X(0), truth[0], ODO))
        else:
            u = truth[k - 1].between(truth[k]).compose(noisy)
            graph.add(gtsam.BetweenFactorPose2(X(k - 1), X(k), u, ODO))
            log = None if rel_log is None else rel_log.setdefault((k - 1, k), [])
            graph.add(
                gtsam.CustomFactor(ODO, [X(k - 1), X(k)], _relative_pose(X(k - 1), X(k), u, log))
            )
        with_gps = (gps_every == 0 and k == 2) or (bool(gps_every) and k % gps_every == 0)
        if gps_every is not None and with_gps:
            t = truth[k]
            z = np.array([t.x(), t.y()]) + _rotation(t.theta()) @ LEVER + 0.2 * rng.normal(size=2)
            log2 = None if gps_log is None else gps_log.setdefault(k, [])
            graph.add(gtsam.CustomFactor(GPS, [X(k)], _lever_gps(z, log2)))
        values.insert(X(k), truth[k].compose(gtsam.Pose2(0.1, -0.1, 0.05)))
        landmark = np.array([truth[k].x(), truth[k].y()]) + np.array([0.5, 2.0])
        values.insert(L(k), landmark + 0.1)
        for j in (k - 1, k):
            if j >= 0:
                rel = truth[j].transformTo(np.array([truth[k].x(), truth[k].y()]) + [0.5, 2.0])
                bearing = gtsam.Rot2.fromAngle(float(np.arctan2(rel[1], rel[0])))
                graph.add(gtsam.BearingRangeFactor2D(X(j), L(k), bearing, np.linalg.norm(rel), BR))
        steps.append((graph, values, float(k), X(k)))
    return steps


def _generic(sm: SlidingWindowSmoother) -> list[GtsamFactor]:
    return [f for f in sm.state.factors.values() if isinstance(f, GtsamFactor)]


def test_classification_by_type_by_test_and_declared() -> None:
    sm = SlidingWindowSmoother(100.0)
    for graph, values, t, key in _stream(4, gps_every=1):
        if key != X(0):
            graph.add(gtsam.BetweenFactorPoint2(L(0), L(1), np.zeros(2), GPS))
            graph.add(gtsam.RangeFactorPose2(X(0), key, 1.0, N.Isotropic.Sigma(1, 0.1)))
        sm.update(graph, values, {key: t})
    seen = {}
    for f in _generic(sm):
        seen.setdefault((type(f.factor).__name__, f.relative, f.relative_source), 0)
        seen[(type(f.factor).__name__, f.relative, f.relative_source)] += 1
    # relative-pose CustomFactors relative, lever GPS absolute (both by the test); GTSAM types
    assert set(seen) == {
        ("CustomFactor", True, "test"),
        ("CustomFactor", False, "test"),
        ("BetweenFactorPoint2", False, "type"),
        ("RangeFactorPose2", True, "type"),
    }
    assert seen[("CustomFactor", False, "test")] == 4  # one GPS per pose
    # declared: kept as declared, whatever the test would say
    z = np.zeros(2)
    declared = GtsamFactor(gtsam.CustomFactor(GPS, [X(3)], _lever_gps(z)), relative=True)
    sm.update([declared], gtsam.Values(), {})
    assert (declared.relative, declared.relative_source) == (True, "declared")


def test_classification_in_3d() -> None:
    """SE(3) test for 3D values; GTSAM types by name; a factor on a plain vector is absolute."""
    sm = SlidingWindowSmoother(100.0, linearization="pl")
    data = pose3_stream(3, seed=1, n_landmarks=2)
    unit = N.Unit.Create(6)
    for i, step in enumerate(data.steps):
        graph = step.graph
        if i == 2:
            inner = gtsam.BetweenFactorPose3(X(1), X(2), gtsam.Pose3(), unit)
            prior = gtsam.PriorFactorPose3(X(2), gtsam.Pose3(), unit)

            def through(factor: Any) -> Any:
                def error(this: gtsam.CustomFactor, values: gtsam.Values, H: Any) -> np.ndarray:
                    if H is not None:
                        A = np.asarray(factor.linearize(values).jacobian()[0])
                        for j in range(len(H)):
                            H[j] = A[:, 6 * j : 6 * j + 6]
                    return np.asarray(factor.unwhitenedError(values), dtype=float)

                return error

            graph = gtsam.NonlinearFactorGraph(step.graph)
            graph.add(gtsam.CustomFactor(unit, [X(1), X(2)], through(inner)))
            graph.add(gtsam.CustomFactor(unit, [X(2)], through(prior)))
            graph.add(gtsam.GPSFactor(X(2), np.zeros(3), N.Isotropic.Sigma(3, 1.0)))
        sm.update(graph, step.values, step.timestamps)
    by_type = {}
    for f in _generic(sm):
        by_type.setdefault(type(f.factor).__name__, set()).add((f.relative, f.relative_source))
    assert by_type["CustomFactor"] == {(True, "test"), (False, "test")}
    assert by_type["GPSFactor"] == {(False, "type")}
    assert by_type["PriorFactorPose3"] == {(False, "type")}
    assert by_type["BetweenFactorPose3"] == {(True, "type")}
    # a relative-looking factor on plain vectors: no rigid motion of a vector -> absolute
    v0, v1 = gtsam.symbol("v", 0), gtsam.symbol("v", 1)

    def difference(this: gtsam.CustomFactor, v: gtsam.Values, H: Any) -> np.ndarray:
        if H is not None:
            H[0], H[1] = -np.eye(5), np.eye(5)
        return np.asarray(v.atVector(v1) - v.atVector(v0), dtype=float)

    vec = gtsam.CustomFactor(N.Unit.Create(5), [v0, v1], difference)
    values = gtsam.Values()
    values.insert(v0, np.zeros(5))
    values.insert(v1, np.ones(5))
    wrapped = GtsamFactor(vec)
    SlidingWindowSmoother(100.0, linearization="pl").update([wrapped], values, {})
    assert (wrapped.relative, wrapped.relative_source) == (False, "test")


@pytest.mark.parametrize("policy", ["oc", "inv"])
def test_absolute_custom_factor_gets_pls_points_relative_gets_the_policys(policy: str) -> None:
    """After marginalizations: the lever GPS (absolute) is linearized at ``x_breve`` (prior
    estimate of a prior state, current estimate elsewhere), never at OC's shifted point; the
    relative-pose CustomFactor at the policy's points (OC: ``jacobian_points()``; inv: the
    current estimate). The logs hold the points of one fresh window linearization: ``x_hat``
    (the residuals) and the Jacobian points."""
    gps_log: dict[int, list[np.ndarray]] = {}
    rel_log: dict[tuple[int, int], list[tuple[np.ndarray, np.ndarray]]] = {}
    sm = SlidingWindowSmoother(3.5, linearization=policy)
    for graph, values, t, key in _stream(9, gps_every=1, gps_log=gps_log, rel_log=rel_log):
        sm.update(graph, values, {key: t})
    # one more measurement, nothing leaves: the estimate moves away from the prior estimates
    extra = gtsam.NonlinearFactorGraph()
    extra.add(gtsam.CustomFactor(GPS, [X(8)], _lever_gps(np.array([3.0, 6.0]), gps_log[8])))
    assert sm.update(extra, gtsam.Values(), {}).marginalized_keys == ()
    prior = sm.marginal_prior()
    assert prior is not None
    for log in (*gps_log.values(), *rel_log.values()):
        log.clear()
    gtsam_factor._MEMBERS.clear()  # no linearization kept from the update: GTSAM is asked anew
    sm.window_hessian()  # residuals at x_hat, Jacobians at the points
    points = sm.jacobian_points()  # the policy's points of the active window
    estimate = {k: sm.calculateEstimateVector(k) for k in sm.active_keys()}

    def pl_point(key: int) -> np.ndarray:
        return np.asarray(prior.prior_estimates.get(key, estimate[key]), dtype=float)

    def logged(entries: list[np.ndarray], x: np.ndarray) -> bool:
        return any(np.allclose(e, x, rtol=0, atol=1e-12) for e in entries)

    checked_prior_state = 0
    for k, log in gps_log.items():
        if X(k) not in estimate:
            continue
        assert logged(log, pl_point(X(k))), f"GPS on x{k}: not linearized at PL's point"
        if policy == "oc" and np.abs(points[X(k)] - pl_point(X(k))).max() > 1e-6:
            assert not logged(log, points[X(k)]), f"GPS on x{k}: linearized at {policy}'s point"
        if X(k) in prior.prior_estimates:
            checked_prior_state += int(np.abs(pl_point(X(k)) - estimate[X(k)]).max() > 1e-6)
    assert checked_prior_state >= 1
    moved = 0
    for (a, b), entries in rel_log.items():
        if X(a) not in estimate or X(b) not in estimate:
            continue
        want = (points[X(a)], points[X(b)])
        assert any(
            np.allclose(pa, want[0], atol=1e-12) and np.allclose(pb, want[1], atol=1e-12)
            for pa, pb in entries
        ), f"relative factor x{a}-x{b}: not at the policy's points"
        moved += int(np.abs(want[0] - pl_point(X(a))).max() > 1e-6)
    if policy == "oc":
        assert moved >= 1  # OC's points differ from PL's: the two rules were told apart


@pytest.mark.parametrize(
    ("policy", "gps_every", "nullity"),
    [
        ("oc", None, 3),  # relative only: global SE(2) unobservable [25-26]
        ("pl", None, 3),
        ("oc", 0, 1),  # one absolute position (antenna of x2): rotation about it remains
        ("pl", 0, 1),
        ("oc", 1, 0),  # positions of several antennas: fully observable
    ],
)
def test_window_nullspace_with_relative_and_absolute_custom_factors(
    policy: str, gps_every: int | None, nullity: int
) -> None:
    """Anchor-free window Hessian (``PriorFactorPose2`` left out) after marginalizations.

    Relative factors keep the 3 directions of a global rigid motion under OC/PL; one lever-arm
    GPS fixes the translation of its antenna, leaving the rotation about it (1); GPS on every
    pose leaves none. The absolute factor sits at PL's points under OC, the relative ones at
    OC's: the directions are those of the relative terms' nullspace that the GPS rows miss.
    """
    sm = SlidingWindowSmoother(3.5, linearization=policy, anchor_free_prior=True)
    out = []
    for graph, values, t, key in _stream(12, gps_every=gps_every):
        sm.update(graph, values, {key: t})
        if sm.marginal_prior() is not None:
            out.append(sm.nullspace_dimension(anchor=False))
    assert len(out) >= 6
    assert out == [nullity] * len(out)


def test_pose3_priors_are_left_out_of_the_anchor_free_prior() -> None:
    """``PriorFactorPose3`` anchors like the package's ``PriorFactor``: the anchor-free window
    of an anchored Pose3 stream keeps the 6 directions of a global SE(3) motion under PL (FEJ),
    the anchored one none."""
    data = pose3_stream(20, seed=3, anchor=True, n_landmarks=6, odometry_sigmas=(0.05,) * 6)
    sm = SlidingWindowSmoother(
        5.5, gtsam.LevenbergMarquardtParams(), linearization="pl", anchor_free_prior=True
    )
    free, anchored = [], []
    for step in data.steps:
        sm.update(step.graph, step.values, step.timestamps)
        if sm.marginal_prior() is not None:
            free.append(sm.nullspace_dimension(anchor=False))
            anchored.append(sm.nullspace_dimension(anchor=True))
    assert len(free) >= 10
    assert free == [6] * len(free)
    assert anchored == [0] * len(anchored)
    # the active prior (step 0) too, before anything is marginalized
    sm0 = SlidingWindowSmoother(100.0, linearization="pl", anchor_free_prior=True)
    for step in data.steps[:4]:
        sm0.update(step.graph, step.values, step.timestamps)
    assert sm0.nullspace_dimension(anchor=False) == 6
    assert sm0.nullspace_dimension(anchor=True) == 0
