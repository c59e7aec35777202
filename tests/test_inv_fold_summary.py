"""``benchmarks/inv_fold_summary.py``: per-seed windows, the gauge-turn timing and the pairing."""

from __future__ import annotations

import numpy as np
from _benchmarks import load_benchmark

summary = load_benchmark("inv_fold_summary")


def _run() -> dict:
    """A synthetic run: folds at steps 0-99, a closure at step 40 that turns the gauge by
    -5 mrad over two re-solves, then 1 mrad more by the end."""
    steps = np.arange(100)
    rho = np.where((steps >= 40) & (steps < 45), 2.0, 0.1)
    rho[90] = 0.7
    gauge_step = np.arange(9, 100, 10)
    gauge = np.zeros(len(gauge_step))
    gauge[gauge_step >= 49] = -0.005  # reached at the re-solve of step 49
    gauge[gauge_step == 39] = 0.0
    gauge[-1] = -0.006
    return {
        "seed": 7,
        "iterations": 10,
        "folds": {
            "step": steps,
            "rho_max": rho,
            "delta_max": 2 * rho,
            "heading_max": rho / 10,
            "shift_gauge": np.where(steps == 45, 0.004, 0.0),
        },
        "gauge_step": gauge_step,
        "gauge": gauge,
        "reactivated": [10, 40, 41, 60],  # 10: before the lap closes
        "scores": {
            "landmark_nees": 3.0,
            "landmark_nees_aligned": 2.0,
            "batch_landmark_nees": 1.9,
            "pose_nees_mean": 3.1,
            "final_angle": -0.006,
            "landmark_offset_rms": 0.3,
            "landmark_offset_rms_aligned": 0.03,
        },
        "batch_pose_nees": 2.9,
    }


def test_seed_row_splits_the_run_at_the_first_closure() -> None:
    """Residual maxima in and after the closure window; the gauge before, at its end, final."""
    row = summary.seed_row(_run(), closure=20, closure_from=30)
    assert row["k1"] == 40
    assert row["rho_max"] == 2.0 and row["rho_max_closure"] == 2.0
    assert row["rho_max_after"] == 0.7  # step 90 (steps 60-99 outside the closure)
    assert row["delta_max_after"] == 1.4 and abs(row["heading_max_after"] - 0.07) < 1e-15
    assert row["gauge_before"] == 0.0 and row["gauge_closure"] == -0.005
    assert row["gauge_final"] == -0.006 and row["gauge_max_abs"] == 0.006
    # total variation 5 + 1 mrad, 5 of it at re-solves 49 and 59 of the window [40, 60)
    assert abs(row["variation_total"] - 0.006) < 1e-15
    assert abs(row["variation_closure_share"] - 5 / 6) < 1e-12


def test_window_max_and_angle_at() -> None:
    """The largest value in a half-open window (0 if empty); the last re-solve at or before k."""
    run = _run()
    f = run["folds"]
    assert summary.window_max(f["step"], f["rho_max"], 45, 90) == 0.1
    assert summary.window_max(f["step"], f["rho_max"], 45, 91) == 0.7
    assert summary.window_max(f["step"], f["rho_max"], 200, 300) == 0.0
    assert summary.angle_at(run, 5) == 0.0  # before the first re-solve
    assert summary.angle_at(run, 48) == 0.0 and summary.angle_at(run, 49) == -0.005


def test_interval_pairs_sum_the_folds_between_resolves() -> None:
    """Minus the summed shift_gauge of the folds in (k_prev, k], against the gauge's change."""
    pred, meas, ends = summary.interval_pairs(_run())
    assert list(ends) == list(range(19, 100, 10))
    i = list(ends).index(49)  # the folds of steps 40-49 hold the 0.004 of step 45
    assert pred[i] == -0.004 and meas[i] == -0.005
    assert np.count_nonzero(pred) == 1


def test_paired_counts_and_ci() -> None:
    """Seeds lower, the median ratio, the mean difference inside its bootstrap CI."""
    default = np.array([1.0, 2.0, 4.0, 8.0, 3.0])
    one = np.array([0.5, 1.0, 5.0, 4.0, 1.5])
    p = summary.paired(default, one)
    assert p["lower"] == 4 and p["n"] == 5
    assert p["median_ratio"] == 0.5
    assert abs(p["diff"] - np.mean(one - default)) < 1e-15
    assert p["lo"] <= p["diff"] <= p["hi"] and p["lo"] < p["hi"]
    assert 0 < p["wilcoxon_p"] <= 1
