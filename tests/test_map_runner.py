"""The runner and the studies with map landmarks; an estimator that raises is recorded."""

from __future__ import annotations

import dataclasses
from typing import Any

import gtsam
import numpy as np
import pytest

from swf_gtsam.cli import build_parser
from swf_gtsam.errors import SolverError
from swf_gtsam.experiments import runner
from swf_gtsam.experiments.montecarlo import ExperimentConfig, run_monte_carlo
from swf_gtsam.experiments.runner import WindowConfig, run_estimators, run_smoother
from swf_gtsam.simulation import SimulationConfig, simulate
from swf_gtsam.window.selection import OldLandmarkRule

STREAM = SimulationConfig(n_steps=300, seed=1)
MAP = WindowConfig(batch_every=25, map_size=None)


@pytest.fixture(scope="module")
def stream() -> Any:
    return simulate(STREAM)


def _capturing(monkeypatch: pytest.MonkeyPatch) -> list[Any]:
    made: list[Any] = []
    original = runner.make_smoother

    def make(policy: str, config: WindowConfig) -> Any:
        made.append(original(policy, config))
        return made[-1]

    monkeypatch.setattr(runner, "make_smoother", make)
    return made


def test_a_map_landmark_seen_again_continues_its_track(
    stream: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    made = _capturing(monkeypatch)
    record = run_smoother(stream, "oc", MAP)
    plain = run_smoother(stream, "oc", dataclasses.replace(MAP, map_size=0))
    smoother = made[0]
    # re-observations reached the map landmarks' own keys: one track per landmark
    assert len(record.reactivations) > 20
    assert {track for _, track in record.tracks} == {0}
    assert max(track for _, track in plain.tracks) > 0
    assert len(record.tracks) < len(plain.tracks)
    assert all(offset >= 0.0 for _, _, offset in record.reactivations)
    # map landmarks are scored with their estimate and covariance at the end of the run
    in_map = smoother.map_keys()
    assert len(in_map) > 5
    covariances = smoother.marginal_covariances(in_map)
    for key in in_map:
        lid = int(gtsam.Symbol(key).index())
        estimate, covariance = record.tracks[(lid, 0)]
        np.testing.assert_array_equal(estimate, smoother.calculateEstimateVector(key))
        np.testing.assert_array_equal(covariance, covariances[key])


def test_an_estimator_that_raises_is_recorded_and_the_others_continue(
    stream: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    alone = run_estimators(stream, ["batch", "oc"], MAP)
    real_make = runner.make_smoother

    def make(policy: str, config: WindowConfig) -> Any:
        sm = real_make(policy, config)
        if policy == "std":
            update = sm.update

            def failing_update(*args: Any, **kw: Any) -> Any:
                if len(sm.state.marginalized) > 40:  # some way into the run
                    raise SolverError("made to fail")
                return update(*args, **kw)

            sm.update = failing_update  # type: ignore[method-assign]
        return sm

    monkeypatch.setattr(runner, "make_smoother", make)
    together = run_estimators(stream, ["batch", "std", "oc"], MAP)
    failed = together["std"]
    assert failed.failure == "SolverError" and failed.failure_message == "made to fail"
    k = failed.failed_at
    assert k is not None and 0 < k < len(stream) - 1
    assert (
        np.isnan(failed.pose_estimates[k:]).all() and np.isfinite(failed.pose_estimates[:k]).all()
    )
    for name in ("batch", "oc"):
        assert together[name].failure is None
        np.testing.assert_array_equal(together[name].pose_estimates, alone[name].pose_estimates)
    with pytest.raises(SolverError):
        run_smoother(stream, "std", MAP)  # a single run still raises


@pytest.mark.parametrize("windows", [["std"], ["std", "oc"]])
def test_every_window_of_a_front_end_raising_in_one_step_leaves_the_batch_running(
    stream: Any, monkeypatch: pytest.MonkeyPatch, windows: list[str]
) -> None:
    # the windows share one front end; when all of them raise in the same step that group has
    # no report left to fork for, and the batch MAP (its own front end) goes on
    alone = run_estimators(stream, ["batch"], MAP)
    real_make = runner.make_smoother

    def make(policy: str, config: WindowConfig) -> Any:
        sm = real_make(policy, config)
        update = sm.update

        def failing_update(*args: Any, **kw: Any) -> Any:
            if len(sm.state.marginalized) > 40:  # the same step for every window
                raise SolverError("made to fail")
            return update(*args, **kw)

        sm.update = failing_update  # type: ignore[method-assign]
        return sm

    monkeypatch.setattr(runner, "make_smoother", make)
    together = run_estimators(stream, ["batch", *windows], MAP)
    steps = {together[name].failed_at for name in windows}
    assert len(steps) == 1 and None not in steps
    assert all(together[name].failure == "SolverError" for name in windows)
    assert together["batch"].failure is None
    np.testing.assert_array_equal(together["batch"].pose_estimates, alone["batch"].pose_estimates)
    np.testing.assert_array_equal(together["batch"].final_poses, alone["batch"].final_poses)


def test_results_record_the_map_and_failures() -> None:
    config = ExperimentConfig(
        runs=1,
        seed=1,
        estimators=("std", "oc"),
        simulation=SimulationConfig(n_steps=300),
        window=dataclasses.replace(MAP, batch_every=40),
    )
    results = run_monte_carlo(config)
    assert results["config"]["map_size"] is None
    assert results["config"]["window"]["map_size"] is None
    for entry in results["estimators"].values():
        assert entry["failed_runs"] == 0 and entry["failures_by_type"] == {}
        assert entry["reactivations"] > 0
        assert (
            0.0 <= entry["reactivated_prior_offset_median"] <= entry["reactivated_prior_offset_max"]
        )


def test_cli_map_size_defaults_and_parsing() -> None:
    parser = build_parser()
    assert parser.parse_args(["simulate"]).map_size == 0
    assert parser.parse_args(["longrun"]).map_size == 0
    assert parser.parse_args(["dataset", "victoria-park"]).map_size is None
    assert parser.parse_args(["simulate", "--map-size", "all"]).map_size is None
    assert parser.parse_args(["dataset", "utias", "--map-size", "12"]).map_size == 12
    with pytest.raises(SystemExit):
        parser.parse_args(["simulate", "--map-size", "-3"])


def test_failures_are_counted_by_type() -> None:
    from swf_gtsam.experiments.montecarlo import failure_counts

    counts = failure_counts(["SolverError", None, "SolverError", "unexpected:ValueError"])
    assert counts == {
        "failed_runs": 3,
        "failures_by_type": {"SolverError": 2, "unexpected:ValueError": 1},
    }


# --- the front end's room with map landmarks (issue 17 with issue 18's hold_new_landmarks) ------


def _bearing_range_step(index: int, landmark_ids: list[int]) -> Any:
    from swf_gtsam.stream import MeasurementKind, Observation, Odometry, Step

    R = np.diag([np.radians(2.0) ** 2, 0.05**2])
    obs = tuple(
        Observation(i, MeasurementKind.BEARING_RANGE, np.array([0.3 * (i - 2), 4.0 + i]), R)
        for i in landmark_ids
    )
    odometry = None if index == 0 else Odometry(np.array([0.5, 0.0, 0.0]), np.diag([1e-4] * 3))
    return Step(index, float(index), odometry, obs, None)


def test_map_landmarks_take_no_room_in_the_front_end() -> None:
    """The window does not count map landmarks in ``max_landmarks`` (nor protect them under
    ``earliest``); the front end's room rule must not either. Landmarks 0 and 1 entered first
    and went to the map; four new landmarks fit the empty window of four. (Counting the map
    landmarks as active, the two of them took the two protected slots and two of the new ones
    waited.) Under ``with_prior`` nothing is protected, and an unseen map landmark counted as
    active was also counted as spare: the count was right there."""
    from swf_gtsam.front_end import LandmarkFrontEnd

    fe = LandmarkFrontEnd(max_landmarks=4, protect_earliest=2)
    first = fe.process(_bearing_range_step(0, [0, 1]))
    assert [e.landmark_id for e in first.entering] == [0, 1]
    for landmark_id in (0, 1):
        fe.landmark_to_map(landmark_id)
    assert fe.map_landmarks == {0, 1} and fe.active_landmarks == {0, 1}
    second = fe.process(_bearing_range_step(1, [2, 3, 4, 5]))
    assert sorted(e.landmark_id for e in second.entering) == [2, 3, 4, 5]
    assert second.waiting_for_room == ()
    # seen again, a map landmark is back in the window (as the window re-activates it)
    fe.process(_bearing_range_step(2, [0]))
    assert fe.map_landmarks == {1}
    fork = fe.fork()
    fe.landmark_marginalized(1)
    assert fe.map_landmarks == set() and fork.map_landmarks == {1}
    with pytest.raises(Exception, match="not active"):
        fe.landmark_to_map(1)


def test_runner_reports_map_landmarks_to_the_front_end(
    stream: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    """With the map and ``hold_new_landmarks`` the front end's map landmarks are the window's."""
    made = _capturing(monkeypatch)
    front_ends: list[Any] = []
    original = WindowConfig.front_end

    def capture(self: WindowConfig, **kw: Any) -> Any:
        front_ends.append(original(self, **kw))
        return front_ends[-1]

    monkeypatch.setattr(WindowConfig, "front_end", capture)
    config = WindowConfig(
        map_size=None, hold_new_landmarks=True, old_landmark_rule=OldLandmarkRule.EARLIEST
    )
    steps = dataclasses.replace(stream, steps=stream.steps[:150])
    run_estimators(steps, ["std"], config, record_failures=False)
    (smoother,), (fe,) = made, front_ends
    in_map = {int(gtsam.Symbol(k).index()) for k in smoother.map_keys()}
    assert in_map and fe.map_landmarks == in_map
