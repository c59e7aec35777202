"""``groups.extend_groups`` against the version it replaced (kept here as the reference).

Two copies of the same random sliding windows are grouped step by step, one by the reference
``extend_groups`` (main 587d599: masks made indices, then ``_rows_of(..., buffered=True)``),
one by the module's. Landmarks leave from the middle of the groups (the gather path), robust
and Gaussian factors share signatures, signatures come and go, a group is extended twice (a
rejected update's retry), and some groups hold arrays of another dtype (the gather falls back
to the concatenation). Every step's groups must be the same: arrays bitwise with dtypes,
shapes and contiguity, the same factor and robust objects, the same buffer rows and capacity;
and the groups of earlier steps must keep their values. A planted bug must be caught.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any

import gtsam
import numpy as np
import pytest

from swf_gtsam.factors import BearingFactor, BearingRangeFactor, OdometryFactor, PriorFactor
from swf_gtsam.factors.base import PlanarFactor, StateKind
from swf_gtsam.window import groups as G
from swf_gtsam.window.groups import FactorGroup
from swf_gtsam.window.layout import StateLayout

# -- the replaced code (main 587d599), verbatim but for the module prefix ---------------------


def reference_extend_groups(
    kept: Sequence[tuple[FactorGroup, np.ndarray]],
    new: Sequence[PlanarFactor],
    layout: StateLayout,
) -> list[FactorGroup]:
    parts: dict[tuple[Any, ...], list[tuple[Any, np.ndarray | None, int]]] = {}
    for group, rows in kept:
        count, tail = G.mask_tail(rows)
        if count:
            parts.setdefault(group.signature, []).append((group, rows, tail))
    fresh = G._by_signature(new)
    for sig, members in fresh.items():
        stack = G._finish_stack(sig, members, *G._stack_group(members))
        parts.setdefault(sig, []).append((stack, None, -1))
    out = []
    for sig in sorted(parts, key=G._signature_order):
        items = parts[sig]
        first = items[0][0]
        if isinstance(first, FactorGroup):
            extended: FactorGroup | None = None
            if len(items) <= 2 and (len(items) == 1 or items[1][1] is None):
                start = items[0][2]
                appended = items[1][0] if len(items) == 2 else None
                if start >= 0:
                    extended = G._appended(first, start, appended, layout)
            if extended is None:
                picks = [(g, None if m is None else np.flatnonzero(m)) for g, m, _ in items]
                extended = reference_rows_of(first, picks, layout, buffered=True)
            out.append(extended)
        else:
            out.append(G._group_of(sig, fresh[sig], first, layout))
    return out


def reference_buffered(arrays: dict[str, np.ndarray], n: int) -> tuple[Any, dict[str, np.ndarray]]:
    capacity = 2 * n + 16
    stored = {}
    for name, a in arrays.items():
        buf = np.empty((capacity,) + a.shape[1:], dtype=a.dtype)
        buf[:n] = a
        stored[name] = buf
    return G._RowBuffer(stored, n), {name: buf[:n] for name, buf in stored.items()}


def reference_rows_of(
    first: FactorGroup,
    picks: Sequence[tuple[Any, np.ndarray | None]],
    layout: StateLayout,
    *,
    buffered: bool = False,
) -> FactorGroup:
    def take(a: np.ndarray, i: np.ndarray | None) -> np.ndarray:
        return a if i is None else a[i]

    def rows(items: Sequence[Any], i: np.ndarray | None) -> list[Any]:
        return list(items) if i is None else [items[j] for j in i.tolist()]

    keys = np.concatenate([take(g.keys, i) for g, i in picks])
    kernel = None
    if all(g.kernel is not None for g, _ in picks):
        packed = np.concatenate([take(g.kernel[1], i) for g, i in picks])
        kernel = (first.kernel[0], packed)  # type: ignore[index]
    factors = [f for g, i in picks for f in rows(g.factors, i)]
    if all(g.gaussian for g, _ in picks):
        robust: list[Any] = [None] * len(factors)
    else:
        robust = [r for g, i in picks for r in rows(g.robust, i)]
    if buffered:
        sources = [(G._row_arrays(g), i) for g, i in picks]
        names = sources[0][0].keys()
        if all(a.keys() == names for a, _ in sources):
            gathered = {
                name: np.concatenate([take(a[name], i) for a, i in sources]) for name in names
            }
            buffer, views = reference_buffered(gathered, len(factors))
            out = G._group_from_arrays(first, factors, robust, views, layout)
            out.backing = (buffer, 0, len(factors))
            return out
    return FactorGroup(
        cls=first.cls,
        factors=factors,
        kinds=first.kinds,
        params={
            name: np.concatenate([take(g.params[name], i) for g, i in picks])
            for name in first.params
        },
        keys=keys,
        node=layout.nodes(keys),
        sqrt_information=np.concatenate([take(g.sqrt_information, i) for g, i in picks]),
        robust=robust,
        kernel=kernel,
        sig=first.sig,
    )


# -- comparison ----------------------------------------------------------------------------------


def _arrays(group: FactorGroup) -> dict[str, np.ndarray]:
    out = {"keys": group.keys, "node": group.node, "sqrt": group.sqrt_information}
    out.update({"param:" + n: a for n, a in group.params.items()})
    if group.kernel is not None:
        out["kernel"] = group.kernel[1]
    return out


def _difference(a: FactorGroup, b: FactorGroup) -> str | None:
    """What differs between two groups (None: nothing)."""
    if a.signature != b.signature or a.sig != b.sig or a.cls is not b.cls or a.kinds != b.kinds:
        return "signature"
    if len(a.factors) != len(b.factors) or any(
        x is not y for x, y in zip(a.factors, b.factors, strict=True)
    ):
        return "factors"
    if a.gaussian != b.gaussian or any(x is not y for x, y in zip(a.robust, b.robust, strict=True)):
        return "robust"
    if (a.kernel is None) != (b.kernel is None) or (a.kernel and a.kernel[0] != b.kernel[0]):
        return "kernel code"
    xa, xb = _arrays(a), _arrays(b)
    if xa.keys() != xb.keys():
        return "array names"
    for name in xa:
        x, y = xa[name], xb[name]
        if x.dtype != y.dtype or x.shape != y.shape or x.tobytes() != y.tobytes():
            return name
        if x.flags.c_contiguous != y.flags.c_contiguous:
            return name + " layout"
    if (a.backing is None) != (b.backing is None):
        return "backing"
    if a.backing is not None:
        (ba, la, ha), (bb, lb, hb) = a.backing, b.backing  # type: ignore[misc]
        if (la, ha, ba.used, ba.capacity) != (lb, hb, bb.used, bb.capacity):
            return "buffer rows"
        if {n: (v.dtype, v.shape) for n, v in ba.arrays.items()} != {
            n: (v.dtype, v.shape) for n, v in bb.arrays.items()
        }:
            return "buffer arrays"
        for name, view in xb.items():
            if name != "node" and not np.shares_memory(view, bb.arrays[_buffer_name(name)]):
                return name + " not a buffer view"
    return None


def _buffer_name(name: str) -> str:
    return {"sqrt": "sqrt_information"}.get(name, name)


def _layout(poses: list[int], points: list[int]) -> StateLayout:
    keys = tuple(poses + points)
    return StateLayout(keys, tuple([StateKind.POSE] * len(poses) + [StateKind.POINT] * len(points)))


HUBER = gtsam.noiseModel.Robust.Create(
    gtsam.noiseModel.mEstimator.Huber.Create(1.345), gtsam.noiseModel.Isotropic.Sigma(2, 0.1)
)


def _as_float32(group: FactorGroup) -> FactorGroup:
    """The same group with its parameters stored as float32 (no buffer: a plain group)."""
    return dataclasses.replace(
        group, params={n: a.astype(np.float32) for n, a in group.params.items()}
    )


def _windows(
    extend: Callable[..., list[FactorGroup]], seed: int, steps: int = 160
) -> list[list[FactorGroup]]:
    """The groups after every step of one random sliding window, grouped by ``extend``.

    The same ``seed`` gives the same factors (the same objects are shared between calls
    through the cache below), so two ``extend`` functions see the same inputs.
    """
    rng = np.random.default_rng(seed)
    lag, points = int(rng.integers(3, 9)), list(range(100, 100 + int(rng.integers(3, 12))))
    poses = [0]
    groups: list[FactorGroup] = []
    out = []
    for k in range(1, steps):
        new = _FACTORS.setdefault((seed, k), _new_factors(rng, k, points))
        poses.append(k)
        drop = {poses.pop(0)} if len(poses) > lag else set()
        if rng.random() < 0.3:  # a landmark leaves: its rows go from the middle of a group
            gone = points[int(rng.integers(len(points)))]
            drop.add(gone)
            points = [p for p in points if p != gone] + [1000 + k]
        new = [
            f for f in new if drop.isdisjoint(f.keys) and all(_known(key, points) for key in f.keys)
        ]
        layout = _layout(poses, points)
        if rng.random() < 0.1 and groups:  # one group loses its buffer and changes dtype
            i = int(rng.integers(len(groups)))
            groups[i] = _as_float32(groups[i])
        kept = [(g, np.array([drop.isdisjoint(f.keys) for f in g.factors])) for g in groups]
        if rng.random() < 0.15 and kept:  # a retry: the same rows extended once more first
            extend(kept, new, layout)
        groups = extend(kept, new, layout)
        out.append(groups)
    return out


_FACTORS: dict[tuple[int, int], list[PlanarFactor]] = {}


def _known(key: int, points: list[int]) -> bool:
    return key < 100 or key in points


def _new_factors(rng: np.random.Generator, k: int, points: list[int]) -> list[PlanarFactor]:
    new: list[PlanarFactor] = [OdometryFactor(k - 1, k, rng.normal(size=3), [0.1, 0.1, 0.02])]
    for _ in range(int(rng.integers(0, 6))):
        p = int(rng.choice(points))
        noise = HUBER if rng.random() < 0.3 else [0.05, 0.2]
        new.append(BearingRangeFactor(k, p, [rng.normal(), 2.0 + rng.random()], noise))
    if rng.random() < 0.3:  # a signature that comes and goes
        new.append(BearingFactor(k, int(rng.choice(points)), [rng.normal()], [0.02]))
    if rng.random() < 0.1:
        new.append(PriorFactor(int(rng.choice(points)), rng.normal(size=2), [0.5, 0.5]))
    return new


def _mismatches(extend: Callable[..., list[FactorGroup]], seeds: Sequence[int]) -> list[str]:
    found = []
    for seed in seeds:
        want = _windows(reference_extend_groups, seed)
        got = _windows(extend, seed)
        for step, (a, b) in enumerate(zip(want, got, strict=True)):
            if len(a) != len(b):
                found.append(f"seed {seed} step {step}: {len(a)} vs {len(b)} groups")
                continue
            for ga, gb in zip(a, b, strict=True):
                what = _difference(ga, gb)
                if what is not None:
                    found.append(f"seed {seed} step {step}: {what}")
    return found


def test_extend_groups_as_the_reference() -> None:
    assert _mismatches(G.extend_groups, range(12)) == []


def test_the_inputs_take_every_path() -> None:
    """The random windows gather, append, fall back to the concatenation and mix robust rows."""
    counts = {"gathered": 0, "fallback": 0, "appended": 0, "robust gathered": 0}
    gathered, rows_of, appended = G._gathered, G._rows_of, G._appended

    def count_gathered(first: FactorGroup, picks: Any, layout: StateLayout) -> Any:
        out = gathered(first, picks, layout)
        if out is not None:
            counts["gathered"] += 1
            counts["robust gathered"] += not out.gaussian
        return out

    def count_rows_of(*args: Any, **kwargs: Any) -> Any:
        counts["fallback"] += bool(kwargs.get("buffered"))
        return rows_of(*args, **kwargs)

    def count_appended(*args: Any) -> Any:
        out = appended(*args)
        counts["appended"] += out is not None
        return out

    mp = pytest.MonkeyPatch()
    mp.setattr(G, "_gathered", count_gathered)
    mp.setattr(G, "_rows_of", count_rows_of)
    mp.setattr(G, "_appended", count_appended)
    try:
        for seed in range(12):
            _windows(G.extend_groups, seed)
    finally:
        mp.undo()
    assert all(n > 10 for n in counts.values()), counts


def test_earlier_groups_keep_their_values() -> None:
    # each step's groups are copied when they are made, and compared after the whole run:
    # a later extension that wrote into an earlier group's (shared) buffer rows is caught
    history = []

    def snapshotting(kept, new, layout):  # type: ignore[no-untyped-def]
        out = G.extend_groups(kept, new, layout)
        history.extend((g, {n: a.copy() for n, a in _arrays(g).items()}) for g in out)
        return out

    _windows(snapshotting, seed=5)
    assert history
    for g, snap in history:
        now = _arrays(g)
        assert all(np.array_equal(now[n], a) for n, a in snap.items())


@pytest.mark.parametrize("plant", ["last row", "capacity", "robust order"])
def test_planted_bug_is_caught(plant: str, monkeypatch: pytest.MonkeyPatch) -> None:
    gathered = G._gathered

    def planted(first: FactorGroup, picks: Any, layout: StateLayout) -> Any:
        out = gathered(first, picks, layout)
        if out is None:
            return out
        if plant == "last row" and len(out.factors) > 1:
            out.sqrt_information[-1] = out.sqrt_information[0]
        elif plant == "capacity":
            buffer = out.backing[0]  # type: ignore[index]
            buffer.arrays = {n: a[:-1] for n, a in buffer.arrays.items()}  # one row less
        elif plant == "robust order" and not out.gaussian:
            out.robust = out.robust[::-1]
        return out

    monkeypatch.setattr(G, "_gathered", planted)
    assert _mismatches(G.extend_groups, range(12))
