"""Tests of landmark initialization and of the landmark front end."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from swf_gtsam.dead_reckoning import poses_in_newest_frame
from swf_gtsam.errors import ConfigurationError, DataFormatError, UnknownKeyError
from swf_gtsam.front_end import EnteringLandmark, FrontEndStep, LandmarkFrontEnd
from swf_gtsam.geometry import apply_odometry, wrap_angle
from swf_gtsam.initialization import (
    InitializationSettings,
    admit_landmark,
    initialize_landmark,
    multilaterate_ranges,
    triangulate_bearings,
)
from swf_gtsam.simulation import SimulationConfig, simulate
from swf_gtsam.stream import MeasurementKind, Observation, Stream


def rot(phi: float) -> np.ndarray:
    return np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])


def p_in_sensor(pose: np.ndarray, offset: np.ndarray, landmark: np.ndarray) -> np.ndarray:
    return rot(pose[2]).T @ (landmark - pose[:2]) - offset


def exact_bearings(poses: np.ndarray, offsets: np.ndarray, landmark: np.ndarray) -> np.ndarray:
    rel = np.array([p_in_sensor(p, d, landmark) for p, d in zip(poses, offsets, strict=True)])
    return np.arctan2(rel[:, 1], rel[:, 0])


def poses_around(landmark: np.ndarray, rng: np.random.Generator, n: int) -> np.ndarray:
    """n poses 3-8 m from the landmark spread over 180 degrees, random headings."""
    angles = rng.uniform(0.0, math.pi, n) + rng.uniform(0, 2 * math.pi)
    dist = rng.uniform(3.0, 8.0, n)
    xy = landmark + dist[:, None] * np.column_stack([np.cos(angles), np.sin(angles)])
    return np.column_stack([xy, rng.uniform(-math.pi, math.pi, n)])


def bearing_obs(landmark_id: int, b: float, offset: np.ndarray | None = None) -> Observation:
    return Observation(
        landmark_id,
        MeasurementKind.BEARING,
        np.array([b]),
        np.array([[0.03]]),
        np.zeros(2) if offset is None else offset,
    )


# --- triangulate_bearings ----------------------------------------------------------------------


@pytest.mark.parametrize("seed", range(10))
def test_triangulation_exact_without_noise(seed: int) -> None:
    rng = np.random.default_rng(seed)
    landmark = rng.uniform(-20, 20, 2)
    n = int(rng.integers(3, 12))
    poses = poses_around(landmark, rng, n)
    offsets = rng.uniform(-0.5, 0.5, (n, 2))
    bearings = exact_bearings(poses, offsets, landmark)
    point = triangulate_bearings(poses, bearings, offsets, min_parallax_deg=0.0)
    assert point is not None
    assert np.allclose(point, landmark, atol=1e-9, rtol=0)
    # ignoring the offsets is measurably wrong: the offset is really used
    wrong = triangulate_bearings(poses, bearings, None, min_parallax_deg=0.0)
    assert wrong is None or np.linalg.norm(wrong - landmark) > 1e-3


def test_triangulation_without_offsets_exact() -> None:
    rng = np.random.default_rng(42)
    landmark = np.array([3.0, -2.0])
    poses = poses_around(landmark, rng, 5)
    bearings = exact_bearings(poses, np.zeros((5, 2)), landmark)
    point = triangulate_bearings(poses, bearings, min_parallax_deg=0.0)
    assert point is not None and np.allclose(point, landmark, atol=1e-9, rtol=0)


def test_gauss_newton_reaches_least_squares_optimum() -> None:
    rng = np.random.default_rng(7)
    landmark = np.array([1.0, 2.0])
    poses = poses_around(landmark, rng, 8)
    bearings = exact_bearings(poses, np.zeros((8, 2)), landmark) + rng.normal(0, 0.1, 8)
    point = triangulate_bearings(poses, bearings, gauss_newton_steps=30, min_parallax_deg=0.0)
    assert point is not None
    delta = point - poses[:, :2]
    residual = (bearings + poses[:, 2] - np.arctan2(delta[:, 1], delta[:, 0]) + np.pi) % (
        2 * np.pi
    ) - np.pi
    jac = np.column_stack([-delta[:, 1], delta[:, 0]]) / np.sum(delta**2, axis=1)[:, None]
    assert np.linalg.norm(jac.T @ residual) < 1e-10
    linear = triangulate_bearings(poses, bearings, gauss_newton_steps=0, min_parallax_deg=0.0)
    assert linear is not None and not np.allclose(linear, point, atol=1e-6)


def test_triangulation_needs_three_bearings() -> None:
    landmark = np.array([0.0, 5.0])
    poses = np.array([[-5.0, 0.0, 0.0], [5.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    bearings = exact_bearings(poses, np.zeros((3, 2)), landmark)
    assert triangulate_bearings(poses[:2], bearings[:2]) is None  # 90 deg parallax, but 2 rays
    assert triangulate_bearings(poses[:2], bearings[:2], min_observations=2) is not None
    assert triangulate_bearings(poses, bearings) is not None


def test_triangulation_rejects_small_parallax() -> None:
    landmark = np.array([0.0, 10.0])
    xs = np.array([-2.0, 0.0, 2.0])  # about 22.6 degrees between the outer rays
    poses = np.column_stack([xs, np.zeros(3), np.full(3, 0.3)])
    bearings = exact_bearings(poses, np.zeros((3, 2)), landmark)
    assert triangulate_bearings(poses, bearings) is None
    point = triangulate_bearings(poses, bearings, min_parallax_deg=20.0)
    assert point is not None and np.allclose(point, landmark, atol=1e-9)


def test_triangulation_rejects_point_behind_sensors() -> None:
    landmark = np.array([0.0, 4.0])
    poses = np.array([[-4.0, 0.0, 0.0], [4.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 8.0, 1.0]])
    bearings = exact_bearings(poses, np.zeros((4, 2)), landmark)
    assert triangulate_bearings(poses, bearings) is not None
    flipped = bearings.copy()
    flipped[0] += math.pi  # same line, but the landmark is now behind sensor 0
    assert triangulate_bearings(poses, flipped) is None
    assert triangulate_bearings(poses, bearings + math.pi) is None
    # the depth test alone (no Gauss-Newton, which would also be thrown off by the flip)
    assert triangulate_bearings(poses, bearings, gauss_newton_steps=0) is not None
    assert triangulate_bearings(poses, flipped, gauss_newton_steps=0) is None


def test_triangulation_rejects_far_points() -> None:
    landmark = np.array([0.0, 14.0])
    poses = np.array([[-14.0, 0.0, 0.0], [14.0, 0.0, 0.0], [0.0, 0.0, 0.0]])
    bearings = exact_bearings(poses, np.zeros((3, 2)), landmark)
    assert triangulate_bearings(poses, bearings) is None  # 19.8 m from the outer sensors
    point = triangulate_bearings(poses, bearings, max_range=20.0)
    assert point is not None and np.allclose(point, landmark, atol=1e-9)


def test_triangulation_input_validation() -> None:
    with pytest.raises(ConfigurationError, match="poses"):
        triangulate_bearings(np.zeros((3, 2)), np.zeros(3))
    with pytest.raises(ConfigurationError, match="bearings"):
        triangulate_bearings(np.zeros((3, 3)), np.zeros(2))
    with pytest.raises(ConfigurationError, match="min_parallax_deg"):
        triangulate_bearings(np.zeros((3, 3)), np.zeros(3), min_parallax_deg=-1.0)


# --- initialize_landmark -----------------------------------------------------------------------


def test_initialize_from_bearing_range_inverts_latest() -> None:
    landmark = np.array([2.0, 7.0])
    poses = np.array([[0.0, 0.0, 0.4], [1.0, 1.0, -0.7]])
    offset = np.array([0.3, -0.2])
    obs = []
    for pose in poses:
        rel = p_in_sensor(pose, offset, landmark)
        z = np.array([math.atan2(rel[1], rel[0]), float(np.hypot(*rel))])
        obs.append(Observation(3, MeasurementKind.BEARING_RANGE, z, np.eye(2), offset))
    # corrupt the first one: only the latest is used
    obs[0] = dataclasses.replace(obs[0], z=obs[0].z + 1.0)
    point = initialize_landmark(poses, obs)
    assert point is not None and np.allclose(point, landmark, atol=1e-12)
    single = initialize_landmark(poses[1:], obs[1:])
    assert single is not None and np.allclose(single, landmark, atol=1e-12)


def test_initialize_from_relative_position() -> None:
    landmark = np.array([-3.0, 1.5])
    pose = np.array([1.0, -2.0, 2.1])
    offset = np.array([0.1, 0.2])
    z = p_in_sensor(pose, offset, landmark)
    obs = Observation(0, MeasurementKind.RELATIVE_POSITION, z, np.eye(2), offset)
    point = initialize_landmark(pose[None, :], [obs])
    assert point is not None and np.allclose(point, landmark, atol=1e-12)


def test_initialize_from_bearings_matches_triangulation() -> None:
    rng = np.random.default_rng(3)
    landmark = np.array([4.0, 4.0])
    poses = poses_around(landmark, rng, 4)
    bearings = exact_bearings(poses, np.zeros((4, 2)), landmark)
    obs = [bearing_obs(1, b) for b in bearings]
    point = initialize_landmark(poses, obs)
    assert point is not None and np.allclose(point, landmark, atol=1e-9)
    assert initialize_landmark(poses[:2], obs[:2]) is None
    assert initialize_landmark(np.zeros((0, 3)), []) is None


def test_initialize_from_ranges() -> None:
    landmark = np.array([1.0, 3.0])
    poses = np.array([[0.0, 0.0, 0.0], [4.0, 0.0, 1.0], [2.0, 5.0, -1.0], [-1.0, 2.0, 0.5]])
    offset = np.array([0.2, 0.1])
    ranges = [float(np.linalg.norm(p_in_sensor(p, offset, landmark))) for p in poses]
    obs = [Observation(2, MeasurementKind.RANGE, np.array([r]), np.eye(1), offset) for r in ranges]
    point = initialize_landmark(poses, obs)
    assert point is not None and np.allclose(point, landmark, atol=1e-9)
    assert initialize_landmark(poses[:2], obs[:2]) is None
    # collinear sensors: mirror ambiguity, refused
    line = np.column_stack([np.arange(4.0), np.zeros(4), np.zeros(4)])
    assert multilaterate_ranges(line, [3.0, 3.1, 3.3, 3.6]) is None


def test_initialize_length_mismatch() -> None:
    with pytest.raises(ConfigurationError):
        initialize_landmark(np.zeros((2, 3)), [bearing_obs(0, 0.0)])


# --- LandmarkFrontEnd --------------------------------------------------------------------------


@pytest.fixture(scope="module")
def stream() -> Stream:
    return simulate(SimulationConfig(n_steps=250, seed=9))


def entries(steps: list[FrontEndStep]) -> list[tuple[int, int, int, tuple[int, ...]]]:
    return [
        (fs.index, e.landmark_id, e.track, tuple(i for i, _ in e.earlier))
        for fs in steps
        for e in fs.entering
    ]


def test_front_end_decisions_are_deterministic(stream: Stream) -> None:
    first = entries(LandmarkFrontEnd.run(stream))
    again = entries(LandmarkFrontEnd.run(stream))
    regenerated = entries(LandmarkFrontEnd.run(simulate(SimulationConfig(n_steps=250, seed=9))))
    assert first == again == regenerated
    assert len(first) > 10


def test_front_end_partitions_observations(stream: Stream) -> None:
    active: set[int] = set()
    for step, fs in zip(stream, LandmarkFrontEnd.run(stream), strict=True):
        entering_ids = {e.landmark_id for e in fs.entering}
        assert not entering_ids & active  # enters once (no marginalization reported)
        active |= entering_ids
        used = {id(o) for o in fs.observations}
        held_out = {id(o) for o in fs.held_out}
        assert not used & held_out
        assert used | held_out == {id(o) for o in step.observations}
        assert all(o.landmark_id in active for o in fs.observations)
        assert all(o.landmark_id not in active for o in fs.held_out)


def test_front_end_entry_rule(stream: Stream) -> None:
    window = 20
    for fs in LandmarkFrontEnd.run(stream, window=window):
        for e in fs.entering:
            idx = [i for i, _ in e.observations]
            assert len(idx) >= 3
            assert all(fs.index - window < i < fs.index for i, _ in e.earlier)
            assert all(o.landmark_id == e.landmark_id for _, o in e.observations)
            assert all(o in fs.observations for o in e.current)
            assert e.anchor == fs.index


def _relative_by_global_chain(stream: Stream, k: int, indices: list[int]) -> np.ndarray:
    """Poses ``indices`` in the frame of pose ``k``: dead reckoning from an arbitrary world
    pose, then ``T_k^-1 (+) T_i`` (an independent formula for the relative geometry)."""
    pose = np.array([3.0, -7.0, 2.5])
    world = {indices[0]: pose}
    for i in range(indices[0] + 1, k + 1):
        odometry = stream.steps[i].odometry
        assert odometry is not None
        pose = apply_odometry(pose, odometry.u)
        world[i] = pose
    out = []
    for i in indices:
        delta = rot(world[k][2]).T @ (world[i][:2] - world[k][:2])
        out.append([delta[0], delta[1], world[i][2] - world[k][2]])
    return np.array(out)


def test_front_end_enters_at_first_admissible_step(stream: Stream) -> None:
    """Re-check the decision by brute force from the raw stream's odometry and observations."""
    steps = LandmarkFrontEnd.run(stream)
    entered = {e.landmark_id: fs.index for fs in steps for e in fs.entering}
    assert set(entered) >= {0, 7, 21, 33, 48}
    for landmark_id in (0, 7, 21, 33, 48):
        seen = [
            (s.index, o) for s in stream for o in s.observations if o.landmark_id == landmark_id
        ]
        first_ok = None
        for k in sorted({i for i, _ in seen}):
            window = [(i, o) for i, o in seen if k - 20 < i <= k]
            span = list(range(max(0, k - 19), k + 1))
            odometry = [stream.steps[i].odometry for i in span[1:]]
            poses, cov = poses_in_newest_frame(
                [o.u for o in odometry],
                [o.Q for o in odometry],  # type: ignore[union-attr]
            )
            rows = [span.index(i) for i, _ in window]
            np.testing.assert_allclose(
                poses[rows],
                _relative_by_global_chain(stream, k, [i for i, _ in window]),
                rtol=0,
                atol=1e-9,
            )
            admitted = admit_landmark(
                poses[rows], [o for _, o in window], pose_covariances=cov[rows]
            )
            if admitted is not None:
                first_ok = k
                break
        assert entered.get(landmark_id) == first_ok


def test_initial_value_carries_the_geometry_through_the_anchor(stream: Stream) -> None:
    steps = LandmarkFrontEnd.run(stream)
    assert stream.true_landmarks is not None
    errors = []
    moved = np.array([-40.0, 25.0, 1.3])  # any rigid motion of the estimator's frame
    for fs in steps:
        for e in fs.entering:
            assert isinstance(e, EnteringLandmark)
            anchor = stream.steps[e.anchor].true_pose
            assert anchor is not None
            value = e.initial_value(anchor)
            errors.append(np.linalg.norm(value - stream.true_landmarks[e.landmark_id]))
            # relative position only: moving the anchor pose moves the value rigidly with it
            expected = moved[:2] + rot(moved[2]) @ value
            shifted = e.initial_value(
                np.concatenate([moved[:2] + rot(moved[2]) @ anchor[:2], [anchor[2] + moved[2]]])
            )
            np.testing.assert_allclose(shifted, expected, rtol=0, atol=1e-9)
            np.testing.assert_allclose(
                e.initial_value(np.zeros(3)), e.position_in_anchor, rtol=0, atol=0
            )
            assert e.covariance_in_anchor is not None
    # the true anchor pose gives the landmark within a few bearing-noise widths
    assert np.median(errors) < 1.0 and max(errors) < 5.0
    any_entry = next(e for fs in steps for e in fs.entering)
    with pytest.raises(ConfigurationError, match="anchor pose"):
        any_entry.initial_value(np.array([0.0, np.nan, 0.0]))


def test_marginalized_landmark_starts_new_track(stream: Stream) -> None:
    front_end = LandmarkFrontEnd()
    target: int | None = None
    marginalized_at = -1
    reentry: EnteringLandmark | None = None
    held_out_after = 0
    for step in stream:
        fs = front_end.process(step)
        if target is None and fs.entering:
            target = fs.entering[0].landmark_id
            assert fs.entering[0].track == 0
            front_end.landmark_marginalized(target)
            marginalized_at = fs.index
            assert target not in front_end.active_landmarks
            continue
        if target is None:
            continue
        if reentry is None:
            held_out_after += sum(o.landmark_id == target for o in fs.held_out)
            assert all(o.landmark_id != target for o in fs.observations) or any(
                e.landmark_id == target for e in fs.entering
            )
            for e in fs.entering:
                if e.landmark_id == target:
                    reentry = e
    assert target is not None and reentry is not None
    assert reentry.track == 1 and front_end.track_count(target) == 2
    assert held_out_after >= 2  # the new track needed >= 3 bearings again
    assert all(i > marginalized_at for i, _ in reentry.earlier)
    with pytest.raises(UnknownKeyError):
        front_end.landmark_marginalized(10_000)


def test_bearing_range_enters_at_first_observation() -> None:
    stream = simulate(
        SimulationConfig(n_steps=60, seed=1, measurement_kind=MeasurementKind.BEARING_RANGE)
    )
    seen: set[int] = set()
    for step, fs in zip(stream, LandmarkFrontEnd.run(stream), strict=True):
        new = {o.landmark_id for o in step.observations} - seen
        assert {e.landmark_id for e in fs.entering} == new
        assert all(e.earlier == () for e in fs.entering)
        assert fs.held_out == ()
        seen |= new


def test_small_window_limits_entries(stream: Stream) -> None:
    big = LandmarkFrontEnd.run(stream, window=20)
    small = LandmarkFrontEnd.run(stream, window=3)
    assert len(entries(small)) < len(entries(big))  # 45 deg parallax within 3 poses is rare
    for fs in small:
        for e in fs.entering:
            assert all(fs.index - 3 < i < fs.index for i, _ in e.earlier)


def test_front_end_errors(stream: Stream) -> None:
    with pytest.raises(ConfigurationError, match="window"):
        LandmarkFrontEnd(window=0)
    with pytest.raises(ConfigurationError, match="min_observations"):
        InitializationSettings(min_observations=1)
    front_end = LandmarkFrontEnd()
    front_end.process(stream.steps[0])
    with pytest.raises(DataFormatError, match="odometry"):
        front_end.process(dataclasses.replace(stream.steps[1], odometry=None))


def _reference_triangulation(poses, bearings, offsets, settings):  # type: ignore[no-untyped-def]
    """The vectorized numpy formulation (lstsq Gauss-Newton) the compiled loop replaced."""
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    sensors = poses[:, :2] + np.column_stack(
        [c * offsets[:, 0] - s * offsets[:, 1], s * offsets[:, 0] + c * offsets[:, 1]]
    )
    theta = poses[:, 2] + bearings
    rays = np.column_stack([np.cos(theta), np.sin(theta)])
    normals = np.column_stack([-rays[:, 1], rays[:, 0]])
    if np.arccos(np.clip(rays @ rays.T, -1, 1)).max() < np.radians(settings.min_parallax_deg):
        return None
    normal = normals.T @ normals
    eig = np.linalg.eigvalsh(normal)
    if not (eig[-1] > 0 and eig[0] > 1e-9 * eig[-1]):
        return None
    point = np.linalg.solve(normal, normals.T @ np.sum(normals * sensors, axis=1))

    def ok(p):  # type: ignore[no-untyped-def]
        depth = np.sum(rays * (p - sensors), axis=1)
        dist = np.hypot(*(p - sensors).T)
        return bool(np.all(depth > 0) and np.all(dist <= settings.max_range))

    if not ok(point):
        return None
    for _ in range(settings.gauss_newton_steps):
        d = point - sensors
        r = wrap_angle(theta - np.arctan2(d[:, 1], d[:, 0]))
        jac = np.column_stack([-d[:, 1], d[:, 0]]) / np.sum(d * d, axis=1)[:, None]
        step = np.linalg.lstsq(jac, r, rcond=None)[0]
        point = point + step
        if np.linalg.norm(step) < 1e-12:
            break
    return point if ok(point) else None


@pytest.mark.parametrize("seed", range(40))
def test_compiled_triangulation_equals_the_numpy_formulation(seed: int) -> None:
    rng = np.random.default_rng(seed)
    settings = InitializationSettings()
    n = int(rng.integers(3, 8))
    # some seeds fail on purpose: a tight cluster of poses (no parallax), a far landmark
    spread = 0.5 if seed % 3 == 0 else 8.0
    landmark = rng.uniform(-5, 5, size=2) * (4.0 if seed % 4 == 1 else 1.0)
    poses = np.column_stack(
        [rng.uniform(-spread, spread, size=(n, 2)), rng.uniform(-np.pi, np.pi, n)]
    )
    offsets = rng.normal(scale=0.2, size=(n, 2))
    c, s = np.cos(poses[:, 2]), np.sin(poses[:, 2])
    sensors = poses[:, :2] + np.column_stack(
        [c * offsets[:, 0] - s * offsets[:, 1], s * offsets[:, 0] + c * offsets[:, 1]]
    )
    d = landmark - sensors
    bearings = np.arctan2(d[:, 1], d[:, 0]) - poses[:, 2] + rng.normal(scale=0.02, size=n)
    ours = triangulate_bearings(poses, bearings, offsets)
    ref = _reference_triangulation(poses, bearings, offsets, settings)
    assert (ours is None) == (ref is None)
    if ours is not None:
        np.testing.assert_allclose(ours, ref, rtol=0, atol=1e-9)
