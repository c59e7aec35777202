"""CPU time per step of the study's parts that issue 22's fold / covariance / front-end work is on.

Run: ``PYTHONPATH=. python benchmarks/bench_step_parts.py [--runs N] [--steps N] [--repeats R]``.

Runs the paper study's per-run task (``montecarlo.simulate_and_score``: simulate, batch / std /
PL / OC in lockstep, score) for runs ``0..N-1`` ``R`` times in this process, with
``time.process_time`` (CPU time of this process, less sensitive to other processes on the
machine than wall time) around its parts, and prints per part the smallest total over the
repeats, in ms per step and per call: the windows' ``update`` and, inside it, the fold
(``marginalization.marginalize``), the covariance the runner records after each update
(``marginal_covariances``), the front end's ``process`` and the batch MAP's steps (its
per-step covariance apart). Inclusive times; the parts are the callables that exist on main
too, so the same script times both sides of a change.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections import defaultdict
from typing import Any

from profile_study import timed  # the script's folder is first on sys.path

from swf_gtsam.batch import BatchMap
from swf_gtsam.experiments import montecarlo, runner
from swf_gtsam.front_end import LandmarkFrontEnd
from swf_gtsam.simulation import SimulationConfig
from swf_gtsam.window import marginalization
from swf_gtsam.window.smoother import SlidingWindowSmoother

#: (label, owner, attribute): the timed callables.
PARTS: tuple[tuple[str, Any, str], ...] = (
    ("window update", SlidingWindowSmoother, "update"),
    ("  fold (marginalize)", marginalization, "marginalize"),
    ("window covariance (runner)", SlidingWindowSmoother, "marginal_covariances"),
    ("front end (process)", LandmarkFrontEnd, "process"),
    ("batch MAP steps", runner.BatchRun, "step"),
    ("  batch covariance", BatchMap, "marginal_covariances"),
)


def measure(runs: int, steps: int, repeats: int) -> tuple[dict[str, float], dict[str, int], float]:
    """Per part the smallest CPU seconds over the repeats and its calls, and the whole task's."""
    config = montecarlo.ExperimentConfig(runs=runs)
    config = dataclasses.replace(config, simulation=SimulationConfig(n_steps=steps))
    best: dict[str, float] = {}
    n_calls: dict[str, int] = {}
    best_total = float("inf")
    for _ in range(repeats):
        totals: dict[str, float] = defaultdict(float)
        calls: dict[str, int] = defaultdict(int)
        t0 = time.process_time()
        with timed(totals, PARTS, time.process_time, calls):
            for run in range(runs):
                montecarlo.simulate_and_score(run, config)
        best_total = min(best_total, time.process_time() - t0)
        for label, _, _ in PARTS:
            best[label] = min(best.get(label, float("inf")), totals[label])
            n_calls[label] = calls[label]
    return best, n_calls, best_total


def main() -> None:
    """Print the table (ms per step and per call, smallest of the repeats)."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=2)
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    measure(1, 60, 1)  # compiled kernels loaded, caches warm
    best, n_calls, best_total = measure(args.runs, args.steps, args.repeats)
    steps = args.runs * args.steps
    per_step = 1e3 * best_total / steps
    print(f"simulate_and_score, runs 0..{args.runs - 1}, {args.steps} steps, best of "
          f"{args.repeats}: {best_total:.2f} s CPU, {per_step:.2f} ms per step")  # fmt: skip
    print()
    print("| part | ms / step | calls / step | ms / call |")
    print("|---|---|---|---|")
    for label, _, _ in PARTS:
        per_call = 1e3 * best[label] / max(n_calls[label], 1)
        print(f"| {label} | {1e3 * best[label] / steps:.3f} | {n_calls[label] / steps:.2f} | "
              f"{per_call:.3f} |")  # fmt: skip


if __name__ == "__main__":
    main()
