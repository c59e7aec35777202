"""Landmark initialization (bearing-only triangulation and friends) and the landmark front end.

Conventions (design page section 1): a pose is ``[x, y, phi]`` in the global frame, ``C(phi)``
the 2x2 rotation; a sensor sits at ``d`` (``sensor_offset``) in the robot frame, i.e. at
``s = p_R + C(phi) d`` in the global frame with the robot's heading. An observation measures
``p_landmark_in_sensor = C(phi)^T (p_L - p_R) - d`` (paper eq. 8-11).

Bearing-only initialization (design page section 8): a bearing ``b`` is a ray from ``s`` with
global direction ``theta = phi + b``. A landmark is triangulated from at least 3 bearings whose
rays span at least 45 degrees of parallax, by least-squares ray intersection, and accepted only
with positive depth along every ray and range <= 15 m from every sensor, after a few
Gauss-Newton steps on the point alone.

:class:`LandmarkFrontEnd` decides *when* each landmark enters the estimators, from the stream
alone (dead reckoning), so that every estimator adds the same landmarks at the same steps;
each estimator then computes the landmark's initial *value* from its own poses
(:meth:`EnteringLandmark.initial_value`).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swf_gtsam.compiled import compiled
from swf_gtsam.errors import (
    ConfigurationError,
    DataFormatError,
    NonFiniteError,
    TimestampError,
    UnknownKeyError,
)
from swf_gtsam.geometry import apply_odometry, wrap_angle_scalar
from swf_gtsam.stream import MeasurementKind, Observation, Step, Stream

__all__ = [
    "InitializationSettings",
    "triangulate_bearings",
    "multilaterate_ranges",
    "initialize_landmark",
    "EnteringLandmark",
    "FrontEndStep",
    "LandmarkFrontEnd",
]

FloatArray = NDArray[np.float64]

# Reject a least-squares solve whose normal matrix has eigenvalue ratio below this.
_MIN_CONDITION = 1e-9


@dataclass(frozen=True)
class InitializationSettings:
    """Acceptance rule of :func:`triangulate_bearings` / :func:`initialize_landmark`.

    Attributes:
        min_observations: minimum number of bearings (or ranges), 3.
        min_parallax_deg: minimum largest angle between two bearing rays (degrees), 45
            (30 gave divergent guesses in a prototype, design page section 8).
        max_range: maximum distance (m) of the point from every observing sensor, 15.
        gauss_newton_steps: Gauss-Newton iterations on the point after the linear solve, 5.
    """

    min_observations: int = 3
    min_parallax_deg: float = 45.0
    max_range: float = 15.0
    gauss_newton_steps: int = 5

    def __post_init__(self) -> None:
        if not (isinstance(self.min_observations, int) and self.min_observations >= 2):
            raise ConfigurationError(
                f"min_observations must be an integer >= 2, got {self.min_observations!r}"
            )
        if not (math.isfinite(self.min_parallax_deg) and 0.0 <= self.min_parallax_deg <= 180.0):
            raise ConfigurationError(
                f"min_parallax_deg must be in [0, 180], got {self.min_parallax_deg!r}"
            )
        if not self.max_range > 0.0:
            raise ConfigurationError(f"max_range must be positive, got {self.max_range!r}")
        if not (isinstance(self.gauss_newton_steps, int) and self.gauss_newton_steps >= 0):
            raise ConfigurationError(
                f"gauss_newton_steps must be an integer >= 0, got {self.gauss_newton_steps!r}"
            )


def _sensor_positions(
    poses: ArrayLike, sensor_offsets: ArrayLike | None
) -> tuple[FloatArray, FloatArray]:
    """Validated ``(poses (n,3), s (n,2))`` with ``s = p_R + C(phi) d`` (global frame)."""
    pose_arr = np.asarray(poses, dtype=float)
    if pose_arr.ndim != 2 or pose_arr.shape[1] != 3:
        raise ConfigurationError(f"poses must have shape (n, 3), got {pose_arr.shape}")
    n = pose_arr.shape[0]
    if sensor_offsets is None:
        offsets = np.zeros((n, 2))
    else:
        offsets = np.asarray(sensor_offsets, dtype=float)
        if offsets.shape != (n, 2):
            raise ConfigurationError(
                f"sensor_offsets must have shape ({n}, 2), got {offsets.shape}"
            )
    if not (np.isfinite(pose_arr).all() and np.isfinite(offsets).all()):
        raise NonFiniteError("poses and sensor offsets must be finite")
    cos_phi, sin_phi = np.cos(pose_arr[:, 2]), np.sin(pose_arr[:, 2])
    s = pose_arr[:, :2] + np.column_stack(
        [cos_phi * offsets[:, 0] - sin_phi * offsets[:, 1],
         sin_phi * offsets[:, 0] + cos_phi * offsets[:, 1]]
    )  # fmt: skip
    return pose_arr, s


def _per_pose(values: ArrayLike, n: int, name: str) -> FloatArray:
    """``values`` as ``(n,)`` finite floats, one per pose; named errors otherwise."""
    arr = np.asarray(values, dtype=float)
    if arr.shape != (n,):
        raise ConfigurationError(f"{name} must have shape ({n},), got {arr.shape}")
    if not np.isfinite(arr).all():
        raise NonFiniteError(f"{name} must be finite")
    return arr


def _well_conditioned(normal: FloatArray) -> bool:
    eig = np.linalg.eigvalsh(normal)
    return bool(eig[-1] > 0.0 and eig[0] > _MIN_CONDITION * eig[-1])


def _within_range(point: FloatArray, sensors: FloatArray, max_range: float) -> bool:
    dist = np.hypot(point[0] - sensors[:, 0], point[1] - sensors[:, 1])
    return bool(np.isfinite(point).all() and np.all(dist <= max_range))


def triangulate_bearings(
    poses: ArrayLike,
    bearings: ArrayLike,
    sensor_offsets: ArrayLike | None = None,
    *,
    min_observations: int = 3,
    min_parallax_deg: float = 45.0,
    max_range: float = 15.0,
    gauss_newton_steps: int = 5,
) -> FloatArray | None:
    """Triangulate a landmark from bearings; ``None`` when it fails the acceptance rule.

    Ray ``i`` starts at the sensor ``s_i = p_Ri + C(phi_i) d_i`` with global direction
    ``theta_i = phi_i + b_i``, ``u_i = [cos theta_i, sin theta_i]``, normal
    ``n_i = [-sin theta_i, cos theta_i]``. The linear estimate minimises the squared
    perpendicular distances to the rays::

        (sum_i n_i n_i^T) p = sum_i n_i n_i^T s_i

    It is then refined by ``gauss_newton_steps`` Gauss-Newton steps on the wrapped bearing
    residuals ``r_i = wrap(b_i - (atan2(p - s_i) - phi_i))`` (unweighted: all bearings are taken
    as equally accurate), with ``d atan2(p - s_i) / dp = [-dy, dx] / |p - s_i|^2``.

    Accepted when: at least ``min_observations`` bearings; parallax ``max_ij angle(u_i, u_j) >=
    min_parallax_deg``; the normal matrix is well conditioned; the linear and the refined point
    have positive depth ``u_i^T (p - s_i) > 0`` along every ray and range ``|p - s_i| <=
    max_range`` from every sensor.

    Args:
        poses: ``(n, 3)`` robot poses ``[x, y, phi]`` (global frame).
        bearings: ``(n,)`` bearings in the sensor frame (rad).
        sensor_offsets: ``(n, 2)`` sensor positions in the robot frame, or ``None`` for zero.
        min_observations: see :class:`InitializationSettings` (3).
        min_parallax_deg: see :class:`InitializationSettings` (45).
        max_range: see :class:`InitializationSettings` (15 m).
        gauss_newton_steps: see :class:`InitializationSettings` (5).

    Returns:
        The landmark position ``p_landmark_in_global`` (2-vector) or ``None``.
    """
    settings = InitializationSettings(
        min_observations, min_parallax_deg, max_range, gauss_newton_steps
    )
    pose_arr, sensors = _sensor_positions(poses, sensor_offsets)
    b = _per_pose(bearings, pose_arr.shape[0], "bearings")
    if b.size < settings.min_observations:
        return None
    point = np.zeros(2)
    ok = _triangulate_rays(
        pose_arr[:, 2] + b,
        sensors,
        math.radians(settings.min_parallax_deg),
        settings.max_range,
        settings.gauss_newton_steps,
        point,
    )
    return point if ok else None


@compiled
def _triangulate_rays(
    theta: np.ndarray,
    sensors: np.ndarray,
    min_parallax: float,
    max_range: float,
    gauss_newton_steps: int,
    point: np.ndarray,
) -> bool:
    """The computation of :func:`triangulate_bearings` on rays ``theta`` from ``sensors``.

    Writes the point into ``point``; returns whether it passes the acceptance rule. The 2x2
    normal equations (of the linear estimate and of every Gauss-Newton step) are solved in
    closed form; the conditioning test uses the closed-form eigenvalues of the symmetric 2x2.
    """
    n = theta.shape[0]
    ux, uy = np.cos(theta), np.sin(theta)
    # parallax: the largest angle between two rays (arccos is decreasing)
    smallest = 1.0
    for i in range(n):
        for j in range(i + 1, n):
            smallest = min(smallest, ux[i] * ux[j] + uy[i] * uy[j])
    if np.arccos(max(-1.0, min(1.0, smallest))) < min_parallax:
        return False
    # linear estimate: (sum n n^T) p = sum n n^T s with n = (-uy, ux)
    a = b = c = r0 = r1 = 0.0
    for i in range(n):
        nx, ny = -uy[i], ux[i]
        a += nx * nx
        b += nx * ny
        c += ny * ny
        ns = nx * sensors[i, 0] + ny * sensors[i, 1]
        r0 += nx * ns
        r1 += ny * ns
    half_trace, half_diff = 0.5 * (a + c), 0.5 * (a - c)
    radius = np.sqrt(half_diff * half_diff + b * b)
    largest = half_trace + radius
    if not (largest > 0.0 and half_trace - radius > _MIN_CONDITION * largest):
        return False
    det = a * c - b * b
    point[0] = (c * r0 - b * r1) / det
    point[1] = (a * r1 - b * r0) / det
    if not _acceptable(point, ux, uy, sensors, max_range):
        return False
    for _ in range(gauss_newton_steps):
        # J^T J step = J^T r with J_i = [-dy, dx] / |d|^2, r_i = wrap(theta_i - atan2(d))
        a = b = c = r0 = r1 = 0.0
        for i in range(n):
            dx, dy = point[0] - sensors[i, 0], point[1] - sensors[i, 1]
            d2 = dx * dx + dy * dy
            jx, jy = -dy / d2, dx / d2
            res = wrap_angle_scalar(theta[i] - np.arctan2(dy, dx))
            a += jx * jx
            b += jx * jy
            c += jy * jy
            r0 += jx * res
            r1 += jy * res
        det = a * c - b * b
        if not det > 0.0:
            break
        s0, s1 = (c * r0 - b * r1) / det, (a * r1 - b * r0) / det
        point[0] += s0
        point[1] += s1
        if not (np.isfinite(point[0]) and np.isfinite(point[1])) or np.hypot(s0, s1) < 1e-12:
            break
    return _acceptable(point, ux, uy, sensors, max_range)


@compiled
def _acceptable(
    point: np.ndarray, ux: np.ndarray, uy: np.ndarray, sensors: np.ndarray, max_range: float
) -> bool:
    """Finite, positive depth along every ray and within ``max_range`` of every sensor."""
    if not (np.isfinite(point[0]) and np.isfinite(point[1])):
        return False
    for i in range(ux.shape[0]):
        dx, dy = point[0] - sensors[i, 0], point[1] - sensors[i, 1]
        if not ux[i] * dx + uy[i] * dy > 0.0 or np.hypot(dx, dy) > max_range:
            return False
    return True


def multilaterate_ranges(
    poses: ArrayLike,
    ranges: ArrayLike,
    sensor_offsets: ArrayLike | None = None,
    *,
    min_observations: int = 3,
    max_range: float = 15.0,
    gauss_newton_steps: int = 5,
) -> FloatArray | None:
    """Least-squares multilateration of a landmark from ranges; ``None`` when it fails.

    Subtracting the mean of ``|p - s_i|^2 = r_i^2`` over ``i`` gives the linear system
    ``2 (s_i - s_mean)^T p = |s_i|^2 - mean|s|^2 - r_i^2 + mean(r^2)``, solved in the
    least-squares sense and refined by Gauss-Newton on ``r_i - |p - s_i|``. Requires at least
    ``min_observations`` ranges, sensors not (nearly) on a line (else the mirror image is as good)
    and ``|p - s_i| <= max_range``. Sensors nearly on a line still leave a mirror ambiguity that
    this cannot resolve.
    """
    pose_arr, sensors = _sensor_positions(poses, sensor_offsets)
    r = _per_pose(ranges, pose_arr.shape[0], "ranges")
    if r.size < max(min_observations, 3):
        return None
    centred = sensors - sensors.mean(axis=0)
    if not _well_conditioned(centred.T @ centred):
        return None
    sq = np.sum(sensors * sensors, axis=1)
    rhs = sq - sq.mean() - r * r + np.mean(r * r)
    point = np.linalg.lstsq(2.0 * centred, rhs, rcond=None)[0]
    for _ in range(gauss_newton_steps):
        delta = point - sensors
        dist = np.hypot(delta[:, 0], delta[:, 1])
        if np.any(dist <= 0.0):
            return None
        step = np.linalg.lstsq(delta / dist[:, None], r - dist, rcond=None)[0]
        point = point + step
        if not np.isfinite(point).all() or np.linalg.norm(step) < 1e-12:
            break
    return point if _within_range(point, sensors, max_range) else None


def _invert_full_measurement(pose: FloatArray, obs: Observation) -> FloatArray:
    """``p_L = p_R + C(phi) (d + p_landmark_in_sensor)`` from one bearing-range / position."""
    z = np.asarray(obs.z, dtype=float)
    if obs.kind is MeasurementKind.BEARING_RANGE:
        p_landmark_in_sensor = z[1] * np.array([math.cos(z[0]), math.sin(z[0])])
    else:
        p_landmark_in_sensor = z[:2]
    p_landmark_in_robot = np.asarray(obs.sensor_offset, dtype=float) + p_landmark_in_sensor
    cos_phi, sin_phi = math.cos(pose[2]), math.sin(pose[2])
    rot = np.array([[cos_phi, -sin_phi], [sin_phi, cos_phi]])
    return pose[:2] + rot @ p_landmark_in_robot


def initialize_landmark(
    poses: ArrayLike,
    observations: Sequence[Observation],
    *,
    settings: InitializationSettings | None = None,
) -> FloatArray | None:
    """Initial global position of a landmark from its observations, or ``None``.

    ``poses[i]`` is the robot pose of ``observations[i]``. By priority:

    1. any bearing-range or relative-position observation: the latest one is inverted,
       ``p = p_R + C(phi) (d + r [cos b, sin b])`` (resp. ``d + z``);
    2. bearings: :func:`triangulate_bearings` on the bearing observations;
    3. ranges: :func:`multilaterate_ranges` on the range observations (``None`` below 3).
    """
    cfg = settings or InitializationSettings()
    pose_arr = np.asarray(poses, dtype=float).reshape(-1, 3)
    if pose_arr.shape[0] != len(observations):
        raise ConfigurationError(
            f"got {pose_arr.shape[0]} poses for {len(observations)} observations"
        )
    if not observations:
        return None
    full = (MeasurementKind.BEARING_RANGE, MeasurementKind.RELATIVE_POSITION)
    for i in range(len(observations) - 1, -1, -1):
        if observations[i].kind in full:
            return _invert_full_measurement(pose_arr[i], observations[i])
    kinds = np.array([obs.kind.value for obs in observations])
    for kind in (MeasurementKind.BEARING, MeasurementKind.RANGE):
        mask = kinds == kind.value
        if not mask.any():
            continue
        selected = [obs for obs, m in zip(observations, mask, strict=True) if m]
        values = np.array([float(obs.z[0]) for obs in selected])
        offsets = np.array([np.asarray(obs.sensor_offset, dtype=float) for obs in selected])
        if kind is MeasurementKind.BEARING:
            return triangulate_bearings(
                pose_arr[mask],
                values,
                offsets,
                min_observations=cfg.min_observations,
                min_parallax_deg=cfg.min_parallax_deg,
                max_range=cfg.max_range,
                gauss_newton_steps=cfg.gauss_newton_steps,
            )
        return multilaterate_ranges(
            pose_arr[mask],
            values,
            offsets,
            min_observations=cfg.min_observations,
            max_range=cfg.max_range,
            gauss_newton_steps=cfg.gauss_newton_steps,
        )
    return None


@dataclass(frozen=True)
class EnteringLandmark:
    """A landmark (a new track of it) that enters the estimators at step ``index``.

    The estimator adds the landmark together with the factors of ``earlier`` (buffered
    observations from poses still in the window, as ``(step index, observation)``) and of
    ``current`` (this step's observations of it, also listed in
    :attr:`FrontEndStep.observations`).
    """

    landmark_id: int
    track: int
    index: int
    earlier: tuple[tuple[int, Observation], ...]
    current: tuple[Observation, ...]
    dead_reckoning_position: FloatArray
    settings: InitializationSettings = field(default_factory=InitializationSettings)

    @property
    def observations(self) -> tuple[tuple[int, Observation], ...]:
        """All its observations so far, ``earlier`` then ``current``, with step indices."""
        return self.earlier + tuple((self.index, obs) for obs in self.current)

    def initial_value(self, poses: Mapping[int, ArrayLike]) -> FloatArray:
        """Initial position from the estimator's own pose estimates ``poses[step index]``.

        Runs :func:`initialize_landmark` with the front end's settings on the estimator's poses.
        If that fails (e.g. the estimator's poses give too little parallax or a negative depth)
        it falls back to :attr:`dead_reckoning_position`, the value the entry decision was based
        on, so that every estimator can add every entering landmark.
        """
        indices = [i for i, _ in self.observations]
        missing = [i for i in indices if i not in poses]
        if missing:
            raise UnknownKeyError(
                f"no pose estimate for steps {missing} to initialize landmark {self.landmark_id}"
            )
        estimate = initialize_landmark(
            np.array([np.asarray(poses[i], dtype=float) for i in indices]),
            [obs for _, obs in self.observations],
            settings=self.settings,
        )
        return self.dead_reckoning_position.copy() if estimate is None else estimate


@dataclass(frozen=True)
class FrontEndStep:
    """What the front end makes of one stream step.

    Attributes:
        index: the step index.
        observations: this step's observations whose landmark is active or enters now: add
            them as factors.
        entering: landmarks entering at this step (add them first, with their ``earlier``
            observations).
        dropped: this step's observations of landmarks not yet initialized; they are buffered
            and come back in :attr:`EnteringLandmark.earlier` if the landmark enters while
            their pose is still in the window.
        dead_reckoning_pose: the dead-reckoning pose of this step.
    """

    index: int
    observations: tuple[Observation, ...]
    entering: tuple[EnteringLandmark, ...]
    dropped: tuple[Observation, ...]
    dead_reckoning_pose: FloatArray


class LandmarkFrontEnd:
    """Decides from the stream alone when each landmark (track) enters the estimators.

    Poses are dead-reckoned from ``initial_pose`` with the motion model (paper eq. 2-4).
    Observations of a landmark that is not active are buffered; buffered observations whose
    pose has left the window (the last ``window`` processed steps) are forgotten. A landmark
    enters at the first step at which :func:`initialize_landmark` succeeds on its buffered
    observations with the dead-reckoning poses (bearing-only: the triangulation rule;
    bearing-range / relative position: at its first observation). It then stays active until
    the estimator reports :meth:`landmark_marginalized`; a later observation starts a new
    track, buffered and initialized anew. All estimators make the same calls, so they see the
    same entries.
    """

    def __init__(
        self,
        initial_pose: ArrayLike,
        *,
        window: int = 20,
        settings: InitializationSettings | None = None,
    ) -> None:
        if not (isinstance(window, int) and window >= 1):
            raise ConfigurationError(f"window must be an integer >= 1, got {window!r}")
        pose = np.asarray(initial_pose, dtype=float)
        if pose.shape != (3,) or not np.isfinite(pose).all():
            raise ConfigurationError(f"initial_pose must be 3 finite numbers, got {pose}")
        self.window = window
        self.settings = settings or InitializationSettings()
        self._initial_pose = pose
        self._poses: dict[int, FloatArray] = {}
        self._window_indices: deque[int] = deque(maxlen=window)
        self._buffer: dict[int, list[tuple[int, Observation]]] = {}
        self._active: set[int] = set()
        self._tracks: dict[int, int] = {}

    @classmethod
    def run(
        cls, stream: Stream, *, window: int = 20, settings: InitializationSettings | None = None
    ) -> list[FrontEndStep]:
        """Process a whole stream without marginalization reports (for inspection)."""
        front_end = cls(stream.initial_pose, window=window, settings=settings)
        return [front_end.process(step) for step in stream]

    def fork(self) -> LandmarkFrontEnd:
        """An independent copy in the same state, sharing the (immutable) observations."""
        other = LandmarkFrontEnd(self._initial_pose, window=self.window, settings=self.settings)
        other._poses = dict(self._poses)
        other._window_indices = deque(self._window_indices, maxlen=self.window)
        other._buffer = {k: list(v) for k, v in self._buffer.items()}
        other._active = set(self._active)
        other._tracks = dict(self._tracks)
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
        self._active.discard(landmark_id)
        self._buffer.pop(landmark_id, None)

    def _dead_reckon(self, step: Step) -> FloatArray:
        if not self._window_indices:
            return self._initial_pose.copy()
        last = self._window_indices[-1]
        if step.index <= last:
            raise TimestampError(f"step index {step.index} does not follow step {last}")
        if step.odometry is None:
            raise DataFormatError(f"step {step.index} has no odometry")
        return apply_odometry(self._poses[last], step.odometry.u)

    def _advance_window(self, index: int, pose: FloatArray) -> None:
        if len(self._window_indices) == self.window:
            self._poses.pop(self._window_indices[0])
        self._window_indices.append(index)
        self._poses[index] = pose
        for landmark_id in list(self._buffer):
            kept = [(i, obs) for i, obs in self._buffer[landmark_id] if i in self._poses]
            if kept:
                self._buffer[landmark_id] = kept
            else:
                del self._buffer[landmark_id]

    def process(self, step: Step) -> FrontEndStep:
        """Consume the next step (the first one's odometry is ignored)."""
        pose = self._dead_reckon(step)
        self._advance_window(step.index, pose)
        by_landmark: dict[int, list[Observation]] = {}
        for obs in step.observations:
            by_landmark.setdefault(obs.landmark_id, []).append(obs)
        entering: list[EnteringLandmark] = []
        dropped: list[Observation] = []
        for landmark_id, current in by_landmark.items():
            if landmark_id in self._active:
                continue
            earlier = self._buffer.get(landmark_id, [])
            candidates = earlier + [(step.index, obs) for obs in current]
            position = initialize_landmark(
                np.array([self._poses[i] for i, _ in candidates]),
                [obs for _, obs in candidates],
                settings=self.settings,
            )
            if position is None:
                self._buffer[landmark_id] = candidates
                dropped.extend(current)
                continue
            self._buffer.pop(landmark_id, None)
            self._active.add(landmark_id)
            self._tracks[landmark_id] = self._tracks.get(landmark_id, 0) + 1
            entering.append(
                EnteringLandmark(
                    landmark_id=landmark_id,
                    track=self._tracks[landmark_id] - 1,
                    index=step.index,
                    earlier=tuple(earlier),
                    current=tuple(current),
                    dead_reckoning_position=position,
                    settings=self.settings,
                )
            )
        used = tuple(obs for obs in step.observations if obs.landmark_id in self._active)
        return FrontEndStep(
            index=step.index,
            observations=used,
            entering=tuple(entering),
            dropped=tuple(dropped),
            dead_reckoning_pose=pose.copy(),
        )
