"""The opt-in runaway guard (issue 18, deliverable 3; :mod:`swf_gtsam.window.guard`).

The scripted runaway: the paper's circle (seed 0), std window (20 poses, 10 landmarks, 1 m step
limit, LM with the study's 10 iterations), and the first landmark entering at or after step 60
(l35, at step 61) initialized 12 m from the admitted position towards the robot's previous
pose, and past it (l35 is nearer than 12 m): a wrong initial value that the admission test cannot
catch (it checks the geometry, not the value an estimator is given).
"""

from __future__ import annotations

import dataclasses
import hashlib
from typing import Any

import gtsam
import numpy as np
import pytest
from _streams import (
    Driver,
    L,
    X,
    assert_same_snapshot,
    hash_window_step,
    is_landmark,
    make_smoother,
    small_stream,
    snapshot,
)

from swf_gtsam.errors import ConfigurationError, MarginalizedKeyError, UnknownKeyError
from swf_gtsam.experiments.montecarlo import RunScores, windows_identical
from swf_gtsam.experiments.runner import WindowConfig, run_estimators
from swf_gtsam.factors import BearingFactor, StateKind
from swf_gtsam.front_end import EnteringLandmark
from swf_gtsam.window import SlidingWindowSmoother, guard, marginalization
from swf_gtsam.window.config import SmootherConfig
from swf_gtsam.window.marginal_prior import MarginalPrior
from swf_gtsam.window.state import WindowState

BAD_OFFSET = -12.0  # m along the ray from the anchor pose (through it)
BAD_FROM = 60  # the first landmark entering at or after this step is corrupted
STEPS = 130


def study_params() -> gtsam.LevenbergMarquardtParams:
    """The study's solver settings (``WindowConfig``): 10 iterations, relative tol 1e-6."""
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(10)
    params.setRelativeErrorTol(1e-6)
    params.setAbsoluteErrorTol(0.0)
    return params


class BadEntry(Driver):
    """The test driver, with one entering landmark's initial value moved by ``offset`` along
    the line from the previous pose (negative: towards that pose)."""

    offset: float = 0.0
    target: int | None = None
    entered_at: int | None = None

    def inputs(self, step: Any) -> tuple[list[Any], dict[int, Any], dict[int, float]]:
        factors, values, stamps = super().inputs(step)
        if self.target is None and step.index >= BAD_FROM:
            for key in [k for k in values if is_landmark(k)][:1]:
                anchor = self.pose_estimates()[step.index - 1][:2]
                p = np.asarray(values[key], dtype=float)
                values[key] = p + self.offset * (p - anchor) / np.linalg.norm(p - anchor)
                self.target, self.entered_at = key, step.index
        return factors, values, stamps


def scripted(guard_on: bool, offset: float) -> dict[str, Any]:
    stream = small_stream(STEPS, seed=0)
    sm = make_smoother("std", params=study_params(), runaway_guard=guard_on)
    driver = BadEntry(stream, sm)
    driver.offset = offset
    errors: list[float] = []
    drops: list[tuple[int, tuple[int, ...]]] = []

    def record(k: int, result: Any) -> None:
        true = stream.steps[k].true_pose
        assert true is not None
        errors.append(float(np.linalg.norm(sm.calculateEstimateVector(X(k))[:2] - true[:2])))
        if result.dropped_keys:
            drops.append((k, result.dropped_keys))

    driver.run(callback=record)
    return {
        "errors": np.array(errors),
        "drops": drops,
        "target": driver.target,
        "at": driver.entered_at,
        "smoother": sm,
        "driver": driver,
    }


@pytest.fixture(scope="module")
def runs() -> dict[str, dict[str, Any]]:
    return {
        "clean": scripted(False, 0.0),
        "off": scripted(False, BAD_OFFSET),
        "on": scripted(True, BAD_OFFSET),
    }


def test_the_scripted_landmark_is_the_one_expected(runs: dict[str, dict[str, Any]]) -> None:
    for run in runs.values():
        assert run["target"] == L(35) and run["at"] == 61
    assert runs["clean"]["drops"] == [] and runs["off"]["drops"] == []


def test_guard_off_the_window_recovers_from_the_peak_but_keeps_an_offset(
    runs: dict[str, dict[str, Any]],
) -> None:
    """Guard off, what happens (issue 18 asks for a recovery within N steps):

    - the landmark drags the window: the latest pose is 13.3 m off 11 steps after the entry
      (the clean run: 0.8 m);
    - it recovers from that peak within N = 30 steps: from step 91 on the error stays below
      3.5 m (it is 2.9-3.2 m);
    - it does not rejoin the clean run: the bad landmark's information was folded into the
      marginal prior, and the error stays 1.5 m or more above the clean run's to the end of this
      stream (and, measured to step 400, for all of it: 4.7 against 3.4 m at step 390).
    """
    clean, off = runs["clean"]["errors"], runs["off"]["errors"]
    at = runs["off"]["at"]
    np.testing.assert_array_equal(clean[:at], off[:at])
    assert off[at : at + 15].max() > 10.0 > 1.0 > clean[at : at + 15].max()
    n_recover = 30
    assert off[at + n_recover :].max() < 3.5
    assert (off[at + n_recover :] - clean[at + n_recover :]).min() > 1.5


def test_guard_on_drops_the_runaway_and_the_window_stays_accurate(
    runs: dict[str, dict[str, Any]],
) -> None:
    on, clean = runs["on"], runs["clean"]
    assert on["drops"] == [(61, (L(35),))]  # named, at its entry, and nothing else
    # the window stays within 0.5 m of the clean run (it lost one landmark's information)
    assert np.abs(on["errors"] - clean["errors"]).max() < 0.5
    assert on["errors"].max() < clean["errors"].max() + 0.5
    # the landmark re-entered later as a new track (the front end was told its track ended)
    sm: SlidingWindowSmoother = on["smoother"]
    assert on["driver"].front_end.track_count(35) == 2
    assert sm.track(L(35)) == 1


def test_a_dropped_landmark_leaves_no_key_behind() -> None:
    stream = small_stream(STEPS, seed=0)
    sm = make_smoother("std", params=study_params(), runaway_guard=True)
    driver = BadEntry(stream, sm)
    driver.offset = BAD_OFFSET
    driver.run(61)
    key = L(35)
    factors, values, stamps = driver.inputs(stream.steps[61])
    first = sm.state.next_slot
    slots = {first + i for i, f in enumerate(factors) if key in f.keys}
    result = sm.update(factors, values, stamps)
    assert result.dropped_keys == (key,) and slots
    assert slots <= set(result.deleted_factor_indices)
    assert not slots & set(sm.factor_indices())
    assert key not in sm.active_keys() and not sm.holds(key) and sm.is_marginalized(key)
    assert all(key not in f.keys for f in sm.state.factors.values())
    prior = sm.marginal_prior()
    assert prior is not None and key not in prior.keys
    assert "dropped_keys=(l35)" in repr(result)
    assert "dropped_keys" not in repr(driver.results[60])
    with pytest.raises(MarginalizedKeyError, match="l35"):
        sm.update([BearingFactor(X(61), key, [0.1], np.array([[0.03]]))])


def test_runaway_watch_counts_consecutive_iterations() -> None:
    from swf_gtsam.window.layout import StateLayout

    layout = StateLayout((1, 2, 3), (StateKind.POSE, StateKind.POINT, StateKind.POINT))
    watch = guard.RunawayWatch(layout, [], max_step=1.0)
    x = np.zeros((3, 3))
    at_limit = np.array([0.1, 0.2, 0.0, 1.0, -0.3, 0.2, 0.1])  # l2 at the limit
    both = np.array([1.0, 0.2, 0.0, 1.0, -0.3, -1.0, 0.1])  # the pose and both points
    for dx in (at_limit, at_limit, both):
        assert watch.runaways() == ()
        watch.observe(dx, x)
    assert watch.runaways() == (2,)  # the pose never counts; l3 hit the limit only once
    watch = guard.RunawayWatch(layout, [], max_step=1.0)
    for dx in (at_limit, at_limit * 0.5, at_limit, at_limit):
        watch.observe(dx, x)
    assert watch.runaways() == ()  # not 3 in a row


def test_residual_gate_is_the_chi_square_quantile_of_the_residual_rows() -> None:
    from scipy.stats import chi2

    from swf_gtsam.window.groups import group_factors
    from swf_gtsam.window.layout import StateLayout

    key_x, key_l = X(0), L(0)
    layout = StateLayout((key_x, key_l), (StateKind.POSE, StateKind.POINT))
    sigma = 0.1
    factors = [BearingFactor(key_x, key_l, [0.0], np.array([[sigma**2]])) for _ in range(4)]
    groups = group_factors(factors, layout)
    watch = guard.RunawayWatch(layout, groups, max_step=None)
    assert watch.gate[1] == pytest.approx(chi2.ppf(0.999, 4))
    assert watch.gate[0] == np.inf
    # the landmark at bearing b: 4 residuals of b / sigma each, r^T r = 4 (b / sigma)^2
    b_pass = sigma * np.sqrt(chi2.ppf(0.999, 4) / 4) * 0.99
    b_fail = sigma * np.sqrt(chi2.ppf(0.999, 4) / 4) * 1.01
    for b, expected in ((b_pass, ()), (b_fail, (key_l,))):
        x = np.array([[0.0, 0.0, 0.0], [np.cos(b), np.sin(b), 0.0]]) * 5
        stat = guard.landmark_chi_square(groups, 2, x)
        np.testing.assert_allclose(stat[1], 4 * (b / sigma) ** 2, rtol=1e-9)
        watch = guard.RunawayWatch(layout, groups, max_step=None)
        for _ in range(3):
            watch.observe(np.zeros(5), x)
        assert watch.runaways() == expected


def _random_prior(rng: np.random.Generator) -> MarginalPrior:
    kinds = (StateKind.POSE, StateKind.POINT, StateKind.POSE, StateKind.POINT)
    keys = (10, 11, 12, 13)
    n = sum(k.dim for k in kinds)
    M = rng.normal(size=(n + 3, n))
    x_lin = {k: rng.normal(size=kind.dim) for k, kind in zip(keys, kinds, strict=True)}
    breve = {k: v + 0.1 for k, v in x_lin.items()}
    return MarginalPrior(keys, kinds, M.T @ M, rng.normal(size=n), x_lin, breve, constant=1.5)


def test_prior_without_a_landmark_is_its_marginal() -> None:
    """Dropping a landmark from the prior marginalizes it: the other states keep the same
    covariance (the blocks of A^-1) and the same minimizer; the constant is the minimum over
    the dropped block."""
    prior = _random_prior(np.random.default_rng(3))
    out = guard.prior_without(prior, [11])
    assert out is not None and out.keys == (10, 12, 13)
    assert out.kinds == (StateKind.POSE, StateKind.POSE, StateKind.POINT)
    keep = np.r_[0:3, 5:10]
    cov = np.linalg.inv(prior.information)
    np.testing.assert_allclose(
        np.linalg.inv(out.information), cov[np.ix_(keep, keep)], rtol=1e-9, atol=1e-12
    )
    x_min = -np.linalg.solve(prior.information, prior.gradient)
    np.testing.assert_allclose(
        -np.linalg.solve(out.information, out.gradient), x_min[keep], rtol=1e-9, atol=1e-12
    )

    def quadratic(A: np.ndarray, b: np.ndarray, c: float, x: np.ndarray) -> float:
        return float(c + b @ x + 0.5 * x @ A @ x)

    assert quadratic(out.information, out.gradient, out.constant, x_min[keep]) == pytest.approx(
        quadratic(prior.information, prior.gradient, prior.constant, x_min)
    )
    assert 11 not in out.expansion_point and 11 not in out.prior_estimates
    assert guard.prior_without(prior, [99]) is prior
    assert guard.prior_without(None, [11]) is None


def test_dropping_a_landmark_of_the_prior_keeps_a_consistent_window() -> None:
    """A landmark the prior holds (the with_prior rule keeps such landmarks) is dropped: no key
    dangles and the smoother continues."""
    stream = small_stream(70, seed=1)
    sm = make_smoother("oc", params=study_params(), anchor_free_prior=True)
    driver = Driver(stream, sm)
    driver.run(50)
    prior = sm.marginal_prior()
    assert prior is not None
    in_prior = [k for k in prior.keys if is_landmark(k) and k in sm.active_keys()]
    assert in_prior
    key = in_prior[0]
    st: WindowState = sm.state.copy()
    slots = guard.drop_landmarks(st, [key])
    st.commit()  # outside an update: apply the staged writes
    assert slots and all(key not in f.keys for f in st.factors.values())
    assert st.prior is not None and key not in st.prior.keys
    assert st.prior_free is not None and key not in st.prior_free.keys
    assert key not in st.estimate and key not in st.kinds
    assert st.marginalized[key] is StateKind.POINT
    other = SlidingWindowSmoother.from_state(sm.config, st)
    driver.smoother = other
    lid = int(gtsam.Symbol(key).index())
    driver.front_end.landmark_marginalized(lid)
    driver.run(20)
    assert np.isfinite(other.calculateEstimateVector(X(69))).all()


def test_bad_input_and_a_failed_update_leave_the_state_unchanged(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    stream = small_stream(STEPS, seed=0)
    sm = make_smoother("std", params=study_params(), runaway_guard=True)
    driver = BadEntry(stream, sm)
    driver.offset = BAD_OFFSET
    driver.run(61)
    before = snapshot(sm)
    with pytest.raises(UnknownKeyError, match="l999"):
        sm.update([BearingFactor(X(60), L(999), [0.1], np.array([[0.03]]))])
    assert_same_snapshot(before, snapshot(sm))
    # the next update drops l35; make it fail after the drop: everything is rolled back
    factors, values, stamps = driver.inputs(stream.steps[61])

    def fail(*_args: Any, **_kw: Any) -> Any:
        raise ConfigurationError("injected failure after the drop")

    monkeypatch.setattr(marginalization, "marginalize", fail)
    with pytest.raises(ConfigurationError, match="injected"):
        sm.update(factors, values, stamps)
    assert_same_snapshot(before, snapshot(sm))
    assert not sm.is_marginalized(L(35)) and L(35) not in sm.active_keys()
    monkeypatch.undo()
    result = sm.update(factors, values, stamps)
    assert result.dropped_keys == (L(35),)


def test_config_validation_and_defaults() -> None:
    assert SmootherConfig(max_poses=5).runaway_guard is False
    assert SlidingWindowSmoother(max_poses=5).runaway_guard is False
    assert WindowConfig().runaway_guard is False
    assert WindowConfig(runaway_guard=True).smoother_config("std").runaway_guard is True
    assert SlidingWindowSmoother(max_poses=5, runaway_guard=True).runaway_guard is True
    for bad in ("yes", 1, None):
        with pytest.raises(ConfigurationError, match="runaway_guard"):
            SmootherConfig(max_poses=5, runaway_guard=bad)  # type: ignore[arg-type]
    with pytest.raises(ConfigurationError, match="either config"):
        SlidingWindowSmoother(config=SmootherConfig(max_poses=5), runaway_guard=True)


def test_checkpoint_round_trip_keeps_the_guard(tmp_path: Any) -> None:
    config = SmootherConfig(max_poses=5, max_step=1.0, runaway_guard=True)
    data = config.to_dict()
    assert data["runaway_guard"] is True and SmootherConfig.from_dict(data) == config
    old = {k: v for k, v in data.items() if k != "runaway_guard"}  # a file from before
    assert SmootherConfig.from_dict(old).runaway_guard is False
    stream = small_stream(40, seed=2)
    sm = make_smoother("oc", params=study_params(), runaway_guard=True)
    driver = Driver(stream, sm)
    driver.run(25)
    loaded = SlidingWindowSmoother.load(sm.save(tmp_path / "guard.npz"))
    assert loaded.config == sm.config and loaded.runaway_guard is True
    twin = Driver(stream, loaded)
    twin.front_end, twin.k = driver.front_end.fork(), driver.k
    driver.run()
    twin.run()
    assert_same_snapshot(snapshot(sm), snapshot(loaded))


@pytest.mark.parametrize("policy", ["std", "oc"])
def test_guard_never_fires_on_a_clean_stream_and_changes_nothing(policy: str) -> None:
    """300 steps of the paper's simulation: no landmark dropped, and every estimate and prior
    after every step is bitwise that of the window without the guard (it only watches)."""
    stream = small_stream(300, seed=0)
    digests = {}
    for guard_on in (False, True):
        sm = make_smoother(policy, params=study_params(), runaway_guard=guard_on)
        h = hashlib.sha256()

        def record(_k: int, result: Any, sm: SlidingWindowSmoother = sm, h: Any = h) -> None:
            assert result.dropped_keys == ()
            hash_window_step(h, sm, result)

        Driver(stream, sm).run(callback=record)
        digests[guard_on] = h.hexdigest()
    assert digests[True] == digests[False]


def test_runner_forks_the_front_end_when_only_one_window_drops(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The first estimator (std) is given a bad initial value for one landmark, oc a good one:
    std drops it and re-admits it later as a new track in its own front end, oc keeps it; the
    windows are then no longer identical."""
    stream = small_stream(120, seed=0)
    original = EnteringLandmark.initial_value
    calls: dict[int, int] = {}

    def corrupted(self: EnteringLandmark, anchor_pose: Any) -> np.ndarray:
        p = original(self, anchor_pose)
        calls[self.landmark_id] = calls.get(self.landmark_id, 0) + 1
        if self.landmark_id == 35 and self.track == 0 and calls[35] == 1:
            anchor = np.asarray(anchor_pose, dtype=float)[:2]
            return p + BAD_OFFSET * (p - anchor) / np.linalg.norm(p - anchor)
        return p

    monkeypatch.setattr(EnteringLandmark, "initial_value", corrupted)
    records = run_estimators(
        stream, ["std", "oc"], WindowConfig(runaway_guard=True), record_failures=False
    )
    std, oc = records["std"], records["oc"]
    assert std.dropped and {lid for _, lid in std.dropped} == {35} and oc.dropped == []
    assert (35, 1) in std.tracks and (35, 1) not in oc.tracks
    scores = {
        name: RunScores(
            r.pose_estimates,
            r.pose_covariances,
            r.pose_estimates[:, :2],
            [],
            [],
            0.0,
            0.0,
            r.marginalized,
            dropped=r.dropped,
        )
        for name, r in records.items()
    }
    assert not windows_identical([scores], ["std", "oc"])
    assert windows_identical([scores], ["oc"])


def test_cli_flag() -> None:
    from swf_gtsam.cli import build_parser

    parser = build_parser()
    for command in (["simulate"], ["dataset", "utias"], ["longrun"]):
        assert parser.parse_args(command).runaway_guard is False
        assert parser.parse_args([*command, "--runaway-guard"]).runaway_guard is True


def test_study_outputs_say_the_guard_was_on_and_how_often_it_fired(tmp_path: Any) -> None:
    from swf_gtsam.experiments.montecarlo import ExperimentConfig, run_monte_carlo, run_summary
    from swf_gtsam.experiments.outputs import write_simulation_outputs
    from swf_gtsam.simulation import SimulationConfig

    config = ExperimentConfig(
        runs=1,
        estimators=("batch", "std"),
        simulation=SimulationConfig(n_steps=60),
        window=WindowConfig(runaway_guard=True, batch_every=30),
    )
    results = run_monte_carlo(config, warm_up=False)
    assert results["config"]["window"]["runaway_guard"] is True
    std = results["estimators"]["std"]
    assert std["runaway_drops"] == 0 and std["runs_with_runaway_drops"] == 0
    assert "runaway_drops" not in results["estimators"]["batch"]
    write_simulation_outputs(results, tmp_path)
    assert (
        "Runaway guard on; landmarks dropped: std 0 (0 runs)."
        in (tmp_path / "table1.md").read_text()
    )
    dropped = RunScores(
        np.zeros((1, 3)),
        np.eye(3)[None],
        np.zeros((1, 2)),
        [],
        [],
        0.0,
        0.0,
        [()],
        dropped=[(0, 7), (0, 9)],
    )
    summary = run_summary(config, 0, {"std": dropped}, {})
    assert summary["estimators"]["std"]["runaway_drops"] == 2
    off = dataclasses.replace(config, window=WindowConfig(batch_every=30))
    results_off = run_monte_carlo(off, warm_up=False)
    assert results_off["config"]["window"]["runaway_guard"] is False
    write_simulation_outputs(results_off, tmp_path / "off")
    assert "Runaway guard" not in (tmp_path / "off" / "table1.md").read_text()


def test_longrun_counts_the_guards_drops(tmp_path: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    """A long run with the guard on records each policy's drops and the summary adds them up:
    std drops the landmark it was given a bad first value for (as in the runner test above),
    oc, given the good value, drops none."""
    from swf_gtsam.experiments.long_runs import run_many
    from swf_gtsam.simulation import SimulationConfig

    original = EnteringLandmark.initial_value
    calls: dict[tuple[int, int], int] = {}

    def corrupted(self: EnteringLandmark, anchor_pose: Any) -> np.ndarray:
        p = original(self, anchor_pose)
        calls[self.landmark_id, self.track] = calls.get((self.landmark_id, self.track), 0) + 1
        if self.landmark_id == 35 and self.track == 0 and calls[35, 0] == 1:
            anchor = np.asarray(anchor_pose, dtype=float)[:2]
            return p + BAD_OFFSET * (p - anchor) / np.linalg.norm(p - anchor)
        return p

    monkeypatch.setattr(EnteringLandmark, "initial_value", corrupted)
    kw: dict[str, Any] = {
        "simulation": SimulationConfig(n_steps=120),
        "window": WindowConfig(runaway_guard=True),
        "warm_up_first": False,
    }
    std = run_many(1, 0, tmp_path / "std", ("std",), **kw)["policies"]["std"]
    # oc runs after std in the same process: its landmark 35 starts from the good value
    oc = run_many(1, 0, tmp_path / "oc", ("oc",), **kw)["policies"]["oc"]
    assert std["runaway_drops"] >= 1 and std["runs_with_runaway_drops"] == 1
    assert oc["runaway_drops"] == 0 and oc["runs_with_runaway_drops"] == 0
    assert oc["diverged"] == 0
