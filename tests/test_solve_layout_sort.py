"""``WindowState.poses_oldest_first`` / ``solve_layout`` against the versions they replaced.

The references (main 587d599, kept here) sort the poses with a key function and build the
kinds by a generator; the module sorts ``(pose_order, key)`` pairs. On random states (ties in
time and update number, poses of several kinds, ``pose_order`` entries that are not active
poses, NaN and infinite times, map and held-out landmarks) both must give the same keys in
the same order and the same layout. A planted bug (ties broken by the key descending) must
be caught.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from swf_gtsam.factors.base import StateKind
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.state import WindowState


def reference_poses_oldest_first(st: WindowState) -> list[int]:
    """The replaced ``poses_oldest_first``, verbatim."""
    kinds, order = st.kinds, st.pose_order
    return sorted(
        (k for k in order if (kind := kinds.get(k)) is not None and kind.is_pose),
        key=lambda k: (order[k], k),
    )


def reference_solve_layout(st: WindowState) -> StateLayout:
    """The replaced ``solve_layout``, verbatim (with the reference pose order)."""
    kinds = st.kinds
    points = sorted(k for k in kinds.keys() - st.map_keys - st.held_out if not kinds[k].is_pose)
    keys = tuple(reference_poses_oldest_first(st) + points)
    return StateLayout(keys, tuple(st.kinds[k] for k in keys))


def planted_poses_oldest_first(st: WindowState) -> list[int]:
    """A planted bug: equal ``pose_order`` entries broken by the key, descending."""
    kinds, order = st.kinds, st.pose_order
    return sorted(
        (k for k in order if (kind := kinds.get(k)) is not None and kind.is_pose),
        key=lambda k: (order[k], -k),
    )


POSE_KINDS = [StateKind.POSE, StateKind.POSE3, StateKind.NAVSTATE]
OTHER_KINDS = [StateKind.POINT, StateKind.POINT3, StateKind.ROT2, StateKind.DOUBLE]


def _state(rng: np.random.Generator) -> WindowState:
    st = WindowState()
    keys = rng.choice(10**6, size=int(rng.integers(0, 60)), replace=False).tolist()
    times = [0.0, 1.0, 2.5, float("inf"), float("-inf"), float("nan")]
    for k in keys:
        if rng.random() < 0.5:
            st.kinds[k] = POSE_KINDS[int(rng.integers(len(POSE_KINDS)))]
            t = times[int(rng.integers(len(times)))] if rng.random() < 0.3 else rng.integers(5)
            st.pose_order[k] = (t, int(rng.integers(4)))  # ties in time and update number
        else:
            st.kinds[k] = OTHER_KINDS[int(rng.integers(len(OTHER_KINDS)))]
            if rng.random() < 0.2:
                st.held_out.add(k)
            elif rng.random() < 0.2:
                st.map_keys.add(k)
            if rng.random() < 0.1:  # a pose_order entry that is not a pose's
                st.pose_order[k] = (0.0, 0)
    for k in rng.choice(10**6, size=int(rng.integers(0, 3))).tolist():
        st.pose_order.setdefault(k + 10**6, (1.0, 1))  # not in the window
    return st


def _same(a: list[int], b: list[int]) -> bool:
    return len(a) == len(b) and all(x is y or x == y for x, y in zip(a, b, strict=True))


def _mismatches(poses: Callable[[WindowState], list[int]], n: int) -> int:
    rng = np.random.default_rng(7)
    bad = 0
    for _ in range(n):
        st = _state(rng)
        bad += not _same(poses(st), reference_poses_oldest_first(st))
    return bad


def test_poses_oldest_first_as_the_reference() -> None:
    assert _mismatches(WindowState.poses_oldest_first, 4000) == 0


def test_solve_layout_as_the_reference() -> None:
    rng = np.random.default_rng(8)
    for _ in range(4000):
        st = _state(rng)
        got, want = st.solve_layout(), reference_solve_layout(st)
        assert got.keys == want.keys and got.kinds == want.kinds
        assert type(got.keys) is tuple and type(got.kinds) is tuple


def test_the_states_have_ties() -> None:
    """The random states do tie on ``pose_order`` (so the key's tie-break is tested)."""
    rng = np.random.default_rng(7)
    ties = 0
    for _ in range(500):
        st = _state(rng)
        poses = reference_poses_oldest_first(st)
        ties += len({st.pose_order[k] for k in poses}) < len(poses)
    assert ties > 100


def test_planted_bug_is_caught() -> None:
    assert _mismatches(planted_poses_oldest_first, 4000) > 0
