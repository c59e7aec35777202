"""Why an update takes more than one linear solve: the pattern of its LM trials.

Run: ``PYTHONPATH=.:benchmarks python benchmarks/lm_chains.py [--data victoria-park|sim]
[--policy oc] [--steps N] [--option NAME ...] [--top 12]``.

The stream is recorded through the runner (as :mod:`profile_update`; Victoria Park's first
half with every map landmark kept) and replayed on a fresh smoother whose solver functions are
observed (``window_system``, ``solve_damped``, ``window_error``; nothing they compute changes). Each
update's trials are written as a pattern, one letter per linear solve: ``A`` accepted, ``R``
rejected with an error change of at least ``relative_error_tol * error`` (LM raises lambda and
tries again), ``r`` rejected by less (GTSAM's stop: the solve ends converged). Printed: the most
frequent patterns of the odometry-only updates and of the others; for the odometry-only
updates, the *chains* (4 or more trials) and how they relate to the previous update (did it
also end in a chain, at which lambda); solves per odometry-only update in the first and last
10% of the run. ``--option`` switches a boolean ``SmootherConfig`` field on for the replay.
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
from typing import Any

import numpy as np
from profile_update import load, odometry_only, record_updates

from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window import solver
from swf_gtsam.window.smoother import SlidingWindowSmoother

#: An odometry-only update with at least this many trials is a chain.
CHAIN = 4


def trials(policy: str, config: WindowConfig, inputs: Any, options: dict[str, bool]) -> list[Any]:
    """Per update: the list of trials ``(lambda, error before, error after)``."""
    out: list[list[tuple[float, float, float]]] = []
    last: dict[str, Any] = {}
    plain_system, plain_damped, plain_error = (
        solver.window_system, solver.solve_damped, solver.window_error)  # fmt: skip

    def window_system(*args: Any, **kwargs: Any) -> Any:
        result = plain_system(*args, **kwargs)
        last["error"] = result[2]
        return result

    def solve_damped(layout: Any, H: np.ndarray, lam: float, *rhs: np.ndarray) -> np.ndarray:
        last["lam"] = lam
        return plain_damped(layout, H, lam, *rhs)

    def window_error(*args: Any) -> float:
        e = plain_error(*args)
        if "lam" in last:  # a trial: a damped solve followed by its error
            out[-1].append((last.pop("lam"), last["error"], e))
        return e

    cfg = dataclasses.replace(config.smoother_config(policy), **options)
    sm = SlidingWindowSmoother(config=cfg)
    solver.window_system, solver.solve_damped, solver.window_error = (
        window_system, solve_damped, window_error)  # fmt: skip
    try:
        for args, kwargs in inputs:
            out.append([])
            sm.update(*args, **kwargs)
    finally:
        solver.window_system, solver.solve_damped, solver.window_error = (
            plain_system, plain_damped, plain_error)  # fmt: skip
    return out


def pattern(steps: list[tuple[float, float, float]], rel_tol: float) -> str:
    """``A`` / ``R`` / ``r`` per trial (an accepted trial's error is the next trials' base)."""
    letters = []
    current = None
    for _, before, after in steps:
        current = before if current is None else current
        if after <= current:
            letters.append("A")
            current = after
        elif abs(current - after) < rel_tol * current:
            letters.append("r")
        else:
            letters.append("R")
    return "".join(letters)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", choices=("sim", "victoria-park"), default="victoria-park")
    parser.add_argument("--policy", default="oc")
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--option", action="append", default=[])
    parser.add_argument("--top", type=int, default=12)
    args = parser.parse_args(argv)
    stream = load(args.data, args.steps)
    config = WindowConfig(map_size=None) if args.data == "victoria-park" else WindowConfig()
    inputs, _ = record_updates(stream, args.policy, config)
    odo = odometry_only(inputs)
    rel_tol = config.smoother_config(args.policy).relative_error_tol
    out = trials(args.policy, config, inputs, {o: True for o in args.option})
    pats = [pattern(t, rel_tol) for t in out]
    n_trials = np.array([len(t) for t in out])
    final_lam = np.array([t[-1][0] if t else np.nan for t in out])
    print(
        f"## {args.data} {args.policy} options {args.option or 'none'}: {len(out)} updates, "
        f"{int(odo.sum())} odometry-only"
    )
    for label, mask in (("odometry-only", odo), ("other", ~odo)):
        counts = collections.Counter(p for p, m in zip(pats, mask, strict=True) if m)
        top = ", ".join(f"{p or '-'} {c}" for p, c in counts.most_common(args.top))
        print(f"{label}: solves/update {n_trials[mask].mean():.3f}; patterns: {top}")
    chain = odo & (n_trials >= CHAIN)
    rejected_only = np.array([set(p) <= {"R", "r"} for p in pats])
    prev_n = np.concatenate([[0], n_trials[:-1]])
    prev_lam = np.concatenate([[np.nan], final_lam[:-1]])
    print(
        f"odometry-only chains (>= {CHAIN} trials): {int(chain.sum())} updates, "
        f"{int(n_trials[chain].sum())} of the {int(n_trials[odo].sum())} odometry-only trials; "
        f"no trial accepted (estimate unchanged) {int((chain & rejected_only).sum())}; "
        f"after an update that took >= {CHAIN} trials {int((chain & (prev_n >= CHAIN)).sum())}; "
        "ending at the previous update's last lambda "
        f"{int((chain & (final_lam == prev_lam)).sum())}"
    )
    q = len(out) // 10
    for label, part in (("first 10%", slice(0, q)), ("last 10%", slice(len(out) - q, None))):
        o = odo[part]
        print(
            f"{label}: solves per odometry-only update {n_trials[part][o].mean():.3f}, "
            f"chains {chain[part][o].mean():.1%}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
