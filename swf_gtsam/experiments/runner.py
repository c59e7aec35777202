"""Feed a :class:`~swf_gtsam.stream.Stream` to an estimator, step by step, and record it.

One policy-independent front end (:class:`~swf_gtsam.initialization.LandmarkFrontEnd`) decides
when landmarks enter; each estimator computes the initial value of an entering landmark from its
own pose estimates. Pose ``k`` has key ``x k``, landmark ``i`` key ``l i``; the first pose gets a
prior at ``stream.initial_pose`` with ``stream.initial_pose_sigma``.

Recorded per step: the latest pose's estimate and marginal covariance (GTSAM's local frame), the
update time; per landmark track: the estimate and covariance of the last window it was in.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gtsam
import numpy as np

from swf_gtsam.batch import BatchMap
from swf_gtsam.errors import ConfigurationError
from swf_gtsam.factors import (
    OdometryFactor,
    PlanarFactor,
    PriorFactor,
    StateKind,
    measurement_factor,
)
from swf_gtsam.initialization import FrontEndStep, LandmarkFrontEnd
from swf_gtsam.simulation.motion import apply_odometry
from swf_gtsam.stream import Observation, Stream
from swf_gtsam.window.smoother import SlidingWindowSmoother

__all__ = [
    "WindowConfig",
    "RunRecord",
    "pose_key",
    "landmark_key",
    "run_smoother",
    "run_batch",
    "make_smoother",
]


def pose_key(k: int) -> int:
    """Key of pose ``k``: ``x k``."""
    return int(gtsam.symbol("x", k))


def landmark_key(landmark_id: int) -> int:
    """Key of landmark ``i``: ``l i``."""
    return int(gtsam.symbol("l", landmark_id))


@dataclass(frozen=True)
class WindowConfig:
    """Window and solver settings shared by the three policies (design page section 8).

    Attributes:
        max_poses: poses in the window (paper: 20).
        max_landmarks: active landmarks at most (paper: 10).
        min_old_landmarks: old landmarks that stay when landmarks must go (paper: 2).
        old_landmark_rule: ``"with_prior"`` (default) or ``"earliest"``.
        iterations: solver iterations per step at most.
        max_step: step limit per iteration (m / rad): no position moves more than 1 m.
        solver: ``"lm"`` (Levenberg-Marquardt, the default: a step is kept only if it lowers
            the error) or ``"gn"`` (Gauss-Newton, the design page's and the paper's choice).
            With Gauss-Newton the PL/OC windows stopped at the iteration cap in 16% of the steps
            (LM: 4%) and their NEES means were several times larger; see the README.
        batch_every: batch MAP re-solves every this many steps (scored at those steps).
        batch_iterations: Gauss-Newton iterations per batch re-solve at most.
    """

    max_poses: int = 20
    max_landmarks: int | None = 10
    min_old_landmarks: int = 2
    old_landmark_rule: str = "with_prior"
    iterations: int = 10
    max_step: float | None = 1.0
    solver: str = "lm"
    batch_every: int = 25
    batch_iterations: int = 20

    def as_dict(self) -> dict[str, Any]:
        """The settings as plain data (for results.json)."""
        return dict(self.__dict__)


@dataclass
class RunRecord:
    """One estimator on one stream.

    ``pose_estimates``/``pose_covariances`` are NaN at steps that were not scored (batch MAP is
    scored only where it re-solved). ``tracks`` maps ``(landmark id, track)`` to the estimate and
    covariance of the last window the track was in. ``final_poses`` (batch MAP only) is the
    final solution for every pose, ``(n, 3)``, after ``final_iterations`` Gauss-Newton
    iterations of the last solve.
    """

    name: str
    pose_estimates: np.ndarray
    pose_covariances: np.ndarray
    step_times: np.ndarray
    tracks: dict[tuple[int, int], tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    marginalized: list[tuple[int, ...]] = field(default_factory=list)
    wall_time_s: float = 0.0
    final_poses: np.ndarray | None = None
    final_iterations: int = 0


def make_smoother(policy: str, config: WindowConfig) -> SlidingWindowSmoother:
    """The window smoother of a policy with the shared settings."""
    if config.solver not in ("gn", "lm"):
        raise ConfigurationError(f"solver must be 'gn' or 'lm', got {config.solver!r}")
    params = (
        gtsam.GaussNewtonParams() if config.solver == "gn" else gtsam.LevenbergMarquardtParams()
    )
    params.setMaxIterations(config.iterations)
    params.setRelativeErrorTol(1e-6)
    params.setAbsoluteErrorTol(0.0)
    return SlidingWindowSmoother(
        None,
        params,
        max_poses=config.max_poses,
        max_landmarks=config.max_landmarks,
        min_old_landmarks=config.min_old_landmarks,
        old_landmark_rule=config.old_landmark_rule,
        linearization=policy,
        max_step=config.max_step,
    )


def _observation_factor(pose_k: int, obs: Observation) -> PlanarFactor:
    return measurement_factor(
        obs.kind, pose_key(pose_k), landmark_key(obs.landmark_id), obs.z, obs.R, obs.sensor_offset
    )


def _step_inputs(
    stream: Stream,
    k: int,
    fe: FrontEndStep,
    poses: dict[int, np.ndarray],
    has_pose: Any,
) -> tuple[list[PlanarFactor], list[tuple[int, StateKind, np.ndarray]]]:
    """Factors and values of step ``k``; ``poses`` holds the estimator's pose estimates."""
    step = stream.steps[k]
    factors: list[PlanarFactor] = []
    values: list[tuple[int, StateKind, np.ndarray]] = []
    if k == 0:
        pose = np.asarray(stream.initial_pose, dtype=float)
        factors.append(PriorFactor(pose_key(0), pose, np.asarray(stream.initial_pose_sigma)))
    else:
        assert step.odometry is not None
        pose = apply_odometry(poses[k - 1], step.odometry.u)
        factors.append(
            OdometryFactor(pose_key(k - 1), pose_key(k), step.odometry.u, step.odometry.Q)
        )
    values.append((pose_key(k), StateKind.POSE, pose))
    poses[k] = pose
    for entering in fe.entering:
        usable = [(i, obs) for i, obs in entering.earlier if i == k or has_pose(i)]
        x = entering.initial_value({i: poses[i] for i, _ in entering.observations if i in poses})
        values.append((landmark_key(entering.landmark_id), StateKind.POINT, x))
        factors.extend(_observation_factor(i, obs) for i, obs in usable)
    factors.extend(_observation_factor(k, obs) for obs in fe.observations)
    return factors, values


def run_smoother(
    stream: Stream,
    policy: str,
    config: WindowConfig | None = None,
    *,
    progress: Callable[[int], None] | None = None,
) -> RunRecord:
    """Run one sliding-window policy over the stream; ``progress(k)`` after each step."""
    config = config or WindowConfig()
    smoother = make_smoother(policy, config)
    front_end = LandmarkFrontEnd(stream.initial_pose, window=config.max_poses)
    n = len(stream)
    record = RunRecord(policy, np.full((n, 3), np.nan), np.full((n, 3, 3), np.nan), np.zeros(n))
    poses: dict[int, np.ndarray] = {}
    active_tracks: dict[int, int] = {}
    start = time.perf_counter()
    for k, step in enumerate(stream.steps):
        fe = front_end.process(step)
        for entering in fe.entering:
            active_tracks[entering.landmark_id] = entering.track
        factors, values = _step_inputs(
            stream, k, fe, poses, lambda i: not smoother.is_marginalized(pose_key(i))
        )
        t0 = time.perf_counter()
        result = smoother.update(factors, {key: x for key, _, x in values})
        record.step_times[k] = time.perf_counter() - t0
        record.marginalized.append(result.marginalized_keys)
        for key in result.marginalized_keys:
            sym = gtsam.Symbol(key)
            if chr(sym.chr()) == "l":
                front_end.landmark_marginalized(int(sym.index()))
                active_tracks.pop(int(sym.index()), None)
            else:
                poses.pop(int(sym.index()), None)
        active = set(smoother.active_keys()).difference(smoother.held_out_keys())
        for i in list(poses):
            poses[i] = np.array(smoother.calculateEstimateVector(pose_key(i)))
        x_k = pose_key(k)
        record.pose_estimates[k] = smoother.calculateEstimateVector(x_k)
        record.pose_covariances[k] = smoother.marginalCovariance(x_k)
        for lid, track in active_tracks.items():
            key = landmark_key(lid)
            if key in active:
                record.tracks[(lid, track)] = (
                    smoother.calculateEstimateVector(key),
                    smoother.marginalCovariance(key),
                )
        if progress is not None:
            progress(k)
    record.wall_time_s = time.perf_counter() - start
    return record


def run_batch(
    stream: Stream,
    config: WindowConfig | None = None,
    *,
    final_iterations: int | None = None,
    progress: Callable[[int], None] | None = None,
) -> RunRecord:
    """Batch MAP over the data so far, re-solved every ``batch_every`` steps and at the end.

    With ``final_iterations`` the last solve runs up to that many Gauss-Newton iterations
    (instead of ``batch_iterations``), e.g. to converge a reference solution.
    ``record.final_poses`` holds the final solution of every pose; ``progress(k)`` is called
    after each step.
    """
    config = config or WindowConfig()
    batch = BatchMap(max_iterations=config.batch_iterations, max_step=config.max_step)
    front_end = LandmarkFrontEnd(stream.initial_pose, window=config.max_poses)
    n = len(stream)
    record = RunRecord("batch", np.full((n, 3), np.nan), np.full((n, 3, 3), np.nan), np.zeros(n))
    poses: dict[int, np.ndarray] = {}
    landmarks: set[int] = set()
    start = time.perf_counter()
    for k, step in enumerate(stream.steps):
        fe = front_end.process(step)
        landmarks.update(e.landmark_id for e in fe.entering)
        factors, values = _step_inputs(stream, k, fe, poses, lambda i: True)
        t0 = time.perf_counter()
        batch.add(factors, values)
        if (k + 1) % config.batch_every == 0 or k == n - 1:
            if k == n - 1 and final_iterations is not None:
                batch.max_iterations = final_iterations
            record.final_iterations = batch.optimize()
            for i in poses:
                poses[i] = batch.estimate[pose_key(i)]
            record.pose_estimates[k] = batch.estimate[pose_key(k)]
            record.pose_covariances[k] = batch.marginal_covariances([pose_key(k)])[pose_key(k)]
        record.step_times[k] = time.perf_counter() - t0
        if progress is not None:
            progress(k)
    record.final_poses = np.array([batch.estimate[pose_key(k)] for k in range(n)]).reshape(n, 3)
    covs = batch.marginal_covariances([landmark_key(i) for i in sorted(landmarks)])
    for lid in sorted(landmarks):
        key = landmark_key(lid)
        record.tracks[(lid, 0)] = (batch.estimate[key].copy(), covs[key])
    record.wall_time_s = time.perf_counter() - start
    return record
