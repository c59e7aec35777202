"""The fold's fast paths are bitwise the plain computations they stand for."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest
from _streams import Driver, hash_window_step, make_smoother, small_stream

from swf_gtsam.window import marginalization


def _fingerprint(policy: str, map_size: int | None, steps: int) -> str:
    stream = small_stream(steps, seed=3)
    d = Driver(stream, make_smoother(policy, map_size=map_size))
    h = hashlib.sha256()

    def record(_: int, result: object) -> None:
        hash_window_step(h, d.smoother, result)
        prior = d.smoother.state.prior
        if prior is not None:
            h.update(np.float64(prior.constant).tobytes())
        sm = d.smoother
        keys = [k for k in sm.active_keys() if k not in sm.held_out_keys()]
        for cov in sm.marginal_covariances(keys).values():
            h.update(cov.tobytes())

    d.run(callback=record)
    return h.hexdigest()


@pytest.mark.parametrize(
    ("policy", "map_size"), [("std", 0), ("oc", 0), ("inv", 0), ("oc", 4), ("std", None)]
)
def test_solved_states_stack_bitwise_as_the_mapping(
    policy: str, map_size: int | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Estimates, priors and covariances of a run with the fold's row gathers equal a run with
    every fold layout stacked from the mapping of states (``SolvedStates.on``'s definition).

    The one-pose fold's rows on the solve's layout (``test_fold_one_pose.py``) are turned off:
    with them most folds stack nothing on the fold's layout."""
    monkeypatch.setattr(marginalization, "accumulate_row_subsets_on", lambda *a, **k: None)
    fast = _fingerprint(policy, map_size, 60)
    calls = []

    def by_mapping(
        self: marginalization.SolvedStates, layout: object, rows: object = None
    ) -> np.ndarray:
        calls.append(1)
        return layout.stack(self.states())  # type: ignore[attr-defined, no-any-return]

    monkeypatch.setattr(marginalization.SolvedStates, "on", by_mapping)
    assert _fingerprint(policy, map_size, 60) == fast
    assert calls  # the fast path was taken


@pytest.mark.parametrize(
    ("policy", "kw"),
    [("std", {}), ("oc", {"map_size": 4}), ("inv", {}), ("pl", {"map_size": None})],
)
def test_covariance_layout_from_the_kept_rows_is_the_solve_layout(policy: str, kw: dict) -> None:
    """After every update the diagnostics' layout read off the kept rows is the state's
    ``solve_layout`` (same keys, same kinds, same order)."""
    from swf_gtsam.window.diagnostics import WindowDiagnostics
    from swf_gtsam.window.policies import policy_for

    stream = small_stream(60, seed=5)
    d = Driver(stream, make_smoother(policy, **kw))
    checked = 0
    for step in stream.steps:
        d.step(step)
        sm = d.smoother
        if sm.kept_rows is None:
            continue
        got = WindowDiagnostics(policy_for(policy), sm.state, None, sm.kept_rows).layout
        fresh = sm.state.solve_layout()
        assert got.keys == fresh.keys and got.kinds == fresh.kinds
        checked += 1
    assert checked > 40


def test_diagonal_blocks_are_bitwise_the_blocks_symmetrized_one_by_one() -> None:
    """The blocks of one size symmetrized at once equal ``0.5 (B + B^T)`` of each block."""
    from swf_gtsam.factors.base import StateKind
    from swf_gtsam.window.diagnostics import WindowDiagnostics
    from swf_gtsam.window.policies import policy_for
    from swf_gtsam.window.state import WindowState

    rng = np.random.default_rng(7)
    choices = [StateKind.POSE, StateKind.POINT, StateKind.POSE3, StateKind.DOUBLE]
    for _ in range(20):
        n = int(rng.integers(1, 12))
        kinds = {100 + i: choices[int(j)] for i, j in enumerate(rng.integers(0, 4, size=n))}
        keys = [int(k) for k in rng.permutation(list(kinds))]
        size = sum(kinds[k].dim for k in keys)
        cov = rng.normal(size=(size, size))
        cov[0, 0] = -0.0
        st = WindowState()
        st.kinds.update(kinds)
        got = WindowDiagnostics(policy_for("std"), st)._diagonal_blocks(cov, keys)
        start = 0
        assert list(got) == keys
        for key in keys:
            dim = kinds[key].dim
            block = cov[start : start + dim, start : start + dim]
            assert got[key].tobytes() == (0.5 * (block + block.T)).tobytes()
            start += dim
