"""``benchmarks/bench_lm_switches.py`` and ``benchmarks/lm_trials.py`` run on the package."""

from __future__ import annotations

import re

import pytest
from _benchmarks import load_benchmark


def test_switch_bench_replays_every_variant() -> None:
    bench = load_benchmark("bench_lm_switches")
    result = bench.measure("sim", "oc", 40, 1)
    rows = result["variants"]
    assert list(rows) == [name for name, _ in bench.VARIANTS]
    off, skip = rows["off (default)"], rows["skip_solve_for_odometry"]
    assert off["skipped"] == 0 and off["stopped_by_rule"] == 0
    # the simulation's first steps see no landmark: odometry-only, each skipped
    assert result["odometry_only_steps"] > 0
    assert skip["skipped"] == result["odometry_only_steps"]
    assert skip["solves_per_odometry_step"] == 0.0 and off["solves_per_odometry_step"] > 0
    assert rows["stop_on_predicted_decrease"]["stopped_by_rule"] > 0
    assert "| off (default) |" in bench.markdown(result)


def test_lm_trials_counts_trials_and_skips(capsys: pytest.CaptureFixture[str]) -> None:
    trials = load_benchmark("lm_trials")
    assert (
        trials.main(["--data", "sim", "--steps", "40", "--option", "skip_solve_for_odometry"]) == 0
    )
    out = capsys.readouterr().out
    assert "options none" in out and "solves skipped 0;" in out
    assert "'skip_solve_for_odometry': True" in out
    skipped = re.findall(r"solves skipped (\d+);", out)
    assert len(skipped) == 2 and skipped[0] == "0" and int(skipped[1]) > 0
