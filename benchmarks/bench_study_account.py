"""Where all of the study task's CPU time per step goes, every part (issue 22).

Run: ``PYTHONPATH=. python benchmarks/bench_study_account.py [--runs N] [--steps N]
[--repeats R]``.

Runs ``montecarlo.simulate_and_score`` (the paper study's per-run task) for runs ``0..N-1``
``R`` times in this process (BLAS on one thread, as in the study's workers) with
``time.process_time`` around its parts, and prints per part
the smallest total over the repeats in ms per step. The top-level rows (no indent) do not
overlap and are followed by what lies outside them (``run_estimators``'s own loop, the
forks, the records), so the rows add up to the whole task; indented rows are inside the row
above. The callables are the same on main and on the branch of 2026-12-25, so one script
times both sides.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections import defaultdict
from typing import Any

import scipy.sparse.linalg
from profile_study import timed  # the script's folder is first on sys.path

from swf_gtsam import front_end
from swf_gtsam.batch import BatchMap
from swf_gtsam.experiments import montecarlo, runner
from swf_gtsam.experiments.parallel import single_blas_thread
from swf_gtsam.front_end import LandmarkFrontEnd
from swf_gtsam.simulation import SimulationConfig
from swf_gtsam.window import marginalization
from swf_gtsam.window.smoother import SlidingWindowSmoother

#: (label, owner, attribute, top level): the timed callables.
PARTS: tuple[tuple[str, Any, str, bool], ...] = (
    ("simulation", montecarlo, "simulate", True),
    ("shared factors (prepare)", runner.SharedFactors, "prepare", True),
    ("front end (process)", LandmarkFrontEnd, "process", True),
    ("  dead-reckoned geometry", LandmarkFrontEnd, "_geometry_from", False),
    ("  admission tests", front_end, "admit_landmark", False),
    ("batch MAP steps", runner.BatchRun, "step", True),
    ("  batch optimize", BatchMap, "optimize", False),
    ("  batch layout and groups", BatchMap, "_layout_groups", False),
    ("  batch H and g", BatchMap, "_system", False),
    ("  batch gradient", BatchMap, "_gradient", False),
    ("  batch SuperLU (splu)", scipy.sparse.linalg, "splu", False),
    ("  batch covariance", BatchMap, "marginal_covariances", False),
    ("window steps (runner, 3 windows)", runner._WindowRun, "step", True),
    ("  window update", SlidingWindowSmoother, "update", False),
    ("    fold (marginalize)", marginalization, "marginalize", False),
    # also the final windows' covariances (in "window finish")
    ("  window covariance (runner)", SlidingWindowSmoother, "marginal_covariances", False),
    ("  step inputs (in the batch MAP's and the windows' steps)", runner, "step_inputs", False),
    ("batch finish", runner.BatchRun, "finish", True),
    ("window finish", runner._WindowRun, "finish", True),
    ("scoring", montecarlo, "score_run", True),
)


def measure(runs: int, steps: int, repeats: int) -> tuple[dict[str, float], float]:
    """Per part the smallest CPU seconds over the repeats, and the whole task's."""
    config = montecarlo.ExperimentConfig(runs=runs)
    config = dataclasses.replace(config, simulation=SimulationConfig(n_steps=steps))
    parts = tuple((label, owner, name) for label, owner, name, _ in PARTS)
    best: dict[str, float] = {}
    best_total = float("inf")
    for _ in range(repeats):
        totals: dict[str, float] = defaultdict(float)
        t0 = time.process_time()
        with timed(totals, parts, time.process_time):
            for run in range(runs):
                montecarlo.simulate_and_score(run, config)
        total = time.process_time() - t0
        if total < best_total:  # the parts of the fastest repeat, so that they add up
            best_total, best = total, dict(totals)
    return best, best_total


def main() -> None:
    """Print the table (ms per step of the fastest repeat)."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=1)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    with single_blas_thread():  # as the study's workers: BLAS on one thread
        measure(1, 60, 1)  # compiled kernels loaded, caches warm
        best, total = measure(args.runs, args.steps, args.repeats)
    steps = args.runs * args.steps
    print(f"simulate_and_score, runs 0..{args.runs - 1}, {args.steps} steps, fastest of "
          f"{args.repeats}: {total:.2f} s CPU, {1e3 * total / steps:.3f} ms per step")  # fmt: skip
    print()
    print("| part | ms / step | share |")
    print("|---|---|---|")
    top = 0.0
    for label, _, _, is_top in PARTS:
        seconds = best.get(label, 0.0)
        top += seconds if is_top else 0.0
        print(f"| {label} | {1e3 * seconds / steps:.3f} | {100 * seconds / total:.1f}% |")
    # the runner's covariance calls are in its window steps and in the final windows' finish
    window = best.get("window steps (runner, 3 windows)", 0.0) + best.get("window finish", 0.0)
    inside = best.get("  window update", 0.0) + best.get("  window covariance (runner)", 0.0)
    own = window - inside
    print(f"|   the runner's own work in the window steps and finish (step inputs included) | "
          f"{1e3 * own / steps:.3f} | {100 * own / total:.1f}% |")  # fmt: skip
    rest = total - top
    print(f"| outside the rows above (run_estimators' loop, forks, records) | "
          f"{1e3 * rest / steps:.3f} | {100 * rest / total:.1f}% |")  # fmt: skip


if __name__ == "__main__":
    main()
