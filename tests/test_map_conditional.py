"""The map held as a conditional (``map_conditional``) against the full prior's elimination."""

from __future__ import annotations

import copy
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gtsam
import numpy as np
import pytest
from _streams import Driver, is_landmark, make_smoother, small_stream

from swf_gtsam.factors import StateKind
from swf_gtsam.window import SlidingWindowSmoother, map_conditional
from swf_gtsam.window.map import eliminate_map, map_covariances
from swf_gtsam.window.map_conditional import MapCovariance, MappedPrior
from swf_gtsam.window.marginal_prior import MarginalPrior

POSE, POINT = StateKind.POSE, StateKind.POINT


@pytest.fixture
def full_elimination() -> Iterator[None]:
    """The reference: the full prior folded and its map block eliminated every step."""
    map_conditional.FACTORED_MAP = False
    try:
        yield
    finally:
        map_conditional.FACTORED_MAP = True


def _full_prior(rng: np.random.Generator) -> MarginalPrior:
    kinds = (POSE, POINT, POINT, POSE, POINT, POINT, POINT)
    keys = (10, 31, 12, 13, 24, 15, 16)
    n = sum(k.dim for k in kinds)
    M = rng.normal(size=(n + 3, n))
    x_lin = {k: rng.normal(size=kind.dim) for k, kind in zip(keys, kinds, strict=True)}
    breve = {k: v + 0.1 for k, v in x_lin.items()}
    return MarginalPrior(keys, kinds, M.T @ M, rng.normal(size=n), x_lin, breve, constant=1.5)


def _mapped(full: MarginalPrior, map_keys: set[int]) -> MappedPrior:
    wp = eliminate_map(full, map_keys)
    return MappedPrior(
        wp.prior, wp.map_keys, wp.map_point, wp.gain, wp.covariance, wp.map_estimates
    )


def _columns(prior: MarginalPrior, keys: tuple[int, ...]) -> np.ndarray:
    offsets = np.cumsum([0, *prior.dims])
    at = {k: i for i, k in enumerate(prior.keys)}
    return np.concatenate([np.arange(offsets[at[k]], offsets[at[k] + 1]) for k in keys])


def _assert_same_quadratic(
    a: MarginalPrior, b: MarginalPrior, rtol: float, points_atol: float = 0.0
) -> None:
    """``a`` and ``b`` are the same prior up to the order of their states (and rounding).

    ``points_atol``: how far the expansion points and prior estimates may be apart (the
    estimates they were taken from agree to rounding only).
    """
    assert sorted(a.keys) == sorted(b.keys)
    order = tuple(a.keys)
    ca, cb = _columns(a, order), _columns(b, order)
    scale = np.max(np.abs(a.information))
    A_a, A_b = a.information[np.ix_(ca, ca)], b.information[np.ix_(cb, cb)]
    np.testing.assert_allclose(A_a, A_b, rtol=0, atol=rtol * scale)
    np.testing.assert_allclose(a.gradient[ca], b.gradient[cb], rtol=0, atol=rtol * scale)
    assert a.constant == pytest.approx(b.constant, rel=rtol, abs=rtol)
    for k in order:
        np.testing.assert_allclose(a.expansion_point[k], b.expansion_point[k], 0, points_atol)
        np.testing.assert_allclose(a.prior_estimates[k], b.prior_estimates[k], 0, points_atol)


def test_the_conditional_is_the_full_prior() -> None:
    full = _full_prior(np.random.default_rng(0))
    mapped = _mapped(full, {31, 24, 16})
    assert mapped.window.keys == (10, 12, 13, 15) and mapped.map_keys == (16, 24, 31)
    _assert_same_quadratic(mapped, full, 1e-11)
    assert mapped.is_finite() and mapped.planar


def test_reactivating_is_eliminating_fewer_map_landmarks() -> None:
    full = _full_prior(np.random.default_rng(1))
    mapped = _mapped(full, {31, 24, 16, 15})
    for kept in ({31, 16}, {24}, set()):
        ours, theirs = mapped.eliminated(frozenset(kept)), eliminate_map(full, kept)
        assert set(ours.map_keys) == kept and ours.prior.keys[:4] == (10, 12, 13, 15)[:4]
        _assert_same_quadratic(ours.prior, theirs.prior, 1e-10)
        # the map's conditional: gain over the window prior's columns, covariance A_dd^-1
        rows = {k: i for i, k in enumerate(theirs.map_keys)}
        perm = np.array([2 * rows[k] + j for k in ours.map_keys for j in range(2)], dtype=int)
        cols = _columns(theirs.prior, ours.prior.keys)
        np.testing.assert_allclose(
            ours.gain[:, :-1], theirs.gain[perm][:, cols], rtol=0, atol=1e-10
        )
        np.testing.assert_allclose(ours.gain[:, -1], theirs.gain[perm, -1], rtol=0, atol=1e-10)
        np.testing.assert_allclose(
            ours.map_covariance, theirs.map_covariance[np.ix_(perm, perm)], rtol=0, atol=1e-10
        )


def test_map_covariance_terms_sum_to_the_matrix() -> None:
    rng = np.random.default_rng(2)
    B = rng.normal(size=(4, 4))
    cov = MapCovariance.of(B @ B.T)
    dense = B @ B.T
    for n_rows, rank in ((4, 3), (6, 2), (6, 1), (10, 2)):
        U, L = rng.normal(size=(n_rows, rank)), rng.normal(size=(rank, rank))
        cov = cov.plus(U, L @ L.T)
        grown = np.zeros((n_rows, n_rows))
        grown[: dense.shape[0], : dense.shape[0]] = dense
        dense = grown + U @ L @ L.T @ U.T
    assert cov.size == 10 and len(cov.terms) == 4 and cov.finite
    np.testing.assert_allclose(cov.matrix, dense, rtol=0, atol=1e-12)
    cols = np.array([1, 5, 8])
    np.testing.assert_allclose(cov.columns(cols), dense[:, cols], rtol=0, atol=1e-12)
    blocks = cov.diagonal_blocks([0, 2, 4])
    for b, at in zip(blocks, (0, 2, 4), strict=True):
        np.testing.assert_allclose(b, dense[2 * at : 2 * at + 2, 2 * at : 2 * at + 2], atol=1e-12)
    keep = np.array([0, 1, 4, 5, 8, 9])
    np.testing.assert_allclose(cov.rows(keep).matrix, dense[np.ix_(keep, keep)], atol=1e-12)
    bad = cov.plus(np.full((10, 1), np.nan), np.eye(1))
    assert not bad.finite


def _as_full(sm: SlidingWindowSmoother) -> SlidingWindowSmoother:
    """A copy of ``sm`` whose priors are plain full priors (the reference path's state)."""
    other = copy.deepcopy(sm)
    st = other.state
    for name in ("prior", "prior_free"):
        p = getattr(st, name)
        if isinstance(p, MappedPrior):
            plain = MarginalPrior(
                p.keys,
                p.kinds,
                p.information.copy(),
                p.gradient.copy(),
                dict(p.expansion_point),
                dict(p.prior_estimates),
                p.constant,
            )
            setattr(st, name, plain)
    st.window_prior = st.window_prior_free = None
    return other


def _estimates(sm: SlidingWindowSmoother) -> dict[int, np.ndarray]:
    return {k: v.copy() for k, v in sm.state.estimate.items()}


def _close(a: dict[int, np.ndarray], b: dict[int, np.ndarray]) -> float:
    assert a.keys() == b.keys()
    return max(float(np.max(np.abs(a[k] - b[k]))) for k in a)


def _step(driver: Driver, sm: SlidingWindowSmoother, inputs: tuple[Any, ...]) -> Any:
    result = sm.update(*inputs)
    for key in result.marginalized_keys + result.dropped_keys:
        i = int(gtsam.Symbol(key).index())
        if is_landmark(key) and i in driver.front_end.active_landmarks:
            driver.front_end.landmark_marginalized(i)
    return result


@pytest.mark.parametrize(("policy", "map_size"), [("oc", None), ("std", None), ("oc", 30)])
def test_every_step_is_the_full_elimination_to_rounding(
    policy: str, map_size: int | None, tmp_path: Path
) -> None:
    """From the same state, one step with the conditional and one with the full prior agree.

    Without a budget the stream closes loops (map landmarks re-activated); with
    ``map_size=30`` the budget evicts map landmarks (the least recently seen, so none comes
    back). Half-way the conditional smoother is saved and restored.
    """
    stream = small_stream(240, seed=1)
    sm = make_smoother(policy, map_size=map_size)
    driver = Driver(stream, sm)
    counts = {"reactivated": 0, "evicted": 0, "map": 0, "pending": 0}
    for k, step in enumerate(stream.steps):
        if k == 120:
            sm = SlidingWindowSmoother.load(sm.save(tmp_path / "half.npz"))
            driver.smoother = sm
        inputs = driver.inputs(step)
        map_before = set(sm.state.map_keys)
        reference = _as_full(sm)
        map_conditional.FACTORED_MAP = False
        try:
            expected = reference.update(*inputs)
        finally:
            map_conditional.FACTORED_MAP = True
        result = _step(driver, sm, inputs)
        driver.k += 1
        assert result.marginalized_keys == expected.marginalized_keys
        assert result.reactivated_keys == expected.reactivated_keys
        assert result.map_entered_keys == expected.map_entered_keys
        assert sm.state.map_keys == reference.state.map_keys
        assert _close(_estimates(sm), _estimates(reference)) < 1e-9
        if sm.state.map_keys:
            _assert_same_quadratic(
                sm.state.solve_prior(), reference.state.solve_prior(), 1e-9, 1e-9
            )
            if isinstance(sm.state.prior, MappedPrior):
                counts["pending"] = max(counts["pending"], len(sm.state.prior.covariance.terms))
        counts["reactivated"] += len(result.reactivated_keys)
        counts["evicted"] += len(map_before.intersection(result.marginalized_keys))
        counts["map"] = max(counts["map"], len(sm.state.map_keys))
    assert isinstance(sm.state.prior, MappedPrior)
    assert counts["pending"] >= 2
    if map_size is None:
        assert counts["map"] >= 30 and counts["evicted"] == 0 and counts["reactivated"] >= 15
    else:
        assert counts["map"] == map_size and counts["evicted"] >= 10


def test_a_run_with_the_conditional_follows_the_full_elimination(full_elimination: None) -> None:
    """Whole runs: the differences stay at rounding (the solve's stopping rule carries them)."""
    stream = small_stream(300, seed=1)
    reference = Driver(stream, make_smoother("oc", map_size=None))
    log_ref: list[dict[int, np.ndarray]] = []
    reference.run(callback=lambda _k, _r: log_ref.append(_estimates(reference.smoother)))
    map_conditional.FACTORED_MAP = True
    ours = Driver(stream, make_smoother("oc", map_size=None))
    log: list[dict[int, np.ndarray]] = []
    ours.run(callback=lambda _k, _r: log.append(_estimates(ours.smoother)))
    assert isinstance(ours.smoother.state.prior, MappedPrior)
    assert not isinstance(reference.smoother.state.prior, MappedPrior)
    assert max(_close(a, b) for a, b in zip(log, log_ref, strict=True)) < 1e-7
    wanted = ours.smoother.map_keys()[:5]
    ours_cov = ours.smoother.marginal_covariances(wanted)
    ref_cov = reference.smoother.marginal_covariances(wanted)
    for k in wanted:
        np.testing.assert_allclose(ours_cov[k], ref_cov[k], rtol=1e-6, atol=1e-12)


def test_covariances_of_the_conditional_are_the_full_ones() -> None:
    full = _full_prior(np.random.default_rng(3))
    mapped = _mapped(full, {31, 24, 16})
    ours, theirs = mapped.eliminated(frozenset({31, 24, 16})), eliminate_map(full, {31, 24, 16})
    estimate = {k: full.expansion_point[k] + 0.01 for k in full.keys}
    rng = np.random.default_rng(4)
    n_w = ours.prior.information.shape[0]
    R = rng.normal(size=(n_w, n_w))
    sigma_w = R @ R.T

    def times(cols: list[int]) -> Any:
        def apply(rhs: np.ndarray) -> np.ndarray:
            return sigma_w[np.ix_(cols, cols)] @ rhs

        return apply

    cols = list(range(n_w))
    a = map_covariances(ours, estimate, [24, 31], times(cols))
    b = map_covariances(theirs, estimate, [24, 31], times(cols))
    for k in (24, 31):
        np.testing.assert_allclose(a[k], b[k], rtol=1e-10, atol=1e-12)
