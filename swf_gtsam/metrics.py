"""Consistency and accuracy metrics for Monte Carlo runs (design page section 7).

Pure numpy/scipy: nothing here knows about the estimators or GTSAM. The data path is

    estimate + covariance + truth  ->  error in the estimator's error state  ->  NEES, RMSE
    per run and step               ->  averages over runs (Fig. 1), time averages, medians,
                                       diverged-run counts, landmark-track scores (Table I).

Error-state convention
----------------------
The estimators report covariances in GTSAM's tangent space of a ``Pose2``: an increment
``v = [v_x, v_y, v_theta]`` acts as ``T.retract(v) = T.compose(Expmap(v))``, i.e. in the frame
of the estimate. The NEES ``e^T P^-1 e`` is only chi-square distributed if ``e`` is expressed in
the same chart as ``P``, so the pose error is the ``e`` with ``T_true = T_est.retract(e)``:

    e = T_est.localCoordinates(T_true) = Logmap(T_est^-1 T_true)          (pose_error_local)

(not ``Logmap(T_true^-1 T_est)``, which has the opposite sign and lives at the true pose).
The paper's own global additive error ``[p_true - p_est; wrap(phi_true - phi_est)]`` is
:func:`pose_error_global`; to first order ``e_local = blockdiag(C(phi_est)^T, 1) e_global``.
Landmark errors are plain differences ``p_true - p_est`` (``Point2`` is a vector space).

NaN marks "not scored": every aggregation ignores NaN entries, and a NaN in an error or a
covariance makes the corresponding NEES NaN rather than an exception.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.stats import chi2

from swf_gtsam.errors import ConfigurationError, NoiseModelError, SingularNoiseError

__all__ = [
    "DIVERGENCE_THRESHOLD_M",
    "pose_error_local",
    "pose_error_global",
    "landmark_error",
    "nees",
    "rmse",
    "chi2_bounds",
    "MeanDiffCI",
    "bootstrap_mean_diff_ci",
    "Summary",
    "summarize",
    "PoseConsistencySummary",
    "summarize_pose_runs",
    "diverged_runs",
    "LandmarkConsistencySummary",
    "summarize_landmark_tracks",
]

FloatArray = NDArray[np.float64]

#: A run counts as diverged when its latest-pose position error exceeds this at any scored step
#: (design page section 7: a few diverged runs dominate every mean, so they are counted).
DIVERGENCE_THRESHOLD_M = 15.0

# Below this |theta| the Pose2 Logmap factor (theta/2) cot(theta/2) is replaced by its series
# 1 - theta^2/12 (next term theta^4/720 ~ 1e-27 here, far below double precision).
_SMALL_ANGLE = 1e-6


def _rot2_angle(angle: ArrayLike) -> FloatArray:
    """The angle of the rotation ``C(a)``, ``atan2(sin a, cos a)`` in ``(-pi, pi]``.

    What GTSAM's ``Rot2.theta()`` returns. Heading errors are scored in this form rather than
    with :func:`swf_gtsam.geometry.wrap_angle` (the estimators' wrap, ``[-pi, pi)``) because it
    keeps a small error to full relative precision, where ``wrap_angle``'s ``+ pi - pi`` leaves
    an absolute rounding of up to ``4e-16``. The two agree to that rounding except at exactly
    ``+-pi``, where the heading error (and the Logmap) is two-valued anyway.
    """
    a = np.asarray(angle, dtype=float)
    return np.asarray(np.arctan2(np.sin(a), np.cos(a)), dtype=float)


def _as_poses(poses: ArrayLike, name: str) -> FloatArray:
    arr = np.asarray(poses, dtype=float)
    if arr.ndim == 0 or arr.shape[-1] != 3:
        raise ConfigurationError(f"{name} must have shape (..., 3) as [x, y, phi]; got {arr.shape}")
    return arr


def pose_error_local(est: ArrayLike, true: ArrayLike) -> FloatArray:
    """Pose error in GTSAM's tangent space at the estimate, vectorized over leading axes.

    ``e = Logmap(T_est^-1 T_true) = T_est.localCoordinates(T_true)``, so that
    ``T_true = T_est.compose(Expmap(e))``: the chart in which the estimators report ``P``.
    With ``T_est = (p_e, theta_e)`` and ``T_true = (p_t, theta_t)``:

        theta = wrap(theta_t - theta_e)
        t     = C(theta_e)^T (p_t - p_e)                (translation of T_est^-1 T_true)
        v     = V(theta)^-1 t,   V(theta) = [[sin(theta)/theta, -(1 - cos(theta))/theta],
                                             [(1 - cos(theta))/theta, sin(theta)/theta]]
        V^-1  = [[a, theta/2], [-theta/2, a]],   a = (theta/2) cot(theta/2)  (-> 1 - theta^2/12)
        e     = [v_x, v_y, theta]

    Args:
        est: estimated poses ``[x, y, phi]``, shape ``(..., 3)``.
        true: true poses, broadcastable against ``est``.

    Returns:
        ``(..., 3)`` errors ``[v_x, v_y, theta]`` (GTSAM's Pose2 tangent order).
    """
    e = _as_poses(est, "est")
    t = _as_poses(true, "true")
    theta = _rot2_angle(t[..., 2] - e[..., 2])
    c, s = np.cos(e[..., 2]), np.sin(e[..., 2])
    dx, dy = t[..., 0] - e[..., 0], t[..., 1] - e[..., 1]
    tx = c * dx + s * dy
    ty = -s * dx + c * dy
    half = 0.5 * theta
    small = np.abs(theta) < _SMALL_ANGLE
    safe_half = np.where(small, 1.0, half)  # keeps tan() away from 0/0 on the small branch
    a = np.where(small, 1.0 - theta**2 / 12.0, safe_half / np.tan(safe_half))
    vx = a * tx + half * ty
    vy = -half * tx + a * ty
    return np.stack([vx, vy, theta], axis=-1)


def pose_error_global(est: ArrayLike, true: ArrayLike) -> FloatArray:
    """The paper's global additive pose error ``[p_true - p_est; wrap(phi_true - phi_est)]``.

    Use it only with a covariance expressed in the same global chart (design page section 1);
    to first order it relates to :func:`pose_error_local` by
    ``e_local = blockdiag(C(phi_est)^T, 1) e_global``.
    """
    e = _as_poses(est, "est")
    t = _as_poses(true, "true")
    out = t - e
    out[..., 2] = _rot2_angle(out[..., 2])
    return out


def landmark_error(est: ArrayLike, true: ArrayLike) -> FloatArray:
    """Landmark position error ``p_true - p_est`` (shape ``(..., 2)``)."""
    return np.asarray(true, dtype=float) - np.asarray(est, dtype=float)


def nees(error: ArrayLike, covariance: ArrayLike) -> FloatArray | float:
    """Normalized estimation error squared ``e^T P^-1 e`` (design page section 7).

    Computed with a linear solve ``P x = e`` (never an explicit inverse), vectorized over the
    leading axes. For a consistent estimator ``E[NEES] = d`` (3 for a pose, 2 for a landmark).

    Args:
        error: ``(..., d)`` errors in the estimator's error-state coordinates.
        covariance: ``(..., d, d)`` covariances in the same coordinates.

    Returns:
        ``(...)`` NEES values (a float for a single error); NaN where the error or the
        covariance has a NaN (a step that was not scored).

    Raises:
        NoiseModelError: shapes do not match.
        SingularNoiseError: a finite covariance is singular.
    """
    e = np.asarray(error, dtype=float)
    p = np.asarray(covariance, dtype=float)
    if e.ndim == 0:
        raise NoiseModelError("error must be at least 1-D (..., d)")
    d = e.shape[-1]
    if p.shape[-2:] != (d, d):
        raise NoiseModelError(f"covariance shape {p.shape} does not match error shape {e.shape}")
    shape = np.broadcast_shapes(e.shape[:-1], p.shape[:-2])
    e = np.broadcast_to(e, (*shape, d)).reshape(-1, d)
    p = np.broadcast_to(p, (*shape, d, d)).reshape(-1, d, d)
    out = np.full(e.shape[0], np.nan)
    ok = np.isfinite(e).all(axis=1) & np.isfinite(p).all(axis=(1, 2))
    if ok.any():
        try:
            x = np.linalg.solve(p[ok], e[ok][..., None])[..., 0]
        except np.linalg.LinAlgError:
            bad = [int(i) for i in np.flatnonzero(ok) if np.linalg.matrix_rank(p[i]) < d]
            raise SingularNoiseError(
                f"singular covariance at flat index {bad[:5]} of shape {shape}"
            ) from None
        out[ok] = np.einsum("ni,ni->n", e[ok], x)
    if not shape:
        return float(out[0])
    return out.reshape(shape)


def rmse(
    error: ArrayLike, *, axis: int | tuple[int, ...] | None = None, vector_axis: int | None = -1
) -> FloatArray | float:
    """Root mean squared error ``sqrt(mean ||e||^2)``, ignoring NaN (not-scored) entries.

    Args:
        error: errors; with ``vector_axis=-1`` (default) the last axis holds the components
            of one error vector (e.g. ``(runs, steps, 2)`` position errors) and ``||e||^2`` is
            summed over it.
        vector_axis: the axis holding the vector components, or ``None`` if every element
            is a scalar error (e.g. headings).
        axis: axes (after removing ``vector_axis``) to average over; ``None`` averages all.
            ``rmse(dp, axis=0)`` on ``(runs, steps, 2)`` gives the per-step RMSE over runs.

    Returns:
        the RMSE (NaN where nothing was scored).
    """
    e = np.asarray(error, dtype=float)
    sq = e**2 if vector_axis is None else np.sum(e**2, axis=vector_axis)
    with np.errstate(invalid="ignore"):
        mean_sq = _nanmean(sq, axis=axis)
    out = np.sqrt(mean_sq)
    return float(out) if np.ndim(out) == 0 else np.asarray(out)


def _nanmean(x: FloatArray, axis: int | tuple[int, ...] | None = None) -> FloatArray:
    """``nanmean`` that returns NaN for all-NaN slices without a RuntimeWarning."""
    finite = ~np.isnan(x)
    count = np.sum(finite, axis=axis)
    total = np.sum(np.where(finite, x, 0.0), axis=axis)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.asarray(np.where(count > 0, total / np.maximum(count, 1), np.nan))


def _nanmedian(x: FloatArray) -> float:
    v = x[~np.isnan(x)]
    return float(np.median(v)) if v.size else float("nan")


def chi2_bounds(dof: int, n_samples: int, confidence: float = 0.95) -> tuple[float, float]:
    """Two-sided bounds on the *average* NEES of ``n_samples`` independent samples.

    If each NEES is chi-square with ``dof`` degrees of freedom, their sum is chi-square with
    ``N dof`` and the average lies inside, with probability ``confidence``,

        [lo, hi] = chi2.ppf([alpha/2, 1 - alpha/2], N dof) / N,   alpha = 1 - confidence

    (``[0.025, 0.975]`` at 95%). ``N`` is the number of samples averaged: for the per-step
    pose NEES of Fig. 1, N = Monte Carlo runs (dof 3); for the landmark NEES of Table I,
    N = landmark tracks pooled over all runs (dof 2).
    """
    if dof < 1 or n_samples < 1:
        raise ConfigurationError(f"dof and n_samples must be >= 1; got {dof}, {n_samples}")
    if not 0.0 < confidence < 1.0:
        raise ConfigurationError(f"confidence must be in (0, 1); got {confidence}")
    alpha = 1.0 - confidence
    lo, hi = chi2.ppf([alpha / 2.0, 1.0 - alpha / 2.0], n_samples * dof) / n_samples
    return float(lo), float(hi)


@dataclass(frozen=True)
class MeanDiffCI:
    """A bootstrap confidence interval of the mean paired difference ``mean(a - b)``.

    Attributes:
        mean_diff: the sample mean of ``a_i - b_i`` over the pairs used.
        lo: lower end of the percentile interval.
        hi: upper end of the percentile interval.
        n_pairs: number of pairs with both values finite.
        confidence: the interval's nominal coverage.
    """

    mean_diff: float
    lo: float
    hi: float
    n_pairs: int
    confidence: float

    @property
    def excludes_zero(self) -> bool:
        """Whether the interval lies entirely on one side of zero (a "clear" difference)."""
        return self.lo > 0.0 or self.hi < 0.0


def bootstrap_mean_diff_ci(
    a: ArrayLike,
    b: ArrayLike,
    *,
    n_boot: int = 2000,
    confidence: float = 0.95,
    seed: int = 0,
) -> MeanDiffCI:
    """Percentile-bootstrap CI of ``mean(a - b)`` for paired per-run metrics.

    ``a`` and ``b`` are the same metric of two estimators on the same runs (e.g. each run's
    time-averaged pose NEES); pairs with a NaN on either side are dropped. The run indices are
    resampled with replacement ``n_boot`` times (``numpy.random.default_rng(seed)``), and

        [lo, hi] = quantiles [alpha/2, 1 - alpha/2] of the resampled means of d = a - b.
    """
    da = np.asarray(a, dtype=float).ravel()
    db = np.asarray(b, dtype=float).ravel()
    if da.shape != db.shape:
        raise ConfigurationError(f"paired samples differ in length: {da.size} vs {db.size}")
    if n_boot < 1:
        raise ConfigurationError(f"n_boot must be >= 1; got {n_boot}")
    if not 0.0 < confidence < 1.0:
        raise ConfigurationError(f"confidence must be in (0, 1); got {confidence}")
    d = da - db
    d = d[np.isfinite(d)]
    if d.size == 0:
        return MeanDiffCI(float("nan"), float("nan"), float("nan"), 0, confidence)
    rng = np.random.default_rng(seed)
    means = d[rng.integers(0, d.size, size=(n_boot, d.size))].mean(axis=1)
    alpha = 1.0 - confidence
    lo, hi = np.quantile(means, [alpha / 2.0, 1.0 - alpha / 2.0])
    return MeanDiffCI(float(d.mean()), float(lo), float(hi), int(d.size), confidence)


@dataclass(frozen=True)
class Summary:
    """Mean and median of a sample, ignoring NaN.

    Attributes:
        mean: arithmetic mean of the finite values (NaN if none).
        median: median of the finite values (NaN if none).
        n: number of finite values.
        n_missing: number of NaN values dropped.
    """

    mean: float
    median: float
    n: int
    n_missing: int


def summarize(values: ArrayLike) -> Summary:
    """Mean and median of ``values`` (NaN dropped): report both, a few bad runs move the mean."""
    v = np.asarray(values, dtype=float).ravel()
    missing = np.isnan(v)
    good = v[~missing]
    if good.size == 0:
        return Summary(float("nan"), float("nan"), 0, int(missing.sum()))
    return Summary(float(good.mean()), float(np.median(good)), int(good.size), int(missing.sum()))


@dataclass(frozen=True)
class PoseConsistencySummary:
    """Latest-pose accuracy and consistency over Monte Carlo runs (Fig. 1 and its scalars).

    Per-step series average over the runs scored at that step (NaN if none):

    Attributes:
        position_rmse: ``(steps,)`` ``sqrt(mean_runs ||dp||^2)``.
        heading_rmse: ``(steps,)`` ``sqrt(mean_runs dtheta^2)`` (rad).
        nees: ``(steps,)`` ``mean_runs e^T P^-1 e`` (expected 3).
        runs_scored: ``(steps,)`` number of runs scored at each step.
        nees_bounds: 95% band of the per-step average NEES, ``chi2_bounds(3, n_runs)``
            (N = runs).
        position_rmse_mean: time average of ``position_rmse`` over scored steps.
        heading_rmse_mean: time average of ``heading_rmse``.
        nees_mean: time average of ``nees``.
        run_position_rmse: ``(runs,)`` each run's RMSE over its scored steps.
        run_heading_rmse: ``(runs,)`` likewise for the heading.
        run_nees: ``(runs,)`` each run's time-averaged NEES.
        position_rmse_median: median over runs of ``run_position_rmse``.
        heading_rmse_median: median over runs of ``run_heading_rmse``.
        nees_median: median over runs of ``run_nees``.
        diverged: ``(runs,)`` whether the position error exceeded the threshold at any step.
        diverged_runs: ``diverged.sum()``.
        n_runs: number of runs.
    """

    position_rmse: FloatArray
    heading_rmse: FloatArray
    nees: FloatArray
    runs_scored: NDArray[np.int_]
    nees_bounds: tuple[float, float]
    position_rmse_mean: float
    heading_rmse_mean: float
    nees_mean: float
    run_position_rmse: FloatArray
    run_heading_rmse: FloatArray
    run_nees: FloatArray
    position_rmse_median: float
    heading_rmse_median: float
    nees_median: float
    diverged: NDArray[np.bool_]
    diverged_runs: int
    n_runs: int


def _position_error_norm(errors: FloatArray, position_errors: ArrayLike | None) -> FloatArray:
    if position_errors is None:
        return np.asarray(np.linalg.norm(errors[..., :2], axis=-1))
    pe = np.asarray(position_errors, dtype=float)
    if pe.shape == errors.shape[:-1] + (2,):
        return np.asarray(np.linalg.norm(pe, axis=-1))
    if pe.shape == errors.shape[:-1]:
        return np.abs(pe)
    raise ConfigurationError(
        f"position_errors shape {pe.shape} must be {errors.shape[:-1]} or {errors.shape[:-1]}+(2,)"
    )


def diverged_runs(
    position_error_norm: ArrayLike, threshold: float = DIVERGENCE_THRESHOLD_M
) -> NDArray[np.bool_]:
    """Runs whose latest-pose position error exceeds ``threshold`` (m) at any scored step.

    Args:
        position_error_norm: ``(runs, steps)`` position error norms; NaN = not scored.
        threshold: divergence threshold in metres (default 15 m, design page section 7).

    Returns:
        ``(runs,)`` booleans.
    """
    pe = np.asarray(position_error_norm, dtype=float)
    with np.errstate(invalid="ignore"):
        return np.asarray(np.any(np.nan_to_num(pe, nan=0.0) > threshold, axis=-1))


def summarize_pose_runs(
    errors: ArrayLike,
    covariances: ArrayLike,
    *,
    position_errors: ArrayLike | None = None,
    divergence_threshold: float = DIVERGENCE_THRESHOLD_M,
    confidence: float = 0.95,
) -> PoseConsistencySummary:
    """Aggregate latest-pose errors of Monte Carlo runs into Fig. 1's series and scalars.

    With ``e_rk = [dp; dtheta]`` the error of run r at step k (NaN = not scored) and ``R_k``
    the set of runs scored at step k:

        position_rmse[k] = sqrt( mean_{r in R_k} ||dp_rk||^2 )
        heading_rmse[k]  = sqrt( mean_{r in R_k} dtheta_rk^2 )
        nees[k]          = mean_{r in R_k} e_rk^T P_rk^-1 e_rk

    The time-averaged scalars are the means of these curves over the scored steps; the
    medians are over runs of each run's own time-RMSE / time-averaged NEES. The NEES band is
    ``chi2_bounds(3, N)`` with N = number of runs.

    Args:
        errors: ``(runs, steps, 3)`` errors in the estimators' chart (:func:`pose_error_local`).
        covariances: ``(runs, steps, 3, 3)`` marginal covariances of the latest pose.
        position_errors: optional Euclidean position errors ``p_true - p_est`` (``(runs,
            steps, 2)``) or their norms (``(runs, steps)``) for the RMSE and the divergence
            test. By default ``errors[..., :2]`` is used; its norm is the Euclidean one times
            ``(theta/2)/sin(theta/2)`` (1.01 at 0.5 rad), negligible unless a run diverges.
        divergence_threshold: metres; see :func:`diverged_runs`.
        confidence: coverage of ``nees_bounds``.
    """
    e = np.asarray(errors, dtype=float)
    p = np.asarray(covariances, dtype=float)
    if e.ndim != 3 or e.shape[-1] != 3:
        raise ConfigurationError(f"errors must have shape (runs, steps, 3); got {e.shape}")
    if p.shape != e.shape + (3,):
        raise NoiseModelError(f"covariances must have shape {e.shape + (3,)}; got {p.shape}")
    n_runs = e.shape[0]
    dp = _position_error_norm(e, position_errors)
    dth = e[..., 2]
    q = np.asarray(nees(e, p), dtype=float)
    # A step is scored for a run when its error and NEES are defined.
    scored = ~np.isnan(q) & ~np.isnan(dp) & ~np.isnan(dth)
    dp = np.where(scored, dp, np.nan)
    dth = np.where(scored, dth, np.nan)
    q = np.where(scored, q, np.nan)

    position_rmse = np.sqrt(_nanmean(dp**2, axis=0))
    heading_rmse = np.sqrt(_nanmean(dth**2, axis=0))
    nees_series = _nanmean(q, axis=0)
    run_position_rmse = np.sqrt(_nanmean(dp**2, axis=1))
    run_heading_rmse = np.sqrt(_nanmean(dth**2, axis=1))
    run_nees = _nanmean(q, axis=1)
    diverged = diverged_runs(dp, divergence_threshold)
    return PoseConsistencySummary(
        position_rmse=position_rmse,
        heading_rmse=heading_rmse,
        nees=nees_series,
        runs_scored=scored.sum(axis=0),
        nees_bounds=chi2_bounds(3, max(n_runs, 1), confidence),
        position_rmse_mean=float(_nanmean(position_rmse)),
        heading_rmse_mean=float(_nanmean(heading_rmse)),
        nees_mean=float(_nanmean(nees_series)),
        run_position_rmse=run_position_rmse,
        run_heading_rmse=run_heading_rmse,
        run_nees=run_nees,
        position_rmse_median=_nanmedian(run_position_rmse),
        heading_rmse_median=_nanmedian(run_heading_rmse),
        nees_median=_nanmedian(run_nees),
        diverged=diverged,
        diverged_runs=int(diverged.sum()),
        n_runs=n_runs,
    )


@dataclass(frozen=True)
class LandmarkConsistencySummary:
    """Landmark accuracy and consistency over tracks (the paper's Table I).

    Each track (a landmark state from initialization to marginalization, in any run) is one
    sample, scored with the estimate and covariance of the last window it was in.

    Attributes:
        rmse: ``sqrt(mean_tracks ||p_true - p_est||^2)`` (m).
        nees_mean: ``mean_tracks e^T P^-1 e`` (expected 2).
        nees_median: median over tracks of the NEES.
        nees_bounds: 95% band of ``nees_mean``, ``chi2_bounds(2, n_tracks)`` (N = tracks).
        track_nees: ``(n_tracks,)`` the NEES of every track.
        n_tracks: number of scored tracks (NaN tracks are dropped).
    """

    rmse: float
    nees_mean: float
    nees_median: float
    nees_bounds: tuple[float, float]
    track_nees: FloatArray
    n_tracks: int


def summarize_landmark_tracks(
    tracks: Sequence[tuple[ArrayLike, ArrayLike]] | None = None,
    *,
    errors: ArrayLike | None = None,
    covariances: ArrayLike | None = None,
    confidence: float = 0.95,
) -> LandmarkConsistencySummary:
    """Score landmark tracks: RMSE, mean and median NEES, count (Table I).

        rmse = sqrt( (1/N) sum_i ||e_i||^2 ),   nees_mean = (1/N) sum_i e_i^T P_i^-1 e_i

    with ``e_i = p_true - p_est`` of track i and N the number of tracks (pooled over runs).

    Args:
        tracks: a sequence of ``(error (2,), covariance (2, 2))`` pairs, or
        errors: ``(n, 2)`` errors and
        covariances: ``(n, 2, 2)`` covariances instead.
        confidence: coverage of ``nees_bounds``.
    """
    if tracks is not None:
        if errors is not None or covariances is not None:
            raise ConfigurationError("give either tracks or errors/covariances, not both")
        e = np.array([np.asarray(t[0], dtype=float) for t in tracks]).reshape(-1, 2)
        p = np.array([np.asarray(t[1], dtype=float) for t in tracks]).reshape(-1, 2, 2)
    else:
        if errors is None or covariances is None:
            raise ConfigurationError("give tracks, or both errors and covariances")
        e = np.asarray(errors, dtype=float).reshape(-1, 2)
        p = np.asarray(covariances, dtype=float).reshape(-1, 2, 2)
    if e.shape[0] != p.shape[0]:
        raise NoiseModelError(f"{e.shape[0]} landmark errors but {p.shape[0]} covariances")
    q = np.asarray(nees(e, p), dtype=float).reshape(-1)
    good = ~np.isnan(q)
    e, q = e[good], q[good]
    n = int(good.sum())
    if n == 0:
        nan = float("nan")
        return LandmarkConsistencySummary(nan, nan, nan, (nan, nan), q, 0)
    return LandmarkConsistencySummary(
        rmse=float(np.sqrt(np.mean(np.sum(e**2, axis=1)))),
        nees_mean=float(q.mean()),
        nees_median=float(np.median(q)),
        nees_bounds=chi2_bounds(2, n, confidence),
        track_nees=q,
        n_tracks=n,
    )
