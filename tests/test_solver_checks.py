"""The solver's one-pass system check raises what the two separate checks raise."""

from __future__ import annotations

import numpy as np
import pytest

from swf_gtsam.errors import SolverError
from swf_gtsam.factors.base import StateKind
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.solver import check_system, check_touched, check_window


def _message(check, *args) -> str | None:  # type: ignore[no-untyped-def]
    try:
        check(*args)
    except SolverError as exc:
        return str(exc)
    return None


def _separate(layout: StateLayout, H: np.ndarray, g: np.ndarray) -> str | None:
    return _message(check_system, layout, H, g) or _message(check_touched, layout, H)


@pytest.mark.parametrize("seed", range(40))
def test_check_window_is_check_system_then_check_touched(seed: int) -> None:
    rng = np.random.default_rng(seed)
    choice = rng.integers(0, 2, size=int(rng.integers(1, 8)))
    kinds = tuple(StateKind.POSE if c else StateKind.POINT for c in choice)
    layout = StateLayout(tuple(range(len(kinds))), kinds)
    n = layout.size
    A = rng.normal(size=(n, n))
    H, g = A @ A.T, rng.normal(size=n)
    for _ in range(int(rng.integers(0, 3))):  # states no term touches
        s = int(rng.integers(len(kinds)))
        cols = layout.columns(layout.keys[s])
        H[cols, :] = 0.0
        H[:, cols] = 0.0
    if rng.random() < 0.5:  # a non-finite entry of H or g, maybe in an untouched row
        bad = rng.choice([np.nan, np.inf, -np.inf])
        if rng.random() < 0.5:
            H[int(rng.integers(n)), int(rng.integers(n))] = bad
        else:
            g[int(rng.integers(n))] = bad
    assert _message(check_window, layout, H, g) == _separate(layout, H, g)


def test_check_window_names_the_first_fault() -> None:
    layout = StateLayout((1, 2, 3), (StateKind.POSE, StateKind.POINT, StateKind.POSE))
    H, g = np.eye(8), np.zeros(8)
    assert _message(check_window, layout, H, g) is None
    H[3:5, 3:5] = 0.0  # the point: untouched
    assert "is not constrained" in str(_message(check_window, layout, H, g))
    g[6] = np.nan  # non-finite takes precedence
    assert "not finite" in str(_message(check_window, layout, H, g))
    assert _message(check_window, layout, H, g) == _separate(layout, H, g)
