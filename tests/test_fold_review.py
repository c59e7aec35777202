"""The fold's caches, flags and shortcuts (merge of branch foldodo) against the code they replaced.

An adversarial review: every shortcut of the merge is switched back to the replaced code at
once (:func:`_replaced_code`: ``leaving_states``' full scans, the leaving mask by the key
index, ``fold`` eliminating the map again for its chain, ``MappedPrior.estimates_in_order``
always False, ``StateLayout.nodes`` flattening every input, numpy's Schur terms, the map's gain
by numpy and ``gain_rows``, the mapped prior terms gathered by numpy, ``functools.
cached_property`` for ``derived``) and the same run is made with and without them; after
every update both smoothers must agree bit for bit (estimates, the priors' arrays and map
conditional, every field of the update's result). The runs are the states where a cache or a
shortcut could go stale: a map budget that evicts, held-out landmarks, re-activated map
landmarks, several poses leaving in one step (a lag, a lag shortened mid-run), landmarks
leaving by a budget together with poses, GTSAM's ``factorsToRemove``, the odometry shortcut,
a carried lambda, ``inv``, 3D values through GTSAM's factors, timed states that are neither
poses nor landmarks. Updates that are rejected (at admission, and after the fold, injected)
and rolled back, and checkpoints (and deep copies) taken mid-run, continue bit for bit as the
run that never saw them. ``StateLayout.nodes`` on strided, read-only and uint64 Symbol keys.

In the merged code's runs ``estimates_in_order`` is checked to imply the order on every prior
that ``fold_map`` makes or a checkpoint restores. Planted bugs, each caught: the landmark scan
skipped when a pose leaves too, a one-ulp error in the map's gain, the flag set over reversed
estimates on restore, a rollback that keeps the rejected fold's prior, a ``nodes`` fast path
that ignores strides.
"""

from __future__ import annotations

import copy
import dataclasses
import functools
import hashlib
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import gtsam
import numpy as np
import pytest
from _streams import Driver, make_smoother, small_stream
from test_fold_scans import _run_with_held_out
from test_fold_step_scans import (
    _leaving_rows_reference,
    _leaving_states_reference,
    _nodes_reference,
)

from swf_gtsam import SlidingWindowSmoother
from swf_gtsam.derived import derived
from swf_gtsam.errors import NonFiniteError, UnknownKeyError
from swf_gtsam.factors import OdometryFactor
from swf_gtsam.factors.base import StateKind
from swf_gtsam.simulation.pose3 import pose3_stream
from swf_gtsam.window import fold_kernels as fk
from swf_gtsam.window import map_conditional, marginal_prior, marginalization
from swf_gtsam.window import smoother as smoother_module
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.map_conditional import MapCovariance, MappedPrior, WindowPrior
from swf_gtsam.window.marginal_prior import MarginalPrior
from swf_gtsam.window.prior_kernels import add_prior_terms_delta

# ------------------------------------------------------------------------------ the replaced code


def _old_schur_terms(
    H: np.ndarray, g: np.ndarray, n_m: int, X: np.ndarray, v: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The replaced lines of ``schur_complement_leading``."""
    return fk.symmetrized_difference(H, n_m, X), g[n_m:] - v


def _old_gain_update(
    G_all: np.ndarray, n_m: int, M: np.ndarray, gain: np.ndarray, v: np.ndarray, w: np.ndarray
) -> np.ndarray:
    """The replaced lines of ``fold_map`` (``h = gain[:, -1] + G delta``, ``h - G_m s``)."""
    h = gain[:, -1] + v
    h = h - w
    return fk.gain_rows(G_all, n_m, M, h)


def _old_add_prior_terms_mapped(
    H: np.ndarray,
    g: np.ndarray,
    column_map: np.ndarray,
    source_cols: np.ndarray,
    *rest: Any,
) -> tuple[bool, float, np.ndarray, np.ndarray]:
    """The replaced lines of ``add_to_mapped_delta``: numpy's gather and ``min()`` first."""
    mapped = column_map[source_cols]
    if mapped.min() < 0:
        return False, 0.0, mapped, np.zeros(0)
    cost, delta = add_prior_terms_delta(H, g, mapped, *rest)
    return True, cost, mapped, delta


_DERIVED_OWNERS = (StateLayout, MarginalPrior, MappedPrior, WindowPrior, MapCovariance)


def _counted(name: str, fn: Callable[..., Any], calls: dict[str, int]) -> Callable[..., Any]:
    def counted(*args: Any, **kwargs: Any) -> Any:
        calls[name] = calls.get(name, 0) + 1
        return fn(*args, **kwargs)

    return counted


@contextmanager
def _replaced_code(calls: dict[str, int] | None = None) -> Iterator[None]:
    """Every shortcut of the merge switched back to the code it replaced (``calls``: how often
    each replaced piece ran)."""
    calls = {} if calls is None else calls
    mp = pytest.MonkeyPatch()
    plain_fold = marginalization.fold
    plain_init = MappedPrior.__init__

    def leaving_states(config: Any, st: Any, layout: Any = None) -> Any:
        return _leaving_states_reference(config, st)

    def fold(*args: Any, **kwargs: Any) -> Any:
        if kwargs.pop("chain", None) is not None:  # fold eliminates again: st.solve_prior()
            calls["chain"] = calls.get("chain", 0) + 1
        return plain_fold(*args, **kwargs)

    def init(self: MappedPrior, *args: Any, estimates_in_order: bool = False, **kw: Any) -> None:
        calls["flag"] = calls.get("flag", 0) + estimates_in_order
        plain_init(self, *args, estimates_in_order=False, **kw)

    try:
        mp.setattr(marginalization, "leaving_states", _counted("leaving", leaving_states, calls))
        mp.setattr(
            marginalization, "_leaving_rows", _counted("rows", _leaving_rows_reference, calls)
        )
        mp.setattr(marginalization, "fold", fold)
        mp.setattr(MappedPrior, "__init__", init)
        mp.setattr(StateLayout, "nodes", _counted("nodes", _nodes_reference, calls))
        mp.setattr(marginal_prior, "schur_terms", _counted("schur", _old_schur_terms, calls))
        mp.setattr(map_conditional, "gain_update", _counted("gain", _old_gain_update, calls))
        mp.setattr(
            marginal_prior,
            "add_prior_terms_mapped",
            _counted("mapped", _old_add_prior_terms_mapped, calls),
        )
        for owner in _DERIVED_OWNERS:
            for name, value in list(vars(owner).items()):
                if isinstance(value, derived):
                    cached = functools.cached_property(value.func)
                    cached.__set_name__(owner, name)
                    mp.setattr(owner, name, cached)
        yield
    finally:
        mp.undo()


@contextmanager
def _order_checked(seen: list[str]) -> Iterator[None]:
    """``estimates_in_order`` checked to imply the order on every ``MappedPrior`` made."""
    mp = pytest.MonkeyPatch()
    plain_init = MappedPrior.__init__

    def init(self: MappedPrior, *args: Any, **kw: Any) -> None:
        plain_init(self, *args, **kw)
        if self.estimates_in_order:
            assert tuple(self.map_estimates) == self.map_keys
            seen.append("flagged")
        else:
            seen.append("unflagged")

    try:
        mp.setattr(MappedPrior, "__init__", init)
        yield
    finally:
        mp.undo()


# ------------------------------------------------------------------------------ the fingerprints


def _bits(x: Any) -> bytes:
    return np.ascontiguousarray(np.asarray(x, dtype=np.float64)).tobytes()


def _prior_bits(h: Any, prior: MarginalPrior | None) -> None:
    """The prior's own arrays (a mapped prior: its window's and its map conditional's)."""
    if prior is None:
        h.update(b"none")
        return
    if isinstance(prior, MappedPrior):
        h.update(repr(prior.map_keys).encode())
        h.update(_bits(prior.map_point) + _bits(prior.gain) + _bits(prior.covariance.matrix))
        h.update(b"".join(_bits(prior.map_estimates[k]) for k in prior.map_keys))
        prior = prior.window
    h.update(repr((type(prior).__name__, prior.keys, prior.kinds)).encode())
    h.update(_bits(prior.information) + _bits(prior.gradient) + _bits(prior.constant))
    for part in (prior.expansion_point, prior.prior_estimates):
        h.update(b"".join(np.int64(k).tobytes() + _bits(part[k]) for k in prior.keys))


def _fingerprint(sm: SlidingWindowSmoother, result: Any) -> str:
    """The bytes of everything the next update starts from, and of the update's result."""
    h = hashlib.sha256()
    st = sm.state
    for key in sorted(st.estimate):
        h.update(np.int64(key).tobytes() + _bits(st.estimate[key]))
    h.update(repr((sorted(st.map_keys), sorted(st.held_out))).encode())
    _prior_bits(h, st.prior)
    _prior_bits(h, st.prior_free)
    fields = dataclasses.asdict(result)
    fields["error"] = _bits(fields["error"])
    fields["reactivated_prior_offsets"] = {
        k: _bits(v) for k, v in fields["reactivated_prior_offsets"].items()
    }
    h.update(repr(sorted(fields.items())).encode())
    return h.hexdigest()


class _Recorder:
    """A smoother whose ``update`` records a fingerprint after every update that applies."""

    def __init__(self, sm: SlidingWindowSmoother) -> None:
        self.sm = sm
        self.prints: list[str] = []
        self.results: list[Any] = []
        self.removed = 0  # factors removed by ``factorsToRemove`` alone
        plain = sm.update

        def update(*args: Any, **kwargs: Any) -> Any:
            result = plain(*args, **kwargs)
            self.prints.append(_fingerprint(sm, result))
            self.results.append(result)
            return result

        sm.update = update  # type: ignore[method-assign]


# ------------------------------------------------------------------------------ the runs


def _planar(
    policy: str,
    n_steps: int,
    seed: int = 3,
    held_out: bool = False,
    stream: dict[str, Any] | None = None,
    **kw: Any,
) -> Any:
    def run() -> _Recorder:
        rec = _Recorder(make_smoother(policy, **kw))
        if held_out:
            _run_with_held_out(rec.sm, n_steps)
        else:
            Driver(small_stream(n_steps, seed=seed, **(stream or {})), rec.sm).run()
        return rec

    return run


def _lag_shortened(policy: str, **kw: Any) -> Callable[[], _Recorder]:
    """A count-free window by time (lag 12 s, a pose a second), shortened to 4 s at step 40:
    eight poses leave in that step, then one per step (the front end's landmarks enter with
    the observations of the last 4 poses only, all still in the window)."""

    def run() -> _Recorder:
        rec = _Recorder(make_smoother(policy, max_poses=None, lag=12.0, **kw))

        def shorten(k: int, _result: Any) -> None:
            if k == 40:
                rec.sm.setSmootherLag(4.0)

        Driver(small_stream(70, seed=2), rec.sm, window=4).run(callback=shorten)
        return rec

    return run


def _removing(policy: str, **kw: Any) -> Callable[[], _Recorder]:
    """GTSAM's ``factorsToRemove``: every 5th step an update that only removes the oldest
    measurement factor (the groups, kept rows and what leaves change under the fold)."""

    def run() -> _Recorder:
        rec = _Recorder(make_smoother(policy, **kw))

        def remove(k: int, _result: Any) -> None:
            if k % 5 == 2:
                st = rec.sm.state
                slots = [s for s, f in st.factors.items() if len(f.keys) == 2 and any(
                    st.kinds[key].is_landmark for key in f.keys)]  # fmt: skip
                if slots:
                    result = rec.sm.update(factorsToRemove=[min(slots)])
                    assert min(slots) in result.deleted_factor_indices
                    rec.removed += 1

        Driver(small_stream(80, seed=3), rec.sm).run(callback=remove)
        return rec

    return run


def _pose3(policy: str) -> Callable[[], _Recorder]:
    """Pose3 / Point3 through GTSAM's factors; landmarks leave by time together with poses."""

    def run() -> _Recorder:
        data = pose3_stream(30, seed=1, n_landmarks=8, landmark_lag=2.0)
        rec = _Recorder(
            SlidingWindowSmoother(3.5, gtsam.LevenbergMarquardtParams(), linearization=policy)
        )
        for step in data.steps:
            rec.sm.update(step.graph, step.values, step.timestamps)
        return rec

    return run


def _timed_chains() -> _Recorder:
    """Pose2, Rot2 and vector chains with shared timestamps (lag 2.5): poses and states that
    are neither poses nor landmarks leave in the same steps."""
    R, V, P = gtsam.symbol_shorthand.R, gtsam.symbol_shorthand.V, gtsam.symbol_shorthand.X
    iso = gtsam.noiseModel.Isotropic.Sigma
    rng = np.random.default_rng(6)
    rec = _Recorder(
        SlidingWindowSmoother(2.5, gtsam.LevenbergMarquardtParams(), linearization="pl")
    )
    for i in range(9):
        g, v = gtsam.NonlinearFactorGraph(), gtsam.Values()
        if i == 0:
            g.add(gtsam.PriorFactorRot2(R(0), gtsam.Rot2(0.1), iso(1, 0.1)))
            g.add(gtsam.PriorFactorVector(V(0), np.zeros(4), iso(4, 0.1)))
            g.add(gtsam.PriorFactorPose2(P(0), gtsam.Pose2(0, 0, 0), iso(3, 0.1)))
        else:
            g.add(gtsam.BetweenFactorRot2(R(i - 1), R(i), gtsam.Rot2(0.3), iso(1, 0.1)))
            g.add(gtsam.BetweenFactorVector(V(i - 1), V(i), rng.normal(size=4), iso(4, 0.1)))
            g.add(gtsam.BetweenFactorPose2(P(i - 1), P(i), gtsam.Pose2(1.0, 0.1, 0.2), iso(3, 0.1)))
        v.insert(R(i), gtsam.Rot2(0.3 * i + 0.05))
        v.insert(V(i), rng.normal(size=4))
        v.insert(P(i), gtsam.Pose2(float(i), 0.1 * i, 0.2 * i + 0.01))
        stamps = {key: float(i) for key in (R(i), V(i), P(i))}
        rec.sm.update(g, v, stamps)
    return rec


RUNS: dict[str, Callable[[], _Recorder]] = {
    "oc-budget3-held-out": _planar("oc", 90, held_out=True, map_size=3, max_landmarks=4),
    "std-map-reactivated": _planar("std", 200, seed=1, map_size=None),
    "pl-budget2-landmarks3": _planar("pl", 90, map_size=2, max_landmarks=3),
    "inv-map-held-out": _planar("inv", 90, held_out=True, map_size=None),
    "oc-anchor-free-budget4": _planar("oc", 90, map_size=4, anchor_free_prior=True),
    "std-mapless-landmarks3": _planar("std", 90, map_size=0, max_landmarks=3),
    "oc-lag-shortened-map": _lag_shortened("oc", map_size=None),
    "std-lag-shortened-budget3": _lag_shortened("std", map_size=3),
    # the odometry shortcut (kept rows, solves skipped) with a budget; lambda carried over
    "oc-shortcut-budget3": _planar(
        "oc",
        120,
        seed=1,
        stream={"field_of_view_deg": 180.0},
        map_size=3,
        skip_solve_for_odometry=True,
    ),
    "pl-carry-lambda-map": _planar("pl", 90, map_size=None, carry_lambda=True),
    "oc-removals-budget3": _removing("oc", map_size=3),
    "std-removals-map": _removing("std", map_size=None),
    "pose3-std": _pose3("std"),
    "pose3-pl": _pose3("pl"),
    "timed-chains-pl": _timed_chains,
}


#: the runs whose folds carry the map as a conditional (inv folds the full prior)
CONDITIONAL_MAP_RUNS = {
    "oc-budget3-held-out", "std-map-reactivated", "pl-budget2-landmarks3",
    "oc-anchor-free-budget4", "oc-lag-shortened-map", "std-lag-shortened-budget3",
    "oc-shortcut-budget3", "pl-carry-lambda-map", "oc-removals-budget3", "std-removals-map",
}  # fmt: skip


def _both(
    run: Callable[[], _Recorder],
) -> tuple[_Recorder, _Recorder, list[str], dict[str, int]]:
    seen: list[str] = []
    with _order_checked(seen):
        merged = run()
    calls: dict[str, int] = {}
    with _replaced_code(calls):
        replaced = run()
    return merged, replaced, seen, calls


def _first_difference(a: list[str], b: list[str]) -> int | None:
    for i, (x, y) in enumerate(zip(a, b, strict=False)):
        if x != y:
            return i
    return None if len(a) == len(b) else min(len(a), len(b))


@pytest.mark.parametrize("name", list(RUNS))
def test_the_merged_code_equals_the_replaced_code_bitwise(name: str) -> None:
    merged, replaced, seen, calls = _both(RUNS[name])
    assert len(merged.prints) >= 9
    # the replaced code ran (the reference is not the merged code again)
    assert calls["leaving"] >= 9 and calls["rows"] >= 1 and calls["schur"] >= 1
    assert _first_difference(merged.prints, replaced.prints) is None
    results = merged.results
    # each run exercises what it is about
    gone = [len(r.marginalized_keys) for r in results]
    assert max(gone) >= 1
    if name in CONDITIONAL_MAP_RUNS:
        assert "flagged" in seen
        assert min(calls.get(k, 0) for k in ("chain", "flag", "gain", "mapped")) >= 5, calls
    if "budget" in name:
        assert len(merged.sm.state.map_keys) <= int(name.split("budget")[1][0])
    if name == "std-map-reactivated":
        assert sum(len(r.reactivated_keys) for r in results) > 0
    if "lag-shortened" in name:
        assert max(gone) >= 8  # the step the lag was shortened in
    if "removals" in name:
        assert merged.removed >= 10
    if "shortcut" in name:
        assert any(r.solve_skipped for r in results)
    if name.startswith(("pose3", "timed")):
        assert max(gone) >= 2


# ------------------------------------------------------------------------------ rejected updates


def _rejecting_run(
    policy: str, fail_at: set[int], late: bool, stream: dict[str, Any] | None = None, **kw: Any
) -> _Recorder:
    """A map run in which the updates of the steps ``fail_at`` are first rejected: at admission
    (an odometry factor on unknown keys) or, ``late``, after the fold (the divergence guard
    after marginalization raises, injected); then the same inputs are applied."""
    rec = _Recorder(make_smoother(policy, **kw))
    driver = Driver(small_stream(90, **(stream or {"seed": 3})), rec.sm)
    plain_check = smoother_module.check_finite_state
    failing = [False]
    folds = [0]

    def check(st: Any, when: str, **kwargs: Any) -> None:
        plain_check(st, when, **kwargs)
        if when == "after marginalization" and failing[0]:
            folds[0] += 1
            raise NonFiniteError("injected after the fold")

    mp = pytest.MonkeyPatch()
    mp.setattr(smoother_module, "check_finite_state", check)
    try:
        for step in driver.stream.steps:
            factors, values, stamps = driver.inputs(step)
            if step.index in fail_at:
                if late:
                    failing[0] = True
                    with pytest.raises(NonFiniteError, match="injected"):
                        rec.sm.update(factors, values, stamps)
                    failing[0] = False
                else:
                    unknown = int(gtsam.symbol("x", 10_000))
                    with pytest.raises(UnknownKeyError):
                        rec.sm.update(
                            [
                                *factors,
                                OdometryFactor(unknown, unknown + 1, [1.0, 0, 0], [0.1] * 3),
                            ],
                            values,
                            stamps,
                        )
            result = rec.sm.update(factors, values, stamps)
            for key in result.marginalized_keys + result.dropped_keys:
                sym = gtsam.Symbol(key)
                if chr(sym.chr()) == "l" and int(sym.index()) in driver.front_end.active_landmarks:
                    driver.front_end.landmark_marginalized(int(sym.index()))
            driver.k += 1
    finally:
        mp.undo()
    if late:
        assert folds[0] == len(fail_at)
    return rec


FAIL_AT = set(range(25, 90, 6))


@pytest.mark.parametrize("late", [False, True], ids=["at-admission", "after-the-fold"])
@pytest.mark.parametrize(
    ("policy", "kw"),
    [("oc", {"map_size": 3}), ("std", {"map_size": None}), ("inv", {"map_size": None})],
)
def test_a_rejected_update_leaves_no_stale_fold_cache(policy: str, kw: dict, late: bool) -> None:
    """After every rejected update the smoother goes on as one that never saw it, bit for bit."""
    rejected = _rejecting_run(policy, FAIL_AT, late, **kw)
    plain = _rejecting_run(policy, set(), late, **kw)
    assert len(rejected.prints) == len(plain.prints) == 90
    assert _first_difference(rejected.prints, plain.prints) is None
    assert rejected.sm.state.map_keys


@pytest.mark.parametrize(
    ("stream", "kw"),
    [
        ({"seed": 1, "field_of_view_deg": 180.0}, {"skip_solve_for_odometry": True}),
        ({"seed": 3}, {"carry_lambda": True}),
    ],
    ids=["odometry-shortcut", "carry-lambda"],
)
def test_a_rejected_update_leaves_the_shortcut_and_the_lambda_as_before(
    stream: dict, kw: dict
) -> None:
    """README: a rejected update "leaves the smoother exactly as before", the last solve's
    record included, which the options ``skip_solve_for_odometry`` and ``carry_lambda`` read.
    With the record cleared on a rejection (as before the fix) the updates after one rejected
    at admission (an odometry factor on unknown keys) differed from the run that never saw it:
    the shortcut's run from the first rejection at update 25 (37 solves skipped instead of 43),
    the carried lambda's at update 85."""
    rejected = _rejecting_run("oc", FAIL_AT, False, stream, map_size=3, **kw)
    plain = _rejecting_run("oc", set(), False, stream, map_size=3, **kw)
    assert _first_difference(rejected.prints, plain.prints) is None


# ------------------------------------------------------------------------------ checkpoints


@pytest.mark.parametrize("at", [30, 55])
@pytest.mark.parametrize(
    ("policy", "kw"),
    [("oc", {"map_size": 3}), ("oc", {"map_size": None}), ("std", {"map_size": 2})],
    ids=["oc-budget3", "oc-map", "std-budget2"],
)
def test_a_restored_smoother_continues_bitwise_with_the_flag(
    policy: str, kw: dict, at: int, tmp_path: Path
) -> None:
    """Saved mid-run (a budget that evicts) and loaded, and deep-copied: the restored prior's
    flag is False (its estimates are compared), later folds' flags imply the order; the
    restored and the copied smoother agree bit for bit with the original on every update."""
    a = Driver(small_stream(90, seed=3), make_smoother(policy, max_landmarks=4, **kw))
    a.run(at)
    path = a.smoother.save(tmp_path / "k.npz")
    others = []
    for load in (True, False):
        b = copy.copy(a)
        b.front_end = copy.deepcopy(a.front_end)
        b.results = []
        b.smoother = SlidingWindowSmoother.load(path) if load else copy.deepcopy(a.smoother)
        others.append(b)
    restored = others[0].smoother.state.prior
    assert isinstance(restored, MappedPrior) and not restored.estimates_in_order
    assert restored.map_keys == a.smoother.state.prior.map_keys
    seen: list[str] = []
    evicted = 0
    with _order_checked(seen):
        for _ in range(90 - at):
            before = set(a.smoother.state.map_keys)
            a.run(1)
            ra = a.results[-1]
            want = _fingerprint(a.smoother, ra)
            for b in others:
                b.run(1)
                assert _fingerprint(b.smoother, b.results[-1]) == want, a.k
            evicted += len(before - set(a.smoother.state.map_keys) - set(ra.reactivated_keys))
    assert "flagged" in seen
    if kw["map_size"] is not None:
        assert evicted > 0


# ------------------------------------------------------------------------------ nodes' inputs


def _check_nodes(nodes: Callable[[StateLayout, np.ndarray], np.ndarray]) -> None:
    keys = tuple(int(gtsam.symbol(c, i)) for c in "xl" for i in (0, 3, 7, 2**20))
    lay = StateLayout(keys, tuple(StateKind.POSE for _ in keys))
    base = np.array(keys * 2, dtype=np.int64)
    readonly = base.copy()
    readonly.flags.writeable = False
    symbols = np.array([gtsam.symbol("l", 7), gtsam.symbol("x", 0)], dtype=np.uint64)
    for asked in (base[::3], readonly, symbols, base[::-1], base.reshape(2, -1).T[0]):
        got, want = nodes(lay, asked), _nodes_reference(lay, asked)
        assert got.dtype == want.dtype and got.shape == want.shape
        assert got.tobytes() == want.tobytes()
        assert [lay.keys[i] for i in got.reshape(-1)] == [int(k) for k in asked.reshape(-1)]


def test_nodes_of_strided_readonly_and_symbol_keys_equal_the_replaced_code() -> None:
    """Int64 views with strides (also negative), read-only arrays and uint64 Symbol keys."""
    _check_nodes(StateLayout.nodes)


def test_the_nodes_check_catches_a_planted_stride_bug() -> None:
    """A fast path that reads a view's buffer as if it were contiguous fails the check."""

    def planted(lay: StateLayout, keys: np.ndarray) -> np.ndarray:
        if keys.ndim == 1 and keys.dtype == np.int64 and keys.base is not None:
            flat = np.asarray(keys.base).reshape(-1)[: keys.size]
            return StateLayout.nodes(lay, np.ascontiguousarray(flat))
        return StateLayout.nodes(lay, keys)

    with pytest.raises(AssertionError):
        _check_nodes(planted)


# ------------------------------------------------------------------------------ planted bugs


def test_a_planted_landmark_scan_skipped_when_poses_leave_is_caught() -> None:
    """Landmarks a budget sends away in a step where a pose leaves too are lost (the scan
    skipped whenever a pose leaves): the comparison fails."""
    plain = marginalization.leaving_states

    def planted(config: Any, st: Any, layout: Any = None) -> Any:
        poses, points = plain(config, st, layout)
        if poses:
            points = [k for k in points if k in st.held_out]
        return poses, points

    run = RUNS["pl-budget2-landmarks3"]
    with _replaced_code():
        replaced = run()
    mp = pytest.MonkeyPatch()
    mp.setattr(marginalization, "leaving_states", planted)
    try:
        merged = run()
    finally:
        mp.undo()
    assert _first_difference(merged.prints, replaced.prints) is not None


def test_a_planted_gain_error_of_one_ulp_is_caught() -> None:
    def planted(*args: Any) -> np.ndarray:
        out = fk.gain_update(*args)
        if out.size:
            out[0, -1] = np.nextafter(out[0, -1], np.inf)
        return out

    run = RUNS["oc-budget3-held-out"]
    with _replaced_code():
        replaced = run()
    mp = pytest.MonkeyPatch()
    mp.setattr(map_conditional, "gain_update", planted)
    try:
        merged = run()
    finally:
        mp.undo()
    assert _first_difference(merged.prints, replaced.prints) is not None


def test_a_planted_wrong_flag_on_restore_is_caught(tmp_path: Path) -> None:
    """A checkpoint restored with the flag set over reversed estimates: the order check fails."""
    a = Driver(small_stream(60, seed=3), make_smoother("oc", max_landmarks=4, map_size=None))
    a.run(40)
    path = a.smoother.save(tmp_path / "k.npz")
    plain = map_conditional.from_checkpoint_arrays

    def planted(*args: Any) -> MappedPrior:
        p = plain(*args)
        return MappedPrior(
            p.window, p.map_keys, p.map_point, p.gain, p.covariance,
            dict(reversed(list(p.map_estimates.items()))), estimates_in_order=True,
        )  # fmt: skip

    mp = pytest.MonkeyPatch()
    mp.setattr(map_conditional, "from_checkpoint_arrays", planted)
    from swf_gtsam.window import checkpoint

    mp.setattr(checkpoint, "from_checkpoint_arrays", planted)
    try:
        with pytest.raises(AssertionError), _order_checked([]):
            SlidingWindowSmoother.load(path)
    finally:
        mp.undo()


def test_a_planted_stale_rollback_is_caught() -> None:
    """A rejected update whose fold's new prior is kept (the rollback planted to keep it): the
    run differs from the one that never saw the rejection."""
    plain_abort = SlidingWindowSmoother._abort

    def planted(self: SlidingWindowSmoother, saved: Any, last_solve: Any) -> None:
        folded = self._state.prior
        plain_abort(self, saved, last_solve)
        saved.prior = folded

    mp = pytest.MonkeyPatch()
    mp.setattr(SlidingWindowSmoother, "_abort", planted)
    try:
        rejected = _rejecting_run("oc", {40}, True, map_size=3)
    finally:
        mp.undo()
    plain = _rejecting_run("oc", set(), True, map_size=3)
    assert _first_difference(rejected.prints, plain.prints) is not None
