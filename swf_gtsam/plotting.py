"""Figures of the paper (Fig. 1: latest-pose NEES and RMSE; Fig. 2: Victoria Park) and timings.

The ``plot_*`` functions draw on a given matplotlib ``Axes`` and return it; the ``save_*``
wrappers build ``matplotlib.figure.Figure`` objects with an Agg canvas directly, so nothing
touches pyplot's global state or needs a display. Each estimator keeps one color everywhere
(:data:`ESTIMATOR_COLORS`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import ArrayLike

from swf_gtsam.errors import ConfigurationError
from swf_gtsam.metrics import PoseConsistencySummary, chi2_bounds

__all__ = [
    "ESTIMATOR_COLORS",
    "ESTIMATOR_LABELS",
    "estimator_color",
    "estimator_label",
    "plot_nees_series",
    "plot_rmse_series",
    "plot_trajectories",
    "plot_error_series",
    "plot_step_times",
    "fig1_data",
    "save_fig1",
    "save_fig2",
    "save_step_times",
]

#: One color per estimator, shared by every figure (tab10 entries, color-blind friendly order).
ESTIMATOR_COLORS: Mapping[str, str] = {
    "batch": "#000000",
    "std": "#d62728",
    "pl": "#1f77b4",
    "oc": "#2ca02c",
    "isam2": "#9467bd",
    "gtsam_batch_fls": "#ff7f0e",
    "gtsam_incremental_fls": "#8c564b",
}

#: Legend labels in the paper's wording.
ESTIMATOR_LABELS: Mapping[str, str] = {
    "batch": "Batch MAP",
    "std": "Std-SWF",
    "pl": "PL-SWF",
    "oc": "OC-SWF",
    "isam2": "iSAM2",
    "gtsam_batch_fls": "GTSAM batch FLS",
    "gtsam_incremental_fls": "GTSAM incremental FLS",
}

_FALLBACK_COLORS = ("#e377c2", "#7f7f7f", "#bcbd22", "#17becf")

# Pixel density of the saved PNGs: enough for a paper column, small files.
_DPI = 150


def estimator_color(name: str) -> str:
    """The color of estimator ``name`` (a stable fallback for unknown names)."""
    if name in ESTIMATOR_COLORS:
        return ESTIMATOR_COLORS[name]
    return _FALLBACK_COLORS[sum(map(ord, name)) % len(_FALLBACK_COLORS)]


def estimator_label(name: str) -> str:
    """The legend label of estimator ``name`` (the name itself if unknown)."""
    return ESTIMATOR_LABELS.get(name, name)


def _series(values: ArrayLike, n: int, name: str) -> np.ndarray:
    v = np.asarray(
        [np.nan if x is None else x for x in np.asarray(values, dtype=object).reshape(-1)],
        dtype=float,
    )
    if v.size != n:
        raise ConfigurationError(f"series {name!r} has {v.size} values for {n} steps")
    return v


def _scored(x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Only the scored (finite) points: batch MAP is scored every K steps, drawn joined."""
    keep = np.isfinite(y)
    return x[keep], y[keep]


def _plot_lines(
    ax: Axes, steps: ArrayLike, series_by_estimator: Mapping[str, ArrayLike], ylabel: str
) -> Axes:
    """One line per estimator over the time steps (only scored points), labelled axes."""
    x = np.asarray(steps, dtype=float).reshape(-1)
    for name, values in series_by_estimator.items():
        ax.plot(
            *_scored(x, _series(values, x.size, name)),
            color=estimator_color(name),
            label=estimator_label(name),
            linewidth=1.0,
        )
    ax.set_xlabel("time step")
    ax.set_ylabel(ylabel)
    ax.legend(loc="best", fontsize="small")
    ax.grid(True, alpha=0.3)
    return ax


def plot_nees_series(
    ax: Axes,
    steps: ArrayLike,
    series_by_estimator: Mapping[str, ArrayLike],
    bounds: tuple[float, float] | None = None,
    dof: int = 3,
    *,
    log_scale: bool = True,
) -> Axes:
    """Average NEES over time per estimator with the chi-square band ``bounds`` shaded.

    ``bounds`` is usually ``chi2_bounds(dof, n_runs)`` (N = runs); the expected value ``dof``
    is drawn as a dashed line. A log y-axis (default) keeps a diverging estimator readable.
    """
    if bounds is not None:
        ax.axhspan(bounds[0], bounds[1], color="0.85", zorder=0, label="95% bounds")
    ax.axhline(dof, color="0.4", linestyle="--", linewidth=0.8, label=f"expected ({dof})")
    if log_scale:
        ax.set_yscale("log")
    return _plot_lines(ax, steps, series_by_estimator, "NEES")


def plot_rmse_series(
    ax: Axes,
    steps: ArrayLike,
    series_by_estimator: Mapping[str, ArrayLike],
    *,
    ylabel: str = "position RMSE (m)",
) -> Axes:
    """RMSE over time per estimator (e.g. latest-pose position RMSE over Monte Carlo runs)."""
    return _plot_lines(ax, steps, series_by_estimator, ylabel)


def plot_trajectories(
    ax: Axes,
    trajectories: Mapping[str, ArrayLike],
    reference: ArrayLike | None = None,
    landmarks: ArrayLike | None = None,
    *,
    reference_label: str = "reference",
) -> Axes:
    """Estimated ``(n, 2)`` trajectories, an optional reference path and landmark positions."""
    if landmarks is not None:
        lm = np.asarray(landmarks, dtype=float).reshape(-1, 2)
        ax.scatter(lm[:, 0], lm[:, 1], s=6, marker="+", color="0.5", label="landmarks")
    if reference is not None:
        ref = np.asarray(reference, dtype=float)
        ax.plot(
            ref[:, 0], ref[:, 1], color="0.3", linestyle="--", linewidth=1.0, label=reference_label
        )
    for name, traj in trajectories.items():
        t = np.asarray(traj, dtype=float)
        ax.plot(
            t[:, 0],
            t[:, 1],
            color=estimator_color(name),
            label=estimator_label(name),
            linewidth=1.0,
        )
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best", fontsize="small")
    ax.grid(True, alpha=0.3)
    return ax


def plot_error_series(
    ax: Axes,
    steps: ArrayLike,
    errors_by_estimator: Mapping[str, ArrayLike],
    *,
    ylabel: str = "position error (m)",
) -> Axes:
    """Error of one run over time per estimator (Fig. 2: robot position error vs reference)."""
    return _plot_lines(ax, steps, errors_by_estimator, ylabel)


def plot_step_times(
    ax: Axes,
    times_by_estimator: Mapping[str, ArrayLike],
    steps: ArrayLike | None = None,
    *,
    log_scale: bool = True,
) -> Axes:
    """Wall-clock time per update (s) per estimator, log y-axis by default."""
    for name, values in times_by_estimator.items():
        t = np.asarray(values, dtype=float).reshape(-1)
        x = np.arange(t.size) if steps is None else _series(steps, t.size, f"steps of {name}")
        ax.plot(x, t, color=estimator_color(name), label=estimator_label(name), linewidth=0.8)
    if log_scale:
        ax.set_yscale("log")
    ax.set_xlabel("time step")
    ax.set_ylabel("update time (s)")
    ax.legend(loc="best", fontsize="small")
    ax.grid(True, alpha=0.3, which="both")
    return ax


def _new_figure(width: float = 6.4, height: float = 4.0) -> tuple[Figure, Axes]:
    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    return fig, fig.add_subplot(1, 1, 1)


def _save(fig: Figure, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=_DPI)
    return path


def fig1_data(steps: ArrayLike, summaries: Mapping[str, PoseConsistencySummary]) -> dict[str, Any]:
    """Build the input of :func:`save_fig1` from per-estimator pose summaries."""
    n_runs = max((s.n_runs for s in summaries.values()), default=1)
    return {
        "steps": np.asarray(steps),
        "pose_nees": {k: s.nees for k, s in summaries.items()},
        "pose_position_rmse": {k: s.position_rmse for k, s in summaries.items()},
        "pose_heading_rmse": {k: s.heading_rmse for k, s in summaries.items()},
        "n_runs": n_runs,
    }


def save_fig1(results: Mapping[str, Any], out_dir: str | Path) -> list[Path]:
    """Write Fig. 1: ``fig1_nees.png`` (latest-pose NEES) and ``fig1_rmse.png`` (RMSE).

    Args:
        results: a mapping with keys
            ``"steps"`` (n,); ``"pose_nees"`` {estimator: (n,)} average NEES over runs;
            ``"pose_position_rmse"`` {estimator: (n,)}; optionally ``"pose_heading_rmse"``
            {estimator: (n,)} (rad, drawn below the position RMSE in degrees), ``"nees_bounds"``
            (lo, hi), or ``"n_runs"`` to compute them as ``chi2_bounds(3, n_runs)``.
            :func:`fig1_data` builds it from :class:`PoseConsistencySummary` objects.
        out_dir: directory (created if missing).

    Returns:
        the paths written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    try:
        steps = results["steps"]
        nees_series = results["pose_nees"]
        rmse_series = results["pose_position_rmse"]
    except KeyError as exc:
        raise ConfigurationError(f"save_fig1: results lack key {exc.args[0]!r}") from None
    bounds = results.get("nees_bounds")
    if bounds is None and results.get("n_runs"):
        bounds = chi2_bounds(3, int(results["n_runs"]))

    fig, ax = _new_figure()
    plot_nees_series(ax, steps, nees_series, bounds=None if bounds is None else tuple(bounds))
    ax.set_title("Latest robot pose: average NEES")
    paths = [_save(fig, out / "fig1_nees.png")]

    heading = results.get("pose_heading_rmse")
    if heading:
        fig = Figure(figsize=(6.4, 5.6))
        FigureCanvasAgg(fig)
        ax_p, ax_h = fig.subplots(2, 1, sharex=True)
        plot_rmse_series(ax_p, steps, rmse_series)
        ax_p.set_xlabel("")
        plot_rmse_series(
            ax_h,
            steps,
            {k: np.degrees(np.asarray(v, dtype=float)) for k, v in heading.items()},
            ylabel="heading RMSE (deg)",
        )
    else:
        fig, ax_p = _new_figure()
        plot_rmse_series(ax_p, steps, rmse_series)
    ax_p.set_title("Latest robot pose: RMSE")
    paths.append(_save(fig, out / "fig1_rmse.png"))
    return paths


def save_fig2(results: Mapping[str, Any], out_dir: str | Path) -> list[Path]:
    """Write Fig. 2: ``fig2_traj.png`` (trajectories) and ``fig2_error.png`` (position error).

    Args:
        results: a mapping with keys
            ``"trajectories"`` {estimator: (n, 2)} estimated positions; optionally
            ``"reference"`` (n, 2) (the batch-MAP solution for Victoria Park, or the truth),
            ``"landmarks"`` (m, 2), ``"steps"`` (n,), and ``"position_errors"``
            {estimator: (n,)}; without them the errors are ``||p - p_reference||``.
        out_dir: directory (created if missing).

    Returns:
        the paths written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    trajectories = results.get("trajectories")
    if not trajectories:
        raise ConfigurationError("save_fig2: results lack key 'trajectories'")
    reference = results.get("reference")
    fig, ax = _new_figure(6.4, 6.0)
    plot_trajectories(ax, trajectories, reference, results.get("landmarks"))
    paths = [_save(fig, out / "fig2_traj.png")]

    errors: Mapping[str, ArrayLike] | None = results.get("position_errors")
    if errors is None:
        if reference is None:
            return paths
        ref = np.asarray(reference, dtype=float)[:, :2]
        errors = {}
        for name, traj in trajectories.items():
            t = np.asarray(traj, dtype=float)[:, :2]
            if t.shape != ref.shape:
                raise ConfigurationError(
                    f"trajectory {name!r} has {t.shape[0]} poses, reference {ref.shape[0]}"
                )
            errors[name] = np.linalg.norm(t - ref, axis=1)
    n = np.asarray(next(iter(errors.values()))).size if errors else 0
    steps = results.get("steps")
    fig, ax = _new_figure()
    plot_error_series(ax, np.arange(n) if steps is None else steps, errors)
    paths.append(_save(fig, out / "fig2_error.png"))
    return paths


def save_step_times(
    times_by_estimator: Mapping[str, ArrayLike],
    out_dir: str | Path,
    filename: str = "step_times.png",
    steps: Sequence[float] | None = None,
) -> Path:
    """Write the per-update wall-clock times of the benchmark (log scale)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    fig, ax = _new_figure()
    plot_step_times(ax, times_by_estimator, steps)
    return _save(fig, out / filename)
