"""extend_groups appends into row buffers: every group is bitwise the grouping of its factors.

A sliding window: each step drops the oldest pose's factors (a prefix of each group) and
appends the new ones; now and then a landmark's factors go from the middle (the gather path),
a signature disappears, a new one comes. The groups derived step after step must equal
``group_factors`` of the same factors, and the groups of earlier steps must keep their values
(the buffers' written rows are never written again, also when one group is extended twice).
"""

from __future__ import annotations

import numpy as np

from swf_gtsam.factors import BearingFactor, BearingRangeFactor, OdometryFactor
from swf_gtsam.factors.base import StateKind
from swf_gtsam.window.groups import FactorGroup, extend_groups, group_factors
from swf_gtsam.window.layout import StateLayout


def _snapshot(group: FactorGroup) -> dict[str, np.ndarray]:
    out = {"keys": group.keys.copy(), "node": group.node.copy(),
           "sqrt": group.sqrt_information.copy()}  # fmt: skip
    out.update({"param:" + n: a.copy() for n, a in group.params.items()})
    if group.kernel is not None:
        out["kernel"] = group.kernel[1].copy()
    return out


def _same_as_snapshot(group: FactorGroup, snap: dict[str, np.ndarray]) -> bool:
    pairs = zip(_snapshot(group).values(), snap.values(), strict=True)
    return all(np.array_equal(a, b) for a, b in pairs)


def _assert_same(fresh: list[FactorGroup], derived: list[FactorGroup]) -> None:
    assert [g.signature for g in fresh] == [g.signature for g in derived]
    for a, b in zip(fresh, derived, strict=True):
        assert a.factors == b.factors and a.gaussian == b.gaussian
        assert all(x is y for x, y in zip(a.robust, b.robust, strict=True))
        assert a.params.keys() == b.params.keys()
        for name in a.params:
            assert a.params[name].dtype == b.params[name].dtype
            assert np.array_equal(a.params[name], b.params[name])
        for name in ("keys", "node", "sqrt_information"):
            x, y = getattr(a, name), getattr(b, name)
            assert x.dtype == y.dtype and x.shape == y.shape and np.array_equal(x, y)
            assert y.flags.c_contiguous
        assert (a.kernel is None) == (b.kernel is None)
        if a.kernel is not None:
            assert a.kernel[0] == b.kernel[0] and np.array_equal(a.kernel[1], b.kernel[1])
            assert b.kernel[1].flags.c_contiguous


def _layout(poses: list[int], points: list[int]) -> StateLayout:
    keys = tuple(poses + points)
    return StateLayout(keys, tuple([StateKind.POSE] * len(poses) + [StateKind.POINT] * len(points)))


def test_a_sliding_window_of_extended_groups_is_the_grouping_of_its_factors() -> None:
    rng = np.random.default_rng(11)
    lag, points = 6, list(range(100, 108))
    factors: list = []
    poses = [0]
    groups = group_factors(factors, _layout(poses, points))
    history: list[tuple[FactorGroup, dict[str, np.ndarray]]] = []
    appended = 0
    for k in range(1, 120):
        new: list = [OdometryFactor(k - 1, k, rng.normal(size=3), [0.1, 0.1, 0.02])]
        if k % 3:  # some steps observe landmarks, some only move
            new += [BearingRangeFactor(k, int(rng.choice(points)), [0.2, 3.0], [0.05, 0.2])]
        if k % 7 == 0:  # a signature that comes and goes
            new += [BearingFactor(k, int(rng.choice(points)), [0.3], [0.02])]
        poses.append(k)
        drop = {poses.pop(0)} if len(poses) > lag else set()
        if k % 17 == 0:  # a landmark leaves: its rows go from the middle of a group
            gone = points[k % len(points)]
            drop.add(gone)
            points = [p for p in points if p != gone] + [1000 + k]
            new = [f for f in new if gone not in f.keys]
        layout = _layout(poses, points)
        kept = [(g, np.array([drop.isdisjoint(f.keys) for f in g.factors])) for g in groups]
        survivors = [f for g, rows in kept for f, r in zip(g.factors, rows, strict=True) if r]
        before = {id(g): g.backing for g in groups}
        groups = extend_groups(kept, new, layout)
        appended += sum(1 for g in groups if g.backing is not None and before.get(id(g)) is None)
        _assert_same(group_factors(survivors + new, layout), groups)
        factors = survivors + new
        for g in groups:
            history.append((g, _snapshot(g)))
    # every group of every step kept its values while later ones were appended
    assert all(_same_as_snapshot(g, snap) for g, snap in history)
    assert all(g.backing is not None for g in groups if g.cls is not BearingFactor)
    assert appended


def test_a_group_extended_twice_keeps_both_results() -> None:
    """The second extension of the same group finds its buffer's end taken and gathers."""
    rng = np.random.default_rng(3)
    layout = _layout(list(range(6)), [])
    odo = [OdometryFactor(k, k + 1, rng.normal(size=3), [0.1, 0.1, 0.02]) for k in range(4)]
    (g0,) = extend_groups([], odo, layout)
    (g1,) = extend_groups([(g0, np.ones(4, dtype=bool))], [], layout)  # buffered gather
    assert g1.backing is not None
    a = OdometryFactor(4, 5, rng.normal(size=3), [0.2, 0.1, 0.02])
    b = OdometryFactor(4, 5, rng.normal(size=3), [0.3, 0.1, 0.02])
    mask = np.array([False, True, True, True])
    (ga,) = extend_groups([(g1, mask)], [a], layout)
    snap = _snapshot(ga)
    (gb,) = extend_groups([(g1, mask)], [b], layout)
    assert _same_as_snapshot(ga, snap)
    _assert_same(group_factors(odo[1:] + [a], layout), [ga])
    _assert_same(group_factors(odo[1:] + [b], layout), [gb])
    assert not np.shares_memory(ga.kernel[1], gb.kernel[1])  # type: ignore[index]


def test_a_full_buffer_moves_to_a_larger_one() -> None:
    """Appending past the buffer's capacity gathers the rows into a new buffer (same values)."""
    rng = np.random.default_rng(4)
    n = 200
    layout = _layout(list(range(n + 1)), [])
    odo = [OdometryFactor(k, k + 1, rng.normal(size=3), [0.1, 0.1, 0.02]) for k in range(n)]
    (group,) = extend_groups([], odo[:1], layout)
    buffers = set()
    for k in range(1, n):
        (group,) = extend_groups([(group, np.ones(k, dtype=bool))], [odo[k]], layout)
        assert group.backing is not None
        buffers.add(id(group.backing[0]))
    _assert_same(group_factors(odo, layout), [group])
    assert 2 <= len(buffers) <= 8  # amortized: the buffer doubles, it is not rebuilt per step
