"""The arithmetic floor of our update against ``gtsam.IncrementalFixedLagSmoother``'s step.

Run: ``PYTHONPATH=. python benchmarks/step_floor.py [--data sim,victoria-park] [--steps N]
[--repeats R] [--floor-repeats F] [--iterations 10,1] [--block 1,50] [--out DIR]``.

Issue 22's simulation target (OC's per-step median <= iFLS's) asks whether any bitwise-neutral
work on the update's overhead can get there. This script bounds that from below: the
*arithmetic floor* of an update is the time of its irreducible numerical calls, each timed as
a bare call on the inputs it had in the update, and the rest of the update is Python / numpy
overhead that a bitwise-neutral change could at best remove.

**What is counted** (per update, at that update's sizes). One replay of the recorded updates
(:func:`bench_lockstep.record_ours`: the runner's inputs, replayed bitwise) runs with wrappers
that copy the inputs of these calls and let the call through unchanged:

- ``factor``: every LAPACK ``dpotrf`` of the window's damped system (``n x n``);
- ``triangular solves``: every ``dpotrs`` (the two triangular solves of a damped step);
  the compiled LM trial (:mod:`swf_gtsam.window.trial_kernel`'s ``_damped_step``: damped
  copy, ``dpotrf`` and ``dpotrs`` in one call) is filed whole under ``factor``, so where it
  runs ``triangular solves`` holds only the fallback path's ``dpotrs``;
- ``linearize``: every compiled linearization kernel (:mod:`swf_gtsam.factors.kernels`'
  ``_bearing_accumulate``, ``_odometry_accumulate``, ..., their per-factor ``_linearize``
  twins), the prior's compiled terms (``add_prior_terms*``) and OC's Jacobian points;
- ``errors``: every compiled error kernel (``_bearing_errors``, ...) and the prior's cost;
- ``step``: the retraction (``retract_rows``) and the per-state step limit;
- ``fold``: the fold's Schur complement (:func:`schur_complement_leading`,
  ``schur_complement_with_gain`` / ``_with_covariance`` of the map's elimination and fold,
  each one bare call: its LAPACK, BLAS products and element loops) and the map's compiled
  gain loops (``gain_update``, ``symmetrized``, ``map_columns``). The map's small BLAS
  products outside these (``G_m @ S``, the back-substitution's ``G dx_w``) are not counted.

Every other compiled call (finiteness checks, key lookups, index builders) is timed the same
way and reported apart (``checks``), outside the floor. After each update every captured call
is run ``F`` times on fresh copies of its inputs (copied outside the timer), the smallest time
counts (hot caches: a lower bound of the call's cost in the update), and the calls' times are
summed per update. Each kernel and LAPACK call is also timed shrunk (the kernel with no factor
rows, LAPACK at order 1): its fixed cost (dispatch, argument unboxing); the floor less these is
``arithmetic``. A second replay times the same calls once each where they run, inside the
update (``in situ``: their inputs as the update left them in the caches).

**Accepted and rejected work.** Each call is also filed under the part of the LM solve it
belongs to: a system build (``window_system``), a trial (``solve_damped`` to its
``window_error``), or outside the iterations (admission, the map's back-substitution, the
fold). A trial is accepted when its error does not exceed the system's (``new_error <=
error``, the solver's test); a build is accepted when a trial of it is. Rejected work is the
rejected trials plus the builds whose every trial was rejected (the last build of a solve that
converges on a rejected step): what GTSAM's LM stopping semantics cost beyond the accepted
Gauss-Newton-like steps. iFLS makes one Gauss-Newton step per update.

**Beside it**, in the same process: the full ``update`` of the same smoother(s) and iFLS's
(``gtsam_incremental_fls`` on the simulation, ``gtsam_incremental_fls_keep`` on Victoria Park)
in :func:`bench_lockstep.lockstep` (``--block``: steps of one estimator before the next one's),
wall and CPU time. ``R`` rounds, each one lockstep round per block size and then the floor and
in-situ replays, so that all of them see the machine within seconds of each other; per step
the smallest of the rounds counts. Each ``--iterations`` value is its own smoother
(``WindowConfig.iterations``; 10 is the default). BLAS runs on one thread. A sanity line times
a bare ``dpotrf`` at ``n = 80`` against ``scipy.linalg.cholesky`` and
``numpy.linalg.cholesky``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import bench_isam2 as bench
import bench_lockstep as lock
import numba
import numpy as np
import scipy.linalg
import scipy.linalg.lapack as lapack

from swf_gtsam.experiments.parallel import single_blas_thread
from swf_gtsam.factors import kernels
from swf_gtsam.window import marginal_prior as mp
from swf_gtsam.window import marginalization, solver
from swf_gtsam.window.map import parse_map_size

#: Floor categories, in table order; ``checks`` is timed but not part of the floor.
FLOOR = ("factor", "triangular solves", "linearize", "errors", "step", "fold")
CATEGORIES = (*FLOOR, "checks")
#: Work classes of the LM solve.
CLASSES = ("accepted", "rejected", "outside")

#: Compiled functions by name (numba dispatchers found in the package's modules): category.
COMPILED_CATEGORY = {
    "add_prior_terms": "linearize",
    "add_prior_terms_delta": "linearize",
    "add_prior_terms_mapped": "linearize",
    "add_prior_hessian": "linearize",
    "_jacobian_points": "linearize",
    "prior_cost": "errors",
    "retract_rows": "step",
    "_limited_rows": "step",
    "gain_update": "fold",
    "symmetrized": "fold",
    "map_columns": "fold",
    "gain_rows": "fold",
    "schur_terms": "fold",
    "dropped_rhs": "fold",
    "symmetrized_difference": "fold",
    "_damped_step": "factor",
}
#: The Schur complements, each timed as one bare call (the calls inside it are not captured).
SCHUR_UNITS = (
    mp.schur_complement_leading,
    mp.schur_complement_with_gain,
    mp.schur_complement_with_covariance,
    mp.schur_complement,
)


def _copy(a: Any) -> Any:
    """A fresh copy of an array argument with the same memory order and write flag."""
    if not isinstance(a, np.ndarray):
        return a
    if a.ndim and not (a.flags.c_contiguous or a.flags.f_contiguous):
        # a strided view stays one: the compiled kernels are specialized by memory layout
        out = np.empty((*a.shape, 2), dtype=a.dtype)[..., 0]
        out[...] = a
    else:
        out = np.array(a, copy=True, order="F" if a.flags.f_contiguous and a.ndim > 1 else "C")
    if not a.flags.writeable:
        out.setflags(write=False)
    return out


def _rows_none(args: tuple[Any, ...]) -> tuple[Any, ...]:
    """A kernel's arguments with no factor rows (``params``, ``node``, ``R`` sliced to 0)."""
    return (*(a[:0] for a in args[:3]), *args[3:])


def _trial_order_one(args: tuple[Any, ...]) -> tuple[Any, ...]:
    """The compiled trial's arguments at order 1 (``H``'s leading 1 x 1 block, one rhs row)."""
    potrf, potrs, H, lam, neg_g = args
    return (potrf, potrs, H[:1, :1], lam, neg_g[:1])


#: Compiled calls timed shrunk for their fixed cost, by name (the others: not estimated).
COMPILED_ENTRY = {"_damped_step": _trial_order_one}


def _order_one(args: tuple[Any, ...]) -> tuple[Any, ...]:
    """A LAPACK call's arguments at order 1 (the leading 1 x 1 block, the first rhs row)."""
    a = np.asfortranarray(args[0][:1, :1])
    return (a, *(b[:1] for b in args[1:2]), *args[2:])


@dataclasses.dataclass
class Call:
    """One captured call: its category, the solve segment it ran in, the function, inputs.

    ``entry``: how to shrink the inputs to a call that does (almost) no arithmetic, whose
    time is the call's fixed cost (dispatch, argument unboxing); None: not estimated.
    """

    category: str
    segment: int
    fn: Callable[..., Any]
    args: tuple[Any, ...]
    kwargs: dict[str, Any]
    entry: Callable[[tuple[Any, ...]], tuple[Any, ...]] | None = None

    def fastest(self, repeats: int, empty: bool = False) -> float:
        """The smallest time (s) of ``repeats`` bare calls, each on fresh copies of the inputs.

        ``empty``: the call shrunk by ``entry`` (its fixed cost).
        """
        best = np.inf
        clock = time.perf_counter
        for _ in range(repeats):
            args = tuple(_copy(a) for a in self.args)
            if empty:
                assert self.entry is not None
                args = self.entry(args)
            kwargs = {k: _copy(v) for k, v in self.kwargs.items()}
            t0 = clock()
            self.fn(*args, **kwargs)
            best = min(best, clock() - t0)
        return best


class Capture:
    """Wrappers that record the numerical calls of one update and the LM segment of each.

    Segments: 0 is outside the iterations; each ``window_system`` and each ``solve_damped``
    opens a new one (a build or a trial). ``kind[s]`` is ``"build"`` / ``"trial"``;
    ``accepted[s]`` whether a trial's error did not exceed its system's.
    """

    def __init__(self, copying: bool = True) -> None:
        #: True: record each call with copies of its inputs (``calls``); False: only time it
        #: where it runs, in the update (``timed``: category, segment, seconds)
        self.copying = copying
        self.calls: list[Call] = []
        self.timed: list[tuple[str, int, float]] = []
        self.segment = 0
        self.kind: dict[int, str] = {0: "outside"}
        self.accepted: dict[int, bool] = {}
        self.error = np.inf
        self._depth = 0  # > 0 inside a Schur unit: its inner calls are not captured
        #: (holder, attribute, plain value, wrapper)
        self._patches: list[tuple[Any, str, Any, Any]] = []

    def reset(self) -> None:
        """Forget the last update's calls (before the next update)."""
        self.calls, self.timed, self.segment = [], [], 0
        self.kind, self.accepted, self.error = {0: "outside"}, {}, np.inf

    # -- installing
    def _set(self, holder: Any, name: str, value: Any) -> None:
        self._patches.append((holder, name, getattr(holder, name), value))
        setattr(holder, name, value)

    @contextmanager
    def suspended(self) -> Iterator[None]:
        """The plain functions back in place (for timing the captured calls bare)."""
        for holder, name, plain, _ in reversed(self._patches):
            setattr(holder, name, plain)
        try:
            yield
        finally:
            for holder, name, _, wrapper in self._patches:
                setattr(holder, name, wrapper)

    def __enter__(self) -> Capture:
        self._set(lapack, "dpotrf", self._recording("factor", lapack.dpotrf, entry=_order_one))
        self._set(
            lapack, "dpotrs", self._recording("triangular solves", lapack.dpotrs, entry=_order_one)
        )
        units = {id(f): self._recording("fold", f, unit=True) for f in SCHUR_UNITS}
        wrapped: dict[int, Any] = {}
        for name, module in list(sys.modules.items()):
            if not name.startswith("swf_gtsam") or module is None:
                continue
            for attr, value in list(vars(module).items()):
                if id(value) in units:
                    self._set(module, attr, units[id(value)])
                elif isinstance(value, numba.core.registry.CPUDispatcher):
                    if id(value) not in wrapped:
                        category = COMPILED_CATEGORY.get(value.__name__, "checks")
                        entry = COMPILED_ENTRY.get(value.__name__)
                        wrapped[id(value)] = self._recording(category, value, entry=entry)
                    self._set(module, attr, wrapped[id(value)])
        self._set(kernels, "_ACCUMULATE", {
            k: self._recording("linearize", f, entry=_rows_none)
            for k, f in kernels._ACCUMULATE.items()
        })  # fmt: skip
        self._set(kernels, "_LOOPS", {
            k: (
                self._recording("linearize", lin, entry=_rows_none),
                self._recording("errors", err, entry=_rows_none),
            )
            for k, (lin, err) in kernels._LOOPS.items()
        })  # fmt: skip
        self._set(solver, "window_system", self._marking_build(solver.window_system))
        self._set(solver, "solve_damped", self._marking_trial(solver.solve_damped))
        self._set(solver, "window_error", self._judging(solver.window_error))
        self._set(solver, "optimize", self._outside_after(solver.optimize))
        self._set(solver, "back_substitute", self._outside(solver.back_substitute))
        self._set(marginalization, "marginalize", self._outside(marginalization.marginalize))
        return self

    def __exit__(self, *exc: object) -> None:
        for holder, name, plain, _ in reversed(self._patches):
            setattr(holder, name, plain)
        self._patches.clear()

    # -- wrappers
    def _recording(
        self,
        category: str,
        fn: Any,
        unit: bool = False,
        entry: Callable[[tuple[Any, ...]], tuple[Any, ...]] | None = None,
    ) -> Callable[..., Any]:
        clock = time.perf_counter

        def recorded(*args: Any, **kwargs: Any) -> Any:
            if self._depth:
                return fn(*args, **kwargs)
            if not self.copying:  # timed where it runs; the calls inside it pass through
                segment = self.segment
                self._depth += 1
                t0 = clock()
                try:
                    return fn(*args, **kwargs)
                finally:
                    self.timed.append((category, segment, clock() - t0))
                    self._depth -= 1
            self.calls.append(
                Call(category, self.segment, fn, tuple(map(_copy, args)),
                     {k: _copy(v) for k, v in kwargs.items()}, entry)
            )  # fmt: skip
            if not unit:
                return fn(*args, **kwargs)
            self._depth += 1
            try:
                return fn(*args, **kwargs)
            finally:
                self._depth -= 1

        return recorded

    def _open(self, kind: str) -> None:
        self.segment = len(self.kind)
        self.kind[self.segment] = kind

    def _marking_build(self, fn: Any) -> Callable[..., Any]:
        def build(*args: Any, **kwargs: Any) -> Any:
            self._open("build")
            out = fn(*args, **kwargs)
            self.error = out[2]
            return out

        return build

    def _marking_trial(self, fn: Any) -> Callable[..., Any]:
        def trial(*args: Any, **kwargs: Any) -> Any:
            self._open("trial")
            return fn(*args, **kwargs)

        return trial

    def _judging(self, fn: Any) -> Callable[..., Any]:
        def error(*args: Any, **kwargs: Any) -> Any:
            out = fn(*args, **kwargs)
            if self.kind.get(self.segment) == "trial":
                ok = bool(out <= self.error)
                self.accepted[self.segment] = ok
                if ok:
                    self.error = out
            return out

        return error

    def _outside_after(self, fn: Any) -> Callable[..., Any]:
        def optimize(*args: Any, **kwargs: Any) -> Any:
            try:
                return fn(*args, **kwargs)
            finally:
                self.segment = 0

        return optimize

    def _outside(self, fn: Any) -> Callable[..., Any]:
        def outside(*args: Any, **kwargs: Any) -> Any:
            self.segment = 0
            return fn(*args, **kwargs)

        return outside

    # -- classification
    def segment_classes(self) -> dict[int, str]:
        """Per segment: ``accepted``, ``rejected`` or ``outside`` (module docstring)."""
        out = {0: "outside"}
        build = None
        builds: dict[int, bool] = {}
        for s in sorted(self.kind)[1:]:
            if self.kind[s] == "build":
                build = s
                builds[s] = False
            else:
                ok = self.accepted.get(s, False)
                out[s] = "accepted" if ok else "rejected"
                if ok and build is not None:
                    builds[build] = True
        for s, ok in builds.items():
            out[s] = "accepted" if ok else "rejected"
        return out


#: A call's code: ``CATEGORIES`` index times ``len(CLASSES)`` plus its ``CLASSES`` index.
_CODES = {(c, k): i * len(CLASSES) + j for i, c in enumerate(CATEGORIES)
          for j, k in enumerate(CLASSES)}  # fmt: skip

#: Per step, per captured call in order: its code, its time and its fixed cost (s; NaN: none).
PerCall = list[tuple[np.ndarray, np.ndarray, np.ndarray]]


def _totals(per_call: PerCall) -> tuple[dict[tuple[str, str], np.ndarray], dict[str, np.ndarray]]:
    """Per step the calls' times summed by category and class, and their fixed costs by category."""
    n, m = len(per_call), len(_CODES)
    summed, fixed = np.zeros((m, n)), np.zeros((m, n))
    for k, (codes, t, e) in enumerate(per_call):
        summed[:, k] = np.bincount(codes, t, minlength=m)
        fixed[:, k] = np.bincount(codes, np.nan_to_num(e), minlength=m)
    times = {key: summed[code] for key, code in _CODES.items()}
    entry = {c: sum(fixed[_CODES[c, k]] for k in CLASSES) for c in CATEGORIES}
    return times, entry


def floor_replay(rec: lock.Recorded, repeats: int) -> dict[str, Any]:
    """Per update the floor's times (s) by category and class, counts, system sizes.

    The replay runs on a fresh instance with :class:`Capture` installed and must reproduce the
    recorded run (``rec.check``); after each update its captured calls are timed bare
    (``per_call``: each call's smallest time, the same calls in the same order in every
    replay of the run).
    """
    n = len(rec.steps)
    counts = {c: np.zeros(n, dtype=int) for c in CATEGORIES}
    builds, trials, rejected = np.zeros(n, int), np.zeros(n, int), np.zeros(n, int)
    size = np.zeros(n, int)
    per_call: PerCall = []
    inst = rec.fresh()
    with Capture() as cap:
        for k, step in enumerate(rec.steps):
            cap.reset()
            step(inst)
            classes = cap.segment_classes()
            codes = np.array([_CODES[c.category, classes[c.segment]] for c in cap.calls], int)
            t, e = np.zeros(len(cap.calls)), np.full(len(cap.calls), np.nan)
            with cap.suspended():  # bare calls: no wrapper inside a timed call
                for i, call in enumerate(cap.calls):
                    t[i] = call.fastest(repeats)
                    counts[call.category][k] += 1
                    if call.entry is not None:
                        e[i] = call.fastest(repeats, empty=True)
                    if call.category == "factor" and classes[call.segment] != "outside":
                        matrix = next(a for a in call.args if np.ndim(a) == 2)  # H
                        size[k] = max(size[k], np.shape(matrix)[0])
            per_call.append((codes, t, e))
            builds[k] = sum(v == "build" for v in cap.kind.values())
            trials[k] = sum(v == "trial" for v in cap.kind.values())
            rejected[k] = sum(not v for v in cap.accepted.values())
            cap.reset()
            rec.check(inst, k)
    times, entry = _totals(per_call)
    return {
        "times": times,
        "counts": counts,
        "entry": entry,
        "per_call": per_call,
        "builds": builds,
        "trials": trials,
        "rejected_trials": rejected,
        "size": size,
    }


def in_situ_replay(rec: lock.Recorded) -> PerCall:
    """Per update the time (s) of each of the floor's calls where it ran (``PerCall``).

    The same calls as :func:`floor_replay`, each timed once inside the update (its inputs as
    the update left them in the caches; a timer of ``perf_counter`` around each call).
    """
    out: PerCall = []
    inst = rec.fresh()
    with Capture(copying=False) as cap:
        for k, step in enumerate(rec.steps):
            cap.reset()
            step(inst)
            classes = cap.segment_classes()
            codes = np.array([_CODES[c, classes[s]] for c, s, _ in cap.timed], dtype=int)
            t = np.array([dt for *_, dt in cap.timed])
            out.append((codes, t, np.full(t.size, np.nan)))
            cap.reset()
            rec.check(inst, k)
    return out


def _sanity() -> dict[str, float]:
    """:func:`dpotrf_sanity` at ``n = 80`` and at the paper window's ``n = 83``, one dict."""
    return {f"{k}, n = {n}": v for n in (80, 83) for k, v in dpotrf_sanity(n).items()}


def dpotrf_sanity(n: int = 80, repeats: int = 300) -> dict[str, float]:
    """Smallest times (s) of a bare ``dpotrf`` and two library Cholesky calls at ``n x n``."""
    rng = np.random.default_rng(0)
    J = rng.standard_normal((3 * n, n))
    H = J.T @ J + n * np.eye(n)
    work = np.asfortranarray(H)
    out = {}
    calls: dict[str, Callable[[], Any]] = {
        "lapack.dpotrf (bare, in place)": lambda: lapack.dpotrf(
            w, lower=False, clean=False, overwrite_a=True
        ),
        "lapack.dpotrf (copying)": lambda: lapack.dpotrf(H, lower=False, clean=False),
        "scipy.linalg.cholesky": lambda: scipy.linalg.cholesky(H, check_finite=False),
        "numpy.linalg.cholesky": lambda: np.linalg.cholesky(H),
    }
    for name, fn in calls.items():
        best = np.inf
        for _ in range(repeats):
            w = work.copy(order="F")  # noqa: F841 - read by the in-place call
            t0 = time.perf_counter()
            fn()
            best = min(best, time.perf_counter() - t0)
        out[name] = best
    factor = lapack.dpotrf(work.copy(order="F"), lower=False, clean=True, overwrite_a=True)[0]
    if not np.allclose(np.triu(factor), scipy.linalg.cholesky(H)):
        raise RuntimeError("sanity: the bare dpotrf does not factor H")
    return out


def _smallest(a: dict[str, Any], b: dict[str, Any]) -> dict[str, Any]:
    """Two floor replays of the same run: per call the smaller time; the calls must agree."""
    for key in ("builds", "trials", "rejected_trials", "size"):
        if not np.array_equal(a[key], b[key]):
            raise RuntimeError(f"floor replays disagree on {key}")
    for key in ("per_call", "in_situ_calls"):
        merged = []
        for (codes, t, e), (codes_b, t_b, e_b) in zip(a[key], b[key], strict=True):
            if not np.array_equal(codes, codes_b):
                raise RuntimeError(f"floor replays disagree on the calls ({key})")
            merged.append((codes, np.minimum(t, t_b), np.fmin(e, e_b)))
        a[key] = merged
    a["times"], a["entry"] = _totals(a["per_call"])
    a["in_situ"] = _totals(a["in_situ_calls"])[0]
    return a


def measure(
    data: str,
    steps: int | None,
    iterations: list[int],
    repeats: int,
    floor_repeats: int,
    blocks: list[int],
) -> dict[str, Any]:
    """The floor of each iteration cap's smoother and the lockstep beside iFLS, one stream."""
    map_size = parse_map_size(lock.DEFAULT_MAP_SIZE[data])
    peer = lock.DEFAULT_PEERS[data][0]
    stream = bench.load_stream(data, steps)
    base = bench.bench_config(map_size)
    ours = []
    for it in iterations:
        config = dataclasses.replace(base, iterations=it)
        print(f"[floor] {data}: recording oc at {it} iteration(s) ...", file=sys.stderr,
              flush=True)  # fmt: skip
        rec = lock.record_ours(stream, "oc", config)
        rec.name = f"oc, iterations {it}"
        ours.append(rec)
    print(f"[floor] {data}: recording {peer} ...", file=sys.stderr, flush=True)
    peer_rec = lock.record_gtsam(stream, peer, base)
    for rec in ours:  # warm-up: compiled kernels, caches
        lock.lockstep([rec], 0, bench.WARMUP_STEPS)
    floors: dict[str, dict[str, Any]] = {}
    lockstep: dict[int, dict[str, dict[str, np.ndarray]]] = {}
    # round after round: the lockstep of each block size, then the floor and in-situ replays,
    # so that all of them see the machine within seconds of each other; per step the smallest
    for rnd in range(repeats):
        for block in blocks:
            print(f"[floor] {data}: round {rnd + 1}/{repeats}, lockstep, block {block} ...",
                  file=sys.stderr, flush=True)  # fmt: skip
            wall, cpu = lock.lockstep([*ours, peer_rec], 1, bench.WARMUP_STEPS, block)
            for clock, times in (("wall", wall), ("cpu", cpu)):
                kept = lockstep.setdefault(block, {}).setdefault(clock, times)
                for name in kept:
                    kept[name] = np.minimum(kept[name], times[name])
        for rec in ours:
            print(f"[floor] {data}: round {rnd + 1}/{repeats}, floor of {rec.name} ...",
                  file=sys.stderr, flush=True)  # fmt: skip
            fl = floor_replay(rec, floor_repeats)
            fl["in_situ_calls"] = in_situ_replay(rec)
            fl["in_situ"] = _totals(fl["in_situ_calls"])[0]
            floors[rec.name] = fl if rec.name not in floors else _smallest(floors[rec.name], fl)
    return {
        "data": data,
        "steps": len(stream),
        "map_size": "all" if map_size is None else map_size,
        "peer": peer,
        "peer_note": peer_rec.note,
        "ours": [r.name for r in ours],
        "floors": floors,
        "lockstep": lockstep,
    }


def summary(result: dict[str, Any]) -> dict[str, Any]:
    """Per-step medians (s), means of the parts and the ratios (see :func:`markdown`)."""
    peer = result["peer"]
    out: dict[str, Any] = {"rows": [], "parts": []}
    for name in result["ours"]:
        fl = result["floors"][name]
        t = fl["times"]
        floor = sum(t[c, k] for c in FLOOR for k in CLASSES)
        by_class = {k: sum(t[c, k] for c in FLOOR) for k in CLASSES}
        checks = sum(t["checks", k] for k in CLASSES)
        arithmetic = floor - sum(fl["entry"][c] for c in FLOOR)  # less the calls' fixed costs
        in_situ = sum(fl["in_situ"][c, k] for c in FLOOR for k in CLASSES)
        nothing_taken = (fl["trials"] > 0) & (fl["rejected_trials"] == fl["trials"])
        for block, ls in result["lockstep"].items():
            for clock in ("cpu", "wall"):
                full, ifls = ls[clock][name], ls[clock][peer]
                med_floor, med_full, med_ifls = map(float, map(np.median, (floor, full, ifls)))
                out["rows"].append({
                    "ours": name,
                    "block": block,
                    "clock": clock,
                    "floor_s": med_floor,
                    "arithmetic_s": float(np.median(arithmetic)),
                    "in_situ_s": float(np.median(in_situ)),
                    "accepted_s": float(np.median(by_class["accepted"])),
                    "rejected_s": float(np.median(by_class["rejected"])),
                    "outside_s": float(np.median(by_class["outside"])),
                    "full_s": med_full,
                    "ifls_s": med_ifls,
                    "floor_over_ifls": med_floor / med_ifls,
                    "full_over_ifls": med_full / med_ifls,
                    "above_floor": 1.0 - med_floor / med_full,
                    "above_floor_per_step_median": float(np.median(1.0 - floor / full)),
                    # the overhead (full - floor) that would give full = iFLS, against today's
                    "overhead_fall_needed": 1.0 - (med_ifls - med_floor) / (med_full - med_floor),
                })  # fmt: skip
        out["parts"].append({
            "ours": name,
            "mean_ms": {
                c: {k: 1e3 * float(np.mean(t[c, k])) for k in CLASSES} for c in CATEGORIES
            },
            "calls_per_update": {c: float(np.mean(fl["counts"][c])) for c in CATEGORIES},
            "entry_mean_ms": {c: 1e3 * float(np.mean(fl["entry"][c])) for c in CATEGORIES},
            "builds": float(np.mean(fl["builds"])),
            "trials": float(np.mean(fl["trials"])),
            "rejected_trials": float(np.mean(fl["rejected_trials"])),
            "median_n": float(np.median(fl["size"][fl["size"] > 0])),
            "floor_mean_ms": 1e3 * float(np.mean(floor)),
            "checks_mean_ms": 1e3 * float(np.mean(checks)),
            "rejected_share_of_floor": float(np.sum(by_class["rejected"]) / np.sum(floor)),
            # updates that start at their optimum: every trial rejected, no step taken
            "all_rejected_updates": int(np.sum(nothing_taken)),
            "all_rejected_share_of_rejected": float(
                np.sum(by_class["rejected"][nothing_taken]) / max(np.sum(by_class["rejected"]),
                                                                  1e-300)
            ),
        })  # fmt: skip
    return out


def markdown(result: dict[str, Any], s: dict[str, Any], sanity: dict[str, float]) -> str:
    """The tables of one stream."""
    lines = [
        f"## {result['data']} ({result['steps']} steps), map size {result['map_size']}, "
        f"peer {result['peer']}" + (f" ({result['peer_note']})" if result["peer_note"] else ""),
        "",
        "Per-step medians, ms (floor: bare calls, smallest of the bare calls and rounds, summed "
        "per update; full update and iFLS: smallest of the lockstep rounds; accepted / rejected / "
        "outside: the floor's parts, each its own median). `arithmetic`: the floor less the "
        "fixed cost of its kernel and LAPACK calls (each call timed again with no rows / at "
        "order 1). `in situ`: the same calls timed once each where they ran, in an update. "
        "`above floor` = 1 - floor / full (medians); `overhead fall` = how much of "
        "today's overhead (full - floor) would have to go for full = iFLS.",
        "",
        "| ours | block | clock | floor | arithmetic | in situ | accepted | rejected | outside "
        "| full update | iFLS | floor / iFLS | full / iFLS | above floor | overhead fall needed |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in s["rows"]:
        lines.append(
            f"| {r['ours']} | {r['block']} | {r['clock']} | {1e3 * r['floor_s']:.3f} | "
            f"{1e3 * r['arithmetic_s']:.3f} | {1e3 * r['in_situ_s']:.3f} | "
            f"{1e3 * r['accepted_s']:.3f} | {1e3 * r['rejected_s']:.3f} | "
            f"{1e3 * r['outside_s']:.3f} | {1e3 * r['full_s']:.3f} | {1e3 * r['ifls_s']:.3f} | "
            f"{r['floor_over_ifls']:.2f} | {r['full_over_ifls']:.2f} | "
            f"{100 * r['above_floor']:.0f}% | {100 * r['overhead_fall_needed']:.0f}% |"
        )
    for p in s["parts"]:
        lines += [
            "",
            f"{p['ours']}: per update {p['builds']:.2f} system builds, {p['trials']:.2f} LM "
            f"trials ({p['rejected_trials']:.2f} rejected); damped system n median "
            f"{p['median_n']:.0f}; floor mean {p['floor_mean_ms']:.3f} ms, of it rejected work "
            f"{100 * p['rejected_share_of_floor']:.0f}% ({p['all_rejected_updates']} updates "
            "rejected every trial, i.e. took no step; they hold "
            f"{100 * p['all_rejected_share_of_rejected']:.0f}% of the rejected work); other "
            f"compiled calls (checks, lookups; not in the floor) {p['checks_mean_ms']:.3f} ms.",
            "",
            "| part (mean ms per update) | calls | accepted | rejected | outside | total "
            "| of it fixed call cost |",
            "|---|---|---|---|---|---|---|",
        ]
        for c in CATEGORIES:
            m = p["mean_ms"][c]
            label = c if c in FLOOR else f"{c} (not in the floor)"
            lines.append(
                f"| {label} | {p['calls_per_update'][c]:.2f} | {m['accepted']:.4f} | "
                f"{m['rejected']:.4f} | {m['outside']:.4f} | {sum(m.values()):.4f} | "
                f"{p['entry_mean_ms'][c]:.4f} |"
            )
    return "\n".join(lines) + "\n"


def _ints(text: str, flag: str, parser: argparse.ArgumentParser) -> list[int]:
    try:
        values = [int(v) for v in text.split(",") if v]
    except ValueError:
        parser.error(f"{flag}: integers separated by commas, got {text!r}")
    if not values or min(values) < 1:
        parser.error(f"{flag}: integers >= 1, got {text!r}")
    return values


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="sim,victoria-park",
                        help="comma-separated: sim, victoria-park")  # fmt: skip
    parser.add_argument("--steps", type=int, default=None, help="the first N steps")
    parser.add_argument(
        "--repeats",
        type=int,
        default=3,
        help="rounds (each: the lockstep, the floor and in-situ replays)",
    )
    parser.add_argument("--floor-repeats", type=int, default=3,
                        help="bare calls per captured call and round")  # fmt: skip
    parser.add_argument("--iterations", default="10,1", help="our iteration caps")
    parser.add_argument("--block", default="1,50", help="lockstep block sizes")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    datas = [d for d in args.data.split(",") if d]
    for d in datas:
        if d not in lock.DEFAULT_PEERS:
            parser.error(f"--data: unknown stream {d!r}")
    if args.repeats < 1 or args.floor_repeats < 1:
        parser.error("--repeats and --floor-repeats must be >= 1")
    if args.steps is not None and args.steps < 1:
        parser.error("--steps must be >= 1")
    iterations = _ints(args.iterations, "--iterations", parser)
    blocks = _ints(args.block, "--block", parser)
    t0 = time.perf_counter()
    with single_blas_thread():
        # at the start and after each stream (smallest of all): a 300-call burst lasts a few
        # milliseconds and may fall on a busy moment of the shared machine
        sanity = _sanity()
        texts, dumps = [], []
        for d in datas:
            result = measure(d, args.steps, iterations, args.repeats, args.floor_repeats, blocks)
            sanity = {k: min(v, w) for (k, v), w in zip(sanity.items(), _sanity().values(),
                                                         strict=True)}  # fmt: skip
            s = summary(result)
            texts.append(markdown(result, s, sanity))
            dumps.append({k: result[k] for k in ("data", "steps", "map_size", "peer",
                                                 "peer_note", "ours")} | s)  # fmt: skip
    head = [
        "# The arithmetic floor of a step (issue 22)",
        "",
        f"Command: `step_floor.py {' '.join(argv if argv is not None else sys.argv[1:])}`; "
        f"{args.repeats} rounds (lockstep, floor and in-situ replays alternated), "
        f"{args.floor_repeats} bare calls per captured call and round; "
        f"BLAS on one thread; run time {time.perf_counter() - t0:.0f} s.",
        "",
        "Sanity, smallest of 300 calls (at the start and after each stream), us: "
        + "; ".join(f"{k} {1e6 * v:.1f}" for k, v in sanity.items())
        + ".",
        "",
    ]
    text = "\n".join(head) + "\n" + "\n".join(texts)
    print(text)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "step_floor.md").write_text(text)
        payload = {"sanity_s": sanity, "streams": dumps}
        (args.out / "step_floor.json").write_text(json.dumps(payload, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
