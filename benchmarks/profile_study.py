"""Where one run of the paper study spends its time (issue 22).

Run: ``PYTHONPATH=. python benchmarks/profile_study.py [--runs N] [--steps N] [--out FILE]``.

Runs ``simulate_and_score`` (the study's per-run task: simulate, run batch / std / PL / OC in
lockstep, score) for runs ``0..N-1`` in this process with ``perf_counter`` timers around its
parts, and prints a table of seconds per run: simulation, the shared factors and front end,
the batch MAP's steps, every window's ``update`` and the covariance the runner asks after it
(``marginal_covariances``, for NEES), the rest of the runner's window step, the final
windows' covariances and the scoring. Inclusive times; no profiler overhead.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from swf_gtsam.experiments import montecarlo, runner
from swf_gtsam.front_end import LandmarkFrontEnd
from swf_gtsam.simulation import SimulationConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother

#: (label, owner, attribute): the timed callables.
PARTS: tuple[tuple[str, Any, str], ...] = (
    ("simulation", montecarlo, "simulate"),
    ("shared factors (prepare)", runner.SharedFactors, "prepare"),
    ("front end (process)", LandmarkFrontEnd, "process"),
    ("batch MAP steps", runner.BatchRun, "step"),
    ("batch MAP finish", runner.BatchRun, "finish"),
    ("window steps (all three)", runner._WindowRun, "step"),
    ("  window update", SlidingWindowSmoother, "update"),
    ("  window covariance (NEES)", SlidingWindowSmoother, "marginal_covariances"),
    ("window finish", runner._WindowRun, "finish"),
    ("scoring", montecarlo, "score_run"),
)


@contextmanager
def timed(
    totals: dict[str, float],
    parts: tuple[tuple[str, Any, str], ...] = PARTS,
    clock: Callable[[], float] = time.perf_counter,
    calls: dict[str, int] | None = None,
) -> Iterator[None]:
    """Wrap every part of ``parts`` with a ``clock`` timer adding into ``totals`` (then restore).

    ``calls``, if given, counts the calls of each part.
    """
    saved = []
    for label, owner, name in parts:
        plain = getattr(owner, name)
        saved.append((owner, name, plain))

        def wrapper(
            *args: Any, _plain: Callable[..., Any] = plain, _label: str = label, **kw: Any
        ) -> Any:
            t0 = clock()
            try:
                return _plain(*args, **kw)
            finally:
                totals[_label] += clock() - t0
                if calls is not None:
                    calls[_label] += 1

        setattr(owner, name, wrapper)
    try:
        yield
    finally:
        for owner, name, plain in saved:
            setattr(owner, name, plain)


def profile(runs: int, steps: int | None) -> tuple[dict[str, float], float]:
    """Seconds per run of each part, and of the whole task."""
    config = montecarlo.ExperimentConfig(runs=runs)
    if steps is not None:
        config = dataclasses.replace(config, simulation=SimulationConfig(n_steps=steps))
    totals: dict[str, float] = defaultdict(float)
    t0 = time.perf_counter()
    with timed(totals):
        for run in range(runs):
            montecarlo.simulate_and_score(run, config)
    total = time.perf_counter() - t0
    return {label: totals[label] / runs for label, _, _ in PARTS}, total / runs


def main() -> None:
    """Print (and optionally write) the table."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=1)
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    parts, total = profile(args.runs, args.steps)
    lines = [
        f"simulate_and_score, runs 0..{args.runs - 1}: {total:.2f} s per run (this process)",
        "",
        "| part | s / run | share |",
        "|---|---|---|",
    ]
    lines += [f"| {label} | {s:.2f} | {100 * s / total:.1f}% |" for label, s in parts.items()]
    text = "\n".join(lines)
    print(text)
    if args.out is not None:
        args.out.write_text(text + "\n")


if __name__ == "__main__":
    main()
