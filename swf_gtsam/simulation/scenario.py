"""The paper's simulation (design page section 8): a differential-drive robot on a circle.

The true robot starts at ``[radius, 0, pi/2]`` and drives counter-clockwise around the circle of
the given radius centred at the origin with constant speed ``v`` and angular speed
``omega = v / radius``. Its true pose at step ``k`` (time ``k dt``) is, in closed form,

    p_k = radius [cos(omega k dt), sin(omega k dt)],     phi_k = omega k dt + pi/2 (wrapped),

which the true odometry ``u = unicycle_increment(v, omega, dt)`` reproduces exactly through the
motion model (paper eq. 2-4).

Odometry: the true wheel speeds ``v_r = v + omega a/2``, ``v_l = v - omega a/2`` are measured
with independent Gaussian noise of standard deviation ``wheel_speed_sigma_fraction * |v_wheel|``;
the measured ``(v, omega)`` are integrated exactly over ``dt`` and a lateral slip
``N(0, lateral_sigma^2)`` is added to ``u_y``. ``Q`` is the linear propagation of the wheel
noise (evaluated at the *measured* wheel speeds, as a real robot would) plus
``lateral_sigma^2`` on ``u_y`` (see :func:`swf_gtsam.simulation.motion.wheel_odometry`).

Measurements: every landmark within ``sensing_range`` of the sensor and inside the field of view
yields one observation per step, ``z = h(p_landmark_in_sensor) + v``, ``v ~ N(0, R)``
(paper eq. 8-11), with ``p_landmark_in_sensor = C(phi)^T (p_L - p_R) - sensor_offset``.

Randomness: three independent generators spawned from ``np.random.default_rng(seed)`` draw the
landmarks, the odometry noise and the measurement noise, so changing e.g. the measurement kind
leaves the map and the odometry unchanged.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from swf_gtsam.errors import ConfigurationError
from swf_gtsam.geometry import wrap_angle
from swf_gtsam.simulation.motion import wheel_odometry
from swf_gtsam.stream import MeasurementKind, Observation, Odometry, Step, Stream

__all__ = ["SimulationConfig", "simulate"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class SimulationConfig:
    """Parameters of the circle simulation; the defaults are the paper's setup (section 8).

    Attributes:
        speed: true linear speed ``v`` (m/s), 0.5.
        dt: time step (s), 1.0.
        radius: radius of the circular path (m), 16 (circumference 100.5 m).
        n_steps: number of steps (poses), 1000: 999 odometry steps, 499.5 m, about 5 laps.
        n_landmarks: number of landmarks, 50.
        landmark_offset_min, landmark_offset_max: landmarks lie at a uniformly random angle on
            the circle, offset radially by a uniform ``[min, max]`` distance (m), 1-3, to a random
            side (inside or outside) of the path.
        sensing_range: maximum sensor-to-landmark distance (m) for an observation, 10.
        field_of_view_deg: full field of view (degrees, centred on the robot's x axis), 360.
        measurement_kind: what each observation measures, bearing (the paper's case).
        bearing_sigma_deg: bearing noise standard deviation (degrees), 10 (deliberately large).
        range_sigma: range noise standard deviation (m), 0.1; also the per-axis standard
            deviation of relative-position measurements.
        axle_length: distance between the driven wheels ``a`` (m), 0.5.
        wheel_speed_sigma_fraction: wheel-speed noise standard deviation as a fraction of the
            wheel speed, 0.01 (1 %).
        lateral_sigma: lateral-slip standard deviation per step (m), 1e-3; it makes ``Q``
            positive definite (design page section 1).
        initial_pose_sigma: standard deviations of the prior on the first pose
            ``[sigma_x (m), sigma_y (m), sigma_phi (rad)]``, ``(1e-3, 1e-3, 1e-3)``: the
            estimate starts at the true first pose, which is nearly known.
        sensor_offset: sensor position in the robot frame (m), ``(0, 0)``.
        seed: seed of ``np.random.default_rng``.
    """

    speed: float = 0.5
    dt: float = 1.0
    radius: float = 16.0
    n_steps: int = 1000
    n_landmarks: int = 50
    landmark_offset_min: float = 1.0
    landmark_offset_max: float = 3.0
    sensing_range: float = 10.0
    field_of_view_deg: float = 360.0
    measurement_kind: MeasurementKind = MeasurementKind.BEARING
    bearing_sigma_deg: float = 10.0
    range_sigma: float = 0.1
    axle_length: float = 0.5
    wheel_speed_sigma_fraction: float = 0.01
    lateral_sigma: float = 1e-3
    initial_pose_sigma: tuple[float, float, float] = (1e-3, 1e-3, 1e-3)
    sensor_offset: tuple[float, float] = (0.0, 0.0)
    seed: int = 0

    def __post_init__(self) -> None:
        try:
            kind = MeasurementKind(self.measurement_kind)
        except ValueError as exc:
            raise ConfigurationError(
                f"measurement_kind must be one of {[k.value for k in MeasurementKind]}, "
                f"got {self.measurement_kind!r}"
            ) from exc
        object.__setattr__(self, "measurement_kind", kind)
        for name in ("n_steps", "n_landmarks", "seed"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | np.integer):
                raise ConfigurationError(f"{name} must be an integer, got {value!r}")
        for name in ("initial_pose_sigma", "sensor_offset"):
            object.__setattr__(self, name, tuple(float(x) for x in getattr(self, name)))
        self._validate()

    def _require(self, name: str, ok: bool, rule: str) -> None:
        if not ok:
            raise ConfigurationError(f"{name} must be {rule}, got {getattr(self, name)!r}")

    def _validate(self) -> None:
        positive = (
            "speed",
            "dt",
            "radius",
            "sensing_range",
            "bearing_sigma_deg",
            "range_sigma",
            "axle_length",
            "wheel_speed_sigma_fraction",
            "lateral_sigma",
        )
        for name in positive:
            value = getattr(self, name)
            self._require(name, math.isfinite(value) and value > 0.0, "finite and positive")
        self._require("n_steps", self.n_steps >= 1, ">= 1")
        self._require("n_landmarks", self.n_landmarks >= 0, ">= 0")
        self._require("seed", self.seed >= 0, ">= 0")
        self._require(
            "landmark_offset_min",
            math.isfinite(self.landmark_offset_min) and self.landmark_offset_min >= 0.0,
            "finite and >= 0",
        )
        self._require(
            "landmark_offset_max",
            math.isfinite(self.landmark_offset_max)
            and self.landmark_offset_min <= self.landmark_offset_max < self.radius,
            "finite, >= landmark_offset_min and < radius",
        )
        fov = self.field_of_view_deg
        self._require("field_of_view_deg", math.isfinite(fov) and 0.0 < fov <= 360.0, "in (0, 360]")
        sig = self.initial_pose_sigma
        self._require(
            "initial_pose_sigma",
            len(sig) == 3 and all(math.isfinite(s) and s > 0.0 for s in sig),
            "three finite positive numbers",
        )
        self._require(
            "sensor_offset",
            len(self.sensor_offset) == 2 and all(math.isfinite(s) for s in self.sensor_offset),
            "two finite numbers",
        )

    @property
    def bearing_sigma(self) -> float:
        """Bearing noise standard deviation in radians."""
        return math.radians(self.bearing_sigma_deg)

    @property
    def omega(self) -> float:
        """True angular speed ``v / radius`` (rad/s)."""
        return self.speed / self.radius

    def as_dict(self) -> dict[str, Any]:
        """The fields as plain Python values (the measurement kind as its string value)."""
        out = dataclasses.asdict(self)
        out["measurement_kind"] = self.measurement_kind.value
        return out


def _true_poses(config: SimulationConfig) -> FloatArray:
    """Closed-form true poses on the circle, shape ``(n_steps, 3)``, headings wrapped."""
    angle = config.omega * config.dt * np.arange(config.n_steps)
    return np.column_stack(
        [
            config.radius * np.cos(angle),
            config.radius * np.sin(angle),
            wrap_angle(angle + 0.5 * np.pi),
        ]
    )


def _landmarks(config: SimulationConfig, rng: np.random.Generator) -> FloatArray:
    """Landmarks at random angles, offset 1-3 m (defaults) inside or outside the path."""
    n = config.n_landmarks
    angle = rng.uniform(0.0, 2.0 * np.pi, n)
    offset = rng.uniform(config.landmark_offset_min, config.landmark_offset_max, n)
    side = rng.choice(np.array([-1.0, 1.0]), n)
    dist = config.radius + side * offset
    return np.column_stack([dist * np.cos(angle), dist * np.sin(angle)])


def _odometry(config: SimulationConfig, rng: np.random.Generator) -> list[Odometry]:
    """Measured odometry for steps ``1 .. n_steps-1`` (see the module docstring)."""
    n = config.n_steps - 1
    half_axle = 0.5 * config.axle_length
    true_wheels = np.array(
        [config.speed + config.omega * half_axle, config.speed - config.omega * half_axle]
    )
    frac = config.wheel_speed_sigma_fraction
    wheels = true_wheels + frac * np.abs(true_wheels) * rng.standard_normal((n, 2))
    lateral = config.lateral_sigma * rng.standard_normal(n)
    out = []
    for (v_r, v_l), slip in zip(wheels, lateral, strict=True):
        odo = wheel_odometry(
            float(v_r),
            float(v_l),
            config.axle_length,
            config.dt,
            frac * abs(float(v_r)),
            frac * abs(float(v_l)),
            config.lateral_sigma,
        )
        out.append(Odometry(u=odo.u + np.array([0.0, slip, 0.0]), Q=odo.Q))
    return out


def _measurement(
    config: SimulationConfig, p_landmark_in_sensor: FloatArray, rng: np.random.Generator
) -> tuple[FloatArray, FloatArray]:
    """Noisy measurement ``z`` and its covariance ``R`` for one landmark (paper eq. 8-11)."""
    kind = config.measurement_kind
    bearing = math.atan2(p_landmark_in_sensor[1], p_landmark_in_sensor[0])
    dist = float(np.hypot(*p_landmark_in_sensor))
    sb, sr = config.bearing_sigma, config.range_sigma
    if kind is MeasurementKind.BEARING:
        z = np.array([bearing + sb * rng.standard_normal()])
        return wrap_angle(z), np.array([[sb**2]])
    if kind is MeasurementKind.RANGE:
        return np.array([dist + sr * rng.standard_normal()]), np.array([[sr**2]])
    if kind is MeasurementKind.BEARING_RANGE:
        noise = rng.standard_normal(2)
        z = np.array([float(wrap_angle(bearing + sb * noise[0])), dist + sr * noise[1]])
        return z, np.diag([sb**2, sr**2])
    return p_landmark_in_sensor + sr * rng.standard_normal(2), sr**2 * np.eye(2)


def _observations(
    config: SimulationConfig, pose: FloatArray, landmarks: FloatArray, rng: np.random.Generator
) -> tuple[Observation, ...]:
    """One observation of every landmark in range and field of view, ordered by id."""
    cos_phi, sin_phi = math.cos(pose[2]), math.sin(pose[2])
    rot_t = np.array([[cos_phi, sin_phi], [-sin_phi, cos_phi]])
    offset = np.asarray(config.sensor_offset, dtype=float)
    p_in_sensor = (landmarks - pose[:2]) @ rot_t.T - offset
    dist = np.hypot(p_in_sensor[:, 0], p_in_sensor[:, 1])
    visible = (dist <= config.sensing_range) & (dist > 0.0)
    if config.field_of_view_deg < 360.0:
        bearing = np.arctan2(p_in_sensor[:, 1], p_in_sensor[:, 0])
        visible &= np.abs(bearing) <= 0.5 * math.radians(config.field_of_view_deg)
    out = []
    for landmark_id in np.flatnonzero(visible):
        z, cov = _measurement(config, p_in_sensor[landmark_id], rng)
        out.append(
            Observation(
                landmark_id=int(landmark_id),
                kind=config.measurement_kind,
                z=z,
                R=cov,
                sensor_offset=offset.copy(),
            )
        )
    return tuple(out)


def simulate(config: SimulationConfig | None = None) -> Stream:
    """Simulate one run of the circle scenario (module docstring) as a :class:`Stream`.

    Deterministic for a given ``config`` (including ``seed``). Step 0 carries no odometry and the
    observations from the first pose; every step carries its true pose; ``initial_pose`` is the
    true first pose and ``true_landmarks`` maps landmark id (0 .. n_landmarks-1) to position.
    ``metadata`` holds ``config`` (:meth:`SimulationConfig.as_dict`), ``mean_visible``,
    ``min_visible``, ``max_visible`` (observations per step), ``path_length`` (arc length, m)
    and ``laps``.
    """
    config = SimulationConfig() if config is None else config
    rng_landmarks, rng_odometry, rng_measurements = np.random.default_rng(config.seed).spawn(3)
    landmarks = _landmarks(config, rng_landmarks)
    poses = _true_poses(config)
    odometry: list[Odometry | None] = [None, *_odometry(config, rng_odometry)]
    steps = []
    for k in range(config.n_steps):
        steps.append(
            Step(
                index=k,
                time=k * config.dt,
                odometry=odometry[k],
                observations=_observations(config, poses[k], landmarks, rng_measurements),
                true_pose=poses[k].copy(),
            )
        )
    counts = np.array([len(s.observations) for s in steps])
    path_length = config.speed * config.dt * (config.n_steps - 1)
    metadata: dict[str, Any] = {
        "generator": "swf_gtsam.simulation.simulate",
        "config": config.as_dict(),
        "mean_visible": float(counts.mean()),
        "min_visible": int(counts.min()),
        "max_visible": int(counts.max()),
        "path_length": path_length,
        "laps": path_length / (2.0 * np.pi * config.radius),
    }
    return Stream(
        name=f"circle-sim-{config.measurement_kind.value}-seed{config.seed}",
        steps=tuple(steps),
        initial_pose=poses[0].copy(),
        initial_pose_sigma=np.asarray(config.initial_pose_sigma, dtype=float),
        true_landmarks={i: landmarks[i].copy() for i in range(config.n_landmarks)},
        metadata=metadata,
    )
