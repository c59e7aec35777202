"""Real data (the paper's Fig. 2): Victoria Park and UTIAS "Lost in the Woods".

Every estimator (batch MAP and the window policies ``std``, ``pl``, ``oc``) sees the same
:class:`~swf_gtsam.stream.Stream` through the same front end (:mod:`.runner`), so the windows'
decisions are identical across policies (``results["identical_windows"]``).

References and scoring
----------------------
- **Victoria Park** has no ground truth (the ``gtsam`` copy has no GPS): the reference is the
  batch MAP over the same data, solved incrementally every ``batch_every`` steps and, at the
  end, to convergence (:func:`~swf_gtsam.batch.converge`, at most
  :data:`REFERENCE_ITERATIONS` Gauss-Newton iterations, else ``SolverError``); its final
  solution of *every* pose is the reference trajectory. On the first half GTSAM's
  Levenberg-Marquardt started from it moves no state and lowers its cost by 0
  (``benchmarks/check_reference.py``). A window estimator's position error at step ``k``
  is ``|p_est(latest pose k) - p_batch(k)|``; the batch row is the reference itself (error 0,
  reported as such with ``"is_reference": true``). Landmark RMSE is against the batch's final
  landmark estimates (no NEES: the reference is not the truth).
- **UTIAS** has Vicon truth: the reference is the truth. Steps without valid truth are not
  scored. The estimate starts at the true first pose (the loader's ``initial_pose``) and is
  never aligned. Pose errors are in the estimator's local chart
  (:func:`~swf_gtsam.metrics.pose_error_local`, as :func:`.montecarlo.score_run`), NEES with the
  latest pose's marginal covariance; landmarks are scored per track (the last window the
  track was in) against the true landmark positions. The batch row, as in the simulation, is
  the latest pose of the batch MAP over the data so far, scored where it re-solved (every
  ``batch_every`` steps); ``smoothed_position_rmse`` is its final solution over all poses.

Per estimator (one run, so averages are over scored time steps): ``pose_position_rmse``
``= sqrt(mean_k |dp_k|^2)``, ``position_error_mean`` ``= mean_k |dp_k|`` (the paper's Fig. 2
quantity), ``position_error_median``/``_max``/``_final``, ``position_error_series`` (one value
per step, ``null`` where not scored), ``step_median_s`` (median update time), ``wall_time_s``,
``diverged_runs`` (1 if the position error ever exceeds 15 m), ``step_median_first10_s`` /
``step_median_last10_s`` (median update time over the first / last 10% of the steps),
``failed_runs`` / ``failures_by_type`` (1 and the exception type if the estimator raised),
for the windows ``reactivations`` (map landmarks seen again) and the median / 95th percentile /
maximum distance from their estimates to their prior estimates (PL's and OC's Jacobian points,
``reactivated_prior_offset_*``, m); for UTIAS also
``pose_heading_rmse``, ``pose_nees`` (time average), ``pose_nees_median`` (median over
scored steps), ``pose_nees_series``, ``landmark_rmse``, ``landmark_nees``,
``landmark_nees_median``, ``landmark_tracks``.

Window defaults (:func:`default_window`): Victoria Park keeps :class:`WindowConfig` (20 poses,
10 landmarks): a 20-pose window observes at most 9 distinct trees, so the cap only ever removes
landmarks no window pose sees. UTIAS uses 20 poses and **no landmark cap**: the map has only 17
landmarks and a 20-pose window at 2 Hz sees a median of 12 distinct ones (up to 17), so a cap of
10 would marginalize landmarks that window poses still observe at 67 % of the steps (each then
re-entering as a new, prior-less track); without the cap no landmark leaves and the state is
bounded by the map size. UTIAS is subsampled to
:data:`~swf_gtsam.datasets.BENCHMARK_SUBSAMPLE` (every 5th raw step, 2 Hz) by default.
"""

from __future__ import annotations

import dataclasses
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from swf_gtsam.batch import CONVERGE_ITERATIONS
from swf_gtsam.datasets import (
    BENCHMARK_END_TIME,
    BENCHMARK_START_TIME,
    BENCHMARK_SUBSAMPLE,
    load_utias,
    load_victoria_park,
)
from swf_gtsam.datasets.utias import check_data_file
from swf_gtsam.errors import ConfigurationError
from swf_gtsam.experiments.files import json_safe, write_json
from swf_gtsam.experiments.montecarlo import failure_counts, reactivation_summary
from swf_gtsam.experiments.progress import announce, progress_bar
from swf_gtsam.experiments.runner import (
    RunRecord,
    WindowConfig,
    run_estimators,
)
from swf_gtsam.experiments.warmup import WARM_UP_MESSAGE, measurement_kinds, warm_up
from swf_gtsam.metrics import (
    DIVERGENCE_THRESHOLD_M,
    landmark_error,
    nees,
    pose_error_local,
    summarize_landmark_tracks,
)
from swf_gtsam.plotting import save_fig2
from swf_gtsam.stream import Stream

__all__ = [
    "DATASETS",
    "POLICIES",
    "REFERENCE_ITERATIONS",
    "DatasetRecords",
    "default_window",
    "load_dataset",
    "run_dataset",
    "run_dataset_with_records",
    "write_dataset_outputs",
    "summary_lines",
    "dataset_title",
    "final_window_ellipses",
    "DATASET_FILES",
]

#: Data set names accepted by :func:`run_dataset` (the CLI's spelling).
DATASETS = ("victoria-park", "utias")
#: Window policies; batch MAP is always run as well.
POLICIES = ("std", "pl", "oc")
#: Every window policy accepted: the defaults and the invariant policy (design page 10).
KNOWN_POLICIES = (*POLICIES, "inv")
#: Gauss-Newton iterations at most for the final batch solve (the reference).
REFERENCE_ITERATIONS = CONVERGE_ITERATIONS

_ALIASES = {
    "victoria-park": "victoria-park",
    "victoria_park": "victoria-park",
    "victoriapark": "victoria-park",
    "utias": "utias",
}


@dataclass
class DatasetRecords:
    """What the figures need beyond ``results.json``.

    Attributes:
        runs: the :class:`RunRecord` of every estimator (``"batch"`` and the policies).
        reference_poses: ``(n, 3)`` reference poses (batch final solution or the truth;
            NaN rows where unknown).
        landmarks: ``(m, 2)`` reference landmark positions (batch estimates or the truth).
        trajectories: ``(n, 2)`` positions drawn per estimator (the windows' latest poses;
            the batch's final solution).
        position_errors: ``(n,)`` position error per step per estimator (NaN = not scored).
    """

    runs: dict[str, RunRecord]
    reference_poses: np.ndarray
    landmarks: np.ndarray
    trajectories: dict[str, np.ndarray]
    position_errors: dict[str, np.ndarray]


def _canonical(name: str) -> str:
    key = name.strip().lower()
    if key not in _ALIASES:
        raise ConfigurationError(f"unknown data set {name!r}; choose from {list(DATASETS)}")
    return _ALIASES[key]


def _policies(policies: Sequence[str]) -> tuple[str, ...]:
    out = tuple(p.strip().lower() for p in policies if p.strip())
    bad = [p for p in out if p not in KNOWN_POLICIES]
    if bad or not out:
        raise ConfigurationError(
            f"policies must be a non-empty subset of {list(KNOWN_POLICIES)}, got {list(policies)}"
        )
    if len(set(out)) != len(out):
        raise ConfigurationError(f"duplicate policies in {list(policies)}")
    return out


def default_window(name: str) -> WindowConfig:
    """The window of a data set (see the module docstring for the reasons).

    Victoria Park: :class:`WindowConfig` (20 poses, 10 landmarks); UTIAS: 20 poses, no
    landmark cap.
    """
    if _canonical(name) == "utias":
        return dataclasses.replace(WindowConfig(), max_landmarks=None)
    return WindowConfig()


def load_dataset(
    name: str,
    *,
    half: bool = False,
    data_file: str | Path | None = None,
    max_steps: int | None = None,
    subsample: int | None = None,
) -> Stream:
    """Load a data set as a stream (UTIAS: default subsample ``BENCHMARK_SUBSAMPLE``)."""
    canonical = _canonical(name)
    if max_steps is not None and max_steps < 1:
        raise ConfigurationError(f"max_steps must be >= 1, got {max_steps}")
    if canonical == "victoria-park":
        if subsample is not None:
            raise ConfigurationError("subsample applies to UTIAS only")
        if data_file is not None:
            check_data_file(data_file)
        return load_victoria_park(data_file, half=half, max_steps=max_steps)
    if half:
        raise ConfigurationError("half applies to Victoria Park only")
    stream = load_utias(
        data_file,
        subsample=BENCHMARK_SUBSAMPLE if subsample is None else subsample,
        start_time=BENCHMARK_START_TIME,
        end_time=BENCHMARK_END_TIME,
    )
    if max_steps is not None and max_steps < len(stream):
        metadata = dict(stream.metadata)
        metadata.update(max_steps=max_steps, n_steps=max_steps)
        stream = dataclasses.replace(stream, steps=stream.steps[:max_steps], metadata=metadata)
    return stream


def _json_series(x: np.ndarray) -> list[float | None]:
    return json_safe(np.asarray(x, dtype=float))  # type: ignore[no-any-return]


def _finite_stats(x: np.ndarray) -> dict[str, Any]:
    v = np.asarray(x, dtype=float)
    good = v[np.isfinite(v)]
    if good.size == 0:
        nan = float("nan")
        return {
            "pose_position_rmse": nan,
            "position_error_mean": nan,
            "position_error_median": nan,
            "position_error_max": nan,
            "position_error_final": nan,
            "n_scored_steps": 0,
            "diverged_runs": 0,
        }
    return {
        "pose_position_rmse": float(np.sqrt(np.mean(good**2))),
        "position_error_mean": float(np.mean(good)),
        "position_error_median": float(np.median(good)),
        "position_error_max": float(np.max(good)),
        "position_error_final": float(good[-1]),
        "n_scored_steps": int(good.size),
        "diverged_runs": int(np.max(good) > DIVERGENCE_THRESHOLD_M),
    }


def _timing(record: RunRecord) -> dict[str, Any]:
    """Median update time overall and over the first and the last 10% of the steps."""
    times = np.asarray(record.step_times, dtype=float)
    tenth = max(times.size // 10, 1)
    return {
        "step_median_s": float(np.median(times)),
        "step_median_first10_s": float(np.median(times[:tenth])),
        "step_median_last10_s": float(np.median(times[-tenth:])),
        "wall_time_s": float(record.wall_time_s),
    }


def _final_poses(record: RunRecord) -> np.ndarray:
    if record.final_poses is None:
        raise ConfigurationError("the batch record has no final solution")
    return np.asarray(record.final_poses, dtype=float)


def _score_against_batch(
    runs: Mapping[str, RunRecord],
) -> tuple[dict[str, Any], np.ndarray, np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Victoria Park: every window's latest pose against the batch's final solution."""
    batch = runs["batch"]
    reference = _final_poses(batch)
    ref_landmarks = {lid: est for (lid, _), (est, _) in batch.tracks.items()}
    estimators: dict[str, Any] = {}
    trajectories: dict[str, np.ndarray] = {}
    errors: dict[str, np.ndarray] = {}
    for name, record in runs.items():
        if name == "batch":
            est = reference
        else:
            est = record.pose_estimates
        err = np.linalg.norm(est[:, :2] - reference[:, :2], axis=1)
        lm = [
            landmark_error(e, ref_landmarks[lid])
            for (lid, _), (e, _) in record.tracks.items()
            if lid in ref_landmarks
        ]
        lm_rmse = float(np.sqrt(np.mean([d @ d for d in lm]))) if lm else float("nan")
        entry = _finite_stats(err)
        entry.update(
            position_error_series=_json_series(err),
            landmark_rmse=lm_rmse,
            landmark_tracks=len(record.tracks),
            is_reference=name == "batch",
            **_timing(record),
        )
        if name == "batch":
            entry["final_iterations"] = batch.final_iterations
        estimators[name] = entry
        trajectories[name] = est[:, :2].copy()
        errors[name] = err
    landmarks = np.array([ref_landmarks[k] for k in sorted(ref_landmarks)]).reshape(-1, 2)
    return estimators, reference, landmarks, trajectories, errors


def _score_against_truth(
    stream: Stream, runs: Mapping[str, RunRecord]
) -> tuple[dict[str, Any], np.ndarray, np.ndarray, dict[str, np.ndarray], dict[str, np.ndarray]]:
    """UTIAS: latest poses and landmark tracks against the Vicon truth (local chart NEES)."""
    truth = stream.true_poses()
    true_landmarks = stream.true_landmarks or {}
    estimators: dict[str, Any] = {}
    trajectories: dict[str, np.ndarray] = {}
    errors: dict[str, np.ndarray] = {}
    for name, record in runs.items():
        est = record.pose_estimates
        e_local = pose_error_local(est, truth)  # NaN where no truth or not scored
        q = np.asarray(nees(e_local, record.pose_covariances), dtype=float)
        dp = np.linalg.norm(truth[:, :2] - est[:, :2], axis=1)
        scored = np.isfinite(q) & np.isfinite(dp)
        dp = np.where(scored, dp, np.nan)
        q = np.where(scored, q, np.nan)
        heading = np.where(scored, e_local[:, 2], np.nan)
        tracks = [
            (landmark_error(e, true_landmarks[lid]), c)
            for (lid, _), (e, c) in record.tracks.items()
            if lid in true_landmarks
        ]
        lms = summarize_landmark_tracks(tracks)
        entry = _finite_stats(dp)
        good_q = q[np.isfinite(q)]
        pose_nees = float(np.mean(good_q)) if good_q.size else float("nan")
        entry.update(
            position_error_series=_json_series(dp),
            pose_heading_rmse=float(np.sqrt(np.nanmean(heading**2))) if good_q.size else np.nan,
            pose_nees=pose_nees,
            pose_nees_median=float(np.median(good_q)) if good_q.size else float("nan"),
            pose_nees_over_3=pose_nees / 3.0,
            pose_nees_series=_json_series(q),
            landmark_rmse=lms.rmse,
            landmark_nees=lms.nees_mean,
            landmark_nees_median=lms.nees_median,
            landmark_tracks=lms.n_tracks,
            is_reference=False,
            **_timing(record),
        )
        if name == "batch":
            final = _final_poses(record)
            smooth = np.linalg.norm(truth[:, :2] - final[:, :2], axis=1)
            entry["smoothed_position_rmse"] = float(np.sqrt(np.nanmean(smooth**2)))
            entry["final_iterations"] = record.final_iterations
            trajectories[name] = final[:, :2].copy()
        else:
            trajectories[name] = est[:, :2].copy()
        estimators[name] = entry
        errors[name] = dp
    ids = sorted(true_landmarks)
    landmarks = np.array([true_landmarks[i] for i in ids], dtype=float).reshape(-1, 2)
    return estimators, truth, landmarks, trajectories, errors


def run_dataset_with_records(
    name: str,
    *,
    half: bool = False,
    policies: Sequence[str] = POLICIES,
    data_file: str | Path | None = None,
    max_steps: int | None = None,
    subsample: int | None = None,
    window: WindowConfig | None = None,
    progress: bool = False,
    warm_up_first: bool = True,
) -> tuple[dict[str, Any], DatasetRecords]:
    """:func:`run_dataset` that also returns the records the figures are drawn from."""
    canonical = _canonical(name)
    chosen = _policies(policies)
    config = window if window is not None else default_window(canonical)
    stream = load_dataset(
        canonical, half=half, data_file=data_file, max_steps=max_steps, subsample=subsample
    )
    n = len(stream)
    if progress:
        print(
            f"{canonical}: loaded {stream.metadata.get('source', data_file)} ({n} steps)",
            file=sys.stderr,
            flush=True,
        )
    if warm_up_first:
        with announce(WARM_UP_MESSAGE, enabled=progress):
            warm_up(config, ["batch", *chosen], measurement_kinds(stream))
    start = time.perf_counter()
    with progress_bar(n, f"{canonical}: batch, {', '.join(chosen)}", enabled=progress) as step:
        runs: dict[str, RunRecord] = run_estimators(
            stream,
            ["batch", *chosen],
            config,
            final_iterations=REFERENCE_ITERATIONS,
            progress=lambda _k: step(1),
        )
    wall = time.perf_counter() - start

    if canonical == "victoria-park":
        reference = "batch"
        scored = _score_against_batch(runs)
    else:
        reference = "ground_truth"
        scored = _score_against_truth(stream, runs)
    estimators, ref_poses, landmarks, trajectories, errors = scored
    for name, record in runs.items():
        estimators[name].update(failure_counts([record.failure]))
        if name != "batch":
            estimators[name].update(
                reactivation_summary([offset for _, _, offset in record.reactivations])
            )
            estimators[name]["runaway_drops"] = len(record.dropped)
    first = runs[chosen[0]]
    # a landmark the runaway guard dropped in one window only makes the windows differ
    identical = all(
        runs[p].marginalized == first.marginalized and runs[p].dropped == first.dropped
        for p in chosen
    )
    meta = stream.metadata
    cfg: dict[str, Any] = {
        "stream": stream.name,
        "data_file": str(meta.get("source", data_file)),
        "half": half,
        "max_steps": max_steps,
        "n_steps": n,
        "n_observations": meta.get("n_observations"),
        "n_landmarks": meta.get("n_landmarks"),
        "policies": list(chosen),
        "window": config.as_dict(),
        "map_size": config.map_size,
        "window_choice": _window_note(
            canonical,
            window is not None
            and dataclasses.replace(window, map_size=0) != default_window(canonical),
        ),
        "reference_iterations": REFERENCE_ITERATIONS,
        "initial_pose": [float(v) for v in stream.initial_pose],
        "initial_pose_sigma": [float(v) for v in stream.initial_pose_sigma],
    }
    if canonical == "utias":
        cfg.update(
            subsample=meta.get("subsample"),
            subsample_default=BENCHMARK_SUBSAMPLE,
            rate_hz=meta.get("rate_hz"),
            lateral_sigma=meta.get("lateral_sigma"),
            n_steps_without_truth=meta.get("n_steps_without_truth"),
            alignment="none: the estimate starts at the true first pose",
        )
    results = {
        "dataset": canonical,
        "config": cfg,
        "reference": reference,
        "estimators": estimators,
        "identical_windows": identical,
        "divergence_threshold": DIVERGENCE_THRESHOLD_M,
        "wall_time_s": wall,
    }
    records = DatasetRecords(runs, ref_poses, landmarks, trajectories, errors)
    return results, records


def _window_note(name: str, explicit: bool) -> str:
    if explicit:
        return "given by the caller"
    if name == "utias":
        return (
            "20 poses, no landmark cap: 17 landmarks; a 20-pose window at 2 Hz sees a median "
            "of 12 distinct ones, so a cap of 10 would push out landmarks still observed"
        )
    return (
        "WindowConfig() (20 poses, 10 landmarks): a 20-pose window sees at most 9 distinct "
        "landmarks, so the cap only removes landmarks no window pose observes"
    )


def run_dataset(
    name: str,
    *,
    half: bool = False,
    policies: Sequence[str] = POLICIES,
    data_file: str | Path | None = None,
    max_steps: int | None = None,
    subsample: int | None = None,
    window: WindowConfig | None = None,
    progress: bool = False,
    warm_up_first: bool = True,
) -> dict[str, Any]:
    """Run batch MAP and the window policies on a real data set; the ``results.json`` content.

    Args:
        name: ``"victoria-park"`` or ``"utias"``.
        half: Victoria Park only: the first half of the run (as the paper).
        policies: window policies to run (batch MAP always runs: the reference on Victoria
            Park, an estimator row on both).
        data_file: the data file (default: the gtsam wheel's ``victoria_park.txt``; for UTIAS
            :func:`~swf_gtsam.datasets.resolve_utias_path`).
        max_steps: keep at most this many steps.
        subsample: UTIAS only: keep every k-th raw step (default ``BENCHMARK_SUBSAMPLE`` = 5).
        window: window settings (default :func:`default_window`).
        progress: the loaded file, a one-line warm-up message and a bar over the steps on
            stderr.
        warm_up_first: run every estimator on a short simulated stream first, so that no
            estimator's time includes the compilation of the kernels.

    Returns:
        ``{"dataset", "config", "reference", "estimators": {name: {...}}, ...}`` as described in
        the module docstring.
    """
    results, _ = run_dataset_with_records(
        name,
        half=half,
        policies=policies,
        data_file=data_file,
        max_steps=max_steps,
        subsample=subsample,
        window=window,
        progress=progress,
        warm_up_first=warm_up_first,
    )
    return results


#: The files :func:`write_dataset_outputs` writes (``fig2_nees.png`` for UTIAS only).
DATASET_FILES = ("results.json", "fig2_traj.png", "fig2_error.png", "fig2_nees.png")

#: What the UTIAS NEES figure says about its level (the batch MAP is far above 3 as well).
UTIAS_NEES_NOTE = (
    "Every estimator, the batch MAP too, is above 3: the data deviate from the model\n"
    "(a lateral odometry drift the unicycle model covers only partly; datasets/utias.py)."
)

_TITLES = {"victoria-park": "Victoria Park", "utias": 'UTIAS "Lost in the Woods"'}


def dataset_title(results: Mapping[str, Any]) -> str:
    """The figures' title: data set, file, steps; one run (real data has no seeds)."""
    cfg = results["config"]
    name = results["dataset"]
    part = " (first half)" if cfg.get("half") else ""
    rate = f" at {cfg['rate_hz']:g} Hz" if cfg.get("rate_hz") else ""
    return (
        f"{_TITLES.get(name, name)}{part}: {Path(cfg['data_file']).name}, "
        f"{cfg['n_steps']} steps{rate}, one run"
    )


def final_window_ellipses(
    records: DatasetRecords,
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per window policy: the final window's positions and world-frame covariances.

    Positions ``(m, 2)`` and covariances ``(m, 2, 2)`` of its poses and landmarks.

    A pose's marginal is in GTSAM's local frame (translation in the robot frame), so its
    position block is rotated into the world: ``R(theta) P_tt R(theta)^T``.
    """
    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    for name, record in records.runs.items():
        if not record.final_window:
            continue
        means, covs = [], []
        for x, cov in record.final_window.values():
            if x.size == 3:
                c, s_ = np.cos(x[2]), np.sin(x[2])
                rot = np.array([[c, -s_], [s_, c]])
                covs.append(rot @ cov[:2, :2] @ rot.T)
            else:
                covs.append(cov[:2, :2])
            means.append(x[:2])
        out[name] = (np.array(means).reshape(-1, 2), np.array(covs).reshape(-1, 2, 2))
    return out


def write_dataset_outputs(
    results: Mapping[str, Any], records: DatasetRecords, out_dir: str | Path
) -> list[Path]:
    """Write ``results.json`` and the figures of :func:`~swf_gtsam.plotting.save_fig2`.

    ``fig2_nees.png`` only with ground truth (UTIAS).

    The estimator that is the reference (the batch MAP on Victoria Park) is drawn once, as
    the reference, and has no error curve (it would be zero).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = [write_json(dict(results), out / "results.json")]
    n = records.reference_poses.shape[0]
    estimators = results["estimators"]
    shown = [k for k in records.trajectories if not estimators.get(k, {}).get("is_reference")]
    truth = results["reference"] == "ground_truth"
    fig: dict[str, Any] = {
        "trajectories": {k: records.trajectories[k] for k in shown},
        "reference": records.reference_poses[:, :2],
        "reference_label": "ground truth" if truth else "batch MAP final solution (reference)",
        "landmarks": records.landmarks,
        "steps": np.arange(n),
        "position_errors": {k: records.position_errors[k] for k in shown},
        "ellipses": final_window_ellipses(records),
    }
    if truth:
        fig["pose_nees"] = {k: estimators[k]["pose_nees_series"] for k in shown}
        fig["nees_note"] = UTIAS_NEES_NOTE
    paths.extend(save_fig2(fig, out, title=dataset_title(results)))
    return paths


def summary_lines(results: Mapping[str, Any]) -> list[str]:
    """What ``swf-gtsam dataset`` prints: one line per estimator."""
    ref = results["reference"]
    cfg = results["config"]
    lines = [
        f"{results['dataset']}: {cfg['n_steps']} steps of {cfg['data_file']}, "
        f"reference {ref}, identical windows {results['identical_windows']}"
    ]
    for name, e in results["estimators"].items():
        text = (
            f"  {name:5s} mean pos err {e['position_error_mean']:.3f} m, "
            f"RMSE {e['pose_position_rmse']:.3f} m, step {1e3 * e['step_median_s']:.1f} ms"
        )
        if "pose_nees" in e:
            text += (
                f", pose NEES {e['pose_nees']:.2f} (median {e['pose_nees_median']:.2f}), "
                f"landmark RMSE {e['landmark_rmse']:.3f} m NEES {e['landmark_nees']:.2f}"
            )
        if e.get("is_reference"):
            text += " (the reference)"
        lines.append(text)
    return lines
