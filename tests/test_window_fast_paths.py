"""The window's fast paths give the same numbers as the plain ones they replace."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
import scipy.sparse
from scipy.sparse.csgraph import connected_components

from swf_gtsam.experiments.runner import run_smoother
from swf_gtsam.simulation import SimulationConfig, simulate
from swf_gtsam.window.linear_system import GroupCache, StateLayout, accumulate, group_factors
from swf_gtsam.window.policies import constraint_components
from swf_gtsam.window.smoother import SlidingWindowSmoother


@pytest.mark.parametrize("seed", range(20))
def test_component_labels_match_scipy(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 40))
    m = int(rng.integers(0, 60))
    edges = rng.integers(0, n, size=(m, 2))
    ours = constraint_components(n, edges)
    graph = scipy.sparse.coo_matrix((np.ones(m), (edges[:, 0], edges[:, 1])), shape=(n, n))
    ref = connected_components(graph, directed=False)[1] if m else np.arange(n)
    # same partition, numbered by lowest node as scipy does
    assert np.array_equal(ours, ref)


def test_group_cache_reuses_rows_exactly() -> None:
    stream = simulate(SimulationConfig(n_steps=60, seed=3))
    record = run_smoother(stream, "oc")
    assert np.all(np.isfinite(record.pose_estimates))
    # a cached regroup of a changed factor set equals a fresh one
    from swf_gtsam.factors import BearingFactor, OdometryFactor

    keys = list(range(10))
    factors = [
        OdometryFactor(k, k + 1, [1.0, 0.0, 0.1], np.diag([0.1, 0.1, 0.01])) for k in range(5)
    ]
    factors += [BearingFactor(k, 6 + k % 4, [0.1 * k], [0.2]) for k in range(6)]
    from swf_gtsam.factors.base import StateKind

    kinds = tuple(StateKind.POSE if k < 6 else StateKind.POINT for k in keys)
    layout = StateLayout(tuple(keys), kinds)
    cache = GroupCache()
    group_factors(factors[:8], layout, cache)
    changed = factors[2:]
    cached = group_factors(changed, layout, cache)
    fresh = group_factors(changed, layout)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(len(keys), 3))
    for a, b in zip(cached, fresh, strict=True):
        assert a.factors == b.factors
        for name in a.params:
            assert np.array_equal(a.params[name], b.params[name])
        assert np.array_equal(a.sqrt_information, b.sqrt_information)
    Ha, ga, ea = accumulate(cached, layout, x, x, local=True)
    Hb, gb, eb = accumulate(fresh, layout, x, x, local=True)
    assert np.array_equal(Ha, Hb) and np.array_equal(ga, gb) and ea == eb


def _run_batch_seeing(stream, see) -> None:  # type: ignore[no-untyped-def]
    """``run_batch(stream)``, calling ``see(batch)`` at the start of every re-solve."""
    from swf_gtsam.batch import BatchMap
    from swf_gtsam.experiments.runner import run_batch

    original = BatchMap.optimize

    def spy(self: BatchMap) -> int:
        see(self)
        return original(self)

    BatchMap.optimize = spy  # type: ignore[method-assign]
    try:
        run_batch(stream)
    finally:
        BatchMap.optimize = original  # type: ignore[method-assign]


@pytest.mark.parametrize("seed", range(5))
def test_sparse_pattern_assembles_the_dense_system(seed: int) -> None:
    """The cached CSC pattern sums the same entries as the dense bincount (reordered sums)."""
    from swf_gtsam.batch import BatchMap
    from swf_gtsam.window.linear_system import SparsePattern, accumulate_sparse

    stream = simulate(SimulationConfig(n_steps=40, seed=seed))
    captured: list[BatchMap] = []
    _run_batch_seeing(stream, captured.append)
    layout, groups, _ = captured[-1]._layout_groups()
    rng = np.random.default_rng(seed)
    x = layout.stack(captured[-1].estimate) + 0.01 * rng.normal(size=(len(layout.keys), 3))
    H_dense, g_dense, e_dense = accumulate(groups, layout, x, x, local=True)
    pattern = SparsePattern(groups, layout)
    H_sparse, g_sparse, e_sparse = accumulate_sparse(
        groups, layout, x, x, local=True, pattern=pattern
    )
    assert H_sparse.has_sorted_indices
    np.testing.assert_allclose(H_sparse.toarray(), H_dense, rtol=1e-13, atol=1e-9)
    # g is summed in the same order by both; the error factor by factor (dense, compiled) vs
    # per group with numpy's pairwise sum (blocks): equal to rounding
    assert np.array_equal(g_sparse, g_dense)
    assert e_sparse == pytest.approx(e_dense, rel=1e-13, abs=0)
    # the structure is exactly the nonzero blocks: no explicit entries outside them
    assert H_sparse.nnz == np.count_nonzero(H_dense)
    # reusing the pattern at another point gives the matrix a fresh pattern gives
    H_again, _, _ = accumulate_sparse(groups, layout, 2 * x, 2 * x, local=True, pattern=pattern)
    H_fresh, _, _ = accumulate_sparse(groups, layout, 2 * x, 2 * x, local=True)
    assert np.array_equal(H_again.toarray(), H_fresh.toarray())


def test_accumulate_subsets_is_bitwise_accumulate_of_each_subset() -> None:
    """The fold linearizes the dropped factors once for both priors: no change in any bit."""
    from swf_gtsam.factors import BearingFactor, OdometryFactor, PriorFactor
    from swf_gtsam.factors.base import StateKind
    from swf_gtsam.window.linear_system import accumulate_subsets

    rng = np.random.default_rng(4)
    keys = list(range(9))
    kinds = tuple(StateKind.POSE if k < 5 else StateKind.POINT for k in keys)
    layout = StateLayout(tuple(keys), kinds)
    factors = [PriorFactor(0, [0.0, 0.0, 0.1], [1e-3] * 3)]
    factors += [
        OdometryFactor(k, k + 1, [1.0, 0.1, 0.2], np.diag([0.1, 0.2, 0.01])) for k in range(4)
    ]
    factors += [BearingFactor(k, 5 + k % 4, [0.3 * k], [0.2]) for k in range(5)]
    groups = group_factors(factors, layout)
    x_hat = rng.normal(size=(len(keys), 3))
    x_star = x_hat + 0.05 * rng.normal(size=x_hat.shape)
    n = len(groups)
    masks = [[True] * n, [g.cls is not PriorFactor for g in groups], [False] * n]
    out = accumulate_subsets(groups, layout, x_hat, x_star, masks, local=False)
    for mask, (H, g, e) in zip(masks, out, strict=True):
        subset = [grp for grp, keep in zip(groups, mask, strict=True) if keep]
        H_ref, g_ref, e_ref = accumulate(subset, layout, x_hat, x_star, local=False)
        assert np.array_equal(H, H_ref) and np.array_equal(g, g_ref) and e == e_ref
    assert not np.array_equal(out[0][0], out[1][0])  # the anchor is in one subset only
    assert not out[2][0].any() and out[2][2] == 0.0


def _eight_poses_six_points() -> StateLayout:
    """Keys 0-7 poses, 8-13 points."""
    from swf_gtsam.factors.base import StateKind

    keys = tuple(range(14))
    return StateLayout(keys, tuple(StateKind.POSE if k < 8 else StateKind.POINT for k in keys))


def _huber(k: float) -> gtsam.noiseModel.Robust:
    """A robust 2-d model: Huber with threshold ``k`` over sigma 0.1."""
    return gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Huber.Create(k), gtsam.noiseModel.Isotropic.Sigma(2, 0.1)
    )


def test_row_subsets_are_bitwise_the_subsets_of_the_subset_groups() -> None:
    """The fold linearizes the dropped rows of the window's groups without regrouping them."""
    from swf_gtsam.factors import BearingFactor, BearingRangeFactor, OdometryFactor, PriorFactor
    from swf_gtsam.window.linear_system import accumulate_row_subsets, accumulate_subsets

    rng = np.random.default_rng(7)
    window, huber = _eight_poses_six_points(), _huber(0.5)
    kinds = window.kinds
    factors: list = [PriorFactor(0, [0.0, 0.0, 0.1], [1e-3] * 3)]
    factors += [OdometryFactor(k, k + 1, rng.normal(size=3), [0.1, 0.1, 0.02]) for k in range(7)]
    factors += [BearingFactor(k, 8 + k % 6, [0.3 * k], [0.05]) for k in range(8)]
    factors += [BearingRangeFactor(k, 8 + k % 3, [0.2, 3.0], huber) for k in range(0, 8, 2)]
    groups = group_factors(factors, window)
    picks = [(g, np.array([0 in f.keys or 8 in f.keys for f in g.factors])) for g in groups]
    dropped = [f for g, m in picks for f, r in zip(g.factors, m, strict=True) if r]
    fold_keys = tuple(dict.fromkeys(k for f in dropped for k in f.keys))
    fold = StateLayout(fold_keys[::-1], tuple(kinds[k] for k in fold_keys[::-1]))
    x_hat = rng.normal(size=(len(fold.keys), 3))
    x_star = x_hat + 0.05 * rng.normal(size=x_hat.shape)
    n = len(picks)
    masks = [[True] * n, [g.cls is not PriorFactor for g, _ in picks]]
    out = accumulate_row_subsets(picks, fold, x_hat, x_star, masks, local=False)
    subsets = [g.subset(m, fold) for g, m in picks]
    ref = accumulate_subsets(subsets, fold, x_hat, x_star, masks, local=False)
    assert {g.gaussian for g, _ in picks} == {True, False}  # both paths are taken
    for (H, g, e), (H_ref, g_ref, e_ref) in zip(out, ref, strict=True):
        assert np.array_equal(H, H_ref) and np.array_equal(g, g_ref) and e == e_ref
    assert not np.array_equal(out[0][0], out[1][0])


def test_group_subset_is_the_grouping_of_the_subset() -> None:
    """FactorGroup.subset gives bitwise the group that group_factors builds from the rows."""
    from swf_gtsam.factors import BearingRangeFactor, OdometryFactor, PriorFactor
    from swf_gtsam.factors.base import StateKind

    rng = np.random.default_rng(4)
    keys = tuple(range(12))
    kinds = tuple(StateKind.POSE if k < 7 else StateKind.POINT for k in keys)
    layout = StateLayout(keys, kinds)
    factors: list = [PriorFactor(0, [0.0, 0.0, 0.1], [0.1, 0.1, 0.01])]
    for k in range(6):
        factors.append(BearingRangeFactor(k, 7 + k % 5, [0.2, 3.0], [0.05, 0.2]))
        factors.append(OdometryFactor(k, k + 1, rng.normal(size=3), [0.1, 0.1, 0.02]))
    groups = group_factors(factors, layout)
    assert [g.cls for g in groups] == sorted((g.cls for g in groups), key=lambda c: c.__name__)
    sub_keys = tuple(k for k in keys if k not in (0, 7))
    sub_layout = StateLayout(sub_keys, tuple(kinds[k] for k in sub_keys))
    keep = [f for f in factors if 0 not in f.keys and 7 not in f.keys]
    fresh = group_factors(keep, sub_layout)
    derived = []
    for g in groups:
        rows = np.array([f in keep for f in g.factors])
        if rows.any():
            derived.append(g.subset(rows, sub_layout))
    assert len(fresh) == len(derived)
    for a, b in zip(fresh, derived, strict=True):
        assert a.cls is b.cls and a.factors == b.factors
        assert a.params.keys() == b.params.keys()
        for name in a.params:
            assert np.array_equal(a.params[name], b.params[name])
        for field_name in ("keys", "node", "sqrt_information"):
            assert np.array_equal(getattr(a, field_name), getattr(b, field_name))
        assert a.kernel is not None and b.kernel is not None
        assert a.kernel[0] == b.kernel[0] and np.array_equal(a.kernel[1], b.kernel[1])


def _assert_same_groups(fresh: list, derived: list) -> None:
    assert len(fresh) == len(derived)
    for a, b in zip(fresh, derived, strict=True):
        assert a.cls is b.cls and a.signature == b.signature and a.factors == b.factors
        assert a.gaussian == b.gaussian
        assert all(x is y for x, y in zip(a.robust, b.robust, strict=True))
        assert a.params.keys() == b.params.keys()
        for name in a.params:
            assert np.array_equal(a.params[name], b.params[name])
        for field_name in ("keys", "node", "sqrt_information"):
            assert np.array_equal(getattr(a, field_name), getattr(b, field_name))
        assert (a.kernel is None) == (b.kernel is None)
        if a.kernel is not None:
            assert a.kernel[0] == b.kernel[0] and np.array_equal(a.kernel[1], b.kernel[1])


def test_extended_groups_are_the_grouping_of_kept_rows_and_new_factors() -> None:
    """extend_groups gives bitwise what group_factors builds from the kept and new factors.

    Covers a signature with kept rows and new factors (robust and Gaussian mixed), one with
    kept rows only and one with new factors only.
    """
    from swf_gtsam.factors import (
        BearingFactor,
        BearingRangeFactor,
        OdometryFactor,
        PriorFactor,
        RangeFactor,
    )
    from swf_gtsam.window.linear_system import extend_groups

    rng = np.random.default_rng(5)
    layout, huber = _eight_poses_six_points(), _huber(1.0)
    keys, kinds = layout.keys, layout.kinds
    old: list = [PriorFactor(0, [0.0, 0.0, 0.1], [0.1, 0.1, 0.01])]
    for k in range(6):
        old.append(OdometryFactor(k, k + 1, rng.normal(size=3), [0.1, 0.1, 0.02]))
        old.append(BearingRangeFactor(k, 8 + k % 5, [0.2, 3.0], huber if k % 2 else [0.05, 0.2]))
        old.append(RangeFactor(k + 1, 8 + k % 3, [2.5], [0.1]))
    groups = group_factors(old, layout)
    new: list = [OdometryFactor(6, 7, rng.normal(size=3), [0.1, 0.1, 0.02])]
    new += [BearingRangeFactor(7, 8 + k, [0.1 * k, 2.0], huber) for k in range(3)]
    new += [BearingFactor(7, 13, [0.3], [0.02])]
    sub_keys = tuple(k for k in keys if k != 0)
    sub_layout = StateLayout(sub_keys, tuple(kinds[k] for k in sub_keys))
    kept = [(g, np.array([0 not in f.keys for f in g.factors])) for g in groups]
    survivors = [f for g, rows in kept for f, r in zip(g.factors, rows, strict=True) if r]
    derived = extend_groups(kept, new, sub_layout)
    _assert_same_groups(group_factors(survivors + new, sub_layout), derived)
    assert {g.cls for g in derived} == {
        OdometryFactor,
        BearingRangeFactor,
        BearingFactor,
        RangeFactor,
    }


@pytest.mark.parametrize("policy", ["std", "pl", "oc"])
def test_covariance_from_the_solves_groups_equals_a_fresh_build(policy: str) -> None:
    """After an update the covariance reuses the solve's factor rows; bitwise a fresh build.

    Two ways to the window system: the kept rows linearized on the solve's layout
    (``WindowDiagnostics.kept_system``), and everything grouped anew.
    """
    from _streams import Driver, make_smoother, small_stream

    from swf_gtsam.window.diagnostics import WindowDiagnostics
    from swf_gtsam.window.policies import policy_for

    stream = small_stream(40, seed=2)
    d = Driver(stream, make_smoother(policy))
    checked = 0
    for step in stream.steps:
        d.step(step)
        sm = d.smoother
        keys = [k for k in sm.active_keys() if k not in sm.held_out_keys()]
        if sm.kept_rows is None or not keys:
            continue
        policy_unit = policy_for(policy)
        from_kept = WindowDiagnostics(policy_unit, sm.state, None, sm.kept_rows)
        assert from_kept.kept_system() is not None
        anew = WindowDiagnostics(policy_unit, sm.state, None, None)
        assert anew.kept_system() is None
        systems = [from_kept.system(anchor=True)]
        reused = [from_kept.covariance(k) for k in keys]
        systems.append(anew.system(anchor=True))
        fresh = [anew.covariance(k) for k in keys]
        for k, c in zip(keys, reused, strict=True):  # the facade takes the kept rows' path
            assert np.array_equal(c, sm.marginalCovariance(k))
        (layout, H, g, x_star) = systems[1]
        assert layout.keys == systems[0][0].keys
        # the kept rows' system is Hessian-only (its users need no gradient)
        assert np.array_equal(H, systems[0][1]) and systems[0][2] is None and g is not None
        assert np.array_equal(x_star, systems[0][3])
        for a, c in zip(reused, fresh, strict=True):
            assert np.array_equal(a, c)
        checked += 1
    assert checked >= 30


def test_batch_extends_its_groups_and_pattern_bitwise_as_built_anew() -> None:
    """Each re-solve extends the last groups and pattern; they equal a fresh build exactly."""
    from swf_gtsam.batch import BatchMap
    from swf_gtsam.window.linear_system import SparsePattern, StateLayout, group_factors

    stream = simulate(SimulationConfig(n_steps=120, seed=2))
    checked = {"n": 0}
    last: dict[str, tuple] = {}

    def check(self: BatchMap) -> None:
        layout, groups, pattern = self._layout_groups()
        fresh = group_factors(self.factors, layout)
        assert [g.signature for g in groups] == [g.signature for g in fresh]
        for a, b in zip(groups, fresh, strict=True):
            assert a.factors == b.factors
            assert np.array_equal(a.node, b.node) and np.array_equal(a.kernel[1], b.kernel[1])
            assert np.array_equal(a.sqrt_information, b.sqrt_information)
        anew = SparsePattern(fresh, layout)
        for name in ("inverse", "indices", "indptr"):
            assert np.array_equal(getattr(pattern, name), getattr(anew, name)), name
        checked["n"] += 1
        last["system"] = (layout, groups, pattern)

    _run_batch_seeing(stream, check)
    assert checked["n"] >= 4
    # a layout that does not start with the pattern's states is refused
    layout, groups, pattern = last["system"]
    reordered = StateLayout(layout.keys[::-1], layout.kinds[::-1])
    with pytest.raises(ValueError, match="does not extend"):
        pattern.extended(groups, reordered)
    with pytest.raises(ValueError, match="groups do not extend"):
        pattern.extended(groups[1:], layout)


def test_batch_chord_iterations_reach_the_same_solution(monkeypatch: pytest.MonkeyPatch) -> None:
    """Keeping the factorization in the tail of a solve changes the solution by < 1e-9."""
    import swf_gtsam.batch as batch_module
    from swf_gtsam.experiments.runner import run_batch

    stream = simulate(SimulationConfig(n_steps=120, seed=5))
    factorizations = {"n": 0}
    real = batch_module._factorize

    def counting(H, ordering=None):  # type: ignore[no-untyped-def]
        factorizations["n"] += 1
        return real(H, ordering)

    monkeypatch.setattr(batch_module, "_factorize", counting)
    chord = run_batch(stream)
    n_chord = factorizations["n"]
    factorizations["n"] = 0
    monkeypatch.setattr(batch_module, "CHORD_BELOW", 0.0)  # plain Gauss-Newton
    plain = run_batch(stream)
    assert factorizations["n"] > n_chord
    diff = chord.final_poses - plain.final_poses
    diff[:, 2] = (diff[:, 2] + np.pi) % (2 * np.pi) - np.pi
    assert np.abs(diff).max() < 1e-9


def test_batch_reuses_the_fill_reducing_order_of_a_pattern(monkeypatch: pytest.MonkeyPatch) -> None:
    """One minimum-degree ordering per sparsity pattern; the others refactor in that order."""
    import scipy.sparse.linalg

    import swf_gtsam.batch as batch_module
    from swf_gtsam.experiments.runner import run_batch

    stream = simulate(SimulationConfig(n_steps=120, seed=5))
    orders: list[str] = []
    real_splu = scipy.sparse.linalg.splu

    def splu(A, permc_spec, **kw):  # type: ignore[no-untyped-def]
        orders.append(permc_spec)
        return real_splu(A, permc_spec=permc_spec, **kw)

    monkeypatch.setattr(batch_module.scipy.sparse.linalg, "splu", splu)
    reused = run_batch(stream)
    solves = int(np.isfinite(reused.pose_estimates[:, 0]).sum())
    # the first factorization of each re-solve's pattern orders it; all others reuse that
    assert orders.count("MMD_AT_PLUS_A") == solves
    assert orders.count("NATURAL") > solves
    # every factorization ordered anew: the same solution
    monkeypatch.setattr(
        batch_module.BatchMap, "_factorize", lambda self, H: batch_module._factorize(H)
    )
    fresh = run_batch(stream)
    diff = reused.final_poses - fresh.final_poses
    diff[:, 2] = (diff[:, 2] + np.pi) % (2 * np.pi) - np.pi
    assert np.abs(diff).max() < 1e-9
    np.testing.assert_allclose(
        reused.pose_covariances, fresh.pose_covariances, rtol=1e-7, atol=1e-12
    )
    # the permuted factor solves H x = b
    H = scipy.sparse.random(30, 30, density=0.2, random_state=1)
    H = (H @ H.T + scipy.sparse.identity(30)).tocsc()
    H.sort_indices()
    first = batch_module._factorize(H)
    again = batch_module._factorize(2.0 * H, batch_module._ordering_of(H, first))
    b = np.random.default_rng(2).normal(size=(30, 2))
    np.testing.assert_allclose((2.0 * H) @ again.solve(b), b, atol=1e-12)


def test_prior_local_transform_equals_the_dense_product() -> None:
    """The marginal prior's rotation of pose rows/columns is T^T A T with the dense T."""
    from swf_gtsam.factors.base import StateKind
    from swf_gtsam.window.dense import scatter_add
    from swf_gtsam.window.marginal_prior import MarginalPrior

    rng = np.random.default_rng(9)
    kinds = (StateKind.POSE, StateKind.POINT, StateKind.POSE, StateKind.POSE, StateKind.POINT)
    keys = tuple(range(10, 15))
    m = sum(k.dim for k in kinds)
    a = rng.normal(size=(m, m))
    x_lin = {k: rng.normal(size=kind.dim) for k, kind in zip(keys, kinds, strict=True)}
    prior = MarginalPrior(keys, kinds, a @ a.T, rng.normal(size=m), x_lin, x_lin, constant=0.3)
    est = {k: v + rng.normal(scale=0.1, size=v.shape) for k, v in x_lin.items()}
    A_l, g_l, _ = prior.linearize(est, local=True)
    A_g, g_g, _ = prior.linearize(est, local=False)
    T = prior.global_D_local(est)
    np.testing.assert_allclose(A_l, T.T @ A_g @ T, rtol=0, atol=1e-12 * np.abs(A_g).max())
    np.testing.assert_allclose(g_l, T.T @ g_g, rtol=0, atol=1e-12 * np.abs(g_g).max())
    H, g = np.zeros((20, 20)), np.zeros(20)
    cols = rng.permutation(20)[:m]
    scatter_add(H, g, cols, A_l, g_l)
    H_ref, g_ref = np.zeros((20, 20)), np.zeros(20)
    H_ref[np.ix_(cols, cols)] += A_l
    g_ref[cols] += g_l
    assert np.array_equal(H, H_ref) and np.array_equal(g, g_ref)


@pytest.mark.parametrize("policy", ["std", "oc"])
def test_regrouping_from_the_last_solve_is_bitwise_a_fresh_grouping(policy: str) -> None:
    """Updates that extend the last solve's groups give bitwise what fresh groupings give."""
    from _streams import Driver, make_smoother, small_stream

    from swf_gtsam.window import solver as solver_module

    stream = small_stream(45, seed=8)
    fast, fresh = Driver(stream, make_smoother(policy)), Driver(stream, make_smoother(policy))
    extended = {"n": 0}
    real = solver_module.extend_groups

    def counting(*args):  # type: ignore[no-untyped-def]
        extended["n"] += 1
        return real(*args)

    solver_module.extend_groups = counting  # type: ignore[assignment]
    try:
        for step in stream.steps:
            fast.step(step)
            fresh.smoother = SlidingWindowSmoother.from_state(  # no rows of the last solve
                fresh.smoother.config, fresh.smoother.state
            )
            fresh.step(step)
            a, b = fast.smoother.state, fresh.smoother.state
            assert a.estimate.keys() == b.estimate.keys()
            for k in a.estimate:
                assert np.array_equal(a.estimate[k], b.estimate[k])
    finally:
        solver_module.extend_groups = real  # type: ignore[assignment]
    assert extended["n"] >= 35


@pytest.mark.parametrize("seed", range(10))
def test_layout_nodes_match_the_index(seed: int) -> None:
    from swf_gtsam.factors.base import StateKind

    rng = np.random.default_rng(seed)
    n = int(rng.integers(1, 30))
    keys = tuple(int(k) for k in rng.choice(2**62, size=n, replace=False))
    kinds = (StateKind.POSE, StateKind.POINT)
    layout = StateLayout(keys, tuple(kinds[i] for i in rng.integers(0, 2, size=n)))
    query = np.array(keys, dtype=np.int64)[rng.integers(0, n, size=(int(rng.integers(0, 9)), 2))]
    rows = layout.nodes(query)
    assert rows.shape == query.shape and rows.dtype == np.int64
    assert rows.tolist() == [[layout.index[int(k)] for k in row] for row in query]
    absent = max(keys) + 1
    with pytest.raises(KeyError, match=str(absent)):
        layout.nodes(np.array([keys[0], absent], dtype=np.int64))
    empty = StateLayout((), ())
    assert empty.nodes(np.zeros((0, 2), dtype=np.int64)).shape == (0, 2)
    with pytest.raises(KeyError, match="7"):
        empty.nodes(np.array([7], dtype=np.int64))


def test_compiled_column_blocks_match_the_slot_columns() -> None:
    """column_block and scatter (compiled loops) equal their numpy definitions."""
    from swf_gtsam.factors import BearingRangeFactor, OdometryFactor, PriorFactor
    from swf_gtsam.factors.base import StateKind

    rng = np.random.default_rng(6)
    keys = tuple(int(k) for k in rng.permutation(40)[:15])
    kinds = tuple(StateKind.POSE if i < 9 else StateKind.POINT for i in range(15))
    layout = StateLayout(keys, kinds)
    poses, points = keys[:9], keys[9:]
    factors: list = [PriorFactor(poses[3], [0.0, 0.0, 0.1], [0.1, 0.1, 0.01])]
    factors += [
        OdometryFactor(a, b, rng.normal(size=3), [0.1, 0.1, 0.02])
        for a, b in zip(poses[:-1], poses[1:], strict=True)
    ]
    factors += [
        BearingRangeFactor(
            poses[int(rng.integers(9))], points[int(rng.integers(6))], [0.2, 3.0], [0.05, 0.2]
        )
        for _ in range(30)
    ]
    for group in group_factors(factors, layout):
        cols = np.concatenate(group.columns(layout), axis=1)
        assert np.array_equal(group.column_block(layout), cols)
        g_idx, h_idx = group.scatter(layout)
        n = layout.size
        assert np.array_equal(g_idx, cols.ravel())
        assert np.array_equal(h_idx, (cols[:, :, None] * n + cols[:, None, :]).ravel())
        assert g_idx.dtype == h_idx.dtype == np.int64


def test_prior_estimates_in_a_layout_with_all_or_some_of_its_states() -> None:
    """estimates_in: rows and x_breve of the prior's states the layout holds, in prior order."""
    from swf_gtsam.factors.base import StateKind
    from swf_gtsam.window.marginal_prior import MarginalPrior

    rng = np.random.default_rng(9)
    keys = (40, 7, 12, 3, 25)
    kinds = (StateKind.POSE, StateKind.POINT, StateKind.POSE, StateKind.POINT, StateKind.POINT)
    breve = {k: rng.normal(size=kind.dim) for k, kind in zip(keys, kinds, strict=True)}
    m = sum(kind.dim for kind in kinds)
    prior = MarginalPrior(keys, kinds, np.eye(m), np.zeros(m), breve, breve)

    def expected(layout: StateLayout) -> tuple:
        held = [
            (layout.index[k], k, kind)
            for k, kind in zip(keys, kinds, strict=True)
            if k in layout.index
        ]
        poses = [(i, k) for i, k, kind in held if kind is StateKind.POSE]
        points = [(i, k) for i, k, kind in held if kind is StateKind.POINT]
        return (
            [i for i, _ in poses],
            [breve[k].tolist() for _, k in poses],
            [i for i, _ in points],
            [breve[k].tolist() for _, k in points],
        )

    everything = (99, 3, 40, 25, 12, 7)
    partial = (12, 99, 25, 40)  # 7 and 3 are not in this one
    for layout_keys in (everything, partial, everything):
        layout = StateLayout(
            layout_keys,
            tuple(StateKind.POSE if k in (40, 12, 99) else StateKind.POINT for k in layout_keys),
        )
        pose_rows, pose_x, point_rows, point_x = prior.estimates_in(layout)
        assert pose_x.shape[1] == 3 and point_x.shape[1] == 2
        got = (pose_rows.tolist(), pose_x.tolist(), point_rows.tolist(), point_x.tolist())
        assert got == expected(layout)


@pytest.mark.parametrize("local", [True, False])
def test_compiled_prior_terms_are_bitwise_the_numpy_ones(local: bool) -> None:
    """The planar prior's compiled cost and ``add_to`` equal its numpy path bit for bit.

    Headings are put just beyond +-pi from the expansion point, so the wrap is exercised.
    """
    from swf_gtsam.factors.base import StateKind
    from swf_gtsam.window.dense import scatter_add
    from swf_gtsam.window.marginal_prior import MarginalPrior

    rng = np.random.default_rng(11)
    kinds = (StateKind.POSE, StateKind.POINT, StateKind.POSE, StateKind.POSE, StateKind.POINT)
    keys = (3, 40, 5, 7, 41)
    m = sum(k.dim for k in kinds)
    a = rng.normal(size=(m, m))
    x_lin = {k: rng.normal(size=kind.dim) for k, kind in zip(keys, kinds, strict=True)}
    prior = MarginalPrior(keys, kinds, a @ a.T, rng.normal(size=m), x_lin, x_lin, constant=0.7)
    assert prior._compiled_flat
    layout_keys = (1, 3, 5, 7, 9, 40, 41, 42)
    layout_kinds = tuple(StateKind.POSE if k < 10 else StateKind.POINT for k in layout_keys)
    layout = StateLayout(layout_keys, layout_kinds)
    for trial in range(20):
        est = {k: rng.normal(size=3) if k < 10 else rng.normal(size=2) for k in layout_keys}
        for k in keys:
            est[k] = x_lin[k] + rng.normal(scale=0.5, size=x_lin[k].shape)
            if est[k].size == 3 and trial % 2:
                est[k][2] = x_lin[k][2] + rng.choice([-1.0, 1.0]) * (np.pi + 1e-3 * trial)
        x_hat = layout.stack(est)
        H0 = rng.normal(size=(layout.size, layout.size))
        g0 = rng.normal(size=layout.size)
        H, g = H0.copy(), g0.copy()
        cost = prior.add_to(H, g, layout, x_hat, local=local)
        cols, x = prior._in_layout(layout, x_hat)
        A, grad, cost_ref = prior._linearize_flat(x, local=local)
        H_ref, g_ref = H0.copy(), g0.copy()
        scatter_add(H_ref, g_ref, cols, A, grad)
        assert np.array_equal(H, H_ref) and np.array_equal(g, g_ref)
        assert cost == cost_ref
        assert prior.cost_at(layout, x_hat) == prior._cost(prior._delta_flat(x))


def test_invariant_prior_keeps_its_own_chart() -> None:
    """A prior subclass with its own difference (``inv``) does not take the compiled path."""
    from swf_gtsam.factors.base import StateKind
    from swf_gtsam.window.invariant import InvariantPrior

    kinds = (StateKind.POSE, StateKind.POINT)
    x_lin = {1: np.array([0.1, 0.2, 0.3]), 2: np.array([1.0, -1.0])}
    prior = InvariantPrior((1, 2), kinds, np.eye(5), np.zeros(5), x_lin, x_lin, anchor=1)
    assert prior.planar and not prior._compiled_flat


def test_rows_summed_into_chosen_columns_are_the_full_systems_block() -> None:
    """``accumulate_rows(..., columns=c)`` is bitwise ``H[ix(c, c)]``, ``g[c]`` of the full sum;
    a row on a column left out gives None (the caller then builds anew)."""
    from swf_gtsam.factors import BearingFactor, OdometryFactor
    from swf_gtsam.factors.base import StateKind
    from swf_gtsam.window.linear_system import accumulate_rows

    keys = tuple(range(10))
    kinds = tuple(StateKind.POSE if k < 6 else StateKind.POINT for k in keys)
    layout = StateLayout(keys, kinds)
    factors = [
        OdometryFactor(k, k + 1, [1.0, 0.0, 0.1], np.diag([0.1, 0.1, 0.01])) for k in range(5)
    ]
    factors += [BearingFactor(k, 6 + k % 4, [0.1 * k], [0.2]) for k in range(6)]
    groups = group_factors(factors, layout)
    rng = np.random.default_rng(4)
    x = rng.normal(size=(len(keys), 3))
    # keep the rows that touch neither pose 0 nor landmark 9
    out = {0, 9}
    picks = [(g, ~np.isin(g.node, list(out)).any(axis=1)) for g in groups]
    full = accumulate_rows(picks, layout, x, x, local=True)
    assert full is not None
    H_full, g_full, e_full = full
    cols = layout.column_indices([k for k in keys if k not in out])
    part = accumulate_rows(picks, layout, x, x, local=True, columns=cols)
    assert part is not None
    H, g, e = part
    assert np.array_equal(H, H_full[np.ix_(cols, cols)]) and np.array_equal(g, g_full[cols])
    assert e == e_full
    every = [(g, np.ones(len(g.factors), dtype=bool)) for g in groups]
    assert accumulate_rows(every, layout, x, x, local=True, columns=cols) is None


@pytest.mark.parametrize("seed", range(5))
def test_layout_column_indices_are_the_states_column_spans(seed: int) -> None:
    """``column_indices`` (vectorized) lists each state's ``columns`` span in the given order."""
    from swf_gtsam.factors.base import StateKind

    rng = np.random.default_rng(seed)
    choices = [StateKind.POSE, StateKind.POINT, StateKind.POSE3, StateKind.POINT3]
    n = int(rng.integers(1, 15))
    keys = tuple(int(k) for k in rng.permutation(100)[:n])
    kinds = tuple(choices[int(i)] for i in rng.integers(0, len(choices), size=n))
    layout = StateLayout(keys, kinds)
    asked = [keys[int(i)] for i in rng.permutation(n)[: int(rng.integers(0, n + 1))]]
    spans = [layout.columns(k) for k in asked]
    expected = [c for span in spans for c in range(span.start, span.stop)]
    got = layout.column_indices(asked)
    assert got.dtype == np.int64 and got.tolist() == expected


def _limit_step_numpy(
    offsets: np.ndarray, dx: np.ndarray, max_step: float
) -> tuple[np.ndarray, np.ndarray]:
    """The per-state step limit written with numpy reductions (the compiled loop's reference)."""
    worst = np.maximum.reduceat(np.abs(dx), offsets)
    limited = worst > max_step
    if not limited.any():
        return dx, limited
    scale = np.where(limited, max_step / np.where(limited, worst, 1.0), 1.0)
    with np.errstate(invalid="ignore"):  # an infinite entry scaled by 0 is NaN
        return dx * np.repeat(scale, np.diff(np.append(offsets, dx.size))), limited


@pytest.mark.parametrize("seed", range(10))
def test_compiled_step_limit_is_bitwise_the_numpy_reductions(seed: int) -> None:
    """``limit_step_per_state`` (one compiled pass) equals the numpy reductions bit for bit,
    non-finite entries included; an unlimited step is returned as the same array."""
    from swf_gtsam.window.solver import limit_step_per_state

    rng = np.random.default_rng(seed)
    dims = rng.choice([2, 3, 6], size=int(rng.integers(1, 12)))
    offsets = np.concatenate([[0], np.cumsum(dims)[:-1]]).astype(int)
    dx = rng.normal(scale=float(rng.choice([0.1, 1.0, 5.0])), size=int(dims.sum()))
    if seed % 3 == 0:
        dx[int(rng.integers(dx.size))] = np.nan
    if seed % 4 == 1:
        dx[int(rng.integers(dx.size))] = -np.inf
    for max_step in (0.05, 1.0, 100.0):
        out, limited = limit_step_per_state(offsets, dx, max_step)
        ref, ref_limited = _limit_step_numpy(offsets, dx, max_step)
        assert np.array_equal(limited, ref_limited)
        assert np.array_equal(out, ref, equal_nan=True)
        assert (out is dx) == (not ref_limited.any())


@pytest.mark.parametrize("seed", range(5))
def test_layout_gather_rows_is_bitwise_the_stack_of_the_unstacked_states(seed: int) -> None:
    """``gather_rows`` copies rows of another layout's stack: ``stack(source.unstack(x))``."""
    from swf_gtsam.factors.base import StateKind

    rng = np.random.default_rng(seed)
    choices = [StateKind.POSE, StateKind.POINT, StateKind.POSE3, StateKind.POINT3]
    n = int(rng.integers(2, 15))
    keys = tuple(int(k) for k in rng.permutation(100)[:n])
    kinds = tuple(choices[int(i)] for i in rng.integers(0, len(choices), size=n))
    source = StateLayout(keys, kinds)
    x = source.stack({k: rng.normal(size=kind.width) for k, kind in zip(keys, kinds, strict=True)})
    x[0, : kinds[0].width] = -0.0
    picked = [int(i) for i in rng.permutation(n)[: int(rng.integers(1, n + 1))]]
    target = StateLayout(tuple(keys[i] for i in picked), tuple(kinds[i] for i in picked))
    expected = target.stack(source.unstack(x))
    rows = target.rows_in(source)
    assert rows is not None
    got = target.gather_rows(rows, x)
    assert got.shape == expected.shape and got.flags.c_contiguous
    assert got.tobytes() == expected.tobytes()  # signed zeros included
    wide = np.zeros((n, 12))  # a wider source (a Pose3 elsewhere): the first columns only
    wide[:, : x.shape[1]] = x
    wide[:, x.shape[1] :] = 7.0
    assert target.gather_rows(rows, wide).tobytes() == expected.tobytes()
    assert np.array_equal(source.row_columns(rows), source.column_indices(target.keys))
    stranger = StateLayout((*target.keys, 1000), (*target.kinds, StateKind.POINT))
    assert stranger.rows_in(source) is None
