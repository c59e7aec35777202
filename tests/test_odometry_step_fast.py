"""The odometry-only step's fast paths (issue 22) against the computations they replace.

``skip_solve_for_odometry``'s step composes the new pose (:func:`composed_pose`), writes a zero
``delta`` (:func:`~swf_gtsam.window.solver.zero_delta`) and checks only what it wrote
(:func:`check_finite_state` with ``keys``). Each is compared with its reference bit for bit,
alone and in whole runs (the reference functions patched in), and the divergence guard still
names a non-finite new pose and leaves the smoother as it was.
"""

from __future__ import annotations

import dataclasses
import hashlib
from typing import Any

import numpy as np
import pytest
from _streams import Driver, hash_window_step, make_smoother, small_stream

from swf_gtsam.errors import SolverError
from swf_gtsam.factors import OdometryFactor
from swf_gtsam.factors.base import StateKind
from swf_gtsam.geometry import rotation, wrap_angle
from swf_gtsam.stream import Stream
from swf_gtsam.window import odometry_shortcut, smoother, solver, state
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.odometry_shortcut import composed_pose

POLICIES = ("std", "pl", "oc", "inv")


def sparse_stream(n_steps: int = 90, seed: int = 3) -> Stream:
    """The paper's simulation with the observations of two steps in three removed."""
    stream = small_stream(n_steps, seed=seed)
    steps = tuple(
        s if s.index % 3 == 0 else dataclasses.replace(s, observations=()) for s in stream.steps
    )
    return dataclasses.replace(stream, steps=steps)


# --------------------------------------------------------------------------- composed pose


def composed_pose_reference(pose_from: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``composed_pose`` by the package's ``rotation`` and ``wrap_angle`` (the definition)."""
    p = np.asarray(pose_from, dtype=float)
    u = np.asarray(u, dtype=float)
    out = np.empty(3)
    out[:2] = p[:2] + rotation(p[2]) @ u[:2]
    out[2] = wrap_angle(p[2] + u[2])
    return out


def _edge_angles() -> list[float]:
    pi = np.pi
    return [
        0.0, -0.0, pi, -pi, np.nextafter(pi, 0.0), np.nextafter(-pi, -4.0),
        np.nextafter(pi, 4.0), np.nextafter(-pi, 0.0), 3 * pi, -3 * pi, 2 * pi, 1e-300, -1e-17,
        7.5, -7.5, 1e6,
    ]  # fmt: skip


def test_composed_pose_is_the_reference_bitwise() -> None:
    """Random poses and odometry, and headings at the wrap's edges (``+-pi``, an ulp off,
    multiples of ``pi``, signed zeros): every entry has the reference's bytes."""
    rng = np.random.default_rng(7)
    edges = _edge_angles()
    cases = []
    for _ in range(20000):
        p = np.array([*rng.normal(scale=50.0, size=2), rng.uniform(-4.0, 4.0)])
        u = np.array([*rng.normal(scale=1.0, size=2), rng.normal(scale=0.5)])
        cases.append((p, u))
    for a in edges:
        for b in edges:
            cases.append((np.array([1.5, -2.0, a]), np.array([0.3, 0.1, b])))
    for p, u in cases:
        assert composed_pose(p, u).tobytes() == composed_pose_reference(p, u).tobytes(), (p, u)
    # the wrap's convention is kept: +pi comes back as -pi
    assert composed_pose(np.array([0.0, 0.0, np.pi]), np.zeros(3))[2] == -np.pi


# --------------------------------------------------------------------------- zero delta


def test_zero_delta_is_the_split_of_zeros() -> None:
    kinds = (StateKind.POSE, StateKind.POSE, StateKind.POINT, StateKind.POINT, StateKind.POSE)
    layout = StateLayout((5, 1, 9, 3, 4), kinds)
    fast = solver.zero_delta(layout)
    ref = layout.split(np.zeros(layout.size))
    assert list(fast) == list(ref)
    for k in ref:
        assert fast[k].dtype == ref[k].dtype and fast[k].shape == ref[k].shape
        assert fast[k].tobytes() == ref[k].tobytes()
        assert not fast[k].flags.writeable  # shared: a write would change every state's


# --------------------------------------------------------------------------- finite check


def test_check_finite_state_keys_names_the_bad_key() -> None:
    st = state.WindowState()
    st.estimate = {1: np.array([0.0, 1.0, 2.0]), 2: np.array([np.nan, 0.0]), 3: np.zeros(3)}
    with pytest.raises(SolverError, match="estimate of key .* not finite after x"):
        state.check_finite_state(st, "after x")
    with pytest.raises(SolverError, match="not finite after x") as info:
        state.check_finite_state(st, "after x", keys=(3, 2), priors=False)
    with pytest.raises(SolverError) as full:
        state.check_finite_state(st, "after x")
    assert str(info.value) == str(full.value)
    state.check_finite_state(st, "after x", keys=(1, 3), priors=False)  # 2 not asked


def test_non_finite_composed_pose_raises_and_rolls_back(monkeypatch: pytest.MonkeyPatch) -> None:
    """A skipped step whose composed pose is not finite (planted: the composition returns a
    NaN) raises the guard's named error for the new pose and leaves the smoother as it was."""
    stream = sparse_stream(30)
    sm = make_smoother("oc", skip_solve_for_odometry=True)
    driver = Driver(stream, sm)
    steps = iter(stream.steps)
    for step in steps:
        factors, values, stamps = driver.inputs(step)
        driver.results.append(sm.update(factors, values, stamps))
        if driver.results[-1].solve_skipped:
            break
    for step in steps:  # the next odometry-only step after a converged solve
        factors, values, stamps = driver.inputs(step)
        if len(factors) == 1 and type(factors[0]) is OdometryFactor:
            break
        driver.results.append(sm.update(factors, values, stamps))
    assert driver.results[-1].converged
    before = hashlib.sha256()
    hash_window_step(before, sm, driver.results[-1])
    n_factors, kept = len(sm.state.factors), sm.kept_rows
    (key_new,) = values
    nan_pose = lambda *_: np.array([np.nan, 0.0, 0.0])  # noqa: E731
    with monkeypatch.context() as m:
        m.setattr(odometry_shortcut, "composed_pose", nan_pose)
        named = r"estimate of key x\d+ is not finite after the solve"
        with pytest.raises(SolverError, match=named):
            sm.update(factors, values, stamps)
    after = hashlib.sha256()
    hash_window_step(after, sm, driver.results[-1])
    assert before.digest() == after.digest() and len(sm.state.factors) == n_factors
    assert key_new not in sm.state.kinds and sm.kept_rows is kept is not None
    # the failed update left the last solve's record: the same update without the planted
    # fault is skipped, as it would have been without the failure
    assert sm.update(factors, values, stamps).solve_skipped is True


# --------------------------------------------------------------------------- whole runs


def _run_digest(policy: str, stream: Stream, map_size: int | None) -> tuple[str, int]:
    """Per-step fingerprint (estimates, prior, error, delta, result fields), solves skipped."""
    sm = make_smoother(policy, skip_solve_for_odometry=True, map_size=map_size)
    h = hashlib.sha256()
    skipped = []

    def step(_k: int, result: Any) -> None:
        hash_window_step(h, sm, result)
        for key in sorted(sm.state.delta):
            h.update(np.int64(key).tobytes())
            h.update(sm.state.delta[key].tobytes())
        h.update(repr(dataclasses.astuple(result)).encode())
        skipped.append(result.solve_skipped)

    Driver(stream, sm).run(callback=step)
    return h.hexdigest(), sum(skipped)


def _reference_paths(monkeypatch: pytest.MonkeyPatch) -> None:
    """The computations the fast paths replace."""
    monkeypatch.setattr(odometry_shortcut, "composed_pose", composed_pose_reference)
    monkeypatch.setattr(solver, "zero_delta", lambda layout: layout.split(np.zeros(layout.size)))
    full_check = state.check_finite_state

    def check(st: Any, when: str, *, estimates: bool = True, **_ignored: Any) -> None:
        full_check(st, when, estimates=estimates)

    monkeypatch.setattr(smoother, "check_finite_state", check)
    monkeypatch.setattr(state.WindowState, "solve_layout_after", lambda *_: None)


@pytest.mark.parametrize("map_size", [0, None])
@pytest.mark.parametrize("policy", POLICIES)
def test_skip_runs_equal_the_reference_paths_bitwise(
    policy: str, map_size: int | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    stream = sparse_stream(75)
    fast, skipped = _run_digest(policy, stream, map_size)
    with monkeypatch.context() as m:
        _reference_paths(m)
        ref, skipped_ref = _run_digest(policy, stream, map_size)
    assert skipped == skipped_ref and skipped > 20
    assert fast == ref


@pytest.mark.parametrize("map_size", [0, None])
@pytest.mark.parametrize("policy", ["oc", "inv"])
def test_layout_and_stack_after_are_the_solve_layout_and_stack(
    policy: str, map_size: int | None, monkeypatch: pytest.MonkeyPatch
) -> None:
    """At every skipped step the layout read off the last solve's is the state's solve layout
    (same keys and kinds) and the stacked estimate has the bytes of its stack."""
    layouts: list[Any] = []
    plain_after = state.WindowState.solve_layout_after
    plain_stack = solver._stacked_after

    def after(st: state.WindowState, previous: StateLayout, added: int) -> Any:
        out = plain_after(st, previous, added)
        ref = st.solve_layout()
        assert out is not None
        assert out[0].keys == ref.keys and out[0].kinds == ref.kinds
        layouts.append(st)
        return out

    def stacked(layout: StateLayout, rows: list[int], x: np.ndarray, est: Any, added: Any) -> Any:
        out = plain_stack(layout, rows, x, est, added)
        ref = layout.stack(est)
        assert out.shape == ref.shape and out.tobytes() == ref.tobytes()
        return out

    monkeypatch.setattr(state.WindowState, "solve_layout_after", after)
    monkeypatch.setattr(solver, "_stacked_after", stacked)
    _, skipped = _run_digest(policy, sparse_stream(75), map_size)
    assert len(layouts) == skipped > 20


def test_solve_layout_after_refuses_what_it_cannot_read_off() -> None:
    """An older new pose, a state the earlier layout lacks, a non-pose: None."""
    st = state.WindowState()
    pose, point = StateKind.POSE, StateKind.POINT
    for k, kind in ((1, pose), (2, pose), (10, point), (11, point), (3, pose)):
        st.kinds[k] = kind
        st.estimate[k] = np.zeros(kind.width)
    st.pose_order = {1: (0.0, 1), 2: (1.0, 2), 3: (2.0, 3)}
    previous = StateLayout((1, 2, 10, 11), (pose, pose, point, point))
    layout, rows = st.solve_layout_after(previous, 3)
    assert layout.keys == st.solve_layout().keys == (1, 2, 3, 10, 11) and rows == [0, 1, -1, 2, 3]
    st.pose_order[3] = (0.5, 3)  # older than x2
    assert st.solve_layout().keys == (1, 3, 2, 10, 11)
    assert st.solve_layout_after(previous, 3) is None
    st.pose_order[3] = (2.0, 3)
    st.kinds[12], st.estimate[12] = point, np.zeros(2)  # in the solve, not in previous
    assert st.solve_layout_after(previous, 3) is None
    st.map_keys.add(12)  # a map landmark is not in the solve
    layout, _ = st.solve_layout_after(previous, 3)
    assert layout.keys == st.solve_layout().keys
    assert st.solve_layout_after(previous, 10) is None  # not a pose


# --------------------------------------------------------------------------- group tails


def _tail_reference(mask: np.ndarray) -> tuple[int, int]:
    """What ``extend_groups`` read off a row mask before :func:`mask_tail`."""
    rows = np.flatnonzero(mask)
    n = mask.shape[0]
    if rows.size and int(rows[-1]) == n - 1 and int(rows[0]) == n - rows.size:
        return int(rows.size), n - int(rows.size)
    return int(rows.size), -1


def test_mask_tail_is_the_index_reference() -> None:
    from swf_gtsam.window.groups import mask_tail

    rng = np.random.default_rng(3)
    masks = [np.zeros(0, dtype=bool), np.zeros(4, dtype=bool), np.ones(4, dtype=bool)]
    for n in range(1, 9):
        for s in range(n + 1):
            tail = np.zeros(n, dtype=bool)
            tail[s:] = True
            masks += [tail, ~tail]
    masks += [rng.random(rng.integers(1, 30)) < p for p in (0.2, 0.5, 0.9) for _ in range(300)]
    for mask in masks:
        assert tuple(mask_tail(mask)) == _tail_reference(mask), mask


# --------------------------------------------------------------------------- map entries


@pytest.mark.parametrize("map_size", [None, 4])
@pytest.mark.parametrize("skip", [False, True])
def test_map_entered_keys_are_the_map_difference(map_size: int | None, skip: bool) -> None:
    """``map_entered_keys`` (read off the solve's layout) is, at every step, the map after the
    update less the map before it, ascending (with a budget: landmarks also leave the map)."""
    stream = small_stream(80, seed=2)
    sm = make_smoother("oc", skip_solve_for_odometry=skip, map_size=map_size)
    entered = 0
    before: list[set[int]] = [set()]

    def step(_k: int, result: Any) -> None:
        nonlocal entered
        now = set(sm.state.map_keys)
        assert result.map_entered_keys == tuple(sorted(now - before[0]))
        entered += len(result.map_entered_keys)
        before[0] = now

    Driver(stream, sm).run(callback=step)
    assert entered > 5
