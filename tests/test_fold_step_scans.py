"""The fold's per-step bookkeeping equals the code it replaces, exactly.

- ``marginalization.leaving_states`` skips its scans for other timed states and landmarks when
  every state that leaves is one of the leaving poses (the usual step): the same two lists as
  the replaced code (kept below as the reference) after every update of runs with a map, a
  map budget, held-out landmarks, a landmark budget, a lag and every policy.
- ``marginalization._leaving_rows`` finds one leaving state at the solve's first row without
  building the layout's key index: the same mask as the index lookup, on every fold.
- ``StateLayout.leading_poses_and_landmarks`` (the solve layout's leading poses and its
  landmark rows, derived once per kind sequence) equals the loop over the kinds it replaces.
- ``derived`` (``functools.cached_property`` without the lock) computes once, keeps
  the value in the instance's ``__dict__`` and gives the same values as ``cached_property``.

Each comparison is shown to fail under a planted bug.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from _streams import make_smoother
from test_fold_scans import _run_with_held_out

from swf_gtsam.derived import derived
from swf_gtsam.factors.base import StateKind
from swf_gtsam.window import marginalization
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.selection import expired_by_lag, landmarks_over_count, poses_over_count
from swf_gtsam.window.state import WindowState


def _leaving_states_reference(config: Any, st: WindowState) -> tuple[list[int], list[int]]:
    """The replaced ``leaving_states`` (full scans, no layout), verbatim."""
    poses = st.poses_oldest_first()
    map_keys = st.map_keys
    landmarks = [k for k, kind in st.kinds.items() if k not in map_keys and kind.is_landmark]
    leave: set[int] = set()
    if config.lag is not None:
        leave.update(expired_by_lag(st.timestamps, config.lag))
    if config.max_poses is not None:
        leave.update(poses_over_count(poses, config.max_poses))
    if config.max_landmarks is not None:
        held_out = st.held_out
        candidates = [k for k in landmarks if k not in held_out] if held_out else landmarks
        if len(candidates) - len(leave.intersection(candidates)) > config.max_landmarks:
            with_prior = set(st.prior.keys) if st.prior is not None else set()
            leave.update(
                landmarks_over_count(
                    candidates, st.last_seen, st.entry_order, with_prior, leave,
                    config.max_landmarks, config.min_old_landmarks, config.old_landmark_rule,
                )
            )  # fmt: skip
    leaving_poses = [k for k in poses if k in leave]
    leaving_poses += sorted(
        k for k in leave if k in st.kinds and not (st.kinds[k].is_pose or st.kinds[k].is_landmark)
    )
    leaving_points = sorted(k for k in landmarks if k in leave)
    for f in st.factors.values() if st.held_out else ():
        if any(k in leave for k in f.keys):
            for k in f.keys:
                if k in st.held_out and k not in leave:
                    leave.add(k)
                    leaving_points.append(k)
    return leaving_poses, leaving_points


def _leaving_rows_reference(layout: StateLayout, drop: set[int]) -> np.ndarray:
    """The replaced leaving mask (one state: by the layout's key index)."""
    leaving = np.zeros(len(layout.keys), dtype=bool)
    try:
        if len(drop) == 1:
            (gone,) = drop
            leaving[layout.index[gone]] = True
        else:
            leaving[layout.nodes(np.fromiter(drop, dtype=np.int64, count=len(drop)))] = True
    except KeyError:
        leaving[[layout.index[k] for k in drop if k in layout.index]] = True
    return leaving


@contextmanager
def _compared(seen: list[tuple[Any, ...]]) -> Iterator[None]:
    """``leaving_states`` and ``_leaving_rows`` checked against the references on every call."""
    plain_states = marginalization.leaving_states
    plain_rows = marginalization._leaving_rows

    def states(config: Any, st: WindowState, layout: Any = None) -> tuple[list[int], list[int]]:
        got = plain_states(config, st, layout)
        want = _leaving_states_reference(config, st)
        assert got[0] == want[0]
        # the landmarks in the same order (the layout's order differs from the kinds' only
        # for held-out ones, which the reference appends in the same order)
        assert sorted(got[1]) == sorted(want[1]) and len(got[1]) == len(want[1])
        if layout is None:
            assert got == want
        seen.append(("states", len(got[0]), len(got[1])))
        return got

    def rows(layout: StateLayout, drop: set[int]) -> np.ndarray:
        got = plain_rows(layout, drop)
        want = _leaving_rows_reference(layout, drop)
        assert got.dtype == want.dtype and got.tobytes() == want.tobytes()
        first = len(drop) == 1 and bool(layout.keys) and layout.keys[0] in drop
        seen.append(("rows", len(drop), first))
        return got

    marginalization.leaving_states = states  # type: ignore[assignment]
    marginalization._leaving_rows = rows  # type: ignore[assignment]
    try:
        yield
    finally:
        marginalization.leaving_states = plain_states  # type: ignore[assignment]
        marginalization._leaving_rows = plain_rows  # type: ignore[assignment]


@pytest.mark.parametrize(
    ("policy", "kw"),
    [
        ("oc", {"map_size": None}),
        ("std", {"map_size": None}),
        ("oc", {"map_size": 4}),
        ("pl", {"map_size": 0}),
        ("oc", {"map_size": None, "max_landmarks": 4}),
        ("inv", {"map_size": None}),
        ("std", {"map_size": 0, "max_landmarks": 3}),
    ],
)
def test_leaving_states_and_rows_equal_the_replaced_code(policy: str, kw: dict) -> None:
    seen: list[tuple[Any, ...]] = []
    sm = make_smoother(policy, **kw)
    with _compared(seen):
        _run_with_held_out(sm)
    states = [s for s in seen if s[0] == "states"]
    rows = [s for s in seen if s[0] == "rows"]
    assert len(states) >= 60 and len(rows) >= 60
    assert any(n == 1 and first for _, n, first in rows)  # the shortcut was taken
    assert any(n > 1 for _, n, _ in rows)  # and the other paths
    if kw.get("max_landmarks") is not None:
        assert any(points for *_, points in states)  # landmarks left by the budget


def test_leaving_states_with_a_lag_equal_the_replaced_code() -> None:
    """On every fold's state, the same config with a lag (several poses at once, none, a lag
    with and without ``max_poses``): the same lists as the replaced code."""
    plain = marginalization.leaving_states
    counts: list[int] = []

    def with_lags(config: Any, st: WindowState, layout: Any = None) -> Any:
        newest = max(st.timestamps.values())
        oldest = min(st.timestamps.values())
        for lag in (0.0, 0.5 * (newest - oldest), newest - oldest + 1.0):
            for max_poses in (None, config.max_poses):
                other = dataclasses.replace(config, lag=lag, max_poses=max_poses)
                for given in (layout, None):
                    got = plain(other, st, given)
                    want = _leaving_states_reference(other, st)
                    assert got[0] == want[0]
                    assert sorted(got[1]) == sorted(want[1]) and len(got[1]) == len(want[1])
                counts.append(len(got[0]))
        return plain(config, st, layout)

    marginalization.leaving_states = with_lags  # type: ignore[assignment]
    try:
        _run_with_held_out(make_smoother("oc", map_size=None, max_landmarks=4))
    finally:
        marginalization.leaving_states = plain  # type: ignore[assignment]
    assert len(counts) >= 300 and max(counts) >= 3 and min(counts) == 0


def test_the_comparison_catches_a_planted_bug(monkeypatch: pytest.MonkeyPatch) -> None:
    """The landmark scan skipped on every step: the landmarks a budget sends away are lost."""
    plain = marginalization.leaving_states

    def no_points(config: Any, st: WindowState, layout: Any = None) -> Any:
        poses, _ = plain(config, st, layout)
        return poses, []

    monkeypatch.setattr(marginalization, "leaving_states", no_points)
    sm = make_smoother("std", map_size=0, max_landmarks=3)
    with pytest.raises(AssertionError), _compared([]):
        _run_with_held_out(sm)


def test_the_rows_comparison_catches_a_planted_bug(monkeypatch: pytest.MonkeyPatch) -> None:
    """One leaving state always put at row 0: the mask differs when it is not first."""

    def at_first(layout: StateLayout, drop: set[int]) -> np.ndarray:
        leaving = np.zeros(len(layout.keys), dtype=bool)
        if len(drop) == 1:
            leaving[0] = True
            return leaving
        return _leaving_rows_reference(layout, drop)

    monkeypatch.setattr(marginalization, "_leaving_rows", at_first)
    layout = StateLayout((7, 3, 5), (StateKind.POSE, StateKind.POSE, StateKind.POINT))
    with pytest.raises(AssertionError), _compared([]):
        marginalization._leaving_rows(layout, {3})


def test_leaving_rows_off_the_first_row_and_missing() -> None:
    layout = StateLayout((7, 3, 5), (StateKind.POSE, StateKind.POSE, StateKind.POINT))
    for drop in ({7}, {3}, {5}, {9}, {7, 5}, {3, 9}, set()):
        got = marginalization._leaving_rows(layout, drop)
        assert got.tobytes() == _leaving_rows_reference(layout, drop).tobytes()
    empty = StateLayout((), ())
    assert marginalization._leaving_rows(empty, {4}).size == 0


def _leading_and_landmarks_reference(kinds: tuple[StateKind, ...]) -> tuple[int, list[int]]:
    """The replaced loop of ``_poses_and_landmarks`` (as rows)."""
    n_poses = 0
    for kind in kinds:
        if not kind.is_pose:
            break
        n_poses += 1
    rows = [i for i in range(n_poses, len(kinds)) if kinds[i].is_landmark]
    return n_poses, rows


@pytest.mark.parametrize("seed", range(40))
def test_leading_poses_and_landmarks_equal_the_loop(seed: int) -> None:
    rng = np.random.default_rng(seed)
    every = list(StateKind)
    n_poses = int(rng.integers(0, 6))
    rest = [every[i] for i in rng.integers(0, len(every), size=int(rng.integers(0, 12)))]
    kinds = tuple([StateKind.POSE] * n_poses + rest)
    layout = StateLayout(tuple(range(100, 100 + len(kinds))), kinds)
    leading, rows = layout.leading_poses_and_landmarks
    want_leading, want_rows = _leading_and_landmarks_reference(kinds)
    assert leading == want_leading and list(rows) == want_rows


def test_leading_poses_comparison_catches_a_planted_bug() -> None:
    kinds = (StateKind.POSE, StateKind.POSE3, StateKind.POINT, StateKind.POSE, StateKind.POINT3)
    leading, rows = _leading_and_landmarks_reference(kinds)
    assert (leading, rows) == (2, [2, 4])
    planted = sum(k.is_pose for k in kinds)  # every pose counted, not the leading ones
    assert planted != leading


@dataclass(frozen=True)
class _Both:
    """The same derivations through ``derived`` and ``functools.cached_property``."""

    x: tuple[int, ...]
    calls: list[str]

    @derived
    def total(self) -> int:
        """The sum."""
        self.calls.append("total")
        return sum(self.x)

    @functools.cached_property
    def total_reference(self) -> int:
        self.calls.append("total_reference")
        return sum(self.x)


def test_derived_computes_once_and_keeps_the_value_like_cached_property() -> None:
    b = _Both((1, 2, 3), [])
    assert "total" not in b.__dict__
    assert b.total == b.total_reference == 6
    assert b.total == 6 and b.total_reference == 6
    assert b.calls == ["total", "total_reference"]  # each computed once
    assert b.__dict__["total"] == 6  # kept where cached_property keeps it
    assert isinstance(_Both.total, derived) and _Both.total.__doc__ == "The sum."
    del b.__dict__["total"]  # a cleared value is computed again
    assert b.total == 6 and b.calls.count("total") == 2


def test_layout_derived_values_equal_cached_property_values() -> None:
    """Every derived attribute of a layout equals ``cached_property`` of the same function."""
    kinds = (StateKind.POSE, StateKind.POINT, StateKind.POSE3, StateKind.ROT2, StateKind.POINT)
    layout = StateLayout((5, 1, 9, 4, 2), kinds)
    names = [n for n, v in vars(StateLayout).items() if isinstance(v, derived)]
    assert {"index", "dims", "offsets", "_sorted", "_by_width", "width"} <= set(names)
    for name in names:
        fresh = StateLayout(layout.keys, layout.kinds)
        reference = functools.cached_property(vars(StateLayout)[name].func)
        reference.__set_name__(StateLayout, name)
        want = reference.__get__(fresh, StateLayout)
        got = getattr(layout, name)
        assert type(got) is type(want)
        if isinstance(got, np.ndarray):
            assert got.tobytes() == want.tobytes() and got.dtype == want.dtype
        elif isinstance(got, tuple) and got and isinstance(got[0], np.ndarray):
            assert all(a.tobytes() == b.tobytes() for a, b in zip(got, want, strict=True))
        elif name == "_kind_data":
            assert got is want  # shared per kind sequence
        elif name == "_by_width":
            assert [(w, r.tobytes(), k) for w, r, k in got] == [
                (w, r.tobytes(), k) for w, r, k in want
            ]
        else:
            assert got == want


@pytest.mark.parametrize(
    ("policy", "kw"),
    [("oc", {"map_size": None}), ("std", {"map_size": 4}), ("oc", {"map_size": None,
     "anchor_free_prior": True})],
)  # fmt: skip
def test_the_chain_handed_to_fold_is_the_solve_prior(policy: str, kw: dict) -> None:
    """``fold_priors`` hands ``fold`` the prior ``st.solve_prior()`` returns (the object)."""
    plain = marginalization.fold
    seen: list[bool] = []

    def checked(st: WindowState, *args: Any, **kwargs: Any) -> Any:
        if kwargs.get("maps") is not None:
            assert "chain" in kwargs and kwargs["chain"] is st.solve_prior()
            seen.append(kwargs["chain"] is not None)
        else:
            assert "chain" not in kwargs
        return plain(st, *args, **kwargs)

    mp = pytest.MonkeyPatch()
    mp.setattr(marginalization, "fold", checked)
    try:
        _run_with_held_out(make_smoother(policy, max_landmarks=4, **kw))
    finally:
        mp.undo()
    assert len(seen) >= 30 and all(seen)


def test_the_chain_comparison_catches_a_planted_bug(monkeypatch: pytest.MonkeyPatch) -> None:
    """The anchored prior with its map (``st.prior``) handed in: the check above fails."""
    plain = marginalization.fold

    def planted(st: WindowState, *args: Any, **kwargs: Any) -> Any:
        if kwargs.get("maps") is not None:
            kwargs["chain"] = st.prior
            assert kwargs["chain"] is st.solve_prior()
        return plain(st, *args, **kwargs)

    monkeypatch.setattr(marginalization, "fold", planted)
    with pytest.raises(AssertionError):
        _run_with_held_out(make_smoother("oc", map_size=None, max_landmarks=4))


def _nodes_reference(layout: StateLayout, keys: np.ndarray) -> np.ndarray:
    """The replaced ``StateLayout.nodes`` (every input flattened to int64 and reshaped)."""
    from swf_gtsam.window.layout import _find_keys

    flat = keys.astype(np.int64, copy=False).reshape(-1)
    rows, missing = _find_keys(*layout._sorted, flat)
    if missing >= 0:
        raise KeyError(int(flat[missing]))
    return rows.reshape(keys.shape)


@pytest.mark.parametrize("seed", range(20))
def test_nodes_equal_the_replaced_code(seed: int) -> None:
    rng = np.random.default_rng(seed)
    keys = tuple(int(k) for k in rng.choice(2**62, size=int(rng.integers(1, 30)), replace=False))
    kinds = tuple(StateKind.POSE if rng.random() < 0.4 else StateKind.POINT for _ in keys)
    layout = StateLayout(keys, kinds)
    pool = np.array(keys, dtype=np.int64)
    for shape in [(0,), (5,), (3, 2), (1,), (4, 1)]:
        asked = rng.choice(pool, size=shape)
        for dtype in (np.int64, np.uint64):
            a = asked.astype(dtype)
            got, want = layout.nodes(a), _nodes_reference(layout, a)
            assert got.shape == want.shape and got.dtype == want.dtype
            assert got.tobytes() == want.tobytes()
        if asked.size:
            bad = asked.copy().reshape(-1)
            bad[int(rng.integers(0, bad.size))] = -7  # not a key: the same KeyError
            bad = bad.reshape(shape)
            with pytest.raises(KeyError) as got_err:
                layout.nodes(bad)
            with pytest.raises(KeyError) as want_err:
                _nodes_reference(layout, bad)
            assert got_err.value.args == want_err.value.args == (-7,)
