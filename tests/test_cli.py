"""The command line: every user mistake fails in one line before any computation; help, version."""

from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import gtsam
import numpy as np
import pytest

import swf_gtsam
from swf_gtsam.cli import build_parser, main
from swf_gtsam.datasets import UTIAS_SLICE, resolve_utias_path
from swf_gtsam.errors import DataFormatError, OutputError
from swf_gtsam.experiments import long_runs, montecarlo, real_data
from swf_gtsam.experiments.files import json_safe, prepare_output_dir, write_json
from swf_gtsam.experiments.parallel import map_unordered, tick
from swf_gtsam.keys import format_key, format_keys
from swf_gtsam.window.smoother import UpdateResult


@pytest.fixture
def no_compute(monkeypatch: pytest.MonkeyPatch) -> None:
    """Any study that starts computing fails the test: the checks must come first."""

    def forbidden(*args: object, **kwargs: object) -> None:
        raise AssertionError("the command computed before checking its inputs")

    monkeypatch.setattr(montecarlo, "run_monte_carlo", forbidden)
    monkeypatch.setattr(real_data, "run_dataset_with_records", forbidden)
    monkeypatch.setattr(long_runs, "warm_up", forbidden)
    monkeypatch.setattr(long_runs, "map_unordered", forbidden)


def _one_line_error(capsys: pytest.CaptureFixture[str], name: str, *parts: str) -> str:
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1, captured.err
    assert lines[0].startswith(f"swf-gtsam: error: {name}: "), lines[0]
    assert "Traceback" not in captured.err
    for part in parts:
        assert part in lines[0]
    return lines[0]


@pytest.mark.parametrize(
    "command",
    [
        ["simulate"],
        ["dataset", "utias"],
        ["dataset", "victoria-park"],
        ["longrun", "--runs", "1"],
    ],
)
def test_out_naming_an_existing_file_fails_first(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_compute: None, command: list[str]
) -> None:
    existing = tmp_path / "results.json"
    existing.write_text("{}")
    assert main([*command, "--out", str(existing), "--quiet"]) == 1
    _one_line_error(capsys, "OutputError", str(existing), "existing file")
    assert existing.read_text() == "{}"
    # a directory below a file cannot be created either
    assert main([*command, "--out", str(existing / "sub"), "--quiet"]) == 1
    _one_line_error(capsys, "OutputError", "is a file")


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only directories")
def test_unwritable_out_fails_first(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_compute: None
) -> None:
    locked = tmp_path / "locked"
    locked.mkdir()
    locked.chmod(0o500)
    try:
        assert main(["simulate", "--out", str(locked), "--quiet"]) == 1
        _one_line_error(capsys, "OutputError", "not writable")
    finally:
        locked.chmod(0o700)


def test_uncreatable_out_fails_first(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_compute: None
) -> None:
    if not Path("/proc/self").is_dir():
        pytest.skip("needs /proc")
    assert main(["simulate", "--out", "/proc/self/swf_gtsam_out", "--quiet"]) == 1
    _one_line_error(capsys, "OutputError", "cannot create")


@pytest.mark.parametrize("name", ["utias", "victoria-park"])
def test_wrong_data_file_fails_first(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_compute: None, name: str
) -> None:
    out = tmp_path / "out"
    assert main(["dataset", name, "--data-file", str(tmp_path), "--out", str(out)]) == 1
    _one_line_error(capsys, "DataFormatError", str(tmp_path), "is a directory")
    missing = tmp_path / "missing.dat"
    assert main(["dataset", name, "--data-file", str(missing), "--out", str(out)]) == 1
    line = _one_line_error(capsys, "DataFormatError", "missing.dat", "not found")
    if name == "utias":
        assert "Lost in the Woods" in line  # where the data comes from


def test_bad_numbers_fail_in_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], no_compute: None
) -> None:
    assert main(["simulate", "--jobs", "0", "--out", str(tmp_path)]) == 1
    _one_line_error(capsys, "ConfigurationError", "--jobs")
    assert main(["simulate", "--estimators", "batch,ekf", "--out", str(tmp_path)]) == 1
    _one_line_error(capsys, "ConfigurationError", "ekf")


def test_utias_without_a_file_uses_the_shipped_slice(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("SWF_GTSAM_UTIAS", raising=False)
    monkeypatch.chdir(tmp_path)  # no ../shared, no ./data here
    assert resolve_utias_path() == UTIAS_SLICE
    assert UTIAS_SLICE.is_file() and UTIAS_SLICE.is_relative_to(Path(swf_gtsam.__file__).parent)
    (tmp_path / "dataset2.mat").write_bytes(b"")
    assert resolve_utias_path() == (tmp_path / "dataset2.mat").resolve()
    monkeypatch.setenv("SWF_GTSAM_UTIAS", str(tmp_path / "nowhere.mat"))
    with pytest.raises(DataFormatError, match="SWF_GTSAM_UTIAS.*nowhere.mat.*Lost in the Woods"):
        resolve_utias_path()


def _options(parser: argparse.ArgumentParser) -> list[tuple[str, argparse.Action]]:
    out = []
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for name, sub in action.choices.items():
                out.extend((f"{name} {n}", a) for n, a in _options(sub))
        elif not isinstance(action, argparse._HelpAction):
            out.append((action.dest, action))
    return out


def test_every_option_has_help_and_help_shows_defaults(
    capsys: pytest.CaptureFixture[str],
) -> None:
    options = _options(build_parser())
    assert len(options) > 25
    for name, action in options:
        assert action.help and len(action.help) > 8, name
    for command in ("simulate", "dataset", "longrun"):
        with pytest.raises(SystemExit) as exit_info:
            main([command, "--help"])
        assert exit_info.value.code == 0
        text = " ".join(capsys.readouterr().out.split())
        n_options = sum(1 for name, _ in options if name.startswith(f"{command} "))
        assert text.count("(default: ") >= n_options - 1, text  # all but the positional
        assert "``" not in text


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["--version"])
    assert exit_info.value.code == 0
    assert capsys.readouterr().out.strip() == f"swf-gtsam {swf_gtsam.__version__}"


# ------------------------------------------------------------- the one JSON writer


def test_write_json_turns_nan_and_numpy_into_plain_json(tmp_path: Path) -> None:
    data = {
        "a": np.float64(1.5),
        "b": [float("nan"), np.inf, 2.0],
        "c": np.array([[1.0, np.nan]]),
        "d": (np.int64(3), True, None),
        4: "key becomes a string",
    }
    path = write_json(data, tmp_path / "x.json")
    assert json.loads(path.read_text()) == {
        "a": 1.5,
        "b": [None, None, 2.0],
        "c": [[1.0, None]],
        "d": [3, True, None],
        "4": "key becomes a string",
    }
    assert not list(tmp_path.glob("*.tmp"))
    assert json_safe([np.float32(0.5)]) == [0.5]
    assert isinstance(json_safe(np.int32(7)), int)
    assert json_safe(float("-inf")) is None


def test_prepare_output_dir_creates_and_refuses_directories_as_files(tmp_path: Path) -> None:
    out = prepare_output_dir(tmp_path / "a" / "b", ("results.json",))
    assert out.is_dir()
    (out / "results.json").mkdir()
    with pytest.raises(OutputError, match="results.json is a directory"):
        prepare_output_dir(out, ("results.json",))


# ------------------------------------------------------------- progress from workers


def _ticking(n: int) -> int:
    for _ in range(n):
        tick(1)
    return n


@pytest.mark.parametrize("jobs", [1, 2])
def test_map_unordered_reports_every_tick(jobs: int) -> None:
    seen: list[int] = []
    results = sorted(map_unordered(_ticking, [3, 5, 7], jobs, progress=seen.append))
    assert results == [3, 5, 7]
    assert sum(seen) == 15
    assert tick(1) is None  # outside map_unordered: a no-op


# ------------------------------------------------------------- GTSAM-style keys


def test_keys_print_the_gtsam_way() -> None:
    x0, l12 = gtsam.symbol("x", 0), gtsam.symbol("l", 12)
    assert format_key(x0) == "x0" and format_key(l12) == "l12" and format_key(7) == "7"
    assert format_keys([x0, l12]) == "(x0, l12)"
    text = repr(
        UpdateResult(iterations=2, error=0.5, marginalized_keys=(x0,), held_out_keys=(l12,))
    )
    assert "marginalized_keys=(x0)" in text and "held_out_keys=(l12)" in text
    assert str(x0) not in text
    assert str(UpdateResult()) == repr(UpdateResult())


# ------------------------------------------------------------- dataset window options


@pytest.mark.parametrize(
    ("name", "options", "poses", "landmarks"),
    [
        ("utias", [], 20, None),
        ("utias", ["--window-landmarks", "8"], 20, 8),
        ("victoria-park", [], 20, 10),
        ("victoria-park", ["--window-landmarks", "none", "--window-poses", "12"], 12, None),
    ],
)
def test_dataset_window_options_reach_the_run(
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    name: str,
    options: list[str],
    poses: int,
    landmarks: int | None,
) -> None:
    seen = {}

    def capture(*args: object, window: object = None, **kwargs: object) -> None:
        seen["window"] = window
        raise SystemExit(7)

    monkeypatch.setattr(real_data, "run_dataset_with_records", capture)
    data = ["--data-file", str(UTIAS_SLICE)] if name == "utias" else []
    with pytest.raises(SystemExit) as exit_info:
        main(["dataset", name, *data, *options, "--out", str(tmp_path / "o")])
    assert exit_info.value.code == 7
    window = seen["window"]
    assert window.max_poses == poses  # type: ignore[attr-defined]
    assert window.max_landmarks == landmarks  # type: ignore[attr-defined]
    assert window.map_size is None  # type: ignore[attr-defined]  # the dataset default: all


@pytest.mark.parametrize("bad", ["0", "-3", "ten"])
def test_dataset_window_landmarks_rejects_bad_counts(
    capsys: pytest.CaptureFixture[str], no_compute: None, bad: str
) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["dataset", "victoria-park", "--window-landmarks", bad])
    assert exit_info.value.code == 2
    assert repr(bad) in capsys.readouterr().err


def _blas_threads(_: object = None) -> list[int]:
    """The thread count of every BLAS library loaded in this process."""
    from threadpoolctl import threadpool_info

    return [int(i["num_threads"]) for i in threadpool_info() if i["user_api"] == "blas"]


def test_runs_in_this_process_use_one_blas_thread() -> None:
    """``jobs == 1`` runs in this process under one BLAS thread, as a worker does (with two,
    OpenBLAS splits some sums differently and `inv` with the map moves in its last bits), and
    the caller's thread count is back afterwards."""
    from threadpoolctl import threadpool_limits

    with threadpool_limits(limits=2, user_api="blas"):
        assert _blas_threads() and set(_blas_threads()) == {2}
        inside = list(map_unordered(_blas_threads, [0, 1], 1))
        assert all(set(x) == {1} for x in inside)
        assert set(_blas_threads()) == {2}


def test_every_command_runs_with_one_blas_thread(monkeypatch: pytest.MonkeyPatch) -> None:
    from threadpoolctl import threadpool_limits

    import swf_gtsam.cli as cli

    seen: list[list[int]] = []

    def record(args: argparse.Namespace) -> int:
        seen.append(_blas_threads())
        return 0

    for name in ("_simulate", "_dataset", "_longrun"):
        monkeypatch.setattr(cli, name, record)
    with threadpool_limits(limits=2, user_api="blas"):
        assert main(["simulate", "--runs", "1"]) == 0
        assert main(["longrun", "--runs", "1", "--out", "unused"]) == 0
        assert set(_blas_threads()) == {2}
    assert len(seen) == 2 and all(set(x) == {1} for x in seen)
