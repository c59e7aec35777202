"""The runner's covariance bookkeeping: the same integers and the same bits as before.

``WindowDiagnostics`` reads the window's rows in the kept rows' layout off the layout it
builds (instead of looking the keys up again) and symmetrizes the stacked covariance at once
(:meth:`_diagonal_blocks`). These tests compare each with the computation it replaces.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pytest
from _streams import Driver, make_smoother, small_stream

from swf_gtsam.window.dense import cholesky_solve
from swf_gtsam.window.diagnostics import WindowDiagnostics
from swf_gtsam.window.policies import policy_for

POLICIES = ["std", "pl", "oc", "inv"]
MAPS: list[dict[str, Any]] = [{}, {"map_size": None}]


def _reference_blocks(cov: np.ndarray, keys: list[int], dims: dict[int, int]) -> dict:
    """The blocks as computed before: stacked per dimension, ``0.5 (B + B^T)`` each."""
    sizes = [dims[k] for k in keys]
    starts = list(itertools.accumulate(sizes, initial=0))
    out = {}
    for key, start, dim in zip(keys, starts, sizes, strict=False):
        block = cov[start : start + dim, start : start + dim]
        out[key] = 0.5 * (block + block.T)
    return out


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
