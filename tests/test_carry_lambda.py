"""``SmootherConfig.carry_lambda``: LM starts an update where the last update's solve ended."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from _streams import Driver, make_smoother, small_stream

from swf_gtsam.errors import FactorIndexError
from swf_gtsam.window import solver


def _starts(policy: str, n_steps: int, **switches: Any) -> tuple[list[float], list[Any]]:
    """Per update: the first lambda LM tried (nan: no trial), and the results."""
    first: list[float] = []
    plain = solver.solve_damped
    seen: dict[str, float] = {}

    def solve_damped(layout: Any, H: np.ndarray, lam: float, *rhs: np.ndarray) -> np.ndarray:
        seen.setdefault("lam", lam)  # LM's trials: one damped solve each
        return plain(layout, H, lam, *rhs)

    results: list[Any] = []

    def record(_k: int, r: Any) -> None:
        first.append(seen.pop("lam", float("nan")))
        results.append(r)

    solver.solve_damped = solve_damped  # type: ignore[assignment]
    try:
        sm = make_smoother(policy, **switches)
        Driver(small_stream(n_steps, seed=4), sm).run(callback=record)
    finally:
        solver.solve_damped = plain  # type: ignore[assignment]
    return first, results


@pytest.mark.parametrize("policy", ["pl", "oc"])
def test_each_solve_starts_at_the_last_solves_final_lambda(policy: str) -> None:
    """On: the first trial of an update is at ``max(lambda_initial, last lambda_final)`` when
    the last solve converged, else at ``lambda_initial``. Off: always at ``lambda_initial``."""
    lam0 = make_smoother(policy).config.lambda_initial
    first, results = _starts(policy, 80, carry_lambda=True)
    carried = 0
    for k in range(1, len(results)):
        if np.isnan(first[k]):
            continue
        before = results[k - 1]
        want = max(lam0, before.lambda_final) if before.converged else lam0
        assert first[k] == want, k
        carried += want > lam0
    assert carried  # the stream has solves that end damped: the switch acts
    off_first, off_results = _starts(policy, 80)
    assert all(np.isnan(x) or x == lam0 for x in off_first)
    assert any(r.converged and r.lambda_final > lam0 for r in off_results[:-1])


def test_a_failed_update_keeps_the_carried_lambda_and_a_copy_keeps_it() -> None:
    """A rolled-back update leaves the carried lambda as it was; a copy continues with it."""
    import copy

    stream = small_stream(40, seed=4)
    sm = make_smoother("oc", carry_lambda=True)
    d = Driver(stream, sm)
    d.run(30)
    assert sm._lambda_final is not None
    assert copy.deepcopy(sm)._lambda_final == sm._lambda_final
    carried = sm._lambda_final
    with pytest.raises(FactorIndexError):
        sm.update(None, None, None, [10**9])  # an unknown factor index: rolled back
    assert sm._lambda_final == carried
