"""The fold's lean row loop with a group of 8 or more dropped rows (the simulation's fold).

:func:`~swf_gtsam.window.linear_system._all_rows_on` used to hand such a fold back to the
general loop of :func:`~swf_gtsam.window.linear_system.accumulate_row_subsets_on` (the rows
gathered, ``add_to_dense``, then every group's error evaluated again and summed by
``np.sum``). It now accumulates them itself and sums the errors the same way; the general
loop is kept here as the reference, and the results must be byte-equal on every fold of runs
and on random row subsets of their groups.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from _streams import Driver, make_smoother, small_stream

from swf_gtsam.factors import kernels
from swf_gtsam.window import fold_kernels, linear_system, marginalization
from swf_gtsam.window.backends import COMPILED


def _general_loop(
    picks: Any, source: Any, column_map: Any, size: int, x_hat: Any, x_star: Any
) -> Any:
    """The replaced path: ``accumulate_row_subsets_on``'s loop for one subset of every group."""
    rows = [(g, np.flatnonzero(mask)) for g, mask in picks]
    system = COMPILED.add_to_dense(rows, source, x_hat, x_star, False, column_map, size)
    if system is None:
        return None
    if any(r.size >= 8 for _, r in rows):
        error = 0.0
        for group, r in rows:
            code, packed = group.kernel
            _, errors, _ = kernels.group_errors(
                code, packed[r], group.node[r], group.sqrt_information[r], x_hat,
                group.pose_columns,
            )  # fmt: skip
            error += float(errors.sum())
        system = (system[0], system[1], error)
    return system


def _captured_folds(policy: str, map_size: int | None, steps: int, seed: int) -> list[tuple]:
    """The arguments of every fold's ``accumulate_row_subsets_on`` call in one run."""
    calls: list[tuple] = []
    plain = marginalization.accumulate_row_subsets_on

    def capture(picks, source, column_map, size, x_hat, x_star, subsets, *, local):  # type: ignore[no-untyped-def]
        calls.append((list(picks), source, column_map.copy(), size, x_hat.copy(), x_star.copy()))
        return plain(picks, source, column_map, size, x_hat, x_star, subsets, local=local)

    mp = pytest.MonkeyPatch()
    try:
        mp.setattr(marginalization, "accumulate_row_subsets_on", capture)
        Driver(small_stream(steps, seed=seed), make_smoother(policy, map_size=map_size)).run()
    finally:
        mp.undo()
    return calls


def _same(a: Any, b: Any) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return (
        a[0].tobytes() == b[0].tobytes()
        and a[1].tobytes() == b[1].tobytes()
        and np.float64(a[2]).tobytes() == np.float64(b[2]).tobytes()
    )


def _random_picks(rng: np.random.Generator, picks: list) -> list:
    """The same groups with random non-empty row subsets (some runs of 8 and more rows)."""
    out = []
    for g, _ in picks:
        n = len(g.factors)
        mask = rng.random(n) < rng.choice([0.2, 0.6, 1.0])
        if not mask.any():
            mask[int(rng.integers(n))] = True
        out.append((g, mask))
    return out


def _cases() -> list[tuple]:
    cases = []
    for policy, map_size, seed in (("oc", 0, 3), ("std", None, 5), ("pl", 0, 7), ("oc", None, 11)):
        cases += _captured_folds(policy, map_size, 60, seed)
    return cases


@pytest.fixture(scope="module")
def cases() -> list[tuple]:
    return _cases()


def test_lean_loop_equals_the_general_loop(cases: list[tuple]) -> None:
    """Every fold's system and random row subsets of its groups: byte-equal ``(H, g, error)``,
    with groups of 8 rows or more among them (and folds without)."""
    rng = np.random.default_rng(0)
    many = fewer = 0
    for picks, source, column_map, size, x_hat, x_star in cases:
        for trial in range(4):
            chosen = picks if trial == 0 else _random_picks(rng, picks)
            got = linear_system._all_rows_on(chosen, source, column_map, size, x_hat, x_star)
            want = _general_loop(chosen, source, column_map, size, x_hat, x_star)
            assert _same(got, want)
            if got is not None:
                if any(np.count_nonzero(m) >= 8 for _, m in chosen):
                    many += 1
                else:
                    fewer += 1
    assert many > 30 and fewer > 30


def test_planted_sequential_error_is_caught(
    cases: list[tuple], monkeypatch: pytest.MonkeyPatch
) -> None:
    """The comparison fails if the lean loop summed a large group's errors in row order (the
    accumulation's order) instead of ``np.sum``'s."""

    def sequential(group: Any, rows: Any, x_hat: np.ndarray) -> float:
        code, packed = group.kernel
        _, errors, _ = kernels.group_errors(
            code, packed[rows], group.node[rows], group.sqrt_information[rows], x_hat,
            group.pose_columns,
        )  # fmt: skip
        total = 0.0
        for e in errors:
            total += float(e)
        return total

    monkeypatch.setattr(linear_system, "_row_error", sequential)
    rng = np.random.default_rng(0)
    differs = False
    for picks, source, column_map, size, x_hat, x_star in cases:
        for trial in range(4):
            chosen = picks if trial == 0 else _random_picks(rng, picks)
            got = linear_system._all_rows_on(chosen, source, column_map, size, x_hat, x_star)
            want = _general_loop(chosen, source, column_map, size, x_hat, x_star)
            differs = differs or not _same(got, want)
    assert differs


def _numpy_mapped_columns(block: np.ndarray, rows: np.ndarray, column_map: np.ndarray) -> tuple:
    """The replaced numpy code: two gathers and ``min() >= 0``."""
    cols = column_map[block[rows]]
    return cols, bool(cols.min() >= 0)


def _random_blocks(seed: int) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(400):
        n_cols = int(rng.integers(1, 40))
        column_map = rng.permutation(n_cols + 5)[:n_cols].astype(np.int64) - 2
        if rng.random() < 0.5:
            column_map = np.abs(column_map)  # every column inside
        n, d = int(rng.integers(1, 16)), int(rng.choice([2, 3, 5, 6]))
        block = rng.integers(0, n_cols, size=(n, d)).astype(np.int64)
        rows = np.flatnonzero(rng.random(n) < 0.6)
        if rows.size == 0:
            rows = np.array([int(rng.integers(n))], dtype=np.int64)
        out.append((block, rows, column_map))
    return out


def test_mapped_columns_equals_numpy() -> None:
    """Random blocks, row selections and column maps (some with columns left out, -1 and
    other negatives): the same columns, dtype and inside flag; strided blocks too."""
    outside = inside = 0
    for block, rows, column_map in _random_blocks(0):
        for b in (block, np.asfortranarray(block)):
            got, ok = fold_kernels.mapped_columns(b, rows, column_map)
            want, want_ok = _numpy_mapped_columns(b, rows, column_map)
            assert got.dtype == want.dtype and got.tobytes() == want.tobytes() and ok == want_ok
            outside += not ok
            inside += ok
    assert outside > 50 and inside > 50


def test_mapped_columns_planted_bug_is_caught() -> None:
    """A check that lets column 0 count as left out (``c <= 0``) differs from numpy's."""

    def planted(block: np.ndarray, rows: np.ndarray, column_map: np.ndarray) -> tuple:
        cols = column_map[block[rows]]
        return cols, bool(cols.min() > 0)

    assert any(planted(*case)[1] != _numpy_mapped_columns(*case)[1] for case in _random_blocks(1))
