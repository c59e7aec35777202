"""Per-step CPU time of the fold's parts on Victoria Park half, map kept (timer wrappers).

usage: fold_timers.py POLICY REPEATS [OPTION...]; run with PYTHONPATH=<tree>:<tree>/benchmarks
Per step the smallest thread_time over the repeats; median over all / odometry-only steps.
"""

import dataclasses
import importlib
import sys
import time

import numpy as np

sys.path.insert(0, "benchmarks")
from profile_update import load, odometry_only, record_updates

from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother

TARGETS = [  # (label, module where called, attribute path)
    ("update", "swf_gtsam.window.smoother", "SlidingWindowSmoother.update"),
    ("marginalize", "swf_gtsam.window.smoother", "marginalization.marginalize"),
    (" leaving_states", "swf_gtsam.window.marginalization", "leaving_states"),
    (" split_leaving", "swf_gtsam.window.marginalization", "split_leaving"),
    (
        " jacobian_points",
        "swf_gtsam.window.policies",
        "ObservabilityConstrainedPolicy.jacobian_points",
    ),
    (" fold_priors", "swf_gtsam.window.marginalization", "fold_priors"),
    ("  carries_map", "swf_gtsam.window.marginalization", "carries_map"),
    ("  fold", "swf_gtsam.window.marginalization", "fold"),
    ("   _stack_pair", "swf_gtsam.window.marginalization", "_stack_pair"),
    ("   accumulate_row_subsets", "swf_gtsam.window.marginalization", "accumulate_row_subsets"),
    ("   row_subsets_on", "swf_gtsam.window.marginalization", "accumulate_row_subsets_on"),
    ("    columns_in", "swf_gtsam.window.layout", "StateLayout.columns_in"),
    ("    add_to_dense", "swf_gtsam.window.backends", "CompiledBackend.add_to_dense"),
    ("   _stack", "swf_gtsam.window.marginalization", "_stack"),
    ("   prior add_to", "swf_gtsam.window.marginal_prior", "MarginalPrior.add_to"),
    ("   fold_map", "swf_gtsam.window.marginalization", "map_conditional.fold_map"),
    ("    schur_with_gain", "swf_gtsam.window.map_conditional", "schur_complement_with_gain"),
    ("    prior delta", "swf_gtsam.window.marginal_prior", "MarginalPrior.delta"),
    ("    column_indices", "swf_gtsam.window.layout", "StateLayout.column_indices"),
    ("    cov plus", "swf_gtsam.window.map_conditional", "MapCovariance.plus"),
    ("    solve_dropped", "swf_gtsam.window.map_conditional", "solve_dropped"),
    ("   schur_complement", "swf_gtsam.window.marginalization", "schur_complement"),
]


def resolve(module, path):
    holder = importlib.import_module(module)
    parts = path.split(".")
    for p in parts[:-1]:
        holder = getattr(holder, p)
    return holder, parts[-1]


class Timers:
    def __init__(self, n):
        self.t = {l: np.zeros(n) for l, *_ in TARGETS}
        self.step = 0
        self.saved = []

    def __enter__(self):
        for label, module, path in TARGETS:
            try:
                holder, name = resolve(module, path)
            except (AttributeError, ModuleNotFoundError):
                continue
            plain = (
                holder.__dict__.get(name)
                if isinstance(holder, type)
                else getattr(holder, name, None)
            )
            if plain is None:
                continue
            self.saved.append((holder, name, plain))
            setattr(holder, name, self.wrap(label, plain))
        return self

    def wrap(self, label, fn):
        tot, clock = self.t[label], time.thread_time

        def timed(*a, **k):
            t0 = clock()
            try:
                return fn(*a, **k)
            finally:
                tot[self.step] += clock() - t0

        return timed

    def __exit__(self, *exc):
        for holder, name, plain in reversed(self.saved):
            setattr(holder, name, plain)


def main():
    policy, repeats = sys.argv[1], int(sys.argv[2])
    options = sys.argv[3:]
    stream = load("victoria-park", None)
    config = WindowConfig(map_size=None)
    inputs, _ = record_updates(stream, policy, config)
    odo = odometry_only(inputs)
    n = len(inputs)
    cfg = dataclasses.replace(config.smoother_config(policy), **{o: True for o in options})
    best = None
    for r in range(repeats + 1):
        with Timers(n) as tm:
            s = SlidingWindowSmoother(config=cfg)
            for k, (a, kw) in enumerate(inputs):
                tm.step = k
                s.update(*a, **kw)
        if r == 0:
            continue  # warm-up
        best = tm.t if best is None else {l: np.minimum(best[l], tm.t[l]) for l in best}
    print(
        f"policy {policy} options {options} steps {n} odometry-only {int(odo.sum())} repeats {repeats}"
    )
    print(f"{'part':28s} {'median all':>10s} {'median odo':>10s} {'mean all':>10s}  (ms, CPU)")
    for l in best:
        t = best[l]
        if not t.any():
            continue
        print(
            f"{l:28s} {1e3 * np.median(t):10.4f} {1e3 * np.median(t[odo]):10.4f} {1e3 * np.mean(t):10.4f}"
        )


main()
