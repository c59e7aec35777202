"""Planar geometry vs GTSAM's Pose2 and the paper's conventions."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from swf_gtsam.geometry import (
    J,
    apply_odometry,
    global_D_local,
    pose_local_coordinates,
    pose_retract,
    rotation,
    wrap_angle,
    wrap_angle_scalar,
)


def random_poses(rng: np.random.Generator, n: int) -> np.ndarray:
    return np.column_stack([rng.uniform(-5, 5, (n, 2)), rng.uniform(-np.pi, np.pi, n)])


def as_array(p: gtsam.Pose2) -> np.ndarray:
    return np.array([p.x(), p.y(), p.theta()])


def assert_pose_close(a: np.ndarray, b: np.ndarray, atol: float) -> None:
    np.testing.assert_allclose(a[..., :2], b[..., :2], atol=atol)
    np.testing.assert_allclose(wrap_angle(a[..., 2] - b[..., 2]), 0.0, atol=atol)


def test_wrap_angle_range_and_identity() -> None:
    x = np.linspace(-20, 20, 10001)
    w = wrap_angle(x)
    assert np.all(w >= -np.pi) and np.all(w < np.pi)
    np.testing.assert_allclose(np.sin(w), np.sin(x), atol=1e-12)
    np.testing.assert_allclose(np.cos(w), np.cos(x), atol=1e-12)
    assert float(wrap_angle(np.pi - 1e-3 - (-np.pi + 1e-3))) == pytest.approx(-2e-3, abs=1e-12)


def _boundary_angles() -> np.ndarray:
    """Odd multiples of pi (the wrap's seam), their float neighbours, zeros, tiny and huge."""
    seams = np.pi * np.arange(-41, 42, 2, dtype=float)
    near = [np.nextafter(seams, -np.inf), seams, np.nextafter(seams, np.inf)]
    return np.concatenate([*near, [0.0, -0.0, 1e-300, -1e-300, 2 * np.pi, 1e6, -1e6]])


def test_wrap_angle_convention_at_the_seam() -> None:
    """[-pi, pi): +pi and -pi both give -pi, also where the rounding of a + pi lands on +pi."""
    assert float(wrap_angle(np.pi)) == -np.pi
    assert float(wrap_angle(-np.pi)) == -np.pi
    assert float(wrap_angle(3 * np.pi)) == -np.pi
    below = np.nextafter(-np.pi, -np.inf)  # (below + pi) % 2pi rounds to 2pi
    assert float(wrap_angle(below)) == -np.pi
    x = _boundary_angles()
    w = wrap_angle(x)
    assert np.all(w >= -np.pi) and np.all(w < np.pi)
    # the wrapped angle is the same direction, to the rounding of x + pi
    tol = 1e-15 * np.maximum(1.0, np.abs(x))
    assert np.all(np.abs(np.sin(w) - np.sin(x)) <= 4 * tol)
    assert np.all(np.abs(np.cos(w) - np.cos(x)) <= 4 * tol)
    assert float(wrap_angle(0.0)) == 0.0 and float(wrap_angle(-0.0)) == 0.0
    assert np.isnan(wrap_angle(np.nan))
    assert wrap_angle(np.zeros((2, 3))).shape == (2, 3)


def test_wrap_angle_scalar_is_bitwise_wrap_angle() -> None:
    """The compiled twin gives the numpy function's bits, sign of zero included."""
    rng = np.random.default_rng(40)
    x = np.concatenate([_boundary_angles(), rng.uniform(-50, 50, 2000), rng.normal(0, 1e-3, 500)])
    ours = np.array([wrap_angle_scalar(float(a)) for a in x])
    ref = wrap_angle(x)
    np.testing.assert_array_equal(ours, ref)
    np.testing.assert_array_equal(np.signbit(ours), np.signbit(ref))


def test_apply_odometry_is_gtsam_compose_without_wrapping() -> None:
    """Dead reckoning ``p + C(phi) u_p, phi + u_phi`` is Pose2.compose up to the heading wrap."""
    rng = np.random.default_rng(41)
    poses = random_poses(rng, 100)
    u = np.column_stack([rng.normal(size=(100, 2)), rng.normal(scale=0.3, size=100)])
    poses[:10, 2], u[:10, 2] = np.pi - 1e-3, 0.5  # headings past pi, left unwrapped
    out = apply_odometry(poses, u)
    assert out.shape == (100, 3) and np.all(out[:10, 2] > np.pi)
    np.testing.assert_array_equal(out[:, 2], poses[:, 2] + u[:, 2])
    for p, ui, o in zip(poses, u, out, strict=True):
        assert_pose_close(o, as_array(gtsam.Pose2(*p).compose(gtsam.Pose2(*ui))), 1e-12)
    # one pose at a time gives the batch's bits; a single odometry broadcasts over poses
    rows = np.array([apply_odometry(p, ui) for p, ui in zip(poses, u, strict=True)])
    np.testing.assert_array_equal(rows, out)
    np.testing.assert_array_equal(
        apply_odometry(poses, u[0]), apply_odometry(poses, np.tile(u[0], (100, 1)))
    )


def test_rotation_and_J() -> None:
    rng = np.random.default_rng(30)
    phi = rng.uniform(-np.pi, np.pi, 50)
    c = rotation(phi)
    assert c.shape == (50, 2, 2)
    np.testing.assert_allclose(
        c @ np.swapaxes(c, 1, 2), np.broadcast_to(np.eye(2), c.shape), atol=1e-15
    )
    for p, ci in zip(phi, c, strict=True):
        np.testing.assert_allclose(ci, gtsam.Rot2(p).matrix(), atol=1e-15)
        d = (rotation(p + 1e-6) - rotation(p - 1e-6)) / 2e-6
        np.testing.assert_allclose(d, J @ ci, atol=1e-9)
    np.testing.assert_allclose(J, rotation(np.pi / 2), atol=1e-15)


def _hard_increments(rng: np.random.Generator, n: int) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    v[: n // 4, 2] *= 1e-9  # the small-angle branch
    v[n // 4 : n // 2, 2] = rng.choice([-1, 1], n // 4) * (np.pi - 1e-6)
    v[n // 2 : 3 * n // 4] *= 1e-7
    return v


def exact_expmap(v: np.ndarray) -> np.ndarray:
    """SE(2) exponential by its Taylor series (for small angles, to full precision)."""
    t = v[2]
    a = 1 - t**2 / 6 + t**4 / 120
    b = t / 2 - t**3 / 24 + t**5 / 720
    return np.array([a * v[0] - b * v[1], b * v[0] + a * v[1], t])


def test_pose_retract_matches_gtsam() -> None:
    rng = np.random.default_rng(31)
    poses = random_poses(rng, 200)
    poses[:20, 2] = np.pi - 1e-9
    vs = _hard_increments(rng, 200)
    ours = pose_retract(poses, vs)
    for p, v, o in zip(poses, vs, ours, strict=True):
        # GTSAM 4.3's Pose2::Expmap loses up to ~1e-7 for turns of 1e-10..1e-8 (see below)
        tol = 1e-12 if abs(v[2]) > 1e-5 or abs(v[2]) < 1e-12 else 1e-6
        assert_pose_close(o, as_array(gtsam.Pose2(*p).retract(v)), tol)
    assert np.all(ours[:, 2] >= -np.pi) and np.all(ours[:, 2] < np.pi)


@pytest.mark.parametrize("turn", [0.0, 1e-12, 3e-10, 1e-9, 1e-8, 1.02e-8, 1e-7, 1e-6, 1e-4])
def test_pose_retract_small_turns_exact(turn: float) -> None:
    """Small turns to full precision (GTSAM 4.3's own Expmap is off by up to ~1e-7 here)."""
    v = np.array([1.3, -0.7, turn])
    np.testing.assert_allclose(pose_retract(np.zeros(3), v), exact_expmap(v), rtol=0, atol=1e-15)
    p = np.array([0.3, -2.0, 0.4])
    np.testing.assert_allclose(pose_local_coordinates(p, pose_retract(p, v)), v, atol=1e-14)


def test_pose_local_coordinates_matches_gtsam_and_inverts_retract() -> None:
    rng = np.random.default_rng(32)
    a = random_poses(rng, 200)
    b = random_poses(rng, 200)
    b[:40] = pose_retract(a[:40], _hard_increments(rng, 40))
    ours = pose_local_coordinates(a, b)
    for p, q, o in zip(a, b, ours, strict=True):
        theirs = gtsam.Pose2(*p).localCoordinates(gtsam.Pose2(*q))
        tol = 1e-9 if abs(theirs[2]) > 1e-5 or abs(theirs[2]) < 1e-12 else 1e-5
        if abs(abs(theirs[2]) - np.pi) > 1e-6:
            np.testing.assert_allclose(o, theirs, atol=tol)
    v = _hard_increments(rng, 200)
    v[:, 2] = np.clip(v[:, 2], -np.pi + 1e-3, np.pi - 1e-3)
    np.testing.assert_allclose(pose_local_coordinates(a, pose_retract(a, v)), v, atol=1e-9)


def test_global_D_local_is_derivative_of_retract_at_zero() -> None:
    rng = np.random.default_rng(33)
    poses = random_poses(rng, 100)
    poses[:10, 2] = np.pi - 1e-12
    eps = 1e-6
    for p in poses:
        cols = []
        for j in range(3):
            e = np.zeros(3)
            e[j] = eps
            d = pose_retract(p, e) - pose_retract(p, -e)
            d[2] = wrap_angle(d[2])
            cols.append(d / (2 * eps))
        np.testing.assert_allclose(np.stack(cols, axis=1), global_D_local(p[2]), atol=1e-9)
    assert global_D_local(poses[:, 2]).shape == (100, 3, 3)


def test_compiled_retract_rows_equal_pose_retract() -> None:
    """The window's compiled retract is pose_retract on poses and a sum on points."""
    from swf_gtsam.geometry import retract_rows

    rng = np.random.default_rng(12)
    x = rng.normal(size=(9, 3))
    x[:, 2] = rng.uniform(-np.pi, np.pi, 9)
    is_pose = np.array([True, False, True, True, False, True, False, True, True])
    x[~is_pose, 2] = 0.0
    dims = np.where(is_pose, 3, 2)
    offsets = np.concatenate([[0], np.cumsum(dims)[:-1]])
    dx = rng.normal(scale=0.5, size=int(dims.sum()))
    dx[offsets[0] + 2] = 3e-9  # the small-turn branch
    poses, points = np.flatnonzero(is_pose), np.flatnonzero(~is_pose)
    pose_cols = offsets[poses][:, None] + np.arange(3)
    point_cols = offsets[points][:, None] + np.arange(2)
    out = retract_rows(x, dx, poses, pose_cols, points, point_cols)
    np.testing.assert_allclose(
        out[poses], pose_retract(x[poses], dx[pose_cols]), rtol=0, atol=1e-14
    )
    np.testing.assert_array_equal(out[points, :2], x[points, :2] + dx[point_cols])
    assert np.all(out[points, 2] == 0.0)
    assert np.all(np.abs(out[:, 2]) <= np.pi)
