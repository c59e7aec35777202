"""Trace the ``inv`` policy's consistency on one simulated run (design page section 10).

    PYTHONPATH=. python benchmarks/diagnose_inv.py --seed 2 [--map-size all] [--steps 1000]
        [--estimators std,oc,inv] [--solver lm|gn] [--iterations 10] [--every 25]
        [--null-every 10] [--no-null] [--exact-chart] [--turn-chart] [--out FILE.json]

All estimators run in lockstep with the batch MAP (:func:`run_estimators`). Per step it records
the latest pose's NEES of every window estimator and, for ``inv``:

- at every batch re-solve (``--every``), the latest pose's window covariance against the batch
  MAP's marginal: the eigenvalues of ``S_b^-1/2 S_inv S_b^-1/2`` (below 1: the window claims
  more information than all the data hold) and the NEES of inv's error under both;
- every ``--null-every`` steps and at every step with a re-activated map landmark, the scaled
  spectrum of the anchor-free window Hessian: nullity (eigenvalues below 1e-13 of the largest)
  and the gap ``eig[3] / eig[2]``;
- at every fold, the old prior's residual at the fold's estimate (:func:`prior_residual`):
  the largest pose ``|rho|``, landmark ``|delta|`` and heading, and the part of its gradient
  that the plain chart difference leaves out (:func:`~swf_gtsam.window.invariant.about_mean`).

And for every window estimator, at every batch re-solve: the rigid motion that best maps its
states (window and map) onto the batch MAP's (:func:`rigid_fit`: a drift of the gauge against a
wrong shape of the map), and where its marginal prior puts the batch MAP's estimate
(:func:`prior_chi2`).

Ablations (one suspect each, issue 19): ``--solver gn`` / ``--iterations 30`` (LM's damping and
convergence), ``--exact-chart`` (the prior's exact chart Jacobian ``D^T A D``: nullity drops to
2, as the design page says), ``--turn-chart`` (the exact chart Jacobian about the prior's
minimizer, :func:`turn_chart`). Prints the worst steps and a summary; ``--out`` writes the
per-step series (NEES, local errors) as JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from typing import Any

import gtsam
import numpy as np

from swf_gtsam.batch import CONVERGE_ITERATIONS
from swf_gtsam.experiments import runner
from swf_gtsam.experiments.runner import WindowConfig, run_estimators
from swf_gtsam.geometry import rotation, wrap_angle
from swf_gtsam.metrics import landmark_error, nees, pose_error_local
from swf_gtsam.simulation import SimulationConfig, simulate
from swf_gtsam.window import marginalization
from swf_gtsam.window.dense import scatter_add
from swf_gtsam.window.invariant import (
    InvariantPrior,
    Levers,
    chart_difference,
    prior_minimizer,
    rigid_nullspace,
    transform_system,
)
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.map import parse_map_size

ZERO = 1e-13  # tests/test_smoother_invariant.py's nullity threshold


def prior_residual(old: InvariantPrior, layout: StateLayout, x_hat: np.ndarray) -> dict[str, float]:
    """The old prior's residual at the fold's estimate and what the plain chart would miss.

    ``eps`` (plain :func:`chart_difference` from the expansion point): the largest pose
    ``|rho|``, landmark ``|delta|`` and heading. ``turn``: ``|A (eps - eps~)|``, the part of the
    prior's gradient that the plain chart difference leaves out and :func:`about_mean` puts in
    (``eps~`` the prior's own :meth:`InvariantPrior._delta_flat`).
    """
    if not old.keys or old.anchor is None:
        return {}
    _, x = old._in_layout(layout, x_hat)
    cols = old.columns
    eps = chart_difference(cols, x, old._flat[0], np.array(old.centre))
    out = {"rho_max": float(np.hypot(eps[cols.pose], eps[cols.pose + 1]).max())}
    if cols.point.size:
        out["delta_max"] = float(np.hypot(eps[cols.point], eps[cols.point + 1]).max())
    out["heading_max"] = float(np.abs(eps[cols.pose + 2]).max())
    out["turn"] = float(np.linalg.norm(old.information @ (eps - old._delta_flat(x))))
    return out


def chart_D(cols: Any, eps: np.ndarray) -> Levers:
    """The prior's exact chart Jacobian ``D = d eps_prior / d eps_solver`` at ``eps`` (Levers form).

    ``[[I2, J rho], [0, 1]]`` per pose, ``J delta`` from the anchor's heading per landmark.
    """
    heading = cols.pose + 2
    E_h = np.zeros((cols.size, heading.size))
    j = np.arange(heading.size)
    E_h[cols.pose, j] = -eps[cols.pose + 1]
    E_h[cols.pose + 1, j] = eps[cols.pose]
    if cols.point.size and cols.anchor >= 0:
        a = int(np.flatnonzero(heading == cols.anchor)[0])
        E_h[cols.point, a] = -eps[cols.point + 1]
        E_h[cols.point + 1, a] = eps[cols.point]
    return Levers(heading, E_h)


def procrustes(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The rotation ``R`` and centroids ``ca``, ``cb`` of the rigid motion ``(a - ca) R^T + cb``
    that best maps the rows of ``a`` onto those of ``b`` (least squares, Kabsch; no reflection)."""
    ca, cb = a.mean(axis=0), b.mean(axis=0)
    U, _, Vt = np.linalg.svd((a - ca).T @ (b - cb))
    R = (U @ Vt).T
    if np.linalg.det(R) < 0:
        U[:, -1] *= -1
        R = (U @ Vt).T
    return R, ca, cb


def fit_angle(a: np.ndarray, b: np.ndarray) -> float:
    """The angle of :func:`procrustes`'s rotation from ``a`` onto ``b``."""
    R = procrustes(a, b)[0]
    return float(np.arctan2(R[1, 0], R[0, 0]))


def fold_shift(old: InvariantPrior, x: np.ndarray) -> np.ndarray:
    """``s = (I - D^-1)(mu - eps_1)`` at the flat estimate ``x`` (the prior's columns).

    ``eps_1 = eps^(x)`` (:meth:`InvariantPrior._delta_flat`), ``mu`` the prior's minimizer,
    ``D^-1 = C(+dtheta)`` per position block (:func:`position_turns`). The solver's increment
    to the prior's minimizer is ``D^-1 (mu - eps_1)`` to first order; the policy's ``D = I``
    puts it at ``mu - eps_1``, ``s`` further (:func:`minimizer_shift`).
    """
    cols = old.columns
    eps_1 = old._delta_flat(x)
    mu = prior_minimizer(old.information, old.gradient, cols)
    D_inv = position_turns(cols, rotation(eps_1[cols.pose + 2]))
    return (mu - eps_1) - D_inv @ (mu - eps_1)


def minimizer_shift(
    old: InvariantPrior, layout: StateLayout, x_hat: np.ndarray
) -> dict[str, float]:
    """What re-expanding the old prior with ``D = I`` does to its minimizer at this fold.

    The lmnees derivation (``benchmarks/results/README.md``, "inv's landmark NEES with the
    map"): with ``eps_1`` the prior's turned residual ``eps^`` at the fold's estimate, ``mu``
    its minimizer (:func:`prior_minimizer`) and ``D`` its exact chart Jacobian (``C(-dtheta)``
    per position block, the pose's own heading moved since the expansion point, the anchor's
    for a landmark), the minimizer of ``Q(eps_1 + e)`` is that of ``Q(eps_1 + D e)`` moved by
    ``s = (I - D^-1)(mu - eps_1)`` per position block (zero on headings). ``shift_max`` is the
    largest ``|s_i|``; ``shift_angle`` the angle of the rotation that best maps the prior's
    positions ``p_i`` at the fold's estimate onto ``p_i + s_i`` (:func:`fit_angle`): the turn
    the shift gives the prior's states, to compare with the change of the gauge turn;
    ``shift_gauge`` the rotation part of :func:`gauge_part` (the turn it gives the solution).
    """
    if not old.keys or old.anchor is None:
        return {}
    _, x = old._in_layout(layout, x_hat)
    cols = old.columns
    s = fold_shift(old, x)
    pos = np.concatenate([cols.pose, cols.point])[:, None] + np.arange(2)
    p, d = x[pos], s[pos]
    return {
        "shift_max": float(np.hypot(d[:, 0], d[:, 1]).max()),
        "shift_angle": fit_angle(p, p + d) if len(p) > 1 else 0.0,
        "shift_gauge": float(gauge_part(old.information, s, cols)[2]),
    }


def gauge_part(information: np.ndarray, s: np.ndarray, cols: Any) -> np.ndarray:
    """``w = (N^T A N)^-1 N^T A s``: the rigid motion (x, y, rotation about the centre) that
    ``s`` is worth in the prior's information, ``N = N_inv`` (:func:`rigid_nullspace`).

    Relative factors carry no gauge information (``N^T g_data = 0``), so at the window's optimum
    ``N^T A (e - e_mu) = 0``: moving the prior's minimizer by ``s`` moves the solution by a
    ``Delta`` with ``N^T A Delta = N^T A s``; ``w`` is that ``Delta`` if it is a rigid motion.
    """
    N = rigid_nullspace(cols)
    return np.linalg.solve(N.T @ information @ N, N.T @ information @ s)


def track_scores(records: dict[str, Any], truth: Any, name: str) -> dict[str, Any]:
    """``name``'s landmark tracks scored as the study scores them, against the batch MAP's.

    Per track (each landmark's last window or the map at the end) the NEES ``e^T P^-1 e``
    (``landmark_nees``: their mean, the study's ``landmark_nees_mean``); the batch MAP's mean
    over its tracks; and the rigid motion that best maps ``name``'s track estimates onto the
    batch MAP's (``final_angle``, :func:`procrustes`) with the NEES of the moved estimates
    under ``name``'s own covariances (``landmark_nees_aligned``: the shape without the gauge).
    """
    rec, b = records[name], records["batch"]
    batch = {lid: est for (lid, _), (est, _) in b.tracks.items()}
    rows = [
        (lid, np.asarray(est, float), np.asarray(cov, float))
        for (lid, _), (est, cov) in rec.tracks.items()
    ]
    own = [float(nees(landmark_error(est, truth[lid]), cov)) for lid, est, cov in rows]
    b_nees = [
        float(nees(landmark_error(est, truth[lid]), cov))
        for (lid, _), (est, cov) in b.tracks.items()
    ]
    w = np.array([est for _, est, _ in rows])
    ref = np.array([batch[lid] for lid, _, _ in rows], dtype=float)
    R, cw, cb = procrustes(w, ref)
    moved = (w - cw) @ R.T + cb
    aligned = [
        float(nees(landmark_error(m, truth[lid]), cov))
        for (lid, _, cov), m in zip(rows, moved, strict=True)
    ]
    return {
        "landmark_nees": float(np.mean(own)),
        "landmark_tracks": len(own),
        "batch_landmark_nees": float(np.mean(b_nees)),
        "final_angle": float(np.arctan2(R[1, 0], R[0, 0])),
        "landmark_nees_aligned": float(np.mean(aligned)),
        "landmark_offset_rms": float(np.sqrt(np.mean(np.sum((w - ref) ** 2, axis=1)))),
        "landmark_offset_rms_aligned": float(np.sqrt(np.mean(np.sum((moved - ref) ** 2, axis=1)))),
    }


def rigid_fit(window: dict[int, np.ndarray], batch: dict[int, np.ndarray], latest: int) -> dict:
    """The rigid motion that best maps a window's states onto the batch MAP's (Procrustes).

    Over the positions of every state both hold (window poses, active and map landmarks):
    the rotation ``angle`` and the displacement it gives the latest pose (``shift``: how much of
    the window's offset from the batch MAP a rigid motion explains, i.e. a drift of the gauge),
    the RMS difference before (``rms``) and after the fit (``rms_aligned``: the map's shape).
    """
    keys = sorted(set(window) & set(batch))
    a = np.array([np.asarray(window[k], dtype=float)[:2] for k in keys])
    b = np.array([np.asarray(batch[k], dtype=float)[:2] for k in keys])
    R, ca, cb = procrustes(a, b)
    aligned = (a - ca) @ R.T + cb
    p = np.asarray(window[latest], dtype=float)[:2]
    return {
        "n": len(keys),
        "angle": float(np.arctan2(R[1, 0], R[0, 0])),
        "shift": float(np.linalg.norm((p - ca) @ R.T + cb - p)),
        "rms": float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1)))),
        "rms_aligned": float(np.sqrt(np.mean(np.sum((aligned - b) ** 2, axis=1)))),
    }


def prior_chi2(prior: Any, batch: dict[int, np.ndarray]) -> float:
    """``2 (Q(x_batch) - min Q)``: how far the window's prior puts the batch MAP's estimate.

    ``Q`` is the window's full marginal prior (map included) as a function of its states,
    evaluated at the batch MAP's estimate of those states (each policy's own chart); its
    minimum ``c - 0.5 b^T A^+ b`` is that of the stored quadratic. A prior that models the
    marginal well puts the batch MAP's estimate (the same data and more) at a chi-square of
    about its dimension at most; much more means its shape is wrong where the batch went.
    """
    if prior is None or not prior.keys or any(k not in batch for k in prior.keys):
        return float("nan")
    A, b = prior.information, prior.gradient
    cost = prior.linearize({k: batch[k] for k in prior.keys}, local=False)[2]
    mu = np.linalg.lstsq(A, -b, rcond=None)[0]
    return float(2.0 * (cost - (prior.constant + 0.5 * b @ mu)))


def exact_chart_add(
    self: InvariantPrior, H: np.ndarray, g: np.ndarray, layout: Any, x_hat: Any
) -> float:
    """:meth:`InvariantPrior.add_invariant_to` with ``D^T A D`` and ``D^T (b + A eps)``."""
    if not self.keys:
        return self.constant
    cols, x = self._in_layout(layout, x_hat)
    eps = self._delta_flat(x)
    A, grad = transform_system(
        self.information, self.gradient + self.information @ eps, chart_D(self.columns, eps)
    )
    scatter_add(H, g, cols, A, grad)
    return self._cost(eps)


def turn_chart(cols: Any, eps: np.ndarray, mean_headings: np.ndarray) -> np.ndarray:
    """The prior's exact chart Jacobian about its minimizer, ``d eps~ / d eps`` (dense).

    With ``eps~ = (dtheta, C(-u) rho, C(-u_a) delta)`` (:func:`about_mean`, ``u`` the heading
    still to go) a solver increment ``e`` gives ``rho' = C(e_theta) rho + e_rho`` and
    ``u' = u + e_theta``, so ``eps~' = C(-u) rho + C(-u - e_theta) e_rho``: the Jacobian is
    ``C(-u)`` on each position (the pose's own ``u``, the anchor's for a landmark), the
    identity on headings, and nothing from a heading into a position (``eps``: the prior's
    ``eps~``, whose headings are ``dtheta``).
    """
    if not cols.pose.size:
        return np.eye(cols.size)
    return position_turns(cols, rotation(-wrap_angle(eps[cols.pose + 2] - mean_headings)))


def position_turns(cols: Any, C: np.ndarray) -> np.ndarray:
    """The identity of the prior's columns with ``C[i]`` on pose ``i``'s position block and the
    anchor's ``C`` on every landmark's (``C``: one 2x2 rotation per pose of ``cols``)."""
    D = np.eye(cols.size)
    for i, o in enumerate(cols.pose.tolist()):
        D[o : o + 2, o : o + 2] = C[i]
    if cols.point.size and cols.anchor >= 0:
        a = int(np.flatnonzero(cols.pose + 2 == cols.anchor)[0])
        for o in cols.point.tolist():
            D[o : o + 2, o : o + 2] = C[a]
    return D


def turn_chart_add(
    self: InvariantPrior, H: np.ndarray, g: np.ndarray, layout: Any, x_hat: Any
) -> float:
    """:meth:`InvariantPrior.add_invariant_to` with ``D^T A D``, ``D^T (b + A eps~)``, ``D``
    the rotation by the heading still to go (:func:`turn_chart`)."""
    if not self.keys:
        return self.constant
    cols, x = self._in_layout(layout, x_hat)
    eps = self._delta_flat(x)
    D = turn_chart(self.columns, eps, self.mean_headings)
    A = D.T @ self.information @ D
    scatter_add(H, g, cols, 0.5 * (A + A.T), D.T @ (self.gradient + self.information @ eps))
    return self._cost(eps)


def main() -> None:  # noqa: C901 - a script's one loop
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--map-size", default="all")
    parser.add_argument("--estimators", default="std,oc,inv")
    parser.add_argument("--solver", default="lm", choices=["gn", "lm"])
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--every", type=int, default=25, help="batch re-solve period")
    parser.add_argument("--null-every", type=int, default=10)
    parser.add_argument("--no-null", action="store_true", help="skip the spectra")
    parser.add_argument(
        "--exact-chart",
        action="store_true",
        help="ablation: the prior's exact chart Jacobian D (D^T A D, D^T g) in solve and fold",
    )
    parser.add_argument(
        "--turn-chart",
        action="store_true",
        help="ablation: the prior's exact chart Jacobian about its minimizer (rotations by the"
        " heading still to go) in solve and fold",
    )
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    names = ["batch", *args.estimators.split(",")]
    stream = simulate(SimulationConfig(seed=args.seed, n_steps=args.steps))
    true = stream.true_poses()
    config = WindowConfig(
        map_size=parse_map_size(args.map_size),
        solver=args.solver,
        batch_every=args.every,
        iterations=args.iterations,
    )
    inv_rows: dict[int, dict[str, Any]] = {}
    watched: dict[str, Any] = {}

    make = runner.make_smoother

    def make_smoother(policy: str, cfg: WindowConfig) -> Any:  # the anchor-free prior for inv
        sm = make(policy, cfg)
        if policy == "inv" and not args.no_null:
            sm = runner.SlidingWindowSmoother(
                config=dataclasses.replace(cfg.smoother_config(policy), anchor_free_prior=True)
            )
        if policy == "inv":
            watched["inv"] = sm
        return sm

    if args.exact_chart:
        InvariantPrior.add_invariant_to = exact_chart_add  # type: ignore[method-assign]
    if args.turn_chart:
        InvariantPrior.add_invariant_to = turn_chart_add  # type: ignore[method-assign]
    runner.make_smoother = make_smoother  # type: ignore[assignment]
    step = runner._WindowRun.step
    batch_step = runner.BatchRun.step
    solved: dict[int, dict[int, np.ndarray]] = {}
    rigid: dict[str, dict[int, dict[str, float]]] = {}

    def traced_batch(self: Any, k: int, fe: Any, shared: Any) -> Any:
        out = batch_step(self, k, fe, shared)
        if np.isfinite(self.record.pose_covariances[k]).all():
            solved[k] = {key: np.array(v, dtype=float) for key, v in self.batch.estimate.items()}
        return out

    def traced(self: Any, k: int, fe: Any, shared: Any) -> Any:
        sm = self.smoother
        folds.clear()
        out = step(self, k, fe, shared)
        if k in solved:
            latest = int(gtsam.symbol("x", k))
            rigid.setdefault(self.record.name, {})[k] = rigid_fit(
                sm.state.estimate,
                solved[k],
                latest,
            )
            rigid[self.record.name][k]["chi2"] = prior_chi2(sm.state.prior, solved[k])
            rigid[self.record.name][k]["dim"] = (
                0 if sm.state.prior is None else int(sm.state.prior.information.shape[0])
            )
        if sm is not watched.get("inv"):
            return out
        row: dict[str, Any] = dict(folds[0]) if folds else {}
        reactivated = any(r[0] == k for r in self.record.reactivations[-5:])
        row["reactivated"] = reactivated
        if (
            not args.no_null
            and sm.marginal_prior() is not None
            and (reactivated or k % args.null_every == 0)
        ):
            eig = sm.scaled_spectrum(anchor=False)
            eig = eig / eig[-1]
            row["nullity"] = int(np.sum(eig < ZERO))
            row["gap"] = float(eig[3] / max(abs(eig[2]), 1e-300))
        inv_rows[k] = row
        return out

    fold_system = marginalization.fold_system
    folds: list[dict[str, float]] = []

    def traced_fold(H, g, old, layout, x_hat, frame):  # type: ignore[no-untyped-def]
        if isinstance(old, InvariantPrior) and not folds:
            folds.append(
                {**prior_residual(old, layout, x_hat), **minimizer_shift(old, layout, x_hat)}
            )
        return fold_system(H, g, old, layout, x_hat, frame)

    marginalization.fold_system = traced_fold  # type: ignore[assignment]
    runner._WindowRun.step = traced  # type: ignore[method-assign]
    runner.BatchRun.step = traced_batch  # type: ignore[method-assign]
    t0 = time.perf_counter()
    # the batch MAP's last solve to convergence, as the study does (its tracks are scored)
    records = run_estimators(
        stream, names, config, record_failures=False, final_iterations=CONVERGE_ITERATIONS
    )
    wall = time.perf_counter() - t0
    series: dict[str, list[float]] = {}
    errors: dict[str, list[list[float]]] = {}
    for name in names:
        r = records[name]
        e = pose_error_local(r.pose_estimates, true)
        ok = np.isfinite(r.pose_covariances).all(axis=(1, 2))
        ns = np.full(len(true), np.nan)
        ns[ok] = nees(e[ok], r.pose_covariances[ok])
        series[name] = ns.tolist()
        errors[name] = np.nan_to_num(e).tolist()
    b = records["batch"]
    inv = records.get("inv")
    compare = []
    if inv is not None:
        for k in range(len(true)):
            if not np.isfinite(b.pose_covariances[k]).all() or k == 0:
                continue
            S_b, S_i = b.pose_covariances[k], inv.pose_covariances[k]
            w, V = np.linalg.eigh(S_b)
            half = V @ np.diag(w**-0.5) @ V.T
            lam = np.linalg.eigvalsh(half @ S_i @ half)
            e = pose_error_local(inv.pose_estimates[k], true[k])
            compare.append(
                {
                    "step": k,
                    "ratio_eig": lam.tolist(),
                    "nees_inv": float(nees(e, S_i)),
                    "nees_inv_under_batch_cov": float(nees(e, S_b)),
                    "nees_batch": series["batch"][k],
                }
            )
    print(f"seed {args.seed}, {args.steps} steps, map {args.map_size}, wall {wall:.0f} s")
    scores = {
        name: {
            "pose_nees_mean": float(np.nanmean(series[name])),
            **(track_scores(records, stream.true_landmarks, name) if name != "batch" else {}),
        }
        for name in names
    }
    for name in names[1:]:
        sc = scores[name]
        print(
            f"  {name:5s} landmark NEES {sc['landmark_nees']:.4f} ({sc['landmark_tracks']} tracks;"
            f" batch MAP {sc['batch_landmark_nees']:.4f}), after the rigid fit onto the batch MAP's"
            f" tracks {sc['landmark_nees_aligned']:.4f} (angle {1e3 * sc['final_angle']:+.2f} mrad)"
        )
    for name in names:
        s = np.array(series[name])
        print(f"  {name:5s} pose NEES mean {np.nanmean(s):7.2f} median {np.nanmedian(s):6.2f}")
    if compare:
        lam_min = np.array([c["ratio_eig"][0] for c in compare])
        print(
            f"  inv / batch covariance, smallest eigenvalue of S_b^-1/2 S_inv S_b^-1/2 over "
            f"{len(compare)} re-solves: min {lam_min.min():.3f}, median {np.median(lam_min):.3f}, "
            f"below 1 at {int(np.sum(lam_min < 1))}"
        )
        print("  step  nees_inv  nees_inv(S_batch)  nees_batch  ratio eigenvalues")
        for c in sorted(compare, key=lambda c: -c["nees_inv"])[:8]:
            print(
                f"  {c['step']:4d}  {c['nees_inv']:8.2f}  {c['nees_inv_under_batch_cov']:8.2f}"
                f"  {c['nees_batch']:8.2f}  {np.round(c['ratio_eig'], 3).tolist()}"
            )
    if rigid:
        print("  against the batch MAP at its re-solves (Procrustes over common states):")
        print(
            "  step  "
            + "  ".join(f"{n:>5s}: angle  shift   rms  rms_al  prior chi2 (dim)" for n in rigid)
        )
        steps = sorted(set.intersection(*(set(r) for r in rigid.values())))
        for k in steps:
            cells = [rigid[n][k] for n in rigid]
            print(
                f"  {k:4d}  "
                + "  ".join(
                    f"{c['angle']:+.4f} {c['shift']:6.3f} {c['rms']:5.3f} {c['rms_aligned']:5.3f}"
                    f" {c['chi2']:10.1f} ({c['dim']:3d})"
                    for c in cells
                )
            )
    nulls = [(k, r["nullity"], r["gap"]) for k, r in inv_rows.items() if "nullity" in r]
    if nulls:
        bad = [n for n in nulls if n[1] != 3]
        print(
            f"  inv anchor-free nullity: {len(nulls) - len(bad)} of {len(nulls)} checked steps "
            f"are 3 (reactivation steps {sum(inv_rows[k]['reactivated'] for k, _, _ in nulls)}); "
            f"min gap {min(g for _, _, g in nulls):.2e}; not 3: {bad[:5]}"
        )
    res = [(k, r) for k, r in inv_rows.items() if "rho_max" in r]
    if res:
        for field in ("rho_max", "delta_max", "heading_max", "turn"):
            vals = np.array([r.get(field, 0.0) for _, r in res])
            k_max = res[int(vals.argmax())][0]
            print(
                f"  fold residual {field}: median {np.median(vals):.3g}, p99 "
                f"{np.quantile(vals, 0.99):.3g}, max {vals.max():.3g} at step {k_max}"
            )
        s = np.array(series["inv"])
        top = np.argsort(-np.nan_to_num(s))[:10]
        print("  worst inv NEES steps:", [(int(k), round(float(s[k]), 1)) for k in top])
        lo = np.array([r.get("turn", 0.0) for _, r in res])
        ks = np.array([k for k, _ in res])
        nn = np.array([s[k] for k in ks])
        big = lo > np.quantile(lo, 0.9)
        print(
            f"  inv NEES at folds with the largest 10% turn: mean {np.nanmean(nn[big]):.2f}; "
            f"other folds {np.nanmean(nn[~big]):.2f}"
        )
    if args.out:
        with open(args.out, "w") as fh:
            json.dump(
                {
                    "args": vars(args),
                    "scores": scores,
                    "nees": series,
                    "errors_local": errors,
                    "inv": {str(k): r for k, r in inv_rows.items()},
                    "compare": compare,
                    "rigid": {n: {str(k): c for k, c in r.items()} for n, r in rigid.items()},
                    "reactivations": [list(r) for r in (inv.reactivations if inv else [])],
                },
                fh,
            )


if __name__ == "__main__":
    gtsam  # noqa: B018 - imported before the smoother for the bindings
    main()
