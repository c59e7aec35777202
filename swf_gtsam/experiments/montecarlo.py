"""The paper's Monte Carlo simulation study (Table I, Fig. 1) as a Python API.

Run ``i`` simulates with seed ``seed + i``; every estimator (batch MAP, std, PL, OC) sees the same
stream and the same front end, so the windows are identical. Runs are independent and can go to
``jobs`` processes (BLAS pinned to one thread each) with results identical to ``jobs=1``.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from swf_gtsam.batch import CONVERGE_ITERATIONS
from swf_gtsam.errors import ConfigurationError
from swf_gtsam.experiments.files import json_safe, write_json
from swf_gtsam.experiments.parallel import map_unordered, tick
from swf_gtsam.experiments.progress import announce, progress_bar
from swf_gtsam.experiments.runner import RunRecord, WindowConfig, run_estimators
from swf_gtsam.experiments.warmup import WARM_UP_MESSAGE, warm_up_task
from swf_gtsam.experiments.warmup import warm_up as run_warm_up
from swf_gtsam.metrics import (
    bootstrap_mean_diff_ci,
    chi2_bounds,
    landmark_error,
    nees,
    pose_error_local,
    summarize_landmark_tracks,
    summarize_pose_runs,
)
from swf_gtsam.report import results_entry
from swf_gtsam.simulation import SimulationConfig, simulate

__all__ = [
    "ExperimentConfig",
    "RunScores",
    "score_run",
    "simulate_and_score",
    "run_monte_carlo",
    "run_summary",
    "windows_identical",
]

ESTIMATORS = ("batch", "std", "pl", "oc")
#: Every estimator name a study accepts: the defaults and the invariant policy (design page 10).
KNOWN_ESTIMATORS = (*ESTIMATORS, "inv")


@dataclass(frozen=True)
class ExperimentConfig:
    """A Monte Carlo study: runs, seeds, the scenario and the window."""

    runs: int = 50
    seed: int = 0
    estimators: tuple[str, ...] = ESTIMATORS
    simulation: SimulationConfig = field(default_factory=SimulationConfig)
    window: WindowConfig = field(default_factory=WindowConfig)
    divergence_threshold: float = 15.0

    def __post_init__(self) -> None:
        if self.runs < 1:
            raise ConfigurationError(f"runs must be >= 1, got {self.runs}")
        bad = [e for e in self.estimators if e not in KNOWN_ESTIMATORS]
        if bad:
            raise ConfigurationError(
                f"unknown estimators {bad}; choose from {list(KNOWN_ESTIMATORS)}"
            )

    def as_dict(self) -> dict[str, Any]:
        """All parameters as plain data."""
        return {
            "runs": self.runs,
            "seed": self.seed,
            "estimators": list(self.estimators),
            "divergence_threshold": self.divergence_threshold,
            "simulation": self.simulation.as_dict(),
            "window": self.window.as_dict(),
        }


@dataclass
class RunScores:
    """The scored errors of one estimator on one run."""

    pose_errors: np.ndarray
    pose_covariances: np.ndarray
    position_errors: np.ndarray
    landmark_errors: list[np.ndarray]
    landmark_covariances: list[np.ndarray]
    wall_time_s: float
    median_step_s: float
    marginalized: list[tuple[int, ...]]
    failure: str | None = None
    reactivation_offsets: list[float] = field(default_factory=list)
    #: landmarks the runaway guard dropped, ``(step, landmark id)`` (:class:`RunRecord`)
    dropped: list[tuple[int, int]] = field(default_factory=list)


def score_run(record: RunRecord, true_poses: np.ndarray, true_landmarks: Any) -> RunScores:
    """Errors in the estimator's own coordinates (local frame), per step and per track."""
    errors = pose_error_local(record.pose_estimates, true_poses)
    position = true_poses[:, :2] - record.pose_estimates[:, :2]
    lm_e = [
        landmark_error(est, true_landmarks[lid]) for (lid, _), (est, _) in record.tracks.items()
    ]
    lm_c = [cov for _, cov in record.tracks.values()]
    return RunScores(
        errors,
        record.pose_covariances,
        position,
        lm_e,
        lm_c,
        record.wall_time_s,
        float(np.median(record.step_times)),
        record.marginalized,
        record.failure,
        [offset for _, _, offset in record.reactivations],
        list(record.dropped),
    )


def simulate_and_score(
    run: int, config: ExperimentConfig
) -> tuple[int, dict[str, RunScores], dict[str, Any]]:
    """Run ``run``: simulate with ``seed + run`` and score every estimator on it.

    Reports one :func:`~swf_gtsam.experiments.parallel.tick` per step (all estimators).
    """
    sim = dataclasses.replace(config.simulation, seed=config.seed + run)
    stream = simulate(sim)
    true_poses = stream.true_poses()
    # the batch MAP's last solve goes to convergence (SolverError if not): on the default
    # study's 50 seeds it converges within batch_iterations, so the results are unchanged
    records = run_estimators(
        stream,
        list(config.estimators),
        config.window,
        final_iterations=CONVERGE_ITERATIONS,
        progress=lambda _k: tick(1),
    )
    out = {
        name: score_run(records[name], true_poses, stream.true_landmarks)
        for name in config.estimators
    }
    return run, out, {"mean_visible": stream.metadata.get("mean_visible")}


def _task(args: tuple[int, ExperimentConfig]) -> tuple[int, dict[str, RunScores], dict[str, Any]]:
    return simulate_and_score(*args)


def run_monte_carlo(
    config: ExperimentConfig,
    *,
    jobs: int = 1,
    progress: bool = False,
    warm_up: bool = True,
    runs_dir: str | Path | None = None,
) -> dict[str, Any]:
    """Run the study; returns the ``results.json`` content (see the README for the schema).

    With ``warm_up`` (default) every estimator first runs once on a short stream in this
    process (compiling the kernels once, before any worker starts) and in every worker, so
    that no estimator's time includes compilation; ``results["warm_up_s"]`` is the parent's
    warm-up time, not part of ``wall_time_s``. ``progress`` shows a one-line warm-up message
    and a bar over all steps of all runs on stderr. With ``runs_dir`` each run's summary
    (:func:`run_summary`) is written to ``runs_dir/run_<i>.json`` as soon as the run ends, so
    an interrupted study keeps what it did (an earlier study's ``run_*.json`` there are
    removed first).
    """
    if jobs < 1:
        raise ConfigurationError(f"jobs must be >= 1, got {jobs}")
    tasks = [(i, config) for i in range(config.runs)]
    kinds = (config.simulation.measurement_kind,)
    warm_start = time.perf_counter()
    if warm_up:
        with announce(WARM_UP_MESSAGE, enabled=progress):
            run_warm_up(config.window, config.estimators, kinds)
    warm_up_s = time.perf_counter() - warm_start
    if runs_dir is not None:
        for stale in Path(runs_dir).glob("run_*.json"):  # an earlier study's: replaced
            stale.unlink()
    worker_warm_up = warm_up_task(config.window, config.estimators, kinds) if warm_up else None
    start = time.perf_counter()
    results: list[tuple[int, dict[str, RunScores], dict[str, Any]]] = []
    total = config.runs * config.simulation.n_steps
    desc = f"{config.runs} runs x {config.simulation.n_steps} steps"
    with progress_bar(total, desc, "step", enabled=progress) as advance:
        for item in map_unordered(_task, tasks, jobs, warm_up=worker_warm_up, progress=advance):
            results.append(item)
            if runs_dir is not None:
                write_json(run_summary(config, *item), Path(runs_dir) / f"run_{item[0]:05d}.json")
    results.sort(key=lambda item: item[0])
    out = aggregate(
        config, [r[1] for r in results], [r[2] for r in results], time.perf_counter() - start, jobs
    )
    out["warm_up_s"] = warm_up_s if warm_up else None
    return out


def run_summary(
    config: ExperimentConfig, run: int, scores: dict[str, RunScores], meta: dict[str, Any]
) -> dict[str, Any]:
    """One run in a few numbers per estimator (its ``run_<i>.json``).

    ``pose_nees_mean`` and ``position_error_mean`` are time averages over the scored steps of
    the latest pose; ``position_error_max`` is the worst; ``landmark_nees_mean`` averages the
    run's landmark tracks; ``runaway_drops`` (windows) counts the runaway guard's drops.
    """
    estimators: dict[str, Any] = {}
    for name, s in scores.items():
        q = np.asarray(nees(s.pose_errors, s.pose_covariances), dtype=float)
        dp = np.linalg.norm(s.position_errors, axis=1)
        lm = _track_nees(s)
        estimators[name] = {
            "pose_nees_mean": float(np.nanmean(q)) if np.isfinite(q).any() else None,
            "position_error_mean": float(np.nanmean(dp)) if np.isfinite(dp).any() else None,
            "position_error_max": float(np.nanmax(dp)) if np.isfinite(dp).any() else None,
            "landmark_nees_mean": float(np.mean(lm)) if lm else None,
            "landmark_tracks": len(lm),
            "wall_time_s": s.wall_time_s,
        }
        if name != "batch":
            estimators[name]["runaway_drops"] = len(s.dropped)
    return {"run": run, "seed": config.seed + run, "estimators": estimators, **meta}


def aggregate(
    config: ExperimentConfig,
    runs: Sequence[dict[str, RunScores]],
    run_meta: Sequence[dict[str, Any]],
    wall_time_s: float,
    jobs: int,
) -> dict[str, Any]:
    """Metrics over runs (design page section 7) in the ``results.json`` schema."""
    estimators: dict[str, Any] = {}
    per_run_nees: dict[str, np.ndarray] = {}
    per_run_lm_nees: dict[str, np.ndarray] = {}
    n_tracks = {}
    for name in config.estimators:
        scores = [r[name] for r in runs]
        pose = summarize_pose_runs(
            np.stack([s.pose_errors for s in scores]),
            np.stack([s.pose_covariances for s in scores]),
            position_errors=np.stack([s.position_errors for s in scores]),
            divergence_threshold=config.divergence_threshold,
        )
        tracks = [
            (e, c)
            for s in scores
            for e, c in zip(s.landmark_errors, s.landmark_covariances, strict=True)
        ]
        lms = summarize_landmark_tracks(tracks)
        entry = results_entry(pose, lms, float(sum(s.wall_time_s for s in scores)))
        entry["pose_nees_series"] = _series(pose.nees)
        entry["pose_position_rmse_series"] = _series(pose.position_rmse)
        entry["pose_heading_rmse_series"] = _series(pose.heading_rmse)
        entry["pose_position_rmse_median"] = pose.position_rmse_median
        entry["step_median_s"] = float(np.median([s.median_step_s for s in scores]))
        entry.update(failure_counts([s.failure for s in scores]))
        if name != "batch":
            entry.update(reactivation_summary([o for s in scores for o in s.reactivation_offsets]))
            entry["runaway_drops"] = sum(len(s.dropped) for s in scores)
            entry["runs_with_runaway_drops"] = sum(1 for s in scores if s.dropped)
        estimators[name] = entry
        per_run_nees[name] = pose.run_nees
        per_run_lm_nees[name] = np.array(
            [np.mean(lm) if len(lm) else np.nan for lm in (_track_nees(s) for s in scores)]
        )
        n_tracks[name] = lms.n_tracks
    comparisons = {}
    for a, b in (("std", "pl"), ("std", "oc"), ("pl", "oc"), ("std", "inv"), ("oc", "inv")):
        if a in estimators and b in estimators:
            for metric, per_run in (
                ("pose_nees", per_run_nees),
                ("landmark_nees", per_run_lm_nees),
            ):
                ci = bootstrap_mean_diff_ci(per_run[a], per_run[b], seed=config.seed)
                comparisons[f"{metric}:{a}-{b}"] = {
                    "mean_diff": ci.mean_diff,
                    "lo": ci.lo,
                    "hi": ci.hi,
                    "n_pairs": ci.n_pairs,
                }
    identical = windows_identical(runs, [e for e in config.estimators if e != "batch"])
    any_tracks = max(n_tracks.values()) if n_tracks else 0
    cfg = config.as_dict()
    cfg["jobs"] = jobs
    cfg["map_size"] = config.window.map_size
    return {
        "config": cfg,
        "estimators": estimators,
        "nees_bounds": {
            "pose": list(chi2_bounds(3, config.runs)),
            "landmark": list(chi2_bounds(2, max(any_tracks, 1))),
        },
        "comparisons": comparisons,
        "identical_windows": identical,
        "mean_visible": float(np.mean([m["mean_visible"] for m in run_meta])),
        "wall_time_s": wall_time_s,
    }


def windows_identical(runs: Sequence[dict[str, RunScores]], window_names: Sequence[str]) -> bool:
    """Whether the windows marginalized and dropped the same states at the same steps in every run.

    A landmark that the runaway guard drops in one window only makes them differ from then on.
    """
    return all(
        r[window_names[0]].marginalized == r[e].marginalized
        and r[window_names[0]].dropped == r[e].dropped
        for r in runs
        for e in window_names
    )


def failure_counts(failures: Sequence[str | None]) -> dict[str, Any]:
    """``failed_runs`` and ``failures_by_type`` (exception type -> runs) of one estimator."""
    by_type: dict[str, int] = {}
    for failure in failures:
        if failure is not None:
            by_type[failure] = by_type.get(failure, 0) + 1
    return {"failed_runs": sum(by_type.values()), "failures_by_type": dict(sorted(by_type.items()))}


def reactivation_summary(offsets: Sequence[float]) -> dict[str, Any]:
    """Map landmarks seen again and the distance (m) from their estimates to their prior estimates.

    Those prior estimates are PL's and OC's Jacobian points for them (design page section 9):
    count, median, 95th percentile and maximum.
    """
    if not offsets:
        return {"reactivations": 0}
    x = np.asarray(offsets, dtype=float)
    return {
        "reactivations": int(x.size),
        "reactivated_prior_offset_median": float(np.median(x)),
        "reactivated_prior_offset_p95": float(np.percentile(x, 95)),
        "reactivated_prior_offset_max": float(np.max(x)),
    }


def _track_nees(s: RunScores) -> list[float]:
    return [
        float(e @ np.linalg.solve(c, e))
        for e, c in zip(s.landmark_errors, s.landmark_covariances, strict=True)
    ]


def _series(x: np.ndarray) -> list[float | None]:
    return json_safe(np.asarray(x, dtype=float))  # type: ignore[no-any-return]
