"""The Monte Carlo study: API, --jobs determinism, CLI files, identical windows."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from swf_gtsam.cli import main
from swf_gtsam.errors import ConfigurationError
from swf_gtsam.experiments.montecarlo import ExperimentConfig, run_monte_carlo
from swf_gtsam.experiments.runner import WindowConfig, run_batch, run_estimators, run_smoother
from swf_gtsam.front_end import LandmarkFrontEnd
from swf_gtsam.simulation import SimulationConfig, simulate

SMALL = SimulationConfig(n_steps=60, seed=3)
WINDOW = WindowConfig(batch_every=10)
RESULT_KEYS = {
    "landmark_rmse",
    "landmark_nees",
    "pose_position_rmse",
    "pose_heading_rmse",
    "pose_nees",
    "pose_nees_series",
    "pose_position_rmse_series",
    "diverged_runs",
    "pose_nees_median",
    "landmark_nees_median",
    "landmark_tracks",
    "wall_time_s",
}


def _strip_times(results: dict) -> dict:
    out = json.loads(json.dumps(results))
    out.pop("wall_time_s")
    out.pop("warm_up_s")
    out["config"].pop("jobs")
    for entry in out["estimators"].values():
        entry.pop("wall_time_s")
        entry.pop("step_median_s")
    return out


@pytest.fixture(scope="module")
def study() -> ExperimentConfig:
    return ExperimentConfig(runs=2, seed=5, simulation=SMALL, window=WINDOW)


def test_jobs_one_and_two_give_identical_results(study: ExperimentConfig) -> None:
    one = run_monte_carlo(study, jobs=1)
    two = run_monte_carlo(study, jobs=2)
    assert _strip_times(one) == _strip_times(two)
    assert set(one["estimators"]) == {"batch", "std", "pl", "oc"}
    for entry in one["estimators"].values():
        assert RESULT_KEYS <= set(entry)
        assert len(entry["pose_nees_series"]) == SMALL.n_steps
    assert one["identical_windows"] is True
    lo, hi = one["nees_bounds"]["pose"]
    assert lo < 3.0 < hi


def test_windows_identical_across_policies_and_scored_steps() -> None:
    stream = simulate(SMALL)
    records = {p: run_smoother(stream, p, WINDOW) for p in ("std", "pl", "oc")}
    assert records["std"].marginalized == records["pl"].marginalized == records["oc"].marginalized
    assert any(records["std"].marginalized)  # the window did marginalize
    for rec in records.values():
        assert np.all(np.isfinite(rec.pose_estimates))
        cov = rec.pose_covariances
        assert np.allclose(cov, np.swapaxes(cov, 1, 2))
        assert np.all(np.linalg.eigvalsh(cov) > 0)
        assert set(rec.tracks) == set(records["std"].tracks)
    batch = run_batch(stream, WINDOW)
    scored = np.flatnonzero(np.isfinite(batch.pose_estimates[:, 0]))
    assert list(scored) == list(range(WINDOW.batch_every - 1, SMALL.n_steps, WINDOW.batch_every))


def _assert_same_record(a, b) -> None:
    assert np.array_equal(a.pose_estimates, b.pose_estimates, equal_nan=True)
    assert np.array_equal(a.pose_covariances, b.pose_covariances, equal_nan=True)
    assert a.marginalized == b.marginalized
    assert a.tracks.keys() == b.tracks.keys()
    for key, (x, P) in a.tracks.items():
        assert np.array_equal(x, b.tracks[key][0]) and np.array_equal(P, b.tracks[key][1])
    if a.final_poses is not None or b.final_poses is not None:
        assert np.array_equal(a.final_poses, b.final_poses)
        assert a.final_iterations == b.final_iterations


def test_lockstep_run_equals_each_estimator_alone() -> None:
    # 220 steps: windows marginalize landmarks (so the batch MAP, which never does, needs its
    # own copy of the front end) and re-admit some of them as new tracks
    stream = simulate(SimulationConfig(n_steps=220, seed=2))
    together = run_estimators(stream, ["batch", "std", "oc"], WINDOW)
    alone = {"batch": run_batch(stream, WINDOW)}
    alone.update({p: run_smoother(stream, p, WINDOW) for p in ("std", "oc")})
    ended = [k for step in alone["std"].marginalized for k in step if chr(k >> 56) == "l"]
    assert ended, "no landmark track ended: the front ends never differ"
    assert any(track > 0 for _, track in alone["std"].tracks)
    for name in ("batch", "std", "oc"):
        _assert_same_record(together[name], alone[name])
        assert together[name].wall_time_s > 0


def test_lockstep_forks_the_front_end_for_windows_that_differ(monkeypatch) -> None:
    # PL with a smaller landmark cap ends other tracks than std and OC: the windows' front end
    # forks again after the batch MAP's fork; records still equal those of each run alone
    import swf_gtsam.experiments.runner as runner

    real = runner.make_smoother

    def make(policy: str, config: WindowConfig):  # type: ignore[no-untyped-def]
        if policy == "pl":
            config = dataclasses.replace(config, max_landmarks=6)
        return real(policy, config)

    monkeypatch.setattr(runner, "make_smoother", make)
    forks = []
    real_fork = runner.LandmarkFrontEnd.fork

    def counting_fork(self):  # type: ignore[no-untyped-def]
        forks.append(1)
        return real_fork(self)

    monkeypatch.setattr(runner.LandmarkFrontEnd, "fork", counting_fork)
    stream = simulate(SimulationConfig(n_steps=120, seed=2))
    together = run_estimators(stream, ["batch", "std", "pl", "oc"], WINDOW)
    assert len(forks) >= 2
    assert together["pl"].marginalized != together["std"].marginalized
    for name in ("batch", "std", "pl", "oc"):
        alone = run_batch(stream, WINDOW) if name == "batch" else run_smoother(stream, name, WINDOW)
        _assert_same_record(together[name], alone)


def test_front_end_fork_is_independent() -> None:
    stream = simulate(SMALL)
    a = LandmarkFrontEnd()
    steps = [a.process(step) for step in stream.steps[:20]]
    entered = [e.landmark_id for fe in steps for e in fe.entering]
    b = a.fork()
    a.landmark_marginalized(entered[0])
    assert entered[0] in b.active_landmarks and entered[0] not in a.active_landmarks
    rest_a = [a.process(step) for step in stream.steps[20:40]]
    b.landmark_marginalized(entered[0])
    rest_b = [b.process(step) for step in stream.steps[20:40]]
    assert [fe.observations for fe in rest_a] == [fe.observations for fe in rest_b]
    assert [[e.landmark_id for e in fe.entering] for fe in rest_a] == [
        [e.landmark_id for e in fe.entering] for fe in rest_b
    ]


def test_lockstep_names_must_not_repeat() -> None:
    with pytest.raises(ConfigurationError, match="repeat"):
        run_estimators(simulate(SMALL), ["oc", "oc"], WINDOW)


def test_same_seed_reproduces_bit_for_bit() -> None:
    stream = simulate(SMALL)
    a = run_smoother(stream, "oc", WINDOW)
    b = run_smoother(simulate(SMALL), "oc", WINDOW)
    assert np.array_equal(a.pose_estimates, b.pose_estimates)
    assert np.array_equal(a.pose_covariances, b.pose_covariances)


def test_bad_experiment_config() -> None:
    with pytest.raises(ConfigurationError, match="runs"):
        ExperimentConfig(runs=0)
    with pytest.raises(ConfigurationError, match="kalman"):
        ExperimentConfig(estimators=("kalman",))


def test_cli_smoke_writes_all_files(tmp_path) -> None:
    out = tmp_path / "sim"
    code = main(
        ["simulate", "--runs", "2", "--jobs", "1", "--steps", "40", "--out", str(out), "--quiet"]
    )
    assert code == 0
    for name in ("results.json", "table1.md", "fig1_nees.png", "fig1_rmse.png"):
        assert (out / name).stat().st_size > 0
    results = json.loads((out / "results.json").read_text())
    assert results["config"]["runs"] == 2
    assert results["config"]["window"]["old_landmark_rule"] == "with_prior"
    table = (out / "table1.md").read_text()
    assert "42.1306" in table  # the paper's std NEES beside ours


def test_cli_reports_known_errors_in_one_line(tmp_path, capsys) -> None:
    code = main(["simulate", "--runs", "0", "--out", str(tmp_path), "--quiet"])
    assert code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "ConfigurationError" in err[0]


def test_window_solver_option() -> None:
    stream = simulate(SimulationConfig(n_steps=30, seed=1))
    lm = run_smoother(stream, "oc", WindowConfig(solver="lm"))
    assert np.all(np.isfinite(lm.pose_estimates))
    with pytest.raises(ConfigurationError, match="solver"):
        run_smoother(stream, "oc", WindowConfig(solver="dogleg"))


def test_warm_up_changes_no_result_and_is_reported_apart(study: ExperimentConfig) -> None:
    warm = run_monte_carlo(study, jobs=1, warm_up=True)
    cold = run_monte_carlo(study, jobs=1, warm_up=False)
    assert warm["warm_up_s"] > 0 and cold["warm_up_s"] is None
    assert _strip_times(warm) == _strip_times(cold)


def test_first_simulate_table_says_few_runs_are_noisy(tmp_path, capsys) -> None:
    out = tmp_path / "sim"
    args = ["simulate", "--runs", "1", "--steps", "30", "--jobs", "1", "--out", str(out)]
    assert main(args) == 0
    captured = capsys.readouterr()
    assert "warm-up" in captured.err and "steps" in captured.err  # the message and the bar
    assert "noisy" in captured.out and "noisy" in (out / "table1.md").read_text()


def test_each_run_is_written_as_it_ends(study: ExperimentConfig, tmp_path) -> None:
    runs_dir = tmp_path / "runs"
    runs_dir.mkdir()
    (runs_dir / "run_00007.json").write_text("{}")  # an earlier, larger study's
    results = run_monte_carlo(study, jobs=1, warm_up=False, runs_dir=runs_dir)
    files = sorted(p.name for p in runs_dir.iterdir())
    assert files == ["run_00000.json", "run_00001.json"]
    first = json.loads((runs_dir / "run_00000.json").read_text())
    assert first["seed"] == study.seed and set(first["estimators"]) == set(study.estimators)
    for name, entry in first["estimators"].items():
        assert entry["pose_nees_mean"] > 0 and entry["landmark_tracks"] > 0, name
    # the runs' time-averaged NEES are the per-run values the study's mean is made of
    means = [
        json.loads((runs_dir / f).read_text())["estimators"]["oc"]["pose_nees_mean"] for f in files
    ]
    assert np.isclose(np.median(means), results["estimators"]["oc"]["pose_nees_median"])
