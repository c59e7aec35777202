"""``swf-gtsam``: a thin command-line shell over the Python API.

    swf-gtsam simulate --runs 50 --seed 0 --jobs 2 --out DIR [--map-size 0|N|all]
    swf-gtsam dataset victoria-park|utias --out DIR [--half] [--policies std,pl,oc]
                      [--map-size all|N|0]
    swf-gtsam longrun --runs 1000 --seed 0 --jobs 2 --out DIR [--map-size 0|N|all]

Every command is a parser, a ``run(args)`` calling one API function, and one error funnel:
known errors (``SwfError``) print one line and exit 1.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from typing import Any

from swf_gtsam.errors import SwfError

__all__ = ["main", "build_parser"]


def _simulate(args: argparse.Namespace) -> int:
    from swf_gtsam.experiments.montecarlo import ExperimentConfig, run_monte_carlo
    from swf_gtsam.experiments.outputs import write_simulation_outputs
    from swf_gtsam.experiments.runner import WindowConfig
    from swf_gtsam.simulation import SimulationConfig
    from swf_gtsam.stream import MeasurementKind

    sim = SimulationConfig(
        n_steps=args.steps,
        n_landmarks=args.landmarks,
        measurement_kind=MeasurementKind(args.measurement),
        bearing_sigma_deg=args.bearing_sigma_deg,
        range_sigma=args.range_sigma,
    )
    window = dataclasses.replace(
        WindowConfig(),
        max_poses=args.window_poses,
        max_landmarks=args.window_landmarks,
        old_landmark_rule=args.old_landmark_rule,
        solver=args.solver,
        map_size=args.map_size,
    )
    config = ExperimentConfig(
        runs=args.runs,
        seed=args.seed,
        estimators=tuple(args.estimators.split(",")),
        simulation=sim,
        window=window,
    )
    results = run_monte_carlo(config, jobs=args.jobs, progress=not args.quiet)
    paths = write_simulation_outputs(results, args.out)
    for path in paths:
        print(path)
    print((args.out / "table1.md").read_text())
    return 0


def _dataset(args: argparse.Namespace) -> int:
    from swf_gtsam.experiments.real_data import run_dataset_command

    return run_dataset_command(args)


def _longrun(args: argparse.Namespace) -> int:
    from swf_gtsam.experiments.long_runs import run_many
    from swf_gtsam.experiments.runner import WindowConfig
    from swf_gtsam.simulation import SimulationConfig

    def progress(done: int, total: int) -> None:
        if not args.quiet:
            print(f"longrun: {done}/{total} runs", file=sys.stderr, flush=True)

    summary = run_many(
        args.runs,
        args.seed,
        args.out,
        tuple(args.policies.split(",")),
        simulation=SimulationConfig(n_steps=args.steps),
        window=WindowConfig(solver=args.solver, map_size=args.map_size),
        jobs=args.jobs,
        progress=progress,
        start=args.start,
        stop=args.stop,
    )
    print(args.out / "summary.json")
    for policy, entry in summary["policies"].items():
        print(
            f"{policy}: {entry['runs']} runs, {entry['failures']} failures "
            f"{entry['failures_by_type']}, {entry['diverged']} diverged"
        )
    return 0


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of all commands."""
    from pathlib import Path

    parser = argparse.ArgumentParser(prog="swf-gtsam", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)

    from swf_gtsam.experiments.runner import WindowConfig
    from swf_gtsam.window.config import Solver

    default_solver = WindowConfig().solver.value
    solver_option: dict[str, Any] = {
        "default": default_solver,
        "choices": [s.value for s in Solver],
        "help": f"window solver: gn (Gauss-Newton) or lm (default: {default_solver})",
    }

    def map_size_option(p: argparse.ArgumentParser, default: str) -> None:
        from swf_gtsam.window.map import parse_map_size

        def parse(text: str) -> int | None:
            try:
                return parse_map_size(text)
            except SwfError as exc:
                raise argparse.ArgumentTypeError(str(exc)) from exc

        p.add_argument(
            "--map-size",
            type=parse,
            default=parse(default),
            metavar="N|all",
            help="map landmarks kept when they leave the window (0: none, the paper's window; "
            f"all: no limit; default: {default})",
        )

    sim = sub.add_parser("simulate", help="the paper's Monte Carlo study (Table I, Fig. 1)")
    sim.add_argument("--runs", type=int, default=2, help="Monte Carlo runs (paper: 50)")
    sim.add_argument("--seed", type=int, default=0, help="run i uses seed + i")
    sim.add_argument("--jobs", type=int, default=2, help="worker processes")
    sim.add_argument("--out", type=Path, default=Path("out/simulate"), help="output directory")
    sim.add_argument("--steps", type=int, default=1000, help="time steps per run (paper: ~1000)")
    sim.add_argument("--landmarks", type=int, default=50)
    sim.add_argument(
        "--measurement", default="bearing", choices=["bearing", "range", "bearing_range"]
    )
    sim.add_argument("--bearing-sigma-deg", type=float, default=10.0)
    sim.add_argument("--range-sigma", type=float, default=0.1)
    sim.add_argument("--window-poses", type=int, default=20)
    sim.add_argument("--window-landmarks", type=int, default=10)
    sim.add_argument(
        "--old-landmark-rule", default="with_prior", choices=["with_prior", "earliest"]
    )
    sim.add_argument("--solver", **solver_option)
    map_size_option(sim, "0")
    sim.add_argument("--estimators", default="batch,std,pl,oc")
    sim.add_argument("--quiet", action="store_true", help="no progress bar")
    sim.set_defaults(func=_simulate)

    ds = sub.add_parser("dataset", help="real data: Victoria Park or UTIAS (Fig. 2)")
    ds.add_argument("name", choices=["victoria-park", "utias"])
    ds.add_argument("--out", type=Path, default=Path("out/dataset"))
    ds.add_argument("--half", action="store_true", help="Victoria Park: first half (as the paper)")
    ds.add_argument("--policies", default="std,pl,oc")
    ds.add_argument("--data-file", type=Path, default=None)
    ds.add_argument("--max-steps", type=int, default=None)
    ds.add_argument("--subsample", type=int, default=None, help="UTIAS: keep every k-th step")
    ds.add_argument("--quiet", action="store_true")
    map_size_option(ds, "all")
    ds.set_defaults(func=_dataset)

    lr = sub.add_parser("longrun", help="many seeded simulated runs, resumable, failure counts")
    lr.add_argument("--runs", type=int, default=1000, help="runs in the study")
    lr.add_argument("--seed", type=int, default=0, help="run i uses seed + i")
    lr.add_argument(
        "--start", type=int, default=0, help="first run of this process (split a study)"
    )
    lr.add_argument(
        "--stop", type=int, default=None, help="one past the last run of this process"
    )
    lr.add_argument("--jobs", type=int, default=2, help="worker processes")
    lr.add_argument("--out", type=Path, default=Path("out/longrun"), help="output directory")
    lr.add_argument("--steps", type=int, default=1000, help="time steps per run")
    lr.add_argument("--policies", default="std,pl,oc")
    lr.add_argument("--solver", **solver_option)
    map_size_option(lr, "0")
    lr.add_argument("--quiet", action="store_true")
    lr.set_defaults(func=_longrun)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: known errors print one line and exit 1."""
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except SwfError as exc:
        print(f"swf-gtsam: error: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    raise SystemExit(main())
