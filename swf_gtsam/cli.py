"""swf-gtsam: the paper's studies from the command line (a thin shell over the Python API).

    swf-gtsam simulate --runs 50 --seed 0 --jobs 2 --out DIR [--map-size 0|N|all]
                       [--iterations N] [--max-update-step X]
    swf-gtsam dataset victoria-park|utias --out DIR [--half] [--policies std,pl,oc]
                      [--map-size all|N|0] [--iterations N] [--max-update-step X]
    swf-gtsam longrun --runs 1000 --seed 0 --jobs 2 --out DIR [--map-size 0|N|all]
                      [--iterations N] [--max-update-step X]

``--iterations N`` caps the windows' solver iterations per update (default 10, the study's);
a smaller cap moves results (benchmarks/results/README.md, issue 22). ``--max-update-step X``
caps one update's total change of any position (m) / heading (rad) in the windows (default:
the policy's, 0.5 for inv and none for std / PL / OC; ``inf``: none;
``SmootherConfig.max_update_step``).

Every command checks its inputs and its output directory before it computes anything, then
calls one API function. One error funnel: a user mistake (``SwfError``, a file-system error)
prints one line ``swf-gtsam: error: <ErrorName>: <message>`` and exits 1; Ctrl-C exits 130.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from swf_gtsam.errors import ConfigurationError, SwfError

__all__ = ["main", "build_parser"]

_DESCRIPTION = (
    "Observability-constrained sliding-window filter for planar SLAM on GTSAM (Huang, "
    "Mourikis, Roumeliotis, IROS 2011): the paper's simulation study, real data, long runs."
)
_EPILOG = (
    "Estimators: 'batch' is the batch MAP reference; 'std', 'pl', 'oc' are the window's "
    "linearization policies (standard, prior linearization, observability-constrained); 'inv' "
    "(invariant error coordinates, not run by default) may be added to any list. "
    "Run 'swf-gtsam COMMAND --help' for a command's options."
)


def _csv(text: str) -> tuple[str, ...]:
    return tuple(part.strip() for part in text.split(",") if part.strip())


def _simulate(args: argparse.Namespace) -> int:
    from swf_gtsam.experiments.files import prepare_output_dir
    from swf_gtsam.experiments.montecarlo import ExperimentConfig, run_monte_carlo
    from swf_gtsam.experiments.outputs import SIMULATION_FILES, write_simulation_outputs
    from swf_gtsam.experiments.runner import WindowConfig
    from swf_gtsam.simulation import SimulationConfig
    from swf_gtsam.stream import MeasurementKind

    if args.jobs < 1:
        raise ConfigurationError(f"--jobs must be >= 1, got {args.jobs}")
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
        hold_new_landmarks=args.hold_new_landmarks,
        runaway_guard=args.runaway_guard,
        solver_switches=tuple(args.solver_switch),
        iterations=args.iterations,
        max_update_step=args.max_update_step,
    )
    config = ExperimentConfig(
        runs=args.runs,
        seed=args.seed,
        estimators=_csv(args.estimators),
        simulation=sim,
        window=window,
    )
    prepare_output_dir(args.out, SIMULATION_FILES)
    runs_dir = prepare_output_dir(args.out / "runs")
    results = run_monte_carlo(config, jobs=args.jobs, progress=not args.quiet, runs_dir=runs_dir)
    paths = write_simulation_outputs(results, args.out)
    for path in paths:
        print(path)
    print((args.out / "table1.md").read_text())
    return 0


def _dataset_window(args: argparse.Namespace) -> Any:
    """The data set's default window with the options the command line gave."""
    from swf_gtsam.experiments.real_data import default_window

    window = dataclasses.replace(
        default_window(args.name),
        map_size=args.map_size,
        runaway_guard=args.runaway_guard,
        solver_switches=tuple(args.solver_switch),
        iterations=args.iterations,
        max_update_step=args.max_update_step,
    )
    if args.window_poses is not None:
        window = dataclasses.replace(window, max_poses=args.window_poses)
    if args.window_landmarks != "default":
        window = dataclasses.replace(window, max_landmarks=args.window_landmarks)
    return window


def _dataset(args: argparse.Namespace) -> int:
    from swf_gtsam.datasets.utias import check_data_file, resolve_utias_path
    from swf_gtsam.experiments.files import prepare_output_dir
    from swf_gtsam.experiments.real_data import (
        DATASET_FILES,
        run_dataset_with_records,
        summary_lines,
        write_dataset_outputs,
    )

    if args.name == "utias":
        resolve_utias_path(args.data_file)  # the file the run will read, or the error now
    elif args.data_file is not None:
        check_data_file(args.data_file)
    prepare_output_dir(args.out, DATASET_FILES)
    results, records = run_dataset_with_records(
        args.name,
        half=args.half,
        policies=_csv(args.policies),
        data_file=args.data_file,
        max_steps=args.max_steps,
        subsample=args.subsample,
        window=_dataset_window(args),
        progress=not args.quiet,
    )
    for path in write_dataset_outputs(results, records, args.out):
        print(path)
    print("\n".join(summary_lines(results)))
    return 0


def _longrun(args: argparse.Namespace) -> int:
    from swf_gtsam.experiments.long_runs import run_many
    from swf_gtsam.experiments.runner import WindowConfig
    from swf_gtsam.simulation import SimulationConfig

    summary = run_many(
        args.runs,
        args.seed,
        args.out,
        _csv(args.policies),
        simulation=SimulationConfig(n_steps=args.steps),
        window=WindowConfig(
            solver=args.solver,
            map_size=args.map_size,
            runaway_guard=args.runaway_guard,
            iterations=args.iterations,
            max_update_step=args.max_update_step,
        ),
        jobs=args.jobs,
        progress=not args.quiet,
        start=args.start,
        stop=args.stop,
    )
    print(args.out / "summary.json")
    for policy, entry in summary["policies"].items():
        print(
            f"{policy}: {entry['runs']} runs, {entry['failures']} failures "
            f"{entry['failures_by_type']}, {entry['diverged']} diverged, "
            f"{entry['runaway_drops']} runaway drops in {entry['runs_with_runaway_drops']} runs"
        )
    return 0


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("swf-gtsam")
    except PackageNotFoundError:  # run from a source tree that is not installed
        from swf_gtsam import __version__

        return __version__


class _Formatter(argparse.ArgumentDefaultsHelpFormatter):
    """Every option's help ends with its default."""


def _landmark_cap(text: str) -> int | str | None:
    """``--window-landmarks``: a positive count, ``none`` (no cap) or ``default``."""
    if text in ("none", "default"):
        return None if text == "none" else text
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive count or 'none', got {text!r}")
    return value


def _iteration_cap(text: str) -> int:
    """``--iterations``: an integer >= 1."""
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected an integer >= 1, got {text!r}")
    return value


def _update_cap(text: str) -> float:
    """``--max-update-step``: a number > 0, or ``inf`` (no cap)."""
    try:
        value = float(text)
    except ValueError:
        value = 0.0
    if not value > 0:  # NaN fails too
        raise argparse.ArgumentTypeError(f"expected a number > 0 or inf, got {text!r}")
    return value


def _command(sub: Any, name: str, help_text: str, description: str) -> argparse.ArgumentParser:
    parser: argparse.ArgumentParser = sub.add_parser(
        name, help=help_text, description=description, formatter_class=_Formatter
    )
    return parser


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of all commands."""
    from swf_gtsam.experiments.runner import WindowConfig
    from swf_gtsam.window.config import Solver

    parser = argparse.ArgumentParser(
        prog="swf-gtsam", description=_DESCRIPTION, epilog=_EPILOG, formatter_class=_Formatter
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    solver_option: dict[str, Any] = {
        "default": WindowConfig().solver.value,
        "choices": [s.value for s in Solver],
        "help": "window solver: lm (Levenberg-Marquardt) or gn (Gauss-Newton)",
    }

    def map_size_option(p: argparse.ArgumentParser, default: str) -> None:
        from swf_gtsam.window.map import parse_map_size

        def parse(text: str) -> int | None:
            try:
                return parse_map_size(text)
            except SwfError as exc:
                raise argparse.ArgumentTypeError(str(exc)) from exc

        # a string default goes through ``type`` too, and --help shows it as given
        p.add_argument(
            "--map-size",
            type=parse,
            default=default,
            metavar="N|all",
            help="map landmarks kept when they leave the window (0: none, the paper's window; "
            "all: no limit)",
        )

    quiet_help = "no warm-up message and no progress bar (stderr)"

    def runaway_guard_option(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--runaway-guard",
            action="store_true",
            help="the windows take a landmark that runs away out with its factors (its step "
            "hits the limit or its residuals fail a 0.999 chi-square gate in 3 consecutive "
            "iterations); it may re-enter as a new track",
        )

    def iterations_option(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--iterations",
            type=_iteration_cap,
            default=WindowConfig().iterations,
            metavar="N",
            help="the windows' solver iterations per update at most (a solve that reaches the "
            "cap stops there, unconverged unless that iteration met the tolerances; below the "
            "default it moves results; the batch MAP is not capped)",
        )

    def update_cap_option(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--max-update-step",
            type=_update_cap,
            default=WindowConfig().max_update_step,
            metavar="X",
            help="the windows' total change of any position (m) / heading (rad) in one update "
            "at most (a step that would pass it is scaled down and ends the update, "
            "unconverged; the next update continues; default: the policy's, 0.5 for inv and "
            "none for std, pl, oc; inf: no cap)",
        )

    def solver_switch_option(p: argparse.ArgumentParser) -> None:
        from swf_gtsam.window.config import SOLVER_SWITCHES

        p.add_argument(
            "--solver-switch",
            action="append",
            default=[],
            choices=SOLVER_SWITCHES,
            help="turn a per-step solver switch of SmootherConfig on in the windows "
            "(repeatable; off by default, they move results at the solver's tolerance)",
        )

    sim = _command(
        sub,
        "simulate",
        "the paper's Monte Carlo study (Table I, Fig. 1)",
        "The paper's simulation: a robot on a 16 m circle among 50 landmarks, bearing "
        "measurements; every run goes to the batch MAP and the three window policies in "
        "lockstep. Writes OUT/runs/run_<i>.json as each run ends, then OUT/results.json, "
        "table1.md, fig1_nees.png, fig1_rmse.png. "
        "The defaults (2 runs) are a quick check; the paper's study is --runs 50.",
    )
    sim.add_argument("--runs", type=int, default=2, help="Monte Carlo runs (the paper: 50)")
    sim.add_argument("--seed", type=int, default=0, help="run i is simulated with seed + i")
    sim.add_argument("--jobs", type=int, default=2, help="worker processes")
    sim.add_argument("--out", type=Path, default=Path("out/simulate"), help="output directory")
    sim.add_argument("--steps", type=int, default=1000, help="time steps (poses) per run")
    sim.add_argument("--landmarks", type=int, default=50, help="landmarks in the map")
    sim.add_argument(
        "--measurement",
        default="bearing",
        choices=["bearing", "range", "bearing_range"],
        help="what each observation measures",
    )
    sim.add_argument(
        "--bearing-sigma-deg", type=float, default=10.0, help="bearing noise sigma (deg)"
    )
    sim.add_argument("--range-sigma", type=float, default=0.1, help="range noise sigma (m)")
    sim.add_argument("--window-poses", type=int, default=20, help="poses in the window")
    sim.add_argument(
        "--window-landmarks", type=int, default=10, help="active landmarks in the window at most"
    )
    sim.add_argument(
        "--old-landmark-rule",
        default="with_prior",
        choices=["with_prior", "earliest"],
        help="which 2 old landmarks stay when landmarks must leave (design page section 8)",
    )
    sim.add_argument("--solver", **solver_option)
    sim.add_argument(
        "--hold-new-landmarks",
        action="store_true",
        help="a full window holds new landmarks out instead of marginalizing a seen one",
    )
    sim.add_argument(
        "--estimators",
        default="batch,std,pl,oc",
        help="comma-separated subset of batch (batch MAP reference), std, pl, oc, inv",
    )
    map_size_option(sim, "0")
    runaway_guard_option(sim)
    solver_switch_option(sim)
    iterations_option(sim)
    update_cap_option(sim)
    sim.add_argument("--quiet", action="store_true", help=quiet_help)
    sim.set_defaults(func=_simulate)

    ds = _command(
        sub,
        "dataset",
        "real data: Victoria Park or UTIAS (Fig. 2)",
        "Runs the batch MAP and the window policies over a real data set. Victoria Park comes "
        "with the gtsam wheel (no ground truth: the reference is the final batch MAP). UTIAS "
        "'Lost in the Woods' is read from --data-file, else $SWF_GTSAM_UTIAS, else "
        "../shared/data/utias_lost_in_the_woods/dataset2.mat, ./data/dataset2.mat or "
        "./dataset2.mat, else the first 150 s shipped with the package (Vicon ground truth). "
        "Writes OUT/results.json, fig2_traj.png, fig2_error.png (UTIAS also fig2_nees.png).",
    )
    ds.add_argument("name", choices=["victoria-park", "utias"], help="the data set")
    ds.add_argument("--out", type=Path, default=Path("out/dataset"), help="output directory")
    ds.add_argument(
        "--half", action="store_true", help="Victoria Park only: the first half (as the paper)"
    )
    ds.add_argument(
        "--policies",
        default="std,pl,oc",
        help="comma-separated window policies (std, pl, oc, inv); the batch MAP always runs",
    )
    ds.add_argument(
        "--data-file",
        type=Path,
        default=None,
        help="the data file (UTIAS: dataset2.mat; Victoria Park: a gtsam load2D text file); "
        "default: see above",
    )
    ds.add_argument(
        "--max-steps", type=int, default=None, help="use at most this many steps (all if unset)"
    )
    ds.add_argument(
        "--subsample",
        type=int,
        default=None,
        help="UTIAS only: keep every k-th raw 10 Hz step (unset: 5, i.e. 2 Hz)",
    )
    ds.add_argument(
        "--window-poses",
        type=int,
        default=None,
        help="poses in the window (unset: the data set's default, 20)",
    )
    ds.add_argument(
        "--window-landmarks",
        type=_landmark_cap,
        default="default",
        metavar="N|none",
        help="active landmarks in the window at most (none: no cap; default: the data set's, "
        "Victoria Park 10, UTIAS none); with a cap, landmarks that leave go to the map",
    )
    ds.add_argument("--quiet", action="store_true", help=quiet_help)
    map_size_option(ds, "all")
    runaway_guard_option(ds)
    solver_switch_option(ds)
    iterations_option(ds)
    update_cap_option(ds)
    ds.set_defaults(func=_dataset)

    lr = _command(
        sub,
        "longrun",
        "many seeded simulated runs, resumable, failure counts",
        "Many seeded runs of the window policies on the paper's simulation. Writes one "
        "OUT/run_<i>.json per finished run (a rerun resumes and skips them), OUT/config.json "
        "and OUT/summary.json (failures by exception type, diverged runs).",
    )
    lr.add_argument("--runs", type=int, default=1000, help="runs in the study")
    lr.add_argument("--seed", type=int, default=0, help="run i is simulated with seed + i")
    lr.add_argument(
        "--start", type=int, default=0, help="first run of this process (to split a study)"
    )
    lr.add_argument(
        "--stop",
        type=int,
        default=None,
        help="one past the last run of this process (unset: --runs)",
    )
    lr.add_argument("--jobs", type=int, default=2, help="worker processes")
    lr.add_argument("--out", type=Path, default=Path("out/longrun"), help="output directory")
    lr.add_argument("--steps", type=int, default=1000, help="time steps (poses) per run")
    lr.add_argument(
        "--policies",
        default="std,pl,oc",
        help="comma-separated window policies (std, pl, oc, inv)",
    )
    lr.add_argument("--solver", **solver_option)
    map_size_option(lr, "0")
    runaway_guard_option(lr)
    iterations_option(lr)
    update_cap_option(lr)
    lr.add_argument("--quiet", action="store_true", help=quiet_help)
    lr.set_defaults(func=_longrun)
    return parser


def _error(exc: BaseException) -> int:
    print(f"swf-gtsam: error: {type(exc).__name__}: {exc}", file=sys.stderr)
    return 1


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: a user mistake prints one line and returns 1; Ctrl-C returns 130."""
    from swf_gtsam.experiments.parallel import single_blas_thread

    args = build_parser().parse_args(argv)
    try:
        # every command's BLAS on one thread, as the study's workers: the results of a command
        # do not depend on the machine's core count or on --jobs (experiments.parallel)
        with single_blas_thread():
            return int(args.func(args))
    except SwfError as exc:
        return _error(exc)
    except OSError as exc:  # a file-system problem met while writing (disk full, permissions)
        return _error(exc)
    except KeyboardInterrupt:
        print("swf-gtsam: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    raise SystemExit(main())
