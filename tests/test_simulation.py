"""Tests of the circle simulator and the unicycle odometry helpers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from swf_gtsam.errors import ConfigurationError
from swf_gtsam.geometry import apply_odometry, wrap_angle
from swf_gtsam.simulation import (
    SimulationConfig,
    simulate,
    unicycle_increment,
    unicycle_increment_jacobian,
    unicycle_odometry,
    wheel_noise_to_unicycle_covariance,
    wheel_odometry,
    wheel_speeds_to_unicycle,
)
from swf_gtsam.stream import MeasurementKind, Stream


@pytest.fixture(scope="module")
def default_stream() -> Stream:
    return simulate(SimulationConfig(seed=3))


def stream_arrays(stream: Stream) -> list[np.ndarray]:
    out = [stream.initial_pose, stream.initial_pose_sigma, stream.true_poses()]
    for step in stream:
        if step.odometry is not None:
            out += [step.odometry.u, step.odometry.Q]
        for obs in step.observations:
            out += [np.array([obs.landmark_id]), obs.z, obs.R, obs.sensor_offset]
    assert stream.true_landmarks is not None
    out += [stream.true_landmarks[i] for i in sorted(stream.true_landmarks)]
    return out


# --- determinism -------------------------------------------------------------------------------


def test_same_seed_is_bit_identical() -> None:
    cfg = SimulationConfig(n_steps=200, seed=11)
    a, b = stream_arrays(simulate(cfg)), stream_arrays(simulate(cfg))
    assert len(a) == len(b)
    assert all(x.shape == y.shape and np.array_equal(x, y) for x, y in zip(a, b, strict=True))


def test_different_seed_differs() -> None:
    a = simulate(SimulationConfig(n_steps=50, seed=1))
    b = simulate(SimulationConfig(n_steps=50, seed=2))
    assert a.true_landmarks is not None and b.true_landmarks is not None
    assert not np.allclose(a.true_landmarks[0], b.true_landmarks[0])
    assert a.steps[1].odometry is not None and b.steps[1].odometry is not None
    assert not np.array_equal(a.steps[1].odometry.u, b.steps[1].odometry.u)


def test_measurement_kind_does_not_change_map_or_odometry() -> None:
    a = simulate(SimulationConfig(n_steps=30, seed=5))
    b = simulate(SimulationConfig(n_steps=30, seed=5, measurement_kind=MeasurementKind.RANGE))
    assert a.true_landmarks is not None and b.true_landmarks is not None
    assert all(np.array_equal(a.true_landmarks[i], b.true_landmarks[i]) for i in a.true_landmarks)
    for sa, sb in zip(a.steps[1:], b.steps[1:], strict=True):
        assert sa.odometry is not None and sb.odometry is not None
        assert np.array_equal(sa.odometry.u, sb.odometry.u)


# --- structure ---------------------------------------------------------------------------------


def test_stream_structure(default_stream: Stream) -> None:
    cfg = SimulationConfig()
    assert len(default_stream) == cfg.n_steps
    first = default_stream.steps[0]
    assert first.odometry is None
    assert len(first.observations) > 0
    assert all(s.odometry is not None for s in default_stream.steps[1:])
    assert default_stream.has_ground_truth
    assert np.array_equal(default_stream.initial_pose, default_stream.true_poses()[0])
    assert np.allclose(default_stream.initial_pose_sigma, cfg.initial_pose_sigma)
    assert default_stream.true_landmarks is not None
    assert sorted(default_stream.true_landmarks) == list(range(cfg.n_landmarks))
    assert [s.index for s in default_stream] == list(range(cfg.n_steps))
    assert np.allclose([s.time for s in default_stream], np.arange(cfg.n_steps) * cfg.dt)
    assert default_stream.metadata["config"]["measurement_kind"] == "bearing"
    assert math.isclose(default_stream.metadata["path_length"], 499.5)
    assert 4.9 < default_stream.metadata["laps"] < 5.0


def test_landmarks_offset_from_path(default_stream: Stream) -> None:
    assert default_stream.true_landmarks is not None
    pts = np.array(list(default_stream.true_landmarks.values()))
    offset = np.abs(np.hypot(pts[:, 0], pts[:, 1]) - 16.0)
    assert np.all((offset >= 1.0) & (offset <= 3.0))
    inside = np.hypot(pts[:, 0], pts[:, 1]) < 16.0
    assert 0 < inside.sum() < len(pts)  # both sides of the path


def test_mean_visible_about_ten(default_stream: Stream) -> None:
    counts = np.array([len(s.observations) for s in default_stream])
    assert math.isclose(default_stream.metadata["mean_visible"], counts.mean())
    assert default_stream.metadata["min_visible"] == counts.min()
    # The paper: "about 10 landmarks visible at each step" (prototype: 9.94).
    assert 9.0 < counts.mean() < 11.0


def test_observations_are_exactly_the_landmarks_in_range(default_stream: Stream) -> None:
    assert default_stream.true_landmarks is not None
    pts = np.array([default_stream.true_landmarks[i] for i in range(50)])
    for step in default_stream.steps[::37]:
        assert step.true_pose is not None
        dist = np.hypot(*(pts - step.true_pose[:2]).T)
        expected = list(np.flatnonzero(dist <= 10.0))
        assert [o.landmark_id for o in step.observations] == expected


# --- truth and odometry ------------------------------------------------------------------------


def test_truth_is_on_the_circle_and_consistent_with_motion_model(default_stream: Stream) -> None:
    cfg = SimulationConfig()
    poses = default_stream.true_poses()
    assert np.allclose(np.hypot(poses[:, 0], poses[:, 1]), cfg.radius, atol=1e-12, rtol=0)
    u_true = unicycle_increment(cfg.speed, cfg.speed / cfg.radius, cfg.dt)
    # one step at a time
    stepped = apply_odometry(poses[:-1], u_true)
    assert np.allclose(stepped[:, :2], poses[1:, :2], atol=1e-12, rtol=0)
    assert np.allclose(wrap_angle(stepped[:, 2] - poses[1:, 2]), 0.0, atol=1e-12)
    # accumulated over the whole run from the first pose
    pose = poses[0]
    for k in range(1, len(poses)):
        pose = apply_odometry(pose, u_true)
        assert np.allclose(pose[:2], poses[k, :2], atol=1e-9, rtol=0)
        assert abs(wrap_angle(pose[2] - poses[k, 2])) < 1e-9


def test_odometry_noise_matches_q(default_stream: Stream) -> None:
    cfg = SimulationConfig()
    u_true = unicycle_increment(cfg.speed, cfg.speed / cfg.radius, cfg.dt)
    whitened = []
    for step in default_stream.steps[1:]:
        assert step.odometry is not None
        q = step.odometry.Q
        assert np.allclose(q, q.T)
        assert np.linalg.eigvalsh(q)[0] > 0.0
        chol = np.linalg.cholesky(q)
        whitened.append(np.linalg.solve(chol, u_true - step.odometry.u))
    e = np.array(whitened)
    n = len(e)
    # mean ~ 0 (std 1/sqrt(n) per axis), covariance ~ I (std sqrt(2/n) on the diagonal,
    # 1/sqrt(n) off it): 5-sigma bounds.
    assert np.all(np.abs(e.mean(axis=0)) < 5.0 / math.sqrt(n))
    cov = np.cov(e.T)
    assert np.all(np.abs(np.diag(cov) - 1.0) < 5.0 * math.sqrt(2.0 / n))
    off = cov[~np.eye(3, dtype=bool)]
    assert np.all(np.abs(off) < 5.0 / math.sqrt(n))


def test_odometry_noise_sigma_scales_with_config() -> None:
    base = simulate(SimulationConfig(n_steps=300, seed=4))
    big = simulate(SimulationConfig(n_steps=300, seed=4, wheel_speed_sigma_fraction=0.05))
    for a, b in zip(base.steps[1:], big.steps[1:], strict=True):
        assert a.odometry is not None and b.odometry is not None
        # heading variance ~ (fraction)^2: 25 times larger
        assert 20.0 < b.odometry.Q[2, 2] / a.odometry.Q[2, 2] < 30.0


# --- measurements ------------------------------------------------------------------------------


def _true_measurements(stream: Stream) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(z, true p_landmark_in_sensor, R) stacked over all observations."""
    assert stream.true_landmarks is not None
    zs, rels, rs = [], [], []
    for step in stream:
        assert step.true_pose is not None
        x, y, phi = step.true_pose
        rot_t = np.array([[math.cos(phi), math.sin(phi)], [-math.sin(phi), math.cos(phi)]])
        for obs in step.observations:
            rel = rot_t @ (stream.true_landmarks[obs.landmark_id] - [x, y]) - obs.sensor_offset
            zs.append(obs.z)
            rels.append(rel)
            rs.append(obs.R)
    return np.array(zs), np.array(rels), np.array(rs)


def test_bearing_noise_statistics(default_stream: Stream) -> None:
    z, rel, cov = _true_measurements(default_stream)
    sigma = math.radians(10.0)
    assert np.allclose(cov[:, 0, 0], sigma**2)
    err = wrap_angle(z[:, 0] - np.arctan2(rel[:, 1], rel[:, 0]))
    n = len(err)
    assert abs(err.mean()) < 5.0 * sigma / math.sqrt(n)
    # sample std of a Gaussian: relative standard error 1/sqrt(2(n-1))
    assert abs(err.std(ddof=1) / sigma - 1.0) < 5.0 / math.sqrt(2.0 * (n - 1))


def test_bearing_range_and_sensor_offset() -> None:
    cfg = SimulationConfig(
        n_steps=400,
        seed=8,
        measurement_kind=MeasurementKind.BEARING_RANGE,
        range_sigma=0.2,
        sensor_offset=(0.3, -0.1),
    )
    stream = simulate(cfg)
    z, rel, cov = _true_measurements(stream)
    assert z.shape[1] == 2 and cov.shape[1:] == (2, 2)
    assert np.allclose(cov[0], np.diag([cfg.bearing_sigma**2, 0.04]))
    err_r = z[:, 1] - np.hypot(rel[:, 0], rel[:, 1])
    err_b = wrap_angle(z[:, 0] - np.arctan2(rel[:, 1], rel[:, 0]))
    n = len(err_r)
    assert abs(err_r.std(ddof=1) / 0.2 - 1.0) < 5.0 / math.sqrt(2.0 * (n - 1))
    assert abs(err_b.std(ddof=1) / cfg.bearing_sigma - 1.0) < 5.0 / math.sqrt(2.0 * (n - 1))
    assert abs(np.corrcoef(err_r, err_b)[0, 1]) < 5.0 / math.sqrt(n)
    assert np.all(np.hypot(rel[:, 0], rel[:, 1]) <= cfg.sensing_range)


def test_range_and_relative_position_kinds() -> None:
    rng_stream = simulate(SimulationConfig(n_steps=20, measurement_kind=MeasurementKind.RANGE))
    rel_stream = simulate(
        SimulationConfig(n_steps=20, measurement_kind=MeasurementKind("relative_position"))
    )
    obs_r = rng_stream.steps[5].observations[0]
    obs_p = rel_stream.steps[5].observations[0]
    assert obs_r.kind is MeasurementKind.RANGE and obs_r.z.shape == (1,)
    assert obs_p.kind is MeasurementKind.RELATIVE_POSITION and obs_p.z.shape == (2,)
    assert np.allclose(obs_p.R, 0.01 * np.eye(2))


def test_field_of_view_limits_visibility() -> None:
    full = simulate(SimulationConfig(n_steps=200, seed=2))
    half = simulate(SimulationConfig(n_steps=200, seed=2, field_of_view_deg=180.0))
    z, _, _ = _true_measurements(half)
    assert np.mean([len(s.observations) for s in half]) < np.mean(
        [len(s.observations) for s in full]
    )
    assert len(z) > 0


# --- config validation -------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("speed", 0.0),
        ("dt", -1.0),
        ("radius", float("nan")),
        ("n_steps", 0),
        ("n_steps", 2.5),
        ("n_landmarks", -1),
        ("landmark_offset_min", -1.0),
        ("landmark_offset_max", 0.5),
        ("sensing_range", 0.0),
        ("field_of_view_deg", 400.0),
        ("measurement_kind", "sonar"),
        ("bearing_sigma_deg", 0.0),
        ("range_sigma", -0.1),
        ("axle_length", 0.0),
        ("wheel_speed_sigma_fraction", 0.0),
        ("lateral_sigma", 0.0),
        ("initial_pose_sigma", (1.0, 1.0)),
        ("initial_pose_sigma", (1.0, 0.0, 1.0)),
        ("sensor_offset", (0.0, float("inf"))),
        ("seed", -3),
    ],
)
def test_bad_config_raises(field: str, value: object) -> None:
    with pytest.raises(ConfigurationError, match=field):
        SimulationConfig(**{field: value})  # type: ignore[arg-type]


def test_config_defaults() -> None:
    cfg = SimulationConfig()
    assert cfg.measurement_kind is MeasurementKind.BEARING
    assert math.isclose(cfg.bearing_sigma, math.radians(10.0))
    assert math.isclose(cfg.omega, 0.5 / 16.0)


# --- motion helpers ----------------------------------------------------------------------------


def test_wheel_speeds_and_noise() -> None:
    v, w = wheel_speeds_to_unicycle(0.6, 0.4, 0.5)
    assert math.isclose(float(v), 0.5) and math.isclose(float(w), 0.4)
    var_v, var_w, cov = wheel_noise_to_unicycle_covariance(0.01, 0.01, 0.5)
    assert math.isclose(float(var_v), 0.01**2 / 2)
    assert math.isclose(float(var_w), 2 * 0.01**2 / 0.25)
    assert float(cov) == 0.0
    # Monte Carlo check of the propagation with unequal wheel sigmas
    rng = np.random.default_rng(0)
    samples = rng.standard_normal((200_000, 2)) * [0.02, 0.005]
    vs, ws = wheel_speeds_to_unicycle(samples[:, 0], samples[:, 1], 0.5)
    emp = np.cov(np.vstack([vs, ws]))
    ana = wheel_noise_to_unicycle_covariance(0.02, 0.005, 0.5)
    assert np.allclose(emp, [[ana[0], ana[2]], [ana[2], ana[1]]], rtol=0.02)


@pytest.mark.parametrize("omega", [0.0, 1e-9, 3e-3, 0.0099, 0.0101, 0.03125, 0.8, -1.3])
def test_unicycle_increment_and_jacobian(omega: float) -> None:
    v, dt = 0.7, 1.3
    u = unicycle_increment(v, omega, dt)
    # integrate the unicycle ODE finely as an independent reference
    n = 20000
    h = dt / n
    x = y = phi = 0.0
    for _ in range(n):
        mid = phi + 0.5 * omega * h
        x += v * h * math.cos(mid)
        y += v * h * math.sin(mid)
        phi += omega * h
    assert np.allclose(u, [x, y, phi], atol=1e-9)
    jac = unicycle_increment_jacobian(v, omega, dt)
    eps = 1e-6
    num_v = (unicycle_increment(v + eps, omega, dt) - unicycle_increment(v - eps, omega, dt)) / (
        2 * eps
    )
    num_w = (unicycle_increment(v, omega + eps, dt) - unicycle_increment(v, omega - eps, dt)) / (
        2 * eps
    )
    assert np.allclose(jac[:, 0], num_v, atol=1e-8)
    assert np.allclose(jac[:, 1], num_w, atol=1e-8)


def test_unicycle_vectorized() -> None:
    omegas = np.array([0.0, 0.005, 0.2])
    u = unicycle_increment(0.5, omegas, 1.0)
    jac = unicycle_increment_jacobian(0.5, omegas, 1.0)
    assert u.shape == (3, 3) and jac.shape == (3, 3, 2)
    for i, w in enumerate(omegas):
        assert np.array_equal(u[i], unicycle_increment(0.5, w, 1.0))
        assert np.array_equal(jac[i], unicycle_increment_jacobian(0.5, w, 1.0))


def test_unicycle_odometry_q() -> None:
    odo = unicycle_odometry(0.5, 0.03, 1.0, 1e-4, 4e-4, 1e-3, cov_v_omega=1e-5)
    jac = unicycle_increment_jacobian(0.5, 0.03, 1.0)
    expected = jac @ np.array([[1e-4, 1e-5], [1e-5, 4e-4]]) @ jac.T + np.diag([0, 1e-6, 0])
    assert np.allclose(odo.Q, expected, rtol=1e-12, atol=0)
    assert np.linalg.eigvalsh(odo.Q)[0] > 0.0
    # wheel_odometry is the composition
    wo = wheel_odometry(0.51, 0.49, 0.5, 1.0, 0.0051, 0.0049, 1e-3)
    var_v, var_w, cov = wheel_noise_to_unicycle_covariance(0.0051, 0.0049, 0.5)
    ref = unicycle_odometry(
        0.5, 0.04, 1.0, float(var_v), float(var_w), 1e-3, cov_v_omega=float(cov)
    )
    assert np.allclose(wo.u, ref.u) and np.allclose(wo.Q, ref.Q)
    with pytest.raises(ConfigurationError, match="lateral_sigma"):
        unicycle_odometry(0.5, 0.03, 1.0, 1e-4, 4e-4, 0.0)
