"""Check the batch MAP reference against GTSAM's Levenberg-Marquardt, and print the numbers.

Run (from a checkout, so that its package is imported):
``PYTHONPATH=. python benchmarks/check_reference.py
--data victoria-park|victoria-park-full|utias|sim [--old]``.

The stream is the benchmark's (:func:`bench_isam2.load_stream`: Victoria Park's first half or
all of it, UTIAS, or the paper's simulation with seed 0, 1000 steps). Printed:

1. the reference as the ``dataset`` command and the benchmark build it
   (:func:`~swf_gtsam.experiments.reference.batch_reference`) and its check
   (:func:`~swf_gtsam.reference_check.check_reference`: LM on the same factors through
   ``as_gtsam()``, started from the reference);
2. GTSAM's native factors (``PriorFactorPose2``, ``BetweenFactorPose2``, ``BearingRangeFactor2D``
   ...; ``BetweenFactorPose2``'s residual is in another frame than the package's odometry
   residual, so its minimum differs slightly) solved by LM from the reference and from dead
   reckoning: how far their minima are from the reference;
3. with ``--old``, the benchmark's reference before this fix (every factor added, one solve
   from dead reckoning, 20 Gauss-Newton iterations of at most 1 m), its check, and where the
   package's Gauss-Newton ends when continued from it.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path
from typing import Any

import gtsam
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_isam2 import bench_config, load_stream  # noqa: E402

from swf_gtsam.batch import BatchMap, converge  # noqa: E402
from swf_gtsam.errors import SolverError  # noqa: E402
from swf_gtsam.experiments.reference import batch_reference  # noqa: E402
from swf_gtsam.experiments.runner import WindowConfig, pose_key  # noqa: E402
from swf_gtsam.factors import OdometryFactor, PriorFactor, StateKind  # noqa: E402
from swf_gtsam.factors.measurement import (  # noqa: E402
    BearingFactor,
    BearingRangeFactor,
    RangeFactor,
)
from swf_gtsam.geometry import apply_odometry  # noqa: E402
from swf_gtsam.reference_check import check_reference, reference_graph  # noqa: E402
from swf_gtsam.stream import Stream  # noqa: E402

#: LM iterations at most when checking the old reference.
OLD_CHECK_ITERATIONS = 5


def native_factor(factor: Any) -> gtsam.NonlinearFactor:
    """GTSAM's own factor for one of the package's (no sensor offset)."""
    model = factor.noise.model
    a, b = factor.keys[0], factor.keys[-1]
    if isinstance(factor, PriorFactor):
        return gtsam.PriorFactorPose2(factor.keys[0], gtsam.Pose2(*factor.mean), model)
    if isinstance(factor, OdometryFactor):
        return gtsam.BetweenFactorPose2(a, b, gtsam.Pose2(*factor.u_measured), model)
    if np.any(factor.sensor_offset != 0.0):
        raise NotImplementedError(f"{factor.describe()}: sensor offset")
    z = np.atleast_1d(factor.measured)
    if isinstance(factor, BearingRangeFactor):
        return gtsam.BearingRangeFactor2D(
            a, b, gtsam.Rot2.fromAngle(float(z[0])), float(z[1]), model
        )
    if isinstance(factor, BearingFactor):
        return gtsam.BearingFactor2D(a, b, gtsam.Rot2.fromAngle(float(z[0])), model)
    if isinstance(factor, RangeFactor):
        return gtsam.RangeFactor2D(a, b, float(z[0]), model)
    raise NotImplementedError(factor.describe())


def largest_position_change(batch: BatchMap, values: gtsam.Values) -> float:
    """Largest ``|p - p_batch|`` over every pose and landmark."""
    worst = 0.0
    for key, kind in batch.kinds.items():
        if kind is StateKind.POSE:
            pose = values.atPose2(key)
            p = np.array([pose.x(), pose.y()])
        else:
            p = np.asarray(values.atPoint2(key))
        worst = max(worst, float(np.linalg.norm(p - batch.estimate[key][:2])))
    return worst


def lm(graph: gtsam.NonlinearFactorGraph, start: gtsam.Values) -> tuple[gtsam.Values, int]:
    """GTSAM's LM to its own convergence (relative tolerance 1e-12, at most 500 iterations)."""
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(500)
    params.setRelativeErrorTol(1e-12)
    params.setAbsoluteErrorTol(0.0)
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, start, params)
    return optimizer.optimize(), int(optimizer.iterations())


def dead_reckoning(batch: BatchMap, stream: Stream) -> gtsam.Values:
    """Poses chained from the odometry, landmarks at the reference (GTSAM's ``load2D`` start)."""
    values = gtsam.Values()
    pose = np.asarray(stream.initial_pose, dtype=float)
    for k, step in enumerate(stream.steps):
        if k > 0:
            assert step.odometry is not None
            pose = apply_odometry(pose, step.odometry.u)
        values.insert(pose_key(k), gtsam.Pose2(*pose))
    for key, kind in batch.kinds.items():
        if kind is StateKind.POINT:
            values.insert(key, np.asarray(batch.estimate[key][:2], dtype=float))
    return values


def print_check(label: str, batch: BatchMap, max_iterations: int = 100) -> None:
    t0 = time.perf_counter()
    check = check_reference(batch, max_iterations=max_iterations)
    print(
        f"{label}: GTSAM LM (as_gtsam factors, at most {max_iterations} iterations) from it: "
        f"passed={check.passed}"
    )
    print(
        f"  largest position change {check.max_position_change_m:.3e} m, "
        f"largest heading change {check.max_heading_change_rad:.3e} rad"
    )
    print(
        f"  cost {check.cost:.10g} -> {check.gtsam_cost:.10g}, relative decrease "
        f"{check.relative_cost_decrease:.3e}; largest gradient component at the reference "
        f"{check.gradient_max:.3e}; LM iterations {check.iterations}; "
        f"{check.states} states, {check.factors} factors ({time.perf_counter() - t0:.1f} s)"
    )


def old_reference(stream: Stream, config: WindowConfig, reference: BatchMap) -> None:
    """The benchmark's reference before the fix, its check, and Gauss-Newton continued.

    Before the fix the benchmark added every step's factors and solved once at the end, from
    the dead-reckoned poses (landmarks triangulated from them), ``batch_iterations`` at most:
    :func:`batch_reference` with ``batch_every`` = the stream's length and no final solve to
    convergence is exactly that.
    """
    once = dataclasses.replace(config, batch_every=len(stream))
    _, old = batch_reference(stream, once, final_iterations=None)
    print(
        f"\nold benchmark reference (one solve from dead reckoning, at most "
        f"{config.batch_iterations} Gauss-Newton iterations of <= {config.max_step} m): cost "
        f"{old.error():.6g}, converged {old.converged}, largest position change to the "
        f"converged reference {_distance(old, reference):.3f} m"
    )
    # LM through Python callbacks from a cost 1e4 times the minimum is slow (minutes per ten
    # iterations on Victoria Park); a few iterations show whether the check fails
    print_check("old reference", old, max_iterations=OLD_CHECK_ITERATIONS)
    try:
        more = converge(old, 500)
        print(f"  Gauss-Newton continued from it: converged in {more} more iterations")
    except SolverError as exc:
        print(f"  Gauss-Newton continued from it: {exc}")
    print(
        f"  -> cost {old.error():.6g}, largest position change to the converged reference "
        f"{_distance(old, reference):.3f} m"
    )


def _distance(a: BatchMap, b: BatchMap) -> float:
    return max(float(np.linalg.norm(a.estimate[k][:2] - b.estimate[k][:2])) for k in b.kinds)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--data",
        choices=("sim", "victoria-park", "victoria-park-full", "utias"),
        default="victoria-park",
    )
    parser.add_argument("--steps", type=int, default=None, help="use the first N steps")
    parser.add_argument("--old", action="store_true", help="also the old benchmark reference")
    args = parser.parse_args(argv)
    stream = load_stream(args.data, args.steps)
    config = bench_config()
    print(
        f"data {args.data} ({stream.name}), {len(stream)} steps; batch re-solved every "
        f"{config.batch_every} steps ({config.batch_iterations} Gauss-Newton iterations at "
        f"most, steps <= {config.max_step} m), then solved to convergence"
    )
    t0 = time.perf_counter()
    record, batch = batch_reference(stream, config)
    print(
        f"reference: final solve {record.final_iterations} iterations, converged "
        f"{batch.converged}, cost {batch.error():.10g} ({time.perf_counter() - t0:.1f} s)"
    )
    print_check("reference", batch)

    graph = gtsam.NonlinearFactorGraph()
    for factor in batch.factors:
        graph.add(native_factor(factor))
    _, at_reference = reference_graph(batch)
    for label, start in (
        ("the reference", at_reference),
        ("dead reckoning", dead_reckoning(batch, stream)),
    ):
        solved, iterations = lm(graph, start)
        print(
            f"native GTSAM factors, LM from {label}: cost {graph.error(start):.6g} -> "
            f"{graph.error(solved):.10g} in {iterations} iterations; largest position "
            f"change to the reference {largest_position_change(batch, solved):.3e} m"
        )
    if args.old:
        old_reference(stream, config, batch)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
