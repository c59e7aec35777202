"""Where one ``SlidingWindowSmoother.update`` spends its time, on the benchmark's streams.

Run: ``PYTHONPATH=. python benchmarks/profile_update.py [--data sim|victoria-park|both]
[--policy oc] [--steps N] [--out DIR]``.

Each stream is run once through :func:`~swf_gtsam.experiments.runner.run_smoother` while every
``update``'s arguments are recorded; the recorded updates are then replayed on fresh smoothers
(the same inputs give bitwise the same run): 3 replays timed per step without instrumentation
(per step the smallest time; medians over all steps, the first / last 10% and the steps that
bring only an odometry factor), 3 replays with ``perf_counter`` timers around the update's
phases (input parsing, admission, grouping, linearization, solve, error evaluations, map
elimination, marginalization; inclusive times, per phase the smallest total) and one under
``cProfile`` (the largest own times; its overhead inflates small Python calls). The covariance
the runner records after each update (``marginal_covariances``, outside ``update``) is timed
apart. Streams: the paper's simulation (1000 steps,
seed 0, the paper's window) and Victoria Park's first half with every map landmark kept
(``map_size=None``).
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from bench_isam2 import wrapped_update

from swf_gtsam.experiments.runner import WindowConfig, run_smoother
from swf_gtsam.factors.odometry import OdometryFactor
from swf_gtsam.stream import Stream
from swf_gtsam.window.smoother import SlidingWindowSmoother

#: Phases of an update: (label, module file suffix, function name), inclusive times.
PHASES: tuple[tuple[str, str, str], ...] = (
    ("update (total)", "window/smoother.py", "update"),
    ("  parse_factors", "window/admission.py", "parse_factors"),
    ("  parse_values", "window/admission.py", "parse_values"),
    ("  bind_state_kinds", "factors/gtsam_factor.py", "bind_state_kinds"),
    ("  state begin (copy)", "window/state.py", "begin"),
    ("  admit", "window/admission.py", "admit"),
    ("    update_held_out", "window/admission.py", "update_held_out"),
    ("  optimize", "window/solver.py", "optimize"),
    ("    solve_layout", "window/state.py", "solve_layout"),
    ("    group_factors", "window/groups.py", "group_factors"),
    ("    extend_groups", "window/groups.py", "extend_groups"),
    ("    components (OC graph)", "window/policies.py", "components"),
    ("    window_system", "window/solver.py", "window_system"),
    ("      jacobian_points", "window/policies.py", "jacobian_points"),
    ("      accumulate", "window/linear_system.py", "accumulate"),
    ("      prior add_to", "window/marginal_prior.py", "add_to"),
    ("    solve_step", "window/solver.py", "solve_step"),
    ("    solve_damped", "window/solver.py", "solve_damped"),
    ("    retract", "window/solver.py", "retract"),
    ("    window_error", "window/solver.py", "window_error"),
    ("    window_elimination (map)", "window/state.py", "window_elimination"),
    ("    back_substitute (map)", "window/map.py", "back_substitute"),
    ("  check_finite_state", "window/state.py", "check_finite_state"),
    ("  marginalize", "window/marginalization.py", "marginalize"),
    ("    leaving_states", "window/marginalization.py", "leaving_states"),
    ("    fold_priors", "window/marginalization.py", "fold_priors"),
    ("runner covariance (outside update)", "window/smoother.py", "marginal_covariances"),
)


def load(data: str, steps: int | None) -> Stream:
    """The simulation (seed 0) or Victoria Park's first half."""
    if data == "sim":
        from swf_gtsam.simulation import SimulationConfig, simulate

        return simulate(SimulationConfig(n_steps=steps or 1000, seed=0))
    from swf_gtsam.datasets import load_victoria_park

    return load_victoria_park(half=True, max_steps=steps)


def record_updates(
    stream: Stream, policy: str, config: WindowConfig
) -> tuple[list[tuple[tuple[Any, ...], dict[str, Any]]], list[list[int]]]:
    """Every ``update``'s arguments of one runner run, and the covariance keys asked after it."""
    inputs: list[tuple[tuple[Any, ...], dict[str, Any]]] = []
    asked: list[list[int]] = []

    def recording(plain: Callable[..., Any]) -> Callable[..., Any]:
        def update(self: SlidingWindowSmoother, *args: Any, **kwargs: Any) -> Any:
            inputs.append((args, kwargs))
            return plain(self, *args, **kwargs)

        return update

    def covariances(plain: Callable[..., Any]) -> Callable[..., Any]:
        def marginal_covariances(self: SlidingWindowSmoother, keys: Any) -> Any:
            keys = list(keys)
            if len(asked) < len(inputs):
                asked.append(keys)
            return plain(self, keys)

        return marginal_covariances

    with wrapped_update(recording), wrapped_update(covariances, "marginal_covariances"):
        run_smoother(stream, policy, config)
    return inputs, asked


def replay(
    policy: str,
    config: WindowConfig,
    inputs: Sequence[tuple[tuple[Any, ...], dict[str, Any]]],
    asked: Sequence[list[int]],
    timers: PhaseTimers | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Per step the ``update`` time and the covariance time (s) on a fresh smoother."""
    smoother = SlidingWindowSmoother(config=config.smoother_config(policy))
    t_update = np.zeros(len(inputs))
    t_cov = np.zeros(len(inputs))
    for k, (args, kwargs) in enumerate(inputs):
        if timers is not None:
            timers.step = k
        t0 = time.perf_counter()
        smoother.update(*args, **kwargs)
        t1 = time.perf_counter()
        if k < len(asked):
            smoother.marginal_covariances(asked[k])
        t_cov[k] = time.perf_counter() - t1
        t_update[k] = t1 - t0
    return t_update, t_cov


def odometry_only(inputs: Sequence[tuple[tuple[Any, ...], dict[str, Any]]]) -> np.ndarray:
    """Whether each update brings exactly one factor, an odometry factor (and its new pose)."""
    out = []
    for args, _ in inputs:
        factors = list(args[0]) if args else []
        out.append(len(factors) == 1 and isinstance(factors[0], OdometryFactor))
    return np.array(out, dtype=bool)


#: Functions timed by wrappers (low overhead, unlike cProfile): (label, module, owner, name).
#: ``owner`` is the attribute path inside ``module`` that holds the function (a class or the
#: module itself, as the caller looks it up).
TIMED: tuple[tuple[str, str, str, str], ...] = (
    ("update (total)", "swf_gtsam.window.smoother", "SlidingWindowSmoother", "update"),
    ("  parse_factors", "swf_gtsam.window.admission", "", "parse_factors"),
    ("  parse_values", "swf_gtsam.window.admission", "", "parse_values"),
    ("  bind_state_kinds", "swf_gtsam.window.smoother", "", "bind_state_kinds"),
    ("  state begin (copy)", "swf_gtsam.window.state", "WindowState", "begin"),
    ("  admit", "swf_gtsam.window.admission", "", "admit"),
    ("    update_held_out", "swf_gtsam.window.admission", "", "update_held_out"),
    ("  optimize", "swf_gtsam.window.solver", "", "optimize"),
    ("    solve_layout", "swf_gtsam.window.state", "WindowState", "solve_layout"),
    ("    extend_groups", "swf_gtsam.window.solver", "", "extend_groups"),
    ("    group_factors", "swf_gtsam.window.solver", "", "group_factors"),
    ("    window_system", "swf_gtsam.window.solver", "", "window_system"),
    ("      accumulate", "swf_gtsam.window.solver", "", "accumulate"),
    ("      prior add_to", "swf_gtsam.window.marginal_prior", "MarginalPrior", "add_to"),
    ("    solve_step", "swf_gtsam.window.solver", "", "solve_step"),
    ("    solve_damped", "swf_gtsam.window.solver", "", "solve_damped"),
    ("    retract", "swf_gtsam.window.solver", "", "retract"),
    ("    window_error", "swf_gtsam.window.solver", "", "window_error"),
    ("    window_elimination (map)", "swf_gtsam.window.state", "WindowState", "window_elimination"),
    ("      eliminate_map", "swf_gtsam.window.state", "", "eliminate_map"),
    ("    back_substitute (map)", "swf_gtsam.window.solver", "", "back_substitute"),
    ("  check_finite_state", "swf_gtsam.window.smoother", "", "check_finite_state"),
    ("  marginalize", "swf_gtsam.window.marginalization", "", "marginalize"),
    ("    leaving_states", "swf_gtsam.window.marginalization", "", "leaving_states"),
    ("    fold_priors", "swf_gtsam.window.marginalization", "", "fold_priors"),
    (
        "      accumulate_row_subsets",
        "swf_gtsam.window.marginalization",
        "",
        "accumulate_row_subsets",
    ),
    ("      schur_complement", "swf_gtsam.window.marginalization", "", "schur_complement"),
    (
        "runner covariance (outside update)",
        "swf_gtsam.window.smoother",
        "SlidingWindowSmoother",
        "marginal_covariances",
    ),
)


class PhaseTimers:
    """Wrap the :data:`TIMED` functions with ``perf_counter`` timers (inclusive times).

    Times are kept per step (``step``, set by the replay): on a shared machine a step is now
    and then preempted for milliseconds, so per step the smallest of several replays counts.
    """

    def __init__(self, n_steps: int) -> None:
        self.total = {label: np.zeros(n_steps) for label, *_ in TIMED}
        self.calls: dict[str, int] = {label: 0 for label, *_ in TIMED}
        self.step = 0
        self._saved: list[tuple[Any, str, Any]] = []

    def __enter__(self) -> PhaseTimers:
        import importlib

        for label, module, owner, name in TIMED:
            holder: Any = importlib.import_module(module)
            if owner:
                holder = getattr(holder, owner)
            plain = holder.__dict__[name] if isinstance(holder, type) else getattr(holder, name)
            self._saved.append((holder, name, plain))
            setattr(holder, name, self._wrap(label, plain))
        return self

    def _wrap(self, label: str, fn: Any) -> Any:
        total, calls, clock = self.total[label], self.calls, time.perf_counter

        def timed(*args: Any, **kwargs: Any) -> Any:
            t0 = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                total[self.step] += clock() - t0
                calls[label] += 1

        return timed

    def __exit__(self, *exc: object) -> None:
        for holder, name, plain in reversed(self._saved):
            setattr(holder, name, plain)


def phase_table(stats: pstats.Stats, n_steps: int) -> list[tuple[str, float, int]]:
    """``(label, ms per step, calls)`` of every phase found in the profile (inclusive time)."""
    raw = stats.stats  # type: ignore[attr-defined]
    out = []
    for label, suffix, name in PHASES:
        total, calls = 0.0, 0
        for (path, _line, func), (_cc, nc, _tt, ct, _callers) in raw.items():
            if func == name and path.replace("\\", "/").endswith(suffix):
                total += ct
                calls += nc
        if calls:
            out.append((label, 1e3 * total / n_steps, calls))
    return out


def top_functions(stats: pstats.Stats, n_steps: int, limit: int) -> list[tuple[str, float, int]]:
    """The functions with the largest own time, ms per step."""
    raw = stats.stats  # type: ignore[attr-defined]
    rows = []
    for (path, line, func), (_cc, nc, tt, _ct, _callers) in raw.items():
        where = path.split("swf_gtsam/")[-1] if "swf_gtsam/" in path else Path(path).name
        rows.append((f"{where}:{line}({func})", 1e3 * tt / n_steps, nc))
    rows.sort(key=lambda r: -r[1])
    return rows[:limit]


def profile_stream(data: str, policy: str, steps: int | None, top: int) -> str:
    """The markdown section of one stream."""
    stream = load(data, steps)
    config = WindowConfig(map_size=None) if data == "victoria-park" else WindowConfig()
    inputs, asked = record_updates(stream, policy, config)
    n = len(inputs)
    replay(policy, config, inputs[: min(60, n)], asked)  # warm-up (compiled kernels, caches)
    timed = [replay(policy, config, inputs, asked) for _ in range(3)]
    t_update = np.min(np.stack([t for t, _ in timed]), axis=0)
    t_cov = np.min(np.stack([c for _, c in timed]), axis=0)
    odo = odometry_only(inputs)
    tenth = max(1, n // 10)
    # per phase and step the smallest time of 3 timed replays
    phase: dict[str, np.ndarray] = {}
    for _ in range(3):
        with PhaseTimers(n) as timers:
            replay(policy, config, inputs, asked, timers)
        for label, t in timers.total.items():
            phase[label] = np.minimum(phase[label], t) if label in phase else t
    whole = float(phase["update (total)"].sum())
    profiler = cProfile.Profile()
    profiler.enable()
    replay(policy, config, inputs, asked)
    profiler.disable()
    stats = pstats.Stats(profiler)
    window = "paper window (20 poses, 10 landmarks)"
    if config.map_size is None:
        window += ", every map landmark kept (map_size=None)"
    odo_part = (
        f"odometry-only steps ({int(odo.sum())}) {1e3 * np.median(t_update[odo]):.3f}; "
        if odo.any()
        else ""
    )
    other_part = (
        f"other steps ({int((~odo).sum())}) {1e3 * np.median(t_update[~odo]):.3f}; "
        if (~odo).any()
        else ""
    )
    lines = [
        f"## {data}, {policy}, {n} steps, {window}",
        "",
        "Per step, smallest of 3 replays (ms): "
        f"update median {1e3 * np.median(t_update):.3f} "
        f"(first 10% {1e3 * np.median(t_update[:tenth]):.3f}, "
        f"last 10% {1e3 * np.median(t_update[-tenth:]):.3f}); "
        + odo_part
        + other_part
        + f"runner covariance median {1e3 * np.median(t_cov):.3f}.",
        "",
        "Phase timers (`perf_counter` wrappers, inclusive time; per phase and step the "
        "smallest of 3 replays; mean ms per step, share of the update's total, calls per "
        "replay):",
        "",
        "| phase | ms / step | share | calls |",
        "|---|---|---|---|",
        *[
            f"| `{label}` | {1e3 * phase[label].sum() / n:.3f} | "
            f"{100 * phase[label].sum() / whole:.1f}% | {timers.calls[label]} |"
            for label, *_ in TIMED
            if timers.calls[label]
        ],
        "",
        "cProfile of one replay (inclusive time, ms per step; the profiler's own overhead "
        "inflates small Python calls):",
        "",
        "| phase | ms / step | calls |",
        "|---|---|---|",
    ]
    for label, ms, calls in phase_table(stats, n):
        lines.append(f"| `{label}` | {ms:.3f} | {calls} |")
    lines += [
        "",
        f"Largest own times (ms per step, top {top}):",
        "",
        "| function | ms / step | calls |",
        "|---|---|---|",
    ]
    for label, ms, calls in top_functions(stats, n, top):
        lines.append(f"| `{label}` | {ms:.4f} | {calls} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", choices=("sim", "victoria-park", "both"), default="both")
    parser.add_argument("--policy", default="oc")
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--top", type=int, default=25)
    parser.add_argument("--out", type=Path, default=None, help="write profile.md here")
    args = parser.parse_args(argv)
    datas = ("sim", "victoria-park") if args.data == "both" else (args.data,)
    text = "\n".join(profile_stream(d, args.policy, args.steps, args.top) for d in datas)
    print(text)
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "profile.md").write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
