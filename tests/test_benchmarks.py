"""The benchmark scripts run against the current package (they import some of its internals)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from _benchmarks import BENCHMARKS, load_benchmark

from swf_gtsam.experiments.runner import WindowConfig

#: Steps of the simulated stream on which a window's landmarks leave and are seen again.
STEPS_KEEP = 250


def run_script(script: str, args: str, out: object) -> None:
    """Run ``benchmarks/script`` with the words of ``args`` and ``--out out`` as documented:
    the script itself, with this checkout's package (the script's folder, not the current
    one, is first on ``sys.path``)."""
    env = dict(os.environ, PYTHONPATH=str(BENCHMARKS.parent))
    done = subprocess.run(
        [sys.executable, str(BENCHMARKS / script), *args.split(), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=600,
        env=env,
    )
    assert done.returncode == 0, done.stderr[-2000:]


@pytest.fixture(scope="module")
def bench():  # type: ignore[no-untyped-def]
    return load_benchmark("bench_isam2")


@pytest.mark.parametrize(
    "name", ["batch", "oc", "isam2", "gtsam_batch_fls", "gtsam_incremental_fls_keep"]
)
def test_bench_estimators_run_in_process(bench, name: str) -> None:  # type: ignore[no-untyped-def]
    stream = bench.load_stream("sim", 40)
    out = bench._runner(name)(stream, WindowConfig())
    assert out["step_times"].shape == (40,) and np.all(out["step_times"] >= 0)
    latest = np.asarray(out["latest"], dtype=float)
    assert latest.shape[0] == 40 and np.isfinite(latest[-1]).all()


def test_bench_main_writes_its_files(tmp_path) -> None:  # type: ignore[no-untyped-def]
    # its estimators run in spawned subprocesses
    run_script(
        "bench_isam2.py", "--data sim --steps 30 --repeats 1 --estimators oc,batch", tmp_path
    )
    result = json.loads((tmp_path / "bench.json").read_text())
    assert set(result["estimators"]) == {"oc", "batch"}
    assert result["estimators"]["oc"]["step_median_s"] > 0
    assert (tmp_path / "bench.md").exists() and (tmp_path / "step_time.png").exists()
    check = result["reference_check"]
    assert check["passed"] and check["max_position_change_m"] <= 0.01
    assert "checked against GTSAM" in (tmp_path / "bench.md").read_text()


def test_bench_map_size_reaches_our_windows(bench, capsys) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(SystemExit):
        bench.main(["--data", "sim", "--out", "unused", "--map-size", "-1"])
    assert "map_size must be an integer >= 0" in capsys.readouterr().err
    assert bench.bench_config().map_size == 0 and bench.bench_config(None).map_size is None
    stream = bench.load_stream("sim", STEPS_KEEP)
    plain = bench.run_ours(stream, "oc", bench.bench_config())
    mapped = bench.run_ours(stream, "oc", bench.bench_config(None))
    # the map changes the estimates once a map landmark is seen again (the sim's first lap)
    assert np.isfinite(mapped["latest"]).all()
    assert not np.array_equal(plain["latest"], mapped["latest"])


@pytest.mark.parametrize("engine", ["gtsam_batch_fls", "gtsam_incremental_fls"])
def test_bench_keep_rows_keep_every_landmark(bench, engine: str) -> None:  # type: ignore[no-untyped-def]
    """Without re-stamping, landmarks expire and re-enter as new tracks; with it, none does."""
    stream = bench.load_stream("sim", STEPS_KEEP)
    plain = bench.run_gtsam(stream, engine, WindowConfig())
    kept = bench.run_gtsam(stream, f"{engine}_keep", WindowConfig())
    assert plain["tracks"] > plain["landmarks"]
    assert kept["tracks"] == kept["landmarks"] == plain["landmarks"]
    assert np.isfinite(kept["latest"]).all()


def test_bench_batch_row_is_the_converged_reference(bench) -> None:  # type: ignore[no-untyped-def]
    from swf_gtsam.experiments.reference import batch_reference

    stream = bench.load_stream("sim", 60)
    out = bench._runner("batch")(stream, WindowConfig())
    record, batch = batch_reference(stream, WindowConfig())
    np.testing.assert_array_equal(out["latest"], record.final_poses)
    assert out["_batch"].converged and batch.converged


def test_bench_lockstep_times_our_policies_side_by_side(bench) -> None:  # type: ignore[no-untyped-def]
    out = bench.lockstep_child("sim", 30, 2)
    assert out["error"] is None
    assert set(out["step_times"]) == {"std", "pl", "oc", "inv"}
    assert all(t.shape == (30,) and np.all(t > 0) for t in out["step_times"].values())
    scores = bench.lockstep_scores(out["step_times"])
    rows = dict((label, value) for label, value, _ in bench.lockstep_ratios(scores))
    ratio = scores["oc"]["step_median_s"] / scores["std"]["step_median_s"]
    assert rows["lockstep: oc / std"] == ratio
    inv_ratio = scores["inv"]["step_median_s"] / scores["std"]["step_median_s"]
    assert rows["lockstep: inv / std"] == inv_ratio
    assert set(rows) >= {f"lockstep: {p} last10 / first10" for p in ("std", "pl", "oc")}


def test_bench_replays_reproduce_the_recorded_segments(bench) -> None:  # type: ignore[no-untyped-def]
    """Both segments are replayed from copies of the smoother and end in the recorded state."""
    out = bench.replay_child("sim", 40, 2)
    assert out["error"] is None, out["error"]
    assert set(out["segments"]) == {"std", "pl", "oc", "inv"}
    for seg in out["segments"].values():
        assert seg["first10_median_s"] > 0 and seg["last10_median_s"] > 0
    rows = bench.replay_ratios(out["segments"])
    assert [label for label, _, _ in rows] == [
        f"replay: {p} last10 / first10" for p in ("std", "pl", "oc", "inv")
    ]


def test_bench_replay_detects_a_replay_that_leaves_the_path(bench, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    from swf_gtsam.window.smoother import SlidingWindowSmoother

    plain = SlidingWindowSmoother.__deepcopy__

    def perturbed(self, memo):  # type: ignore[no-untyped-def]
        other = plain(self, memo)
        for key in list(other.state.estimate)[:1]:  # the first copy is of an empty smoother
            other.state.estimate[key] = other.state.estimate[key] + 1e-3
        return other

    monkeypatch.setattr(SlidingWindowSmoother, "__deepcopy__", perturbed)
    out = bench.replay_child("sim", 40, 1)
    assert out["error"] is not None and "left the recorded path" in out["error"]


def test_bench_gtsam_backend_pose3_row_runs(capsys) -> None:  # type: ignore[no-untyped-def]
    """The 3D row: all four engines on the same stream, ours close to BatchFixedLagSmoother."""
    out = load_benchmark("bench_gtsam_backend").pose3_row(12, 3.0)
    for name in ("ours_std", "ours_pl", "gtsam_batch_fls", "gtsam_incremental_fls"):
        assert out[f"{name}_median_ms"] > 0
        assert np.isfinite(out[f"{name}_max_difference"])
    assert out["gtsam_batch_fls_max_difference"] < 1e-12  # against itself
    assert out["ours_pl_max_difference"] < 1e-2
    assert "ours_std_ratio_median" in capsys.readouterr().out


def test_lockstep_bench_replays_ours_and_gtsam_side_by_side(tmp_path) -> None:  # type: ignore[no-untyped-def]
    # the script itself: it records every estimator's run, then replays them in lockstep and
    # raises if a replay does not reproduce its recorded run
    run_script(
        "bench_lockstep.py",
        "--data sim --steps 40 --repeats 2 --ours oc,std --iterations 3",
        tmp_path,
    )
    result = json.loads((tmp_path / "lockstep.json").read_text())
    assert result["window"]["iterations"] == 3  # --iterations reaches our windows' config
    assert set(result["scores"]) == {"oc", "std", "gtsam_incremental_fls", "isam2"}
    assert all(s["median_s"] > 0 for s in result["scores"].values())
    labels = [label for label, _ in result["ratios"]]
    assert "oc / gtsam_incremental_fls" in labels and "std / isam2" in labels
    assert (tmp_path / "lockstep.md").read_text().startswith("# Lockstep: sim (40 steps)")


def test_lockstep_runs_blocks_of_each_estimator_in_alternating_order() -> None:
    bench = load_benchmark("bench_lockstep")
    log: list[tuple[int, str, int]] = []  # (round, estimator, step)
    made = {"a": 0, "b": 0}  # fresh instances made so far: one per round

    def recorded(name: str, n: int):  # type: ignore[no-untyped-def]
        def fresh() -> dict[str, int]:
            made[name] += 1
            return {"round": made[name] - 1}

        steps = [lambda inst, k=k: log.append((inst["round"], name, k)) for k in range(n)]
        return bench.Recorded(name, fresh, steps, lambda inst, k: None)

    def order(block: int) -> list[tuple[int, str, int]]:
        log.clear()
        made.update(a=0, b=0)
        wall, cpu = bench.lockstep([recorded("a", 7), recorded("b", 7)], 2, 3, block)
        assert all(np.isfinite(t).all() and (t >= 0).all() for t in (*wall.values(), *cpu.values()))
        return list(log)

    one = order(1)
    # the warm-up round (3 steps), then two rounds of 7; per step both, order alternating
    assert [(n, k) for _, n, k in one[:6]] == [
        ("a", 0),
        ("b", 0),
        ("b", 1),
        ("a", 1),
        ("a", 2),
        ("b", 2),
    ]
    assert len(one) == 2 * (3 + 7 + 7)
    three = order(3)
    assert len(three) == len(one)
    # round 1 (the first timed one) starts with b (reversed), blocks of 3 steps of each
    timed = [(n, k) for r, n, k in three if r == 1]
    assert timed == [
        ("b", 0),
        ("b", 1),
        ("b", 2),
        ("a", 0),
        ("a", 1),
        ("a", 2),
        ("a", 3),
        ("a", 4),
        ("a", 5),
        ("b", 3),
        ("b", 4),
        ("b", 5),
        ("b", 6),
        ("a", 6),
    ]
    with pytest.raises(ValueError, match="block"):
        bench.lockstep([recorded("a", 2)], 1, 1, 0)


def test_study_profile_times_the_parts_of_a_run_and_restores_them() -> None:
    study = load_benchmark("profile_study")
    from swf_gtsam.window.smoother import SlidingWindowSmoother

    plain_update = SlidingWindowSmoother.update
    parts, total = study.profile(1, 30)
    assert SlidingWindowSmoother.update is plain_update  # the timers are taken off again
    assert set(parts) == {label for label, _, _ in study.PARTS}
    assert parts["  window update"] > 0 and parts["  window covariance (NEES)"] > 0
    assert parts["batch MAP steps"] > 0 and parts["simulation"] > 0
    # the window steps hold the updates and covariances; all parts fit in the run
    assert parts["window steps (all three)"] >= parts["  window update"]
    assert parts["window steps (all three)"] + parts["batch MAP steps"] <= total


def test_before_after_bench_loads_two_checkouts_side_by_side() -> None:
    # the same checkout on both sides: two package objects, the same estimates bit for bit
    root = str(BENCHMARKS.parent)
    done = subprocess.run(
        [sys.executable, str(BENCHMARKS / "bench_before_after.py"), root, root,
         "--steps", "25", "--rounds", "1"],
        capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    out = done.stdout
    assert "sim, oc, 25 steps, 1 rounds per side" in out
    assert "largest estimate difference 0\n" in out


def test_pair_runs_pairs_two_studies_by_seed(tmp_path) -> None:  # type: ignore[no-untyped-def]
    """Runs are paired by seed, not by file order; the interval is the metrics module's."""
    from swf_gtsam.metrics import bootstrap_mean_diff_ci

    pair = load_benchmark("pair_runs")
    rng = np.random.default_rng(3)
    a, b = rng.normal(3.0, 1.0, 6), rng.normal(3.5, 1.0, 6)
    for name, values, order in (("one", a, range(6)), ("two", b, reversed(range(6)))):
        (tmp_path / name / "runs").mkdir(parents=True)
        for file_index, seed in enumerate(order):  # "two" numbers its files backwards
            entry = {f: float(values[seed]) for f in pair.FIELDS}
            run = {"run": file_index, "seed": seed, "estimators": {name: entry, "other": entry}}
            path = tmp_path / name / "runs" / f"run_{file_index:05d}.json"
            path.write_text(json.dumps(run))
    table = pair.paired(tmp_path / "one", "one", tmp_path / "two", "two")
    expected = bootstrap_mean_diff_ci(a, b)
    for field in pair.FIELDS:
        assert table[field]["runs"] == 6
        assert table[field]["mean_diff"] == pytest.approx(float(np.mean(a - b)), abs=1e-15)
        assert (table[field]["lo"], table[field]["hi"]) == (expected.lo, expected.hi)


def test_step_parts_bench_times_the_parts_and_restores_them() -> None:
    parts = load_benchmark("bench_step_parts")
    from swf_gtsam.window import marginalization
    from swf_gtsam.window.smoother import SlidingWindowSmoother

    plain_update, plain_fold = SlidingWindowSmoother.update, marginalization.marginalize
    best, calls, total = parts.measure(1, 30, 1)
    assert SlidingWindowSmoother.update is plain_update  # the timers are taken off again
    assert marginalization.marginalize is plain_fold
    assert set(best) == {label for label, _, _ in parts.PARTS}
    assert calls["window update"] == 3 * 30 and calls["batch MAP steps"] == 30
    assert 0 < best["  fold (marginalize)"] <= best["window update"]
    assert best["window update"] + best["front end (process)"] <= total


def test_study_account_rows_add_up_and_timers_come_off() -> None:
    account = load_benchmark("bench_study_account")
    from swf_gtsam.experiments import montecarlo, runner

    plain_simulate, plain_step = montecarlo.simulate, runner._WindowRun.step
    best, total = account.measure(1, 30, 1)
    assert montecarlo.simulate is plain_simulate and runner._WindowRun.step is plain_step
    top = sum(best.get(label, 0.0) for label, _, _, is_top in account.PARTS if is_top)
    assert 0 < top <= total  # the top-level rows do not overlap
    # the covariance is asked in the window steps and in the final windows' finish
    inside = best["  window update"] + best["  window covariance (runner)"]
    assert inside <= best["window steps (runner, 3 windows)"] + best["window finish"]
    assert best["  batch optimize"] <= best["batch MAP steps"]


def test_record_fingerprints_repeat_exactly(capsys) -> None:  # type: ignore[no-untyped-def]
    fingerprint = load_benchmark("fingerprint_records")
    fingerprint.main(["30", "0", "batch,oc"])
    first = capsys.readouterr().out
    fingerprint.main(["30", "0", "batch,oc"])
    assert capsys.readouterr().out == first
    assert [line.split()[:2] for line in first.splitlines()] == [
        ["0", "batch"],
        ["0", "oc"],
        ["1", "batch"],
        ["1", "oc"],
    ]


def test_lockstep_bench_passes_solver_switches_to_our_windows(tmp_path) -> None:  # type: ignore[no-untyped-def]
    # a switch given on the command line reaches our windows' config and the written record
    switch = "--solver-switch skip_solve_for_odometry"
    run_script(
        "bench_lockstep.py",
        f"--data sim --steps 20 --repeats 1 --ours oc --peers , {switch}",
        tmp_path,
    )
    result = json.loads((tmp_path / "lockstep.json").read_text())
    assert result["window"]["solver_switches"] == ["skip_solve_for_odometry"]
    assert set(result["scores"]) == {"oc"}


@pytest.mark.parametrize("name", sorted(p.stem for p in BENCHMARKS.glob("*.py")))
def test_every_benchmark_script_loads(name: str) -> None:
    # no test runs most of the scripts: their imports must still resolve after the package
    # moves a name (check_reference.py imported apply_odometry from a module that no longer
    # had it, and failed at start)
    module = load_benchmark(name)
    assert module.__doc__
