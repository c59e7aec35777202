"""Tests of the real-data loaders (Victoria Park from the gtsam wheel, the UTIAS slice)."""

from __future__ import annotations

import math
from pathlib import Path

import gtsam
import numpy as np
import pytest
import scipy.io

from swf_gtsam.datasets import UTIAS_SLICE, load_utias, load_victoria_park, resolve_utias_path
from swf_gtsam.datasets._unicycle import arc_increments, compose_increments, step_covariances
from swf_gtsam.datasets.victoria_park import default_victoria_park_path
from swf_gtsam.errors import ConfigurationError, DataFormatError
from swf_gtsam.geometry import wrap_angle
from swf_gtsam.stream import MeasurementKind, Stream

SLICE = UTIAS_SLICE


def _pose(v: np.ndarray) -> gtsam.Pose2:
    return gtsam.Pose2(float(v[0]), float(v[1]), float(v[2]))


def _vec(p: gtsam.Pose2) -> np.ndarray:
    return np.array([p.x(), p.y(), p.theta()])


# ----------------------------------------------------------------------------- Victoria Park


@pytest.fixture(scope="module")
def victoria() -> Stream:
    return load_victoria_park()


@pytest.fixture(scope="module")
def victoria_graph() -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    return gtsam.load2D(str(default_victoria_park_path()))


def test_victoria_park_counts(victoria: Stream, victoria_graph: tuple) -> None:
    graph, _ = victoria_graph
    factors = [graph.at(i) for i in range(graph.size())]
    n_between = sum(isinstance(f, gtsam.BetweenFactorPose2) for f in factors)
    n_bearing_range = sum(isinstance(f, gtsam.BearingRangeFactor2D) for f in factors)
    n_odometry = sum(s.odometry is not None for s in victoria)
    n_obs = sum(len(s.observations) for s in victoria)
    landmarks = {o.landmark_id for s in victoria for o in s.observations}
    # counts documented in /work/shared/data/README.md
    assert (len(victoria), n_odometry, n_obs, len(landmarks)) == (6969, 6968, 3640, 151)
    assert (n_between, n_bearing_range) == (n_odometry, n_obs)
    assert victoria.steps[0].odometry is None
    assert [s.index for s in victoria] == list(range(len(victoria)))
    assert all(o.kind is MeasurementKind.BEARING_RANGE for s in victoria for o in s.observations)
    assert not victoria.has_ground_truth and victoria.true_landmarks is None


def test_victoria_park_half_is_prefix(victoria: Stream) -> None:
    half = load_victoria_park(half=True)
    assert len(half) == len(victoria) // 2
    for a, b in zip(half, victoria, strict=False):
        assert a.index == b.index and len(a.observations) == len(b.observations)
        if a.odometry is not None and b.odometry is not None:
            np.testing.assert_array_equal(a.odometry.u, b.odometry.u)
        for oa, ob in zip(a.observations, b.observations, strict=True):
            assert oa.landmark_id == ob.landmark_id
            np.testing.assert_array_equal(oa.z, ob.z)
    assert len(load_victoria_park(half=True, max_steps=10)) == 10
    with pytest.raises(ConfigurationError):
        load_victoria_park(max_steps=0)


def test_victoria_park_odometry_reproduces_initial_chain(
    victoria: Stream, victoria_graph: tuple
) -> None:
    _, values = victoria_graph
    keys = victoria.metadata["pose_keys"]
    pose = _pose(victoria.initial_pose)
    worst = 0.0
    for step, key in zip(victoria, keys, strict=True):
        if step.odometry is not None:
            pose = pose.compose(_pose(step.odometry.u))
        worst = max(worst, float(np.linalg.norm(_vec(pose.between(values.atPose2(key))))))
    assert worst < 1e-6


def test_victoria_park_observation_matches_text_line(victoria: Stream) -> None:
    # the first LANDMARK line of the file, converted as load2D documents it
    for line in default_victoria_park_path().read_text().splitlines():
        if line.startswith("LANDMARK"):
            fields = line.split()
            break
    pose_id, landmark_id = int(fields[1]), int(fields[2])
    x, y, cxx = float(fields[3]), float(fields[4]), float(fields[5])
    step = victoria.metadata["pose_keys"].index(pose_id)
    obs = victoria.steps[step].observations[0]
    assert obs.landmark_id == landmark_id
    np.testing.assert_allclose(obs.z, [math.atan2(y, x), math.hypot(x, y)], rtol=1e-9)
    np.testing.assert_allclose(np.diag(obs.R), [cxx / 10, cxx], rtol=1e-9)  # bearing first
    q = victoria.steps[1].odometry.Q  # type: ignore[union-attr]
    assert np.all(np.linalg.eigvalsh(q) > 0)


def _victoria_lines(n: int) -> list[str]:
    return default_victoria_park_path().read_text().splitlines()[:n]


@pytest.mark.parametrize(
    ("lineno", "replacement", "message"),
    [
        (3, "ODOMETRY 2 3 0.0265992 -4.82655e-07", "fields"),
        (4, "ODOMETRY 3 4 nan -2.22135e-06 -8.11689e-05 0.0001 0 0 4e-06 0 4e-06", "finite"),
        (5, "GPS 4 11.5387 -3.2007", "unknown tag"),
        (5, "LANDMARK x 5 11.5387 -3.2007 0.4 0 0.4", "id"),
    ],
)
def test_victoria_park_malformed_lines(
    tmp_path: Path, lineno: int, replacement: str, message: str
) -> None:
    lines = _victoria_lines(40)
    lines[lineno - 1] = replacement
    path = tmp_path / "broken_graph.txt"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataFormatError, match=rf"broken_graph\.txt:{lineno}: .*{message}"):
        load_victoria_park(path)


def test_victoria_park_missing_odometry_and_file(tmp_path: Path) -> None:
    lines = [ln for ln in _victoria_lines(40) if not ln.startswith("ODOMETRY 1 2 ")]
    path = tmp_path / "gap.txt"
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(DataFormatError, match=r"gap\.txt: no odometry between .* 1 and 2"):
        load_victoria_park(path)
    with pytest.raises(DataFormatError, match="nowhere.txt"):
        load_victoria_park(tmp_path / "nowhere.txt")


# ----------------------------------------------------------------------------- UTIAS


@pytest.fixture(scope="module")
def utias() -> Stream:
    return load_utias(SLICE)


def test_utias_slice_loads(utias: Stream) -> None:
    raw = scipy.io.loadmat(str(SLICE))
    assert len(utias) == raw["t"].shape[0]
    assert sum(len(s.observations) for s in utias) == np.count_nonzero(raw["r"])
    assert sum(s.true_pose is None for s in utias) == np.count_nonzero(raw["true_valid"] == 0)
    assert sorted(utias.true_landmarks or {}) == list(range(17))
    np.testing.assert_allclose(utias.initial_pose[:2], [raw["x_true"][0, 0], raw["y_true"][0, 0]])
    obs = next(o for s in utias for o in s.observations)
    np.testing.assert_allclose(obs.sensor_offset, [raw["d"].item(), 0.0])
    np.testing.assert_allclose(np.diag(obs.R), [raw["b_var"].item(), raw["r_var"].item()])
    times = np.array([s.time for s in utias])
    np.testing.assert_allclose(times, raw["t"].ravel())


@pytest.mark.parametrize("k", [2, 5, 7])
def test_utias_subsample_composes_single_steps(utias: Stream, k: int) -> None:
    coarse = load_utias(SLICE, subsample=k)
    kept = coarse.metadata["raw_indices"]
    assert len(coarse) == math.ceil(len(utias) / k) and kept[1] - kept[0] == k
    for n in range(1, len(coarse)):
        truth = utias.steps[kept[n - 1]].true_pose
        start = _pose(truth) if truth is not None else gtsam.Pose2(1.0, -2.0, 3.0)
        single = start
        for i in range(kept[n - 1] + 1, kept[n] + 1):
            single = single.compose(_pose(utias.steps[i].odometry.u))  # type: ignore[union-attr]
        odo = coarse.steps[n].odometry
        assert odo is not None
        composed = start.compose(_pose(odo.u))
        np.testing.assert_allclose(_vec(composed.between(single)), 0.0, atol=1e-12)
        assert len(coarse.steps[n].observations) == len(utias.steps[kept[n]].observations)


@pytest.mark.parametrize("k", [1, 5])
def test_utias_q_positive_definite(k: int) -> None:
    stream = load_utias(SLICE, subsample=k)
    for step in stream.steps[1:]:
        assert step.odometry is not None
        q = step.odometry.Q
        np.testing.assert_allclose(q, q.T, atol=1e-18)
        assert np.linalg.eigvalsh(q).min() > 0.5 * (1e-3) ** 2


@pytest.mark.parametrize("omega", [0.0, 3e-4, 0.8, -1.7])
def test_arc_jacobian_matches_numerical(omega: float) -> None:
    v, dt, h = np.array([0.4]), np.array([0.1]), 1e-6
    _, jac = arc_increments(v, np.array([omega]), dt)
    d_v = (
        arc_increments(v + h, np.array([omega]), dt)[0]
        - arc_increments(v - h, np.array([omega]), dt)[0]
    )
    d_w = (
        arc_increments(v, np.array([omega + h]), dt)[0]
        - arc_increments(v, np.array([omega - h]), dt)[0]
    )
    numerical = np.stack([d_v[0], d_w[0]], axis=1) / (2 * h)
    np.testing.assert_allclose(jac[0], numerical, atol=1e-8)


def test_composed_covariance_matches_numerical_jacobian() -> None:
    rng = np.random.default_rng(7)
    k = 6
    v, om, dt = rng.uniform(-0.5, 1.0, k), rng.uniform(-1.5, 1.5, k), np.full(k, 0.1)
    var_v, var_om, lateral = 0.0044, 0.0082, 1e-3

    def composed(x: np.ndarray) -> np.ndarray:
        u, _ = arc_increments(x[:k], x[k : 2 * k], dt)
        u[:, 1] += x[2 * k :]  # lateral slip of each raw step
        total = gtsam.Pose2()
        for row in u:
            total = total.compose(_pose(row))
        return _vec(total)

    x0, h = np.concatenate([v, om, np.zeros(k)]), 1e-6
    jac = np.stack(
        [(composed(x0 + h * e) - composed(x0 - h * e)) / (2 * h) for e in np.eye(3 * k)], axis=1
    )
    cov_inputs = np.diag(np.repeat([var_v, var_om, lateral**2], k))
    u, g = arc_increments(v, om, dt)
    total, q = compose_increments(u, step_covariances(g, var_v, var_om, lateral))
    np.testing.assert_allclose(total, composed(x0), atol=1e-12)
    np.testing.assert_allclose(q, jac @ cov_inputs @ jac.T, rtol=1e-6, atol=1e-12)


def _residuals(stream: Stream, offset_sign: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    bearing, rng = [], []
    landmarks = stream.true_landmarks or {}
    for step in stream:
        if step.true_pose is None:
            continue
        x, y, th = step.true_pose
        c, s = math.cos(th), math.sin(th)
        for o in step.observations:
            d = landmarks[o.landmark_id] - [x, y]
            p = (
                np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1]])
                - offset_sign * o.sensor_offset
            )
            bearing.append(wrap_angle(o.z[0] - math.atan2(p[1], p[0])))
            rng.append(o.z[1] - math.hypot(p[0], p[1]))
    return np.array(bearing), np.array(rng)


def test_utias_measurement_model_matches_truth(utias: Stream) -> None:
    sigma_b, sigma_r = math.sqrt(utias.metadata["b_var"]), math.sqrt(utias.metadata["r_var"])
    eb, er = _residuals(utias)
    assert eb.size > 5000
    assert np.median(np.abs(eb)) < 3 * sigma_b and np.median(np.abs(er)) < 3 * sigma_r
    assert abs(eb.mean()) < 0.5 * sigma_b and abs(er.mean()) < 0.5 * sigma_r
    assert 0.5 < eb.std() / sigma_b < 1.5 and 0.5 < er.std() / sigma_r < 1.5
    # negative control: the laser behind the centre instead of ahead does not fit
    eb_bad, er_bad = _residuals(utias, offset_sign=-1.0)
    assert er_bad.std() > 3 * sigma_r


def test_utias_time_window() -> None:
    stream = load_utias(SLICE, subsample=3, start_time=10.0, end_time=20.0)
    times = np.array([s.time for s in stream])
    assert times[0] == pytest.approx(10.0) and times[-1] <= 20.0 + 1e-9
    np.testing.assert_allclose(np.diff(times), 0.3, atol=1e-9)
    np.testing.assert_array_equal(stream.initial_pose, stream.steps[0].true_pose)
    with pytest.raises(ConfigurationError):
        load_utias(SLICE, start_time=5000.0)
    with pytest.raises(ConfigurationError, match="ground truth"):
        load_utias(SLICE, start_time=91.8, end_time=95.0)  # a Vicon gap
    with pytest.raises(ConfigurationError):
        load_utias(SLICE, subsample=0)


def _write_mat(path: Path, **changes: object) -> None:
    raw = {k: v for k, v in scipy.io.loadmat(str(SLICE)).items() if not k.startswith("__")}
    for name, value in changes.items():
        if value is None:
            del raw[name]
        else:
            raw[name] = value
    scipy.io.savemat(str(path), raw)


@pytest.mark.parametrize(
    ("changes", "field"),
    [
        ({"om": None}, "'om'"),
        ({"r_var": np.array([[np.nan]])}, "'r_var'"),
        ({"b": np.zeros((10, 17))}, "'b'"),
        ({"true_valid": None}, "'true_valid'"),
    ],
)
def test_utias_malformed_mat(tmp_path: Path, changes: dict, field: str) -> None:
    path = tmp_path / "bad_dataset.mat"
    _write_mat(path, **changes)
    with pytest.raises(DataFormatError, match=rf"bad_dataset\.mat: .*{field}"):
        load_utias(path)


def test_utias_missing_file_and_resolution(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(DataFormatError, match="absent.mat"):
        load_utias(tmp_path / "absent.mat")
    (tmp_path / "junk.mat").write_bytes(b"not a mat file")
    with pytest.raises(DataFormatError, match="junk.mat"):
        load_utias(tmp_path / "junk.mat")
    monkeypatch.setenv("SWF_GTSAM_UTIAS", str(SLICE))
    assert resolve_utias_path() == SLICE
    monkeypatch.setenv("SWF_GTSAM_UTIAS", str(tmp_path / "env_missing.mat"))
    with pytest.raises(DataFormatError, match="env_missing.mat"):
        load_utias()
