"""Real-data runs (Fig. 2): the API on a UTIAS slice and a Victoria Park prefix, outputs, CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from swf_gtsam.cli import main
from swf_gtsam.datasets import BENCHMARK_SUBSAMPLE, UTIAS_SLICE
from swf_gtsam.errors import ConfigurationError
from swf_gtsam.experiments.real_data import (
    REFERENCE_ITERATIONS,
    DatasetRecords,
    dataset_title,
    default_window,
    final_window_ellipses,
    load_dataset,
    run_dataset,
    run_dataset_with_records,
    write_dataset_outputs,
)

SLICE = UTIAS_SLICE
UTIAS_STEPS = 100  # 50 s at 2 Hz
VP_STEPS = 150
ESTIMATORS = ("batch", "std", "pl", "oc")
COMMON_KEYS = (
    "pose_position_rmse",
    "position_error_series",
    "step_median_s",
    "position_error_mean",
    "wall_time_s",
    "landmark_rmse",
)
UTIAS_KEYS = ("pose_nees", "pose_nees_median", "landmark_rmse", "landmark_nees")


@pytest.fixture(scope="module")
def utias() -> tuple[dict[str, Any], DatasetRecords]:
    return run_dataset_with_records("utias", data_file=SLICE, max_steps=UTIAS_STEPS)


@pytest.fixture(scope="module")
def victoria() -> tuple[dict[str, Any], DatasetRecords]:
    return run_dataset_with_records("victoria-park", max_steps=VP_STEPS)


def _check_schema(results: dict[str, Any], n: int, extra: tuple[str, ...]) -> None:
    assert set(results["estimators"]) == set(ESTIMATORS)
    for name, entry in results["estimators"].items():
        for key in COMMON_KEYS + extra:
            assert key in entry, (name, key)
        assert len(entry["position_error_series"]) == n
        assert entry["step_median_s"] >= 0.0


def test_utias_slice_scores(utias: tuple[dict[str, Any], DatasetRecords]) -> None:
    results, records = utias
    assert results["dataset"] == "utias"
    assert results["reference"] == "ground_truth"
    assert results["config"]["subsample"] == BENCHMARK_SUBSAMPLE
    assert results["config"]["window"]["max_landmarks"] is None
    assert results["config"]["n_steps"] == UTIAS_STEPS
    _check_schema(results, UTIAS_STEPS, UTIAS_KEYS)
    for name, e in results["estimators"].items():
        # metres of drift would mean a broken frame or front end: the robot moves in a ~5 m area
        assert 0.0 < e["pose_position_rmse"] < 2.0, name
        assert 0.0 < e["landmark_rmse"] < 2.0, name
        for key in ("pose_nees", "pose_nees_median", "landmark_nees"):
            assert math.isfinite(e[key]) and e[key] > 0.0, (name, key)
        assert e["landmark_tracks"] > 0
        assert e["diverged_runs"] == 0
    # windows are scored at every step with truth; the batch only where it re-solved
    assert results["estimators"]["std"]["n_scored_steps"] > UTIAS_STEPS // 2
    assert results["estimators"]["batch"]["n_scored_steps"] <= UTIAS_STEPS // 25 + 1
    assert math.isfinite(results["estimators"]["batch"]["smoothed_position_rmse"])
    # the estimate starts at the true first pose: error at step 0 is ~ the prior sigma
    assert results["estimators"]["oc"]["position_error_series"][0] < 0.01


def test_identical_windows_across_policies(
    utias: tuple[dict[str, Any], DatasetRecords], victoria: tuple[dict[str, Any], DatasetRecords]
) -> None:
    for results, records in (utias, victoria):
        assert results["identical_windows"] is True
        ref = records.runs["std"].marginalized
        assert any(ref), "the window never marginalized anything"
        assert records.runs["pl"].marginalized == ref
        assert records.runs["oc"].marginalized == ref


def test_victoria_park_batch_is_reference(
    victoria: tuple[dict[str, Any], DatasetRecords],
) -> None:
    results, records = victoria
    assert results["dataset"] == "victoria-park"
    assert results["reference"] == "batch"
    assert results["config"]["window"]["max_landmarks"] == 10
    _check_schema(results, VP_STEPS, ())
    batch = results["estimators"]["batch"]
    assert batch["is_reference"] is True
    assert batch["pose_position_rmse"] == 0.0
    assert all(v == 0.0 for v in batch["position_error_series"])
    assert batch["final_iterations"] < REFERENCE_ITERATIONS  # converged
    final = records.runs["batch"].final_poses
    assert final is not None and final.shape == (VP_STEPS, 3)
    np.testing.assert_array_equal(records.reference_poses, final)
    for name in ("std", "pl", "oc"):
        e = results["estimators"][name]
        assert e["is_reference"] is False
        # the window's latest pose differs from the smoothed solution, but not by metres
        assert 0.0 < e["position_error_mean"] < 3.0, name
        assert "pose_nees" not in e  # no truth, no NEES


def test_outputs_written(tmp_path: Path, victoria: tuple[dict[str, Any], DatasetRecords]) -> None:
    results, records = victoria
    paths = write_dataset_outputs(results, records, tmp_path / "vp")
    names = {p.name for p in paths}
    assert names == {"results.json", "fig2_traj.png", "fig2_error.png"}
    for p in paths:
        assert p.stat().st_size > 1000
    data = json.loads((tmp_path / "vp" / "results.json").read_text())
    assert data["reference"] == "batch"
    assert set(data["estimators"]) == set(ESTIMATORS)
    assert data["estimators"]["oc"]["position_error_series"][0] is not None


def test_bad_arguments() -> None:
    with pytest.raises(ConfigurationError, match="unknown data set"):
        run_dataset("kitti")
    with pytest.raises(ConfigurationError, match="policies"):
        run_dataset("victoria-park", policies=("ekf",), max_steps=5)
    with pytest.raises(ConfigurationError, match="UTIAS only"):
        load_dataset("victoria-park", subsample=2)
    with pytest.raises(ConfigurationError, match="Victoria Park only"):
        load_dataset("utias", data_file=SLICE, half=True)
    assert default_window("utias").max_landmarks is None
    assert default_window("victoria_park").max_landmarks == 10


def test_cli_writes_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli"
    code = main(
        [
            "dataset",
            "utias",
            "--out",
            str(out),
            "--data-file",
            str(SLICE),
            "--max-steps",
            "40",
            "--policies",
            "oc",
            "--quiet",
        ]
    )
    assert code == 0
    for name in ("results.json", "fig2_traj.png", "fig2_error.png"):
        assert (out / name).is_file()
    data = json.loads((out / "results.json").read_text())
    assert set(data["estimators"]) == {"batch", "oc"}
    assert data["config"]["n_steps"] == 40
    assert math.isfinite(data["estimators"]["oc"]["pose_nees"])
    assert "reference ground_truth" in capsys.readouterr().out


def test_cli_error_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code = main(
        [
            "dataset",
            "utias",
            "--out",
            str(tmp_path),
            "--data-file",
            str(tmp_path / "missing.mat"),
            "--quiet",
        ]
    )
    assert code == 1
    assert "missing.mat" in capsys.readouterr().err


def test_utias_outputs_have_a_nees_figure_and_final_window_ellipses(
    tmp_path: Path, utias: tuple[dict[str, Any], DatasetRecords]
) -> None:
    results, records = utias
    names = {p.name for p in write_dataset_outputs(results, records, tmp_path / "u")}
    assert names == {"results.json", "fig2_traj.png", "fig2_error.png", "fig2_nees.png"}
    ellipses = final_window_ellipses(records)
    assert set(ellipses) == {"std", "pl", "oc"}  # the batch MAP has no window
    for name, (means, covs) in ellipses.items():
        window = records.runs[name].final_window
        assert means.shape == (len(window), 2) and covs.shape == (len(window), 2, 2)
        # a rotation keeps a covariance symmetric positive definite with the same trace
        assert np.allclose(covs, np.transpose(covs, (0, 2, 1)))
        assert np.all(np.linalg.eigvalsh(covs) > 0)
        traces = [np.trace(c[:2, :2]) for _, c in window.values()]
        assert np.allclose(np.trace(covs, axis1=1, axis2=2), traces)
    title = dataset_title(results)
    assert "utias_slice.mat" in title and f"{UTIAS_STEPS} steps" in title


def test_dataset_cli_says_which_file_it_loaded(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("SWF_GTSAM_UTIAS", raising=False)
    monkeypatch.chdir(tmp_path)  # no data next to the working directory: the shipped slice
    code = main(["dataset", "utias", "--out", "o", "--max-steps", "30", "--policies", "oc"])
    assert code == 0
    captured = capsys.readouterr()
    assert f"loaded {SLICE}" in captured.err and "warm-up" in captured.err
    assert f"30 steps of {SLICE}" in captured.out
