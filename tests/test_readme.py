"""The README's examples run as written, and its command lines parse."""

from __future__ import annotations

import contextlib
import io
import re
import shlex
from pathlib import Path
from typing import Any

import pytest

from swf_gtsam.cli import build_parser

README = Path(__file__).resolve().parents[1] / "README.md"


def _python_blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_smoother_example_runs_as_written(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    blocks = _python_blocks()
    example = next(b for b in blocks if "SlidingWindowSmoother(max_poses=5" in b)
    checkpoint = next(b for b in blocks if "smoother.save" in b)
    assert blocks.index(example) < blocks.index(checkpoint)
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(example, "README.md (smoother example)", "exec"), namespace)
        exec(compile(checkpoint, "README.md (checkpoint example)", "exec"), namespace)
    text = out.getvalue()
    assert "marginalized_keys=(x6)" in text  # as the README says it prints
    assert "nonlinear_variables=9" in text
    assert (tmp_path / "window.npz").is_file()
    smoother = namespace["smoother"]
    pose = smoother.calculateEstimatePose2(namespace["X"](11))  # type: ignore[attr-defined,operator]
    truth = namespace["truth"]
    assert pose.equals(truth, 1e-6)  # noiseless measurements: the estimate is the truth


def test_map_example_runs_as_written() -> None:
    (example,) = [b for b in _python_blocks() if "map_size=None" in b]
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(example, "README.md (map example)", "exec"), {})
    assert out.getvalue() == "None []\n"


def _command_lines() -> list[str]:
    text = README.read_text()
    lines = []
    for block in re.findall(r"```bash\n(.*?)```", text, flags=re.S):
        for line in block.splitlines():
            for part in line.split("&&"):
                part = part.split("#")[0].strip()
                if "swf-gtsam " in part:
                    lines.append(part[part.index("swf-gtsam ") :])
    lines += re.findall(r"`(swf-gtsam [^`]*)`", text)
    return lines


def test_readme_command_lines_parse() -> None:
    parser = build_parser()
    lines = [line for line in _command_lines() if "COMMAND" not in line and "--help" not in line]
    assert len(lines) >= 8
    for line in lines:
        words = shlex.split(re.sub(r"\[[^\]]*\]", "", line))[1:]  # optional parts dropped
        if words == ["--version"]:
            continue
        parser.parse_args(words)  # raises SystemExit on an option that does not exist


def _run_example(marker: str, what: str) -> tuple[dict[str, Any], str]:
    """Run the one README block containing ``marker``; its namespace and printed text."""
    (example,) = [b for b in _python_blocks() if marker in b]
    namespace: dict[str, Any] = {}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(example, f"README.md ({what})", "exec"), namespace)
    return namespace, out.getvalue()


def test_custom_factor_example_runs_as_written() -> None:
    namespace, printed = _run_example("gtsam.CustomFactor(gps_noise", "custom factor example")
    assert printed == "True\n"
    assert namespace["smoother"].is_marginalized(namespace["X"](0))


def test_pose3_example_runs_as_written() -> None:
    """The Pose3 example, and GTSAM's smoother swapped in as the README says, agree."""
    namespace, printed = _run_example("pose3example.txt", "Pose3 example")
    assert printed == "True True\n"
    ours = namespace["ours"]
    assert 0 not in ours.keys() and 4 in ours.keys()
