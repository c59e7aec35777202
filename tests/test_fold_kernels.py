"""The fold's compiled loops and entry points are the numpy expressions they replace, bitwise.

:mod:`swf_gtsam.window.fold_kernels` (gathers, differences, symmetrization, finiteness around
the Schur complement's BLAS products), :func:`schur_complement_leading` (against
``schur_complement_with_covariance`` / ``_with_gain`` on the leading slices, errors included),
:meth:`MarginalPrior.add_to_mapped_delta` (against ``add_to_mapped`` and ``delta_in``) and
:meth:`MapCovariance.plus` with a known finiteness.
"""

from __future__ import annotations

import numpy as np
import pytest

from swf_gtsam.factors.base import StateKind
from swf_gtsam.window import fold_kernels as fk
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.map_conditional import MapCovariance
from swf_gtsam.window.marginal_prior import (
    MarginalPrior,
    schur_complement_leading,
    schur_complement_with_covariance,
    schur_complement_with_gain,
)

POSE, POINT = StateKind.POSE, StateKind.POINT


def _spd(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    J = rng.normal(size=(n + 3, n)) * 10.0 ** rng.integers(-3, 3, n)
    return J.T @ J, J.T @ rng.normal(size=J.shape[0])


def test_dropped_rhs_is_the_column_stack_and_its_checks() -> None:
    rng = np.random.default_rng(0)
    for n_m in (1, 2, 3, 5):
        H, g = _spd(rng, 11)
        rhs, finite = fk.dropped_rhs(H, g, n_m)
        want = np.column_stack([H[:n_m, n_m:], g[:n_m]])
        assert finite and rhs.tobytes() == want.tobytes() and rhs.shape == want.shape
        for where in ("mm", "mr", "g", "kept"):
            Hb, gb = H.copy(), g.copy()
            if where == "mm":
                Hb[n_m - 1, 0] = np.nan
            elif where == "mr":
                Hb[0, n_m + 1] = np.inf
            elif where == "g":
                gb[n_m - 1] = -np.inf
            else:  # the kept block is not checked
                Hb[n_m + 1, n_m + 1], gb[n_m] = np.nan, np.inf
            assert fk.dropped_rhs(Hb, gb, n_m)[1] == (where == "kept")


def test_symmetrized_difference_is_numpys() -> None:
    rng = np.random.default_rng(1)
    for n_m in (1, 3, 4):
        H = rng.normal(size=(10, 10))
        X = rng.normal(size=(10 - n_m, 10 - n_m))
        A = H[n_m:, n_m:] - X
        want = 0.5 * (A + A.T)
        assert fk.symmetrized_difference(H, n_m, X).tobytes() == want.tobytes()
        # X as numpy's product gives it (another memory order)
        Xf = np.asfortranarray(X)
        assert fk.symmetrized_difference(H, n_m, Xf).tobytes() == want.tobytes()


def test_symmetrized_is_numpys_with_its_finiteness() -> None:
    rng = np.random.default_rng(2)
    M = rng.normal(size=(3, 3))
    S, finite = fk.symmetrized(M)
    assert finite and S.tobytes() == (0.5 * (M + M.T)).tobytes()
    M[0, 2] = np.inf
    S, finite = fk.symmetrized(M)
    assert not finite and bool(np.isfinite(0.5 * (M + M.T)).all()) is False


def test_map_columns_and_gain_rows_are_numpys() -> None:
    rng = np.random.default_rng(3)
    for n_m in (0, 1, 3):
        rows, n = 14, 9
        cols = rng.permutation(n)[:6].astype(np.int64)
        gain = rng.normal(size=(rows, cols.size + 1))
        G_all, finite = fk.map_columns(gain, cols, n, n_m)
        want = np.zeros((rows, n))
        want[:, cols] = gain[:, :-1]
        assert G_all.tobytes() == want.tobytes()
        assert finite == bool(np.isfinite(want[:, :n_m]).all())
        M, h = rng.normal(size=(rows, n - n_m)), rng.normal(size=rows)
        out = fk.gain_rows(G_all, n_m, M, h)
        assert out.tobytes() == np.column_stack([G_all[:, n_m:] - M, h]).tobytes()
    gain[2, 0] = np.nan
    leading = np.array([0, 4, 5], dtype=np.int64)
    assert not fk.map_columns(gain[:, :4], leading, 8, 1)[1]  # column 0: a leaving one
    assert fk.map_columns(gain[:, :4], leading + 2, 8, 1)[1]  # the NaN in a kept column


def test_rows_touching_is_numpys() -> None:
    rng = np.random.default_rng(4)
    for slots in (1, 2, 3):
        node = rng.integers(0, 12, size=(17, slots)).astype(np.int64)
        leaving = rng.random(12) < 0.2
        want = leaving[node].any(axis=1)
        got = fk.rows_touching(node, leaving)
        assert got.dtype == np.bool_ and np.array_equal(got, want)


@pytest.mark.parametrize("singular", [False, True])
@pytest.mark.parametrize("n_m", [1, 3])
def test_schur_leading_is_the_slice_schur(singular: bool, n_m: int) -> None:
    """Bitwise the outputs of ``schur_complement_with_covariance`` and ``_with_gain`` on
    ``slice(n_m, n), slice(0, n_m)`` (Cholesky, and the pseudo-inverse for a singular A_MM)."""
    rng = np.random.default_rng(5 + n_m)
    n = 12
    J = rng.normal(size=(16, n))
    if singular and n_m > 1:
        J[:, 1] = J[:, 0]
    elif singular:
        J[:, 0] = 0.0  # a dropped direction nothing constrains
    H, g = J.T @ J, J.T @ rng.normal(size=16)
    keep, drop = slice(n_m, n), slice(0, n_m)
    got = schur_complement_leading(H, g, n_m, with_covariance=True)
    want = schur_complement_with_covariance(H, g, keep, drop)
    for a, b in zip(got[:2] + got[3:], want[:2] + want[3:], strict=True):
        assert a.tobytes() == b.tobytes() and a.shape == b.shape
    assert got[2] == want[2]
    got_g = schur_complement_leading(H, g, n_m, with_covariance=False)
    want_g = schur_complement_with_gain(H, g, keep, drop)
    assert got_g[4] is None and got_g[2] == want_g[2]
    for i in (0, 1, 3):
        assert got_g[i].tobytes() == want_g[i].tobytes()


@pytest.mark.parametrize("where", ["mm", "mr", "g"])
def test_schur_leading_raises_as_the_slice_schur(where: str) -> None:
    rng = np.random.default_rng(9)
    H, g = _spd(rng, 8)
    if where == "mm":
        H[1, 1] = np.nan
    elif where == "mr":
        H[0, 5] = H[5, 0] = np.inf
    else:
        g[2] = np.nan
    with pytest.raises(ValueError, match="infs or NaNs") as want:
        schur_complement_with_covariance(H, g, slice(3, 8), slice(0, 3))
    with pytest.raises(ValueError, match="infs or NaNs") as got:
        schur_complement_leading(H, g, 3, with_covariance=True)
    assert str(got.value) == str(want.value)


def test_add_to_mapped_delta_is_add_to_mapped_and_delta_in() -> None:
    rng = np.random.default_rng(11)
    for _ in range(20):
        keys = tuple(int(k) for k in rng.choice(400, size=8, replace=False))
        kinds = tuple(POSE if rng.random() < 0.5 else POINT for _ in keys)
        source = StateLayout(keys, kinds)
        estimate = {
            k: rng.normal(size=kind.dim) + (np.array([0, 0, 3.1]) if kind is POSE else 0.0)
            for k, kind in zip(keys, kinds, strict=True)
        }
        x_source = source.stack(estimate)
        kind_of = dict(zip(keys, kinds, strict=True))
        mine = tuple(int(k) for k in rng.permutation(keys)[:6])
        layout = StateLayout(mine, tuple(kind_of[k] for k in mine))
        prior_keys = tuple(int(k) for k in rng.permutation(mine)[:4])
        p_kinds = tuple(kind_of[k] for k in prior_keys)
        m = sum(k.dim for k in p_kinds)
        M = rng.normal(size=(m + 2, m))
        x_lin = {k: estimate[k] + rng.normal(size=kind_of[k].dim) for k in prior_keys}
        prior = MarginalPrior(
            prior_keys, p_kinds, M.T @ M, rng.normal(size=m), x_lin, dict(x_lin), constant=0.3
        )
        column_map = layout.columns_in(source)
        H0, g0 = rng.normal(size=(layout.size, layout.size)), rng.normal(size=layout.size)
        H1, g1 = H0.copy(), g0.copy()
        cost0 = prior.add_to_mapped(H0, g0, source, x_source, column_map, local=False)
        got = prior.add_to_mapped_delta(H1, g1, source, x_source, column_map, local=False)
        assert got is not None
        cost1, cols1, delta1 = got
        cols, delta = prior.delta_in(source, x_source)
        assert cost1 == cost0 and H1.tobytes() == H0.tobytes() and g1.tobytes() == g0.tobytes()
        assert np.array_equal(cols1, column_map[cols]) and delta1.tobytes() == delta.tobytes()
    empty = MarginalPrior((), (), np.zeros((0, 0)), np.zeros(0), {}, {})
    assert empty.add_to_mapped_delta(H1, g1, source, x_source, column_map, local=False) is None


def test_plus_with_a_known_finiteness_is_plus() -> None:
    rng = np.random.default_rng(12)
    P = MapCovariance.of(np.eye(4))
    U, C = rng.normal(size=(6, 2)), np.eye(2)
    for bad in (False, True):
        if bad:
            U[3, 1] = np.nan
        finite = bool(np.isfinite(U).all() and np.isfinite(C).all())
        a, b = P.plus(U, C), P.plus(U, C, finite=finite)
        assert a.finite == b.finite == (not bad)
        assert a.terms == b.terms and a.size == b.size and a.rank == b.rank
