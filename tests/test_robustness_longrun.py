"""The long-run command: one JSON per run, resumable, refuses a changed configuration."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from swf_gtsam.cli import main
from swf_gtsam.errors import ConfigurationError
from swf_gtsam.experiments.long_runs import run_many
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.simulation import SimulationConfig

TINY = SimulationConfig(n_steps=12)


def test_run_many_writes_one_file_per_run_and_resumes(tmp_path: Path) -> None:
    out = tmp_path / "lr"
    first = run_many(2, 7, out, ("oc",), simulation=TINY)
    assert first["runs_done"] == 2 and first["this_call"]["runs"] == 2
    assert sorted(p.name for p in out.glob("run_*.json")) == ["run_00000.json", "run_00001.json"]
    run0 = json.loads((out / "run_00000.json").read_text())
    assert run0["seed"] == 7 and run0["policies"]["oc"]["status"] == "ok"
    stamp = (out / "run_00000.json").stat().st_mtime_ns
    (out / "run_00001.json").write_text("{ damaged")  # an interrupted write is redone
    again = run_many(3, 7, out, ("oc",), simulation=TINY)
    assert again["this_call"] == again["this_call"] | {"runs": 2, "skipped": 1}
    assert (out / "run_00000.json").stat().st_mtime_ns == stamp
    assert again["runs_done"] == 3
    oc = again["policies"]["oc"]
    assert oc["runs"] == 3 and oc["failures"] == 0 and oc["failures_by_type"] == {}
    assert json.loads((out / "summary.json").read_text())["runs_done"] == 3
    with pytest.raises(ConfigurationError, match="another configuration"):
        run_many(3, 8, out, ("oc",), simulation=TINY)


def test_run_many_start_splits_a_study(tmp_path: Path) -> None:
    """Two calls with disjoint ranges fill one directory; the summary counts them all."""
    out = tmp_path / "split"
    late = run_many(3, 7, out, ("oc",), simulation=TINY, start=2)
    assert sorted(p.name for p in out.glob("run_*.json")) == ["run_00002.json"]
    assert late["this_call"] == late["this_call"] | {"runs": 1, "skipped": 0}
    assert late["runs_done"] == 1
    early = run_many(2, 7, out, ("oc",), simulation=TINY)
    assert early["this_call"]["runs"] == 2
    assert run_many(3, 7, out, ("oc",), simulation=TINY)["this_call"]["runs"] == 0
    assert json.loads((out / "run_00002.json").read_text())["seed"] == 9
    for bad in (-1, 3, 1.5, "1", None, True):
        with pytest.raises(ConfigurationError, match="start"):
            run_many(3, 7, out, ("oc",), simulation=TINY, start=bad)  # type: ignore[arg-type]
    for bad in (0, 4, 1.5, "2"):
        with pytest.raises(ConfigurationError, match="stop"):
            run_many(3, 7, out, ("oc",), simulation=TINY, stop=bad)  # type: ignore[arg-type]


def test_run_many_stop_bounds_a_process(tmp_path: Path) -> None:
    """``stop`` ends a process' range; the summary still counts the whole study."""
    out = tmp_path / "halves"
    first = run_many(4, 7, out, ("oc",), simulation=TINY, stop=2)
    assert sorted(p.name for p in out.glob("run_*.json")) == ["run_00000.json", "run_00001.json"]
    assert first["this_call"]["runs"] == 2 and first["runs_requested"] == 4
    second = run_many(4, 7, out, ("oc",), simulation=TINY, start=2)
    assert second["this_call"]["runs"] == 2 and second["runs_done"] == 4
    assert not list(out.glob("*.tmp"))


def test_longrun_cli(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli"
    code = main(
        [
            "longrun",
            "--runs",
            "1",
            "--steps",
            "10",
            "--jobs",
            "1",
            "--out",
            str(out),
            "--policies",
            "std",
            "--quiet",
        ]
    )
    assert code == 0
    assert "std: 1 runs, 0 failures" in capsys.readouterr().out
    config = json.loads((out / "config.json").read_text())
    assert config["window"]["solver"] == WindowConfig().solver
    # the other solver is another study: refused in the same directory, fine in a new one
    other = "lm" if WindowConfig().solver == "gn" else "gn"
    args = ["longrun", "--runs", "1", "--steps", "10", "--jobs", "1", "--policies", "std"]
    assert main([*args, "--solver", other, "--out", str(out), "--quiet"]) == 1
    assert main([*args, "--solver", other, "--out", str(tmp_path / "other"), "--quiet"]) == 0
    assert json.loads((tmp_path / "other" / "config.json").read_text())["window"]["solver"] == other
    assert main(["longrun", "--runs", "1", "--policies", "fej", "--out", str(out)]) == 1
