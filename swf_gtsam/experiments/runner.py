"""Feed a :class:`~swf_gtsam.stream.Stream` to an estimator, step by step, and record it.

One policy-independent front end (:class:`~swf_gtsam.front_end.LandmarkFrontEnd`) decides
when landmarks enter, from the data over their observing poses; each estimator carries the
admitted geometry (the landmark in the frame of its newest observing pose) into its own frame
through its own estimate of that pose. Pose ``k`` has key ``x k``, landmark ``i`` key ``l i``;
the first pose gets a prior at ``stream.initial_pose`` with ``stream.initial_pose_sigma``.

Recorded per step: the latest pose's estimate and marginal covariance (GTSAM's local frame), the
update time; per landmark track: the estimate and covariance of the last window it was in, or, for
a landmark the window keeps as a map landmark (``WindowConfig.map_size``, design page section 9)
at the end of the run, its estimate and covariance then.

With a map, a landmark that leaves the window for the map is not reported to the front end as
marginalized, so its track stays active there and a re-observation reaches the same key without a
new value (the front end proposes a new value only for a landmark its estimator no longer holds;
a map landmark the budget pushes out is reported, and a later sighting starts a new track).

An estimator that raises during a run is recorded as failed (``RunRecord.failure``: the exception
type, ``"unexpected:<type>"`` for one that is not a ``SwfError``) from that step on; the other
estimators continue.

:func:`run_estimators` runs several estimators over one stream in lockstep, as the Monte Carlo
study and the real-data runs do: each measurement's factor is built once and shared (factors are
never modified by an estimator), and estimators whose landmark tracks ended at the same steps
share one front end. The records are bitwise those of running each estimator alone
(:func:`run_smoother`, :func:`run_batch`).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import gtsam
import numpy as np

from swf_gtsam.batch import BatchMap, converge
from swf_gtsam.errors import ConfigurationError, SwfError
from swf_gtsam.factors import (
    OdometryFactor,
    PlanarFactor,
    PriorFactor,
    StateKind,
    measurement_factor,
)
from swf_gtsam.front_end import FrontEndStep, LandmarkFrontEnd
from swf_gtsam.geometry import apply_odometry
from swf_gtsam.stream import Observation, Stream
from swf_gtsam.window.config import (
    SOLVER_SWITCHES,
    SmootherConfig,
    Solver,
    cap_to_json,
    parse_solver,
    parse_update_cap,
)
from swf_gtsam.window.policies import Linearization, parse_linearization
from swf_gtsam.window.selection import OldLandmarkRule, parse_old_landmark_rule
from swf_gtsam.window.smoother import SlidingWindowSmoother

__all__ = [
    "WindowConfig",
    "parse_solver_switches",
    "check_iterations",
    "RunRecord",
    "pose_key",
    "landmark_key",
    "run_smoother",
    "run_batch",
    "run_estimators",
    "make_smoother",
    "SharedFactors",
    "step_inputs",
    "BatchRun",
]


def pose_key(k: int) -> int:
    """Key of pose ``k``: ``x k``."""
    return int(gtsam.symbol("x", k))


def landmark_key(landmark_id: int) -> int:
    """Key of landmark ``i``: ``l i``."""
    return int(gtsam.symbol("l", landmark_id))


def parse_solver_switches(value: Sequence[str]) -> tuple[str, ...]:
    """Names of :data:`~swf_gtsam.window.config.SOLVER_SWITCHES`, sorted, each once.

    ``ConfigurationError`` naming ``solver_switches`` and the bad value (a single string is
    refused: it is not a sequence of names).
    """
    if isinstance(value, str) or not isinstance(value, Sequence | set | frozenset):
        raise ConfigurationError(
            f"solver_switches must be a sequence of names from {SOLVER_SWITCHES}, got {value!r}"
        )
    bad = [name for name in value if name not in SOLVER_SWITCHES]
    if bad:
        raise ConfigurationError(
            f"solver_switches: unknown switch {bad[0]!r} (known: {', '.join(SOLVER_SWITCHES)})"
        )
    return tuple(sorted(set(value)))


def check_iterations(value: Any) -> None:
    """``WindowConfig.iterations``: an integer >= 1, else ``ConfigurationError`` naming it."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ConfigurationError(f"iterations must be an integer >= 1, got {value!r}")


@dataclass(frozen=True)
class WindowConfig:
    """The study's window and solver settings, shared by the three policies (section 8).

    The smoother's part is a :class:`~swf_gtsam.window.config.SmootherConfig`
    (:meth:`smoother_config`); ``batch_every`` and ``batch_iterations`` schedule the batch-MAP
    reference. Strings are accepted for the Enums and converted.

    Attributes:
        max_poses: poses in the window (paper: 20).
        max_landmarks: active landmarks at most (paper: 10).
        min_old_landmarks: old landmarks that stay when landmarks must go (paper: 2).
        old_landmark_rule: :class:`OldLandmarkRule` (default: with_prior).
        iterations: solver iterations per step at most (an integer >= 1; default 10). A cap (the
            command line's ``--iterations``) ends a solve at the cap unconverged
            (``UpdateResult.converged`` False unless the last iteration met the tolerances; the
            odometry shortcut of ``skip_solve_for_odometry`` then does not apply to the next
            update). Always in results.json (``window.iterations``).
        max_step: step limit per iteration (m / rad): no position moves more than 1 m.
        max_update_step: limit of one update's total change (m / rad; default None: the
            policy's, 0.5 for ``inv`` and none for std / PL / OC; ``math.inf``: none;
            :attr:`SmootherConfig.max_update_step <swf_gtsam.window.config.SmootherConfig>`).
            Recorded in results.json only when set.
        solver: :class:`Solver` (default: LM, a step is kept only if it lowers the error;
            GN is the design page's and the paper's choice; see the README for how they
            compare).
        batch_every: batch MAP re-solves every this many steps (scored at those steps).
        batch_iterations: Gauss-Newton iterations per batch re-solve at most.
        map_size: map landmarks the windows keep at most (``0``: none, the paper's window;
            ``None``: no limit); see :class:`~swf_gtsam.window.config.SmootherConfig`.
        hold_new_landmarks: when the window is full of landmarks the current pose sees, hold
            admissible new landmarks out (they wait) instead of admitting them and letting the
            window marginalize a seen one (``False``, the default: admit; see
            :class:`~swf_gtsam.front_end.LandmarkFrontEnd` ``max_landmarks``). The batch
            MAP always admits.
        runaway_guard: the windows take a landmark that runs away out with its factors
            (:attr:`SmootherConfig.runaway_guard <swf_gtsam.window.config.SmootherConfig>`,
            default ``False``). The runner then ends its track in that window's front end (the
            front end is forked when the windows' reports differ), so a later sighting enters
            as a new track in that window only.
        solver_switches: names of the per-step boolean switches of
            :class:`~swf_gtsam.window.config.SmootherConfig` turned on in the windows
            (``stop_on_predicted_decrease``, ``stop_on_model_agreement``,
            ``skip_solve_for_odometry``; default none). Recorded in results.json only when
            some are on.
    """

    max_poses: int = 20
    max_landmarks: int | None = 10
    min_old_landmarks: int = 2
    old_landmark_rule: OldLandmarkRule = OldLandmarkRule.WITH_PRIOR
    iterations: int = 10
    max_step: float | None = 1.0
    max_update_step: float | None = None
    solver: Solver = Solver.LM
    batch_every: int = 25
    batch_iterations: int = 20
    map_size: int | None = 0
    hold_new_landmarks: bool = False
    runaway_guard: bool = False
    solver_switches: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        check_iterations(self.iterations)
        object.__setattr__(self, "iterations", int(self.iterations))  # an np.integer as int
        object.__setattr__(self, "max_update_step", parse_update_cap(self.max_update_step))
        object.__setattr__(
            self, "old_landmark_rule", parse_old_landmark_rule(self.old_landmark_rule)
        )
        object.__setattr__(self, "solver", parse_solver(self.solver))
        object.__setattr__(self, "solver_switches", parse_solver_switches(self.solver_switches))

    def smoother_config(self, policy: Linearization | str) -> SmootherConfig:
        """The window smoother's config of ``policy`` with these settings.

        Relative error tolerance ``1e-6``, no absolute tolerance; other solver fields at
        GTSAM's defaults.
        """
        return SmootherConfig(
            max_poses=self.max_poses,
            max_landmarks=self.max_landmarks,
            min_old_landmarks=self.min_old_landmarks,
            old_landmark_rule=self.old_landmark_rule,
            linearization=parse_linearization(policy),
            max_step=self.max_step,
            max_update_step=self.max_update_step,
            solver=self.solver,
            max_iterations=self.iterations,
            relative_error_tol=1e-6,
            absolute_error_tol=0.0,
            map_size=self.map_size,
            runaway_guard=self.runaway_guard,
            **{name: True for name in self.solver_switches},
        )

    def front_end(self, *, window_estimators: bool = True) -> LandmarkFrontEnd:
        """The front end of these settings (for the windows, or uncapped for the batch MAP)."""
        if not (window_estimators and self.hold_new_landmarks and self.max_landmarks):
            return LandmarkFrontEnd(window=self.max_poses)
        earliest = self.old_landmark_rule is OldLandmarkRule.EARLIEST
        return LandmarkFrontEnd(
            window=self.max_poses,
            max_landmarks=self.max_landmarks,
            protect_earliest=self.min_old_landmarks if earliest else 0,
        )

    def as_dict(self) -> dict[str, Any]:
        """The settings as plain data (for results.json; Enums by value)."""
        out = {
            name: value.value if isinstance(value, Enum) else value
            for name, value in self.__dict__.items()
        }
        if self.max_update_step is None:  # results.json as before the cap existed
            del out["max_update_step"]
        else:
            out["max_update_step"] = cap_to_json(self.max_update_step)
        if not self.solver_switches:  # results.json as before the switches existed
            del out["solver_switches"]
        else:
            out["solver_switches"] = list(self.solver_switches)
        return out


@dataclass
class RunRecord:
    """One estimator on one stream.

    ``pose_estimates``/``pose_covariances`` are NaN at steps that were not scored (batch MAP is
    scored only where it re-solved). ``tracks`` maps ``(landmark id, track)`` to the estimate and
    covariance of the last window the track was in (map landmarks: at the end of the run).
    ``final_poses`` (batch MAP only) is the final solution for every pose, ``(n, 3)``, after
    ``final_iterations`` Gauss-Newton iterations of the last solve. ``reactivations`` lists the
    map landmarks seen again as ``(step, landmark id, distance in m from the estimate to its
    prior estimate)``: that prior estimate is PL's and OC's Jacobian point for it.
    ``failure`` is the exception type if the estimator raised at step ``failed_at`` (then
    nothing is recorded from that step on), else None. ``dropped`` lists the landmarks the
    runaway guard took out as ``(step, landmark id)``; the track keeps the estimate and
    covariance of the last step it was in the window, and is scored with them.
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
    final_window: dict[int, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)
    reactivations: list[tuple[int, int, float]] = field(default_factory=list)
    failure: str | None = None
    failure_message: str | None = None
    failed_at: int | None = None
    dropped: list[tuple[int, int]] = field(default_factory=list)


def make_smoother(policy: str, config: WindowConfig) -> SlidingWindowSmoother:
    """The window smoother of a policy with the shared settings."""
    return SlidingWindowSmoother(config=config.smoother_config(policy))


class SharedFactors:
    """The stream's factors, built once per run and shared by every estimator of the run.

    The factors of a measurement are the same for every estimator (only the initial values
    differ), so each is built (and its noise model validated) once. Factors of steps that left
    the front end's window are forgotten: no later entering landmark can use them.
    """

    def __init__(self, stream: Stream, window: int) -> None:
        self.stream = stream
        self._window = window
        self._motion: dict[int, PlanarFactor] = {}
        # per step: id(obs) -> (obs, its factor); holding obs keeps its id from being reused
        self._observations: dict[int, dict[int, tuple[Observation, PlanarFactor]]] = {}

    def prepare(self, k: int) -> None:
        """Build the factors of step ``k``: its motion factor and one per observation."""
        self.motion(k)
        for obs in self.stream.steps[k].observations:
            self.observation(k, obs)

    def motion(self, k: int) -> PlanarFactor:
        """The prior on pose 0 (``k == 0``) or the odometry factor from pose ``k-1`` to ``k``."""
        if k not in self._motion:
            stream, step = self.stream, self.stream.steps[k]
            if k == 0:
                self._motion[k] = PriorFactor(
                    pose_key(0),
                    np.asarray(stream.initial_pose, dtype=float),
                    np.asarray(stream.initial_pose_sigma),
                )
            else:
                assert step.odometry is not None
                self._motion[k] = OdometryFactor(
                    pose_key(k - 1), pose_key(k), step.odometry.u, step.odometry.Q
                )
        return self._motion[k]

    def observation(self, pose_k: int, obs: Observation) -> PlanarFactor:
        """The factor of observation ``obs`` (of step ``pose_k``'s stream data)."""
        at_step = self._observations.setdefault(pose_k, {})
        cached = at_step.get(id(obs))
        if cached is not None and cached[0] is obs:
            return cached[1]
        factor = measurement_factor(
            obs.kind,
            pose_key(pose_k),
            landmark_key(obs.landmark_id),
            obs.z,
            obs.R,
            obs.sensor_offset,
        )
        at_step[id(obs)] = (obs, factor)
        return factor

    def step_done(self, k: int) -> None:
        """Every estimator has taken step ``k``: forget what no later step can use."""
        self._motion.pop(k, None)
        for i in [i for i in self._observations if i <= k - self._window]:
            del self._observations[i]


def step_inputs(
    shared: SharedFactors,
    k: int,
    fe: FrontEndStep,
    estimate: Callable[[int], np.ndarray],
    has_pose: Callable[[int], bool],
) -> tuple[list[PlanarFactor], list[tuple[int, StateKind, np.ndarray]]]:
    """Factors and initial values of step ``k``.

    ``estimate(i)`` is the estimator's current estimate of pose ``i < k`` and ``has_pose(i)``
    whether it still has one (pose ``i`` was not marginalized).
    """
    factors: list[PlanarFactor] = [shared.motion(k)]
    if k == 0:
        pose = np.asarray(shared.stream.initial_pose, dtype=float)
    else:
        odometry = shared.stream.steps[k].odometry
        assert odometry is not None
        pose = apply_odometry(estimate(k - 1), odometry.u)
    values = [(pose_key(k), StateKind.POSE, pose)]
    for entering in fe.entering:
        usable = [(i, obs) for i, obs in entering.earlier if i == k or has_pose(i)]
        # the admitted geometry, carried through this estimator's pose of the anchor (step k)
        x = entering.initial_value(pose if entering.anchor == k else estimate(entering.anchor))
        values.append((landmark_key(entering.landmark_id), StateKind.POINT, x))
        factors.extend(shared.observation(i, obs) for i, obs in usable)
    factors.extend(shared.observation(k, obs) for obs in fe.observations)
    return factors, values


#: What an estimator's step tells its front end: the landmarks whose tracks ended (marginalized
#: for good or dropped by the runaway guard) and those that went to the map (their tracks go
#: on, but they take no room in the window), ascending ids.
Report = tuple[tuple[int, ...], tuple[int, ...]]


class _Run:
    """One estimator's part of a run: its estimator and its record."""

    def __init__(self, name: str, n: int) -> None:
        self.record = RunRecord(
            name, np.full((n, 3), np.nan), np.full((n, 3, 3), np.nan), np.zeros(n)
        )

    def step(self, k: int, fe: FrontEndStep, shared: SharedFactors) -> Report:
        """Take step ``k``; what the front end must hear of it (:data:`Report`)."""
        raise NotImplementedError

    def finish(self) -> None:
        """After the last step."""


class _WindowRun(_Run):
    def __init__(self, policy: str, n: int, config: WindowConfig) -> None:
        super().__init__(policy, n)
        self.smoother = make_smoother(policy, config)
        self.active_tracks: dict[int, int] = {}

    def _has_pose(self, i: int) -> bool:
        return not self.smoother.is_marginalized(pose_key(i))

    def _pose(self, i: int) -> np.ndarray:
        return self.smoother.calculateEstimateVector(pose_key(i))

    def step(self, k: int, fe: FrontEndStep, shared: SharedFactors) -> Report:
        smoother, record = self.smoother, self.record
        for entering in fe.entering:
            self.active_tracks[entering.landmark_id] = entering.track
        factors, values = step_inputs(shared, k, fe, self._pose, self._has_pose)
        t0 = time.perf_counter()
        result = smoother.update(factors, {key: x for key, _, x in values})
        record.step_times[k] = time.perf_counter() - t0
        record.marginalized.append(result.marginalized_keys)
        for key, offset in result.reactivated_prior_offsets.items():
            record.reactivations.append((k, int(gtsam.Symbol(key).index()), offset))
        ended = []
        for key in result.marginalized_keys + result.dropped_keys:
            sym = gtsam.Symbol(key)
            if chr(sym.chr()) == "l":
                ended.append(int(sym.index()))
                self.active_tracks.pop(int(sym.index()), None)
        record.dropped.extend((k, int(gtsam.Symbol(key).index())) for key in result.dropped_keys)
        active = set(smoother.active_keys()).difference(smoother.held_out_keys())
        x_k = pose_key(k)
        tracked = [
            (lid, track) for lid, track in self.active_tracks.items() if landmark_key(lid) in active
        ]
        covariances = smoother.marginal_covariances(
            [x_k] + [landmark_key(lid) for lid, _ in tracked]
        )
        record.pose_estimates[k] = smoother.calculateEstimateVector(x_k)
        record.pose_covariances[k] = covariances[x_k]
        for lid, track in tracked:
            key = landmark_key(lid)
            record.tracks[(lid, track)] = (smoother.calculateEstimateVector(key), covariances[key])
        to_map = tuple(int(gtsam.Symbol(key).index()) for key in result.map_entered_keys)
        return tuple(sorted(ended)), to_map

    def finish(self) -> None:
        """The final window's estimates and covariances; map landmarks' tracks at the end.

        A map landmark is scored with its estimate and covariance at the end of the run.
        """
        smoother = self.smoother
        keys = sorted(set(smoother.active_keys()).difference(smoother.held_out_keys()))
        in_map = smoother.map_keys()
        covariances = smoother.marginal_covariances(keys + in_map)
        self.record.final_window = {
            key: (smoother.calculateEstimateVector(key), covariances[key]) for key in keys
        }
        for key in in_map:
            lid = int(gtsam.Symbol(key).index())
            self.record.tracks[(lid, self.active_tracks[lid])] = (
                smoother.calculateEstimateVector(key),
                covariances[key],
            )


class BatchRun(_Run):
    """The batch MAP of a run: re-solved every ``batch_every`` steps, scored there."""

    def __init__(self, n: int, config: WindowConfig, final_iterations: int | None) -> None:
        super().__init__("batch", n)
        self.batch = BatchMap(max_iterations=config.batch_iterations, max_step=config.max_step)
        self.every = config.batch_every
        self.final_iterations = final_iterations
        self.n = n
        self.landmarks: set[int] = set()

    def _pose(self, i: int) -> np.ndarray:
        return self.batch.estimate[pose_key(i)]

    def step(self, k: int, fe: FrontEndStep, shared: SharedFactors) -> Report:
        """Add step ``k``; re-solve every ``batch_every`` steps. The batch ends no track."""
        batch, record = self.batch, self.record
        self.landmarks.update(e.landmark_id for e in fe.entering)
        factors, values = step_inputs(shared, k, fe, self._pose, lambda i: True)
        t0 = time.perf_counter()
        batch.add(factors, values)
        if (k + 1) % self.every == 0 or k == self.n - 1:
            if k == self.n - 1 and self.final_iterations is not None:
                record.final_iterations = converge(batch, self.final_iterations)
            else:
                record.final_iterations = batch.optimize()
            record.pose_estimates[k] = batch.estimate[pose_key(k)]
            record.pose_covariances[k] = batch.marginal_covariances([pose_key(k)])[pose_key(k)]
        record.step_times[k] = time.perf_counter() - t0
        return (), ()

    def finish(self) -> None:
        """The final solve (to convergence with ``final_iterations``) and the final estimates."""
        batch, record, n = self.batch, self.record, self.n
        record.final_poses = np.array([batch.estimate[pose_key(k)] for k in range(n)]).reshape(n, 3)
        covs = batch.marginal_covariances([landmark_key(i) for i in sorted(self.landmarks)])
        for lid in sorted(self.landmarks):
            key = landmark_key(lid)
            record.tracks[(lid, 0)] = (batch.estimate[key].copy(), covs[key])


def run_estimators(
    stream: Stream,
    names: Sequence[str],
    config: WindowConfig | None = None,
    *,
    final_iterations: int | None = None,
    progress: Callable[[int], None] | None = None,
    record_failures: bool = True,
) -> dict[str, RunRecord]:
    """Run several estimators over the stream in lockstep, one step of each at a time.

    ``names`` are window policies (``"std"``, ``"pl"``, ``"oc"``) and ``"batch"``
    (:func:`run_batch`'s batch MAP; ``final_iterations`` is for it). The records are exactly
    those of running each one alone: the factors of a measurement are built once for all, and
    estimators whose tracks ended at the same steps share one front end. When their reports
    differ (the batch MAP never marginalizes), the front end is forked
    (:meth:`LandmarkFrontEnd.fork`) and each group goes on with its own.
    ``record.wall_time_s`` is what the estimator would take alone: its own time plus the shared
    work it uses (each step's factors, its front end and its forks), charged to every user.
    ``progress(k)`` is called after each step. With ``record_failures`` an estimator that
    raises is recorded as failed (:class:`RunRecord` ``failure``) and the others go on;
    without, the exception propagates.
    """
    config = config or WindowConfig()
    if len(set(names)) != len(names):
        raise ConfigurationError(f"estimator names repeat: {list(names)}")
    n = len(stream)
    runs: list[_Run] = [
        BatchRun(n, config, final_iterations) if name == "batch" else _WindowRun(name, n, config)
        for name in names
    ]
    shared = SharedFactors(stream, config.max_poses)
    windows: list[_Run] = [run for run in runs if not isinstance(run, BatchRun)]
    batches: list[_Run] = [run for run in runs if isinstance(run, BatchRun)]
    groups: list[tuple[LandmarkFrontEnd, list[_Run]]]
    if config.hold_new_landmarks and windows and batches:
        # the windows' front end holds landmarks out for room that the batch MAP never needs
        groups = [
            (config.front_end(), windows),
            (config.front_end(window_estimators=False), batches),
        ]
    else:
        groups = [(config.front_end(window_estimators=bool(windows)), runs)]
    for k, step in enumerate(stream.steps):
        t0 = time.perf_counter()
        shared.prepare(k)
        factor_time = time.perf_counter() - t0
        next_groups = []
        for front_end, members in groups:
            t0 = time.perf_counter()
            fe = front_end.process(step)
            shared_time = factor_time + time.perf_counter() - t0
            by_report: dict[Report, list[_Run]] = {}
            for run in members:
                t1 = time.perf_counter()
                try:
                    by_report.setdefault(run.step(k, fe, shared), []).append(run)
                except Exception as exc:  # noqa: BLE001 - recorded; the others continue
                    if not record_failures:
                        raise
                    _record_failure(run.record, k, exc)
                run.record.wall_time_s += time.perf_counter() - t1 + shared_time
            if not by_report:
                continue  # every member raised: the group and its front end end here
            # Fork before any report is applied: every group continues from the same state.
            t0 = time.perf_counter()
            ends = [front_end] + [front_end.fork() for _ in range(len(by_report) - 1)]
            for own, ((ended, to_map), same) in zip(ends, by_report.items(), strict=True):
                for landmark_id in ended:
                    own.landmark_marginalized(landmark_id)
                for landmark_id in to_map:
                    own.landmark_to_map(landmark_id)
                next_groups.append((own, same))
            for run in members:
                run.record.wall_time_s += time.perf_counter() - t0
        groups = next_groups
        shared.step_done(k)
        if progress is not None:
            progress(k)
    for run in runs:
        if run.record.failure is not None:
            continue
        t0 = time.perf_counter()
        try:
            run.finish()
        except Exception as exc:  # noqa: BLE001 - recorded like a failed step
            if not record_failures:
                raise
            _record_failure(run.record, n - 1, exc)
        run.record.wall_time_s += time.perf_counter() - t0
    return {run.record.name: run.record for run in runs}


def _record_failure(record: RunRecord, k: int, exc: Exception) -> None:
    """Mark ``record`` as failed at step ``k``; nothing is scored from that step on."""
    name = type(exc).__name__
    record.failure = name if isinstance(exc, SwfError) else f"unexpected:{name}"
    record.failure_message = str(exc)[:500]
    record.failed_at = k
    record.pose_estimates[k:] = np.nan
    record.pose_covariances[k:] = np.nan


def run_smoother(
    stream: Stream,
    policy: str,
    config: WindowConfig | None = None,
    *,
    progress: Callable[[int], None] | None = None,
) -> RunRecord:
    """Run one sliding-window policy over the stream; ``progress(k)`` after each step.

    An exception of the smoother propagates.
    """
    return run_estimators(stream, [policy], config, progress=progress, record_failures=False)[
        policy
    ]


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
    return run_estimators(
        stream,
        ["batch"],
        config,
        final_iterations=final_iterations,
        progress=progress,
        record_failures=False,
    )["batch"]
