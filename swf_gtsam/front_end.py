"""The landmark front end: when each landmark enters the estimators (policy-independent).

:class:`LandmarkFrontEnd` decides *when* each landmark enters the estimators, from the stream
alone: on the observing poses dead-reckoned relative to the newest of them (the anchor; over a
window's span dead reckoning is accurate), so that every estimator adds the same landmarks at
the same steps. It gives the landmark's position in the anchor's robot frame; each estimator
carries it into its own frame through its estimate of the anchor pose
(:meth:`EnteringLandmark.initial_value`). No dead-reckoned world position is ever formed.
"""

from __future__ import annotations

import dataclasses
from collections import deque
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swf_gtsam.dead_reckoning import poses_in_newest_frame
from swf_gtsam.errors import ConfigurationError, DataFormatError, TimestampError, UnknownKeyError
from swf_gtsam.initialization import (
    Admission,
    InitializationSettings,
    admit_landmark,
    point_from_robot_frame,
)
from swf_gtsam.stream import Observation, Odometry, Step, Stream

__all__ = ["EnteringLandmark", "FrontEndStep", "LandmarkFrontEnd"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class EnteringLandmark:
    """A landmark (a new track of it) that enters the estimators at step ``index``.

    The estimator adds the landmark together with the factors of ``earlier`` (held-out
    observations from poses still in the window, as ``(step index, observation)``) and of
    ``current`` (this step's observations of it, also listed in
    :attr:`FrontEndStep.observations`). The *anchor* of its geometry is the pose of step
    ``index`` (the newest observing pose); ``position_in_anchor`` is ``p_landmark_in_robot``
    in that pose's frame, from the dead-reckoned relative poses of the observing steps, and
    ``covariance_in_anchor`` its covariance (bearing-only, else ``None``).
    """

    landmark_id: int
    track: int
    index: int
    earlier: tuple[tuple[int, Observation], ...]
    current: tuple[Observation, ...]
    position_in_anchor: FloatArray
    covariance_in_anchor: FloatArray | None = None

    @property
    def anchor(self) -> int:
        """The step whose pose carries the geometry: ``index``, the newest observing pose."""
        return self.index

    @property
    def observations(self) -> tuple[tuple[int, Observation], ...]:
        """All its observations so far, ``earlier`` then ``current``, with step indices."""
        return self.earlier + tuple((self.index, obs) for obs in self.current)

    def initial_value(self, anchor_pose: ArrayLike) -> FloatArray:
        """Initial position in an estimator's frame from its estimate of the anchor pose.

        ``p = p_anchor + C(phi_anchor) p_landmark_in_anchor``: the admitted relative geometry
        carried through the estimator's own pose; never a dead-reckoned world position.
        """
        pose = np.asarray(anchor_pose, dtype=float)
        if pose.shape != (3,) or not np.isfinite(pose).all():
            raise ConfigurationError(
                f"anchor pose of landmark {self.landmark_id} must be 3 finite numbers, got {pose}"
            )
        return point_from_robot_frame(pose, self.position_in_anchor)


@dataclass(frozen=True)
class FrontEndStep:
    """What the front end makes of one stream step.

    Attributes:
        index: the step index.
        observations: this step's observations whose landmark is active or enters now: add
            them as factors.
        entering: landmarks entering at this step (add them first, with their ``earlier``
            observations).
        held_out: this step's observations of landmarks not admitted (yet); they wait and come
            back in :attr:`EnteringLandmark.earlier` if the landmark is admitted while their
            pose is still in the window.
        waiting_for_room: landmarks that passed the admission test but are held out because
            the window is full of landmarks the current pose sees (see :class:`LandmarkFrontEnd`
            ``max_landmarks``), ascending.
    """

    index: int
    observations: tuple[Observation, ...]
    entering: tuple[EnteringLandmark, ...]
    held_out: tuple[Observation, ...]
    waiting_for_room: tuple[int, ...] = ()


@dataclass
class _WindowStep:
    index: int
    odometry: Odometry | None  # from the previous step; unused for the oldest in the window


@dataclass
class _StepWork:
    """The dead-reckoned geometry and admission tests of one step, shared with the forks.

    A front end and its forks (:meth:`LandmarkFrontEnd.fork`) process the same steps: the
    geometry depends only on the window's odometry and an admission only on its observations
    and that geometry, so what one of them computed at a step is what the others would
    compute. ``window`` is the ``(index, odometry)`` of each window step it was computed on
    (compared by identity); ``geometry`` holds the steps from position ``start`` on.
    """

    window: tuple[tuple[int, Odometry | None], ...] = ()
    start: int = 0
    geometry: dict[int, tuple[FloatArray, FloatArray]] = field(default_factory=dict)
    settings: InitializationSettings | None = None
    #: by the candidates' ``(step index, id(observation))``: the observations and the result
    admissions: dict[
        tuple[tuple[int, int], ...], tuple[tuple[Observation, ...], Admission | None]
    ] = field(default_factory=dict)

    def holds(self, steps: deque[_WindowStep], settings: InitializationSettings) -> bool:
        """Whether this work was done on the window ``steps`` with ``settings``."""
        return (
            settings is self.settings
            and len(steps) == len(self.window)
            and all(
                s.index == i and s.odometry is odo
                for s, (i, odo) in zip(steps, self.window, strict=True)
            )
        )


class LandmarkFrontEnd:
    """Decides from the stream alone when each landmark (track) enters the estimators.

    It keeps the odometry of the last ``window`` steps. Observations of a landmark that is not
    active are held out; held-out observations whose step left the window are forgotten. At
    every step that observes a held-out landmark, the admission test (:func:`admit_landmark`)
    runs on its held-out and current observations, with the observing poses dead-reckoned
    relative to the current pose (the anchor; :func:`~swf_gtsam.dead_reckoning.
    poses_in_newest_frame`, covariances from the odometry ``Q``). Bearing-only: the
    triangulation and its statistical tests; bearing-range / relative position: at its first
    observation. If it fails, the observations wait for the next step. Admitted, the landmark
    stays active until the estimator reports :meth:`landmark_marginalized`; a later
    observation starts a new track, held out and admitted anew.

    With ``max_landmarks`` (the window's landmark cap) a full window does not admit a landmark
    if that would make the window marginalize a landmark the current pose sees: at most
    ``max_landmarks - active + spare`` landmarks enter, ``spare`` the active landmarks that
    this step does not observe and that are not among the ``protect_earliest`` earliest
    entered ones (the window's ``"earliest"`` rule never marginalizes those). Admissible
    landmarks beyond that wait (:attr:`FrontEndStep.waiting_for_room`; more observations
    first, then lower id) and are tried again at their next observation. The window's
    ``"with_prior"`` protection depends on its marginal prior, which the front end does not
    see, so there a currently seen landmark can still leave, rarely. ``None`` (the default):
    admit every admissible landmark; the window then marginalizes by its own rule.
    A landmark the window keeps as a map landmark (``map_size``, reported by
    :meth:`landmark_to_map`) stays active here (its track goes on) but takes no room: the window
    does not count map landmarks in its cap. Its next observation brings it back into the
    window, as it does in the window.

    Nothing here depends on an estimator's estimates, so every estimator that makes the same
    reports sees the same entries (the windows stay identical across policies because the
    states that leave are chosen from the structure alone, see
    :mod:`swf_gtsam.window.selection`).
    """

    def __init__(
        self,
        *,
        window: int = 20,
        settings: InitializationSettings | None = None,
        max_landmarks: int | None = None,
        protect_earliest: int = 0,
    ) -> None:
        if not (isinstance(window, int) and window >= 1):
            raise ConfigurationError(f"window must be an integer >= 1, got {window!r}")
        if max_landmarks is not None and not (
            isinstance(max_landmarks, int) and max_landmarks >= 1
        ):
            raise ConfigurationError(
                f"max_landmarks must be an integer >= 1, got {max_landmarks!r}"
            )
        if not (isinstance(protect_earliest, int) and protect_earliest >= 0):
            raise ConfigurationError(
                f"protect_earliest must be an integer >= 0, got {protect_earliest!r}"
            )
        self.window = window
        self.settings = settings or InitializationSettings()
        self.max_landmarks = max_landmarks
        self.protect_earliest = protect_earliest
        self._steps: deque[_WindowStep] = deque(maxlen=window)
        self._buffer: dict[int, list[tuple[int, Observation]]] = {}
        self._active: dict[int, int] = {}  # active landmark -> sequence number of its entry
        self._in_map: set[int] = set()  # active landmarks the window holds as map landmarks
        self._entries = 0
        self._tracks: dict[int, int] = {}
        # this step's geometry and admissions, shared with the forks (one list for all of them)
        self._work: list[_StepWork] = [_StepWork()]

    @classmethod
    def run(
        cls, stream: Stream, *, window: int = 20, settings: InitializationSettings | None = None
    ) -> list[FrontEndStep]:
        """Process a whole stream without marginalization reports (for inspection)."""
        front_end = cls(window=window, settings=settings)
        return [front_end.process(step) for step in stream]

    def fork(self) -> LandmarkFrontEnd:
        """An independent copy in the same state, sharing the (immutable) observations."""
        other = LandmarkFrontEnd(
            window=self.window,
            settings=self.settings,
            max_landmarks=self.max_landmarks,
            protect_earliest=self.protect_earliest,
        )
        other._steps = deque(self._steps, maxlen=self.window)
        other._buffer = {k: list(v) for k, v in self._buffer.items()}
        other._active = dict(self._active)
        other._in_map = set(self._in_map)
        other._entries = self._entries
        other._tracks = dict(self._tracks)
        other._work = self._work
        return other

    @property
    def active_landmarks(self) -> frozenset[int]:
        """Landmarks whose current track is active."""
        return frozenset(self._active)

    def track_count(self, landmark_id: int) -> int:
        """Number of tracks of ``landmark_id`` that have entered so far."""
        return self._tracks.get(landmark_id, 0)

    def landmark_marginalized(self, landmark_id: int) -> None:
        """Report that the estimators marginalized ``landmark_id``: its track ends."""
        if landmark_id not in self._active:
            raise UnknownKeyError(f"landmark {landmark_id} is not active in the front end")
        del self._active[landmark_id]
        self._in_map.discard(landmark_id)
        self._buffer.pop(landmark_id, None)

    def landmark_to_map(self, landmark_id: int) -> None:
        """Report that the window keeps ``landmark_id`` as a map landmark: it takes no room.

        Its track stays active; its next observation brings it back into the window.
        """
        if landmark_id not in self._active:
            raise UnknownKeyError(f"landmark {landmark_id} is not active in the front end")
        self._in_map.add(landmark_id)

    @property
    def map_landmarks(self) -> frozenset[int]:
        """Active landmarks reported as map landmarks and not observed since."""
        return frozenset(self._in_map)

    def relative_geometry(self) -> dict[int, tuple[FloatArray, FloatArray]]:
        """Per step in the window: its dead-reckoned pose in the newest step's frame, covariance."""
        steps = list(self._steps)
        increments = [np.asarray(s.odometry.u, dtype=float) for s in steps[1:]]  # type: ignore[union-attr]
        covariances = [np.asarray(s.odometry.Q, dtype=float) for s in steps[1:]]  # type: ignore[union-attr]
        poses, cov = poses_in_newest_frame(increments, covariances)
        return {s.index: (poses[j], cov[j]) for j, s in enumerate(steps)}

    def _step_work(self) -> _StepWork:
        """The shared work of the current step (:class:`_StepWork`), anew for a new window."""
        work = self._work[0]
        if not work.holds(self._steps, self.settings):
            window = tuple((s.index, s.odometry) for s in self._steps)
            work = _StepWork(window=window, start=len(window), settings=self.settings)
            self._work[0] = work
        return work

    def _geometry_from(self, oldest: int) -> dict[int, tuple[FloatArray, FloatArray]]:
        """:meth:`relative_geometry` of the window's steps from index ``oldest`` on.

        The recursion runs from the newest step back only as far as ``oldest`` (its values
        for those steps are those of the whole window's recursion, term by term).
        """
        work = self._step_work()
        steps = list(self._steps)
        start = next((j for j, s in enumerate(steps) if s.index >= oldest), len(steps) - 1)
        if start < work.start:
            span = steps[start:]
            increments = [np.asarray(s.odometry.u, dtype=float) for s in span[1:]]  # type: ignore[union-attr]
            covariances = [np.asarray(s.odometry.Q, dtype=float) for s in span[1:]]  # type: ignore[union-attr]
            poses, cov = poses_in_newest_frame(increments, covariances)
            work.geometry = {s.index: (poses[j], cov[j]) for j, s in enumerate(span)}
            work.start = start
        return work.geometry

    def _admission(
        self,
        candidates: list[tuple[int, Observation]],
        geometry: dict[int, tuple[FloatArray, FloatArray]],
    ) -> Admission | None:
        """:func:`admit_landmark` of ``candidates``, once per step for this front end and forks.

        A fork asking for the same observations at the same step gets its own copy.
        """
        work = self._step_work()
        key = tuple((i, id(obs)) for i, obs in candidates)
        observations = tuple(obs for _, obs in candidates)
        done = work.admissions.get(key)
        if done is not None and all(a is b for a, b in zip(done[0], observations, strict=True)):
            admission = done[1]
            if admission is None:
                return None
            return dataclasses.replace(
                admission,
                position=admission.position.copy(),
                covariance=None if admission.covariance is None else admission.covariance.copy(),
            )
        admission = admit_landmark(
            np.array([geometry[i][0] for i, _ in candidates]),
            list(observations),
            pose_covariances=np.array([geometry[i][1] for i, _ in candidates]),
            settings=self.settings,
        )
        work.admissions[key] = (observations, admission)
        return admission

    def _advance_window(self, step: Step) -> None:
        if self._steps:
            last = self._steps[-1].index
            if step.index <= last:
                raise TimestampError(f"step index {step.index} does not follow step {last}")
            if step.odometry is None:
                raise DataFormatError(f"step {step.index} has no odometry")
        self._steps.append(_WindowStep(step.index, step.odometry))
        in_window = {s.index for s in self._steps}
        for landmark_id in list(self._buffer):
            kept = [(i, obs) for i, obs in self._buffer[landmark_id] if i in in_window]
            if kept:
                self._buffer[landmark_id] = kept
            else:
                del self._buffer[landmark_id]

    def process(self, step: Step) -> FrontEndStep:
        """Consume the next step (the first one's odometry is ignored)."""
        self._advance_window(step)
        by_landmark: dict[int, list[Observation]] = {}
        for obs in step.observations:
            by_landmark.setdefault(obs.landmark_id, []).append(obs)
        self._in_map.difference_update(by_landmark)  # seen again: back in the window
        admissible: list[tuple[int, list[tuple[int, Observation]], Admission]] = []
        tested: list[tuple[int, list[tuple[int, Observation]]]] = []
        for landmark_id, current in by_landmark.items():
            if landmark_id in self._active:
                continue
            candidates = self._buffer.get(landmark_id, []) + [(step.index, o) for o in current]
            self._buffer[landmark_id] = candidates  # held out unless it enters below
            tested.append((landmark_id, candidates))
        if tested:
            # the geometry of the observing steps only: from the oldest candidate on
            geometry = self._geometry_from(min(i for _, c in tested for i, _ in c))
            for landmark_id, candidates in tested:
                admission = self._admission(candidates, geometry)
                if admission is not None:
                    admissible.append((landmark_id, candidates, admission))
        room = self._room(set(by_landmark))
        waiting: list[int] = []
        if room is not None and len(admissible) > room:
            admissible.sort(key=lambda item: (-len(item[1]), item[0]))
            waiting = sorted(landmark_id for landmark_id, _, _ in admissible[room:])
            order = {landmark_id: i for i, landmark_id in enumerate(by_landmark)}
            admissible = sorted(admissible[:room], key=lambda item: order[item[0]])
        entering = [self._enter(step.index, *item) for item in admissible]
        used = tuple(obs for obs in step.observations if obs.landmark_id in self._active)
        return FrontEndStep(
            index=step.index,
            observations=used,
            entering=tuple(entering),
            held_out=tuple(o for o in step.observations if o.landmark_id not in self._active),
            waiting_for_room=tuple(waiting),
        )

    def _room(self, seen_now: set[int]) -> int | None:
        """How many landmarks may enter without pushing out one that this step observes.

        Map landmarks are not in the window (it does not count them, nor protect them).
        """
        if self.max_landmarks is None:
            return None
        window = [k for k in self._active if k not in self._in_map]
        by_entry = sorted(window, key=lambda k: (self._active[k], k))
        protected = set(by_entry[: self.protect_earliest])
        spare = sum(1 for k in window if k not in seen_now and k not in protected)
        return max(0, self.max_landmarks - len(window) + spare)

    def _enter(
        self,
        index: int,
        landmark_id: int,
        candidates: list[tuple[int, Observation]],
        admission: Admission,
    ) -> EnteringLandmark:
        """Make ``landmark_id`` active with its held-out and current observations."""
        del self._buffer[landmark_id]
        self._active[landmark_id] = self._entries
        self._entries += 1
        self._tracks[landmark_id] = self._tracks.get(landmark_id, 0) + 1
        return EnteringLandmark(
            landmark_id=landmark_id,
            track=self._tracks[landmark_id] - 1,
            index=index,
            earlier=tuple((i, o) for i, o in candidates if i != index),
            current=tuple(o for i, o in candidates if i == index),
            position_in_anchor=admission.position,
            covariance_in_anchor=admission.covariance,
        )
