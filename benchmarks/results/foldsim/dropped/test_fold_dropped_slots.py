"""``marginalization._dropped_slots`` equals the full scan it replaces, exactly.

The fold's dropped factors (every factor on a leaving state, in slot order) were found by a
scan of every window factor. When the solve's groups hold every factor of the window (no
held-out landmark, the counts agree), the rows of the groups that touch the leaving states
say how many there are, and the scan stops at the last of them. The replaced scan is kept
here as the reference and compared on every fold of runs with the map, a map budget,
held-out landmarks, a landmark budget, the anchor-free prior and every policy, and on the
same states with other sets of leaving states (the oldest, newest and a middle state, the
two oldest and the two newest); planted bugs (one factor too few, a stop with held-out
landmarks) are caught.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any

import numpy as np
import pytest
from _streams import Driver, make_smoother, small_stream
from test_fold_scans import _run_with_held_out

from swf_gtsam.window import marginalization
from swf_gtsam.window.fold_kernels import rows_touching
from swf_gtsam.window.groups import FactorGroup
from swf_gtsam.window.state import WindowState


def _full_scan(st: WindowState, drop: set[int]) -> list[int]:
    """The replaced code: every factor scanned."""
    if len(drop) == 1:
        (gone,) = drop
        return [s for s, f in st.factors.items() if gone in f.keys]
    return [s for s, f in st.factors.items() if not drop.isdisjoint(f.keys)]


def _touching(st: WindowState, groups: Sequence[FactorGroup], drop: set[int]) -> int:
    """The rows of the solve's groups on a state of ``drop`` (as ``marginalize`` counts)."""
    layout = st.solve_layout()
    leaving = marginalization._leaving_rows(layout, drop)
    return sum(int(np.count_nonzero(rows_touching(g.node, leaving))) for g in groups)


@contextmanager
def _compared(seen: list[tuple[int, int, bool]]) -> Iterator[None]:
    """``_dropped_slots`` checked against the full scan on every call, and on other drops."""
    plain = marginalization._dropped_slots

    def checked(st: WindowState, drop: set[int], groups: Any, touching: int) -> list[int]:
        got = plain(st, drop, groups, touching)
        assert got == _full_scan(st, drop)
        seen.append((len(drop), len(got), not st.held_out))
        # the same state with other leaving states: each pose alone, pairs, a landmark
        if groups and st.solve_layout().keys:
            keys = list(st.solve_layout().keys)
            others = [{keys[0]}, {keys[-1]}, {keys[len(keys) // 2]}, set(keys[:2]), set(keys[-2:])]
            for other in others:
                n = _touching(st, groups, other)
                assert plain(st, other, groups, n) == _full_scan(st, other)
        return got

    marginalization._dropped_slots = checked  # type: ignore[assignment]
    try:
        yield
    finally:
        marginalization._dropped_slots = plain  # type: ignore[assignment]


def _runs(policy: str, **kw: Any) -> None:
    """A run with a held-out landmark every 7th step, and one without held-out landmarks."""
    _run_with_held_out(make_smoother(policy, **kw))
    Driver(small_stream(70, seed=5), make_smoother(policy, **kw)).run()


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
        ("oc", {"map_size": 0, "anchor_free_prior": True}),
    ],
)
def test_dropped_slots_equal_the_full_scan(policy: str, kw: dict) -> None:
    seen: list[tuple[int, int, bool]] = []
    with _compared(seen):
        _runs(policy, **kw)
    assert len(seen) >= 60
    assert any(stop for *_, stop in seen) and any(not stop for *_, stop in seen)
    assert any(n > 1 for n, *_ in seen) and any(found > 1 for _, found, _ in seen)


@pytest.mark.parametrize("plant", ["one_short", "stop_with_held_out"])
def test_planted_bugs_are_caught(plant: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """A count one short, or the stop taken with held-out landmarks (their factors are not in
    the groups) and whatever the groups' counts: the comparison fails."""
    plain = marginalization._dropped_slots

    def planted(st: WindowState, drop: set[int], groups: Any, touching: int) -> list[int]:
        if plant == "one_short":
            return plain(st, drop, groups, max(touching - 1, 0))
        # the stop without its conditions (held-out landmarks, the groups' counts)
        return list(itertools.islice(iter(_full_scan(st, drop)), touching))

    monkeypatch.setattr(marginalization, "_dropped_slots", planted)
    with pytest.raises(AssertionError), _compared([]):
        if plant == "one_short":
            Driver(small_stream(70, seed=5), make_smoother("oc", map_size=None)).run()
        else:
            _run_with_held_out(make_smoother("oc", map_size=None))
