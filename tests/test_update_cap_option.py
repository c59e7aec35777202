"""The per-update correction cap ``max_update_step`` (issue 19, ``--max-update-step``).

``SmootherConfig.max_update_step``: no position of the solve moves more than the cap (m), no
heading more than it (rad), over one update's iterations, measured as the additive change from
where the update started; a trial step that would pass it is scaled down as a whole and, once
accepted, ends the update unconverged (``stop_rule == "max_update_step"``). Off by default;
``WindowConfig.max_update_step`` and the command line's ``--max-update-step`` of ``simulate``,
``dataset`` and ``longrun`` set it; results.json records it only when set.
"""

from __future__ import annotations

import dataclasses
import json
import math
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
from swf_gtsam.window.config import INV_MAX_UPDATE_STEP, SmootherConfig

COMMANDS = (["simulate"], ["dataset", "victoria-park"], ["longrun"])
BAD = [0, 0.0, -0.5, -math.inf, math.nan, True, "0.5"]
#: no cap for any policy (the baseline of the tests of the cap itself: inv has one by default)
NO_CAP = math.inf

# --------------------------------------------------------------------------- the option


@pytest.mark.parametrize("bad", BAD)
def test_configs_reject_bad_caps(bad: Any) -> None:
    with pytest.raises(ConfigurationError, match="max_update_step"):
        SmootherConfig(max_poses=5, max_update_step=bad)
    with pytest.raises(ConfigurationError, match="max_update_step"):
        WindowConfig(max_update_step=bad)


def test_configs_keep_the_cap_as_a_float_and_write_it_only_when_set() -> None:
    cfg = WindowConfig(max_update_step=np.int64(2))  # type: ignore[arg-type]
    assert type(cfg.max_update_step) is float and cfg.max_update_step == 2.0
    smoother = cfg.smoother_config("inv")
    assert type(smoother.max_update_step) is float and smoother.max_update_step == 2.0
    assert WindowConfig().smoother_config("inv").max_update_step is None
    # results.json and checkpoint headers without the cap are as before it existed
    assert "max_update_step" not in WindowConfig().as_dict()
    assert cfg.as_dict()["max_update_step"] == 2.0
    plain = WindowConfig().smoother_config("oc")
    assert "max_update_step" not in plain.to_dict()
    assert SmootherConfig.from_dict(plain.to_dict()) == plain
    assert smoother.to_dict()["max_update_step"] == 2.0
    assert SmootherConfig.from_dict(smoother.to_dict()) == smoother


@pytest.mark.parametrize("command", COMMANDS)
def test_option_parses_and_defaults_to_none(command: list[str]) -> None:
    parser = build_parser()
    assert parser.parse_args(command).max_update_step is None
    assert parser.parse_args([*command, "--max-update-step", "0.25"]).max_update_step == 0.25
    assert parser.parse_args([*command, "--max-update-step", "inf"]).max_update_step == math.inf


@pytest.mark.parametrize("command", COMMANDS)
@pytest.mark.parametrize("bad", ["0", "-1", "0.0", "nan", "half", ""])
def test_bad_values_are_an_argparse_error(
    capsys: pytest.CaptureFixture[str], command: list[str], bad: str
) -> None:
    with pytest.raises(SystemExit) as exit_info:
        build_parser().parse_args([*command, "--max-update-step", bad])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert "--max-update-step" in err and repr(bad) in err


@pytest.mark.parametrize("cap", [None, 0.3])
def test_dataset_option_reaches_the_window(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, cap: float | None
) -> None:
    seen = {}

    def capture(*args: object, window: Any = None, **kwargs: object) -> None:
        seen["window"] = window
        raise SystemExit(7)

    monkeypatch.setattr(real_data, "run_dataset_with_records", capture)
    extra = [] if cap is None else ["--max-update-step", str(cap)]
    with pytest.raises(SystemExit) as exit_info:
        main(["dataset", "victoria-park", *extra, "--out", str(tmp_path / "o")])
    assert exit_info.value.code == 7
    expected = dataclasses.replace(
        real_data.default_window("victoria-park"), map_size=None, max_update_step=cap
    )
    assert seen["window"] == expected


@pytest.mark.parametrize("cap", [None, 0.3])
def test_longrun_option_reaches_the_window(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, cap: float | None
) -> None:
    seen = {}

    def capture(*args: object, window: Any = None, **kwargs: object) -> None:
        seen["window"] = window
        raise SystemExit(7)

    monkeypatch.setattr(long_runs, "run_many", capture)
    extra = [] if cap is None else ["--max-update-step", str(cap)]
    with pytest.raises(SystemExit) as exit_info:
        main(["longrun", "--runs", "1", *extra, "--out", str(tmp_path / "o")])
    assert exit_info.value.code == 7
    assert seen["window"] == WindowConfig(max_update_step=cap)


def _simulate(out: Path, *extra: str) -> dict[str, Any]:
    code = main(
        ["simulate", "--runs", "1", "--steps", "60", "--jobs", "1", "--quiet",
         "--estimators", "oc,inv", *extra, "--out", str(out)]
    )  # fmt: skip
    assert code == 0
    return json.loads((out / "results.json").read_text())


def test_simulate_records_the_cap_and_it_moves_the_results(tmp_path: Path) -> None:
    default = _simulate(tmp_path / "default")
    capped = _simulate(tmp_path / "capped", "--max-update-step", "0.02")
    assert "max_update_step" not in default["config"]["window"]
    assert capped["config"]["window"]["max_update_step"] == 0.02
    window = dict(capped["config"]["window"])
    del window["max_update_step"]
    assert window == default["config"]["window"]
    run_d = json.loads((tmp_path / "default" / "runs" / "run_00000.json").read_text())
    run_c = json.loads((tmp_path / "capped" / "runs" / "run_00000.json").read_text())
    for name in ("oc", "inv"):
        assert (
            run_d["estimators"][name]["pose_nees_mean"]
            != run_c["estimators"][name]["pose_nees_mean"]
        )


# --------------------------------------------------------------------------- the smoother


@pytest.fixture
def solves(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[tuple[float, Any]]]:
    """Per solve: (largest change of a solve state over it, the solve's result).

    The change is read from the estimates before and after ``optimize`` (positions in m,
    headings wrapped, in rad), independently of the solver's own measure.
    """
    real = solver.optimize
    log: list[tuple[float, Any]] = []

    def optimize(config: Any, policy: Any, st: Any, *args: Any, **kwargs: Any) -> Any:
        keys = st.solve_layout().keys
        before = {k: st.estimate[k].copy() for k in keys}
        result, solved = real(config, policy, st, *args, **kwargs)
        worst = 0.0
        for k in keys:
            d = st.estimate[k] - before[k]
            if d.size == 3:
                d[2] = math.remainder(d[2], 2 * math.pi)
            worst = max(worst, float(np.max(np.abs(d))))
        log.append((worst, result))
        return result, solved

    monkeypatch.setattr(solver, "optimize", optimize)
    yield log


@pytest.mark.parametrize(("policy", "map_size"), [("oc", None), ("inv", None), ("inv", 0)])
def test_the_cap_binds_and_bounds_every_update(
    solves: list[tuple[float, Any]], policy: str, map_size: int | None
) -> None:
    cap = 0.05
    stream = small_stream(150, seed=3)
    run_smoother(stream, policy, WindowConfig(map_size=map_size, max_update_step=NO_CAP))
    default_worst = max(w for w, _ in solves)
    assert default_worst > 2 * cap  # without the cap some update moves a state further
    assert not any(r.stop_rule == "max_update_step" for _, r in solves)
    solves.clear()
    run_smoother(stream, policy, WindowConfig(map_size=map_size, max_update_step=cap))
    worst = [w for w, _ in solves]
    assert max(worst) <= cap
    bound = [(w, r) for w, r in solves if r.stop_rule == "max_update_step"]
    assert bound and all(not r.converged for _, r in bound)
    # a binding update moves some state to the cap (the scaled step is not needlessly short)
    assert max(w for w, _ in bound) >= 0.99 * cap


@pytest.mark.parametrize(("policy", "map_size"), [("std", 0), ("oc", None), ("inv", None)])
def test_updates_under_the_cap_are_bitwise_the_default(
    solves: list[tuple[float, Any]], policy: str, map_size: int | None
) -> None:
    stream = small_stream(150, seed=3)
    default = run_smoother(stream, policy, WindowConfig(map_size=map_size, max_update_step=NO_CAP))
    default_worst = [w for w, _ in solves]
    solves.clear()
    # a cap no update reaches: the whole run is the default's, bit for bit
    loose = run_smoother(
        stream, policy, WindowConfig(map_size=map_size, max_update_step=2 * max(default_worst))
    )
    assert not any(r.stop_rule for _, r in solves)
    np.testing.assert_array_equal(loose.pose_estimates, default.pose_estimates)
    np.testing.assert_array_equal(loose.pose_covariances, default.pose_covariances)
    solves.clear()
    # a cap that binds: the updates before the first it binds in are the default's
    cap = float(np.quantile(default_worst, 0.9))
    capped = run_smoother(stream, policy, WindowConfig(map_size=map_size, max_update_step=cap))
    first = next(i for i, (_, r) in enumerate(solves) if r.stop_rule == "max_update_step")
    assert first > 0
    np.testing.assert_array_equal(capped.pose_estimates[:first], default.pose_estimates[:first])
    assert not np.array_equal(capped.pose_estimates[first], default.pose_estimates[first])


def test_cap_ends_the_update_and_the_next_one_continues(
    solves: list[tuple[float, Any]],
) -> None:
    """With the same data the capped window gets to the default's estimate a few updates
    later: the correction is spread, not lost."""
    stream = small_stream(150, seed=3)
    default = run_smoother(stream, "inv", WindowConfig(map_size=None, max_update_step=NO_CAP))
    solves.clear()
    capped = run_smoother(stream, "inv", WindowConfig(map_size=None, max_update_step=0.1))
    bound = [i for i, (_, r) in enumerate(solves) if r.stop_rule == "max_update_step"]
    assert bound
    assert all(solves[i][1].iterations <= 10 for i in bound)
    end = np.nanmax(np.abs(capped.pose_estimates[-1, :2] - default.pose_estimates[-1, :2]))
    assert end < 0.1


def test_smoother_class_takes_the_cap_through_its_config() -> None:
    cfg = SmootherConfig(max_poses=5, linearization="inv", max_update_step=0.5)
    assert SlidingWindowSmoother(config=cfg).config.max_update_step == 0.5


# --------------------------------------------------------------------------- inv's default


def test_the_policy_default_cap() -> None:
    def cap(policy: str, value: float | None = None) -> float | None:
        return SmootherConfig(
            max_poses=5, linearization=policy, max_update_step=value
        ).update_step_cap

    assert cap("inv") == INV_MAX_UPDATE_STEP == 0.5
    for policy in ("std", "pl", "oc"):
        assert cap(policy) is None
        assert cap(policy, 0.3) == 0.3
    assert cap("inv", 0.3) == 0.3
    assert cap("inv", math.inf) is None and cap("oc", math.inf) is None
    # a given value is what the config keeps and writes; the policy's default is not written
    assert "max_update_step" not in SmootherConfig(max_poses=5, linearization="inv").to_dict()
    # JSON has no infinity: "no cap" is written as "inf" and read back as inf
    assert WindowConfig(max_update_step=math.inf).as_dict()["max_update_step"] == "inf"
    off = SmootherConfig(max_poses=5, linearization="inv", max_update_step=math.inf)
    assert off.to_dict()["max_update_step"] == "inf"
    assert SmootherConfig.from_dict(off.to_dict()) == off


def test_a_checkpoint_keeps_no_cap(tmp_path: Path) -> None:
    sm = SlidingWindowSmoother(max_poses=5, linearization="inv", max_update_step=math.inf)
    loaded = SlidingWindowSmoother.load(sm.save(tmp_path / "c.json"))
    assert loaded.config == sm.config
    assert loaded.config.max_update_step == math.inf and loaded.config.update_step_cap is None
    capped = SlidingWindowSmoother(max_poses=5, linearization="inv", max_update_step=0.25)
    assert SlidingWindowSmoother.load(capped.save(tmp_path / "d.json")).config == capped.config


def test_simulate_records_no_cap_as_inf(tmp_path: Path) -> None:
    out = _simulate(tmp_path / "inf", "--max-update-step", "inf")
    assert out["config"]["window"]["max_update_step"] == "inf"


def test_inv_default_is_the_cap_and_the_others_have_none(
    solves: list[tuple[float, Any]],
) -> None:
    stream = small_stream(150, seed=3)
    inv = run_smoother(stream, "inv", WindowConfig(map_size=None))
    assert any(r.stop_rule == "max_update_step" for _, r in solves)  # it binds on this stream
    assert max(w for w, _ in solves) <= INV_MAX_UPDATE_STEP
    explicit = run_smoother(
        stream, "inv", WindowConfig(map_size=None, max_update_step=INV_MAX_UPDATE_STEP)
    )
    np.testing.assert_array_equal(inv.pose_estimates, explicit.pose_estimates)
    np.testing.assert_array_equal(inv.pose_covariances, explicit.pose_covariances)
    uncapped = run_smoother(stream, "inv", WindowConfig(map_size=None, max_update_step=NO_CAP))
    assert not np.array_equal(inv.pose_estimates, uncapped.pose_estimates)
    solves.clear()
    oc = run_smoother(stream, "oc", WindowConfig(map_size=None))
    assert not any(r.stop_rule for _, r in solves)
    oc_inf = run_smoother(stream, "oc", WindowConfig(map_size=None, max_update_step=NO_CAP))
    np.testing.assert_array_equal(oc.pose_estimates, oc_inf.pose_estimates)


# --------------------------------------------------------------------------- the compiled test


def test_largest_change_is_the_change_vectors_max_bit_for_bit() -> None:
    from swf_gtsam.factors import StateKind
    from swf_gtsam.window.layout import StateLayout

    rng = np.random.default_rng(7)
    for trial in range(300):
        n_poses, n_points = int(rng.integers(0, 6)), int(rng.integers(0, 6))
        kinds = [StateKind.POSE] * n_poses + [StateKind.POINT] * n_points
        rng.shuffle(kinds)  # type: ignore[arg-type]
        layout = StateLayout(tuple(range(len(kinds))), tuple(kinds))
        a = rng.normal(scale=3.0, size=(len(kinds), 3))
        b = a + rng.normal(scale=0.5, size=a.shape)
        poses = layout.pose_point_columns[0]
        if poses.size and trial % 3 == 0:  # headings across +-pi, differences near +-pi
            a[poses, 2] = np.pi - 1e-12
            b[poses, 2] = -np.pi + rng.uniform(-1e-9, 1e-9, size=poses.size)
        if trial % 50 == 1 and len(kinds):
            b[0, 0] = np.nan
        points = layout.pose_point_columns[2]
        expected = np.max(np.abs(solver.update_change(layout, a, b)), initial=0.0)
        got = solver._largest_change(a, b, poses, points)
        if np.isnan(expected):
            assert np.isnan(got)
        else:
            assert got == expected, trial
