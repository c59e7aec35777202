"""The skipped odometry step's read-offs (issue 22) against the code they replace, bit for bit.

- :meth:`WindowState.solve_layout_after`, a row-by-row scan of the earlier layout: the rule as
  written below (the reference) on random windows: states that left, moved to the map or are
  held out, an added pose older or newer than the kept ones, layouts whose poses do not come
  first, keys twice.
- :func:`~swf_gtsam.window.solver.zero_delta` from the layout's shared zero blocks: the
  replaced dict of one cached zero vector per state's dimension, for every kind.
- ``MarginalPrior._flat``: the index arrays kept per kind sequence and the expansion point
  concatenated as is when that is float64: the replaced build (codes, :func:`flat_index`,
  each state converted to float then concatenated) for every kind and for states of other
  dtypes (float32, int, bool, lists), whose conversion the fallback keeps.
- :meth:`StateLayout.gather_rows` reads the rows per width off the kind data (not the
  layout's keys per width): the stack of the unstacked rows, for every kind.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
from typing import Any

import numpy as np
import pytest
from _streams import Driver, hash_window_step, make_smoother
from test_odometry_step_fast import sparse_stream

from swf_gtsam.derived import derived
from swf_gtsam.factors.base import StateKind
from swf_gtsam.window import layout as layout_module
from swf_gtsam.window import marginal_prior, solver, state
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.marginal_prior import MarginalPrior
from swf_gtsam.window.prior_kernels import flat_index

ALL_KINDS = tuple(StateKind)
POSE, POINT = StateKind.POSE, StateKind.POINT


# --------------------------------------------------------------------------- solve_layout_after


def after_reference(
    st: state.WindowState, previous: StateLayout, added: int
) -> tuple[StateLayout, list[int]] | None:
    """``solve_layout_after``'s rule: a scan of ``previous`` row by row."""
    kinds, map_keys, held = st.kinds, st.map_keys, st.held_out
    kind_added = kinds.get(added)
    if kind_added is None or not kind_added.is_pose:
        return None
    poses: list[int] = []
    others: list[int] = []
    pose_rows: list[int] = []
    other_rows: list[int] = []
    for i, (k, kind) in enumerate(zip(previous.keys, previous.kinds, strict=True)):
        if k in kinds and k not in map_keys and k not in held:
            if kind.is_pose:
                poses.append(k)
                pose_rows.append(i)
            else:
                others.append(k)
                other_rows.append(i)
    if len(poses) + len(others) + 1 != len(kinds) - len(map_keys) - len(held):
        return None
    order = st.pose_order
    if poses and (order[added], added) <= (order[poses[-1]], poses[-1]):
        return None
    keys = (*poses, added, *others)
    return StateLayout(keys, tuple(kinds[k] for k in keys)), [*pose_rows, -1, *other_rows]


def _random_window(rng: np.random.Generator) -> tuple[state.WindowState, StateLayout, int]:
    """A window, an earlier solve's layout of it and a new pose (random departures)."""
    n_poses, n_points = int(rng.integers(0, 12)), int(rng.integers(0, 12))
    pose_kinds = [POSE, StateKind.POSE3, StateKind.NAVSTATE]
    other_kinds = [POINT, StateKind.POINT3, StateKind.ROT2, StateKind.VECTOR4, StateKind.BIAS]
    poses = [(int(k), pose_kinds[int(rng.integers(0, 3)) if rng.random() < 0.2 else 0])
             for k in rng.choice(10_000, size=n_poses, replace=False) + 1]  # fmt: skip
    others = sorted(
        (int(k), other_kinds[int(rng.integers(0, 5)) if rng.random() < 0.2 else 0])
        for k in rng.choice(10_000, size=n_points, replace=False) + 20_000
    )
    st = state.WindowState()
    for i, (k, kind) in enumerate(poses):
        st.kinds[k], st.estimate[k] = kind, np.zeros(kind.width)
        st.pose_order[k] = (float(i), i)
    for k, kind in others:
        st.kinds[k], st.estimate[k] = kind, np.zeros(kind.width)
    rows = poses + others
    if rng.random() < 0.15 and len(rows) > 2:  # poses not all first
        rows = list(rng.permutation(np.array(rows, dtype=object)))
        rows = [(int(k), kind) for k, kind in rows]
    if rng.random() < 0.05 and rows:  # a key twice
        rows.append(rows[int(rng.integers(0, len(rows)))])
    previous = StateLayout(tuple(k for k, _ in rows), tuple(kind for _, kind in rows))
    # departures since that solve: left for good, to the map, held out
    for k, _ in poses + others:
        u = rng.random()
        if u < 0.12:
            st.kinds.pop(k)
            st.estimate.pop(k)
            st.pose_order.pop(k, None)
        elif u < 0.2 and not st.kinds[k].is_pose:
            st.map_keys.add(k)
        elif u < 0.25 and not st.kinds[k].is_pose:
            st.held_out.add(k)
    # map or held-out states outside the earlier layout, and sometimes one in the solve
    for j in range(int(rng.integers(0, 4))):
        k = 50_000 + j
        st.kinds[k], st.estimate[k] = POINT, np.zeros(2)
        if rng.random() < 0.8:
            (st.map_keys if rng.random() < 0.5 else st.held_out).add(k)
    added = 40_000
    u = rng.random()
    kind_added = POINT if u < 0.05 else (StateKind.POSE3 if u < 0.1 else POSE)
    st.kinds[added], st.estimate[added] = kind_added, np.zeros(kind_added.width)
    newest = max((o for o in st.pose_order.values()), default=(0.0, 0))
    shift = -3.0 if rng.random() < 0.1 else 1.0
    st.pose_order[added] = (newest[0] + shift, newest[1] + 1)
    if rng.random() < 0.03:  # not in the window at all
        added = 40_001
    return st, previous, added


def _same(got: Any, ref: Any) -> None:
    if ref is None:
        assert got is None
        return
    assert got is not None
    assert got[0].keys == ref[0].keys and got[0].kinds == ref[0].kinds
    assert got[1] == ref[1] and all(type(r) is int for r in got[1])


def test_solve_layout_after_is_the_scan_on_random_windows() -> None:
    rng = np.random.default_rng(22)
    outcomes = {"none": 0, "layout": 0, "gone": 0, "unusual": 0}
    for _ in range(6000):
        st, previous, added = _random_window(rng)
        ref = after_reference(st, previous, added)
        _same(st.solve_layout_after(previous, added), ref)
        outcomes["none" if ref is None else "layout"] += 1
        if ref is not None and len(ref[0].keys) <= len(previous.keys):
            outcomes["gone"] += 1
        first_other = next(
            (i for i, kind in enumerate(previous.kinds) if not kind.is_pose), len(previous.kinds)
        )
        poses_first = not any(kind.is_pose for kind in previous.kinds[first_other:])
        if not poses_first or len(set(previous.keys)) != len(previous.keys):
            outcomes["unusual"] += 1
    assert min(outcomes.values()) > 200, outcomes


# --------------------------------------------------------------------------- zero delta


@functools.cache
def _zeros_reference(dim: int) -> np.ndarray:
    out = np.zeros(dim)
    out.setflags(write=False)
    return out


def test_zero_delta_is_the_cached_zeros_for_every_kind() -> None:
    rng = np.random.default_rng(5)
    for _ in range(300):
        n = int(rng.integers(0, 15))
        kinds = tuple(ALL_KINDS[int(i)] for i in rng.integers(0, len(ALL_KINDS), size=n))
        keys = tuple(int(k) for k in rng.choice(1000, size=n, replace=False))
        layout = StateLayout(keys, kinds)
        fast = solver.zero_delta(layout)
        ref = {k: _zeros_reference(kind.dim) for k, kind in zip(keys, kinds, strict=True)}
        assert list(fast) == list(ref)
        for k in ref:
            assert fast[k].dtype == ref[k].dtype and fast[k].shape == ref[k].shape
            assert fast[k].tobytes() == ref[k].tobytes() and not fast[k].flags.writeable
            assert fast[k] is layout_module.zero_vector(ref[k].size)  # one per dimension


# --------------------------------------------------------------------------- prior _flat


def _flat_reference(prior: MarginalPrior) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``MarginalPrior._flat`` as it was built."""
    pose = StateKind.POSE
    codes = np.array([2 * k.dim + (k is pose) for k in prior.kinds], dtype=np.int64)
    pose_offsets, index = flat_index(codes)
    x_lin = (
        np.concatenate([np.asarray(prior.expansion_point[k], dtype=float) for k in prior.keys])
        if prior.keys
        else np.zeros(0)
    )
    return x_lin, pose_offsets, index


def _state_value(rng: np.random.Generator, width: int, style: str) -> Any:
    x = rng.normal(scale=10.0, size=width)
    if style == "float32":
        return x.astype(np.float32)
    if style == "int":
        return np.round(x).astype(np.int64)
    if style == "bool":
        return x > 0
    if style == "list":
        return [float(v) for v in x]
    if style == "big":
        return np.array([2**53 + 1] * width, dtype=np.int64)
    return x


@pytest.mark.parametrize("style", ["float64", "mixed"])
def test_prior_flat_is_the_replaced_build(style: str) -> None:
    rng = np.random.default_rng(9 if style == "mixed" else 3)
    styles = ["float64", "float32", "int", "bool", "list", "big"]
    for trial in range(400):
        n = int(rng.integers(0, 12))
        kinds = tuple(ALL_KINDS[int(i)] for i in rng.integers(0, len(ALL_KINDS), size=n))
        if trial % 3 == 0:  # the planar window's kinds, whose sequences repeat
            kinds = tuple(POSE if rng.random() < 0.6 else POINT for _ in range(n))
        keys = tuple(int(k) for k in rng.choice(10_000, size=n, replace=False))
        point = {}
        for k, kind in zip(keys, kinds, strict=True):
            pick = styles[int(rng.integers(0, len(styles)))] if style == "mixed" else "float64"
            point[k] = _state_value(rng, kind.width, pick)
        dim = sum(k.dim for k in kinds)
        prior = MarginalPrior(
            keys=keys, kinds=kinds, information=np.eye(dim), gradient=np.zeros(dim),
            expansion_point=point, prior_estimates={},
        )  # fmt: skip
        got, ref = prior._flat, _flat_reference(prior)
        for a, b in zip(got, ref, strict=True):
            assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()
        assert not got[1].flags.writeable and not got[2].flags.writeable  # shared


def test_flat_cache_is_per_kind_sequence_and_bounded(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(marginal_prior, "_FLAT_CACHE", {})
    monkeypatch.setattr(marginal_prior, "_FLAT_CACHE_SIZE", 3)
    a = marginal_prior._flat_index_of((POSE, POINT))
    assert marginal_prior._flat_index_of([POSE, POINT]) is a  # a list: the same sequence
    for kinds in ((POSE,), (POINT,), (POINT, POSE)):
        marginal_prior._flat_index_of(kinds)
    assert len(marginal_prior._FLAT_CACHE) <= 3
    b = marginal_prior._flat_index_of((POSE, POINT))
    assert b is not a and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))


# --------------------------------------------------------------------------- gather_rows


def test_gather_rows_is_the_stack_for_every_kind() -> None:
    rng = np.random.default_rng(13)
    for _ in range(300):
        n = int(rng.integers(1, 12))
        kinds = tuple(ALL_KINDS[int(i)] for i in rng.integers(0, len(ALL_KINDS), size=n))
        if rng.random() < 0.5:
            kinds = tuple(POSE if rng.random() < 0.6 else POINT for _ in range(n))
        keys = tuple(range(100, 100 + n))
        source = StateLayout(keys[::-1], kinds[::-1])
        states = {k: rng.normal(size=kind.width) for k, kind in zip(keys, kinds, strict=True)}
        x = source.stack(states) + 0.0
        x[x == 0.0] = np.nan  # the padding of the source: never read into a state's entries
        for i, kind in enumerate(source.kinds):
            x[i, : kind.width] = states[source.keys[i]]
        target = StateLayout(keys, kinds)
        rows = target.rows_in(source)
        assert rows is not None
        got = target.gather_rows(rows, x)
        ref = target.stack(source.unstack(x))
        assert got.dtype == ref.dtype and got.shape == ref.shape
        assert got.tobytes() == ref.tobytes()


# --------------------------------------------------------------------------- whole runs


def _skip_run_digest(policy: str, map_size: int | None) -> tuple[str, int]:
    """Per-step fingerprint of a run with ``skip_solve_for_odometry`` (estimates, prior,
    error, delta, every result field) and how many solves it skipped."""
    stream = sparse_stream(75)
    sm = make_smoother(policy, skip_solve_for_odometry=True, map_size=map_size)
    h = hashlib.sha256()
    skipped: list[bool] = []

    def step(_k: int, result: Any) -> None:
        hash_window_step(h, sm, result)
        for key in sorted(sm.state.delta):
            h.update(np.int64(key).tobytes())
            h.update(sm.state.delta[key].tobytes())
            h.update(repr((sm.state.delta[key].dtype, sm.state.delta[key].shape)).encode())
        h.update(repr(dataclasses.astuple(result)).encode())
        skipped.append(result.solve_skipped)

    Driver(stream, sm).run(callback=step)
    return h.hexdigest(), sum(skipped)


def _replaced_paths(monkeypatch: pytest.MonkeyPatch) -> None:
    """The code these read-offs replace, patched in."""
    monkeypatch.setattr(state.WindowState, "solve_layout_after", after_reference)

    def zeros(layout: StateLayout) -> dict[int, np.ndarray]:
        pairs = zip(layout.keys, layout.kinds, strict=True)
        return {k: _zeros_reference(kind.dim) for k, kind in pairs}

    monkeypatch.setattr(solver, "zero_delta", zeros)
    flat = derived(_flat_reference)
    flat.name = "_flat"  # kept under the attribute's name, as the class's own
    monkeypatch.setattr(MarginalPrior, "_flat", flat)
    monkeypatch.setattr(
        StateLayout, "gather_rows", lambda self, rows, x: _gather_reference(self, rows, x)
    )


def _gather_reference(target: StateLayout, rows: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``gather_rows`` as it was (the rows per width from the layout's keys per width)."""
    width = target.width
    if x.shape[1] < width:
        out = np.zeros((len(target.keys), width))
        for w, mine, _ in target._by_width:
            out[mine, :w] = x[rows[mine], :w]
        return out
    out = x[rows, :width]
    for w, mine, _ in target._by_width:
        if w < width:
            out[mine, w:] = 0.0
    return out


@pytest.mark.parametrize("map_size", [0, None])
@pytest.mark.parametrize("policy", ["std", "pl", "oc", "inv"])
def test_skip_runs_equal_the_replaced_code_bitwise(
    policy: str, map_size: int | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    fast, skipped = _skip_run_digest(policy, map_size)
    with monkeypatch.context() as m:
        _replaced_paths(m)
        ref, skipped_ref = _skip_run_digest(policy, map_size)
    assert skipped == skipped_ref and skipped > 20
    assert fast == ref
