"""Long runs: many seeded simulated runs of the window policies, resumable, counting failures.

Run ``i`` simulates the paper's scenario with seed ``seed + i`` and feeds it to every policy
(:func:`~swf_gtsam.experiments.runner.run_smoother`). Each finished run writes one small JSON
file ``run_<i>.json`` into the output directory (atomically: temporary name, then rename), so
an interrupted study resumes where it stopped: runs whose file exists are skipped. The study's
configuration is kept in ``config.json``; resuming with a different configuration is refused.

Per policy a run records ``status`` (``"ok"`` or ``"error"``), the exception type and message
if the smoother raised, the final and worst position error (m), the mean pose NEES, whether the
run *diverged* (worst position error above ``divergence_threshold``), the landmarks the runaway
guard took out (``runaway_drops``; 0 without the guard) and the wall time. ``summary.json``
counts, per policy, the runs done, failures by exception type, diverged runs, the guard's drops
and the runs with any, and the rate (runs per hour).

Command line: ``swf-gtsam longrun --runs 1000 --seed 0 --jobs 2 --out DIR``.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
import traceback
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from swf_gtsam.errors import ConfigurationError, SwfError
from swf_gtsam.experiments.files import json_safe, prepare_output_dir, write_json
from swf_gtsam.experiments.parallel import map_unordered, tick
from swf_gtsam.experiments.progress import announce, progress_bar
from swf_gtsam.experiments.runner import WindowConfig, run_smoother
from swf_gtsam.experiments.warmup import WARM_UP_MESSAGE, warm_up, warm_up_task
from swf_gtsam.metrics import pose_error_local
from swf_gtsam.simulation import SimulationConfig, simulate

__all__ = ["run_one", "run_many", "summarize", "POLICIES"]

POLICIES = ("std", "pl", "oc")
#: Every window policy accepted: the defaults and the invariant policy (design page 10).
KNOWN_POLICIES = (*POLICIES, "inv")


def _config_dict(
    seed: int,
    policies: Sequence[str],
    simulation: SimulationConfig,
    window: WindowConfig,
    divergence_threshold: float,
) -> dict[str, Any]:
    return {
        "seed": int(seed),
        "policies": list(policies),
        "simulation": simulation.as_dict(),
        "window": window.as_dict(),
        "divergence_threshold": float(divergence_threshold),
    }


def run_one(
    run: int,
    seed: int,
    policies: Sequence[str] = POLICIES,
    simulation: SimulationConfig | None = None,
    window: WindowConfig | None = None,
    divergence_threshold: float = 15.0,
) -> dict[str, Any]:
    """Run ``run`` (seed ``seed + run``) with every policy; the content of ``run_<i>.json``.

    A smoother that raises is recorded, not propagated: ``SwfError`` subclasses by name, any
    other exception as ``"unexpected:<type>"`` with its traceback's last line.
    """
    sim = dataclasses.replace(simulation or SimulationConfig(), seed=int(seed) + int(run))
    window = window or WindowConfig()
    stream = simulate(sim)
    truth = stream.true_poses()
    out: dict[str, Any] = {"run": int(run), "seed": sim.seed, "policies": {}}
    for policy in policies:
        start = time.perf_counter()
        entry: dict[str, Any] = {"status": "ok", "error_type": None, "error": None}
        try:
            record = run_smoother(stream, policy, window, progress=lambda _k: tick(1))
        except SwfError as exc:
            entry.update(status="error", error_type=type(exc).__name__, error=str(exc)[:500])
        except Exception as exc:  # noqa: BLE001 - a long run counts every failure by type
            entry.update(
                status="error",
                error_type=f"unexpected:{type(exc).__name__}",
                error=(str(exc) + " | " + traceback.format_exc().strip().splitlines()[-1])[:500],
            )
        else:
            pos = np.linalg.norm(record.pose_estimates[:, :2] - truth[:, :2], axis=1)
            err = pose_error_local(record.pose_estimates, truth)
            nees = np.einsum(
                "ni,ni->n", err, np.linalg.solve(record.pose_covariances, err[:, :, None])[..., 0]
            )
            finite = bool(np.isfinite(record.pose_estimates).all())
            entry.update(
                final_position_error=float(pos[-1]),
                max_position_error=float(np.max(pos)),
                mean_pose_nees=float(np.mean(nees)),
                finite=finite,
                diverged=bool(not finite or np.max(pos) > divergence_threshold),
                runaway_drops=len(record.dropped),
            )
        entry["wall_time_s"] = time.perf_counter() - start
        out["policies"][policy] = entry
    return out


def _is_int(x: Any) -> bool:
    return isinstance(x, int | np.integer) and not isinstance(x, bool)


def _run_path(out_dir: Path, run: int) -> Path:
    return out_dir / f"run_{run:05d}.json"


def _done(out_dir: Path, run: int) -> bool:
    path = _run_path(out_dir, run)
    if not path.exists():
        return False
    try:
        json.loads(path.read_text())
    except (OSError, ValueError):
        return False  # a damaged file is redone
    return True


def _task(
    args: tuple[int, int, tuple[str, ...], SimulationConfig, WindowConfig, float, str],
) -> int:
    run, seed, policies, sim, window, threshold, out_dir = args
    if _done(Path(out_dir), run):  # finished by another process since the list was made
        return run
    result = run_one(run, seed, policies, sim, window, threshold)
    write_json(result, _run_path(Path(out_dir), run))
    return run


def run_many(
    n_runs: int,
    seed: int,
    out_dir: str | os.PathLike[str],
    policies: Sequence[str] = POLICIES,
    *,
    simulation: SimulationConfig | None = None,
    window: WindowConfig | None = None,
    divergence_threshold: float = 15.0,
    jobs: int = 1,
    progress: bool = False,
    start: int = 0,
    stop: int | None = None,
    warm_up_first: bool = True,
) -> dict[str, Any]:
    """Run runs ``start .. stop-1`` that are not done yet; returns (and writes) the summary.

    Several processes may fill one directory at the same time with disjoint ranges (e.g.
    ``--stop 500`` in one, ``--start 500`` in another); the summary always counts the runs
    ``0 .. n_runs-1`` found in the directory, so the last process to finish writes the whole.

    Args:
        n_runs: total runs of the study (already finished ones are skipped).
        seed: run ``i`` simulates with ``seed + i``.
        out_dir: one ``run_<i>.json`` per run, ``config.json``, ``summary.json``.
        policies: window policies to run on every stream.
        simulation: scenario settings (default: the paper's).
        window: window settings (default: the paper's).
        divergence_threshold: worst position error (m) above which a run counts as diverged.
        jobs: worker processes (BLAS pinned to one thread each).
        progress: a one-line warm-up message and a bar over the steps of the runs to do (all
            policies) on stderr.
        start: first run of this call.
        stop: one past the last run of this call (default: ``n_runs``).
        warm_up_first: run every policy once on a short stream in this process and in each
            worker before the runs (kernels compiled once; no compilation in a run's time).

    Raises:
        ConfigurationError: bad arguments, or ``out_dir`` holds a study with another
            configuration.
    """
    if not _is_int(n_runs) or n_runs < 1:
        raise ConfigurationError(f"n_runs must be an integer >= 1, got {n_runs!r}")
    if jobs < 1:
        raise ConfigurationError(f"jobs must be >= 1, got {jobs}")
    stop = n_runs if stop is None else stop
    if not _is_int(start) or not 0 <= start < n_runs:
        raise ConfigurationError(f"start must be an integer in [0, {n_runs}), got {start!r}")
    if not _is_int(stop) or not start < stop <= n_runs:
        raise ConfigurationError(f"stop must be an integer in ({start}, {n_runs}], got {stop!r}")
    bad = [p for p in policies if p not in KNOWN_POLICIES]
    if bad or not policies:
        raise ConfigurationError(f"unknown policies {bad}; choose from {list(KNOWN_POLICIES)}")
    sim = simulation or SimulationConfig()
    window = window or WindowConfig()
    out = prepare_output_dir(out_dir, ("config.json", "summary.json"))
    config = _config_dict(seed, policies, sim, window, divergence_threshold)
    config_path = out / "config.json"
    if config_path.exists():
        try:
            old = json.loads(config_path.read_text())
        except ValueError as exc:
            raise ConfigurationError(f"{config_path}: unreadable study configuration") from exc
        if old != json.loads(json.dumps(json_safe(config))):
            raise ConfigurationError(
                f"{out} holds a long-run study with another configuration; use a new --out"
            )
    else:
        write_json(config, config_path)
    todo = [i for i in range(int(start), int(stop)) if not _done(out, i)]
    tasks = [
        (i, int(seed), tuple(policies), sim, window, float(divergence_threshold), str(out))
        for i in todo
    ]
    kinds = (sim.measurement_kind,)
    if warm_up_first and tasks:
        with announce(WARM_UP_MESSAGE, enabled=progress):
            warm_up(window, policies, kinds)
    worker_warm_up = warm_up_task(window, policies, kinds) if warm_up_first else None
    t_start = time.perf_counter()
    finished = 0
    total = len(tasks) * len(policies) * sim.n_steps
    desc = f"{len(tasks)} runs x {len(policies)} policies x {sim.n_steps} steps"
    with progress_bar(total, desc, "step", enabled=progress) as advance:
        for _ in map_unordered(_task, tasks, jobs, warm_up=worker_warm_up, progress=advance):
            finished += 1
    elapsed = time.perf_counter() - t_start
    summary = summarize(out, n_runs, policies)
    summary["this_call"] = {
        "runs": finished,
        "skipped": int(stop) - int(start) - len(todo),
        "wall_time_s": elapsed,
        "jobs": jobs,
        "runs_per_hour": 3600.0 * finished / elapsed if finished and elapsed > 0 else None,
    }
    write_json(summary, out / "summary.json")
    return summary


def summarize(
    out_dir: str | os.PathLike[str], n_runs: int, policies: Sequence[str] = POLICIES
) -> dict[str, Any]:
    """Counts over the ``run_<i>.json`` files of runs ``0 .. n_runs-1`` found in ``out_dir``."""
    out = Path(out_dir)
    runs = []
    for i in range(int(n_runs)):
        path = _run_path(out, i)
        if path.exists():
            try:
                runs.append(json.loads(path.read_text()))
            except ValueError:
                continue
    per_policy: dict[str, Any] = {}
    for policy in policies:
        entries = [r["policies"][policy] for r in runs if policy in r.get("policies", {})]
        failures: dict[str, int] = {}
        for e in entries:
            if e["status"] != "ok":
                failures[e["error_type"]] = failures.get(e["error_type"], 0) + 1
        ok = [e for e in entries if e["status"] == "ok"]
        cpu = sum(float(e.get("wall_time_s", 0.0)) for e in entries)
        per_policy[policy] = {
            "runs": len(entries),
            "ok": len(ok),
            "failures": sum(failures.values()),
            "failures_by_type": dict(sorted(failures.items())),
            "diverged": sum(1 for e in ok if e.get("diverged")),
            # the runaway guard's drops (runs recorded before the count existed count as 0)
            "runaway_drops": sum(int(e.get("runaway_drops", 0)) for e in ok),
            "runs_with_runaway_drops": sum(1 for e in ok if e.get("runaway_drops", 0)),
            "median_max_position_error": float(np.median([e["max_position_error"] for e in ok]))
            if ok
            else None,
            "seconds_per_run": cpu / len(entries) if entries else None,
            "failed_runs": [
                r["run"] for r in runs if r["policies"].get(policy, {}).get("status") == "error"
            ][:50],
        }
    return {"runs_requested": int(n_runs), "runs_done": len(runs), "policies": per_policy}
