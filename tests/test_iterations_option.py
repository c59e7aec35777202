"""The windows' solver iteration cap as a user option (``--iterations``, issue 22).

``WindowConfig.iterations`` is the windows' ``max_iterations``: with ``N`` an update builds the
window's linear system (linearizes) at most ``N`` times, once before the first step and once
after each accepted step but the last. The command line's ``--iterations`` of ``simulate``,
``dataset`` and ``longrun`` sets it (default 10, the study's); results.json records it as
``window.iterations``, as it always has.
"""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from _streams import small_stream

from swf_gtsam.cli import build_parser, main
from swf_gtsam.errors import ConfigurationError
from swf_gtsam.experiments import long_runs, real_data
from swf_gtsam.experiments.runner import WindowConfig, run_smoother
from swf_gtsam.window import SlidingWindowSmoother, solver

COMMANDS = (["simulate"], ["dataset", "victoria-park"], ["longrun"])


# --------------------------------------------------------------------------- the option


@pytest.mark.parametrize("command", COMMANDS)
def test_option_parses_and_defaults_to_the_window_config(command: list[str]) -> None:
    parser = build_parser()
    assert parser.parse_args(command).iterations == WindowConfig().iterations == 10
    assert parser.parse_args([*command, "--iterations", "1"]).iterations == 1
    assert parser.parse_args([*command, "--iterations", "2"]).iterations == 2


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("bad", ["0", "-1", "1.5", "ten", ""])
def test_bad_values_are_an_argparse_error(
    capsys: pytest.CaptureFixture[str], command: list[str], bad: str
) -> None:
    with pytest.raises(SystemExit) as exit_info:
        build_parser().parse_args([*command, "--iterations", bad])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "--iterations" in err and repr(bad) in err


@pytest.mark.parametrize("bad", [0, -2, 1.0, 2.5, True, "3", None])
def test_window_config_rejects_bad_iterations(bad: Any) -> None:
    with pytest.raises(ConfigurationError, match="iterations"):
        WindowConfig(iterations=bad)


def test_window_config_keeps_the_cap_as_a_plain_int() -> None:
    cfg = WindowConfig(iterations=np.int64(3))  # type: ignore[arg-type]
    assert type(cfg.iterations) is int and cfg.iterations == 3
    assert cfg.smoother_config("oc").max_iterations == 3
    assert WindowConfig().as_dict()["iterations"] == 10


@pytest.mark.parametrize("iterations", [None, 1])
def test_dataset_option_reaches_the_window(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, iterations: int | None
) -> None:
    seen = {}

    def capture(*args: object, window: Any = None, **kwargs: object) -> None:
        seen["window"] = window
        raise SystemExit(7)

    monkeypatch.setattr(real_data, "run_dataset_with_records", capture)
    extra = [] if iterations is None else ["--iterations", str(iterations)]
    with pytest.raises(SystemExit) as exit_info:
        main(["dataset", "victoria-park", *extra, "--out", str(tmp_path / "o")])
    assert exit_info.value.code == 7
    window = seen["window"]
    assert window.iterations == (10 if iterations is None else iterations)
    # only the cap differs from the data set's default window (map kept: the default)
    expected = dataclasses.replace(
        real_data.default_window("victoria-park"), map_size=None, iterations=window.iterations
    )
    assert window == expected


@pytest.mark.parametrize("iterations", [None, 2])
def test_longrun_option_reaches_the_window(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, iterations: int | None
) -> None:
    seen = {}

    def capture(*args: object, window: Any = None, **kwargs: object) -> None:
        seen["window"] = window
        raise SystemExit(7)

    monkeypatch.setattr(long_runs, "run_many", capture)
    extra = [] if iterations is None else ["--iterations", str(iterations)]
    with pytest.raises(SystemExit) as exit_info:
        main(["longrun", "--runs", "1", *extra, "--out", str(tmp_path / "o")])
    assert exit_info.value.code == 7
    assert seen["window"] == WindowConfig(iterations=10 if iterations is None else iterations)


def _simulate(out: Path, *extra: str) -> dict[str, Any]:
    code = main(
        ["simulate", "--runs", "1", "--steps", "60", "--jobs", "1", "--quiet",
         "--estimators", "std,oc", *extra, "--out", str(out)]
    )  # fmt: skip
    assert code == 0
    return json.loads((out / "results.json").read_text())


def test_simulate_records_the_cap_and_it_moves_the_results(tmp_path: Path) -> None:
    default = _simulate(tmp_path / "default")
    capped = _simulate(tmp_path / "one", "--iterations", "1")
    assert default["config"]["window"]["iterations"] == 10
    assert capped["config"]["window"]["iterations"] == 1
    # the rest of the configuration is the default's
    window = dict(capped["config"]["window"], iterations=10)
    assert window == default["config"]["window"]
    run_d = json.loads((tmp_path / "default" / "runs" / "run_00000.json").read_text())
    run_1 = json.loads((tmp_path / "one" / "runs" / "run_00000.json").read_text())
    for name in ("std", "oc"):
        assert (
            run_d["estimators"][name]["pose_nees_mean"]
            != run_1["estimators"][name]["pose_nees_mean"]
        )


# --------------------------------------------------------------------------- the smoother


@pytest.fixture
def counted(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[tuple[int, Any]]]:
    """Per update: (linear systems built, the update's result)."""
    calls = [0]
    real_system = solver.window_system
    real_update = SlidingWindowSmoother.update

    def system(*args: Any, **kwargs: Any) -> Any:
        calls[0] += 1
        return real_system(*args, **kwargs)

    log: list[tuple[int, Any]] = []

    def update(self: SlidingWindowSmoother, *args: Any, **kwargs: Any) -> Any:
        before = calls[0]
        result = real_update(self, *args, **kwargs)
        log.append((calls[0] - before, result))
        return result

    monkeypatch.setattr(solver, "window_system", system)
    monkeypatch.setattr(SlidingWindowSmoother, "update", update)
    yield log


@pytest.mark.parametrize("policy", ["std", "oc"])
def test_one_iteration_linearizes_at_most_once_per_update(
    counted: list[tuple[int, Any]], policy: str
) -> None:
    stream = small_stream(80, seed=3)
    default = run_smoother(stream, policy, WindowConfig())
    default_log = list(counted)
    counted.clear()
    capped = run_smoother(stream, policy, WindowConfig(iterations=1))
    assert len(counted) == len(default_log) == len(stream)
    systems = [n for n, _ in counted]
    assert max(systems) == 1 and sum(systems) >= len(stream) - 1  # one per solved update
    assert all(r.iterations <= 1 for _, r in counted)
    # the default re-linearizes after accepted steps; the cap is what stops it here
    assert max(n for n, _ in default_log) > 1
    assert max(r.iterations for _, r in default_log) > 1
    # an update stopped at the cap after a step that still moved the error is unconverged
    assert any(not r.converged for _, r in counted)
    assert not np.array_equal(default.pose_estimates, capped.pose_estimates)


def test_two_iterations_linearize_at_most_twice(counted: list[tuple[int, Any]]) -> None:
    run_smoother(small_stream(80, seed=3), "oc", WindowConfig(iterations=2))
    assert max(n for n, _ in counted) == 2
    assert all(r.iterations <= 2 for _, r in counted)


def test_capped_runner_skips_only_after_a_converged_solve(
    counted: list[tuple[int, Any]],
) -> None:
    """The odometry shortcut's precondition holds with the cap: an update whose solve is
    skipped follows one that converged (or was itself skipped), and some odometry steps are
    solved because the solve before them stopped at the cap unconverged."""
    full = small_stream(120, seed=1)
    # two steps in three without observations: they bring one odometry factor and their pose
    steps = tuple(
        s if s.index % 3 == 0 else dataclasses.replace(s, observations=()) for s in full.steps
    )
    stream = dataclasses.replace(full, steps=steps)
    run_smoother(
        stream,
        "oc",
        WindowConfig(iterations=1, solver_switches=("skip_solve_for_odometry",)),
    )
    results = [r for _, r in counted]
    assert any(r.solve_skipped for r in results)
    for k in range(1, len(results)):
        if results[k].solve_skipped:
            assert results[k - 1].converged, k
            assert counted[k][0] == 0, k  # a skipped solve builds no system
    only_odometry = [not step.observations for step in stream.steps]
    refused = [
        k for k in range(1, len(results))
        if only_odometry[k] and not results[k - 1].converged and not results[k].solve_skipped
    ]  # fmt: skip
    assert refused
