"""The fold's reads of the solve's layout equal the scans of every state they replace.

``marginalization.leaving_states`` reads the active poses (oldest first) and the landmarks
outside the map off the solve's layout and the held-out set when the solve's layout is handed
in, instead of sorting ``pose_order`` and scanning every state (the map's landmarks included):
after every update of runs whose map grows, with held-out landmarks, a landmark budget, inv
and map budgets that evict, both give the same lists (the poses in the same order; the
landmarks as the same set, since every use of them sorts or counts). ``fold_keys`` (the kept
states in first-seen order, by one ``dict.fromkeys``) equals the filter it replaces.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

import gtsam
import numpy as np
import pytest
from _streams import Driver, L, make_smoother, small_stream

from swf_gtsam.factors import BearingFactor
from swf_gtsam.window import marginalization
from swf_gtsam.window.state import WindowState


@contextmanager
def _compared(seen: list[tuple[Any, ...]]) -> Iterator[None]:
    """``leaving_states`` with the layout, checked against the full scan on every call."""
    plain = marginalization.leaving_states

    def checked(config: Any, st: WindowState, layout: Any = None) -> tuple[list[int], list[int]]:
        got = plain(config, st, layout)
        full = plain(config, st)
        if layout is not None:
            assert list(layout.keys) == list(st.solve_layout().keys)
            poses, landmarks = marginalization._poses_and_landmarks(st, layout)
            scanned = [k for k, kind in st.kinds.items() if k not in st.map_keys]
            assert poses == st.poses_oldest_first()
            assert sorted(landmarks) == sorted(k for k in scanned if st.kinds[k].is_landmark)
            assert len(landmarks) == len(set(landmarks))
            seen.append((len(st.map_keys), len(st.held_out), tuple(got[0]), tuple(got[1])))
        assert got == full
        return got

    marginalization.leaving_states = checked  # type: ignore[assignment]
    try:
        yield
    finally:
        marginalization.leaving_states = plain  # type: ignore[assignment]


def _run_with_held_out(sm: Any, n_steps: int = 90) -> None:
    """The stream, and every 7th step a landmark that one bearing does not fix (held out)."""
    driver = Driver(small_stream(n_steps, seed=3), sm)

    def hold_one(k: int, _result: Any) -> None:
        if k % 7 == 3:
            st = sm.state
            newest = max(st.pose_order, key=lambda key: st.pose_order[key])
            x = st.estimate[newest]
            held = L(900 + k)
            sm.update(
                [BearingFactor(newest, held, [0.2], [0.05])],
                {held: gtsam.Point2(x[0] + 5.0, x[1] + 1.0)},
            )

    driver.run(callback=hold_one)


@pytest.mark.parametrize(
    ("policy", "kw"),
    [
        ("oc", {"map_size": None}),
        ("std", {"map_size": None}),
        ("oc", {"map_size": 4}),
        ("pl", {"map_size": 0}),
        ("oc", {"map_size": None, "max_landmarks": 4}),
        ("inv", {"map_size": None}),
    ],
)
def test_leaving_states_from_the_layout_equal_the_full_scan(policy: str, kw: dict) -> None:
    seen: list[tuple[Any, ...]] = []
    sm = make_smoother(policy, **kw)
    with _compared(seen):
        _run_with_held_out(sm)
    assert len(seen) >= 60  # the layout was handed in on (nearly) every step
    assert any(held for _, held, _, _ in seen)  # with held-out landmarks
    assert any(points for *_, points in seen)  # and landmarks that leave
    if kw.get("map_size") != 0:
        assert max(size for size, *_ in seen) >= 3  # with a map the old scan walked


def test_the_comparison_catches_a_planted_bug(monkeypatch: pytest.MonkeyPatch) -> None:
    """Landmarks read without the held-out ones: the comparison above fails."""
    plain = marginalization._poses_and_landmarks

    def no_held_out(st: WindowState, layout: Any) -> tuple[list[int], list[int]]:
        poses, landmarks = plain(st, layout)
        return poses, [k for k in landmarks if k not in st.held_out]

    monkeypatch.setattr(marginalization, "_poses_and_landmarks", no_held_out)
    sm = make_smoother("oc", map_size=None, max_landmarks=3)
    with pytest.raises(AssertionError), _compared([]):
        _run_with_held_out(sm)


def test_poses_oldest_first_prefix_stops_at_the_first_other_state() -> None:
    sm = make_smoother("oc", map_size=None)
    Driver(small_stream(40, seed=1), sm).run()
    st = sm.state
    layout = st.solve_layout()
    poses, landmarks = marginalization._poses_and_landmarks(st, layout)
    assert poses == st.poses_oldest_first() and len(poses) == 20
    assert np.all([st.kinds[k].is_landmark for k in landmarks])


def _fold_keys_by_filter(dropped: Any, old: Any, x_m: Any) -> tuple[tuple[int, ...], ...]:
    """The replaced build of ``fold_keys`` (a filter, then ``dict.fromkeys``)."""
    involved = [k for f in dropped for k in f.keys]
    if old is not None:
        involved += old.keys
    drop = set(x_m)
    present = set(involved)
    x_r = tuple(dict.fromkeys([k for k in involved if k not in drop]))
    return tuple(k for k in x_m if k in present), x_r


@pytest.mark.parametrize("seed", range(30))
def test_fold_keys_equal_the_filter(seed: int) -> None:
    from types import SimpleNamespace

    rng = np.random.default_rng(seed)
    pool = list(range(20))
    dropped = [
        SimpleNamespace(keys=tuple(int(k) for k in rng.choice(pool, size=int(rng.integers(1, 4)))))
        for _ in range(int(rng.integers(0, 6)))
    ]
    old = None if rng.random() < 0.3 else SimpleNamespace(keys=tuple(rng.permutation(12)[:7]))
    x_m = [int(k) for k in rng.choice(pool, size=int(rng.integers(0, 4)), replace=False)]
    got = marginalization.fold_keys(dropped, old, x_m)  # type: ignore[arg-type]
    want = _fold_keys_by_filter(dropped, old, x_m)
    assert got == want
    assert [type(k) for k in got[1]] == [type(k) for k in want[1]]
