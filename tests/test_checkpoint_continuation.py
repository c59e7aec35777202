"""A smoother restored from a checkpoint continues exactly as the uninterrupted one.

Per policy (std, PL, OC, inv), without and with the map, with and without the odometry
shortcut (``skip_solve_for_odometry``, which depends on whether the last solve converged): a
simulated stream runs through one smoother; at step ``k`` it is saved and loaded into a fresh
smoother, and both run on. At the restore and at every later step the two must agree bit for
bit: estimates, every ``marginalCovariance`` (map landmarks included), the window Hessian, the
Jacobian points and every field of the update's result (iterations, error, ``converged``,
``solve_skipped``, ...). The restored smoother's first question is a covariance (before any
update) for one restored smoother and an update for another, since a query builds derived data
that the next update may start from.
"""

from __future__ import annotations

import copy
import dataclasses
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _streams import Driver, make_smoother, small_stream

from swf_gtsam.stream import Stream
from swf_gtsam.window import SlidingWindowSmoother

POLICIES = ("std", "pl", "oc", "inv")
N_STEPS, CHECKPOINT_AT = 200, 120


def _stream(sparse: bool) -> Stream:
    """The paper's circle; ``sparse``: a forward-looking sensor (180 degrees), so that many
    updates carry odometry only (the shortcut's steps) and the map still closes loops."""
    if sparse:
        return small_stream(N_STEPS, seed=1, field_of_view_deg=180.0)
    return small_stream(N_STEPS, seed=1)


def _bits(x: Any) -> bytes:
    """The exact bytes of a float array (so -0.0 differs from 0.0, NaN payloads count)."""
    return np.ascontiguousarray(np.asarray(x, dtype=np.float64)).tobytes()


def _picture(sm: SlidingWindowSmoother) -> dict[str, Any]:
    """Everything a user can read off the smoother, as bytes."""
    st = sm.state
    solved = [k for k in st.kinds if k not in st.held_out]
    H, order = sm.window_hessian()
    return {
        "estimate": {k: _bits(v) for k, v in st.estimate.items()},
        # the columns-only solve first: marginalCovariance then keeps the whole inverse
        "covs": {k: _bits(v) for k, v in sm.marginal_covariances(solved).items()},
        "cov": {k: _bits(sm.marginalCovariance(k)) for k in solved},
        "hessian": (order, _bits(H)),
        "jacobian_points": {k: _bits(v) for k, v in sm.jacobian_points().items()},
        "delta": {k: _bits(v) for k, v in st.delta.items()},
        "map": sorted(st.map_keys),
        "summary": sm.summary(),
    }


def _result(result: Any) -> dict[str, Any]:
    """Every field of an ``UpdateResult``, floats as bytes."""
    out = dataclasses.asdict(result)
    out["error"] = _bits(out["error"])
    out["reactivated_prior_offsets"] = {
        k: _bits(v) for k, v in out["reactivated_prior_offsets"].items()
    }
    return out


@pytest.mark.parametrize("skip", [False, True], ids=["solve", "shortcut"])
@pytest.mark.parametrize("map_size", [0, None], ids=["no-map", "map"])
@pytest.mark.parametrize("policy", POLICIES)
def test_restored_smoother_continues_bitwise(
    policy: str, map_size: int | None, skip: bool, tmp_path: Path
) -> None:
    a = Driver(_stream(skip), make_smoother(policy, map_size=map_size, skip_solve_for_odometry=skip))
    a.run(CHECKPOINT_AT)
    path = a.smoother.save(tmp_path / "k.npz")
    restored = []
    for _ in ("query-first", "update-first"):
        b = copy.copy(a)
        b.front_end = copy.deepcopy(a.front_end)
        b.results = []
        b.smoother = SlidingWindowSmoother.load(path)
        restored.append(b)
    # the first restored smoother is asked before any update (so is the uninterrupted one),
    # the second one updates first
    assert _picture(restored[0].smoother) == _picture(a.smoother)
    skipped = reactivated = 0
    for _ in range(N_STEPS - CHECKPOINT_AT):
        a.run(1)
        want = (_result(a.results[-1]), _picture(a.smoother))
        for b, name in zip(restored, ("query-first", "update-first"), strict=True):
            b.run(1)
            assert _result(b.results[-1]) == want[0], f"{name}, step {a.k}"
            assert _picture(b.smoother) == want[1], f"{name}, step {a.k}"
        skipped += a.results[-1].solve_skipped
        reactivated += len(a.results[-1].reactivated_keys)
    # the stream exercises what the variant is about
    assert (skipped > 0) == skip
    if map_size is None:
        assert reactivated > 0
