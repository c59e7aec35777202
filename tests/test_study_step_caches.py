"""The study step's caches and inlined recursions equal what they replace, bitwise (issue 22)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import chi2

from swf_gtsam.dead_reckoning import compose_D, inverse, inverse_D_pose, poses_in_newest_frame
from swf_gtsam.geometry import apply_odometry
from swf_gtsam.initialization import chi2_quantile


def _poses_in_newest_frame_by_helpers(increments, covariances):
    """The recursion of the module docstring written with the module's own helpers."""
    m = len(increments)
    poses = np.zeros((m + 1, 3))
    cov = np.zeros((m + 1, 3, 3))
    for j in range(m - 1, -1, -1):
        u_inv = inverse(increments[j])
        composed_D_a, composed_D_b = compose_D(poses[j + 1], u_inv)
        noise_D_u = composed_D_b @ inverse_D_pose(increments[j])
        poses[j] = apply_odometry(poses[j + 1], u_inv)
        cov[j] = (
            composed_D_a @ cov[j + 1] @ composed_D_a.T
            + noise_D_u @ np.asarray(covariances[j], dtype=float) @ noise_D_u.T
        )
    return poses, cov


@pytest.mark.parametrize("seed", range(4))
def test_poses_in_newest_frame_equals_the_helpers_bitwise(seed: int) -> None:
    rng = np.random.default_rng(seed)
    for trial in range(200):
        m = int(rng.integers(0, 25))
        scale = float(rng.choice([1e-7, 0.01, 0.5, 3.0]))
        increments = [rng.normal(size=3) * scale for _ in range(m)]
        if m and trial % 4 == 0:  # headings next to +-pi
            increments[0][2] = np.pi * (1.0 - 1e-12) * (1 if trial % 8 else -1)
        covariances = []
        for _ in range(m):
            a = rng.normal(size=(3, 3)) * 0.1
            covariances.append(a @ a.T)
        got = poses_in_newest_frame(increments, covariances)
        want = _poses_in_newest_frame_by_helpers(increments, covariances)
        assert got[0].tobytes() == want[0].tobytes()
        assert got[1].tobytes() == want[1].tobytes()


def test_poses_in_newest_frame_accepts_lists() -> None:
    increments = [[0.5, 0.1, 0.2], [0.4, -0.1, -0.3]]
    covariances = [np.eye(3).tolist(), (2 * np.eye(3)).tolist()]
    got = poses_in_newest_frame(increments, covariances)
    want = _poses_in_newest_frame_by_helpers(increments, covariances)
    assert got[0].tobytes() == want[0].tobytes() and got[1].tobytes() == want[1].tobytes()
    assert np.all(got[0][-1] == 0.0)  # the anchor itself


@pytest.mark.parametrize("confidence", [0.5, 0.95, 0.99, 0.999])
@pytest.mark.parametrize("dof", [1, 2, 3, 7, 40])
def test_chi2_quantile_is_scipys_value(confidence: float, dof: int) -> None:
    first = chi2_quantile(confidence, dof)
    again = chi2_quantile(confidence, dof)  # from the cache
    want = chi2.ppf(confidence, dof)
    assert np.float64(first).tobytes() == np.float64(want).tobytes()
    assert np.float64(again).tobytes() == np.float64(want).tobytes()


def test_admission_triangulates_as_triangulate_bearings_bitwise() -> None:
    from swf_gtsam.initialization import (
        InitializationSettings,
        _sensor_positions,
        _triangulate_from_sensors,
        admit_bearings,
        triangulate_bearings,
    )

    rng = np.random.default_rng(7)
    settings = InitializationSettings()
    admitted = triangulated = 0
    for trial in range(400):
        n = int(rng.integers(1, 9))
        landmark = rng.uniform(-6.0, 6.0, 2)
        poses = np.column_stack([rng.uniform(-8.0, 8.0, (n, 2)), rng.uniform(-np.pi, np.pi, n)])
        offsets = None if trial % 2 else rng.normal(scale=0.3, size=(n, 2))
        sensors = _sensor_positions(poses, offsets)[1]
        d = landmark - sensors
        bearings = np.arctan2(d[:, 1], d[:, 0]) - poses[:, 2] + rng.normal(scale=0.01, size=n)
        variances = np.full(n, 0.01**2)
        weights = 1.0 / variances
        want = triangulate_bearings(poses, bearings, offsets, weights=weights)
        got = _triangulate_from_sensors(
            *_sensor_positions(poses, offsets), bearings, settings, weights
        )
        assert (want is None) == (got is None)
        if want is not None:
            triangulated += 1
            assert got.tobytes() == want.tobytes()
        admission = admit_bearings(poses, bearings, variances, offsets, settings=settings)
        if admission is not None:
            admitted += 1
            assert want is not None and admission.position.tobytes() == want.tobytes()
    assert triangulated > 20 and admitted > 10  # both paths were exercised


def test_triangulation_still_names_bad_bearings() -> None:
    from swf_gtsam.errors import NonFiniteError
    from swf_gtsam.initialization import admit_bearings

    poses = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    with pytest.raises(NonFiniteError, match="bearings"):
        admit_bearings(poses, np.array([0.1, np.nan, 0.2]), np.full(3, 1e-4))
