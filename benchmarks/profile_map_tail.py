"""Where an ``update`` spends its time late in a run with the map kept (cProfile of the tail).

Run: ``PYTHONPATH=. python benchmarks/profile_map_tail.py --data victoria-park-full
[--tail 1000] [--way conditional|full] [--policy oc] [--top 25] [--out FILE]``.

The runner's run is recorded (:func:`bench_map_fold.record`, the map held ``--way``), the
first steps are replayed unprofiled, and the last ``--tail`` steps under cProfile (``update``
only: no covariance, no front end). Printed: the map's size, the window prior's columns, the
CPU time per step without the profiler (a second replay of the tail) and the profile's top
functions by own time.
"""

from __future__ import annotations

import argparse
import cProfile
import io
import pstats
import sys
import time
from pathlib import Path

import bench_isam2 as bench
from bench_map_fold import WAYS, record


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="victoria-park-full")
    parser.add_argument("--tail", type=int, default=1000)
    parser.add_argument("--way", choices=tuple(WAYS), default="conditional")
    parser.add_argument("--policy", default="oc")
    parser.add_argument("--top", type=int, default=25)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    stream = bench.load_stream(args.data, None)
    rec = record(stream, args.policy, args.way)
    start = max(0, len(rec.steps) - args.tail)
    lines = [f"{args.data}, {args.policy}, map held: {args.way}, steps {start}-{len(rec.steps)}"]
    timings = []
    for profiled in (False, True):
        sm = rec.fresh()
        for step in rec.steps[:start]:
            step(sm)
        if not profiled:
            st = sm.state
            prior = st.solve_prior()
            cols = 0 if prior is None else prior.information.shape[0]
            lines.append(
                f"map landmarks at the tail's start: {len(st.map_keys)}; "
                f"window prior {cols} columns"
            )
            c0 = time.process_time()
            for step in rec.steps[start:]:
                step(sm)
            timings.append((time.process_time() - c0) / (len(rec.steps) - start))
            continue
        prof = cProfile.Profile()
        prof.enable()
        for step in rec.steps[start:]:
            step(sm)
        prof.disable()
    lines.append(f"CPU per update over the tail (no profiler): {1e3 * timings[0]:.3f} ms")
    text = io.StringIO()
    pstats.Stats(prof, stream=text).sort_stats("tottime").print_stats(args.top)
    body = text.getvalue().replace(str(Path.cwd()) + "/", "")
    out = "\n".join(lines) + "\n\n" + body
    print(out)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
