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
