"""The runner's covariance bookkeeping: the same integers and the same bits as before.

``WindowDiagnostics`` reads the window's rows in the kept rows' layout off the layout it
builds (instead of looking the keys up again), picks the covariance's columns with plain
ranges (:func:`_column_indices`) and symmetrizes the stacked covariance at once
(:meth:`_diagonal_blocks`). These tests compare each with the computation it replaces.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pytest
from _streams import Driver, make_smoother, small_stream

from swf_gtsam.factors.base import StateKind
from swf_gtsam.window.dense import cholesky_solve
from swf_gtsam.window.diagnostics import WindowDiagnostics, _column_indices
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.policies import policy_for

POLICIES = ["std", "pl", "oc", "inv"]
MAPS: list[dict[str, Any]] = [{}, {"map_size": None}]
KINDS = [StateKind.POSE, StateKind.POINT, StateKind.POSE3, StateKind.DOUBLE]


def _reference_blocks(cov: np.ndarray, keys: list[int], dims: dict[int, int]) -> dict:
    """The blocks as computed before: stacked per dimension, ``0.5 (B + B^T)`` each."""
    sizes = [dims[k] for k in keys]
    starts = list(itertools.accumulate(sizes, initial=0))
    out = {}
    for key, start, dim in zip(keys, starts, sizes, strict=False):
        block = cov[start : start + dim, start : start + dim]
        out[key] = 0.5 * (block + block.T)
    return out


def test_column_indices_equal_the_layouts() -> None:
    """Same int64 array as ``StateLayout.column_indices`` (any order, repeats, none)."""
    rng = np.random.default_rng(11)
    for _ in range(200):
        n = int(rng.integers(1, 25))
        keys = tuple(int(k) for k in rng.permutation(1000)[:n])
        layout = StateLayout(keys, tuple(KINDS[int(j)] for j in rng.integers(0, 4, size=n)))
        wanted = [keys[int(i)] for i in rng.integers(0, n, size=int(rng.integers(0, 2 * n)))]
        got, want = _column_indices(layout, wanted), layout.column_indices(wanted)
        assert got.dtype == want.dtype == np.int64
        assert got.tobytes() == want.tobytes()
    with pytest.raises(KeyError, match="5000"):
        _column_indices(layout, [keys[0], 5000])


def _steps(policy: str, kw: dict[str, Any], n_steps: int = 60):  # type: ignore[no-untyped-def]
    stream = small_stream(n_steps, seed=5)
    d = Driver(stream, make_smoother(policy, **kw))
    for step in stream.steps:
        d.step(step)
        yield d.smoother


@pytest.mark.parametrize("kw", MAPS, ids=["window", "map"])
@pytest.mark.parametrize("policy", POLICIES)
def test_runner_covariances_equal_the_reference_bitwise(policy: str, kw: dict[str, Any]) -> None:
    """After every update: the window's rows in the kept layout are the keys' rows there, and
    the covariances the runner asks for (the latest pose and the window's landmarks) equal
    ``H^-1`` columns picked by ``StateLayout.column_indices`` and symmetrized block by block."""
    unit = policy_for(policy)
    checked = 0
    for sm in _steps(policy, kw):
        st = sm.state
        diag = WindowDiagnostics(unit, st, None, sm.kept_rows)
        layout = diag.layout
        if sm.kept_rows is not None:
            rows = sm.kept_rows.layout.nodes(np.array(layout.keys, dtype=np.int64))
            assert diag._in_solve is not None
            assert diag._in_solve.tobytes() == rows.tobytes()
        active = [k for k in sm.active_keys() if k not in sm.held_out_keys()]
        poses = [k for k in active if st.kinds[k].is_pose]
        wanted = [poses[-1]] + [k for k in active if not st.kinds[k].is_pose]
        got = diag.covariances(wanted)
        if diag.chart() is not None:
            assert policy == "inv"
            continue  # its chart's conversion (checked by the chart's tests)
        H = diag.system(anchor=True).H
        picked = layout.column_indices(wanted)
        rhs = np.zeros((layout.size, picked.size))
        rhs[picked, np.arange(picked.size)] = 1.0
        cov = cholesky_solve(H, rhs)[picked]
        want = _reference_blocks(cov, wanted, {k: st.kinds[k].dim for k in wanted})
        assert list(got) == wanted
        for k in wanted:
            assert got[k].flags.c_contiguous
            assert got[k].tobytes() == want[k].tobytes()
        checked += 1
    assert checked >= 20 or policy == "inv"
