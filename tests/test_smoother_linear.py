"""Exact equivalences of the marginal prior: dense Schur complements and batch solutions."""

from __future__ import annotations

from collections.abc import Callable

import gtsam
import numpy as np
import pytest
from _streams import Driver, L, X, make_smoother, small_stream

from swf_gtsam.factors import (
    BearingRangeFactor,
    OdometryFactor,
    PriorFactor,
    StateKind,
)
from swf_gtsam.geometry import wrap_angle
from swf_gtsam.window import (
    SlidingWindowSmoother,
    marginalization,
    oc_positions_lagrange,
    schur_complement,
)
from swf_gtsam.window.marginal_prior import MarginalPrior

POLICIES = ("std", "pl", "oc")


def test_schur_complement_of_a_linear_gaussian_problem() -> None:
    """Reduced system == batch solution and covariance of the kept variables (pure linear)."""
    rng = np.random.default_rng(1)
    A = rng.normal(size=(30, 12))
    H = A.T @ A + 1e-3 * np.eye(12)
    g = rng.normal(size=12)
    keep, drop = np.arange(5, 12), np.arange(5)
    A_p, b_p, dc = schur_complement(H, g, keep, drop)
    x_batch = np.linalg.solve(H, -g)
    np.testing.assert_allclose(np.linalg.solve(A_p, -b_p), x_batch[keep], atol=1e-10, rtol=0)
    np.testing.assert_allclose(
        np.linalg.inv(A_p), np.linalg.inv(H)[np.ix_(keep, keep)], atol=1e-10, rtol=0
    )
    ref = (
        H[np.ix_(keep, keep)]
        - H[np.ix_(keep, drop)] @ np.linalg.inv(H[np.ix_(drop, drop)]) @ H[np.ix_(drop, keep)]
    )
    np.testing.assert_allclose(A_p, ref, atol=1e-10, rtol=0)
    # the constant: min over x_M of the quadratic
    x_m = np.linalg.solve(H[np.ix_(drop, drop)], -g[drop])
    np.testing.assert_allclose(dc, g[drop] @ x_m + 0.5 * x_m @ H[np.ix_(drop, drop)] @ x_m)


def test_marginal_prior_linearization_in_both_charts() -> None:
    """``linearize`` against a direct evaluation: gradient, cost, and the local-frame T."""
    from swf_gtsam.factors.base import StateKind

    rng = np.random.default_rng(2)
    keys, kinds = (10, 11, 12), (StateKind.POINT, StateKind.POSE, StateKind.POSE)
    M = rng.normal(size=(8, 8))
    A, b = M @ M.T + np.eye(8), rng.normal(size=8)
    x_lin = {10: np.array([1.0, 2.0]), 11: np.array([0.5, -1.0, 3.1]), 12: np.zeros(3)}
    prior = MarginalPrior(keys, kinds, A, b, x_lin, x_lin, constant=0.7)
    est = {10: np.array([1.1, 1.9]), 11: np.array([0.4, -1.2, -3.1]), 12: np.array([0, 0, 0.2])}
    dx = np.concatenate([est[10] - x_lin[10], est[11] - x_lin[11], est[12] - x_lin[12]])
    dx[4] = wrap_angle(dx[4])  # 3.1 -> -3.1 is a turn of 0.083, not 6.2
    assert abs(dx[4] - (2 * np.pi - 6.2)) < 1e-12
    A_g, grad_g, cost = prior.linearize(est, local=False)
    assert np.array_equal(A_g, A)
    np.testing.assert_allclose(grad_g, b + A @ dx, rtol=0, atol=1e-12)
    assert abs(cost - (0.7 + b @ dx + 0.5 * dx @ A @ dx)) < 1e-12
    T = np.eye(8)
    for off, key in ((2, 11), (5, 12)):
        c, s_ = np.cos(est[key][2]), np.sin(est[key][2])
        T[off : off + 2, off : off + 2] = [[c, -s_], [s_, c]]
    A_l, grad_l, _ = prior.linearize(est, local=True)
    np.testing.assert_allclose(A_l, T.T @ A @ T, rtol=0, atol=1e-12)
    np.testing.assert_allclose(grad_l, T.T @ (b + A @ dx), rtol=0, atol=1e-12)
    empty = MarginalPrior((), (), np.zeros((0, 0)), np.zeros(0), {}, {}, constant=1.5)
    A_e, grad_e, cost_e = empty.linearize({}, local=True)
    assert A_e.shape == (0, 0) and grad_e.shape == (0,) and cost_e == 1.5


def test_schur_complement_semidefinite_dropped_block() -> None:
    """A direction no dropped term constrains: pseudo-inverse, still exact on the range."""
    rng = np.random.default_rng(2)
    A = rng.normal(size=(8, 6))
    A[:, 0] = 0.0  # column 0 (dropped) constrained by nothing
    H = A.T @ A
    g = A.T @ rng.normal(size=8)
    A_p, b_p, _ = schur_complement(H, g, np.arange(3, 6), np.arange(0, 3))
    sub = np.arange(1, 6)
    ref, ref_b, _ = schur_complement(H[np.ix_(sub, sub)], g[sub], np.arange(2, 5), np.arange(0, 2))
    np.testing.assert_allclose(A_p, ref, atol=1e-10)
    np.testing.assert_allclose(b_p, ref_b, atol=1e-10)


# ---------------------------------------------------------------------------- dense reference


class Recording(SlidingWindowSmoother):
    """Records the window just before every marginalization."""

    def __init__(self, *args: object, **kw: object) -> None:
        super().__init__(*args, **kw)  # type: ignore[arg-type]
        self.records: list[dict[str, object]] = []

    def update(self, *args, **kw):  # type: ignore[no-untyped-def]
        real = marginalization.marginalize

        def recording(config, policy, st, *rest):  # type: ignore[no-untyped-def]
            record = {
                "estimate": {k: v.copy() for k, v in st.estimate.items()},
                "kinds": dict(st.kinds),
                "factors": dict(st.factors),
                "prior": st.prior,
                "prior_free": st.prior_free,
                "held_out": set(st.held_out),
            }
            out, kept = real(config, policy, st, *rest)
            record["marginalized"] = list(out)
            record["new_prior"] = st.prior
            record["new_prior_free"] = st.prior_free
            if out:
                self.records.append(record)
            return out, kept

        marginalization.marginalize = recording
        try:
            return super().update(*args, **kw)
        finally:
            marginalization.marginalize = real


def policy_points(rec: dict, policy: str) -> dict[int, np.ndarray]:
    """Independent reimplementation of the policies' Jacobian points (design page 5)."""
    est = rec["estimate"]
    prior: MarginalPrior | None = rec["prior"]
    held = rec["held_out"]
    if policy == "std" or prior is None:
        return {k: v.copy() for k, v in est.items()}
    breve = {k: v.copy() for k, v in est.items()}
    for k, v in prior.prior_estimates.items():
        breve[k] = v.copy()
    if policy == "pl":
        return breve
    keys = [k for k in est if k not in held]
    index = {k: i for i, k in enumerate(keys)}
    edges = np.array(
        [
            [index[f.keys[0]], index[f.keys[1]]]
            for f in rec["factors"].values()
            if len(f.keys) == 2 and not any(k in held for k in f.keys)
        ]
    ).reshape(-1, 2)
    p_hat = np.array([est[k][:2] for k in keys])
    p_breve = np.array([breve[k][:2] for k in keys])
    p_star = oc_positions_lagrange(p_hat, p_breve, edges)
    out = {k: v.copy() for k, v in est.items()}
    for k, i in index.items():
        out[k][:2] = p_star[i]
    return out


def dense_prior(
    rec: dict, policy: str, *, anchored: bool
) -> tuple[list[int], np.ndarray, np.ndarray]:
    """The Schur complement in plain numpy, factor by factor, in the global error state."""
    est, kinds = rec["estimate"], rec["kinds"]
    drop = set(rec["marginalized"])
    old: MarginalPrior | None = rec["prior"] if anchored else rec["prior_free"]
    points = policy_points(rec, policy)
    dropped = [
        f
        for f in rec["factors"].values()
        if any(k in drop for k in f.keys) and (anchored or not isinstance(f, PriorFactor))
    ]
    keys: list[int] = []
    for k in [k for f in dropped for k in f.keys] + (list(old.keys) if old else []):
        if k not in keys:
            keys.append(k)
    m_keys = [k for k in keys if k in drop]
    r_keys = [k for k in keys if k not in drop]
    order = m_keys + r_keys
    dims = [kinds[k].dim for k in order]
    off = dict(zip(order, np.concatenate([[0], np.cumsum(dims)[:-1]]).astype(int), strict=True))
    n = int(sum(dims))
    H, g = np.zeros((n, n)), np.zeros(n)
    for f in dropped:
        r, jacs = f.linearize_global([est[k] for k in f.keys], [points[k] for k in f.keys])
        R = f.noise.sqrt_information
        J = np.zeros((f.dim, n))
        for k, jac in zip(f.keys, jacs, strict=True):
            J[:, off[k] : off[k] + kinds[k].dim] += R @ jac
        H += J.T @ J
        g += J.T @ (R @ r)
    if old is not None:
        delta = []
        for k, kind in zip(old.keys, old.kinds, strict=True):
            d = est[k] - old.expansion_point[k]
            if kind is StateKind.POSE:
                d[2] = wrap_angle(d[2])
            delta.append(d)
        dv = np.concatenate(delta)
        cols = np.concatenate([np.arange(off[k], off[k] + kinds[k].dim) for k in old.keys])
        H[np.ix_(cols, cols)] += old.information
        g[cols] += old.gradient + old.information @ dv
    nm = int(sum(kinds[k].dim for k in m_keys))
    Hmm, Hmr, Hrr = H[:nm, :nm], H[:nm, nm:], H[nm:, nm:]
    sol = np.linalg.lstsq(Hmm, np.column_stack([Hmr, g[:nm]]), rcond=1e-13)[0]
    return r_keys, Hrr - Hmr.T @ sol[:, :-1], g[nm:] - Hmr.T @ sol[:, -1]


def reorder(prior: MarginalPrior, keys: list[int]) -> tuple[np.ndarray, np.ndarray]:
    """The prior's information and gradient in the given key order."""
    off = dict(
        zip(prior.keys, np.concatenate([[0], np.cumsum(prior.dims)[:-1]]).astype(int), strict=True)
    )
    dim = dict(zip(prior.keys, prior.dims, strict=True))
    cols = np.concatenate([np.arange(off[k], off[k] + dim[k]) for k in keys])
    return prior.information[np.ix_(cols, cols)], prior.gradient[cols]


@pytest.mark.parametrize("policy", POLICIES)
def test_marginal_prior_equals_dense_schur_complement(policy: str) -> None:
    stream = small_stream(45, seed=3)
    smoother = Recording(
        linearization=policy, max_poses=20, max_landmarks=10, anchor_free_prior=True
    )
    Driver(stream, smoother).run()
    assert len(smoother.records) >= 15
    # the generic multiplier solve of the reference is cubic: every third window for OC
    for rec in smoother.records[:: 3 if policy == "oc" else 1]:
        for anchored in (True, False):
            keys, A_ref, b_ref = dense_prior(rec, policy, anchored=anchored)
            new = rec["new_prior"] if anchored else rec["new_prior_free"]
            assert sorted(new.keys) == sorted(keys)
            A, b = reorder(new, keys)
            scale = max(1.0, np.abs(A_ref).max())
            np.testing.assert_allclose(A, A_ref, rtol=0, atol=1e-10 * scale)
            np.testing.assert_allclose(
                b, b_ref, rtol=0, atol=1e-10 * max(scale, np.abs(b_ref).max())
            )
        # the prior's two points: expansion point = current estimate, prior estimates = x_breve
        new, old = rec["new_prior"], rec["prior"]
        for k in new.keys:
            np.testing.assert_array_equal(new.expansion_point[k], rec["estimate"][k])
            if old is not None and k in old.prior_estimates:
                np.testing.assert_array_equal(new.prior_estimates[k], old.prior_estimates[k])
            else:
                np.testing.assert_array_equal(new.prior_estimates[k], rec["estimate"][k])


# ------------------------------------------------------------- window + prior == batch, exactly


def _problem(seed: int = 0, n: int = 12, noise: bool = True) -> tuple[list, dict, dict]:
    """A small planar problem with bearing-range landmarks: factors, initial values, stamps."""
    rng = np.random.default_rng(seed)
    poses = np.array([[k * 1.0, 0.3 * np.sin(0.5 * k), 0.15 * np.cos(0.5 * k)] for k in range(n)])
    lms = {i: np.array([1.5 * i - 1.0, 2.0 * (-1) ** i]) for i in range(int(n / 1.5) + 2)}
    factors: list = [PriorFactor(X(0), poses[0], np.full(3, 0.01))]
    q_sig = np.array([0.05, 0.02, 0.01])
    r_sig = np.array([0.02, 0.05])
    for k in range(1, n):
        a, b = poses[k - 1], poses[k]
        c, s = np.cos(a[2]), np.sin(a[2])
        d = b[:2] - a[:2]
        u = np.array([c * d[0] + s * d[1], -s * d[0] + c * d[1], b[2] - a[2]])
        if noise:
            u = u + rng.normal(size=3) * q_sig
        factors.append(OdometryFactor(X(k - 1), X(k), u, q_sig))
    for k in range(n):
        for i, p in lms.items():
            rel = p - poses[k, :2]
            if np.linalg.norm(rel) < 3.5:
                c, s = np.cos(poses[k, 2]), np.sin(poses[k, 2])
                pr = np.array([c * rel[0] + s * rel[1], -s * rel[0] + c * rel[1]])
                z = np.array([np.arctan2(pr[1], pr[0]), np.linalg.norm(pr)])
                if noise:
                    z = z + rng.normal(size=2) * r_sig
                factors.append(BearingRangeFactor(X(k), L(i), z, r_sig))
    values: dict = {
        X(k): gtsam.Pose2(*(poses[k] + (0.05 * rng.normal(size=3) if noise else 0)))
        for k in range(n)
    }
    values.update({L(i): p + (0.05 * rng.normal(size=2) if noise else 0) for i, p in lms.items()})
    used = {k for f in factors for k in f.keys}
    values = {k: v for k, v in values.items() if k in used}
    return factors, values, {X(k): float(k) for k in range(n)}


def _batch(factors: list, values: dict) -> tuple[gtsam.Values, gtsam.Marginals]:
    graph = gtsam.NonlinearFactorGraph()
    for f in factors:
        graph.push_back(f.as_gtsam())
    init = gtsam.Values()
    for k, v in values.items():
        if isinstance(v, gtsam.Pose2):
            init.insert(k, v)
        else:
            init.insert(k, np.asarray(v, dtype=float))
    params = gtsam.GaussNewtonParams()
    params.setRelativeErrorTol(1e-16)
    params.setAbsoluteErrorTol(0.0)
    params.setMaxIterations(50)
    result = gtsam.GaussNewtonOptimizer(graph, init, params).optimize()
    return result, gtsam.Marginals(graph, result)


def _vec(values: gtsam.Values, key: int) -> np.ndarray:
    try:
        p = values.atPose2(key)
        return np.array([p.x(), p.y(), p.theta()])
    except RuntimeError:
        return np.asarray(values.atPoint2(key), dtype=float)


def _tight() -> gtsam.GaussNewtonParams:
    params = gtsam.GaussNewtonParams()
    params.setRelativeErrorTol(1e-16)
    params.setAbsoluteErrorTol(0.0)
    params.setMaxIterations(50)
    return params


@pytest.mark.parametrize("policy", POLICIES)
def test_window_plus_prior_reproduces_batch_solution_and_covariance(policy: str) -> None:
    """All data in one update, then marginalize: the window keeps the batch optimum and
    the window Hessian's inverse is the batch covariance of the kept states (to 1e-10).

    This is the exact equivalence: the dropped terms and the active terms are linearised at the
    same point (the batch optimum), so the window Hessian is the Schur complement of the batch
    Hessian. After further data it holds only to first order (relinearization)."""
    factors, values, stamps = _problem(seed=4)
    smoother = SlidingWindowSmoother(
        None, _tight(), max_poses=5, max_landmarks=4, linearization=policy
    )
    result = smoother.update(factors, values, stamps)
    assert len(result.marginalized_keys) > 5
    smoother.update()  # a second solve with the prior in place: nothing may move
    batch, marginals = _batch(factors, values)
    keys = list(smoother.window_hessian()[1])
    for k in keys:
        np.testing.assert_allclose(
            smoother.calculateEstimateVector(k), _vec(batch, k), atol=1e-10, rtol=0
        )
    H, order = smoother.window_hessian()
    cov = np.linalg.inv(H)
    ref = marginals.jointMarginalCovariance(gtsam.KeyVector(order)).fullMatrix()
    np.testing.assert_allclose(cov, ref, atol=1e-10 * np.abs(ref).max(), rtol=0)
    for k in keys:
        np.testing.assert_allclose(
            smoother.marginalCovariance(k),
            marginals.marginalCovariance(k),
            atol=1e-10 * np.abs(ref).max(),
        )


def _pose_index(f: object) -> int:
    return max(int(gtsam.Symbol(k).index()) for k in f.keys if chr(gtsam.Symbol(k).chr()) == "x")


@pytest.mark.parametrize("policy", POLICIES)
def test_noise_free_stream_window_covariance_equals_batch(policy: str) -> None:
    """Noise-free data fed pose by pose: every window's covariance is the batch one (1e-10).

    Landmarks seen again after marginalization are re-admitted (new track): in the batch they
    are a new state (marginalized landmarks close no loops), and nothing is double counted."""
    factors, values, _ = _problem(seed=5, n=14, noise=False)
    smoother = SlidingWindowSmoother(
        None, _tight(), max_poses=4, max_landmarks=3, linearization=policy
    )

    def check(marginals: gtsam.Marginals, alias: dict[int, int]) -> None:
        H, order = smoother.window_hessian()
        ref = marginals.jointMarginalCovariance(
            gtsam.KeyVector([alias.get(q, q) for q in order])
        ).fullMatrix()
        np.testing.assert_allclose(np.linalg.inv(H), ref, atol=1e-10 * np.abs(ref).max(), rtol=0)

    n_marg, n_readmitted = feed_pose_by_pose(smoother, factors, values, 14, check)
    assert n_marg > 8 and n_readmitted > 0


def feed_pose_by_pose(
    smoother: SlidingWindowSmoother,
    factors: list,
    values: dict,
    n: int,
    check: Callable[[gtsam.Marginals, dict[int, int]], None],
) -> tuple[int, int]:
    """Feed ``_problem``'s data pose by pose; after each update ``check(marginals, alias)``.

    ``marginals`` are the batch's over the data so far, a re-admitted landmark a new batch
    state (key ``alias[key]``). Returns the counts of marginalized and re-admitted keys.
    """
    alias: dict[int, int] = {}
    batch_factors: list = []
    batch_values: dict = {}
    n_marg = n_readmitted = 0
    for k in range(n):
        new = [f for f in factors if _pose_index(f) == k]
        new_values = {}
        for f in new:
            for key in f.keys:
                if key not in alias or (smoother.is_marginalized(key) and key not in new_values):
                    n_readmitted += key in alias
                    alias[key] = key + 1000 * (smoother.track(key) + (key in alias))
                    new_values[key] = values[key]
                    batch_values[alias[key]] = values[key]
            if isinstance(f, BearingRangeFactor):
                batch_factors.append(
                    BearingRangeFactor(f.keys[0], alias[f.keys[1]], f.measured, f.noise.model)
                )
            else:
                batch_factors.append(f)
        n_marg += len(smoother.update(new, new_values, {X(k): float(k)}).marginalized_keys)
        check(_batch(batch_factors, batch_values)[1], alias)
    return n_marg, n_readmitted


def test_record_helper_catches_no_marginalization_when_window_is_large() -> None:
    smoother = Recording(linearization="oc", max_poses=100)
    Driver(small_stream(15, seed=1), smoother).run()
    assert smoother.records == []
    assert make_smoother("oc").max_poses == 20
