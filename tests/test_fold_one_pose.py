"""The one-pose fold's fast path is bitwise the general fold, and the facts it relies on.

The fast path (:func:`~swf_gtsam.window.marginalization.fold` with the solve's stacked states)
linearizes the dropped rows on the solve's layout and sums them into the fold's columns
(:func:`~swf_gtsam.window.linear_system.accumulate_row_subsets_on`), adds the old prior there
(:meth:`~swf_gtsam.window.marginal_prior.MarginalPrior.add_to_mapped`) and hands the map's
fold the old prior's difference read on that layout; the general path stacks the states on
the fold's layout and scatters the rows' blocks.
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np
import pytest
from _streams import Driver, make_smoother, small_stream

from swf_gtsam.factors.base import StateKind
from swf_gtsam.window import linear_system, map_conditional, marginalization
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.map import eliminate_map, split_leaving
from swf_gtsam.window.marginal_prior import (
    MarginalPrior,
    schur_complement_with_covariance,
    schur_complement_with_gain,
    solve_dropped,
)

POSE, POINT = StateKind.POSE, StateKind.POINT


def _prior_bytes(prior: Any) -> list[bytes]:
    """Every array of a prior, the map's conditional included (its covariance terms as held)."""
    if prior is None:
        return [b"none"]
    if isinstance(prior, map_conditional.MappedPrior):
        cov = prior.covariance
        out = _prior_bytes(prior.window)
        out += [np.asarray(prior.map_keys, dtype=np.int64).tobytes(), prior.map_point.tobytes()]
        out += [prior.gain.tobytes(), cov.base.tobytes()]
        return out + [u.tobytes() + c.tobytes() for u, c in cov.terms]
    out = [np.asarray(prior.keys, dtype=np.int64).tobytes(), prior.information.tobytes()]
    out += [prior.gradient.tobytes(), np.float64(prior.constant).tobytes()]
    for k in prior.keys:
        out += [prior.expansion_point[k].tobytes(), np.asarray(prior.prior_estimates[k]).tobytes()]
    return out


def _fingerprint(policy: str, map_size: int | None, steps: int = 70, **kw: Any) -> str:
    d = Driver(small_stream(steps, seed=3), make_smoother(policy, map_size=map_size, **kw))
    h = hashlib.sha256()

    def record(_: int, result: Any) -> None:
        st = d.smoother.state
        for key in sorted(st.estimate):
            h.update(np.int64(key).tobytes())
            h.update(st.estimate[key].tobytes())
        for prior in (st.prior, st.prior_free):
            for b in _prior_bytes(prior):
                h.update(b)
        h.update(np.float64(result.error).tobytes())
        h.update(repr(result.marginalized_keys).encode())

    d.run(callback=record)
    return h.hexdigest()


def _counting(monkeypatch: pytest.MonkeyPatch) -> list[bool]:
    """Record whether each fold's rows took a fast path (``accumulate_row_subsets_on``, its
    lean loop for one output included: one entry per fold)."""
    taken: list[bool] = []
    plain = marginalization.accumulate_row_subsets_on

    def counted(*args: Any, **kwargs: Any) -> Any:
        out = plain(*args, **kwargs)
        taken.append(out is not None)
        return out

    monkeypatch.setattr(marginalization, "accumulate_row_subsets_on", counted)
    return taken


def _general_rows(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every fold's rows on the general path (stacked on the fold's layout)."""
    monkeypatch.setattr(marginalization, "accumulate_row_subsets_on", lambda *a, **k: None)


CASES = [
    ("std", None),
    ("pl", None),
    ("oc", None),
    ("inv", None),
    ("oc", 0),
    ("std", 4),
    ("oc", 4),
    ("inv", 4),
]


@pytest.mark.parametrize(("policy", "map_size"), CASES)
def test_fast_fold_is_the_general_fold_bitwise(
    policy: str, map_size: int | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A run whose folds take the fast path equals one whose folds all take the general path:
    every step's estimates, prior (the map's gain and covariance terms included), error and
    marginalized keys, bit for bit."""
    with monkeypatch.context() as m:
        taken = _counting(m)
        fast = _fingerprint(policy, map_size)
    assert len(taken) > 40 and all(taken)
    with monkeypatch.context() as m:
        _general_rows(m)
        assert _fingerprint(policy, map_size) == fast


@pytest.mark.parametrize(("policy", "map_size"), [("oc", None), ("std", 0), ("inv", None)])
def test_fast_fold_with_the_anchor_free_prior(
    policy: str, map_size: int | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With ``anchor_free_prior`` (two outputs per fold, each its own subset of the rows and
    its own old prior) the fast fold is the general fold too, both priors bit for bit."""
    with monkeypatch.context() as m:
        taken = _counting(m)
        fast = _fingerprint(policy, map_size, anchor_free_prior=True)
    assert len(taken) > 40 and all(taken)
    _general_rows(monkeypatch)
    assert _fingerprint(policy, map_size, anchor_free_prior=True) == fast


@pytest.mark.parametrize(("policy", "map_size"), [("oc", None), ("std", 4)])
def test_fast_rows_with_the_prior_on_the_fold_layout(
    policy: str, map_size: int | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The mixed path (rows on the solve's layout, the old prior added on the fold's layout and
    the map's difference read there) is the same run too."""
    fast = _fingerprint(policy, map_size)
    monkeypatch.setattr(MarginalPrior, "add_to_mapped", lambda *a, **k: None)
    monkeypatch.setattr(MarginalPrior, "add_to_mapped_delta", lambda *a, **k: None)
    assert _fingerprint(policy, map_size) == fast


@pytest.mark.parametrize("policy", ["std", "oc", "inv"])
def test_rows_on_the_solve_layout_are_the_rows_on_the_fold_layout(
    policy: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Every fold's systems from the fast path equal, array for array, those of
    ``accumulate_row_subsets`` with the points stacked on the fold's layout (groups of fewer
    than 8 rows and of more, whose error is summed apart)."""
    plain = marginalization.accumulate_row_subsets_on
    plain_rows = linear_system._all_rows_on
    plain_columns = StateLayout.columns_in
    checked, many, lean = [0], [0], [0]
    fold_layouts: list[StateLayout] = []

    def columns_in(self: StateLayout, source: StateLayout) -> np.ndarray:
        fold_layouts.append(self)
        return plain_columns(self, source)

    def counted_rows(*args: Any) -> Any:  # the lean loop, checked by compared around it
        out = plain_rows(*args)
        lean[0] += out is not None
        return out

    def compared(picks, source, column_map, size, x_hat, x_star, subsets, *, local):  # type: ignore[no-untyped-def]
        out = plain(picks, source, column_map, size, x_hat, x_star, subsets, local=local)
        if out is None:
            return None
        layout = fold_layouts[-1]
        assert layout.size == size
        # the points on the fold's layout (a state the solve lacks, such as inv's anchor, is
        # touched by no row: zeros)
        x_h, x_s = np.zeros((len(layout.keys), 3)), np.zeros((len(layout.keys), 3))
        for i, k in enumerate(layout.keys):
            if k in source.index:
                x_h[i], x_s[i] = x_hat[source.index[k]], x_star[source.index[k]]
        ref = linear_system.accumulate_row_subsets(picks, layout, x_h, x_s, subsets, local=local)
        for (H, g, e), (H_r, g_r, e_r) in zip(out, ref, strict=True):
            assert H.tobytes() == H_r.tobytes() and g.tobytes() == g_r.tobytes() and e == e_r
        checked[0] += 1
        many[0] += any(int(np.count_nonzero(mask)) >= 8 for _, mask in picks)
        return out

    monkeypatch.setattr(StateLayout, "columns_in", columns_in)
    monkeypatch.setattr(marginalization, "accumulate_row_subsets_on", compared)
    monkeypatch.setattr(linear_system, "_all_rows_on", counted_rows)
    Driver(small_stream(70, seed=3), make_smoother(policy, map_size=None)).run()
    assert many[0] > 5 and checked[0] - many[0] > 5  # groups of 8 or more rows, and fewer
    assert lean[0] > 5  # folds whose rows took the lean loop


def test_numpy_sums_fewer_than_8_terms_in_order() -> None:
    """``np.sum`` of fewer than 8 float64 terms is the sum in row order (what the compiled
    accumulation does); from 8 terms on it is not always (why a group of 8 or more rows has
    its error summed by ``np.sum``)."""
    rng = np.random.default_rng(0)
    differs = False
    for n in range(1, 12):
        for _ in range(300):
            a = rng.random(n) * 10.0 ** rng.integers(-6, 6, n)
            total = 0.0
            for v in a:
                total += float(v)
            if n < 8:
                assert float(a.sum()) == total
            elif float(a.sum()) != total:
                differs = True
    assert differs


def _random_layout(rng: np.random.Generator, keys: list[int]) -> StateLayout:
    kinds = tuple(POSE if rng.random() < 0.5 else POINT for _ in keys)
    return StateLayout(tuple(keys), kinds)


def test_columns_in_maps_each_state_to_its_columns() -> None:
    """``columns_in``: each column of the source goes to the same state's column here, -1 for
    a state not here; states here that the source lacks get none."""
    rng = np.random.default_rng(1)
    for _ in range(30):
        keys = [int(k) for k in rng.choice(1000, size=12, replace=False)]
        source = _random_layout(rng, keys)
        kind_of = dict(zip(source.keys, source.kinds, strict=True))
        mine = [int(k) for k in rng.permutation(keys)[: int(rng.integers(1, 12))]]
        extra = [5000 + i for i in range(int(rng.integers(0, 3)))]
        here_keys = tuple(rng.permutation(mine + extra).tolist())
        layout = StateLayout(here_keys, tuple(kind_of.get(k, POINT) for k in here_keys))
        got = layout.columns_in(source)
        want = np.full(source.size, -1, dtype=np.int64)
        for k in mine:
            src, dst = source.columns(k), layout.columns(k)
            want[src] = np.arange(dst.start, dst.stop)
        assert got.dtype == np.int64 and np.array_equal(got, want)


def _planar_prior(rng: np.random.Generator, keys: tuple[int, ...], kinds: tuple[StateKind, ...]):
    n = sum(k.dim for k in kinds)
    M = rng.normal(size=(n + 2, n))
    x_lin = {k: rng.normal(size=kind.dim) for k, kind in zip(keys, kinds, strict=True)}
    for k, kind in zip(keys, kinds, strict=True):
        if kind is POSE:
            x_lin[k][2] = 3.1  # headings near pi: the wrap matters
    breve = {k: v + 0.1 for k, v in x_lin.items()}
    return MarginalPrior(keys, kinds, M.T @ M, rng.normal(size=n), x_lin, breve, constant=0.7)


def test_prior_terms_on_a_mapped_layout_are_add_to() -> None:
    """``add_to_mapped`` on the source's stacked states equals ``add_to`` on the layout whose
    columns the map gives; ``delta_in`` equals ``(column_indices, delta)``, for either."""
    rng = np.random.default_rng(2)
    for _ in range(20):
        keys = tuple(int(k) for k in rng.choice(500, size=9, replace=False))
        source = _random_layout(rng, list(keys))
        estimate = {
            k: rng.normal(size=kind.dim) + (np.array([0, 0, 3.0]) if kind is POSE else 0.0)
            for k, kind in zip(source.keys, source.kinds, strict=True)
        }
        kind_of = dict(zip(source.keys, source.kinds, strict=True))
        mine = tuple(int(k) for k in rng.permutation(keys)[:6])
        layout = StateLayout(mine, tuple(kind_of[k] for k in mine))
        prior_keys = tuple(int(k) for k in rng.permutation(mine)[:4])
        prior = _planar_prior(rng, prior_keys, tuple(kind_of[k] for k in prior_keys))
        x_source, x_here = source.stack(estimate), layout.stack(estimate)
        for local in (False, True):
            H0 = rng.normal(size=(layout.size, layout.size))
            g0 = rng.normal(size=layout.size)
            H1, g1 = H0.copy(), g0.copy()
            c0 = prior.add_to(H0, g0, layout, x_here, local=local)
            column_map = layout.columns_in(source)
            c1 = prior.add_to_mapped(H1, g1, source, x_source, column_map, local=local)
            assert c1 == c0 and H1.tobytes() == H0.tobytes() and g1.tobytes() == g0.tobytes()
        cols, delta = prior.delta_in(layout, x_here)
        assert np.array_equal(cols, layout.column_indices(prior_keys))
        assert delta.tobytes() == prior.delta(estimate).tobytes()
        cols_s, delta_s = prior.delta_in(source, x_source)
        assert np.array_equal(layout.columns_in(source)[cols_s], cols)
        assert delta_s.tobytes() == delta.tobytes()
        # a state without a column there: nothing added
        outside = StateLayout(mine[:1], (kind_of[mine[0]],))
        if any(k not in mine[:1] for k in prior_keys):
            H = np.zeros((outside.size, outside.size))
            got = prior.add_to_mapped(
                H, np.zeros(outside.size), source, x_source, outside.columns_in(source), local=False
            )
            assert got is None and not H.any()


@pytest.mark.parametrize("singular", [False, True])
def test_schur_covariance_is_the_separate_solve(singular: bool) -> None:
    """``schur_complement_with_covariance``: the gain's outputs of
    ``schur_complement_with_gain`` and ``A_MM^-1`` equal to ``solve_dropped(A_MM, I)``, bitwise
    (the Cholesky factor shared; the pseudo-inverse for a singular ``A_MM``)."""
    rng = np.random.default_rng(3)
    n, m = 9, 3
    J = rng.normal(size=(12, n))
    if singular:
        J[:, 1] = J[:, 0]  # two dropped columns alike: A_MM only semi-definite
    H, g = J.T @ J, J.T @ rng.normal(size=12)
    keep, drop = slice(m, n), slice(0, m)
    A, b, dc, sol, sigma = schur_complement_with_covariance(H, g, keep, drop)
    ref = schur_complement_with_gain(H, g, keep, drop)
    assert A.tobytes() == ref[0].tobytes() and b.tobytes() == ref[1].tobytes()
    assert dc == ref[2] and sol.tobytes() == ref[3].tobytes()
    assert sigma.tobytes() == solve_dropped(H[:m, :m], np.eye(m)).tobytes()


def test_no_budget_sends_every_eligible_landmark_to_the_map() -> None:
    """``split_leaving`` without a budget is its ranking with a budget never reached."""
    rng = np.random.default_rng(4)
    for _ in range(30):
        leaving = [int(k) for k in rng.choice(100, size=int(rng.integers(0, 6)), replace=False)]
        eligible = {k for k in leaving if rng.random() < 0.7}
        map_keys = {int(k) for k in rng.choice(range(100, 200), size=5, replace=False)}
        last_seen = {k: int(rng.integers(0, 9)) for k in [*leaving, *map_keys]}
        assert split_leaving(leaving, eligible, map_keys, last_seen, None) == split_leaving(
            leaving, eligible, map_keys, last_seen, 10**9
        )


def test_window_prior_reads_the_map_estimates_of_a_mapped_prior() -> None:
    """A ``MappedPrior``'s elimination reports the same map estimates (same arrays, same
    order) as read off its full prior's ``prior_estimates``."""
    rng = np.random.default_rng(5)
    kinds = (POSE, POINT, POINT, POSE, POINT, POINT)
    keys = (10, 31, 12, 13, 24, 15)
    full = _planar_prior(rng, keys, kinds)
    wp = eliminate_map(full, {31, 24, 15})
    mapped = map_conditional.MappedPrior(
        wp.prior, wp.map_keys, wp.map_point, wp.gain, wp.covariance, wp.map_estimates
    )
    assert mapped.planar
    for requested in ({31, 24, 15}, {31, 15}):
        got = eliminate_map(mapped, requested)
        want = {k: mapped.prior_estimates[k] for k in got.map_keys}
        assert list(got.map_estimates) == list(want)
        assert all(got.map_estimates[k] is want[k] for k in want)
