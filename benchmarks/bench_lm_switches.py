"""Per-step update time with the solver switches of ``SmootherConfig`` off and on, side by side.

Run: ``PYTHONPATH=.:benchmarks python benchmarks/bench_lm_switches.py [--data sim|victoria-park]
[--policy oc] [--steps N] [--repeats 5] [--clock wall|cpu] [--out DIR]``.

The stream is recorded once through the runner with the default window (as
:mod:`profile_update`: the paper's simulation, seed 0, or Victoria Park's first half with every
map landmark kept) and its updates are replayed on fresh smoothers, one per variant: switches
off (the default), each switch alone, all three on. The variants' replays alternate (each
repeat runs every variant once, in a rotated order) so that the machine's load is shared by
all; per step the smallest time over the repeats counts. Printed per variant: the median
``update`` time over all steps, over the steps that bring only an odometry factor and over the
others; linear solves per step; solves skipped; solves ended by a stopping rule. Then, for the
odometry-only steps, the phase timers of :class:`profile_update.PhaseTimers` (median over those
steps of the per-step smallest of 3 timed replays) for the default and for all switches on:
where the time of an odometry step goes. The runner's covariance query after each update
(outside ``update``) is not replayed. ``--clock cpu`` times the variants' steps by the thread's
CPU time (``time.thread_time``: a step preempted by another process does not count, on a
shared machine the steadier clock); the phase timers are wall time either way.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from profile_update import TIMED, PhaseTimers, load, odometry_only, record_updates

from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.config import SOLVER_SWITCHES
from swf_gtsam.window.smoother import SlidingWindowSmoother

Inputs = Sequence[tuple[tuple[Any, ...], dict[str, Any]]]

#: (name, switches on)
VARIANTS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("off (default)", ()),
    *((name, (name,)) for name in SOLVER_SWITCHES),
    ("all on", SOLVER_SWITCHES),
)


def replay(
    policy: str,
    config: WindowConfig,
    inputs: Inputs,
    switches: Sequence[str],
    timers: PhaseTimers | None = None,
    clock: Any = time.perf_counter,
) -> tuple[np.ndarray, list[Any]]:
    """Per step the ``update`` time (s, by ``clock``) and the results, on a fresh smoother."""
    cfg = dataclasses.replace(config.smoother_config(policy), **{s: True for s in switches})
    smoother = SlidingWindowSmoother(config=cfg)
    times = np.zeros(len(inputs))
    results = []
    for k, (args, kwargs) in enumerate(inputs):
        if timers is not None:
            timers.step = k
        t0 = clock()
        results.append(smoother.update(*args, **kwargs))
        times[k] = clock() - t0
    return times, results


def measure(
    data: str, policy: str, steps: int | None, repeats: int, clock: str = "wall"
) -> dict[str, Any]:
    """Timings and solver counts of every variant on one stream (``clock``: wall or cpu)."""
    timer = time.thread_time if clock == "cpu" else time.perf_counter
    stream = load(data, steps)
    config = WindowConfig(map_size=None) if data == "victoria-park" else WindowConfig()
    inputs, _ = record_updates(stream, policy, config)
    odo = odometry_only(inputs)
    n = len(inputs)
    for _, switches in VARIANTS:  # warm-up: compiled kernels, caches
        replay(policy, config, inputs[: min(60, n)], switches)
    best = {name: np.full(n, np.inf) for name, _ in VARIANTS}
    results: dict[str, list[Any]] = {}
    for r in range(repeats):
        order = VARIANTS[r % len(VARIANTS) :] + VARIANTS[: r % len(VARIANTS)]
        for name, switches in order:
            t, res = replay(policy, config, inputs, switches, clock=timer)
            best[name] = np.minimum(best[name], t)
            results[name] = res
    rows = {}
    for name, switches in VARIANTS:
        t, res = best[name], results[name]
        solves = np.array([x.intermediate_steps for x in res], dtype=float)
        rows[name] = {
            "switches": list(switches),
            "median_ms": 1e3 * float(np.median(t)),
            "mean_ms": 1e3 * float(np.mean(t)),
            "odometry_median_ms": 1e3 * float(np.median(t[odo])) if odo.any() else None,
            "other_median_ms": 1e3 * float(np.median(t[~odo])) if (~odo).any() else None,
            "solves_per_step": float(solves.mean()),
            "solves_per_odometry_step": float(solves[odo].mean()) if odo.any() else None,
            "solves_per_other_step": float(solves[~odo].mean()) if (~odo).any() else None,
            "skipped": int(sum(x.solve_skipped for x in res)),
            "stopped_by_rule": int(sum(bool(x.stop_rule) for x in res)),
        }
    phases = {}
    for name, switches in (VARIANTS[0], VARIANTS[-1]):
        per: dict[str, np.ndarray] = {}
        calls: dict[str, int] = {}
        for _ in range(3):
            with PhaseTimers(n) as timers:
                replay(policy, config, inputs, switches, timers)
            for label, t in timers.total.items():
                per[label] = np.minimum(per[label], t) if label in per else t.copy()
            calls = dict(timers.calls)
        phases[name] = {
            label: 1e3 * float(np.median(per[label][odo]))
            for label, *_ in TIMED
            if calls[label] and odo.any()
        }
    return {
        "data": data,
        "policy": policy,
        "steps": n,
        "odometry_only_steps": int(odo.sum()),
        "repeats": repeats,
        "clock": clock,
        "variants": rows,
        "odometry_step_phases_ms": phases,
    }


def markdown(result: dict[str, Any]) -> str:
    """The printed tables."""

    def ms(v: float | None) -> str:
        return "-" if v is None else f"{v:.3f}"

    lines = [
        f"## {result['data']}, {result['policy']}, {result['steps']} steps "
        f"({result['odometry_only_steps']} odometry-only), per step the smallest of "
        f"{result['repeats']} interleaved replays, {result.get('clock', 'wall')} clock",
        "",
        "| switches | all steps median ms | odometry-only median ms | other median ms | "
        "mean ms | solves/step | solves/odometry step | solves/other step | skipped | "
        "ended by a rule |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, row in result["variants"].items():
        lines.append(
            f"| {name} | {ms(row['median_ms'])} | {ms(row['odometry_median_ms'])} | "
            f"{ms(row['other_median_ms'])} | {ms(row['mean_ms'])} | "
            f"{row['solves_per_step']:.3f} | {ms(row['solves_per_odometry_step'])} | "
            f"{ms(row['solves_per_other_step'])} | {row['skipped']} | {row['stopped_by_rule']} |"
        )
    phases = result["odometry_step_phases_ms"]
    names = list(phases)
    if names and phases[names[0]]:
        lines += [
            "",
            "Odometry-only steps, phase timers (inclusive; median over those steps of the "
            "per-step smallest of 3 replays, ms):",
            "",
            "| phase | " + " | ".join(names) + " |",
            "|---|" + "---|" * len(names),
        ]
        labels = [label for label, *_ in TIMED if any(label in phases[n] for n in names)]
        for label in labels:
            cells = " | ".join(ms(phases[n].get(label)) for n in names)
            lines.append(f"| `{label}` | {cells} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", choices=("sim", "victoria-park"), default="sim")
    parser.add_argument("--policy", default="oc")
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--clock", choices=("wall", "cpu"), default="wall")
    parser.add_argument("--out", type=Path, default=None, help="write <data>_<policy>.md/.json")
    args = parser.parse_args(argv)
    result = measure(args.data, args.policy, args.steps, args.repeats, args.clock)
    text = markdown(result)
    print(text)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        stem = f"{args.data}_{args.policy}" + ("_cpu" if args.clock == "cpu" else "")
        (args.out / f"{stem}.md").write_text(text)
        (args.out / f"{stem}.json").write_text(json.dumps(result, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
