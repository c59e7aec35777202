"""Tests of swf_gtsam.metrics, swf_gtsam.plotting and swf_gtsam.report (fast, seeded)."""

from __future__ import annotations

import math
from pathlib import Path

import gtsam
import numpy as np
import pytest
from scipy.stats import chi2

from swf_gtsam.errors import ConfigurationError, NoiseModelError, SingularNoiseError, SwfError
from swf_gtsam.metrics import (
    bootstrap_mean_diff_ci,
    chi2_bounds,
    diverged_runs,
    landmark_error,
    nees,
    pose_error_global,
    pose_error_local,
    rmse,
    summarize,
    summarize_landmark_tracks,
    summarize_pose_runs,
)
from swf_gtsam.plotting import fig1_data, save_fig1, save_fig2, save_step_times
from swf_gtsam.report import PAPER_TABLE1, results_entry, table1_markdown

# ---------------------------------------------------------------- pose error vs GTSAM


def _gtsam_local(est: np.ndarray, true: np.ndarray) -> np.ndarray:
    return np.asarray(gtsam.Pose2(*est).localCoordinates(gtsam.Pose2(*true)))


def _logmap_longdouble(est: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Logmap(T_est^-1 T_true) written directly (V^-1 closed form) in extended precision."""
    ex, ey, eth = (np.longdouble(v) for v in est)
    tx, ty, tth = (np.longdouble(v) for v in true)
    th = np.arctan2(np.sin(tth - eth), np.cos(tth - eth))
    c, s = np.cos(eth), np.sin(eth)
    px, py = c * (tx - ex) + s * (ty - ey), -s * (tx - ex) + c * (ty - ey)
    half = th / 2
    a = half * np.cos(half) / np.sin(half) if th != 0 else np.longdouble(1)
    return np.array([a * px + half * py, -half * px + a * py, th], dtype=float)


def test_pose_error_local_matches_gtsam_random() -> None:
    rng = np.random.default_rng(1)
    est = np.column_stack([rng.uniform(-20, 20, (200, 2)), rng.uniform(-np.pi, np.pi, 200)])
    true = np.column_stack([rng.uniform(-20, 20, (200, 2)), rng.uniform(-np.pi, np.pi, 200)])
    ours = pose_error_local(est, true)
    ref = np.array([_gtsam_local(e, t) for e, t in zip(est, true, strict=True)])
    np.testing.assert_allclose(ours, ref, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize(
    ("est", "true"),
    [
        ((1.0, 2.0, np.pi - 1e-3), (1.5, 1.0, -np.pi + 1e-3)),  # heading error wraps across pi
        ((0.0, 0.0, -np.pi + 1e-9), (3.0, -2.0, np.pi - 1e-9)),
        ((2.0, -1.0, 0.3), (2.5, 4.0, 0.3 + np.pi - 1e-4)),  # relative rotation near +pi
        ((2.0, -1.0, 0.3), (2.5, 4.0, 0.3 - np.pi + 1e-4)),  # ... and near -pi
        ((5.0, 5.0, 1.0), (5.1, 4.9, 1.0 + 1e-8)),  # small-angle branch
        ((5.0, 5.0, 1.0), (5.1, 4.9, 1.0 + 3e-6)),  # just above it
        ((5.0, 5.0, 1.0), (5.1, 4.9, 1.0)),  # exactly zero rotation
    ],
)
def test_pose_error_local_matches_gtsam_hard_cases(
    est: tuple[float, float, float], true: tuple[float, float, float]
) -> None:
    e, t = np.array(est), np.array(true)
    ours = pose_error_local(e, t)
    # GTSAM's Logmap divides by det = (cos(theta) - 1)^2 + sin(theta)^2 and subtracts nearly
    # equal vectors, losing ~eps/|theta| relative for tiny rotations (1e-9 m at theta = 1e-8):
    # the loose tolerance covers that, the extended-precision reference checks ours tightly.
    np.testing.assert_allclose(ours, _gtsam_local(e, t), rtol=1e-7, atol=1e-7)
    if np.finfo(np.longdouble).eps < 1e-18:
        np.testing.assert_allclose(ours, _logmap_longdouble(e, t), rtol=1e-13, atol=1e-13)


def test_pose_error_local_retracts_to_truth() -> None:
    est, true = np.array([1.0, -2.0, 2.9]), np.array([3.0, 0.5, -2.8])
    e = pose_error_local(est, true)
    back = gtsam.Pose2(*est).retract(e)
    np.testing.assert_allclose([back.x(), back.y(), back.theta()], true, atol=1e-12)


def test_pose_error_local_broadcasts() -> None:
    est = np.zeros((4, 5, 3))
    true = np.array([1.0, 0.0, 0.0])
    out = pose_error_local(est, true)
    assert out.shape == (4, 5, 3)
    np.testing.assert_allclose(out[..., 0], 1.0)


def test_pose_error_global_and_landmark_error() -> None:
    g = pose_error_global([1.0, 1.0, 3.0], [2.0, 0.0, -3.0])
    np.testing.assert_allclose(g, [1.0, -1.0, 2 * np.pi - 6.0], atol=1e-12)
    np.testing.assert_allclose(landmark_error([1.0, 2.0], [4.0, 6.0]), [3.0, 4.0])
    turns = pose_error_global(np.zeros(3), [[0, 0, 3 * np.pi / 2], [0, 0, -3 * np.pi / 2]])
    np.testing.assert_allclose(turns[:, 2], [-np.pi / 2, np.pi / 2], atol=1e-15)


def test_heading_errors_are_rot2_angles_to_full_precision() -> None:
    """Heading errors in ``(-pi, pi]`` as Rot2.theta() gives them; a small one keeps its bits."""
    est = np.array([0.0, 0.0, 0.3])
    for d in (1e-9, -3e-12, 0.02):
        true = est + np.array([0.0, 0.0, d])
        exact = true[2] - est[2]  # the difference as computed, before any wrapping
        assert pose_error_global(est, true)[2] == exact
        assert pose_error_local(est, true)[2] == exact
    half_turn = pose_error_global(np.zeros(3), [0.0, 0.0, np.pi])[2]
    assert half_turn == np.pi  # the seam: +pi (geometry.wrap_angle, the estimators' wrap: -pi)
    theirs = gtsam.Rot2(0.3).between(gtsam.Rot2(0.3 + np.pi - 1e-6)).theta()
    assert pose_error_local(est, est + [0, 0, np.pi - 1e-6])[2] == pytest.approx(theirs, abs=1e-15)


def test_pose_error_rejects_bad_shape() -> None:
    with pytest.raises(ConfigurationError):
        pose_error_local(np.zeros(2), np.zeros(2))


# ---------------------------------------------------------------- NEES, RMSE by hand


def test_nees_hand_computed() -> None:
    # [1, 2] diag(1, 4)^-1 [1, 2]^T = 1 + 4/4 = 2
    assert nees([1.0, 2.0], np.diag([1.0, 4.0])) == pytest.approx(2.0)
    # P = [[2, 1], [1, 2]], P^-1 = [[2, -1], [-1, 2]] / 3; e = [1, 1]: (2 - 1 - 1 + 2) / 3 = 2/3
    assert nees([1.0, 1.0], [[2.0, 1.0], [1.0, 2.0]]) == pytest.approx(2.0 / 3.0)


def test_nees_vectorized_and_nan() -> None:
    e = np.array([[1.0, 0.0], [0.0, 3.0], [np.nan, 1.0]])
    p = np.array([np.eye(2), np.diag([1.0, 9.0]), np.eye(2)])
    out = nees(e, p)
    assert isinstance(out, np.ndarray)
    np.testing.assert_allclose(out[:2], [1.0, 1.0])
    assert np.isnan(out[2])
    # NaN covariance (step not scored) also gives NaN, not an exception
    p[0, 0, 0] = np.nan
    assert np.isnan(np.asarray(nees(e, p))[0])


def test_nees_errors() -> None:
    with pytest.raises(NoiseModelError):
        nees([1.0, 2.0], np.eye(3))
    with pytest.raises(SingularNoiseError):
        nees([[1.0, 2.0], [1.0, 1.0]], [np.eye(2), np.zeros((2, 2))])
    assert issubclass(SingularNoiseError, SwfError)


def test_rmse_hand_computed() -> None:
    # errors (3,4), (0,0): mean squared norm (25 + 0)/2 = 12.5
    assert rmse([[3.0, 4.0], [0.0, 0.0]]) == pytest.approx(math.sqrt(12.5))
    # scalar errors 1, -3, NaN: sqrt((1 + 9)/2)
    assert rmse([1.0, -3.0, np.nan], vector_axis=None) == pytest.approx(math.sqrt(5.0))
    # per-step over runs: runs x steps x 2
    e = np.array([[[1.0, 0.0], [0.0, 2.0]], [[1.0, 0.0], [np.nan, np.nan]]])
    np.testing.assert_allclose(rmse(e, axis=0), [1.0, 2.0])


# ---------------------------------------------------------------- chi-square bounds


def test_chi2_bounds_vs_scipy() -> None:
    lo, hi = chi2_bounds(3, 50)
    assert lo == pytest.approx(chi2.ppf(0.025, 150) / 50, rel=1e-12)
    assert hi == pytest.approx(chi2.ppf(0.975, 150) / 50, rel=1e-12)
    # Independent check via the Wilson-Hilferty approximation of chi2 quantiles with k = 150:
    # q = k (1 - 2/(9k) + z sqrt(2/(9k)))^3, z = -+1.959964; good to ~1e-3 relative here.
    k, z = 150.0, 1.959963984540054
    wh = [k * (1 - 2 / (9 * k) + s * z * math.sqrt(2 / (9 * k))) ** 3 / 50 for s in (-1, 1)]
    assert lo == pytest.approx(wh[0], rel=2e-3)
    assert hi == pytest.approx(wh[1], rel=2e-3)
    assert 2.3 < lo < 2.4 and 3.7 < hi < 3.8
    lo90, hi90 = chi2_bounds(2, 10, confidence=0.9)
    assert lo90 == pytest.approx(chi2.ppf(0.05, 20) / 10)
    assert hi90 == pytest.approx(chi2.ppf(0.95, 20) / 10)


def test_chi2_bounds_rejects_bad_input() -> None:
    with pytest.raises(ConfigurationError):
        chi2_bounds(0, 10)
    with pytest.raises(ConfigurationError):
        chi2_bounds(3, 10, confidence=1.5)


def _toy_runs(
    cov_scale: float, n_runs: int = 50, n_steps: int = 200, seed: int = 7
) -> tuple[np.ndarray, np.ndarray]:
    """Errors drawn from N(0, P_k) with a step-varying P_k; reported covariance cov_scale P_k."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n_steps, 3, 3))
    p_true = a @ np.swapaxes(a, -1, -2) + 0.1 * np.eye(3)
    chol = np.linalg.cholesky(p_true)
    z = rng.normal(size=(n_runs, n_steps, 3))
    errors = np.einsum("kij,rkj->rki", chol, z)
    cov = np.broadcast_to(cov_scale * p_true, (n_runs, n_steps, 3, 3)).copy()
    return errors, cov


def test_consistent_toy_estimator_inside_bounds() -> None:
    errors, cov = _toy_runs(1.0)
    s = summarize_pose_runs(errors, cov)
    lo, hi = s.nees_bounds
    assert (lo, hi) == chi2_bounds(3, 50)
    inside = (s.nees >= lo) & (s.nees <= hi)
    # 95% band per step: expect ~95% of the 200 steps inside; the time average close to 3.
    assert inside.mean() > 0.9
    assert abs(s.nees_mean - 3.0) < 0.1
    assert s.diverged_runs == 0


def test_overconfident_toy_estimator_outside_bounds() -> None:
    errors, cov = _toy_runs(0.25)
    s = summarize_pose_runs(errors, cov)
    lo, hi = s.nees_bounds
    assert np.all(s.nees > hi)  # E[NEES] = 12
    assert s.nees_mean == pytest.approx(12.0, rel=0.05)


def test_landmark_tracks_consistent_and_hand_values() -> None:
    rng = np.random.default_rng(3)
    p = np.array([[0.5, 0.2], [0.2, 0.3]])
    e = rng.multivariate_normal(np.zeros(2), p, size=400)
    s = summarize_landmark_tracks(errors=e, covariances=np.broadcast_to(p, (400, 2, 2)))
    assert s.n_tracks == 400
    assert s.nees_bounds == chi2_bounds(2, 400)
    assert s.nees_bounds[0] < s.nees_mean < s.nees_bounds[1]

    # Hand values: errors (1, 0) with I and (0, 2) with diag(1, 1/4): NEES 1 and 16.
    tracks = [
        (np.array([1.0, 0.0]), np.eye(2)),
        (np.array([0.0, 2.0]), np.diag([1.0, 0.25])),
        (np.array([np.nan, np.nan]), np.eye(2)),
    ]
    h = summarize_landmark_tracks(tracks)
    assert h.n_tracks == 2
    assert h.rmse == pytest.approx(math.sqrt((1.0 + 4.0) / 2))
    assert h.nees_mean == pytest.approx(8.5)
    assert h.nees_median == pytest.approx(8.5)


def test_landmark_tracks_argument_errors() -> None:
    with pytest.raises(ConfigurationError):
        summarize_landmark_tracks()
    with pytest.raises(NoiseModelError):
        summarize_landmark_tracks(errors=np.zeros((3, 2)), covariances=np.zeros((2, 2, 2)))


# ---------------------------------------------------------------- aggregation by hand


def test_summarize_pose_runs_hand_computed_with_nan() -> None:
    # 2 runs x 2 steps, identity covariances; run 1 not scored at step 1.
    e = np.array(
        [
            [[3.0, 4.0, 0.1], [0.0, 1.0, 0.0]],
            [[0.0, 0.0, 0.3], [np.nan, np.nan, np.nan]],
        ]
    )
    p = np.broadcast_to(np.eye(3), (2, 2, 3, 3)).copy()
    s = summarize_pose_runs(e, p)
    # step 0: position sqrt((25 + 0)/2), heading sqrt((0.01 + 0.09)/2); step 1: run 0 only.
    np.testing.assert_allclose(s.position_rmse, [math.sqrt(12.5), 1.0])
    np.testing.assert_allclose(s.heading_rmse, [math.sqrt(0.05), 0.0], atol=1e-15)
    # NEES with P = I is |e|^2: step 0 (25.01 + 0.09)/2, step 1: 1
    np.testing.assert_allclose(s.nees, [12.55, 1.0])
    np.testing.assert_array_equal(s.runs_scored, [2, 1])
    assert s.nees_mean == pytest.approx((12.55 + 1.0) / 2)
    assert s.position_rmse_mean == pytest.approx((math.sqrt(12.5) + 1.0) / 2)
    # per run: run 0 time-RMSE sqrt((25 + 1)/2), NEES (25.01 + 1)/2; run 1: 0, 0.09
    np.testing.assert_allclose(s.run_position_rmse, [math.sqrt(13.0), 0.0])
    np.testing.assert_allclose(s.run_nees, [13.005, 0.09])
    assert s.nees_median == pytest.approx((13.005 + 0.09) / 2)
    assert s.n_runs == 2 and s.diverged_runs == 0


def test_diverged_count() -> None:
    pe = np.array([[1.0, 20.0, 2.0], [1.0, 2.0, np.nan], [14.9, 15.0, np.nan]])
    np.testing.assert_array_equal(diverged_runs(pe), [True, False, False])
    np.testing.assert_array_equal(diverged_runs(pe, threshold=10.0), [True, False, True])
    e = np.zeros((3, 3, 3))
    e[..., 0] = np.nan_to_num(pe)
    e[1, 2] = np.nan
    s = summarize_pose_runs(e, np.broadcast_to(np.eye(3), (3, 3, 3, 3)))
    assert s.diverged_runs == 1
    # Euclidean position errors given separately override errors[..., :2]
    s2 = summarize_pose_runs(
        e, np.broadcast_to(np.eye(3), (3, 3, 3, 3)), position_errors=np.full((3, 3), 16.0)
    )
    assert s2.diverged_runs == 3


def test_summarize_pose_runs_rejects_bad_shapes() -> None:
    with pytest.raises(ConfigurationError):
        summarize_pose_runs(np.zeros((2, 3)), np.zeros((2, 3, 3)))
    with pytest.raises(NoiseModelError):
        summarize_pose_runs(np.zeros((2, 3, 3)), np.zeros((2, 3, 2, 2)))


def test_summarize_mean_median() -> None:
    s = summarize([1.0, 2.0, 3.0, 100.0, np.nan])
    assert s.mean == pytest.approx(26.5)
    assert s.median == pytest.approx(2.5)
    assert (s.n, s.n_missing) == (4, 1)
    assert math.isnan(summarize([np.nan]).mean)


# ---------------------------------------------------------------- bootstrap


def test_bootstrap_contains_true_difference_and_excludes_zero() -> None:
    rng = np.random.default_rng(11)
    base = rng.gamma(3.0, 1.0, size=50)  # per-run metric of estimator b
    a = base + 1.0 + rng.normal(0.0, 0.5, size=50)  # a is worse by 1 on average
    ci = bootstrap_mean_diff_ci(a, base, seed=0)
    assert ci.lo < 1.0 < ci.hi
    assert ci.excludes_zero and ci.lo > 0
    assert ci.n_pairs == 50
    assert ci.mean_diff == pytest.approx(float(np.mean(a - base)))
    # deterministic given the seed
    assert bootstrap_mean_diff_ci(a, base, seed=0) == ci


def test_bootstrap_no_difference_and_nan_pairs() -> None:
    rng = np.random.default_rng(5)
    a = rng.normal(0.0, 1.0, size=60)
    b = a + rng.normal(0.0, 1.0, size=60) * 1e-3
    b[3] = np.nan
    ci = bootstrap_mean_diff_ci(a, b, n_boot=500, seed=1)
    assert ci.n_pairs == 59
    assert ci.lo < 0.0 < ci.hi
    with pytest.raises(ConfigurationError):
        bootstrap_mean_diff_ci([1.0, 2.0], [1.0])


# ---------------------------------------------------------------- plotting and report


def test_plots_written(tmp_path: Path) -> None:
    errors, cov = _toy_runs(1.0, n_runs=5, n_steps=30)
    summaries = {
        "std": summarize_pose_runs(errors, 0.5 * cov),
        "oc": summarize_pose_runs(errors, cov),
        "batch": summarize_pose_runs(0.5 * errors, cov),
    }
    out = tmp_path / "figs"
    paths = save_fig1(fig1_data(np.arange(30), summaries), out)
    assert [p.name for p in paths] == ["fig1_nees.png", "fig1_rmse.png"]

    t = np.linspace(0, 2 * np.pi, 40)
    ref = np.column_stack([16 * np.cos(t), 16 * np.sin(t)])
    paths += save_fig2(
        {
            "trajectories": {"std": ref + 0.5, "oc": ref + 0.1},
            "reference": ref,
            "landmarks": ref[::4] * 1.1,
        },
        out,
    )
    paths.append(save_step_times({"oc": np.full(40, 1e-3), "isam2": np.full(40, 2e-4)}, out))
    for p in paths:
        assert p.exists() and p.stat().st_size > 1000, p
    assert {p.name for p in paths} >= {"fig2_traj.png", "fig2_error.png", "step_times.png"}


def test_save_fig1_missing_key(tmp_path: Path) -> None:
    with pytest.raises(ConfigurationError):
        save_fig1({"steps": [0, 1]}, tmp_path)  # type: ignore[arg-type]


def test_table1_markdown_contains_paper_and_ours() -> None:
    ours = {
        name: {
            "landmark_rmse": 1.0 + 0.1111 * i,
            "landmark_nees": 2.0 + 0.2222 * i,
            "landmark_nees_median": 1.5,
            "landmark_tracks": 321,
            "pose_position_rmse": 0.75,
            "pose_heading_rmse": 0.02,
            "pose_nees": 3.25,
            "pose_nees_median": 2.9,
            "diverged_runs": np.int64(i),
            "wall_time_s": 12.5,
        }
        for i, name in enumerate(["batch", "std", "pl", "oc"])
    }
    md = table1_markdown(ours, n_runs=50)
    for paper_value in (
        "0.5184",
        "2.7449",
        "2.6713",
        "2.6235",
        "3.7769",
        "42.1306",
        "12.3615",
        "9.5719",
    ):
        assert paper_value in md
    for ours_value in ("1.3333", "2.6666", "2.4444", "321", "0.7500", "12.50"):
        assert ours_value in md
    for label in ("Batch MAP", "Std-SWF", "PL-SWF", "OC-SWF", "diverged runs"):
        assert label in md
    lo, hi = chi2_bounds(2, 321)
    assert f"[{lo:.2f}, {hi:.2f}]" in md
    # diverged counts print as integers
    assert "| diverged runs | 0 | 1 | 2 | 3 |" in md
    # no paper rows when paper=None; missing keys print as a dash
    md2 = table1_markdown({"isam2": {"pose_nees": 3.0}}, paper=None)
    assert "42.1306" not in md2 and "–" in md2 and "iSAM2" in md2
    assert PAPER_TABLE1["oc"]["landmark_nees"] == 9.5719


def test_results_entry_schema() -> None:
    errors, cov = _toy_runs(1.0, n_runs=4, n_steps=10)
    pose = summarize_pose_runs(errors, cov)
    lm = summarize_landmark_tracks(
        errors=np.ones((3, 2)), covariances=np.broadcast_to(np.eye(2), (3, 2, 2))
    )
    entry = results_entry(pose, lm, wall_time_s=1.0)
    assert set(entry) == {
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
    }
    assert entry["landmark_nees"] == pytest.approx(2.0)
    assert entry["landmark_tracks"] == 3


def test_coinciding_curves_are_named_and_sampled_ones_drawn_as_markers() -> None:
    from matplotlib.figure import Figure

    from swf_gtsam.plotting import coinciding_pairs, plot_error_series

    base = np.linspace(1.0, 2.0, 50)
    sampled = np.full(50, np.nan)
    sampled[::10] = base[::10]
    series = {"std": base * 1.5, "pl": base, "oc": base * (1 + 1e-4), "batch": sampled}
    pairs = coinciding_pairs(series)
    assert [(a, b) for a, b, _ in pairs] == [("pl", "oc"), ("pl", "batch"), ("oc", "batch")]
    ax = Figure().add_subplot(1, 1, 1)
    plot_error_series(ax, np.arange(50), series)
    lines = {line.get_label(): line for line in ax.get_lines()}
    batch = lines["Batch MAP (scored every 10 steps)"]
    assert batch.get_linestyle() == "None" and batch.get_marker() == "o"
    assert len(batch.get_xdata()) == 5
    styles = {lines[k].get_linestyle() for k in ("Std-SWF", "PL-SWF", "OC-SWF")}
    assert len(styles) == 3  # coinciding curves stay distinguishable
    notes = [t.get_text() for t in ax.texts]
    assert notes == ["PL-SWF and OC-SWF coincide (within 0.01%)"]  # sampled: not compared
