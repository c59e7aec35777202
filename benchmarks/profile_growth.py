"""What grows in an ``update``: cProfile of the first and the last tenth of a run, side by side.

Run: ``PYTHONPATH=. python benchmarks/profile_growth.py [--data victoria-park]
[--policy oc] [--map-size all] [--fraction 0.1] [--top 30] [--out FILE]``.

The runner's run is recorded (``bench_lockstep.record_ours``), replayed once to warm up and
once under cProfile, and the functions' own time per step (``tottime``) over the first and
over the last ``--fraction`` of the steps is printed with their calls per step, sorted by the
growth (last minus first). A function whose time grows with the map, the landmarks or the steps
stands at the top.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
from pathlib import Path

import bench_isam2 as bench
import bench_lockstep as lock


def _own_times(prof: cProfile.Profile) -> dict[str, tuple[float, int]]:
    stats = pstats.Stats(prof).stats  # type: ignore[attr-defined]
    out = {}
    for (file, line, name), (_cc, nc, tt, _ct, _callers) in stats.items():
        short = f"{Path(file).name}:{line}({name})"
        out[short] = (tt, nc)
    return out


def main(argv: list[str] | None = None) -> int:
    """Command line entry point."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="victoria-park")
    parser.add_argument("--policy", default="oc")
    parser.add_argument("--map-size", default="all")
    parser.add_argument("--fraction", type=float, default=0.1)
    parser.add_argument("--top", type=int, default=30)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    map_size = None if args.map_size == "all" else int(args.map_size)
    stream = bench.load_stream(args.data, None)
    rec = lock.record_ours(stream, args.policy, bench.bench_config(map_size))
    n = len(rec.steps)
    k = max(1, int(args.fraction * n))
    sm = rec.fresh()
    for step in rec.steps:  # warm: kernels compiled, caches filled, imports done
        step(sm)
    sm = rec.fresh()
    parts = {}
    for i, step in enumerate(rec.steps):
        first, last = i < k, i >= n - k
        if first or last:
            prof = parts.setdefault("first" if first else "last", cProfile.Profile())
            prof.enable()
            step(sm)
            prof.disable()
        else:
            step(sm)
    a, b = _own_times(parts["first"]), _own_times(parts["last"])
    rows = []
    for name in a.keys() | b.keys():
        ta, na = a.get(name, (0.0, 0))
        tb, nb = b.get(name, (0.0, 0))
        rows.append((tb - ta, name, ta, na, tb, nb))
    rows.sort(reverse=True)
    tot_a = sum(t for t, _ in a.values()) / k
    tot_b = sum(t for t, _ in b.values()) / k
    lines = [
        f"{args.data}, {args.policy}, map {args.map_size}, steps {n}, first/last {k} steps",
        f"profiled own time per step: first {1e3 * tot_a:.3f} ms, last {1e3 * tot_b:.3f} ms",
        f"{'grows (us/step)':>15} {'first us':>9} {'calls':>7} {'last us':>9} {'calls':>7}"
        "  function",
    ]
    for d, name, ta, na, tb, nb in rows[: args.top]:
        lines.append(
            f"{1e6 * d / k:15.2f} {1e6 * ta / k:9.2f} {na / k:7.2f} {1e6 * tb / k:9.2f} "
            f"{nb / k:7.2f}  {name}"
        )
    out = "\n".join(lines)
    print(out)
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.out).write_text(out + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
