"""The invariant policy ``inv`` (design page section 10): the coordinates, exactly.

The chart and its sign convention by finite differences; ``H N_inv = 0`` for every factor that
is invariant to a global rigid motion (and not for absolute ones); the re-anchoring map as a
linear change of variables of the prior, against a Schur complement of the same factors built
in the new anchor's coordinates.
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest

from swf_gtsam.factors import (
    BearingFactor,
    BearingRangeFactor,
    OdometryFactor,
    PriorFactor,
    RangeFactor,
    RelativePositionFactor,
    StateKind,
)
from swf_gtsam.geometry import pose_retract, wrap_angle
from swf_gtsam.window.invariant import (
    InvariantFrame,
    InvariantPrior,
    about_mean,
    additive_D_invariant,
    chart_difference,
    chart_retract,
    columns_of,
    fold_system,
    local_D_invariant,
    reanchor_map,
    rigid_nullspace,
)
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.linear_system import accumulate, group_factors
from swf_gtsam.window.marginal_prior import schur_complement

P, Q = StateKind.POSE, StateKind.POINT
KINDS = (P, P, Q, P, Q, Q)  # a4 is the anchor in most tests
KEYS = (10, 11, 20, 12, 21, 22)


def random_flat(rng: np.random.Generator, kinds: tuple[StateKind, ...] = KINDS) -> np.ndarray:
    parts = []
    for k in kinds:
        if k is P:
            parts.append(np.r_[rng.uniform(-20, 20, 2), rng.uniform(-np.pi, np.pi)])
        else:
            parts.append(rng.uniform(-20, 20, 2))
    return np.concatenate(parts)


def additive_difference(cols, a: np.ndarray, b: np.ndarray) -> np.ndarray:  # type: ignore[no-untyped-def]
    d = a - b
    d[cols.pose + 2] = wrap_angle(d[cols.pose + 2])
    return d


@pytest.mark.parametrize("seed", range(5))
def test_chart_round_trip_and_sign(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cols = columns_of(KEYS, KINDS, 12)
    v_e, centre = random_flat(rng), rng.uniform(-10, 10, 2)
    eps = rng.normal(0, 0.5, cols.size)
    v = chart_retract(cols, v_e, eps, centre)
    # v = v_e (+) eps exactly inverted by the chart difference (the prior's residual)
    np.testing.assert_allclose(chart_difference(cols, v, v_e, centre), eps, atol=1e-12)
    # the other order is -eps to first order only
    small = 1e-6 * eps
    back = chart_difference(cols, v_e, chart_retract(cols, v_e, small, centre), centre)
    np.testing.assert_allclose(back, -small, atol=1e-11)


@pytest.mark.parametrize("seed", range(5))
def test_change_of_variables_by_finite_differences(seed: int) -> None:
    """``M = d additive / d eps`` and ``K = d local / d eps`` (GTSAM's Pose2.localCoordinates)."""
    rng = np.random.default_rng(seed)
    cols = columns_of(KEYS, KINDS, 12)
    v, centre = random_flat(rng), rng.uniform(-10, 10, 2)
    h = 1e-6
    M_num = np.zeros((cols.size, cols.size))
    K_num = np.zeros((cols.size, cols.size))
    for j in range(cols.size):
        e = np.zeros(cols.size)
        e[j] = h
        plus, minus = chart_retract(cols, v, e, centre), chart_retract(cols, v, -e, centre)
        M_num[:, j] = (additive_difference(cols, plus, v) - additive_difference(cols, minus, v)) / (
            2 * h
        )
        for sign, x in ((1.0, plus), (-1.0, minus)):
            local = x - v
            for o in cols.pose:
                pose = gtsam.Pose2(*v[o : o + 3])
                local[o : o + 3] = pose.localCoordinates(gtsam.Pose2(*x[o : o + 3]))
            K_num[:, j] += sign * local / (2 * h)
    M = additive_D_invariant(cols, v, centre)
    np.testing.assert_allclose(M, M_num, atol=1e-7)
    np.testing.assert_allclose(local_D_invariant(cols, v, centre), K_num, atol=1e-7)
    M_inv = additive_D_invariant(cols, v, centre, inverse=True)
    np.testing.assert_allclose(M_inv @ M, np.eye(cols.size), atol=1e-12)


def test_chart_jacobian_is_identity_only_up_to_the_residual() -> None:
    """``d eps(x_hat (+) e) / de = [[I, J rho], [0, 1]]``: what the identity leaves out."""
    rng = np.random.default_rng(3)
    kinds = (P,)
    cols = columns_of((1,), kinds, 1)
    v_e, centre = random_flat(rng, kinds), rng.uniform(-10, 10, 2)
    v_hat = chart_retract(cols, v_e, np.array([0.3, -0.2, 0.4]), centre)
    rho = chart_difference(cols, v_hat, v_e, centre)[:2]
    D = np.zeros((3, 3))
    h = 1e-6
    for j in range(3):
        e = np.zeros(3)
        e[j] = h
        f = [
            chart_difference(cols, chart_retract(cols, v_hat, s * e, centre), v_e, centre)
            for s in (1, -1)
        ]
        D[:, j] = (f[0] - f[1]) / (2 * h)
    expected = np.eye(3)
    expected[:2, 2] = [-rho[1], rho[0]]
    np.testing.assert_allclose(D, expected, atol=1e-8)


def _random_prior(rng: np.random.Generator, keys, kinds, anchor: int):  # type: ignore[no-untyped-def]
    """An :class:`InvariantPrior` with a random ``A`` and a minimizer ``mu`` of ~0.3 (rad, m)."""
    cols = columns_of(keys, kinds, anchor)
    v_e, centre = random_flat(rng, kinds), rng.uniform(-10, 10, 2)
    R = rng.normal(size=(cols.size, cols.size))
    A = R @ R.T + 0.1 * np.eye(cols.size)
    mu = rng.normal(0, 0.3, cols.size)
    offsets = _offsets(kinds)
    est = {k: v_e[o : o + kind.dim] for k, kind, o in zip(keys, kinds, offsets, strict=True)}
    prior = InvariantPrior(
        keys=keys, kinds=kinds, information=A, gradient=-A @ mu,
        expansion_point=est, prior_estimates=est, anchor=anchor, centre=tuple(centre),
    )  # fmt: skip
    return prior, cols, v_e, centre, A, mu


def _offsets(kinds) -> list[int]:  # type: ignore[no-untyped-def]
    return np.concatenate([[0], np.cumsum([k.dim for k in kinds])[:-1]]).astype(int).tolist()


def _prior_system(prior: InvariantPrior, keys, kinds, v: np.ndarray):  # type: ignore[no-untyped-def]
    layout = StateLayout(keys, kinds)
    est = {k: v[o : o + kind.dim] for k, kind, o in zip(keys, kinds, _offsets(kinds), strict=True)}
    x = layout.stack(est)
    H, g = np.zeros((layout.size, layout.size)), np.zeros(layout.size)
    cost = prior.add_invariant_to(H, g, layout, x)
    return H, g, cost


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_prior_residual_is_not_turned_by_the_heading_still_to_go(seed: int) -> None:
    """Positions moved, headings at the expansion point's: the stored quadratic, ``b + A eps``.

    The prior's residual is the chart difference turned by the heading moved since the
    expansion point (:attr:`InvariantPrior.turn_headings` zero), so a move that leaves every
    heading where it was gives exactly the gradient of ``Q(eps)`` in the chart, whatever the
    prior's minimizer ``mu`` (here 0.3 rad away). About the minimizer (issue 19's first fix)
    the positions were turned by ``mu_theta``: checked here to differ, which on Victoria Park
    turned the map landmarks' gradients by the prior's heading tension at every fold.
    """
    rng = np.random.default_rng(seed)
    prior, cols, v_e, centre, A, mu = _random_prior(rng, KEYS, KINDS, 12)
    np.testing.assert_array_equal(prior.turn_headings, np.zeros(cols.pose.size))
    v = v_e.copy()
    positions = np.r_[cols.pose, cols.pose + 1, cols.point, cols.point + 1]
    v[positions] += rng.normal(0, 1.0, positions.size)
    eps = chart_difference(cols, v, v_e, centre)
    np.testing.assert_allclose(eps[cols.pose + 2], 0.0, atol=1e-15)
    H, g, cost = _prior_system(prior, KEYS, KINDS, v)
    np.testing.assert_array_equal(H, A)
    np.testing.assert_allclose(g, -A @ mu + A @ eps, rtol=1e-12, atol=1e-12)
    assert cost == pytest.approx(-(A @ mu) @ eps + 0.5 * eps @ A @ eps, rel=1e-12, abs=1e-12)
    # about the minimizer the same move's residual is turned by -mu_theta (not what is used)
    turned = about_mean(cols, eps, mu[cols.pose + 2])
    assert np.abs(A @ (turned - eps)).max() > 1e-2


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_prior_residual_is_the_chart_difference_turned_by_its_own_heading(seed: int) -> None:
    """``eps^ = (dtheta, C(-dtheta) rho, C(-dtheta_a) delta)`` at an estimate moved anywhere.

    And, for a prior on one pose (the anchor) and landmarks whose ``A`` and ``b`` have the
    rigid-motion nullspace, the cost is the same after a rigid motion about ``c`` of the
    estimate: the turn is what makes ``Q`` invariant (the plain chart difference is not).
    """
    rng = np.random.default_rng(seed)
    prior, cols, v_e, centre, A, _ = _random_prior(rng, KEYS, KINDS, 12)
    v = chart_retract(cols, v_e, rng.normal(0, 0.5, cols.size), centre)
    eps = chart_difference(cols, v, v_e, centre)
    want = eps.copy()
    for o in cols.pose.tolist():
        th = eps[o + 2]
        C = np.array([[np.cos(th), np.sin(th)], [-np.sin(th), np.cos(th)]])  # C(-th)
        want[o : o + 2] = C @ eps[o : o + 2]
    th = eps[cols.anchor]
    C = np.array([[np.cos(th), np.sin(th)], [-np.sin(th), np.cos(th)]])
    for o in cols.point.tolist():
        want[o : o + 2] = C @ eps[o : o + 2]
    _, g, _ = _prior_system(prior, KEYS, KINDS, v)
    np.testing.assert_allclose(g, prior.gradient + A @ want, rtol=1e-11, atol=1e-11)
    # one pose and landmarks, A and b with the nullspace N_inv: a rigid motion keeps the cost
    keys, kinds = (12, 20, 21), (P, Q, Q)
    prior1, cols1, v1_e, c1, _, _ = _random_prior(rng, keys, kinds, 12)
    N = rigid_nullspace(cols1)
    F = np.linalg.svd(N.T)[2][3:]  # rows spanning the complement of N
    A1 = F.T @ (F @ prior1.information @ F.T) @ F
    b1 = F.T @ F @ prior1.gradient
    free = InvariantPrior(
        keys=keys, kinds=kinds, information=A1, gradient=b1,
        expansion_point=prior1.expansion_point, prior_estimates=prior1.prior_estimates,
        anchor=12, centre=prior1.centre,
    )  # fmt: skip
    v1 = chart_retract(cols1, v1_e, rng.normal(0, 0.5, cols1.size), c1)
    moved = rigid_motion(cols1, v1, c1, rng.normal(0, 2.0, 2), float(rng.normal(0, 0.5)))
    cost, cost_moved = (_prior_system(free, keys, kinds, x)[2] for x in (v1, moved))
    assert cost_moved == pytest.approx(cost, rel=1e-10, abs=1e-10)
    plain = [chart_difference(cols1, x, v1_e, c1) for x in (v1, moved)]
    q = [b1 @ e + 0.5 * e @ A1 @ e for e in plain]
    assert abs(q[1] - q[0]) > 1e-3


def rigid_motion(cols, v: np.ndarray, centre: np.ndarray, t: np.ndarray, a: float) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Rotate every state by ``a`` about ``centre``, then translate by ``t`` (flat)."""
    eps = rigid_nullspace(cols) @ np.r_[t, a]
    return chart_retract(cols, v, eps, centre)


def test_rigid_nullspace_is_a_rigid_motion_at_every_estimate() -> None:
    """``N_inv w`` moves every pose and landmark rigidly, whatever the estimate."""
    rng = np.random.default_rng(4)
    cols = columns_of(KEYS, KINDS, 12)
    for _ in range(5):
        v, centre = random_flat(rng), rng.uniform(-10, 10, 2)
        t, a = rng.normal(size=2), float(rng.normal())
        moved = rigid_motion(cols, v, centre, t, a)
        C = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        for o in np.r_[cols.pose, cols.point]:
            np.testing.assert_allclose(moved[o : o + 2], centre + C @ (v[o : o + 2] - centre) + t)
        np.testing.assert_allclose(
            wrap_angle(moved[cols.pose + 2] - v[cols.pose + 2] - a), 0, atol=1e-12
        )


def _factors() -> list:  # type: ignore[type-arg]
    R1, R2 = np.array([[0.01]]), np.diag([0.01, 0.04])
    offset = np.array([0.219, 0.05])
    return [
        OdometryFactor(10, 11, [1.0, 0.1, 0.2], np.diag([0.01, 0.001, 0.01])),
        BearingFactor(11, 20, [0.3], R1),
        RangeFactor(11, 20, [4.0], R1),
        BearingRangeFactor(11, 20, [0.3, 4.0], R2),
        RelativePositionFactor(11, 20, [2.0, 1.0], R2),
        BearingFactor(11, 20, [0.3], R1, offset),
        BearingRangeFactor(11, 20, [0.3, 4.0], R2, offset),
        RelativePositionFactor(12, 21, [2.0, 1.0], R2, offset),
    ]


def _invariant_jacobian(
    factor, layout: StateLayout, v: np.ndarray, centre: np.ndarray, anchor: int
) -> np.ndarray:  # type: ignore[no-untyped-def]
    """The factor's Jacobian in ``eps`` on ``layout``: ``J_add M``."""
    x = np.zeros((len(layout.keys), 3))
    for i, k in enumerate(layout.keys):
        x[i, : layout.kinds[i].dim] = v[layout.columns(k)]
    states = [x[layout.index[k], : layout.kinds[layout.index[k]].dim] for k in factor.keys]
    J_add = np.zeros((factor.noise.sqrt_information.shape[0], layout.size))
    for k, jac in zip(factor.keys, factor.jacobians_global(*states), strict=True):
        J_add[:, layout.columns(k)] += jac
    cols = columns_of(layout.keys, layout.kinds, anchor)
    return J_add @ additive_D_invariant(cols, v, centre)


@pytest.mark.parametrize("index", range(len(_factors())))
def test_invariant_factors_annihilate_the_constant_nullspace(index: int) -> None:
    """``H N_inv = 0`` to 1e-12 at random points, the anchor another pose than the factor's."""
    factor = _factors()[index]
    layout = StateLayout(KEYS, KINDS)
    cols = columns_of(KEYS, KINDS, 12)
    N = rigid_nullspace(cols)
    rng = np.random.default_rng(index)
    for _ in range(20):
        v, centre = random_flat(rng), rng.uniform(-30, 30, 2)
        J_inv = _invariant_jacobian(factor, layout, v, centre, anchor=12)
        scale = max(1.0, float(np.abs(J_inv).max()))
        assert np.abs(J_inv @ N).max() < 1e-12 * scale, (type(factor).__name__, J_inv @ N)
        # the additive Jacobian does not annihilate N_inv (the nullspace is not constant there;
        # a range without sensor offset does not see headings at all)
        J_add = J_inv @ additive_D_invariant(cols, v, centre, inverse=True)
        assert np.abs(J_add @ N).max() > 1e-6 or isinstance(factor, RangeFactor)


@pytest.mark.parametrize(
    "factor",
    [
        PriorFactor(11, [1.0, 2.0, 0.3], np.full(3, 0.1)),
        PriorFactor(20, [1.0, 2.0], np.full(2, 0.1)),
    ],
    ids=["pose prior", "point prior"],
)
def test_absolute_factors_are_not_invariant(factor) -> None:  # type: ignore[no-untyped-def]
    layout = StateLayout(KEYS, KINDS)
    N = rigid_nullspace(columns_of(KEYS, KINDS, 12))
    rng = np.random.default_rng(0)
    v, centre = random_flat(rng), rng.uniform(-10, 10, 2)
    J_inv = _invariant_jacobian(factor, layout, v, centre, anchor=12)
    # each rigid direction is seen by the factor: it fixes the gauge
    assert np.linalg.norm(J_inv @ N[:, :2], axis=0).min() > 0.5
    if factor.state_kinds[0] is P:
        assert np.linalg.norm(J_inv @ N[:, 2]) > 0.5


@pytest.mark.parametrize("seed", range(4))
def test_reanchoring_keeps_the_gaussian_and_the_nullspace(seed: int) -> None:
    """``L = M_old^-1 M_new``: same Gaussian in the additive error; ``L N_inv`` in span(N_inv)."""
    rng = np.random.default_rng(seed)
    old = columns_of(KEYS, KINDS, 10)
    new = columns_of(KEYS, KINDS, 12)
    v = random_flat(rng)
    c_old, c_new = rng.uniform(-10, 10, 2), rng.uniform(-10, 10, 2)
    L = reanchor_map(old, c_old, new, c_new, v).dense()
    M_old = additive_D_invariant(old, v, c_old)
    M_new = additive_D_invariant(new, v, c_new)
    np.testing.assert_allclose(L, np.linalg.solve(M_old, M_new), atol=1e-12)
    root = rng.normal(size=(old.size + 3, old.size))
    A = root.T @ root  # any prior in the old coordinates
    A_new = L.T @ A @ L
    Mi_old, Mi_new = np.linalg.inv(M_old), np.linalg.inv(M_new)
    add_old = Mi_old.T @ A @ Mi_old  # the same prior in the additive error
    add_new = Mi_new.T @ A_new @ Mi_new
    np.testing.assert_allclose(add_new, add_old, rtol=1e-9, atol=1e-9 * np.abs(add_old).max())
    N = rigid_nullspace(new)
    LN = L @ N
    residual = LN - N @ np.linalg.lstsq(N, LN, rcond=None)[0]
    assert np.abs(residual).max() < 1e-12
    # the design page's formula at c = 0: delta_old = delta_new + J p_L (dtheta_b - dtheta_a)
    L0 = reanchor_map(old, np.zeros(2), new, np.zeros(2), v).dense()
    for o in old.point:
        p = v[o : o + 2]
        np.testing.assert_allclose(L0[o : o + 2, new.anchor], [-p[1], p[0]])
        np.testing.assert_allclose(L0[o : o + 2, old.anchor], [p[1], -p[0]])


def _stream_factors() -> tuple[list, np.ndarray]:  # type: ignore[type-arg]
    """Invariant factors on the poses 10, 11, 12 and landmarks 20, 21, 22 at a random point."""
    rng = np.random.default_rng(7)
    v = random_flat(rng)
    R1, R2 = np.array([[0.01]]), np.diag([0.01, 0.04])
    factors = [
        OdometryFactor(10, 11, [1.0, 0.1, 0.2], np.diag([0.01, 0.001, 0.01])),
        OdometryFactor(11, 12, [1.0, -0.1, 0.1], np.diag([0.01, 0.001, 0.01])),
        BearingRangeFactor(10, 20, [0.3, 4.0], R2),
        BearingFactor(10, 21, [0.2], R1),
        BearingRangeFactor(11, 20, [0.1, 3.0], R2),
        RelativePositionFactor(11, 21, [2.0, 1.0], R2),
        RangeFactor(12, 21, [3.0], R1),
        BearingRangeFactor(12, 22, [0.3, 4.0], R2),
        BearingFactor(11, 22, [0.6], R1),
    ]
    return factors, v


def _system(
    factors, keys: tuple[int, ...], v_full: np.ndarray
) -> tuple[StateLayout, np.ndarray, np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    kinds_of = dict(zip(KEYS, KINDS, strict=True))
    full = StateLayout(KEYS, KINDS)
    layout = StateLayout(keys, tuple(kinds_of[k] for k in keys))
    x = np.zeros((len(keys), 3))
    for i, k in enumerate(keys):
        x[i, : layout.kinds[i].dim] = v_full[full.columns(k)]
    H, g, _ = accumulate(group_factors(factors, layout), layout, x, x, local=False)
    return layout, x, H, g


def _estimate(v_full: np.ndarray) -> dict[int, np.ndarray]:
    full = StateLayout(KEYS, KINDS)
    return {k: v_full[full.columns(k)].copy() for k in KEYS}


def _prior(
    layout: StateLayout, A: np.ndarray, b: np.ndarray, n_m: int, est: dict, frame: InvariantFrame
) -> InvariantPrior:  # type: ignore[type-arg]
    A_p, b_p, _ = schur_complement(A, b, slice(n_m, layout.size), slice(0, n_m))
    kept = tuple(layout.keys[i] for i in range(len(layout.keys)) if layout.offsets[i] >= n_m)
    return InvariantPrior(
        keys=kept,
        kinds=tuple(layout.kinds[layout.index[k]] for k in kept),
        information=A_p,
        gradient=b_p,
        expansion_point={k: est[k] for k in kept},
        prior_estimates={k: est[k] for k in kept},
        anchor=frame.anchor,
        centre=frame.centre,
    )


def test_reanchored_fold_equals_the_schur_complement_built_in_the_new_coordinates() -> None:
    """Linear-Gaussian check of the re-anchoring (the pitfall the nullity test cannot see).

    Fold 1 drops pose 12 onto 11 and landmarks 21, 22, anchored to 10 (kept with zero rows);
    fold 2 drops the anchor 10 and re-anchors to 11 with a new centre. The result must equal
    fold 1 built directly in the new frame followed by fold 2, and both eliminations at once.
    """
    factors, v = _stream_factors()
    est = _estimate(v)
    old, new = InvariantFrame(10, (3.0, -2.0)), InvariantFrame(11, (-5.0, 4.0))
    first = [f for f in factors if 12 in f.keys]
    second = [f for f in factors if 10 in f.keys]

    def two_folds(frame_1: InvariantFrame) -> InvariantPrior:
        lay1, x1, H1, g1 = _system(first, (12, 11, 21, 22, 10), v)
        H1, g1, _ = fold_system(H1, g1, None, lay1, x1, frame_1)
        prior_1 = _prior(lay1, H1, g1, 3, est, frame_1)
        lay2, x2, H2, g2 = _system(second, (10, 11, 20, 21, 22), v)
        H2, g2, _ = fold_system(H2, g2, prior_1, lay2, x2, new)
        return _prior(lay2, H2, g2, 3, est, new)

    reanchored, direct = two_folds(old), two_folds(new)
    lay, x, H, g = _system(first + second, (12, 10, 11, 20, 21, 22), v)
    H, g, _ = fold_system(H, g, None, lay, x, new)
    at_once = _prior(lay, H, g, 6, est, new)
    # round-off relative to the information of the factors before the Schur complements
    scale = np.abs(H).max()
    for other in (direct, at_once):
        assert other.keys == reanchored.keys == (11, 20, 21, 22)
        np.testing.assert_allclose(reanchored.information, other.information, atol=1e-12 * scale)
        np.testing.assert_allclose(reanchored.gradient, other.gradient, atol=1e-12 * scale)
    N = rigid_nullspace(columns_of(reanchored.keys, reanchored.kinds, 11))
    assert np.abs(reanchored.information @ N).max() < 1e-12 * scale
    # skipping the re-anchoring (the old prior taken as if it were in the new frame) is wrong,
    # though the nullity is the same
    lay1, x1, H1, g1 = _system(first, (12, 11, 21, 22, 10), v)
    H1, g1, _ = fold_system(H1, g1, None, lay1, x1, old)
    stale = _prior(lay1, H1, g1, 3, est, new)  # mislabelled frame: no re-anchoring happens
    lay2, x2, H2, g2 = _system(second, (10, 11, 20, 21, 22), v)
    H2, g2, _ = fold_system(H2, g2, stale, lay2, x2, new)
    wrong = _prior(lay2, H2, g2, 3, est, new)
    assert (
        np.abs(wrong.information - direct.information).max()
        > 0.1 * np.abs(direct.information).max()
    )
    assert np.abs(wrong.information @ N).max() < 1e-12 * scale


def test_invariant_prior_exports_the_same_gaussian_in_every_convention() -> None:
    """``linearize(local=...)``: the stored prior as GTSAM-local and additive systems."""
    factors, v = _stream_factors()
    est = _estimate(v)
    frame = InvariantFrame(11, (1.0, 2.0))
    lay, x, H, g = _system(factors, (10, 20, 11, 12, 21, 22), v)
    H, g, _ = fold_system(H, g, None, lay, x, frame)
    prior = _prior(lay, H, g, 5, est, frame)  # onto 11, 12, 21, 22
    moved = {k: val + 0.01 for k, val in est.items()}
    A_loc, g_loc, cost = prior.linearize(moved, local=True)
    A_add, g_add, cost_add = prior.linearize(moved, local=False)
    cols = prior.columns
    flat = np.concatenate([moved[k] for k in prior.keys])
    K = local_D_invariant(cols, flat, np.array(frame.centre))
    M = additive_D_invariant(cols, flat, np.array(frame.centre))
    eps = prior.delta(moved)
    grad = prior.gradient + prior.information @ eps
    np.testing.assert_allclose(K.T @ A_loc @ K, prior.information, atol=1e-9)
    np.testing.assert_allclose(M.T @ A_add @ M, prior.information, atol=1e-9)
    np.testing.assert_allclose(K.T @ g_loc, grad, atol=1e-9)
    np.testing.assert_allclose(M.T @ g_add, grad, atol=1e-9)
    assert (
        cost
        == cost_add
        == pytest.approx(
            prior.cost_at(
                StateLayout(prior.keys, prior.kinds),
                StateLayout(prior.keys, prior.kinds).stack(moved),
            )
        )
    )


def test_pose_retract_agrees_with_the_chart_to_first_order() -> None:
    """GTSAM's retraction by ``K eps`` and the chart's by ``eps`` agree to first order."""
    rng = np.random.default_rng(9)
    kinds = (P,)
    cols = columns_of((1,), kinds, 1)
    v, centre = random_flat(rng, kinds), rng.uniform(-10, 10, 2)
    eps = 1e-6 * rng.normal(size=3)
    K = local_D_invariant(cols, v, centre)
    np.testing.assert_allclose(
        pose_retract(v, K @ eps), chart_retract(cols, v, eps, centre), atol=1e-10
    )


def test_fast_products_equal_the_dense_change_of_variables() -> None:
    """:func:`transform_system`, ``local_rows``, ``local_step`` against dense ``M`` and ``K``."""
    from swf_gtsam.window.invariant import InvariantChart, layout_flat, levers, transform_system

    rng = np.random.default_rng(12)
    layout = StateLayout(KEYS, KINDS)
    cols = columns_of(KEYS, KINDS, 12)
    v, centre = random_flat(rng), rng.uniform(-10, 10, 2)
    root = rng.normal(size=(cols.size, cols.size))
    H, g = root.T @ root, rng.normal(size=cols.size)
    M = additive_D_invariant(cols, v, centre)
    H_inv, g_inv = transform_system(H, g, levers(cols, v, centre))
    np.testing.assert_allclose(H_inv, M.T @ H @ M, rtol=1e-12, atol=1e-10)
    np.testing.assert_allclose(g_inv, M.T @ g, rtol=1e-12, atol=1e-10)
    x = np.zeros((len(KEYS), 3))
    for i, k in enumerate(KEYS):
        x[i, : KINDS[i].dim] = v[layout.columns(k)]
    np.testing.assert_array_equal(layout_flat(layout, x), v)
    chart = InvariantChart(layout, InvariantFrame(12, (float(centre[0]), float(centre[1]))))
    K = local_D_invariant(cols, v, centre)
    keys = [21, 11, 20]
    np.testing.assert_allclose(
        chart.local_rows(x, keys), K[layout.column_indices(keys)], atol=1e-12
    )
    eps = rng.normal(size=cols.size)
    np.testing.assert_allclose(chart.local_step(x, eps), K @ eps, atol=1e-12)


@pytest.mark.parametrize("seed", range(4))
def test_a_fold_keeps_the_prior_minimizer_to_second_order_in_its_frame_and_when_reanchored(
    seed: int,
) -> None:
    """The old prior alone through :func:`fold_system`: where its minimizer point goes.

    Re-expanded at another estimate, in the same frame or re-anchored to a pose whose heading
    still to go ``u`` equals the old anchor's (consecutive poses) with the centre moved by ~1 m,
    the prior's minimizer ``x_e (+) mu`` is kept to second order in the offsets (issue 19: the
    bias with the map was suspected here): the residual is turned by the heading moved since the
    expansion point, not by the heading still to go (``InvariantPrior.turn_headings``), so a
    Gauss-Newton step on the prior alone lands on its minimizer only to ``~|dtheta| |rho|``; the
    residual turned about the minimizer (before 2026-12-24) kept it to rounding in the same
    frame. Checked at three scales, ``moved <= 10 scale^2``.
    """
    rng = np.random.default_rng(seed)
    old_cols, new_cols = columns_of(KEYS, KINDS, 10), columns_of(KEYS, KINDS, 11)
    layout = StateLayout(KEYS, KINDS)
    v_e = random_flat(rng)
    c_old = v_e[:2].copy()
    c_new = c_old + rng.normal(0, 1.0, 2)
    R = rng.normal(size=(old_cols.size, old_cols.size))
    A = R @ R.T + 0.1 * np.eye(old_cols.size)
    est = _estimate(v_e)
    for scale in (0.001, 0.01, 0.1):
        mu = rng.normal(0, scale, old_cols.size)
        mu[5] = mu[2]  # the new anchor 11 wants the old anchor 10's heading
        step = rng.normal(0, scale, old_cols.size)
        step[5] = step[2]
        prior = InvariantPrior(
            keys=KEYS, kinds=KINDS, information=A, gradient=-A @ mu, expansion_point=est,
            prior_estimates=est, anchor=10, centre=tuple(c_old),
        )  # fmt: skip
        x_m = chart_retract(old_cols, v_e, mu, c_old)
        v_hat = chart_retract(old_cols, v_e, step, c_old)
        x_hat = layout.stack(_estimate(v_hat))
        zero_H, zero_g = np.zeros_like(A), np.zeros(old_cols.size)
        tol = 10 * scale**2  # second order (measured 0.5-5 scale^2 over the seeds)
        for frame, cols in (
            (InvariantFrame(10, tuple(c_old)), old_cols),
            (InvariantFrame(11, tuple(c_new)), new_cols),
        ):
            H, g, _ = fold_system(zero_H, zero_g, prior, layout, x_hat, frame)
            reached = chart_retract(cols, v_hat, -np.linalg.solve(H, g), np.array(frame.centre))
            moved = np.abs(additive_difference(cols, reached, x_m)).max()
            assert moved < tol, (scale, frame, moved)
