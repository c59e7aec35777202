"""Per-step cost of the generic GTSAM backend against the compiled kernels, same stream.

Run: ``python benchmarks/bench_gtsam_backend.py [steps] [policy]`` (default 200 steps, ``oc``).

The paper's simulation through :func:`~swf_gtsam.experiments.runner.run_smoother` three times,
in one process: as it is (the package's factors, compiled kernels), and with every factor handed
to the window as a :class:`~swf_gtsam.factors.gtsam_factor.GtsamFactor` (linearized by GTSAM one
factor at a time) of

- ``custom``: its own ``CustomFactor`` (each GTSAM call calls back into Python: the worst case);
- ``native``: what a GTSAM user would add: ``gtsam.BearingFactor2D`` for a bearing (the same
  residual; the simulation's bearings have no sensor offset), ``gtsam.BetweenFactorPose2`` for
  the odometry (equal to the package's residual to first order only, so its estimates differ
  slightly), the ``CustomFactor`` for the anchoring prior.

Prints the median (wall clock and CPU time of the process, the latter robust to a shared
machine's load) and total ``update`` time per step, the ratios to the compiled run, and the
largest difference of the newest pose to the compiled run (``custom``: the same math, ~1e-9 or
less; ``native``: the odometry residual's first-order difference).

The 3D row: ``python benchmarks/bench_gtsam_backend.py [steps] pose3 [lag]`` (default lag 10)
runs the seeded Pose3 stream of :func:`~swf_gtsam.simulation.pose3.pose3_stream` (odometry, a
loop closure every 3rd step, ``BearingRangeFactor3D`` to 30 landmarks; every factor through
GTSAM; a landmark stamped whenever it is measured, re-entering with a new value after it
left) through our window (``std``, ``pl``) and GTSAM's ``BatchFixedLagSmoother`` (LM) and
``IncrementalFixedLagSmoother`` (iSAM2) with the same lag, and prints each one's median and total
``update`` time per step (wall clock and, robust to a shared machine's load, CPU time of the
process), the median ratios to ``BatchFixedLagSmoother`` and the largest
difference of its last estimate to ``BatchFixedLagSmoother``'s (rad / m).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

import gtsam
import numpy as np

from swf_gtsam.experiments import runner
from swf_gtsam.factors import BearingFactor, OdometryFactor
from swf_gtsam.factors.base import PlanarFactor
from swf_gtsam.factors.gtsam_factor import GtsamFactor
from swf_gtsam.simulation import SimulationConfig, simulate
from swf_gtsam.simulation.pose3 import pose3_stream
from swf_gtsam.window.smoother import SlidingWindowSmoother


def _custom(f: PlanarFactor) -> GtsamFactor:
    return GtsamFactor(f.as_gtsam())


def _native(f: PlanarFactor) -> GtsamFactor:
    if isinstance(f, BearingFactor) and not np.any(f.sensor_offset):
        z = gtsam.Rot2(float(np.asarray(f.measured).reshape(-1)[0]))
        return GtsamFactor(gtsam.BearingFactor2D(f.keys[0], f.keys[1], z, f.noise.model))
    if isinstance(f, OdometryFactor):  # GTSAM's odometry: equal to first order only
        u = gtsam.Pose2(*np.asarray(f.u_measured, dtype=float))
        return GtsamFactor(gtsam.BetweenFactorPose2(f.keys[0], f.keys[1], u, f.noise.model))
    return _custom(f)


class CpuTimed(SlidingWindowSmoother):
    """A smoother that appends the CPU time of every ``update`` to its class's ``cpu`` list."""

    cpu: list[float] = []

    def update(self, *args: Any, **kwargs: Any) -> Any:
        start = time.process_time()
        try:
            return super().update(*args, **kwargs)
        finally:
            type(self).cpu.append(time.process_time() - start)


class ThroughGtsam(CpuTimed):
    """A smoother that receives every package factor as a GTSAM factor (``wrap``)."""

    wrap: Callable[[PlanarFactor], GtsamFactor] = staticmethod(_custom)

    def update(self, newFactors: Any = None, *args: Any, **kwargs: Any) -> Any:  # noqa: N803
        wrapped = [
            type(self).wrap(f) if isinstance(f, PlanarFactor) else f for f in (newFactors or [])
        ]
        return super().update(wrapped, *args, **kwargs)


class ThroughNative(ThroughGtsam):
    """:class:`ThroughGtsam` with native GTSAM bearings."""

    wrap = staticmethod(_native)


def main(steps: int = 200, policy: str = "oc") -> dict[str, float]:
    stream = simulate(SimulationConfig(n_steps=steps, seed=0))
    records = {}
    original = runner.make_smoother
    makers: dict[str, type[CpuTimed]] = {
        "compiled": CpuTimed,
        "custom": ThroughGtsam,
        "native": ThroughNative,
    }
    cpu: dict[str, list[float]] = {}
    for name, parent in makers.items():
        timed: type[CpuTimed] = type(f"Timed_{name}", (parent,), {"cpu": []})
        runner.make_smoother = lambda p, c, cls=timed: cls(config=c.smoother_config(p))  # type: ignore[misc]
        try:
            records[name] = runner.run_smoother(stream, policy)
        finally:
            runner.make_smoother = original
        cpu[name] = timed.cpu
    out: dict[str, float] = {}
    base = np.asarray(records["compiled"].pose_estimates, dtype=float)
    for name, rec in records.items():
        t = np.asarray(rec.step_times, dtype=float)
        out[f"{name}_median_ms"] = 1e3 * float(np.median(t))
        out[f"{name}_cpu_median_ms"] = 1e3 * float(np.median(cpu[name]))
        out[f"{name}_total_s"] = float(t.sum())
    for name in ("custom", "native"):
        out[f"{name}_ratio_median"] = out[f"{name}_median_ms"] / out["compiled_median_ms"]
        out[f"{name}_cpu_ratio_median"] = (
            out[f"{name}_cpu_median_ms"] / out["compiled_cpu_median_ms"]
        )
        out[f"{name}_ratio_total"] = out[f"{name}_total_s"] / out["compiled_total_s"]
        poses = np.asarray(records[name].pose_estimates, dtype=float)
        out[f"{name}_max_pose_difference"] = float(np.max(np.abs(poses - base)))
    for key, value in out.items():
        print(f"{key}: {value:.6g}")
    return out


def _largest_difference(a: gtsam.Values, b: gtsam.Values) -> float:
    worst = 0.0
    for key in b.keys():
        if not a.exists(key):
            return float("inf")
        try:
            d = np.abs(gtsam.Pose3.Logmap(a.atPose3(key).between(b.atPose3(key)))).max()
        except RuntimeError:
            d = np.abs(a.atPoint3(key) - b.atPoint3(key)).max()
        worst = max(worst, float(d))
    return worst


def pose3_row(steps: int = 200, lag: float = 10.0) -> dict[str, float]:
    """The 3D row (module docstring): per-step cost against GTSAM's fixed-lag smoothers."""
    data = pose3_stream(steps, n_landmarks=30, landmark_lag=lag)
    engines: dict[str, Callable[[], Any]] = {
        "ours_std": lambda: SlidingWindowSmoother(lag, linearization="std"),
        "ours_pl": lambda: SlidingWindowSmoother(lag, linearization="pl"),
        "gtsam_batch_fls": lambda: gtsam.BatchFixedLagSmoother(lag),
        "gtsam_incremental_fls": lambda: gtsam.IncrementalFixedLagSmoother(lag),
    }
    estimates = {}
    out: dict[str, float] = {}
    for name, make in engines.items():
        engine = make()
        times, cpu = [], []
        for step in data.steps:
            stamps: Any = step.timestamps
            if name.startswith("gtsam"):
                stamps = gtsam.FixedLagSmootherKeyTimestampMap()
                for stamped, t in step.timestamps.items():
                    stamps.insert((stamped, t))
            start, start_cpu = time.perf_counter(), time.process_time()
            engine.update(step.graph, step.values, stamps)
            times.append(time.perf_counter() - start)
            cpu.append(time.process_time() - start_cpu)
        estimates[name] = engine.calculateEstimate()
        out[f"{name}_median_ms"] = 1e3 * float(np.median(times))
        out[f"{name}_cpu_median_ms"] = 1e3 * float(np.median(cpu))
        out[f"{name}_total_s"] = float(np.sum(times))
    for name in engines:
        out[f"{name}_ratio_median"] = out[f"{name}_median_ms"] / out["gtsam_batch_fls_median_ms"]
        out[f"{name}_cpu_ratio_median"] = (
            out[f"{name}_cpu_median_ms"] / out["gtsam_batch_fls_cpu_median_ms"]
        )
        out[f"{name}_max_difference"] = _largest_difference(
            estimates[name], estimates["gtsam_batch_fls"]
        )
    for key, value in out.items():
        print(f"{key}: {value:.6g}")
    return out


if __name__ == "__main__":
    if len(sys.argv) > 2 and sys.argv[2] == "pose3":
        pose3_row(int(sys.argv[1]), *(float(a) for a in sys.argv[3:]))
    else:
        main(*(int(a) if i == 0 else a for i, a in enumerate(sys.argv[1:])))  # type: ignore[arg-type]
