"""``benchmarks/bench_lm_switches.py`` and ``benchmarks/lm_trials.py`` run on the package."""

from __future__ import annotations

import importlib.util
import pathlib
import re
import sys
from typing import Any

import pytest

BENCHMARKS = pathlib.Path(__file__).resolve().parents[1] / "benchmarks"


def _load(name: str) -> Any:
    if str(BENCHMARKS) not in sys.path:
        sys.path.insert(0, str(BENCHMARKS))  # the scripts import profile_update
    spec = importlib.util.spec_from_file_location(f"bench_{name}", BENCHMARKS / f"{name}.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def test_switch_bench_replays_every_variant() -> None:
    bench = _load("bench_lm_switches")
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
    trials = _load("lm_trials")
    assert trials.main(["--data", "sim", "--steps", "40", "--option",
                        "skip_solve_for_odometry"]) == 0
    out = capsys.readouterr().out
    assert "options none" in out and "solves skipped 0;" in out
    assert "'skip_solve_for_odometry': True" in out
    skipped = re.findall(r"solves skipped (\d+);", out)
    assert len(skipped) == 2 and skipped[0] == "0" and int(skipped[1]) > 0
