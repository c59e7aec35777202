"""Our sliding-window smoother against iSAM2 and GTSAM's fixed-lag smoothers, on one stream.

Run: ``python benchmarks/bench_isam2.py --data sim|victoria-park|victoria-park-full|utias
--out DIR`` (with ``PYTHONPATH=.`` from a checkout: the script's own folder, not the current
one, comes first on ``sys.path``). ``--data pose3``: the 3D row (a Pose3 stream of GTSAM
factors; ``benchmarks/isam2_pose3.py`` describes its engines and reference).

Every estimator sees the **same stream**, step by step, with the same landmark front end
(:class:`~swf_gtsam.front_end.LandmarkFrontEnd`, window = our pose window), and computes
the initial values of new poses (odometry) and entering landmarks (triangulation) from its own
estimates, as :mod:`swf_gtsam.experiments.runner` does:

- ``isam2``: ``gtsam.ISAM2`` (default parameters), full smoothing: nothing is marginalized, so
  each landmark enters once and every later observation is a factor on it;
- ``gtsam_batch_fls`` / ``gtsam_incremental_fls``: ``gtsam.BatchFixedLagSmoother`` (LM, at
  most the same iterations and relative tolerance as ours) and
  ``gtsam.IncrementalFixedLagSmoother``, one time unit per step, lag ``max_poses - 1`` so that
  they hold the same ``max_poses`` poses as our window (GTSAM drops keys with
  ``t < t_newest - lag``); a landmark's timestamp is the last step it was observed at; no
  landmark cap. Both use GTSAM's default Cholesky; if it raises (``IndeterminantLinearSystem``
  on the simulated stream's poorly conditioned 10-degree-bearing windows) the run is repeated
  with QR, and ``bench.md`` says which was used;
- ``gtsam_batch_fls_keep`` / ``gtsam_incremental_fls_keep``: the same smoothers, lag 19, with
  every landmark they hold re-stamped at every step, so that no landmark expires: poses leave
  the window, landmarks stay, and a re-observation is a factor on the same key (a loop
  closure). The peers of a window that keeps its map (issue 17);
- ``std`` / ``pl`` / ``oc``: our :class:`~swf_gtsam.SlidingWindowSmoother` through
  :func:`~swf_gtsam.experiments.runner.run_smoother` (default :class:`WindowConfig`: 20 poses,
  10 landmarks);
- ``batch``: the batch MAP reference as the ``dataset`` command builds it
  (:func:`~swf_gtsam.experiments.reference.batch_reference`: re-solved every ``batch_every``
  steps while the data is added, then solved to convergence); its step times include the
  re-solves. Its row's RMSE is that of its final solution of every pose. The reference is
  checked against GTSAM's Levenberg-Marquardt started from it
  (:func:`~swf_gtsam.reference_check.check_reference`; ``reference_check`` in ``bench.json``).

GTSAM's estimators get native factors: ``PriorFactorPose2`` on the first pose,
``BetweenFactorPose2`` from the odometry ``u`` and covariance ``Q``, ``BearingFactor2D`` /
``BearingRangeFactor2D`` / ``RangeFactor2D``. A sensor offset (UTIAS) is folded into the
measurement: the bearing-range of the landmark seen from the robot origin, covariance
propagated to first order (native GTSAM factors have no sensor offset).

**Re-observed marginalized landmarks.** GTSAM's fixed-lag smoothers raise on a factor that
touches a marginalized key. They get what our smoother does: the front end of that estimator is
told which landmarks it marginalized; a later observation starts a new *track*, initialized
anew by the front end, and enters under a new key (``l`` with index ``track * 10^6 + id``) with
a fresh initial value from the estimator's own poses. The old track's information stays in the
marginal factor, no loop is closed, nothing is double counted: the same data and the same
information structure as our smoother's new tracks.

Timing: each estimator runs in its own spawned subprocess (BLAS pinned to 1 thread, as the Monte
Carlo study does), first on a warm-up prefix of the stream with a fresh instance, then timed on
the whole stream; only the ``update`` call is timed (for ours, what
:func:`run_smoother` records). Peak memory is the subprocess' ``ru_maxrss``. Accuracy is the RMSE
of the newest pose's position at every step against the ground truth, or against the final
batch MAP trajectory where there is none (Victoria Park).

With ``--repeats R`` (default 3) every estimator runs ``R`` times, in an order rotated per round;
per step the smallest wall and CPU time of the rounds counts (as ``timeit`` takes the minimum):
on a shared 2-core machine a single round picks up other processes' load, and which estimator
it hits is luck. The rounds must give identical estimates, else the entry is an error.

**Lockstep and replays.** Runs in separate processes follow each other by seconds to
minutes, and the shared machine's speed drifts by 10-25% over that time, so a ratio of two of
them carries that drift. Our three policies are therefore also timed side by side in one process
(:func:`~swf_gtsam.experiments.runner.run_estimators`: per step, one ``update`` of each, each
timed), ``R`` times; per step the smallest time counts. Every step of every policy sees the
same machine, so their ratios (``lockstep`` in ``bench.json``, the ``lockstep:`` rows of
``bench.md``) do not depend on when each ran. Both measurements are reported. The growth of
the step cost (last / first 10% of the steps) is measured apart in time within any run; the
``replay:`` rows time both segments alternately from copies of the smoother
(:func:`replay_child`), so that the drift falls on both alike.
"""

from __future__ import annotations

import argparse
import copy
import json
import multiprocessing as mp
import os
import resource
import sys
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from concurrent.futures import ProcessPoolExecutor
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gtsam
import numpy as np

from swf_gtsam.errors import SwfError
from swf_gtsam.experiments.runner import (
    WindowConfig,
    landmark_key,
    pose_key,
    run_estimators,
    run_smoother,
)
from swf_gtsam.front_end import EnteringLandmark, LandmarkFrontEnd
from swf_gtsam.geometry import apply_odometry
from swf_gtsam.stream import MeasurementKind, Observation, Stream
from swf_gtsam.window.map import parse_map_size

ESTIMATORS = (
    "isam2",
    "gtsam_batch_fls",
    "gtsam_incremental_fls",
    "gtsam_batch_fls_keep",
    "gtsam_incremental_fls_keep",
    "std",
    "pl",
    "oc",
    "inv",
    "batch",
)
#: GTSAM's fixed-lag smoothers, each also run keeping every landmark (suffix ``_keep``).
KEEP = "_keep"
WARMUP_STEPS = 60
_BLAS_ENV = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
#: Index offset per landmark track for the re-keyed tracks of GTSAM's fixed-lag smoothers.
TRACK_STRIDE = 1_000_000


# ---------------------------------------------------------------------------------- data


def load_stream(data: str, steps: int | None) -> Stream:
    """The benchmark stream: the paper's simulation, Victoria Park (first half or all), UTIAS."""
    if data == "sim":
        from swf_gtsam.simulation import SimulationConfig, simulate

        return simulate(SimulationConfig(n_steps=steps or 1000, seed=0))
    if data in ("victoria-park", "victoria-park-full"):
        from swf_gtsam.datasets import load_victoria_park

        return load_victoria_park(half=data == "victoria-park", max_steps=steps)
    if data == "utias":
        from swf_gtsam.datasets.utias import UTIAS_SLICE, load_utias, resolve_utias_path

        try:
            path = resolve_utias_path(None)
        except Exception:  # noqa: BLE001 - fall back to the slice shipped with the package
            path = UTIAS_SLICE
        stream = load_utias(path)
        if steps is not None:
            stream = _truncate(stream, steps)
        return stream
    raise SystemExit(f"unknown --data {data!r}; use sim, victoria-park(-full) or utias")


def _truncate(stream: Stream, steps: int) -> Stream:
    from dataclasses import replace

    return replace(stream, steps=stream.steps[:steps])


def bench_config(map_size: int | None = 0) -> WindowConfig:
    """The window settings of every estimator here: :class:`WindowConfig`'s defaults.

    ``map_size``: the map landmarks our windows keep (``--map-size``; 0: none, None: all).
    """
    return WindowConfig(map_size=map_size)


# ---------------------------------------------------------------------------------- GTSAM


def _gtsam_landmark_key(landmark_id: int, track: int) -> int:
    return int(gtsam.symbol("l", track * TRACK_STRIDE + landmark_id))


def _noise(cov: np.ndarray) -> gtsam.noiseModel.Base:
    return gtsam.noiseModel.Gaussian.Covariance(np.atleast_2d(np.asarray(cov, dtype=float)))


def native_measurement(pose: int, point: int, obs: Observation) -> gtsam.NonlinearFactor:
    """The native GTSAM factor of one observation (sensor offset folded into the measurement)."""
    z = np.asarray(obs.z, dtype=float)
    R = np.atleast_2d(np.asarray(obs.R, dtype=float))
    d = np.asarray(obs.sensor_offset, dtype=float)
    kind = MeasurementKind(obs.kind)
    if np.any(d != 0.0):
        if kind is not MeasurementKind.BEARING_RANGE:
            raise NotImplementedError(f"sensor offset with {kind.value} measurements")
        b, r = z
        p = d + r * np.array([np.cos(b), np.sin(b)])
        q = float(p @ p)
        p_D_z = np.array([[-r * np.sin(b), np.cos(b)], [r * np.cos(b), np.sin(b)]])
        z_D_p = np.array([[-p[1] / q, p[0] / q], p / np.sqrt(q)])
        jac = z_D_p @ p_D_z
        z = np.array([np.arctan2(p[1], p[0]), np.sqrt(q)])
        R = jac @ R @ jac.T
    if kind is MeasurementKind.BEARING:
        return gtsam.BearingFactor2D(pose, point, gtsam.Rot2.fromAngle(float(z[0])), _noise(R))
    if kind is MeasurementKind.BEARING_RANGE:
        return gtsam.BearingRangeFactor2D(
            pose, point, gtsam.Rot2.fromAngle(float(z[0])), float(z[1]), _noise(R)
        )
    if kind is MeasurementKind.RANGE:
        return gtsam.RangeFactor2D(pose, point, float(z[0]), _noise(R))
    raise NotImplementedError(f"no native GTSAM factor for {kind.value}")


class GtsamEstimator:
    """A GTSAM estimator fed step by step (iSAM2 or one of the fixed-lag smoothers)."""

    def __init__(self, name: str, config: WindowConfig, factorization: str = "CHOLESKY") -> None:
        self.name = name
        self.lag = float(config.max_poses - 1)
        #: re-stamp every held landmark at every step, so that none expires
        self.keep_landmarks = name.endswith(KEEP)
        engine = name.removesuffix(KEEP)
        isam_params = gtsam.ISAM2Params()
        isam_params.setFactorization(factorization)
        if name == "isam2":
            self.engine: Any = gtsam.ISAM2(isam_params)
        elif engine == "gtsam_batch_fls":
            params = gtsam.LevenbergMarquardtParams()
            params.setMaxIterations(config.iterations)
            params.setRelativeErrorTol(1e-6)
            params.setAbsoluteErrorTol(0.0)
            params.setLinearSolverType(f"MULTIFRONTAL_{factorization}")
            self.engine = gtsam.BatchFixedLagSmoother(self.lag, params)
        elif engine == "gtsam_incremental_fls":
            self.engine = gtsam.IncrementalFixedLagSmoother(self.lag, isam_params)
        else:
            raise ValueError(name)
        self.fixed_lag = name != "isam2"
        self.active: set[int] = set()

    def update(
        self,
        graph: gtsam.NonlinearFactorGraph,
        values: gtsam.Values,
        stamps: Mapping[int, float],
    ) -> None:
        """One update (the timed call)."""
        if self.fixed_lag:
            ts = gtsam.FixedLagSmootherKeyTimestampMap()
            for key, t in stamps.items():
                ts.insert((key, t))
            self.engine.update(graph, values, ts)
        else:
            self.engine.update(graph, values)

    def estimate(self) -> gtsam.Values:
        """The current estimate (window or full)."""
        return self.engine.calculateEstimate()


def run_gtsam(
    stream: Stream, name: str, config: WindowConfig, factorization: str = "CHOLESKY"
) -> dict[str, Any]:
    """Feed the stream to a GTSAM estimator; per-step times and newest-pose estimates."""
    est = GtsamEstimator(name, config, factorization)
    front_end = LandmarkFrontEnd(window=config.max_poses)
    n = len(stream)
    times = np.zeros(n)
    cpu = np.zeros(n)
    latest = np.full((n, 3), np.nan)
    poses: dict[int, np.ndarray] = {}
    keys: dict[int, int] = {}  # landmark id -> key of its current track
    tracks: set[int] = set()  # every landmark key inserted
    start = time.perf_counter()
    for k, step in enumerate(stream.steps):
        fe = front_end.process(step)
        graph = gtsam.NonlinearFactorGraph()
        values = gtsam.Values()
        stamps: dict[int, float] = {pose_key(k): float(k)}
        if k == 0:
            pose = np.asarray(stream.initial_pose, dtype=float)
            graph.add(
                gtsam.PriorFactorPose2(
                    pose_key(0),
                    gtsam.Pose2(*pose),
                    gtsam.noiseModel.Diagonal.Sigmas(np.asarray(stream.initial_pose_sigma)),
                )
            )
        else:
            assert step.odometry is not None
            pose = apply_odometry(poses[k - 1], step.odometry.u)
            graph.add(
                gtsam.BetweenFactorPose2(
                    pose_key(k - 1),
                    pose_key(k),
                    gtsam.Pose2(*np.asarray(step.odometry.u, dtype=float)),
                    _noise(step.odometry.Q),
                )
            )
        values.insert(pose_key(k), gtsam.Pose2(*pose))
        poses[k] = pose
        entering: list[EnteringLandmark] = list(fe.entering)
        for e in entering:
            key = (
                _gtsam_landmark_key(e.landmark_id, e.track)
                if est.fixed_lag
                else landmark_key(e.landmark_id)
            )
            keys[e.landmark_id] = key
            tracks.add(key)
            x = e.initial_value(poses[e.anchor])  # the anchor is step k
            values.insert(key, np.asarray(x, dtype=float))
            for i, obs in e.earlier:
                if i in poses:
                    graph.add(native_measurement(pose_key(i), key, obs))
                    stamps[key] = float(i)
        for obs in fe.observations:
            key = keys[obs.landmark_id]
            graph.add(native_measurement(pose_key(k), key, obs))
            stamps[key] = float(k)
        if est.keep_landmarks:
            stamps.update((key, float(k)) for key in keys.values())
        c0, t0 = time.process_time(), time.perf_counter()
        try:
            est.update(graph, values, stamps)
        except RuntimeError as exc:
            raise StepError(k, str(exc).strip().splitlines()[0]) from exc
        times[k] = time.perf_counter() - t0
        cpu[k] = time.process_time() - c0
        estimate = est.estimate()
        if est.fixed_lag:
            for i in list(poses):
                if estimate.exists(pose_key(i)):
                    p = estimate.atPose2(pose_key(i))
                    poses[i] = np.array([p.x(), p.y(), p.theta()])
                else:
                    del poses[i]
            for lid, key in list(keys.items()):
                if not estimate.exists(key):
                    front_end.landmark_marginalized(lid)
                    del keys[lid]
        else:
            for i in range(max(0, k - config.max_poses), k + 1):
                p = estimate.atPose2(pose_key(i))
                poses[i] = np.array([p.x(), p.y(), p.theta()])
            poses.pop(k - config.max_poses - 1, None)
        latest[k] = poses[k]
    wall = time.perf_counter() - start
    return {
        "step_times": times,
        "cpu_times": cpu,
        "latest": latest,
        "wall_s": wall,
        "tracks": len(tracks),
        "landmarks": len({gtsam.Symbol(t).index() % TRACK_STRIDE for t in tracks}),
    }


class StepError(RuntimeError):
    """A GTSAM estimator raised at a step."""

    def __init__(self, step: int, message: str) -> None:
        super().__init__(f"step {step}: {message}")
        self.step = step


def run_gtsam_robust(stream: Stream, name: str, config: WindowConfig) -> dict[str, Any]:
    """Cholesky (GTSAM's default); if it raises (e.g. ``IndeterminantLinearSystem`` on a
    poorly conditioned window), the whole run again with QR, and the note says so."""
    try:
        out = run_gtsam(stream, name, config, "CHOLESKY")
        out["note"] = "Cholesky"
    except StepError as exc:
        out = run_gtsam(stream, name, config, "QR")
        out["note"] = f"QR (Cholesky raised at {exc})"
    return out


# ---------------------------------------------------------------------------------- ours


@contextmanager
def wrapped_update(
    wrap: Callable[[Callable[..., Any]], Callable[..., Any]], method: str = "update"
) -> Iterator[None]:
    """Within the block, ``SlidingWindowSmoother.<method>`` is ``wrap(the plain method)``.

    How the benchmarks observe our smoother inside the runner (timings, recorded inputs).
    """
    from swf_gtsam.window.smoother import SlidingWindowSmoother

    plain = getattr(SlidingWindowSmoother, method)
    setattr(SlidingWindowSmoother, method, wrap(plain))
    try:
        yield
    finally:
        setattr(SlidingWindowSmoother, method, plain)


def run_ours(stream: Stream, policy: str, config: WindowConfig) -> dict[str, Any]:
    """Our smoother through the runner (update times as the runner records them).

    Also records the solver iterations of every update (by wrapping ``update`` in this
    benchmark process), so that a growing step time can be told from a growing iteration count.
    """
    iterations: list[int] = []
    cpu: list[float] = []

    def counted(plain: Callable[..., Any]) -> Callable[..., Any]:
        def update(self: Any, *args: Any, **kwargs: Any) -> Any:
            c0 = time.process_time()
            result = plain(self, *args, **kwargs)
            cpu.append(time.process_time() - c0)
            iterations.append(result.iterations)
            return result

        return update

    with wrapped_update(counted):
        start = time.perf_counter()
        record = run_smoother(stream, policy, config)
        wall = time.perf_counter() - start
    return {
        "step_times": record.step_times,
        "latest": record.pose_estimates,
        "wall_s": wall,
        "iterations": np.asarray(iterations, dtype=float),
        "cpu_times": np.asarray(cpu),
    }


def run_reference(stream: Stream, config: WindowConfig) -> dict[str, Any]:
    """The batch MAP reference as the ``dataset`` command builds it, and its solved ``BatchMap``
    (under ``"_batch"``, for :func:`check_reference`; not sent back from the subprocess)."""
    from swf_gtsam.experiments.reference import batch_reference

    start = time.perf_counter()
    record, batch = batch_reference(stream, config)
    wall = time.perf_counter() - start
    assert record.final_poses is not None
    return {
        "step_times": record.step_times,
        "latest": record.final_poses,
        "trajectory": record.final_poses,
        "final_iterations": record.final_iterations,
        "wall_s": wall,
        "_batch": batch,
    }


def _runner(name: str) -> Callable[[Stream, WindowConfig], dict[str, Any]]:
    if name == "batch":
        return run_reference
    if name in ("std", "pl", "oc", "inv"):
        return lambda s, c: run_ours(s, name, c)
    return lambda s, c: run_gtsam_robust(s, name, c)


def child(name: str, data: str, steps: int | None, map_size: int | None = 0) -> dict[str, Any]:
    """One estimator in its own process: warm-up on a prefix, then the timed run."""
    try:
        stream = load_stream(data, steps)
        config = bench_config(map_size)
        run = _runner(name)
        run(_truncate(stream, min(WARMUP_STEPS, len(stream))), config)
        out = run(stream, config)
        out["peak_mem_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        if "_batch" in out:
            from swf_gtsam.reference_check import check_reference

            out["reference_check"] = check_reference(out.pop("_batch")).as_dict()
        out["error"] = None
        return out
    except Exception:  # noqa: BLE001 - reported in the table, the other estimators go on
        return {"error": traceback.format_exc()}


#: The policies timed side by side in one process.
LOCKSTEP = ("std", "pl", "oc", "inv")


def lockstep_child(
    data: str, steps: int | None, repeats: int, map_size: int | None = 0
) -> dict[str, Any]:
    """Our policies in lockstep in one process: per step the smallest ``update`` time.

    After a warm-up on a prefix, ``repeats`` lockstep runs of :data:`LOCKSTEP` over the whole
    stream; the runs must give identical estimates.
    """
    try:
        stream = load_stream(data, steps)
        config = bench_config(map_size)
        run_estimators(_truncate(stream, min(WARMUP_STEPS, len(stream))), LOCKSTEP, config)
        times: dict[str, list[np.ndarray]] = {p: [] for p in LOCKSTEP}
        first: dict[str, np.ndarray] = {}
        for _ in range(repeats):
            records = run_estimators(stream, LOCKSTEP, config)
            for p, rec in records.items():
                times[p].append(rec.step_times)
                if p not in first:
                    first[p] = rec.pose_estimates
                elif not np.array_equal(first[p], rec.pose_estimates, equal_nan=True):
                    return {"error": f"{p}: estimates differ between lockstep rounds"}
        return {
            "step_times": {p: np.min(np.stack(v), axis=0) for p, v in times.items()},
            "error": None,
        }
    except Exception:  # noqa: BLE001 - reported in bench.md, the rest of the benchmark stands
        return {"error": traceback.format_exc()}


def _end_state(smoother: Any) -> list[np.ndarray]:
    """What a replay must reproduce: the estimates and the marginal prior's information."""
    prior = smoother.marginal_prior()
    estimate = smoother.calculateEstimate()
    keys = sorted(estimate.keys())
    arrays = [np.asarray(smoother.calculateEstimateVector(k)) for k in keys]
    return [np.array(keys, dtype=np.uint64), *arrays] + (
        [] if prior is None else [prior.information, prior.gradient]
    )


def _record_segments(
    stream: Stream, policy: str, config: WindowConfig, segments: Mapping[str, range]
) -> tuple[list[tuple[Any, Any]], dict[str, Any], dict[str, list[np.ndarray]]]:
    """One run of ``policy``: every ``update``'s inputs, a copy of the smoother at the start
    of each segment and its :func:`_end_state` after the segment's last step."""
    inputs: list[tuple[Any, Any]] = []
    starts: dict[str, Any] = {}
    ends: dict[str, list[np.ndarray]] = {}

    def recording(plain: Callable[..., Any]) -> Callable[..., Any]:
        def update(self: Any, *args: Any, **kwargs: Any) -> Any:
            k = len(inputs)
            starts.update(
                {name: copy.deepcopy(self) for name, seg in segments.items() if k == seg.start}
            )
            inputs.append((args, kwargs))
            result = plain(self, *args, **kwargs)
            ends.update(
                {name: _end_state(self) for name, seg in segments.items() if k == seg.stop - 1}
            )
            return result

        return update

    with wrapped_update(recording):
        run_smoother(stream, policy, config)
    return inputs, starts, ends


def replay_child(
    data: str, steps: int | None, rounds: int, map_size: int | None = 0
) -> dict[str, Any]:
    """Our policies' cost of the first and the last 10% of steps, timed interleaved.

    A first-10% median and a last-10% median of one run are measured seconds apart, and the
    machine's drift over those seconds is in their ratio. So each policy runs once while its
    ``update`` inputs are recorded and the smoother is copied at the start of both segments;
    then both segments are replayed from those copies, alternately, ``rounds`` times (per step
    the smallest time counts). A replay must end in the recorded state (bitwise), else the
    entry is an error.
    """
    try:
        stream = load_stream(data, steps)
        config = bench_config(map_size)
        n = len(stream)
        tenth = max(1, n // 10)
        segments = {"first": range(0, tenth), "last": range(n - tenth, n)}
        out: dict[str, dict[str, float]] = {}
        for policy in LOCKSTEP:
            inputs, starts, ends = _record_segments(stream, policy, config, segments)
            times: dict[str, list[np.ndarray]] = {name: [] for name in segments}
            for r in range(rounds):
                for name in ("first", "last") if r % 2 == 0 else ("last", "first"):
                    smoother = copy.deepcopy(starts[name])
                    t = np.zeros(len(segments[name]))
                    for i, k in enumerate(segments[name]):
                        args, kwargs = inputs[k]
                        t0 = time.perf_counter()
                        smoother.update(*args, **kwargs)
                        t[i] = time.perf_counter() - t0
                    reached = _end_state(smoother)
                    if len(reached) != len(ends[name]) or not all(
                        np.array_equal(a, b) for a, b in zip(reached, ends[name], strict=True)
                    ):
                        return {"error": f"{policy}: the {name} replay left the recorded path"}
                    times[name].append(t)
            best = {name: np.min(np.stack(v), axis=0) for name, v in times.items()}
            out[policy] = {
                "first10_median_s": float(np.median(best["first"])),
                "last10_median_s": float(np.median(best["last"])),
            }
        return {"segments": out, "error": None}
    except Exception:  # noqa: BLE001 - reported in bench.md, the rest of the benchmark stands
        return {"error": traceback.format_exc()}


def _medians(t: np.ndarray, prefix: str = "") -> dict[str, float]:
    """The median per-step time, and over the first and the last 10% of the steps."""
    tenth = max(1, len(t) // 10)
    return {
        f"{prefix}step_median_s": float(np.median(t)),
        f"{prefix}first10_median_s": float(np.median(t[:tenth])),
        f"{prefix}last10_median_s": float(np.median(t[-tenth:])),
    }


def lockstep_scores(step_times: Mapping[str, np.ndarray]) -> dict[str, dict[str, float]]:
    """Per policy: the median ``update`` time, and over the first and last 10% of steps."""
    return {p: _medians(t) for p, t in step_times.items()}


def replay_ratios(segments: Mapping[str, Mapping[str, float]]) -> list[tuple[str, float, str]]:
    """Last / first 10% per-step medians of the interleaved replays (:func:`replay_child`)."""
    return [
        (
            f"replay: {p} last10 / first10",
            _ratio(s["last10_median_s"], s["first10_median_s"]),
            "<= 1.2",
        )
        for p, s in segments.items()
    ]


def lockstep_ratios(scores: Mapping[str, Mapping[str, float]]) -> list[tuple[str, float, str]]:
    """The targets on our policies, from the lockstep medians."""
    med = {p: s["step_median_s"] for p, s in scores.items()}
    out = [
        ("lockstep: oc / std", _ratio(med["oc"], med["std"]), "<= 1.10"),
        ("lockstep: pl / std", _ratio(med["pl"], med["std"]), "(reported)"),
    ]
    if "inv" in med:
        out.append(("lockstep: inv / std", _ratio(med["inv"], med["std"]), "<= 1.5"))
    for p, s in scores.items():
        out.append(
            (
                f"lockstep: {p} last10 / first10",
                _ratio(s["last10_median_s"], s["first10_median_s"]),
                "<= 1.2",
            )
        )
    return out


def combine_rounds(rounds: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """One estimator's rounds as one run: per step the smallest wall and CPU time.

    The estimates of every round must be identical (the estimators are deterministic); a round
    that disagrees, or one that failed, makes the whole entry an error.
    """
    failed = [r["error"] for r in rounds if r["error"]]
    if failed:
        return {"error": failed[0]}
    first = dict(rounds[0])
    for other in rounds[1:]:
        if not np.array_equal(other["latest"], first["latest"], equal_nan=True):
            return {"error": "estimates differ between benchmark rounds (not deterministic)"}
    for key in ("step_times", "cpu_times"):
        if all(key in r for r in rounds):
            first[key] = np.min(np.stack([np.asarray(r[key]) for r in rounds]), axis=0)
    first["wall_s"] = min(float(r["wall_s"]) for r in rounds)
    first["peak_mem_mb"] = max(float(r["peak_mem_mb"]) for r in rounds)
    first["rounds"] = len(rounds)
    return first


# ---------------------------------------------------------------------------------- report


@dataclass
class Scores:
    """The bench.json entry of one estimator (iteration fields: ours only, else NaN)."""

    step_median_s: float
    step_p95_s: float
    step_max_s: float
    total_s: float
    first10_median_s: float
    last10_median_s: float
    peak_mem_mb: float
    position_rmse: float
    first10_iterations_mean: float = float("nan")
    last10_iterations_mean: float = float("nan")
    first10_median_s_per_iteration: float = float("nan")
    last10_median_s_per_iteration: float = float("nan")
    cpu_step_median_s: float = float("nan")
    cpu_first10_median_s: float = float("nan")
    cpu_last10_median_s: float = float("nan")


def score(out: Mapping[str, Any], reference: np.ndarray) -> Scores:
    """Timing statistics and the position RMSE of the newest-pose estimates."""
    t = np.asarray(out["step_times"], dtype=float)
    tenth = max(1, len(t) // 10)
    latest = np.asarray(out["latest"], dtype=float)
    err = latest[:, :2] - reference[:, :2]
    ok = np.all(np.isfinite(err), axis=1)
    extra: dict[str, float] = {}
    if "cpu_times" in out and len(out["cpu_times"]) == len(t):
        extra.update(_medians(np.asarray(out["cpu_times"], dtype=float), "cpu_"))
    if "iterations" in out and len(out["iterations"]) == len(t):
        it = np.maximum(np.asarray(out["iterations"], dtype=float), 1.0)
        extra |= {
            "first10_iterations_mean": float(np.mean(it[:tenth])),
            "last10_iterations_mean": float(np.mean(it[-tenth:])),
            "first10_median_s_per_iteration": float(np.median(t[:tenth] / it[:tenth])),
            "last10_median_s_per_iteration": float(np.median(t[-tenth:] / it[-tenth:])),
        }
    return Scores(
        **_medians(t),
        step_p95_s=float(np.percentile(t, 95)),
        step_max_s=float(np.max(t)),
        total_s=float(np.sum(t)),
        peak_mem_mb=float(out["peak_mem_mb"]),
        position_rmse=float(np.sqrt(np.mean(np.sum(err[ok] ** 2, axis=1))))
        if ok.any()
        else float("nan"),
        **extra,
    )


def _ratio(a: float, b: float) -> float:
    return a / b if b > 0 else float("nan")


def markdown(result: Mapping[str, Any], errors: Mapping[str, str]) -> str:
    """The bench.md table and the ratios of the issue's targets."""
    est = result["estimators"]
    ref = "ground truth" if result["reference"] == "truth" else "batch MAP"
    lines = [
        f"# Benchmark: {result['data']} ({result['steps']} steps)",
        "",
        f"Window: {result['window']['max_poses']} poses, {result['window']['max_landmarks']} "
        f"landmarks (ours, map size {result.get('map_size', 0)}); GTSAM fixed-lag smoothers: "
        f"lag {result['gtsam_lag']} (same pose count), no landmark cap; `_keep`: every landmark "
        "re-stamped at every step (none expires). Wall times per `update`, ms (the table); ratios "
        "also on the process CPU time per update (`CPU:` rows); per step the smallest time "
        f"of {result.get('repeats', 1)} rounds; RMSE of the newest "
        f"pose's position vs {ref}, m.",
        "",
        "| estimator | median | p95 | max | total (s) | first 10% | last 10% | last/first "
        "| peak MB | RMSE |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name in ESTIMATORS:
        if name in errors:
            lines.append(f"| {name} | failed | | | | | | | | |")
        if name not in est:  # failed, or not asked for (--estimators)
            continue
        s = est[name]
        lines.append(
            f"| {name} | {1e3 * s['step_median_s']:.3f} | {1e3 * s['step_p95_s']:.3f} | "
            f"{1e3 * s['step_max_s']:.2f} | {s['total_s']:.2f} | "
            f"{1e3 * s['first10_median_s']:.3f} | {1e3 * s['last10_median_s']:.3f} | "
            f"{_ratio(s['last10_median_s'], s['first10_median_s']):.2f} | "
            f"{s['peak_mem_mb']:.0f} | {s['position_rmse']:.3f} |"
        )
    lines += ["", "| ratio (per-step medians) | value | target |", "|---|---|---|"]
    for label, value, target in result["ratios"]:
        lines.append(f"| {label} | {value:.2f} | {target} |")
    if result.get("lockstep"):
        lines += [
            "",
            "Lockstep (our policies side by side in one process, one `update` of each per step; "
            f"per step the smallest of {result.get('repeats', 1)} runs), median per step, ms: "
            + ", ".join(
                f"{p} {1e3 * s['step_median_s']:.3f}" for p, s in result["lockstep"].items()
            )
            + ".",
        ]
    if result.get("replay"):
        lines += [
            "",
            "Replays (the first and the last 10% of the steps timed alternately from copies of "
            f"the smoother, {result.get('repeats', 1)} times each), median per step, ms, "
            "first -> last: "
            + ", ".join(
                f"{p} {1e3 * s['first10_median_s']:.3f} -> {1e3 * s['last10_median_s']:.3f}"
                for p, s in result["replay"].items()
            )
            + ".",
        ]
    check = result.get("reference_check")
    if check:
        lines += [
            "",
            "Batch MAP reference checked against GTSAM (`LevenbergMarquardtOptimizer` on the same "
            f"factors, started from it): {'passed' if check['passed'] else '**FAILED**'}; "
            f"largest position change {check['max_position_change_m']:.3g} m, relative cost "
            f"decrease {check['relative_cost_decrease']:.3g} (cost {check['cost']:.6g} -> "
            f"{check['gtsam_cost']:.6g}, {check['iterations']} LM iterations); final solve "
            f"{result.get('reference_final_iterations', '?')} Gauss-Newton iterations.",
        ]
    if result.get("notes"):
        lines += ["", "GTSAM linear solver:", ""]
        lines += [f"- `{name}`: {note}" for name, note in result["notes"].items()]
    if errors:
        lines += ["", "Failed estimators:", ""]
        for name, tb in errors.items():
            last = [ln for ln in tb.strip().splitlines() if "Error" in ln] or ["?"]
            lines.append(f"- `{name}`: {last[-1]}")
    return "\n".join(lines) + "\n"


def ratios(est: Mapping[str, Mapping[str, float]]) -> list[tuple[str, float, str]]:
    """The issue's target ratios (NaN where an estimator failed)."""

    def get(name: str, field: str) -> float:
        return float(est[name][field]) if name in est else float("nan")

    out = [
        (
            "oc / gtsam_batch_fls",
            _ratio(get("oc", "step_median_s"), get("gtsam_batch_fls", "step_median_s")),
            "<= 3",
        ),
        ("oc / std", _ratio(get("oc", "step_median_s"), get("std", "step_median_s")), "<= 1.10"),
        ("inv / std", _ratio(get("inv", "step_median_s"), get("std", "step_median_s")), "<= 1.5"),
        (
            "oc / gtsam_batch_fls_keep",
            _ratio(get("oc", "step_median_s"), get("gtsam_batch_fls_keep", "step_median_s")),
            "(reported)",
        ),
    ]
    for name in (
        "std",
        "pl",
        "oc",
        "isam2",
        "gtsam_batch_fls",
        "gtsam_incremental_fls",
        "gtsam_batch_fls_keep",
        "gtsam_incremental_fls_keep",
    ):
        target = "<= 1.2" if name in ("std", "pl", "oc") else "(growth, reported)"
        out.append(
            (
                f"{name} last10 / first10",
                _ratio(get(name, "last10_median_s"), get(name, "first10_median_s")),
                target,
            )
        )
    for name in ("std", "pl", "oc"):
        out.append(
            (
                f"{name} last10 / first10 per solver iteration (iterations {get(name, 'first10_iterations_mean'):.1f} -> {get(name, 'last10_iterations_mean'):.1f})",  # noqa: E501
                _ratio(
                    get(name, "last10_median_s_per_iteration"),
                    get(name, "first10_median_s_per_iteration"),
                ),
                "(cost per iteration)",
            )
        )
    # CPU time of the process per update (time.process_time): far less sensitive than wall
    # time to other jobs sharing the cores
    out += [
        (
            "CPU: oc / gtsam_batch_fls",
            _ratio(get("oc", "cpu_step_median_s"), get("gtsam_batch_fls", "cpu_step_median_s")),
            "<= 3",
        ),
        (
            "CPU: oc / std",
            _ratio(get("oc", "cpu_step_median_s"), get("std", "cpu_step_median_s")),
            "<= 1.10",
        ),
    ]
    for name in ("std", "pl", "oc"):
        out.append(
            (
                f"CPU: {name} last10 / first10",
                _ratio(get(name, "cpu_last10_median_s"), get(name, "cpu_first10_median_s")),
                "<= 1.2",
            )
        )
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--data",
        choices=("sim", "victoria-park", "victoria-park-full", "utias", "pose3"),
        default="sim",
    )
    parser.add_argument("--out", required=True, type=Path)
    parser.add_argument("--steps", type=int, default=None, help="use the first N steps")
    parser.add_argument("--estimators", default=",".join(ESTIMATORS), help="comma-separated subset")
    parser.add_argument(
        "--repeats",
        type=int,
        default=3,
        help="rounds over all estimators; per step the least disturbed (smallest) time counts",
    )
    parser.add_argument(
        "--map-size",
        default="0",
        help="map landmarks our windows keep (N, or 'all' for no limit; 0: the paper's window)",
    )
    parser.add_argument(
        "--lag", type=float, default=10.0, help="--data pose3: the smoothers' lag (time units)"
    )
    args = parser.parse_args(argv)
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    if args.data == "pose3":  # the 3D row: its own engines and reference (isam2_pose3.py)
        import isam2_pose3

        result = isam2_pose3.bench(args.steps or 100, args.repeats, args.lag, args.out)
        print(isam2_pose3.markdown(result), end="")
        return 0
    try:
        map_size = parse_map_size(args.map_size)
    except SwfError as exc:
        parser.error(f"--map-size: {exc}")
    names = [n for n in args.estimators.split(",") if n]
    for name in names:
        if name not in ESTIMATORS:
            parser.error(f"unknown estimator {name!r}")
    if "batch" not in names:
        names.append("batch")
    args.out.mkdir(parents=True, exist_ok=True)
    stream = load_stream(args.data, args.steps)
    config = bench_config(map_size)
    for var in _BLAS_ENV:  # spawned children read it before importing numpy
        os.environ[var] = "1"
    runs: dict[str, list[dict[str, Any]]] = {n: [] for n in names}
    ctx = mp.get_context("spawn")
    order = ["batch"] + [n for n in names if n != "batch"]
    for r in range(args.repeats):
        # rotate the order per round so that no estimator always runs first or last
        for name in order[r % len(order) :] + order[: r % len(order)]:
            print(f"[bench] round {r + 1}/{args.repeats}: {name} ...", file=sys.stderr, flush=True)
            with ProcessPoolExecutor(max_workers=1, mp_context=ctx) as pool:
                job = pool.submit(child, name, args.data, args.steps, map_size)
                runs[name].append(job.result())
            if runs[name][-1]["error"]:
                print(runs[name][-1]["error"], file=sys.stderr)
    outputs = {n: combine_rounds(runs[n]) for n in order}
    errors = {n: o["error"] for n, o in outputs.items() if o["error"]}
    lockstep: dict[str, Any] = {}
    replays: dict[str, Any] = {}
    if all(p in names for p in LOCKSTEP):
        print(
            f"[bench] lockstep {'/'.join(LOCKSTEP)} x {args.repeats} ...",
            file=sys.stderr,
            flush=True,
        )
        with ProcessPoolExecutor(max_workers=1, mp_context=ctx) as pool:
            side = pool.submit(
                lockstep_child, args.data, args.steps, args.repeats, map_size
            ).result()
        if side["error"]:
            errors["lockstep"] = side["error"]
        else:
            lockstep = lockstep_scores(side["step_times"])
        print(
            f"[bench] replays of the first and last 10% x {args.repeats} ...",
            file=sys.stderr,
            flush=True,
        )
        with ProcessPoolExecutor(max_workers=1, mp_context=ctx) as pool:
            replay = pool.submit(
                replay_child, args.data, args.steps, args.repeats, map_size
            ).result()
        if replay["error"]:
            errors["replay"] = replay["error"]
        else:
            replays = replay["segments"]
    if stream.has_ground_truth:
        reference, ref_name = stream.true_poses(), "truth"
    elif "batch" not in errors:
        reference, ref_name = outputs["batch"]["trajectory"], "batch"
    else:
        reference, ref_name = np.full((len(stream), 3), np.nan), "none"
    estimators = {n: score(o, reference).__dict__ for n, o in outputs.items() if not o["error"]}
    result: dict[str, Any] = {
        "data": args.data,
        "steps": len(stream),
        "window": config.as_dict(),
        "gtsam_lag": config.max_poses - 1,
        "map_size": map_size,
        "repeats": args.repeats,
        "reference": ref_name,
        "reference_check": outputs["batch"].get("reference_check")
        if "batch" not in errors
        else None,
        "reference_final_iterations": outputs["batch"].get("final_iterations")
        if "batch" not in errors
        else None,
        "estimators": {n: estimators[n] for n in ESTIMATORS if n in estimators},
        "wall_s": {n: float(o["wall_s"]) for n, o in outputs.items() if not o["error"]},
        "notes": {n: o["note"] for n, o in outputs.items() if o.get("note")},
        "errors": errors,
    }
    result["lockstep"] = lockstep
    result["replay"] = replays
    result["ratios"] = (
        ratios(result["estimators"])
        + (lockstep_ratios(lockstep) if lockstep else [])
        + (replay_ratios(replays) if replays else [])
    )
    (args.out / "bench.json").write_text(json.dumps(result, indent=2) + "\n")
    (args.out / "bench.md").write_text(markdown(result, errors))
    from swf_gtsam.plotting import save_step_times

    save_step_times(
        {n: outputs[n]["step_times"] for n in ESTIMATORS if n in estimators and n != "batch"},
        args.out,
        "step_time.png",
    )
    print((args.out / "bench.md").read_text())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
