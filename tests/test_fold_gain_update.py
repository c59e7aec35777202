"""The fold's fused element loops equal the numpy expressions they replace, bitwise.

- ``fold_kernels.schur_terms``: ``symmetrized_difference``'s ``A_p`` and numpy's
  ``g[n_m:] - H_MR^T s`` (the Schur complement's ``b_p``);
- ``fold_kernels.gain_update``: the map's new gain ``[G - G_m S, (h + G delta) - G_m s]``
  that ``fold_map`` formed by numpy's two vector operations and ``gain_rows``.

On random arrays (signed zeros, infinities and NaNs included, strided views as ``fold_map``
passes them) and on every call of a run with the map, against the replaced expressions; a
planted reassociation is caught.
"""

from __future__ import annotations

import numpy as np
import pytest
from _streams import Driver, make_smoother, small_stream

from swf_gtsam.window import fold_kernels as fk
from swf_gtsam.window import map_conditional, marginal_prior

# the special values make numpy's references warn (inf - inf); the comparison is of the bits
pytestmark = pytest.mark.filterwarnings("ignore:invalid value encountered:RuntimeWarning")


def _gain_reference(
    G_all: np.ndarray, n_m: int, M: np.ndarray, gain: np.ndarray, v: np.ndarray, w: np.ndarray
) -> np.ndarray:
    """The replaced lines of ``fold_map``."""
    h = gain[:, -1] + v
    h = h - w
    return fk.gain_rows(G_all, n_m, M, h)


def _gain_reference_numpy(
    G_all: np.ndarray, n_m: int, M: np.ndarray, gain: np.ndarray, v: np.ndarray, w: np.ndarray
) -> np.ndarray:
    """The same with ``gain_rows`` as numpy (its own test's expression)."""
    h = (gain[:, -1] + v) - w
    return np.column_stack([G_all[:, n_m:] - M, h])


def _specials(rng: np.random.Generator, a: np.ndarray, count: int) -> np.ndarray:
    """``a`` with ``count`` entries set to zeros of either sign, infinities or NaN."""
    out = a.copy()
    flat = out.reshape(-1)
    for i in rng.integers(0, flat.size, size=count) if flat.size else ():
        flat[i] = rng.choice([0.0, -0.0, np.inf, -np.inf, np.nan])
    return out


@pytest.mark.parametrize("seed", range(12))
def test_gain_update_is_the_replaced_expressions(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for rows in (0, 2, 8, 30):
        for n_m in (0, 1, 3):
            n = n_m + int(rng.integers(1, 9))
            k = n - n_m
            gain = rng.normal(size=(rows, int(rng.integers(1, n + 1)) + 1)) * 1e3
            G_all = np.zeros((rows, n))
            G_all[:, rng.permutation(n)[: gain.shape[1] - 1]] = gain[:, :-1]
            M = rng.normal(size=(rows, k))
            v, w = rng.normal(size=rows), rng.normal(size=rows) * 1e-3
            if seed % 3 == 0:
                G_all, M = _specials(rng, G_all, 3), _specials(rng, M, 3)
                gain, v, w = _specials(rng, gain, 2), _specials(rng, v, 1), _specials(rng, w, 1)
            got = fk.gain_update(G_all, n_m, M, gain, v, w)
            for reference in (_gain_reference, _gain_reference_numpy):
                want = reference(G_all, n_m, M, gain, v, w)
                assert got.shape == want.shape and got.dtype == want.dtype
                assert got.tobytes() == want.tobytes()


def test_gain_update_reads_a_strided_gain_and_views() -> None:
    rng = np.random.default_rng(40)
    big = rng.normal(size=(20, 12))
    gain = big[::2, 1:9]  # strided rows and columns
    G_all = rng.normal(size=(10, 7))
    G_m = G_all[:, :3]
    sol = rng.normal(size=(4, 3)).T  # Fortran order, as dpotrs returns it
    M, w = G_m @ sol[:, :-1], G_m @ sol[:, -1]
    v = gain[:, :-1] @ rng.normal(size=7)
    got = fk.gain_update(G_all, 3, M, gain, v, w)
    assert got.tobytes() == _gain_reference(G_all, 3, M, gain, v, w).tobytes()


def test_a_planted_reassociation_is_caught() -> None:
    """``h + (v - w)`` for ``(h + v) - w``: the comparison above sees the difference."""
    rng = np.random.default_rng(41)
    gain = rng.normal(size=(50, 4))
    v, w = rng.normal(size=50), rng.normal(size=50)
    G_all, M = rng.normal(size=(50, 5)), rng.normal(size=(50, 2))
    want = _gain_reference(G_all, 3, M, gain, v, w)
    planted = np.column_stack([G_all[:, 3:] - M, gain[:, -1] + (v - w)])
    assert planted.tobytes() != want.tobytes()
    assert fk.gain_update(G_all, 3, M, gain, v, w).tobytes() == want.tobytes()


@pytest.mark.parametrize("seed", range(8))
def test_schur_terms_is_the_replaced_expressions(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    for n_m in (1, 2, 3, 6):
        n = n_m + int(rng.integers(0, 12))
        H = rng.normal(size=(n, n)) * 10.0 ** rng.integers(-3, 3)
        g = rng.normal(size=n)
        X = rng.normal(size=(n - n_m, n - n_m))
        v = rng.normal(size=n - n_m)
        if seed % 2:
            H, X, g, v = (_specials(rng, a, 2) for a in (H, X, g, v))
        A_p, b_p = fk.schur_terms(H, g, n_m, X, v)
        want_A = fk.symmetrized_difference(H, n_m, X)
        D = H[n_m:, n_m:] - X
        assert A_p.tobytes() == want_A.tobytes() == (0.5 * (D + D.T)).tobytes()
        want_b = g[n_m:] - v
        assert b_p.shape == want_b.shape and b_p.tobytes() == want_b.tobytes()


def test_every_call_in_a_run_equals_the_replaced_expressions() -> None:
    """A run with the map (landmarks joining, every fold carrying it): each fold's gain and
    Schur terms recomputed by the replaced expressions from the same arguments."""
    calls = {"gain": 0, "schur": 0}
    plain_gain, plain_terms = fk.gain_update, fk.schur_terms

    def gain_checked(*args: np.ndarray) -> np.ndarray:
        got = plain_gain(*args)
        assert got.tobytes() == _gain_reference(*args).tobytes()
        calls["gain"] += 1
        return got

    def terms_checked(H: np.ndarray, g: np.ndarray, n_m: int, X: np.ndarray, v: np.ndarray):  # type: ignore[no-untyped-def]
        got = plain_terms(H, g, n_m, X, v)
        assert got[0].tobytes() == fk.symmetrized_difference(H, n_m, X).tobytes()
        assert got[1].tobytes() == (g[n_m:] - v).tobytes()
        calls["schur"] += 1
        return got

    mp = pytest.MonkeyPatch()
    mp.setattr(map_conditional, "gain_update", gain_checked)
    mp.setattr(marginal_prior, "schur_terms", terms_checked)
    try:
        for policy in ("oc", "std"):
            Driver(small_stream(70, seed=5), make_smoother(policy, map_size=None)).run()
    finally:
        mp.undo()
    assert calls["gain"] >= 60 and calls["schur"] >= 60
