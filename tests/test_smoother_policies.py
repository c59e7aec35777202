"""Linearization policies (OC points) and window decisions shared by all policies."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
import scipy.linalg
from _streams import Driver, L, X, is_landmark, make_smoother, small_stream
from scipy.sparse.csgraph import connected_components

from swf_gtsam.factors import BearingFactor
from swf_gtsam.window import SlidingWindowSmoother, oc_positions, oc_positions_lagrange
from swf_gtsam.window.policies import constraint_components, jacobian_points


def random_graph(rng: np.random.Generator, n: int, n_comp: int) -> np.ndarray:
    """Edges of a graph with cycles and ``n_comp`` components (plus isolated nodes)."""
    nodes = rng.permutation(n)
    parts = np.array_split(nodes[: n - 2], n_comp)  # the last two nodes stay isolated
    edges = []
    for part in parts:
        for i in range(1, len(part)):
            edges.append((part[i], part[rng.integers(0, i)]))  # spanning tree
        for _ in range(len(part)):  # extra edges: cycles, repeated edges too
            a, b = rng.choice(part, 2)
            if a != b:
                edges.append((a, b))
    return np.array(edges, dtype=np.int64)


def kkt(p_hat: np.ndarray, p_breve: np.ndarray, edges: np.ndarray) -> np.ndarray:
    """Generic equality-constrained least squares via the (singular) KKT system, min norm."""
    n = len(p_hat)
    B = np.zeros((len(edges), n))
    B[np.arange(len(edges)), edges[:, 0]] += 1
    B[np.arange(len(edges)), edges[:, 1]] -= 1
    K = np.block([[2 * np.eye(n), B.T], [B, np.zeros((len(edges), len(edges)))]])
    rhs = np.concatenate([2 * p_hat, B @ p_breve])
    sol = np.linalg.lstsq(K, rhs, rcond=None)[0]
    return sol[:n]


@pytest.mark.parametrize("seed", range(8))
def test_jacobian_points_are_the_numpy_composition(seed: int) -> None:
    """The compiled PL / OC points equal ``x_breve`` (prior rows replaced) and ``x_hat`` with
    :func:`oc_positions` of it, bitwise; some seeds have no pose or no point in the prior."""
    rng = np.random.default_rng(seed)
    n = 30
    x_hat = rng.normal(size=(n, 3)) * 10
    rows = rng.permutation(n)
    n_pose, n_point = [(0, 5), (6, 0), (0, 0)][seed] if seed < 3 else rng.integers(1, 12, 2)
    pose_rows, point_rows = rows[:n_pose], rows[n_pose : n_pose + n_point]
    pose_x = rng.normal(size=(n_pose, 3))
    point_x = rng.normal(size=(n_point, 2))
    pose_x.setflags(write=False)  # the prior hands out read-only arrays
    x_breve = x_hat.copy()
    x_breve[pose_rows] = pose_x
    x_breve[point_rows, :2] = point_x
    labels = constraint_components(n, random_graph(rng, n, n_comp=int(rng.integers(1, 4))))
    x_oc = x_hat.copy()
    x_oc[:, :2] = oc_positions(x_hat[:, :2], x_breve[:, :2], labels)
    before = x_hat.copy()
    pl = jacobian_points(x_hat, pose_rows, pose_x, point_rows, point_x, None)
    oc = jacobian_points(x_hat, pose_rows, pose_x, point_rows, point_x, labels)
    assert np.array_equal(pl, x_breve) and np.array_equal(oc, x_oc)
    assert np.array_equal(x_hat, before)  # the input is not written
    assert not np.array_equal(oc, x_hat) or n_pose + n_point == 0


@pytest.mark.parametrize("seed", range(6))
def test_oc_positions_on_random_graphs(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = 25
    edges = random_graph(rng, n, n_comp=int(rng.integers(1, 4)))
    p_hat = rng.normal(size=(n, 2)) * 5
    p_breve = p_hat + rng.normal(size=(n, 2))
    labels = constraint_components(n, edges)
    closed = oc_positions(p_hat, p_breve, labels)
    lagrange = oc_positions_lagrange(p_hat, p_breve, edges)
    # constraints
    for a, b in edges:
        np.testing.assert_allclose(closed[a] - closed[b], p_breve[a] - p_breve[b], atol=1e-9)
        np.testing.assert_allclose(lagrange[a] - lagrange[b], p_breve[a] - p_breve[b], atol=1e-9)
    # closed form, recomputed with scipy's components
    _, lab = connected_components(
        np.bincount(edges[:, 0] * n + edges[:, 1], minlength=n * n).reshape(n, n), directed=False
    )
    ref = p_breve.copy()
    for c in np.unique(lab):
        ref[lab == c] += (p_hat - p_breve)[lab == c].mean(axis=0)
    np.testing.assert_allclose(closed, ref, atol=1e-9)
    np.testing.assert_allclose(lagrange, ref, atol=1e-9)
    np.testing.assert_allclose(kkt(p_hat, p_breve, edges), ref, atol=1e-9)
    # a generic solve: parameterize the feasible set by scipy's null space of B
    B = np.zeros((len(edges), n))
    B[np.arange(len(edges)), edges[:, 0]] += 1
    B[np.arange(len(edges)), edges[:, 1]] -= 1
    N = scipy.linalg.null_space(B)
    c = np.linalg.lstsq(N, p_hat - p_breve, rcond=None)[0]
    np.testing.assert_allclose(p_breve + N @ c, ref, atol=1e-9)
    # never farther than PL (p_breve)
    d_oc = np.sum((closed - p_hat) ** 2, axis=1)
    d_pl = np.sum((p_breve - p_hat) ** 2, axis=1)
    assert d_oc.sum() <= d_pl.sum() + 1e-12
    for c in np.unique(lab):
        assert d_oc[lab == c].sum() <= d_pl[lab == c].sum() + 1e-12


def test_oc_points_on_the_smoothers_window() -> None:
    stream = small_stream(60, seed=7)
    oc = Driver(stream, make_smoother("oc"))
    checked = 0
    for step in stream.steps:
        oc.step(step)
        if step.index < 25 or step.index % 7:
            continue
        sm = oc.smoother
        est = {k: sm.calculateEstimateVector(k) for k in sm.window_hessian()[1]}
        x_star = sm.jacobian_points()
        breve = {k: v.copy() for k, v in est.items()}
        for k, v in sm.prior_estimates().items():
            if k in breve:
                breve[k] = v
        keys = list(est)
        index = {k: i for i, k in enumerate(keys)}
        edges = np.array(
            [
                [index[f.keys[0]], index[f.keys[1]]]
                for f in sm.state.factors.values()
                if len(f.keys) == 2 and all(k in index for k in f.keys)
            ]
        )
        p_hat = np.array([est[k][:2] for k in keys])
        p_breve = np.array([breve[k][:2] for k in keys])
        p_star = np.array([x_star[k][:2] for k in keys])
        for a, b in edges:
            np.testing.assert_allclose(p_star[a] - p_star[b], p_breve[a] - p_breve[b], atol=1e-9)
        np.testing.assert_allclose(p_star, kkt(p_hat, p_breve, edges), atol=1e-9)
        np.testing.assert_allclose(p_star, oc_positions_lagrange(p_hat, p_breve, edges), atol=1e-9)
        assert np.sum((p_star - p_hat) ** 2) <= np.sum((p_breve - p_hat) ** 2) + 1e-12
        for k in keys:  # headings: current estimates [42]
            if len(est[k]) == 3:
                assert x_star[k][2] == est[k][2]
        checked += 1
    assert checked >= 4


def _decisions(
    rule: str, n: int = 75, seed: int = 3, **kw: object
) -> dict[str, list[tuple[int, ...]]]:
    stream = small_stream(n, seed=seed)
    out = {}
    for policy in ("std", "pl", "oc"):
        d = Driver(stream, make_smoother(policy, old_landmark_rule=rule, **kw))
        d.run()
        out[policy] = [r.marginalized_keys for r in d.results]
    return out


@pytest.mark.parametrize("rule", ["with_prior", "earliest"])
def test_window_decisions_identical_across_policies(rule: str) -> None:
    dec = _decisions(rule)
    assert dec["std"] == dec["pl"] == dec["oc"]
    assert sum(len(m) for m in dec["oc"]) > 50


def test_earliest_rule_never_marginalizes_the_two_earliest_landmarks() -> None:
    stream = small_stream(110, seed=3)
    d = Driver(stream, make_smoother("oc", old_landmark_rule="earliest", max_landmarks=6))
    entered: list[int] = []
    for step in stream.steps:
        before = {k for k in d.smoother.calculateEstimate().keys() if is_landmark(k)}
        r = d.step(step)
        after = {k for k in d.smoother.calculateEstimate().keys() if is_landmark(k)}
        entered += sorted((after | set(r.marginalized_keys)) - before - set(entered))
        landmarks_marg = [k for k in r.marginalized_keys if is_landmark(k)]
        assert not set(landmarks_marg) & set(entered[:2]), (step.index, entered[:2])
        assert len(after) <= 6 + len(d.smoother.held_out_keys())
    assert len(entered) > 6


def test_with_prior_rule_keeps_old_landmarks_with_a_prior() -> None:
    stream = small_stream(110, seed=3)
    d = Driver(stream, make_smoother("oc", old_landmark_rule="with_prior", max_landmarks=5))
    binding = 0
    for step in stream.steps:
        sm = d.smoother
        prior_before = set(sm.marginal_prior().keys) if sm.marginal_prior() else set()
        active_before = {k for k in sm.calculateEstimate().keys() if is_landmark(k)}
        r = d.step(step)
        gone = {k for k in r.marginalized_keys if is_landmark(k)}
        with_prior_before = (active_before & prior_before) - set(sm.held_out_keys())
        if gone and len(with_prior_before) >= 2:
            assert len(with_prior_before - gone) >= 2, step.index
            binding += 1
    assert binding > 5


def test_all_policies_equal_batch_without_marginalization() -> None:
    stream = small_stream(25, seed=4)
    params = gtsam.GaussNewtonParams()
    params.setRelativeErrorTol(1e-15)
    params.setAbsoluteErrorTol(0.0)
    smoothers = {}
    for policy in ("std", "pl", "oc"):
        d = Driver(
            stream, SlidingWindowSmoother(None, params, max_poses=1000, linearization=policy)
        )
        d.run()
        assert all(r.marginalized_keys == () for r in d.results)
        smoothers[policy] = d.smoother
    graph = smoothers["std"].getFactors()
    init = smoothers["std"].calculateEstimate()
    gparams = gtsam.GaussNewtonParams()
    gparams.setRelativeErrorTol(1e-15)
    gparams.setAbsoluteErrorTol(0.0)
    batch = gtsam.GaussNewtonOptimizer(graph, init, gparams).optimize()
    for policy, sm in smoothers.items():
        for key in batch.keys():
            ours = sm.calculateEstimateVector(key)
            if len(ours) == 3:
                p = batch.atPose2(key)
                ref = np.array([p.x(), p.y(), p.theta()])
            else:
                ref = batch.atPoint2(key)
            np.testing.assert_allclose(ours, ref, atol=1e-9, err_msg=policy)


@pytest.mark.parametrize("policy", ["std", "pl", "oc"])
def test_robust_noise_accepted_in_every_policy(policy: str) -> None:
    stream = small_stream(40, seed=6)
    d = Driver(stream, make_smoother(policy, anchor_free_prior=True))
    huber = gtsam.noiseModel.mEstimator.Huber.Create(1.345)
    noise = gtsam.noiseModel.Robust.Create(
        huber, gtsam.noiseModel.Isotropic.Sigma(1, np.deg2rad(10))
    )
    n_robust = 0
    orig = d.inputs

    def robust_inputs(step):  # type: ignore[no-untyped-def]
        factors, values, stamps = orig(step)
        out = []
        for f in factors:
            if isinstance(f, BearingFactor):
                z = f.measured + (1.0 if step.index == 30 else 0.0)  # one gross outlier
                out.append(BearingFactor(f.keys[0], f.keys[1], z, noise))
            else:
                out.append(f)
        return out, values, stamps

    d.inputs = robust_inputs  # type: ignore[method-assign]
    d.run()
    for f in d.smoother.state.factors.values():
        n_robust += f.noise.robust is not None
    assert n_robust > 20
    for key in d.smoother.window_hessian()[1]:
        assert np.all(np.isfinite(d.smoother.calculateEstimateVector(key)))
    assert d.smoother.nullspace_dimension(1e-13) == (2 if policy == "std" else 3)
    assert L(0) != X(0)


def test_held_out_rule_ignores_robust_weights() -> None:
    """Two bearings with parallax fix a landmark, also when a robust model down-weights one."""
    from swf_gtsam.factors import OdometryFactor, PriorFactor

    cauchy = gtsam.noiseModel.mEstimator.Cauchy.Create(1e-4)
    robust = gtsam.noiseModel.Robust.Create(cauchy, gtsam.noiseModel.Isotropic.Sigma(1, 0.01))
    sm = SlidingWindowSmoother(max_poses=10, linearization="std")
    landmark = np.array([1.0, 2.0])
    factors = [
        PriorFactor(X(0), [0.0, 0.0, 0.0], [0.01, 0.01, 0.01]),
        OdometryFactor(X(0), X(1), [2.0, 0.0, 0.0], np.diag([1e-4, 1e-4, 1e-4])),
        BearingFactor(X(0), L(0), [np.arctan2(2.0, 1.0)], [0.01]),
        # a gross outlier (0.5 rad at sigma 0.01, Cauchy k = 1e-4): its weight is ~4e-12
        BearingFactor(X(1), L(0), [np.arctan2(2.0, -1.0) + 0.5], robust),
    ]
    values = {X(0): gtsam.Pose2(), X(1): gtsam.Pose2(2.0, 0.0, 0.0), L(0): landmark}
    sm.update(factors, values)
    assert sm.held_out_keys() == []


def test_a_registered_policy_unit_is_what_the_solver_and_the_fold_call() -> None:
    """The window reaches the policy only through its unit: swapping the unit swaps the points."""
    from swf_gtsam.window.policies import (
        PriorLinearizationPolicy,
        StandardPolicy,
        policy_for,
        register_policy,
    )

    calls: list[int] = []

    class CountingPL(PriorLinearizationPolicy):
        def jacobian_points(self, x_hat, prior, layout, labels):  # type: ignore[no-untyped-def]
            calls.append(len(layout.keys))
            return super().jacobian_points(x_hat, prior, layout, labels)

    stream = small_stream(30, seed=5)
    plain = Driver(stream, make_smoother("pl"))
    plain.run()
    original = policy_for("pl")
    register_policy(CountingPL())
    try:
        counted = Driver(stream, make_smoother("pl"))
        counted.run()
    finally:
        register_policy(original)
    assert policy_for("pl") is original and isinstance(policy_for("std"), StandardPolicy)
    assert len(calls) > len(stream.steps)  # every iteration and every fold asked the unit
    a, b = plain.smoother, counted.smoother
    assert a.active_keys() == b.active_keys()
    for k in a.active_keys():
        assert np.array_equal(a.calculateEstimateVector(k), b.calculateEstimateVector(k))
