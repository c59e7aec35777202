"""``benchmarks/decompose_landmark_nees.py``: its chart Jacobian and its per-track quantities."""

from __future__ import annotations

import numpy as np
from _benchmarks import load_benchmark

from swf_gtsam.factors import StateKind
from swf_gtsam.window.invariant import InvariantPrior, chart_retract, columns_of

decompose = load_benchmark("decompose_landmark_nees")

P, L = StateKind.POSE, StateKind.POINT


def _prior(rng: np.random.Generator) -> tuple[InvariantPrior, np.ndarray, np.ndarray]:
    keys, kinds = (10, 11, 20, 21), (P, P, L, L)
    cols = columns_of(keys, kinds, 10)
    v_e = rng.uniform(-20, 20, cols.size)
    v_e[cols.pose + 2] = rng.uniform(-np.pi, np.pi, cols.pose.size)
    offsets = [0, 3, 6, 8]
    est = {k: v_e[o : o + kind.dim] for k, kind, o in zip(keys, kinds, offsets, strict=True)}
    centre = rng.uniform(-10, 10, 2)
    A = np.eye(cols.size)
    prior = InvariantPrior(
        keys=keys, kinds=kinds, information=A, gradient=np.zeros(cols.size),
        expansion_point=est, prior_estimates=est, anchor=10, centre=tuple(centre),
    )  # fmt: skip
    return prior, v_e, centre


def test_turn_D_is_the_numerical_jacobian_of_the_turned_residual() -> None:
    """``d eps^(x_hat (+) e) / de`` at ``e = 0`` by central differences equals ``turn_D``."""
    rng = np.random.default_rng(7)
    prior, v_e, centre = _prior(rng)
    cols = prior.columns
    v_hat = chart_retract(cols, v_e, rng.normal(0, 0.3, cols.size), centre)
    eps = prior._delta_flat(v_hat)
    D_num = np.zeros((cols.size, cols.size))
    h = 1e-6
    for j in range(cols.size):
        e = np.zeros(cols.size)
        e[j] = h
        f = [prior._delta_flat(chart_retract(cols, v_hat, s * e, centre)) for s in (1, -1)]
        D_num[:, j] = (f[0] - f[1]) / (2 * h)
    np.testing.assert_allclose(decompose.turn_D(prior, eps), D_num, atol=1e-8)
    # the identity the policy uses differs by the turn (the test is not vacuous)
    assert np.abs(D_num - np.eye(cols.size)).max() > 1e-2


def test_ratio_eigs_and_quad() -> None:
    """``eig(P_b^-1/2 P_w P_b^-1/2)`` of a scaled covariance and ``e^T P^-1 e``."""
    P_b = np.array([[2.0, 0.3], [0.3, 1.0]])
    np.testing.assert_allclose(decompose.ratio_eigs(0.5 * P_b, P_b), [0.5, 0.5], atol=1e-12)
    e = np.array([1.0, -2.0])
    assert decompose.quad(e, P_b) == np.float64(e @ np.linalg.solve(P_b, e))
    assert decompose.seeds_of("2-4") == [2, 3, 4]
    assert decompose.seeds_of("1,5") == [1, 5]


def test_uniform_D_is_turn_D_when_every_heading_moved_alike() -> None:
    """The uniform turn (the anchor's on every position) equals the exact one for equal turns."""
    rng = np.random.default_rng(8)
    prior, v_e, centre = _prior(rng)
    cols = prior.columns
    e = rng.normal(0, 0.3, cols.size)
    e[cols.pose + 2] = 0.2  # every pose's heading moved by the same angle
    eps = prior._delta_flat(chart_retract(cols, v_e, e, centre))
    np.testing.assert_allclose(decompose.uniform_D(prior, eps), decompose.turn_D(prior, eps))
    e[cols.pose[1] + 2] = -0.1  # a pose that is not the anchor turned otherwise
    eps = prior._delta_flat(chart_retract(cols, v_e, e, centre))
    gap = decompose.uniform_D(prior, eps) - decompose.turn_D(prior, eps)
    assert np.abs(gap[3:5, 3:5]).max() > 0.1 and np.abs(gap[:3]).max() < 1e-15


def test_the_uniform_turn_keeps_the_rigid_nullspace_and_the_exact_turn_does_not() -> None:
    """``A N_inv = 0`` gives ``D^T A D N_inv = 0`` for the uniform turn, not for ``turn_D``."""
    from swf_gtsam.window.invariant import rigid_nullspace

    rng = np.random.default_rng(9)
    prior, v_e, centre = _prior(rng)
    cols = prior.columns
    N = rigid_nullspace(cols)
    F = np.linalg.svd(N.T)[2][3:]  # rows spanning the complement of N
    R = rng.normal(size=(F.shape[0], F.shape[0]))
    A = F.T @ (R @ R.T) @ F
    e = rng.normal(0, 0.3, cols.size)
    eps = prior._delta_flat(chart_retract(cols, v_e, e, centre))
    D = decompose.uniform_D(prior, eps)
    assert np.abs(D.T @ A @ D @ N).max() < 1e-12 * np.abs(A).max()
    D = decompose.turn_D(prior, eps)
    assert np.abs(D.T @ A @ D @ N).max() > 1e-3 * np.abs(A).max()


def test_axis_turn_of_a_rotated_ellipse() -> None:
    """An ellipse turned by 0.05 rad is found turned by 0.05 rad; a round one is skipped."""
    from swf_gtsam.geometry import rotation

    P_b = np.diag([4.0, 1.0])
    R = rotation(0.05)
    P_w = R @ P_b @ R.T
    assert abs(decompose.axis_turn(P_w, P_b) - 0.05) < 1e-12
    assert abs(decompose.axis_turn(P_b, P_w) + 0.05) < 1e-12
    rows = [
        {"covariance": P_w.tolist(), "batch_covariance": P_b.tolist()},
        {"covariance": np.eye(2).tolist(), "batch_covariance": np.eye(2).tolist()},
    ]
    assert abs(decompose.ellipse_turn(rows) - 0.05) < 1e-12
