"""Per-call time of the update's bookkeeping functions against the code they replaced.

Run: ``PYTHONPATH=.:tests python benchmarks/bench_bookkeeping.py [--data sim|victoria-park]
[--policy oc] [--steps N] [--rounds R]``.

One run of the stream (:func:`profile_update.record_updates`) is replayed once while the
inputs of ``extend_groups``, ``admit`` and ``check_factors`` are captured, with the window
state before each admission. Each function is then called on every captured input by the
replaced code (kept in ``tests/`` as the equivalence tests' references) and by the module's,
alternating per input, R rounds; per input the smallest thread time of each. Printed: the
median per call of each and the median of the per-input ratios new / replaced.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from profile_update import load, record_updates
from test_admit_reference import reference_admit, reference_update_held_out
from test_groups_gather import reference_extend_groups
from test_layout_stack import reference_stack, reference_unstack
from test_solve_layout_sort import reference_solve_layout
from test_well_formed import reference_all_well_formed

from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window import admission, groups, solver
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.smoother import SlidingWindowSmoother
from swf_gtsam.window.state import WindowState


def capture(data: str, policy: str, steps: int | None) -> dict[str, list[Any]]:
    """The inputs of the timed functions in one replay of the stream."""
    stream = load(data, steps)
    config = WindowConfig() if data == "sim" else WindowConfig(map_size=None)
    inputs, _ = record_updates(stream, policy, config)
    out: dict[str, list[Any]] = {"extend": [], "admit": [], "factors": [], "layout": []}
    plain_extend, plain_admit = solver.extend_groups, admission.admit

    def extend(kept: Any, new: Any, layout: Any) -> Any:
        ends = [None if g.backing is None else (g.backing[0], g.backing[0].used) for g, _ in kept]
        out["extend"].append((list(kept), list(new), layout, ends))
        return plain_extend(kept, new, layout)

    def admit(
        st: WindowState, factors: Any, values: Any, stamps: Any, remove: Any, **kw: Any
    ) -> Any:
        out["admit"].append((st.copy(), factors, values, stamps, remove, kw))
        out["factors"].append(list(factors))
        result = plain_admit(st, factors, values, stamps, remove, **kw)
        out["layout"].append(st.copy())
        return result

    solver.extend_groups, admission.admit = extend, admit
    try:
        smoother = SlidingWindowSmoother(config=config.smoother_config(policy))
        for args, kwargs in inputs:
            smoother.update(*args, **kwargs)
    finally:
        solver.extend_groups, admission.admit = plain_extend, plain_admit
    return out


def _restore(ends: Sequence[Any]) -> None:
    for end in ends:
        if end is not None:
            end[0].used = end[1]


def ab(
    cases: Sequence[Any],
    old: Callable[[Any], Any],
    new: Callable[[Any], Any],
    rounds: int,
    prepare: Callable[[Any], Any] = lambda c: c,
) -> tuple[np.ndarray, np.ndarray]:
    """Per case the smallest thread time of ``old`` and of ``new``, alternating per case."""
    best = {"old": np.full(len(cases), np.inf), "new": np.full(len(cases), np.inf)}
    clock = time.thread_time_ns
    for r in range(rounds):
        for i, case in enumerate(cases):
            order = (("old", old), ("new", new)) if (i + r) % 2 else (("new", new), ("old", old))
            for name, fn in order:
                arg = prepare(case)
                t0 = clock()
                fn(arg)
                t = clock() - t0
                if t < best[name][i]:
                    best[name][i] = t
    return best["old"] * 1e-3, best["new"] * 1e-3  # us


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", choices=("sim", "victoria-park"), default="sim")
    parser.add_argument("--policy", default="oc")
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--rounds", type=int, default=7)
    args = parser.parse_args(argv)
    cap = capture(args.data, args.policy, args.steps)

    def extend_old(c: Any) -> Any:
        return reference_extend_groups(c[0], c[1], c[2])

    def extend_new(c: Any) -> Any:
        return solver.extend_groups(c[0], c[1], c[2])

    def admit_prep(c: Any) -> Any:
        return (c[0].copy(), *c[1:])

    def admit_old(c: Any) -> Any:
        return reference_admit(c[0], c[1], c[2], c[3], c[4], **c[5])

    def admit_new(c: Any) -> Any:
        return admission.admit(c[0], c[1], c[2], c[3], c[4], **c[5])

    held: list[WindowState] = []
    for c in cap["admit"]:  # the states right before update_held_out, held-out ones only
        st = c[0].copy()
        plain = admission.update_held_out
        admission.update_held_out = lambda s: None
        try:
            admission.admit(st, c[1], c[2], c[3], c[4], **c[5])
        finally:
            admission.update_held_out = plain
        if st.held_out:
            held.append(st)

    def held_prep(st: WindowState) -> WindowState:
        return st.copy()

    def key_prep(factors: list[Any]) -> list[Any]:  # each factor's first read of its key
        for f in factors:
            f.__dict__.pop("group_key", None)
        return factors

    def by_signature_old(factors: list[Any]) -> Any:
        by_sig: dict[Any, list[Any]] = {}
        for f in factors:
            by_sig.setdefault(f.group_key, []).append(f)
        return by_sig

    stacks = [(st.solve_layout(), st.estimate) for st in cap["layout"]]
    unstacks = [(layout, layout.stack(est)) for layout, est in stacks]

    def fresh_layout(c: Any) -> Any:  # a new layout of the same keys: its own derived data
        return (StateLayout(c[0].keys, c[0].kinds), c[1])

    def stack_old(c: Any) -> Any:
        return reference_stack(c[0], c[1])

    def stack_new(c: Any) -> Any:
        return c[0].stack(c[1])

    def unstack_old(c: Any) -> Any:
        return reference_unstack(c[0], c[1])

    def unstack_new(c: Any) -> Any:
        return c[0].unstack(c[1])

    rows = [
        ("extend_groups", cap["extend"], extend_old, extend_new, lambda c: (_restore(c[3]), c)[1]),
        ("_all_well_formed", cap["factors"], reference_all_well_formed,
         admission._all_well_formed, lambda c: c),
        ("admit (with update_held_out)", cap["admit"], admit_old, admit_new, admit_prep),
        ("update_held_out (held-out steps)", held, reference_update_held_out,
         admission.update_held_out, held_prep),
        ("solve_layout", cap["layout"], reference_solve_layout, WindowState.solve_layout,
         lambda c: c),
        ("_by_signature (new factors, first key read)", [c[1] for c in cap["extend"]],
         by_signature_old, groups._by_signature, key_prep),
        ("StateLayout.stack (solve layout)", stacks, stack_old, stack_new, fresh_layout),
        ("StateLayout.unstack (solve layout)", unstacks, unstack_old, unstack_new, fresh_layout),
    ]  # fmt: skip
    print(f"{args.data} {args.policy}, {args.steps} steps, {args.rounds} rounds; per call the "
          "smallest thread time (us), replaced vs new alternating")  # fmt: skip
    print("| function | calls | replaced median | new median | per-call ratio (median) | "
          "replaced mean | new mean |")  # fmt: skip
    print("|---|---|---|---|---|---|---|")
    for name, cases, old, new, prep in rows:
        if not cases:
            continue
        t_old, t_new = ab(cases, old, new, args.rounds, prep)
        ratio = np.median(t_new / t_old)
        print(f"| `{name}` | {len(cases)} | {np.median(t_old):.2f} | {np.median(t_new):.2f} | "
              f"{ratio:.3f} | {t_old.mean():.2f} | {t_new.mean():.2f} |")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
