"""Markdown tables of the results in the layout of the paper's Table I.

An estimator's results are a flat mapping with the keys of :data:`RESULT_KEYS`
(``landmark_rmse``, ``landmark_nees``, ``pose_position_rmse`` ... see
:func:`results_entry`); missing keys print as a dash, so partial results render too.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from typing import Any

from swf_gtsam.metrics import LandmarkConsistencySummary, PoseConsistencySummary, chi2_bounds
from swf_gtsam.plotting import estimator_label

__all__ = ["RESULT_KEYS", "PAPER_TABLE1", "results_entry", "table1_markdown"]

#: The keys of one estimator's results (all optional when rendering).
RESULT_KEYS = (
    "landmark_rmse",
    "landmark_nees",
    "pose_position_rmse",
    "pose_heading_rmse",
    "pose_nees",
    "pose_nees_median",
    "landmark_nees_median",
    "diverged_runs",
    "landmark_tracks",
    "wall_time_s",
)

#: The paper's Table I (landmark position, averaged over all landmarks and 50 runs).
PAPER_TABLE1: Mapping[str, Mapping[str, float]] = {
    "batch": {"landmark_rmse": 0.5184, "landmark_nees": 3.7769},
    "std": {"landmark_rmse": 2.7449, "landmark_nees": 42.1306},
    "pl": {"landmark_rmse": 2.6713, "landmark_nees": 12.3615},
    "oc": {"landmark_rmse": 2.6235, "landmark_nees": 9.5719},
}

_DASH = "–"


def results_entry(
    pose: PoseConsistencySummary | None = None,
    landmarks: LandmarkConsistencySummary | None = None,
    wall_time_s: float | None = None,
) -> dict[str, Any]:
    """One estimator's results in the :data:`RESULT_KEYS` schema from the metric summaries.

    Pose entries are the time averages of the per-step curves over runs (Fig. 1);
    ``pose_nees_median`` is the median over runs of each run's time-averaged NEES.
    """
    out: dict[str, Any] = {}
    if landmarks is not None:
        out.update(
            landmark_rmse=landmarks.rmse,
            landmark_nees=landmarks.nees_mean,
            landmark_nees_median=landmarks.nees_median,
            landmark_tracks=landmarks.n_tracks,
        )
    if pose is not None:
        out.update(
            pose_position_rmse=pose.position_rmse_mean,
            pose_heading_rmse=pose.heading_rmse_mean,
            pose_nees=pose.nees_mean,
            pose_nees_median=pose.nees_median,
            diverged_runs=pose.diverged_runs,
        )
    if wall_time_s is not None:
        out["wall_time_s"] = wall_time_s
    return out


def _fmt(value: Any, digits: int = 4) -> str:
    if value is None:
        return _DASH
    if isinstance(value, bool):
        return str(value)
    if isinstance(value, numbers.Integral):
        return str(int(value))
    try:
        x = float(value)
    except (TypeError, ValueError):
        return str(value)
    if math.isnan(x):
        return "nan"
    return f"{x:.{digits}f}"


def _band(dof: int, n: Any) -> str:
    if n is None or int(n) < 1:
        return _DASH
    lo, hi = chi2_bounds(dof, int(n))
    return f"[{lo:.2f}, {hi:.2f}]"


def _row(label: str, cells: list[str]) -> str:
    return "| " + " | ".join([label, *cells]) + " |"


def table1_markdown(
    estimators: Mapping[str, Mapping[str, Any]],
    paper: Mapping[str, Mapping[str, float]] | None = PAPER_TABLE1,
    *,
    n_runs: int | None = None,
) -> str:
    """Render our results beside the paper's Table I as two markdown tables.

    The first table is the paper's Table I (landmark position, one column per estimator):
    RMSE (m) and mean NEES, each followed by the paper's value, then the median NEES, the
    number of tracks N and the 95% band ``chi2_bounds(2, N)`` of the mean NEES (expected 2).
    The second gives the latest robot pose, time-averaged over the run (Fig. 1): position
    RMSE (m), heading RMSE (rad), mean and median NEES (expected 3; band
    ``chi2_bounds(3, n_runs)`` if ``n_runs`` is given), diverged runs and wall time.

    Args:
        estimators: {estimator: results} with the :data:`RESULT_KEYS` keys; columns follow
            the mapping's order, labels use the paper's names for batch/std/pl/oc.
        paper: {estimator: {"landmark_rmse", "landmark_nees"}}; defaults to
            :data:`PAPER_TABLE1`, ``None`` omits the paper rows.
        n_runs: Monte Carlo runs behind the pose averages (for the pose NEES band).
    """
    names = list(estimators)
    header = _row("", [estimator_label(n) for n in names])
    rule = "|" + "---|" * (len(names) + 1)

    def cells(
        key: str, source: Mapping[str, Mapping[str, Any]] | None, digits: int = 4
    ) -> list[str]:
        return [_fmt((source or {}).get(n, {}).get(key), digits) for n in names]

    lm = [
        "**Landmark position** (Table I of the paper)",
        "",
        header,
        rule,
        _row("RMSE (m)", cells("landmark_rmse", estimators)),
    ]
    if paper is not None:
        lm.append(_row("RMSE (m), paper", cells("landmark_rmse", paper)))
    lm.append(_row("NEES, mean", cells("landmark_nees", estimators)))
    if paper is not None:
        lm.append(_row("NEES, paper", cells("landmark_nees", paper)))
    lm += [
        _row("NEES, median", cells("landmark_nees_median", estimators)),
        _row("tracks N", cells("landmark_tracks", estimators)),
        _row(
            "NEES 95% band (N tracks)",
            [_band(2, estimators[n].get("landmark_tracks")) for n in names],
        ),
    ]

    pose = [
        "**Latest robot pose** (time average over the run; N = runs)",
        "",
        header,
        rule,
        _row("position RMSE (m)", cells("pose_position_rmse", estimators)),
        _row("heading RMSE (rad)", cells("pose_heading_rmse", estimators)),
        _row("NEES, mean", cells("pose_nees", estimators)),
        _row("NEES, median over runs", cells("pose_nees_median", estimators)),
    ]
    if n_runs is not None:
        pose.append(_row(f"NEES 95% band (N = {n_runs})", [_band(3, n_runs)] * len(names)))
    pose += [
        _row("diverged runs", cells("diverged_runs", estimators)),
        _row("wall time (s)", cells("wall_time_s", estimators, digits=2)),
    ]
    return "\n".join([*lm, "", *pose]) + "\n"
