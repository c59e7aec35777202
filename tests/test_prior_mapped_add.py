"""``MarginalPrior.add_to_mapped_delta`` by one compiled call equals the code it replaces.

``prior_kernels.add_prior_terms_mapped`` gathers the prior's columns through the column map
and adds the terms (``add_prior_terms_delta``) in one call; the replaced code gathered with
numpy, tested ``min() < 0`` and called ``add_prior_terms_delta``. Compared bitwise (``H``,
``g``, the cost, the columns, the difference) on random priors and layouts (global and local
charts, states the fold's layout lacks: nothing added), and on every call of map runs; a
planted bug (a missing state's column written) is caught.
"""

from __future__ import annotations

import numpy as np
import pytest
from _streams import Driver, make_smoother, small_stream

from swf_gtsam.factors.base import StateKind
from swf_gtsam.window import marginal_prior, prior_kernels
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.marginal_prior import MarginalPrior

POSE, POINT = StateKind.POSE, StateKind.POINT


def _reference(
    prior: MarginalPrior,
    H: np.ndarray,
    g: np.ndarray,
    source: StateLayout,
    x_source: np.ndarray,
    column_map: np.ndarray,
    local: bool,
) -> tuple[float, np.ndarray, np.ndarray] | None:
    """The replaced body of ``add_to_mapped_delta``."""
    if not prior.keys or not prior._compiled_flat:
        return None
    try:
        cols, x = prior._in_layout(source, x_source)
    except KeyError:
        return None
    mapped = column_map[cols]
    if mapped.min() < 0:
        return None
    x_lin, pose_offsets, _ = prior._flat
    cost, delta = prior_kernels.add_prior_terms_delta(
        H, g, mapped, x, x_lin, pose_offsets,
        prior.constant, prior.gradient, prior.information, local,
    )  # fmt: skip
    return float(cost), mapped, delta


def _case(rng: np.random.Generator, n_fold: int) -> tuple:
    keys = tuple(int(k) for k in rng.choice(400, size=8, replace=False))
    kinds = tuple(POSE if rng.random() < 0.5 else POINT for _ in keys)
    source = StateLayout(keys, kinds)
    estimate = {
        k: rng.normal(size=kind.dim) + (np.array([0, 0, 3.1]) if kind is POSE else 0.0)
        for k, kind in zip(keys, kinds, strict=True)
    }
    kind_of = dict(zip(keys, kinds, strict=True))
    mine = tuple(int(k) for k in rng.permutation(keys)[:n_fold])
    layout = StateLayout(mine, tuple(kind_of[k] for k in mine))
    prior_keys = tuple(int(k) for k in rng.permutation(keys)[:4])
    p_kinds = tuple(kind_of[k] for k in prior_keys)
    m = sum(k.dim for k in p_kinds)
    M = rng.normal(size=(m + 2, m))
    x_lin = {k: estimate[k] + rng.normal(size=kind_of[k].dim) for k in prior_keys}
    prior = MarginalPrior(
        prior_keys, p_kinds, M.T @ M, rng.normal(size=m), x_lin, dict(x_lin), constant=0.3
    )
    return prior, source, source.stack(estimate), layout


def _compare(prior, source, x_source, layout, rng, local) -> bool:  # type: ignore[no-untyped-def]
    column_map = layout.columns_in(source)
    H0, g0 = rng.normal(size=(layout.size, layout.size)), rng.normal(size=layout.size)
    H1, g1 = H0.copy(), g0.copy()
    want = _reference(prior, H0, g0, source, x_source, column_map, local)
    got = prior.add_to_mapped_delta(H1, g1, source, x_source, column_map, local=local)
    assert H1.tobytes() == H0.tobytes() and g1.tobytes() == g0.tobytes()
    if want is None:
        assert got is None
        return False
    assert got is not None
    assert got[0] == want[0] and type(got[0]) is float
    assert got[1].dtype == want[1].dtype and got[1].tobytes() == want[1].tobytes()
    assert got[2].tobytes() == want[2].tobytes()
    return True


@pytest.mark.parametrize("local", [False, True])
def test_mapped_add_equals_the_replaced_code(local: bool) -> None:
    rng = np.random.default_rng(7 + local)
    added = missing = 0
    for _ in range(60):
        n_fold = int(rng.integers(4, 9))  # a fold layout with or without every prior state
        case = _case(rng, n_fold)
        if _compare(*case, rng, local):
            added += 1
        else:
            missing += 1
    assert added >= 5 and missing >= 5


def test_a_run_with_the_map_equals_the_replaced_code() -> None:
    calls = {"added": 0}
    plain = MarginalPrior.add_to_mapped_delta

    def checked(self, H, g, source, x_source, column_map, *, local):  # type: ignore[no-untyped-def]
        H0, g0 = H.copy(), g.copy()
        want = _reference(self, H0, g0, source, x_source, column_map, local)
        got = plain(self, H, g, source, x_source, column_map, local=local)
        assert H.tobytes() == H0.tobytes() and g.tobytes() == g0.tobytes()
        assert (got is None) == (want is None)
        if got is not None:
            assert got[0] == want[0] and got[1].tobytes() == want[1].tobytes()
            assert got[2].tobytes() == want[2].tobytes()
            calls["added"] += 1
        return got

    mp = pytest.MonkeyPatch()
    mp.setattr(MarginalPrior, "add_to_mapped_delta", checked)
    try:
        for policy in ("oc", "std"):
            Driver(small_stream(60, seed=6), make_smoother(policy, map_size=None)).run()
    finally:
        mp.undo()
    assert calls["added"] >= 50


def test_the_comparison_catches_a_planted_bug(monkeypatch: pytest.MonkeyPatch) -> None:
    """The kernel without its negative-column test: terms land in the wrong entries."""
    plain = prior_kernels.add_prior_terms_mapped

    def no_check(H, g, column_map, source_cols, *rest):  # type: ignore[no-untyped-def]
        cols = np.abs(column_map[source_cols])
        cost, d = prior_kernels.add_prior_terms_delta(H, g, cols, *rest)
        return True, cost, cols, d

    monkeypatch.setattr(marginal_prior, "add_prior_terms_mapped", no_check)
    rng = np.random.default_rng(9)
    with pytest.raises(AssertionError):
        for _ in range(60):
            _compare(*_case(rng, int(rng.integers(4, 7))), rng, False)
    assert plain is prior_kernels.add_prior_terms_mapped
