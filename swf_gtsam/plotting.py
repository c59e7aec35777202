"""Figures of the paper (Fig. 1: latest-pose NEES and RMSE; Fig. 2: real data) and timings.

The ``plot_*`` functions draw on a given matplotlib ``Axes`` and return it; the ``save_*``
wrappers build ``matplotlib.figure.Figure`` objects with an Agg canvas directly, so nothing
touches pyplot's global state or needs a display.

What every figure does so that it can be read on its own:

- each estimator keeps one color *and* one line style everywhere (:data:`ESTIMATOR_STYLES`:
  std solid, PL dashed, OC dotted, ...), so two estimators whose curves coincide both stay
  visible, and :func:`coinciding_pairs` adds a note to the figure saying which ones coincide;
- an estimator scored only at some steps (the batch MAP re-solves every 25 steps) is drawn as
  markers at those steps, not as a line through them;
- the units are those of the tables (position in m, heading in rad);
- the ``save_*`` functions take a ``title`` (data set, runs, seed) for the figure.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Ellipse
from numpy.typing import ArrayLike

from swf_gtsam.errors import ConfigurationError
from swf_gtsam.metrics import PoseConsistencySummary, chi2_bounds

__all__ = [
    "ESTIMATOR_COLORS",
    "ESTIMATOR_LABELS",
    "ESTIMATOR_STYLES",
    "ELLIPSE_SCALE_95",
    "estimator_color",
    "estimator_label",
    "estimator_style",
    "coinciding_pairs",
    "plot_nees_series",
    "plot_rmse_series",
    "plot_trajectories",
    "plot_covariance_ellipses",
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
    "inv": "#e377c2",
    "isam2": "#9467bd",
    "gtsam_batch_fls": "#ff7f0e",
    "gtsam_incremental_fls": "#8c564b",
}

#: One line style and marker per estimator: coinciding curves stay distinguishable.
ESTIMATOR_STYLES: Mapping[str, tuple[str, str]] = {
    "batch": ("-", "o"),
    "std": ("-", "s"),
    "pl": ("--", "^"),
    "oc": (":", "v"),
    "inv": ("-", "*"),
    "isam2": ("-.", "D"),
    "gtsam_batch_fls": ("--", "x"),
    "gtsam_incremental_fls": (":", "+"),
}

#: Legend labels in the paper's wording.
ESTIMATOR_LABELS: Mapping[str, str] = {
    "batch": "Batch MAP",
    "std": "Std-SWF",
    "pl": "PL-SWF",
    "oc": "OC-SWF",
    "inv": "Inv-SWF",
    "isam2": "iSAM2",
    "gtsam_batch_fls": "GTSAM batch FLS",
    "gtsam_incremental_fls": "GTSAM incremental FLS",
}

#: ``sqrt(chi2.ppf(0.95, 2))``: a 2-D Gaussian lies inside this many "sigmas" (Mahalanobis
#: radius) with probability 95%, so it scales the axes of the 95% ellipse.
ELLIPSE_SCALE_95 = 2.447746830680816

_FALLBACK_COLORS = ("#e377c2", "#7f7f7f", "#bcbd22", "#17becf")

# Pixel density of the saved PNGs: enough for a paper column, small files.
_DPI = 150
# A series scored at fewer than this fraction of the steps is drawn as markers.
_SAMPLED_FRACTION = 0.5
# Two curves whose values differ by less than this (relative, at every common step) coincide.
_COINCIDE_RTOL = 0.02


def estimator_color(name: str) -> str:
    """The color of estimator ``name`` (a stable fallback for unknown names)."""
    if name in ESTIMATOR_COLORS:
        return ESTIMATOR_COLORS[name]
    return _FALLBACK_COLORS[sum(map(ord, name)) % len(_FALLBACK_COLORS)]


def estimator_label(name: str) -> str:
    """The legend label of estimator ``name`` (the name itself if unknown)."""
    return ESTIMATOR_LABELS.get(name, name)


def estimator_style(name: str) -> tuple[str, str]:
    """``(line style, marker)`` of estimator ``name`` (solid, no marker if unknown)."""
    return ESTIMATOR_STYLES.get(name, ("-", "."))


def coinciding_pairs(
    series_by_estimator: Mapping[str, ArrayLike], rtol: float = _COINCIDE_RTOL
) -> list[tuple[str, str, float]]:
    """Pairs of estimators whose curves coincide: ``(a, b, largest relative difference)``.

    Two curves coincide when, at every step where both are finite (at least two), they differ
    by less than ``rtol`` relative to the larger magnitude.
    """
    names = list(series_by_estimator)
    arrays = {n: _as_float(series_by_estimator[n]) for n in names}
    pairs = []
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            x, y = arrays[a], arrays[b]
            if x.shape != y.shape:
                continue
            both = np.isfinite(x) & np.isfinite(y)
            if both.sum() < 2:
                continue
            scale = np.maximum(np.maximum(np.abs(x[both]), np.abs(y[both])), 1e-12)
            rel = float(np.max(np.abs(x[both] - y[both]) / scale))
            if rel < rtol:
                pairs.append((a, b, rel))
    return pairs


def _as_float(values: ArrayLike) -> np.ndarray:
    return np.asarray(
        [np.nan if x is None else x for x in np.asarray(values, dtype=object).reshape(-1)],
        dtype=float,
    )


def _series(values: ArrayLike, n: int, name: str) -> np.ndarray:
    v = _as_float(values)
    if v.size != n:
        raise ConfigurationError(f"series {name!r} has {v.size} values for {n} steps")
    return v


def _draw_series(ax: Axes, x: np.ndarray, y: np.ndarray, name: str, label: str) -> None:
    """A line over the scored (finite) points, or markers if only some steps are scored."""
    keep = np.isfinite(y)
    line, marker = estimator_style(name)
    color = estimator_color(name)
    if keep.sum() < _SAMPLED_FRACTION * y.size:
        every = float(np.median(np.diff(x[keep]))) if keep.sum() > 1 else 0.0
        text = f"{label} (scored every {every:g} steps)" if every else label
        ax.plot(
            x[keep],
            y[keep],
            linestyle="none",
            marker=marker,
            markersize=3.5,
            color=color,
            label=text,
        )
    else:
        ax.plot(x[keep], y[keep], linestyle=line, color=color, label=label, linewidth=1.2)


def _note_coinciding(ax: Axes, series_by_estimator: Mapping[str, ArrayLike]) -> None:
    """Name the pairs of curves that coincide (sampled series are not compared)."""
    dense = {}
    for name, values in series_by_estimator.items():
        v = _as_float(values)
        if np.isfinite(v).sum() >= _SAMPLED_FRACTION * v.size:
            dense[name] = v
    pairs = coinciding_pairs(dense)
    if not pairs:
        return
    text = "\n".join(
        f"{estimator_label(a)} and {estimator_label(b)} coincide (within {100 * rel:.1g}%)"
        for a, b, rel in pairs
    )
    ax.annotate(
        text,
        xy=(0.01, 0.01),
        xycoords="axes fraction",
        fontsize="x-small",
        color="0.25",
        va="bottom",
    )


def _plot_lines(
    ax: Axes, steps: ArrayLike, series_by_estimator: Mapping[str, ArrayLike], ylabel: str
) -> Axes:
    """One curve per estimator over the time steps, labelled axes, a note where two coincide."""
    x = np.asarray(steps, dtype=float).reshape(-1)
    for name, values in series_by_estimator.items():
        _draw_series(ax, x, _series(values, x.size, name), name, estimator_label(name))
    _note_coinciding(ax, series_by_estimator)
    ax.set_xlabel("time step")
    ax.set_ylabel(ylabel)
    ax.legend(loc="best", fontsize="small", framealpha=0.6)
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
    bounds_label: str = "95% bounds",
) -> Axes:
    """Average NEES over time per estimator with the chi-square band ``bounds`` shaded.

    ``bounds`` is usually ``chi2_bounds(dof, n_runs)`` (N = runs); the expected value ``dof``
    is drawn as a dashed line. A log y-axis (default) keeps a diverging estimator readable.
    """
    if bounds is not None:
        ax.axhspan(bounds[0], bounds[1], color="0.88", zorder=0, label=bounds_label)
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


def plot_covariance_ellipses(
    ax: Axes,
    means: ArrayLike,
    covariances: ArrayLike,
    *,
    color: str = "k",
    label: str | None = None,
) -> Axes:
    """95% ellipses of 2-D Gaussians: ``means`` ``(m, 2)``, ``covariances`` ``(m, 2, 2)``.

    Axes ``ELLIPSE_SCALE_95 * sqrt(eigenvalues)`` along the eigenvectors.
    """
    mu = np.asarray(means, dtype=float).reshape(-1, 2)
    cov = np.asarray(covariances, dtype=float).reshape(-1, 2, 2)
    for i, (m, c) in enumerate(zip(mu, cov, strict=True)):
        if not (np.isfinite(m).all() and np.isfinite(c).all()):
            continue
        values, vectors = np.linalg.eigh(0.5 * (c + c.T))
        width, height = 2.0 * ELLIPSE_SCALE_95 * np.sqrt(np.clip(values[::-1], 0.0, None))
        angle = float(np.degrees(np.arctan2(vectors[1, 1], vectors[0, 1])))
        ax.add_patch(
            Ellipse(
                (m[0], m[1]),
                width,
                height,
                angle=angle,
                fill=False,
                edgecolor=color,
                linewidth=0.8,
                label=label if i == 0 else None,
            )
        )
    return ax


def plot_trajectories(
    ax: Axes,
    trajectories: Mapping[str, ArrayLike],
    reference: ArrayLike | None = None,
    landmarks: ArrayLike | None = None,
    *,
    reference_label: str = "reference",
    ellipses: Mapping[str, tuple[ArrayLike, ArrayLike]] | None = None,
) -> Axes:
    """Estimated ``(n, 2)`` trajectories, an optional reference path and landmark positions.

    ``ellipses`` maps an estimator to ``(means (m, 2), covariances (m, 2, 2))`` drawn as 95%
    ellipses in its color (e.g. the states of its final window).
    """
    if landmarks is not None:
        lm = np.asarray(landmarks, dtype=float).reshape(-1, 2)
        ax.scatter(lm[:, 0], lm[:, 1], s=14, marker="+", color="0.45", label="landmarks")
    if reference is not None:
        ref = np.asarray(reference, dtype=float)
        ax.plot(
            ref[:, 0],
            ref[:, 1],
            color="0.55",
            linestyle="-",
            linewidth=2.5,
            alpha=0.6,
            label=reference_label,
        )
    for name, traj in trajectories.items():
        t = np.asarray(traj, dtype=float)
        line, _ = estimator_style(name)
        ax.plot(
            t[:, 0],
            t[:, 1],
            color=estimator_color(name),
            linestyle=line,
            label=estimator_label(name),
            linewidth=1.0,
        )
    for name, (mu, cov) in (ellipses or {}).items():
        plot_covariance_ellipses(ax, mu, cov, color=estimator_color(name))
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(loc="best", fontsize="small", framealpha=0.6)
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
        line, _ = estimator_style(name)
        ax.plot(
            x,
            t,
            color=estimator_color(name),
            linestyle=line,
            label=estimator_label(name),
            linewidth=0.8,
        )
    if log_scale:
        ax.set_yscale("log")
    ax.set_xlabel("time step")
    ax.set_ylabel("update time (s)")
    ax.legend(loc="best", fontsize="small", framealpha=0.6)
    ax.grid(True, alpha=0.3, which="both")
    return ax


def _new_figure(width: float = 6.4, height: float = 4.0, rows: int = 1, cols: int = 1) -> Any:
    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    return fig, (axes[0, 0] if rows == cols == 1 else axes.reshape(-1))


def _save(fig: Figure, path: Path, title: str | None = None) -> Path:
    if title:
        fig.suptitle(title, fontsize="medium")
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


def save_fig1(
    results: Mapping[str, Any], out_dir: str | Path, *, title: str | None = None
) -> list[Path]:
    """Write Fig. 1: ``fig1_nees.png`` (latest-pose NEES) and ``fig1_rmse.png`` (RMSE).

    Args:
        results: a mapping with keys
            ``"steps"`` (n,); ``"pose_nees"`` {estimator: (n,)} average NEES over runs;
            ``"pose_position_rmse"`` {estimator: (n,)} (m); optionally ``"pose_heading_rmse"``
            {estimator: (n,)} (rad, as in the tables; drawn below the position RMSE),
            ``"nees_bounds"`` (lo, hi), or ``"n_runs"`` to compute them as
            ``chi2_bounds(3, n_runs)``. :func:`fig1_data` builds it from
            :class:`PoseConsistencySummary` objects.
        out_dir: directory (created if missing).
        title: the figures' title (data set, runs, seed).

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
    n_runs = results.get("n_runs")
    if bounds is None and n_runs:
        bounds = chi2_bounds(3, int(n_runs))
    band = "95% bounds of the mean" + (f" over {n_runs} runs" if n_runs else "")

    fig, ax = _new_figure()
    plot_nees_series(
        ax, steps, nees_series, bounds=None if bounds is None else tuple(bounds), bounds_label=band
    )
    ax.set_title("Latest robot pose: average NEES", fontsize="small")
    paths = [_save(fig, out / "fig1_nees.png", title)]

    heading = results.get("pose_heading_rmse")
    if heading:
        fig, (ax_p, ax_h) = _new_figure(6.4, 5.6, rows=2)
        plot_rmse_series(ax_p, steps, rmse_series)
        ax_p.set_xlabel("")
        plot_rmse_series(ax_h, steps, heading, ylabel="heading RMSE (rad)")
    else:
        fig, ax_p = _new_figure()
        plot_rmse_series(ax_p, steps, rmse_series)
    ax_p.set_title("Latest robot pose: RMSE over runs", fontsize="small")
    paths.append(_save(fig, out / "fig1_rmse.png", title))
    return paths


def save_fig2(
    results: Mapping[str, Any], out_dir: str | Path, *, title: str | None = None
) -> list[Path]:
    """Write Fig. 2: ``fig2_traj.png``, ``fig2_error.png`` and, with NEES, ``fig2_nees.png``.

    Args:
        results: a mapping with keys
            ``"trajectories"`` {estimator: (n, 2)} estimated positions; optionally
            ``"reference"`` (n, 2) (the batch-MAP solution for Victoria Park, or the truth),
            ``"reference_label"``, ``"landmarks"`` (m, 2), ``"steps"`` (n,),
            ``"position_errors"`` {estimator: (n,)} (without them the errors are
            ``||p - p_reference||``), ``"ellipses"`` {estimator: (means (m, 2),
            covariances (m, 2, 2))} for 95% ellipses (the final window; drawn with a zoom on
            it), ``"pose_nees"`` {estimator: (n,)} for ``fig2_nees.png`` with the per-step
            95% bounds ``chi2_bounds(3, 1)`` (one run) and an optional ``"nees_note"``.
        out_dir: directory (created if missing).
        title: the figures' title (data set, steps).

    Returns:
        the paths written.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    trajectories = results.get("trajectories")
    if not trajectories:
        raise ConfigurationError("save_fig2: results lack key 'trajectories'")
    reference = results.get("reference")
    ref_label = results.get("reference_label", "reference")
    ellipses = results.get("ellipses")
    if ellipses:
        fig, (ax, zoom) = _new_figure(11.0, 5.6, cols=2)
    else:
        fig, ax = _new_figure(6.4, 6.0)
    plot_trajectories(
        ax, trajectories, reference, results.get("landmarks"), reference_label=ref_label
    )
    if ellipses:
        plot_trajectories(
            zoom,
            trajectories,
            reference,
            results.get("landmarks"),
            reference_label=ref_label,
            ellipses=ellipses,
        )
        _zoom_to(zoom, ellipses)
        zoom.set_title("final window: 95% ellipses of its poses and landmarks", fontsize="small")
        ax.set_title("whole run", fontsize="small")
    paths = [_save(fig, out / "fig2_traj.png", title)]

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
    steps = np.arange(n) if results.get("steps") is None else results["steps"]
    fig, ax = _new_figure()
    plot_error_series(ax, steps, errors)
    ax.set_title(f"Latest robot pose: position error against the {ref_label}", fontsize="small")
    paths.append(_save(fig, out / "fig2_error.png", title))

    nees_series = results.get("pose_nees")
    if nees_series:
        note = results.get("nees_note")
        fig, ax = _new_figure(6.4, 4.6 if note else 4.0)
        plot_nees_series(
            ax,
            steps,
            nees_series,
            bounds=chi2_bounds(3, 1),
            bounds_label="95% bounds of one sample",
        )
        heading = "Latest robot pose: NEES (one run)"
        ax.set_title(heading + (f"\n{note}" if note else ""), fontsize="small")
        paths.append(_save(fig, out / "fig2_nees.png", title))
    return paths


def _zoom_to(ax: Axes, ellipses: Mapping[str, tuple[ArrayLike, ArrayLike]]) -> None:
    """Limit ``ax`` to the ellipses' means and 95% extents, with a margin."""
    lo, hi = np.full(2, np.inf), np.full(2, -np.inf)
    for mu, cov in ellipses.values():
        m = np.asarray(mu, dtype=float).reshape(-1, 2)
        c = np.asarray(cov, dtype=float).reshape(-1, 2, 2)
        reach = ELLIPSE_SCALE_95 * np.sqrt(np.abs(np.diagonal(c, axis1=1, axis2=2)))
        good = np.isfinite(m).all(axis=1) & np.isfinite(reach).all(axis=1)
        if good.any():
            lo = np.minimum(lo, (m[good] - reach[good]).min(axis=0))
            hi = np.maximum(hi, (m[good] + reach[good]).max(axis=0))
    if np.isfinite(lo).all():
        ax.set_aspect("equal", adjustable="box")
        margin = 0.1 * max(float(np.max(hi - lo)), 1.0)
        ax.set_xlim(lo[0] - margin, hi[0] + margin)
        ax.set_ylim(lo[1] - margin, hi[1] + margin)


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
