"""Landmark initialization: bearing-only triangulation, multilateration and the admission test.

Conventions (design page section 1): a pose is ``[x, y, phi]`` in the global frame, ``C(phi)``
the 2x2 rotation; a sensor sits at ``d`` (``sensor_offset``) in the robot frame, i.e. at
``s = p_R + C(phi) d`` in the global frame with the robot's heading. An observation measures
``p_landmark_in_sensor = C(phi)^T (p_L - p_R) - d`` (paper eq. 8-11).

Bearing-only initialization (design page section 8): a bearing ``b`` is a ray from ``s`` with
global direction ``theta = phi + b``. A landmark is triangulated from at least 3 bearings whose
rays span at least 45 degrees of parallax, by least-squares ray intersection, and accepted only
with positive depth along every ray and range <= 15 m from every sensor, after a few
Gauss-Newton steps on the point alone (:func:`triangulate_bearings`). The admission test
(:func:`admit_bearings`) adds chi-square tests from the noise model: the bearing residuals
must be consistent with one point, and the point's confidence region must lie in front of every
sensor (a well-conditioned depth).

The landmark front end that uses these tests is :mod:`swf_gtsam.front_end`.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from swf_gtsam.compiled import compiled
from swf_gtsam.errors import (
    ConfigurationError,
    NonFiniteError,
)
from swf_gtsam.geometry import wrap_angle, wrap_angle_scalar
from swf_gtsam.stream import MeasurementKind, Observation

__all__ = [
    "InitializationSettings",
    "triangulate_bearings",
    "multilaterate_ranges",
    "initialize_landmark",
    "Admission",
    "bearing_D_pose",
    "admit_bearings",
    "admit_landmark",
    "point_from_robot_frame",
]

FloatArray = NDArray[np.float64]

# Reject a least-squares solve whose normal matrix has eigenvalue ratio below this.
_MIN_CONDITION = 1e-9


@functools.lru_cache(maxsize=256)
def chi2_quantile(confidence: float, dof: int) -> float:
    """``chi2_dof^-1(confidence)`` (``scipy.stats.chi2.ppf``), cached per argument pair.

    The admission test asks for the same few quantiles thousands of times per run, and
    ``ppf`` costs far more than the test's arithmetic; the cached value is ``ppf``'s own.
    """
    from scipy.stats import chi2 as chi2_distribution

    return chi2_distribution.ppf(confidence, dof)  # type: ignore[no-any-return]


@dataclass(frozen=True)
class InitializationSettings:
    """Acceptance rule of :func:`triangulate_bearings` / :func:`initialize_landmark`.

    Attributes:
        min_observations: minimum number of bearings (or ranges), 3.
        min_parallax_deg: minimum largest angle between two bearing rays (degrees), 45
            (30 gave divergent guesses in a prototype, design page section 8).
        max_range: maximum distance (m) of the point from every observing sensor, 15.
        gauss_newton_steps: Gauss-Newton iterations on the point after the linear solve, 5.
        confidence: probability of the chi-square quantiles of :func:`admit_bearings`, 0.99:
            the bearing residuals must lie within the ``confidence`` quantile of their
            chi-square distribution, and the point's ``confidence`` region must lie in front of
            every sensor. Not tuned on results: a consistent landmark is refused with
            probability ``1 - confidence`` per test and then only waits for the next step.
    """

    min_observations: int = 3
    min_parallax_deg: float = 45.0
    max_range: float = 15.0
    gauss_newton_steps: int = 5
    confidence: float = 0.99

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
        if not 0.0 < self.confidence < 1.0:
            raise ConfigurationError(f"confidence must be in (0, 1), got {self.confidence!r}")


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
    weights: FloatArray | None = None,
) -> FloatArray | None:
    """Triangulate a landmark from bearings; ``None`` when it fails the geometric rule.

    Ray ``i`` starts at the sensor ``s_i = p_Ri + C(phi_i) d_i`` with global direction
    ``theta_i = phi_i + b_i``, ``u_i = [cos theta_i, sin theta_i]``, normal
    ``n_i = [-sin theta_i, cos theta_i]``. The linear estimate minimises the squared
    perpendicular distances to the rays::

        (sum_i n_i n_i^T) p = sum_i n_i n_i^T s_i

    It is then refined by ``gauss_newton_steps`` Gauss-Newton steps on the wrapped bearing
    residuals ``r_i = wrap(b_i - (atan2(p - s_i) - phi_i))`` weighted by ``weights`` (``1 /
    sigma_i^2``; ``None``: unweighted), with ``d atan2(p - s_i) / dp = [-dy, dx] / |p - s_i|^2``.
    The statistical part of the acceptance test is :func:`admit_bearings`.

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
        weights: ``(n,)`` positive Gauss-Newton weights, or ``None`` for ones.

    Returns:
        The landmark position (2-vector, in the frame of ``poses``) or ``None``.
    """
    settings = InitializationSettings(
        min_observations, min_parallax_deg, max_range, gauss_newton_steps
    )
    pose_arr, sensors = _sensor_positions(poses, sensor_offsets)
    return _triangulate_from_sensors(pose_arr, sensors, bearings, settings, weights)


def _triangulate_from_sensors(
    pose_arr: FloatArray,
    sensors: FloatArray,
    bearings: ArrayLike,
    settings: InitializationSettings,
    weights: FloatArray | None,
) -> FloatArray | None:
    """:func:`triangulate_bearings` from the validated poses and their sensor positions.

    ``pose_arr`` and ``sensors`` as :func:`_sensor_positions` returns them; the bearings are
    validated here. :func:`admit_bearings` has them at hand already.
    """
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
        np.ones(b.size) if weights is None else weights,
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
    weights: np.ndarray,
    point: np.ndarray,
) -> bool:
    """The computation of :func:`triangulate_bearings` on rays ``theta`` from ``sensors``.

    The Gauss-Newton steps weight bearing ``i`` by ``weights[i]`` (``1 / sigma_i^2``; ones:
    unweighted). Writes the point into ``point``; returns whether it passes the acceptance
    rule. The 2x2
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
        # J^T W J step = J^T W r with J_i = [-dy, dx] / |d|^2, r_i = wrap(theta_i - atan2(d))
        a = b = c = r0 = r1 = 0.0
        for i in range(n):
            dx, dy = point[0] - sensors[i, 0], point[1] - sensors[i, 1]
            d2 = dx * dx + dy * dy
            jx, jy = -dy / d2, dx / d2
            res = wrap_angle_scalar(theta[i] - np.arctan2(dy, dx))
            w = weights[i]
            a += w * jx * jx
            b += w * jx * jy
            c += w * jy * jy
            r0 += w * jx * res
            r1 += w * jy * res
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


def point_from_robot_frame(pose: FloatArray, p_in_robot: FloatArray) -> FloatArray:
    """``p = p_R + C(phi) p_in_robot``: a point in the robot frame of ``pose`` carried out."""
    cos_phi, sin_phi = math.cos(pose[2]), math.sin(pose[2])
    rot = np.array([[cos_phi, -sin_phi], [sin_phi, cos_phi]])
    return pose[:2] + rot @ p_in_robot


def _invert_full_measurement(pose: FloatArray, obs: Observation) -> FloatArray:
    """``p_L = p_R + C(phi) (d + p_landmark_in_sensor)`` from one bearing-range / position."""
    z = np.asarray(obs.z, dtype=float)
    if obs.kind is MeasurementKind.BEARING_RANGE:
        p_landmark_in_sensor = z[1] * np.array([math.cos(z[0]), math.sin(z[0])])
    else:
        p_landmark_in_sensor = z[:2]
    p_landmark_in_robot = np.asarray(obs.sensor_offset, dtype=float) + p_landmark_in_sensor
    return point_from_robot_frame(pose, p_landmark_in_robot)


@dataclass(frozen=True)
class Admission:
    """A landmark position that passed the admission test.

    Attributes:
        position: the landmark position in the frame of the poses it was computed from (in the
            front end: the robot frame of the anchor pose).
        covariance: its 2x2 covariance ``P`` (bearing-only; ``None`` for other kinds).
        chi2: the bearing residuals' chi-square statistic (``nan`` for other kinds).
        dof: its degrees of freedom, ``n - 2`` (0 for other kinds).
    """

    position: FloatArray
    covariance: FloatArray | None = None
    chi2: float = math.nan
    dof: int = 0


def bearing_D_pose(pose: ArrayLike, sensor_offset: ArrayLike, point: ArrayLike) -> FloatArray:
    """``d b / d pose`` (3-vector, global additive error) of ``b = atan2(p - s) - phi``.

    With ``s = p_R + C(phi) d`` and ``j = [-dy, dx] / |p - s|^2`` (``[dx, dy] = p - s``)::

        d b / d p_R = -j,    d b / d phi = -j^T J C(phi) d - 1      (J = C(pi/2)).
    """
    pose_arr = np.asarray(pose, dtype=float)
    offset = np.asarray(sensor_offset, dtype=float)
    cos_phi, sin_phi = math.cos(pose_arr[2]), math.sin(pose_arr[2])
    rotated = np.array([cos_phi * offset[0] - sin_phi * offset[1],
                        sin_phi * offset[0] + cos_phi * offset[1]])  # fmt: skip
    delta = np.asarray(point, dtype=float) - pose_arr[:2] - rotated
    j = np.array([-delta[1], delta[0]]) / float(delta @ delta)
    sensor_D_phi = np.array([-rotated[1], rotated[0]])  # J C(phi) d
    return np.array([-j[0], -j[1], -float(j @ sensor_D_phi) - 1.0])


def admit_bearings(
    poses: ArrayLike,
    bearings: ArrayLike,
    bearing_variances: ArrayLike,
    sensor_offsets: ArrayLike | None = None,
    pose_covariances: ArrayLike | None = None,
    *,
    settings: InitializationSettings | None = None,
) -> Admission | None:
    """The admission test of a bearing-only landmark; ``None`` when it must wait.

    First the geometric rule of :func:`triangulate_bearings` (at least ``min_observations``
    bearings, ``min_parallax_deg`` of parallax, positive depth along every measured ray, range
    ``<= max_range``; Gauss-Newton weighted by ``1 / R_i``). Then, at the point ``p``, with the
    bearing's variance grown by its pose's uncertainty ``Sigma_i`` (``pose_covariances``; the
    dead-reckoned relative poses in the front end)::

        sigma_i^2 = R_i + h_i Sigma_i h_i^T,    h_i = d b_i / d pose_i  (:func:`bearing_D_pose`),
        Lambda = sum_i j_i j_i^T / sigma_i^2,   P = Lambda^-1,   j_i = d b_i / d p,

    (the pose errors of different rays are taken as independent: they share odometry, so this
    is an approximation) it requires, with ``q_m = chi2_m^-1(confidence)``:

    1. consistent bearings: ``sum_i r_i^2 / sigma_i^2 <= q_(n-2)`` (when ``n > 2``), ``r_i``
       the wrapped bearing residuals: the rays agree with one point under the noise model;
    2. a numerically invertible ``Lambda``;
    3. a well-conditioned point: its ``confidence`` region ``(x - p)^T Lambda (x - p) <= q_2``
       stays in front of every sensor along the line of sight, ``|p - s_i| >= sqrt(q_2 e_i^T P
       e_i)`` with ``e_i = (p - s_i) / |p - s_i|``. To first order this is the confidence
       interval of the inverse depth ``1 / |p - s_i|`` excluding 0: the region reaches neither
       behind a sensor nor out to infinity, the directions in which a bearing-only point whose
       depth the data do not fix runs away along its ray.

    Args:
        poses: ``(n, 3)`` poses ``[x, y, phi]`` of the bearings (any common frame).
        bearings: ``(n,)`` bearings in the sensor frame (rad).
        bearing_variances: ``(n,)`` their variances ``R_i`` (rad^2), positive.
        sensor_offsets: ``(n, 2)`` sensor positions in the robot frame, or ``None`` for zero.
        pose_covariances: ``(n, 3, 3)`` covariances of ``poses``, or ``None`` for exact poses.
        settings: the thresholds (:class:`InitializationSettings`).
    """
    cfg = settings or InitializationSettings()
    pose_arr, sensors = _sensor_positions(poses, sensor_offsets)
    n = pose_arr.shape[0]
    b = np.asarray(bearings, dtype=float)
    variances = np.asarray(bearing_variances, dtype=float)
    if variances.shape != (n,) or not (np.isfinite(variances).all() and (variances > 0).all()):
        raise ConfigurationError(
            f"bearing_variances must be {n} positive finite numbers, got {variances}"
        )
    pose_cov = np.zeros((n, 3, 3)) if pose_covariances is None else np.asarray(pose_covariances)
    if pose_cov.shape != (n, 3, 3) or not np.isfinite(pose_cov).all():
        raise ConfigurationError(
            f"pose_covariances must have shape ({n}, 3, 3) and be finite, got {pose_cov.shape}"
        )
    offsets = np.zeros((n, 2)) if sensor_offsets is None else np.asarray(sensor_offsets, float)
    # the sensors of the poses above: what triangulate_bearings would compute again
    point = _triangulate_from_sensors(pose_arr, sensors, b, cfg, 1.0 / variances)
    if point is None:
        return None
    delta = point - sensors
    dist2 = np.sum(delta * delta, axis=1)
    bearing_D_point = np.column_stack([-delta[:, 1], delta[:, 0]]) / dist2[:, None]
    residuals = wrap_angle(b - (np.arctan2(delta[:, 1], delta[:, 0]) - pose_arr[:, 2]))
    h = np.array([bearing_D_pose(pose_arr[i], offsets[i], point) for i in range(n)])
    sigma2 = variances + np.einsum("ni,nij,nj->n", h, pose_cov, h)
    statistic = float(np.sum(residuals**2 / sigma2))
    dof = n - 2
    if dof > 0 and statistic > chi2_quantile(cfg.confidence, dof):
        return None
    information = np.einsum("ni,nj->ij", bearing_D_point / sigma2[:, None], bearing_D_point)
    if not _well_conditioned(information):
        return None
    covariance = np.linalg.inv(information)
    line_of_sight = delta / np.sqrt(dist2)[:, None]
    depth_variance = np.einsum("ni,ij,nj->n", line_of_sight, covariance, line_of_sight)
    if np.any(dist2 < chi2_quantile(cfg.confidence, 2) * depth_variance):
        return None
    return Admission(point, covariance, statistic, dof)


def admit_landmark(
    poses: ArrayLike,
    observations: Sequence[Observation],
    *,
    pose_covariances: ArrayLike | None = None,
    settings: InitializationSettings | None = None,
) -> Admission | None:
    """The admission test of a landmark from its observations; ``None`` when it must wait.

    ``poses[i]`` (covariance ``pose_covariances[i]``, or exact) is the robot pose of
    ``observations[i]``, in any common frame; the result is in that frame. By priority:

    1. any bearing-range or relative-position observation: the latest one is inverted,
       ``p = p_R + C(phi) (d + r [cos b, sin b])`` (resp. ``d + z``); admitted at once;
    2. bearings: :func:`admit_bearings` on the bearing observations (variances ``R``);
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
            return Admission(_invert_full_measurement(pose_arr[i], observations[i]))
    kinds = np.array([obs.kind.value for obs in observations])
    for kind in (MeasurementKind.BEARING, MeasurementKind.RANGE):
        mask = kinds == kind.value
        if not mask.any():
            continue
        selected = [obs for obs, m in zip(observations, mask, strict=True) if m]
        values = np.array([float(obs.z[0]) for obs in selected])
        offsets = np.array([np.asarray(obs.sensor_offset, dtype=float) for obs in selected])
        if kind is MeasurementKind.BEARING:
            return admit_bearings(
                pose_arr[mask],
                values,
                np.array([float(np.asarray(obs.R)[0, 0]) for obs in selected]),
                offsets,
                None if pose_covariances is None else np.asarray(pose_covariances)[mask],
                settings=cfg,
            )
        point = multilaterate_ranges(
            pose_arr[mask],
            values,
            offsets,
            min_observations=cfg.min_observations,
            max_range=cfg.max_range,
            gauss_newton_steps=cfg.gauss_newton_steps,
        )
        return None if point is None else Admission(point)
    return None


def initialize_landmark(
    poses: ArrayLike,
    observations: Sequence[Observation],
    *,
    settings: InitializationSettings | None = None,
) -> FloatArray | None:
    """The position of :func:`admit_landmark` (exact poses), or ``None``."""
    admission = admit_landmark(poses, observations, settings=settings)
    return None if admission is None else admission.position
