"""Our window against GTSAM's incremental smoothers in lockstep, in one process.

Run: ``PYTHONPATH=. python benchmarks/bench_lockstep.py --data sim|victoria-park [--steps N]
[--repeats R] [--ours oc] [--peers NAMES] [--map-size 0|all] [--solver-switch NAME] [--out DIR]``.

Separate processes run minutes apart on a shared machine whose speed drifts, so a ratio of
their medians carries that drift (:mod:`bench_isam2`). Here every estimator's ``update`` inputs
are recorded once (ours through :func:`~swf_gtsam.experiments.runner.run_smoother`, GTSAM's
through :func:`bench_isam2.run_gtsam_robust`: each estimator's own front end and its own initial
values, exactly as in ``bench_isam2.py``), then replayed on fresh instances in lockstep: per step
one ``update`` of each estimator, each timed alone, the order alternating from step to step;
``R`` such rounds, per step the smallest time of the rounds counts. A replay must reproduce the
recorded run (ours: every final estimate bitwise; GTSAM's: the newest pose at every step), else
the entry is an error. Wall and CPU (``time.process_time``) times are both kept: on a loaded
machine a step's wall time also holds its waits for a core. Printed: per-step medians, the
ratios of ours to each peer, the growth (median of the last 10% of steps / the first 10%), and
the medians over the steps whose only factor is the odometry (no observation).

``--ours std,inv`` times several policies side by side (each later one is also divided by the
first); ``--peers ,`` times ours alone.

Defaults: the simulation with the paper's window (20 poses, 10 landmarks) against
``gtsam_incremental_fls`` (and ``isam2``); Victoria Park's first half keeps every map landmark
(``--map-size all``) against ``gtsam_incremental_fls_keep`` (lag 19, every landmark re-stamped at
every step: none expires) and ``isam2``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import bench_isam2 as bench
import numpy as np

from swf_gtsam.errors import SwfError
from swf_gtsam.experiments.runner import WindowConfig, run_smoother
from swf_gtsam.stream import Stream
from swf_gtsam.window.config import SOLVER_SWITCHES
from swf_gtsam.window.map import parse_map_size
from swf_gtsam.window.smoother import SlidingWindowSmoother

#: Default peers per data set (the issue's targets).
DEFAULT_PEERS = {
    "sim": ("gtsam_incremental_fls", "isam2"),
    "victoria-park": ("gtsam_incremental_fls_keep", "isam2"),
}
DEFAULT_MAP_SIZE = {"sim": "0", "victoria-park": "all"}

#: One recorded update: a callable that replays it on a given instance.
Replay = Callable[[Any], None]


class Recorded:
    """One estimator's recorded run: a factory of fresh instances and every step's inputs."""

    def __init__(
        self,
        name: str,
        fresh: Callable[[], Any],
        steps: list[Replay],
        check: Callable[[Any, int], None],
        note: str = "",
    ) -> None:
        self.name = name
        self.fresh = fresh
        self.steps = steps
        self.check = check
        self.note = note


def record_ours(stream: Stream, policy: str, config: WindowConfig) -> Recorded:
    """Our smoother's run through the runner, every ``update``'s arguments recorded."""
    inputs: list[tuple[tuple[Any, ...], dict[str, Any]]] = []
    final: dict[str, Any] = {}

    def recording(plain: Callable[..., Any]) -> Callable[..., Any]:
        def update(self: SlidingWindowSmoother, *args: Any, **kwargs: Any) -> Any:
            inputs.append((args, kwargs))
            final["smoother"] = self
            return plain(self, *args, **kwargs)

        return update

    with bench.wrapped_update(recording):
        run_smoother(stream, policy, config)
    expected = _estimates(final["smoother"])

    def step(args: tuple[Any, ...], kwargs: dict[str, Any]) -> Replay:
        return lambda sm: sm.update(*args, **kwargs)

    def check(sm: SlidingWindowSmoother, k: int) -> None:
        if k == len(inputs) - 1 and _estimates(sm) != expected:
            raise RuntimeError(f"{policy}: the replay does not reproduce the recorded run")

    smoother_config = config.smoother_config(policy)
    return Recorded(
        policy,
        lambda: SlidingWindowSmoother(config=smoother_config),
        [step(a, kw) for a, kw in inputs],
        check,
    )


def _estimates(sm: SlidingWindowSmoother) -> list[tuple[int, bytes]]:
    return [(k, sm.calculateEstimateVector(k).tobytes()) for k in sorted(sm.state.estimate)]


def record_gtsam(stream: Stream, name: str, config: WindowConfig) -> Recorded:
    """A GTSAM estimator's run of ``bench_isam2`` (its own front end), inputs recorded."""
    inputs: list[tuple[Any, Any, dict[int, float]]] = []
    plain = bench.GtsamEstimator.update

    def recording(self: bench.GtsamEstimator, graph: Any, values: Any, stamps: Any) -> None:
        inputs.append((graph, values, dict(stamps)))
        plain(self, graph, values, stamps)

    bench.GtsamEstimator.update = recording  # type: ignore[method-assign]
    try:
        out = bench.run_gtsam_robust(stream, name, config)
    finally:
        bench.GtsamEstimator.update = plain  # type: ignore[method-assign]
    factorization = "QR" if out["note"].startswith("QR") else "CHOLESKY"
    if factorization == "QR":  # the Cholesky attempt's inputs came first
        inputs = inputs[len(inputs) - len(stream) :]
    latest = np.asarray(out["latest"], dtype=float)

    def step(graph: Any, values: Any, stamps: dict[int, float]) -> Replay:
        return lambda est: est.update(graph, values, stamps)

    def check(est: bench.GtsamEstimator, k: int) -> None:
        pose = est.estimate().atPose2(bench.pose_key(k))
        if not np.array_equal([pose.x(), pose.y(), pose.theta()], latest[k]):
            raise RuntimeError(f"{name}: the replay leaves the recorded run at step {k}")

    return Recorded(
        name,
        lambda: bench.GtsamEstimator(name, config, factorization),
        [step(*i) for i in inputs],
        check,
        out["note"],
    )


def lockstep(
    recorded: Sequence[Recorded], repeats: int, warmup: int, block: int = 1
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Per estimator, per step the smallest wall and CPU ``update`` time of ``repeats`` rounds.

    Each round replays every estimator on a fresh instance, ``block`` steps of each at a time
    (each step timed alone), in an order that alternates from block to block (and is reversed
    every other round). A warm-up round over the first ``warmup`` steps runs first. The CPU
    time (``time.process_time``) is the process's own: on a loaded machine a wall time also
    holds the waits for a core. With ``block = 1`` every update follows another estimator's, so
    it starts with the other's data in the caches; a larger block times runs of an estimator's
    own steps, as a user who runs one estimator sees them, while still alternating within
    seconds.
    """
    if block < 1:
        raise ValueError(f"block must be >= 1, got {block}")
    n = len(recorded[0].steps)
    wall = {r.name: np.full(n, np.inf) for r in recorded}
    cpu = {r.name: np.full(n, np.inf) for r in recorded}
    for rnd in range(repeats + 1):
        length = min(warmup, n) if rnd == 0 else n
        instances = [r.fresh() for r in recorded]
        pairs = list(zip(recorded, instances, strict=True))
        for b, start in enumerate(range(0, length, block)):
            order = pairs if (b + rnd) % 2 == 0 else pairs[::-1]
            for rec, inst in order:
                for k in range(start, min(start + block, length)):
                    c0, t0 = time.process_time(), time.perf_counter()
                    rec.steps[k](inst)
                    dt, dc = time.perf_counter() - t0, time.process_time() - c0
                    if rnd > 0:
                        wall[rec.name][k] = min(wall[rec.name][k], dt)
                        cpu[rec.name][k] = min(cpu[rec.name][k], dc)
                        rec.check(inst, k)
    return wall, cpu


def odometry_only(stream: Stream) -> np.ndarray:
    """Steps whose only factor is the odometry: no observation (the first step has a prior)."""
    out = np.array([not step.observations for step in stream.steps], dtype=bool)
    out[0] = False
    return out


def summarize(times: dict[str, np.ndarray], odo: np.ndarray) -> dict[str, dict[str, float]]:
    """Medians (all steps, first / last 10%, odometry-only steps) per estimator, in seconds."""
    out = {}
    for name, t in times.items():
        tenth = max(1, len(t) // 10)
        out[name] = {
            "median_s": float(np.median(t)),
            "first10_median_s": float(np.median(t[:tenth])),
            "last10_median_s": float(np.median(t[-tenth:])),
            "odometry_only_median_s": float(np.median(t[odo])) if odo.any() else float("nan"),
            "odometry_only_steps": int(odo.sum()),
            "total_s": float(np.sum(t)),
        }
    return out


def markdown(result: dict[str, Any]) -> str:
    """The wall and CPU tables and the ratios of ours to each peer."""
    lines = [
        f"# Lockstep: {result['data']} ({result['steps']} steps), map size {result['map_size']}",
        "",
        f"Per step the smallest `update` time of {result['repeats']} lockstep rounds (one process, "
        f"{result.get('block', 1)} update(s) of each estimator at a time, order alternating), ms: "
        "wall time, then the process's CPU time (no waits for a core).",
    ]
    for title, key in (("Wall time", "scores"), ("CPU time", "cpu_scores")):
        lines += ["", f"## {title}", ""]
        lines += _table(result, result[key], result[key.replace("scores", "ratios")])
    return "\n".join(lines) + "\n"


def _table(
    result: dict[str, Any], s: dict[str, dict[str, float]], ratio_rows: list[tuple[str, float]]
) -> list[str]:
    lines = [
        "| estimator | median | first 10% | last 10% | last/first | odometry-only steps "
        "| total (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, v in s.items():
        note = result["notes"].get(name)
        label = f"{name} ({note})" if note else name
        lines.append(
            f"| {label} | {1e3 * v['median_s']:.3f} | {1e3 * v['first10_median_s']:.3f} | "
            f"{1e3 * v['last10_median_s']:.3f} | "
            f"{v['last10_median_s'] / v['first10_median_s']:.2f} | "
            f"{1e3 * v['odometry_only_median_s']:.3f} ({v['odometry_only_steps']}) | "
            f"{v['total_s']:.2f} |"
        )
    lines += ["", "| ratio (medians) | value |", "|---|---|"]
    for label, value in ratio_rows:
        lines.append(f"| {label} | {value:.2f} |")
    return lines


def ratios(
    scores: dict[str, dict[str, float]], ours: Sequence[str], peers: Sequence[str]
) -> list[tuple[str, float]]:
    """Ours / each peer (all steps and odometry-only steps), ours / the first of ours, growth.

    With several of ours (e.g. ``--ours std,inv``) each later one is also divided by the first
    (issue 19's cost target is inv's median over std's, in the same run).
    """
    out = []
    for o in ours[1:]:
        out.append((f"{o} / {ours[0]}", scores[o]["median_s"] / scores[ours[0]]["median_s"]))
    for o in ours:
        for p in peers:
            out.append((f"{o} / {p}", scores[o]["median_s"] / scores[p]["median_s"]))
            if scores[o]["odometry_only_steps"]:
                out.append(
                    (
                        f"{o} / {p}, odometry-only steps",
                        scores[o]["odometry_only_median_s"] / scores[p]["odometry_only_median_s"],
                    )
                )
    for name, v in scores.items():
        out.append((f"{name} last10 / first10", v["last10_median_s"] / v["first10_median_s"]))
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", choices=("sim", "victoria-park"), default="sim")
    parser.add_argument("--steps", type=int, default=None, help="use the first N steps")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--ours", default="oc", help="comma-separated policies")
    parser.add_argument("--peers", default=None, help="comma-separated GTSAM estimators")
    parser.add_argument("--map-size", default=None, help="ours: N or 'all' (default per data)")
    parser.add_argument(
        "--solver-switch",
        action="append",
        default=[],
        choices=SOLVER_SWITCHES,
        help="turn a per-step solver switch of SmootherConfig on in our windows (repeatable)",
    )
    parser.add_argument(
        "--iterations",
        type=int,
        default=None,
        help="ours: solver iterations per update at most (default: the window's); 1 does about "
        "the work of GTSAM's incremental smoothers, one relinearization step per update",
    )
    parser.add_argument(
        "--block",
        type=int,
        default=1,
        help="steps of one estimator before the next one's (default 1: strict alternation)",
    )
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    if args.iterations is not None and args.iterations < 1:
        parser.error("--iterations must be >= 1")
    if args.block < 1:
        parser.error("--block must be >= 1")
    try:
        map_size = parse_map_size(args.map_size or DEFAULT_MAP_SIZE[args.data])
    except SwfError as exc:
        parser.error(f"--map-size: {exc}")
    ours = [p for p in args.ours.split(",") if p]
    peers = [p for p in (args.peers.split(",") if args.peers else DEFAULT_PEERS[args.data]) if p]
    for name in peers:
        if name not in bench.ESTIMATORS or name in ("std", "pl", "oc", "batch"):
            parser.error(f"unknown GTSAM estimator {name!r}")
    stream = bench.load_stream(args.data, args.steps)
    config = dataclasses.replace(
        bench.bench_config(map_size), solver_switches=tuple(args.solver_switch)
    )
    if args.iterations is not None:
        config = dataclasses.replace(config, iterations=args.iterations)
    print(f"[lockstep] recording {', '.join(ours + peers)} ...", file=sys.stderr, flush=True)
    recorded = [record_ours(stream, p, config) for p in ours]
    recorded += [record_gtsam(stream, p, config) for p in peers]
    print(f"[lockstep] {args.repeats} rounds ...", file=sys.stderr, flush=True)
    wall, cpu = lockstep(recorded, args.repeats, bench.WARMUP_STEPS, args.block)
    odo = odometry_only(stream)
    scores, cpu_scores = summarize(wall, odo), summarize(cpu, odo)
    result: dict[str, Any] = {
        "data": args.data,
        "steps": len(stream),
        "map_size": "all" if map_size is None else map_size,
        "repeats": args.repeats,
        "block": args.block,
        "window": config.as_dict(),
        "blas_threads": {v: os.environ.get(v) for v in bench._BLAS_ENV},
        "notes": {r.name: r.note for r in recorded if r.note},
        "scores": scores,
        "ratios": ratios(scores, ours, peers),
        "cpu_scores": cpu_scores,
        "cpu_ratios": ratios(cpu_scores, ours, peers),
    }
    text = markdown(result)
    print(text)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "lockstep.json").write_text(json.dumps(result, indent=2) + "\n")
        (args.out / "lockstep.md").write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
