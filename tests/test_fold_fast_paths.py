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
    every fold layout stacked from the mapping of states (``SolvedStates.on``'s definition)."""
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
