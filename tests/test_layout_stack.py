"""``StateLayout.stack`` / ``unstack`` against the versions they replaced (kept here).

The module writes and reads a stored width's rows by a slice when they are consecutive (a
window's poses, then its points); the references index them. On random layouts (every kind,
keys in random orders, so the rows of a width are consecutive or not) and random states and
stacked arrays (float32 and integer states, C, Fortran and strided arrays, fewer columns than
the layout's width), both must give the same arrays: dtype, shape, strides and bytes, rows of
new arrays that share no memory with the input. A planted bug must be caught.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from swf_gtsam.factors.base import StateKind
from swf_gtsam.window.layout import StateLayout


def reference_stack(layout: StateLayout, states: Mapping[int, np.ndarray]) -> np.ndarray:
    """The replaced ``stack``, verbatim."""
    out = np.zeros((len(layout.keys), layout.width))
    for width, rows, keys in layout._by_width:
        out[rows, :width] = np.concatenate([states[k] for k in keys]).reshape(-1, width)
    return out


def reference_unstack(layout: StateLayout, x: np.ndarray) -> dict[int, np.ndarray]:
    """The replaced ``unstack``, verbatim."""
    out: dict[int, np.ndarray] = {}
    for width, rows, keys in layout._by_width:
        out.update(zip(keys, list(x[rows, :width]), strict=True))
    return out


def planted_unstack(layout: StateLayout, x: np.ndarray) -> dict[int, np.ndarray]:
    """A planted bug: a run of rows is sliced but not copied (the rows view ``x``)."""
    out: dict[int, np.ndarray] = {}
    for (width, rows, keys), run in zip(
        layout._by_width, layout._kind_data.width_runs, strict=True
    ):
        block = x[rows, :width] if run is None else x[run, :width]
        out.update(zip(keys, list(block), strict=True))
    return out


KINDS = [
    StateKind.POSE, StateKind.POINT, StateKind.POSE3, StateKind.POINT3, StateKind.ROT2,
    StateKind.ROT3, StateKind.DOUBLE, StateKind.NAVSTATE,
]  # fmt: skip


def _layout(rng: np.random.Generator) -> StateLayout:
    n = int(rng.integers(0, 30))
    keys = tuple(rng.choice(10**9, size=n, replace=False).tolist())
    if rng.random() < 0.5:  # a window's layout: poses first, then points
        n_poses = int(rng.integers(0, n + 1))
        kinds = [StateKind.POSE] * n_poses + [StateKind.POINT] * (n - n_poses)
    else:
        pool = KINDS[: int(rng.integers(1, len(KINDS) + 1))]
        kinds = [pool[int(rng.integers(len(pool)))] for _ in range(n)]
    return StateLayout(keys, tuple(kinds))


def _states(rng: np.random.Generator, layout: StateLayout) -> dict[int, np.ndarray]:
    dtype = [np.float64, np.float32, np.int64][int(rng.integers(3))] if rng.random() < 0.2 else None
    out = {}
    for k, kind in zip(layout.keys, layout.kinds, strict=True):
        x = rng.normal(size=kind.width) * 10
        out[k] = x if dtype is None else x.astype(dtype)
    return out


def _stacked(rng: np.random.Generator, layout: StateLayout) -> np.ndarray:
    n, width = len(layout.keys), layout.width
    cols = width if rng.random() < 0.8 else max(1, width - int(rng.integers(1, 3)))
    x = rng.normal(size=(n, cols))
    how = int(rng.integers(4))
    if how == 1:
        x = np.asfortranarray(x)
    elif how == 2:
        x = rng.normal(size=(n, 2 * cols))[:, ::2]
    elif how == 3:
        x = x.astype(np.float32)
    return x


def _same_array(a: np.ndarray, b: np.ndarray) -> bool:
    return (
        a.dtype == b.dtype and a.shape == b.shape and a.strides == b.strides
        and a.tobytes() == b.tobytes() and a.flags.writeable == b.flags.writeable
    )  # fmt: skip


def _mismatches(
    unstack: Callable[[StateLayout, np.ndarray], dict[int, np.ndarray]], n: int, seed: int = 5
) -> int:
    rng = np.random.default_rng(seed)
    bad = 0
    for _ in range(n):
        layout = _layout(rng)
        x = _stacked(rng, layout)
        got, want = unstack(layout, x), reference_unstack(layout, x)
        if list(got) != list(want):
            bad += 1
            continue
        for k in want:
            same = _same_array(got[k], want[k])
            if not same or np.shares_memory(got[k], x):
                bad += 1
                break
    return bad


def test_stack_as_the_reference() -> None:
    rng = np.random.default_rng(4)
    runs = 0
    for _ in range(3000):
        layout = _layout(rng)
        states = _states(rng, layout)
        assert _same_array(layout.stack(states), reference_stack(layout, states))
        runs += any(r is not None for r in layout._kind_data.width_runs)
    assert runs > 1000  # the slices are taken


def test_unstack_as_the_reference() -> None:
    assert _mismatches(StateLayout.unstack, 3000) == 0


def test_width_runs_are_the_rows() -> None:
    rng = np.random.default_rng(6)
    for _ in range(2000):
        layout = _layout(rng)
        for (_, rows, _), run in zip(
            layout._kind_data.by_width, layout._kind_data.width_runs, strict=True
        ):
            consecutive = rows.size > 0 and rows[-1] - rows[0] + 1 == rows.size
            assert (run is not None) == consecutive
            if run is not None:
                assert np.arange(len(layout.keys))[run].tolist() == rows.tolist()


def test_planted_bug_is_caught() -> None:
    assert _mismatches(planted_unstack, 3000) > 0
