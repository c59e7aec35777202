"""The batch MAP reference: converged, and checked against GTSAM's Levenberg-Marquardt."""

from __future__ import annotations

import numpy as np
import pytest

from swf_gtsam.batch import BatchMap, converge
from swf_gtsam.datasets.utias import UTIAS_SLICE
from swf_gtsam.errors import SolverError
from swf_gtsam.experiments.real_data import REFERENCE_ITERATIONS, default_window, load_dataset
from swf_gtsam.experiments.reference import batch_reference
from swf_gtsam.experiments.runner import WindowConfig, run_batch, run_estimators
from swf_gtsam.factors import StateKind
from swf_gtsam.reference_check import (
    MAX_POSITION_CHANGE_M,
    MAX_RELATIVE_COST_DECREASE,
    check_reference,
)
from swf_gtsam.simulation import SimulationConfig, simulate

SLICE = UTIAS_SLICE
SIM = SimulationConfig(n_steps=150, seed=4)
WINDOW = WindowConfig(batch_every=25)


@pytest.fixture(scope="module")
def sim_reference() -> tuple[object, BatchMap]:
    return batch_reference(simulate(SIM), WINDOW)


def _copy(batch: BatchMap, shift: float = 0.0, seed: int = 0) -> BatchMap:
    """A new BatchMap with the same factors, its estimate moved by up to ``shift`` per entry."""
    rng = np.random.default_rng(seed)
    out = BatchMap(max_iterations=batch.max_iterations, max_step=batch.max_step)
    values = [
        (key, kind, batch.estimate[key] + shift * rng.uniform(-1.0, 1.0, kind.dim))
        for key, kind in batch.kinds.items()
    ]
    out.add(batch.factors, values)
    return out


def test_sim_reference_passes_the_gtsam_check(sim_reference: tuple[object, BatchMap]) -> None:
    _, batch = sim_reference
    assert batch.converged
    check = check_reference(batch)
    assert check.passed
    assert check.max_position_change_m <= MAX_POSITION_CHANGE_M
    assert check.relative_cost_decrease <= MAX_RELATIVE_COST_DECREASE
    assert check.states == len(batch.kinds) and check.factors == len(batch.factors)
    # the cost GTSAM evaluates is the batch's own (same factors through as_gtsam())
    assert check.cost == pytest.approx(batch.error(), rel=1e-9)
    assert check.gradient_max < 1e-3


def test_check_fails_on_a_reference_short_of_the_minimum(
    sim_reference: tuple[object, BatchMap],
) -> None:
    _, batch = sim_reference
    moved = _copy(batch, shift=0.3)
    check = check_reference(moved)
    assert not check.passed
    assert check.max_position_change_m > 0.1
    assert check.relative_cost_decrease > 0.1
    # LM from the moved start comes back to the reference
    assert check.gtsam_cost == pytest.approx(check_reference(batch).cost, rel=1e-6)


def test_reference_record_is_run_batch_record(sim_reference: tuple[object, BatchMap]) -> None:
    record, batch = sim_reference
    alone = run_batch(simulate(SIM), WINDOW, final_iterations=100)
    np.testing.assert_array_equal(record.final_poses, alone.final_poses)  # type: ignore[attr-defined]
    np.testing.assert_array_equal(record.pose_estimates, alone.pose_estimates)  # type: ignore[attr-defined]
    assert record.final_iterations == alone.final_iterations  # type: ignore[attr-defined]


def test_converge_is_optimize_with_a_larger_cap(sim_reference: tuple[object, BatchMap]) -> None:
    _, batch = sim_reference
    a, b = _copy(batch, shift=0.05), _copy(batch, shift=0.05)
    a.max_iterations = b.max_iterations = 50
    used = a.optimize()
    assert a.converged and used < 50
    b.max_iterations = 3
    assert converge(b, 50) == used
    assert b.max_iterations == 3  # restored
    for key in a.estimate:
        np.testing.assert_array_equal(a.estimate[key], b.estimate[key])


def test_converge_raises_when_the_cap_is_reached(sim_reference: tuple[object, BatchMap]) -> None:
    _, batch = sim_reference
    far = _copy(batch, shift=0.5)
    with pytest.raises(SolverError, match="did not converge in 1 "):
        converge(far, 1)
    assert far.max_iterations == batch.max_iterations
    assert not far.converged


def test_utias_slice_reference_passes_the_gtsam_check() -> None:
    stream = load_dataset("utias", data_file=SLICE, max_steps=100)
    _, batch = batch_reference(
        stream, default_window("utias"), final_iterations=REFERENCE_ITERATIONS
    )
    assert batch.converged
    assert any(kind is StateKind.POINT for kind in batch.kinds.values())
    # the laser's offset from the robot centre is in the factors GTSAM evaluates (as_gtsam)
    assert any(np.any(getattr(f, "sensor_offset", np.zeros(2)) != 0.0) for f in batch.factors)
    check = check_reference(batch)
    assert check.passed, check
    assert check.max_position_change_m <= MAX_POSITION_CHANGE_M
    assert check.relative_cost_decrease <= MAX_RELATIVE_COST_DECREASE


def test_a_converged_final_solve_is_bitwise_the_capped_one() -> None:
    """Why the Monte Carlo study's batch MAP could move to :func:`converge`: where the old
    final solve (``batch_iterations`` at most) converged, the records are bitwise the same."""
    stream = simulate(SimulationConfig(n_steps=120, seed=7))
    capped = run_estimators(stream, ["batch", "std"], WINDOW)
    converged = run_estimators(stream, ["batch", "std"], WINDOW, final_iterations=100)
    assert capped["batch"].final_iterations < WINDOW.batch_iterations
    for name in ("batch", "std"):
        a, b = capped[name], converged[name]
        np.testing.assert_array_equal(a.pose_estimates, b.pose_estimates)
        np.testing.assert_array_equal(a.pose_covariances, b.pose_covariances)
        assert a.tracks.keys() == b.tracks.keys()
        for key, (x, cov) in a.tracks.items():
            np.testing.assert_array_equal(x, b.tracks[key][0])
            np.testing.assert_array_equal(cov, b.tracks[key][1])
    np.testing.assert_array_equal(capped["batch"].final_poses, converged["batch"].final_poses)
