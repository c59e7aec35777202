"""The map carried as a conditional against the full prior's elimination, in lockstep.

Run: ``PYTHONPATH=. python benchmarks/bench_map_fold.py --data victoria-park|victoria-park-full
[--steps N] [--repeats R] [--policy oc] [--out DIR]``.

One policy, every map landmark kept (``map_size=None``), two ways of holding the map
(``swf_gtsam.window.map_conditional.FACTORED_MAP``): ``conditional`` (the window's prior and the
map's conditional, updated by low-rank terms) and ``full`` (the full prior folded and its map
block eliminated every step). Each way's ``update`` inputs are recorded through the runner
under that way (the runner's front end reads the estimates, so the two streams of inputs agree
only to rounding), then replayed in lockstep as :mod:`bench_lockstep` does (per step the
smallest of ``R`` rounds, order alternating). Printed: per-step medians, first / last 10%, their
ratio (growth), and ``conditional / full``; also the largest difference of the final estimates.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import bench_isam2 as bench
import bench_lockstep as lock
import numpy as np

from swf_gtsam.window import map_conditional

WAYS = {"conditional": True, "full": False}


def record(stream: Any, policy: str, way: str) -> lock.Recorded:
    """The runner's run with the map held one ``way``; the replay holds it the same way."""
    flag = WAYS[way]
    map_conditional.FACTORED_MAP = flag
    try:
        rec = lock.record_ours(stream, policy, bench.bench_config(None))
    finally:
        map_conditional.FACTORED_MAP = True

    def held(step: Callable[[Any], None]) -> Callable[[Any], None]:
        def replay(sm: Any) -> None:
            map_conditional.FACTORED_MAP = flag
            try:
                step(sm)
            finally:
                map_conditional.FACTORED_MAP = True

        return replay

    return lock.Recorded(way, rec.fresh, [held(s) for s in rec.steps], rec.check)


def final_estimates(rec: lock.Recorded) -> dict[int, np.ndarray]:
    """The estimates after replaying every step once."""
    sm = rec.fresh()
    for step in rec.steps:
        step(sm)
    return {k: sm.calculateEstimateVector(k) for k in sm.state.estimate}


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", choices=("victoria-park", "victoria-park-full"))
    parser.add_argument("--steps", type=int, default=None, help="use the first N steps")
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--policy", default="oc")
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    if args.data is None:
        parser.error("--data is required")
    stream = bench.load_stream(args.data, args.steps)
    recorded = [record(stream, args.policy, way) for way in WAYS]
    a, b = (final_estimates(r) for r in recorded)
    moved = max(float(np.max(np.abs(a[k] - b[k]))) for k in a.keys() & b.keys())
    wall, cpu = lock.lockstep(recorded, args.repeats, warmup=min(200, len(stream)))
    odo = lock.odometry_only(stream)
    result: dict[str, Any] = {
        "data": args.data,
        "steps": len(stream),
        "policy": args.policy,
        "repeats": args.repeats,
        "final_estimates_same_keys": a.keys() == b.keys(),
        "final_estimates_max_abs_difference": moved,
        "wall": lock.summarize(wall, odo),
        "cpu": lock.summarize(cpu, odo),
    }
    lines = [f"{args.data}, {len(stream)} steps, {args.policy}, map kept, R={args.repeats}"]
    for clock in ("wall", "cpu"):
        s = result[clock]
        for way in WAYS:
            m = s[way]
            growth = m["last10_median_s"] / m["first10_median_s"]
            lines.append(
                f"  {clock} {way:12s} median {1e3 * m['median_s']:.3f} ms, first 10% "
                f"{1e3 * m['first10_median_s']:.3f}, last 10% {1e3 * m['last10_median_s']:.3f} "
                f"(growth {growth:.2f}), odometry-only {1e3 * m['odometry_only_median_s']:.3f}"
            )
        lines.append(
            f"  {clock} conditional / full: median "
            f"{s['conditional']['median_s'] / s['full']['median_s']:.2f}, last 10% "
            f"{s['conditional']['last10_median_s'] / s['full']['last10_median_s']:.2f}"
        )
    lines.append(f"  final estimates: largest difference {moved:.3g}")
    text = "\n".join(lines)
    print(text)
    if args.out:
        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        result["load_average"] = os.getloadavg()
        (out / "results.json").write_text(json.dumps(result, indent=2))
        (out / "summary.txt").write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
