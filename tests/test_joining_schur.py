"""Landmarks joining the map: one factorization of their block for the gain and ``Sigma_n``.

``map_conditional.joining_schur`` gives what ``fold_map`` computed by two factorizations of
the same block, ``sym(solve_dropped(A_nn, I))`` and then ``schur_complement_with_gain``:
bitwise the same arrays for a positive-definite block and for a semi-definite one (the
pseudo-inverse), with the joining landmarks' columns anywhere among the kept ones, and the
same exception and message when the block, its coupling or its gradient is not finite.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pytest
from _streams import Driver, make_smoother, small_stream

from swf_gtsam.window import map_conditional
from swf_gtsam.window.map_conditional import joining_schur
from swf_gtsam.window.marginal_prior import schur_complement_with_gain, solve_dropped


def _two_factorizations(
    A: np.ndarray, b: np.ndarray, keep: np.ndarray, drop: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray]:
    """The replaced code: ``Sigma_n`` by its own solve, then the Schur complement."""
    S = solve_dropped(A[np.ix_(drop, drop)], np.eye(drop.size))
    Sigma_n = 0.5 * (S + S.T)
    A_p, b_p, dc, sol = schur_complement_with_gain(A, b, keep, drop)
    return A_p, b_p, dc, sol, Sigma_n


def _system(seed: int, n: int, singular_pair: tuple[int, int] | None) -> tuple[Any, Any]:
    rng = np.random.default_rng(seed)
    J = rng.normal(size=(n + 4, n))
    if singular_pair is not None:
        J[:, singular_pair[1]] = J[:, singular_pair[0]]
    return J.T @ J, J.T @ rng.normal(size=n + 4)


def _split(n: int, drop: list[int]) -> tuple[np.ndarray, np.ndarray]:
    d = np.array(drop, dtype=np.int64)
    stays = np.ones(n, dtype=bool)
    stays[d] = False
    return np.flatnonzero(stays), d


def _outcome(fn: Callable[..., Any], *args: Any) -> Any:
    try:
        return ("ok", [np.asarray(a).tobytes() for a in fn(*args)])
    except Exception as exc:  # noqa: BLE001 - the exception is what is compared
        return (type(exc), str(exc))


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("singular", [False, True])
def test_one_factorization_equals_two(seed: int, singular: bool) -> None:
    n = 14
    rng = np.random.default_rng(100 + seed)
    drop = sorted(int(i) for i in rng.choice(n, size=2 * int(rng.integers(1, 4)), replace=False))
    A, b = _system(seed, n, (drop[0], drop[1]) if singular else None)
    keep, d = _split(n, drop)
    got = _outcome(joining_schur, A, b, keep, d)
    assert got[0] == "ok"
    assert got == _outcome(_two_factorizations, A, b, keep, d)


@pytest.mark.parametrize("where", ["block", "coupling", "gradient"])
def test_the_same_error_for_entries_that_are_not_finite(where: str) -> None:
    n = 10
    A, b = _system(7, n, None)
    keep, d = _split(n, [3, 4])
    if where == "block":
        A[3, 4] = A[4, 3] = np.nan
    elif where == "coupling":
        A[3, 8] = A[8, 3] = np.inf
    else:
        b[4] = np.nan
    got = _outcome(joining_schur, A, b, keep, d)
    assert got[0] is ValueError
    assert got == _outcome(_two_factorizations, A, b, keep, d)


def test_a_run_with_landmarks_joining_the_map_equals_the_two_factorizations(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """On every join of a run, the new path's arrays are the replaced code's (both computed)."""
    plain = map_conditional.joining_schur
    joins: list[int] = []

    def compared(
        A: np.ndarray, b: np.ndarray, keep: np.ndarray, drop: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray]:
        got = plain(A, b, keep, drop)
        assert _outcome(lambda: got) == _outcome(_two_factorizations, A, b, keep, drop)
        joins.append(drop.size // 2)
        return got

    monkeypatch.setattr(map_conditional, "joining_schur", compared)
    Driver(small_stream(90, seed=3), make_smoother("oc", map_size=None)).run()
    assert len(joins) >= 5


def test_a_planted_bug_is_caught() -> None:
    """``Sigma_n`` left unsymmetrized: the comparison fails."""
    A, b = _system(1, 12, None)
    keep, d = _split(12, [2, 3, 8, 9])

    def unsymmetrized(*args: Any) -> Any:
        A_p, b_p, dc, sol, _ = joining_schur(*args)
        return A_p, b_p, dc, sol, solve_dropped(A[np.ix_(d, d)], np.eye(d.size))

    assert _outcome(unsymmetrized, A, b, keep, d) != _outcome(_two_factorizations, A, b, keep, d)
