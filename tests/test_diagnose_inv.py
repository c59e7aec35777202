"""``benchmarks/diagnose_inv.py``: the rigid fit, the fold's minimizer shift, the track scores."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import scipy.optimize
from _benchmarks import load_benchmark

from swf_gtsam.factors import StateKind
from swf_gtsam.geometry import rotation
from swf_gtsam.metrics import nees
from swf_gtsam.window.invariant import InvariantPrior, chart_retract, columns_of

diagnose = load_benchmark("diagnose_inv")

P, L = StateKind.POSE, StateKind.POINT


def _prior(
    rng: np.random.Generator,
    information: np.ndarray | None = None,
    gradient: np.ndarray | None = None,
) -> tuple[InvariantPrior, np.ndarray, np.ndarray]:
    """A prior on two poses and two landmarks (anchor the first pose) and its flat expansion."""
    keys, kinds = (10, 11, 20, 21), (P, P, L, L)
    cols = columns_of(keys, kinds, 10)
    v_e = rng.uniform(-20, 20, cols.size)
    v_e[cols.pose + 2] = rng.uniform(-np.pi, np.pi, cols.pose.size)
    offsets = [0, 3, 6, 8]
    est = {k: v_e[o : o + kind.dim] for k, kind, o in zip(keys, kinds, offsets, strict=True)}
    centre = rng.uniform(-10, 10, 2)
    prior = InvariantPrior(
        keys=keys, kinds=kinds,
        information=np.eye(cols.size) if information is None else information,
        gradient=np.zeros(cols.size) if gradient is None else gradient,
        expansion_point=est, prior_estimates=est, anchor=10, centre=tuple(centre),
    )  # fmt: skip
    return prior, v_e, centre


def test_procrustes_recovers_a_rigid_motion() -> None:
    """Points turned by 0.3 rad and moved are mapped back exactly; the angle is 0.3."""
    rng = np.random.default_rng(1)
    a = rng.uniform(-20, 20, (7, 2))
    b = a @ rotation(0.3).T + np.array([4.0, -2.0])
    R, ca, cb = diagnose.procrustes(a, b)
    np.testing.assert_allclose((a - ca) @ R.T + cb, b, atol=1e-12)
    assert abs(diagnose.fit_angle(a, b) - 0.3) < 1e-12
    assert abs(diagnose.fit_angle(b, a) + 0.3) < 1e-12
    # rigid_fit (dict form) gives the same angle and no residual after the fit
    w = {k: np.r_[p, 0.0] for k, p in enumerate(a)}
    m = {k: np.r_[p, 0.0] for k, p in enumerate(b)}
    fit = diagnose.rigid_fit(w, m, 0)
    assert abs(fit["angle"] - 0.3) < 1e-12 and fit["rms_aligned"] < 1e-12 and fit["rms"] > 1.0


def _exact_increment(prior: InvariantPrior, x: np.ndarray, mu: np.ndarray, centre: np.ndarray):
    """The solver increment ``e`` with ``eps^(x (+) e) = mu`` (the re-expanded prior's true
    minimizer), solved to 1e-14."""
    cols = prior.columns

    def f(e: np.ndarray) -> np.ndarray:
        return prior._delta_flat(chart_retract(cols, x, e, centre)) - mu

    return scipy.optimize.fsolve(f, mu - prior._delta_flat(x), xtol=1e-14)


def test_fold_shift_is_the_gap_between_the_identity_chart_and_the_exact_minimizer() -> None:
    """With ``D = I`` the increment to the prior's minimizer is ``mu - eps_1``; the exact one
    (solved without linearizing) is ``s`` = :func:`fold_shift` away from it, to first order."""
    rng = np.random.default_rng(3)
    prior, v_e, centre = _prior(rng)
    cols = prior.columns
    # the fold's estimate: the expansion point moved with headings turned by ~0.3 rad
    e0 = rng.normal(0, 0.5, cols.size)
    e0[cols.pose + 2] = [0.3, -0.25]
    x = chart_retract(cols, v_e, e0, centre)
    eps_1 = prior._delta_flat(x)
    mu = eps_1 + rng.normal(0, 1e-3, cols.size)  # the prior's minimizer near the estimate
    M = rng.normal(size=(cols.size, cols.size))
    A = M @ M.T + cols.size * np.eye(cols.size)
    prior, _, _ = _prior(np.random.default_rng(3), A, -A @ mu)
    s = diagnose.fold_shift(prior, x)
    e_exact = _exact_increment(prior, x, mu, centre)
    gap = (mu - eps_1) - e_exact
    assert np.linalg.norm(s) > 1e-4  # a shift to find
    assert np.linalg.norm(gap - s) < 0.02 * np.linalg.norm(s)
    np.testing.assert_array_equal(s[cols.pose + 2], 0.0)  # headings are not turned


def test_fold_shift_vanishes_when_no_heading_moved() -> None:
    """``D = I`` exactly when every heading is at the expansion point's: no shift."""
    rng = np.random.default_rng(4)
    prior, v_e, centre = _prior(rng)
    cols = prior.columns
    e0 = rng.normal(0, 0.5, cols.size)
    e0[cols.pose + 2] = 0.0
    M = rng.normal(size=(cols.size, cols.size))
    A = M @ M.T + np.eye(cols.size)
    prior, _, _ = _prior(np.random.default_rng(4), A, rng.normal(size=cols.size))
    s = diagnose.fold_shift(prior, chart_retract(cols, v_e, e0, centre))
    assert np.abs(s).max() < 1e-12


def test_track_scores_finds_the_turn_and_removes_it() -> None:
    """A window whose landmarks are the batch MAP's turned by 0.01 rad and moved: the fit angle
    is -0.01 (window onto batch), and after it the NEES is that of the batch's estimates."""
    rng = np.random.default_rng(5)
    truth = {lid: rng.uniform(-20, 20, 2) for lid in range(6)}
    b_est = {lid: p + rng.normal(0, 0.3, 2) for lid, p in truth.items()}
    cov = {lid: np.diag(rng.uniform(0.01, 0.1, 2)) for lid in truth}
    turned = {lid: p @ rotation(0.01).T + np.array([0.2, 0.1]) for lid, p in b_est.items()}
    records = {
        "batch": SimpleNamespace(tracks={(lid, 0): (b_est[lid], cov[lid]) for lid in truth}),
        "inv": SimpleNamespace(tracks={(lid, 0): (turned[lid], 2 * cov[lid]) for lid in truth}),
    }
    out = diagnose.track_scores(records, truth, "inv")
    own = np.mean([nees(truth[i] - turned[i], 2 * cov[i]) for i in truth])
    aligned = np.mean([nees(truth[i] - b_est[i], 2 * cov[i]) for i in truth])
    batch = np.mean([nees(truth[i] - b_est[i], cov[i]) for i in truth])
    assert abs(out["landmark_nees"] - own) < 1e-12
    assert abs(out["landmark_nees_aligned"] - aligned) < 1e-9
    assert abs(out["batch_landmark_nees"] - batch) < 1e-12
    assert abs(out["final_angle"] + 0.01) < 1e-12
    assert out["landmark_offset_rms_aligned"] < 1e-12 < out["landmark_offset_rms"]
    assert out["landmark_tracks"] == 6


def test_gauge_part_of_a_rigid_motion_and_of_a_shape_change() -> None:
    """``s = N w`` gives ``w`` back under any information; an ``s`` with ``N^T A s = 0`` gives 0."""
    from swf_gtsam.window.invariant import rigid_nullspace

    rng = np.random.default_rng(6)
    prior, _, _ = _prior(rng)
    cols = prior.columns
    N = rigid_nullspace(cols)
    M = rng.normal(size=(cols.size, cols.size))
    A = M @ M.T + np.eye(cols.size)
    w = np.array([0.1, -0.2, 0.03])
    np.testing.assert_allclose(diagnose.gauge_part(A, N @ w, cols), w, atol=1e-12)
    v = rng.normal(size=cols.size)
    shape = v - N @ np.linalg.solve(N.T @ A @ N, N.T @ A @ v)  # A-orthogonal to N
    assert np.abs(diagnose.gauge_part(A, shape, cols)).max() < 1e-12
    assert np.abs(diagnose.gauge_part(A, v, cols)).max() > 1e-3
