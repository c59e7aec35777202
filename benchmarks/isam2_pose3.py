"""The 3D row of ``benchmarks/bench_isam2.py`` (``--data pose3``): a Pose3 stream of GTSAM factors.

Run: ``PYTHONPATH=. python benchmarks/bench_isam2.py --data pose3 --out DIR [--steps N]
[--repeats R] [--lag L]`` (defaults 100 steps, 3 rounds, lag 10).

The seeded stream of :func:`~swf_gtsam.simulation.pose3.pose3_stream` (``n_landmarks=30``,
``landmark_lag=lag``: odometry ``BetweenFactorPose3``, a relative-pose loop closure every 3rd
step, ``BearingRangeFactor3D`` to every landmark in range, a ``PriorFactorPose3`` on ``X(0)``;
a landmark is stamped whenever it is measured and re-enters with a new value after it left)
goes, step by step and in one process, to

- ``std`` / ``pl`` / ``oc``: our :class:`~swf_gtsam.SlidingWindowSmoother` (lag ``L``, LM, every
  factor linearized by GTSAM);
- ``gtsam_batch_fls``: ``gtsam.BatchFixedLagSmoother(L)`` (LM);
- ``gtsam_incremental_fls``: ``gtsam.IncrementalFixedLagSmoother(L)`` (iSAM2, fixed lag);
- ``isam2``: ``gtsam.ISAM2`` (default parameters), full smoothing: a landmark's key keeps its
  first value (a re-entering landmark is the same variable: loops are closed);
- ``isam2_iterated``: the same with relinearization at every step (skip 1, threshold 0.01) and
  two extra ``update()`` calls per step (iSAM2 does one Gauss-Newton iteration per update: with
  the defaults it does not converge on this stream).

Accuracy is measured against the **reference**: GTSAM's LM on the whole graph (every factor of
the stream, every key at its first value) to convergence (relative and absolute tolerance
1e-12, up to 1000 iterations), checked by restarting LM from it (``reference_check``: the
largest change of a pose / landmark it makes and the error before / after). Per step, the
newest pose's position error against the reference (RMSE over the steps, and the last step)
and against the truth; ``max_difference_to_batch_fls``: the largest difference of the last
estimate to ``gtsam_batch_fls``'s (pose ``Logmap`` entries, landmark coordinates).

Timing: ``R`` rounds, engines in a rotated order per round, a fresh engine each; per step the
smallest wall and CPU (``time.process_time``) time of the rounds counts (``update`` only). The
rounds must give identical estimates. BLAS is pinned to one thread by the caller's environment
(``OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1``).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gtsam
import numpy as np

from swf_gtsam.simulation.pose3 import Pose3Stream, pose3_stream
from swf_gtsam.window.smoother import SlidingWindowSmoother

ENGINES = ("std", "pl", "oc", "gtsam_batch_fls", "gtsam_incremental_fls", "isam2", "isam2_iterated")


class _Isam2:
    """``gtsam.ISAM2`` fed the stream: values of keys it already holds are left out."""

    def __init__(self, params: gtsam.ISAM2Params | None = None, extra_updates: int = 0) -> None:
        self.isam = gtsam.ISAM2(params or gtsam.ISAM2Params())
        self.extra_updates = extra_updates
        self.known: set[int] = set()

    def update(self, graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, _: Any) -> None:
        fresh = gtsam.Values()
        for key in values.keys():
            if key not in self.known:
                fresh.insert(
                    key, values.atPose3(key) if _is_pose(values, key) else values.atPoint3(key)
                )
                self.known.add(key)
        self.isam.update(graph, fresh)
        for _ in range(self.extra_updates):
            self.isam.update()

    def calculateEstimate(self) -> gtsam.Values:  # noqa: N802 - GTSAM's name
        return self.isam.calculateEstimate()


def _is_pose(values: gtsam.Values, key: int) -> bool:
    try:
        values.atPose3(key)
    except RuntimeError:
        return False
    return True


def _makers(lag: float) -> dict[str, Callable[[], Any]]:
    lm = gtsam.LevenbergMarquardtParams
    return {
        "std": lambda: SlidingWindowSmoother(lag, lm(), linearization="std"),
        "pl": lambda: SlidingWindowSmoother(lag, lm(), linearization="pl"),
        "oc": lambda: SlidingWindowSmoother(lag, lm(), linearization="oc"),
        "gtsam_batch_fls": lambda: gtsam.BatchFixedLagSmoother(lag, lm()),
        "gtsam_incremental_fls": lambda: gtsam.IncrementalFixedLagSmoother(lag),
        "isam2": _Isam2,
        "isam2_iterated": lambda: _Isam2(_relinearize_every_step(), extra_updates=2),
    }


def _relinearize_every_step() -> gtsam.ISAM2Params:
    params = gtsam.ISAM2Params()
    params.relinearizeSkip = 1
    params.setRelinearizeThreshold(0.01)
    return params


def _stamps(name: str, stamps: dict[int, float]) -> Any:
    if not name.startswith("gtsam"):
        return stamps
    out = gtsam.FixedLagSmootherKeyTimestampMap()
    for key, t in stamps.items():
        out.insert((key, t))
    return out


def run_engine(name: str, data: Pose3Stream, lag: float) -> dict[str, Any]:
    """Per-step wall / CPU time, the newest pose's position per step and the last estimate."""
    engine = _makers(lag)[name]()
    wall, cpu, newest = [], [], []
    for i, step in enumerate(data.steps):
        stamps = _stamps(name, step.timestamps)
        start, start_cpu = time.perf_counter(), time.process_time()
        engine.update(step.graph, step.values, stamps)
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
        newest.append(
            np.asarray(engine.calculateEstimate().atPose3(gtsam.symbol("x", i)).translation())
        )
    return {
        "wall": wall,
        "cpu": cpu,
        "newest": np.array(newest),
        "last": engine.calculateEstimate(),
    }


def reference(data: Pose3Stream) -> tuple[gtsam.Values, dict[str, float]]:
    """GTSAM's LM on the whole graph to convergence, and its check (module docstring)."""
    graph, initial = gtsam.NonlinearFactorGraph(), gtsam.Values()
    for step in data.steps:
        graph.push_back(step.graph)
        for key in step.values.keys():
            if not initial.exists(key):
                if _is_pose(step.values, key):
                    initial.insert(key, step.values.atPose3(key))
                else:
                    initial.insert(key, step.values.atPoint3(key))
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(1e-12)
    params.setAbsoluteErrorTol(1e-12)
    params.setMaxIterations(1000)
    ref = gtsam.LevenbergMarquardtOptimizer(graph, initial, params).optimize()
    again = gtsam.LevenbergMarquardtOptimizer(graph, ref, params).optimize()
    check = {
        "error_at_reference": float(graph.error(ref)),
        "error_after_restart": float(graph.error(again)),
        "largest_change_on_restart": largest_difference(again, ref),
        "error_at_initial": float(graph.error(initial)),
    }
    return ref, check


def largest_difference(a: gtsam.Values, b: gtsam.Values) -> float:
    """Largest pose ``Logmap`` entry / landmark coordinate difference over ``b``'s keys."""
    worst = 0.0
    for key in b.keys():
        if not a.exists(key):
            return float("inf")
        if _is_pose(b, key):
            d = np.abs(gtsam.Pose3.Logmap(a.atPose3(key).between(b.atPose3(key)))).max()
        else:
            d = np.abs(a.atPoint3(key) - b.atPoint3(key)).max()
        worst = max(worst, float(d))
    return worst


def bench(steps: int, repeats: int, lag: float, out: Path) -> dict[str, Any]:
    """All engines, ``repeats`` rounds; writes ``bench.json`` and ``bench.md`` into ``out``."""
    data = pose3_stream(steps, n_landmarks=30, landmark_lag=lag)
    ref, check = reference(data)
    ref_newest = np.array(
        [np.asarray(ref.atPose3(gtsam.symbol("x", i)).translation()) for i in range(steps)]
    )
    truth = np.array(
        [np.asarray(data.poses[gtsam.symbol("x", i)].translation()) for i in range(steps)]
    )
    rounds: dict[str, list[dict[str, Any]]] = {n: [] for n in ENGINES}
    for r in range(repeats):
        order = ENGINES[r % len(ENGINES) :] + ENGINES[: r % len(ENGINES)]
        for name in order:
            rounds[name].append(run_engine(name, data, lag))
    result: dict[str, Any] = {
        "data": "pose3",
        "steps": steps,
        "lag": lag,
        "repeats": repeats,
        "reference_check": check,
        "engines": {},
    }
    for name in ENGINES:
        runs = rounds[name]
        for other in runs[1:]:
            if not np.array_equal(other["newest"], runs[0]["newest"]):
                raise RuntimeError(f"{name}: rounds gave different estimates")
        wall = np.min([run["wall"] for run in runs], axis=0)
        cpu = np.min([run["cpu"] for run in runs], axis=0)
        newest = runs[0]["newest"]
        err_ref = np.linalg.norm(newest - ref_newest, axis=1)
        err_truth = np.linalg.norm(newest - truth, axis=1)
        result["engines"][name] = {
            "wall_median_ms": 1e3 * float(np.median(wall)),
            "cpu_median_ms": 1e3 * float(np.median(cpu)),
            "wall_total_s": float(wall.sum()),
            "rmse_newest_vs_reference_m": float(np.sqrt(np.mean(err_ref**2))),
            "last_newest_vs_reference_m": float(err_ref[-1]),
            "rmse_newest_vs_truth_m": float(np.sqrt(np.mean(err_truth**2))),
            "max_difference_to_batch_fls": largest_difference(
                runs[0]["last"], rounds["gtsam_batch_fls"][0]["last"]
            ),
        }
    base = result["engines"]["gtsam_batch_fls"]
    for row in result["engines"].values():
        row["cpu_ratio_to_batch_fls"] = row["cpu_median_ms"] / base["cpu_median_ms"]
        row["wall_ratio_to_batch_fls"] = row["wall_median_ms"] / base["wall_median_ms"]
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench.json").write_text(json.dumps(result, indent=2, sort_keys=True) + "\n")
    (out / "bench.md").write_text(markdown(result))
    return result


def markdown(result: dict[str, Any]) -> str:
    """The result as a table (per engine: cost and accuracy)."""
    lines = [
        f"# Pose3 stream, {result['steps']} steps, lag {result['lag']:g}, "
        f"{result['repeats']} rounds",
        "",
        "reference check: "
        + ", ".join(f"{k} {v:.3g}" for k, v in result["reference_check"].items()),
        "",
        "| engine | wall ms | CPU ms | CPU / batch_fls | RMSE newest vs ref (m) | last vs ref (m) "
        "| RMSE vs truth (m) | last estimate vs batch_fls |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, row in result["engines"].items():
        lines.append(
            f"| {name} | {row['wall_median_ms']:.3g} | {row['cpu_median_ms']:.3g} | "
            f"{row['cpu_ratio_to_batch_fls']:.3g}x | {row['rmse_newest_vs_reference_m']:.3g} | "
            f"{row['last_newest_vs_reference_m']:.3g} | {row['rmse_newest_vs_truth_m']:.3g} | "
            f"{row['max_difference_to_batch_fls']:.3g} |"
        )
    return "\n".join(lines) + "\n"
