"""Decompose the landmark NEES of window estimators against the batch MAP, per landmark (issue 19).

    PYTHONPATH=. python benchmarks/decompose_landmark_nees.py --seeds 0-9 [--map-size all]
        [--estimators inv,oc] [--steps 1000] [--out FILE.json]
        [--ablation none|gradient|chart|uniform|uniform-gradient]

Every seed runs the batch MAP and the window estimators in lockstep (:func:`run_estimators`,
the simulation study's settings), and every landmark track is scored as the study scores it
(the last window it was in; map landmarks at the end of the run). Per track ``i`` of a window
estimator ``w`` (error ``e_w = p_true - p_w``, covariance ``P_w``) beside the batch MAP's
(``e_b``, ``P_b``) it writes:

- ``nees``: ``e_w^T P_w^-1 e_w`` (what the study averages);
- ``nees_under_batch``: ``e_w^T P_b^-1 e_w``: is the error too big for the batch's covariance?
- ``batch_nees``: ``e_b^T P_b^-1 e_b``;
- ``eig``: eigenvalues of ``P_b^-1/2 P_w P_b^-1/2`` (below 1: the window claims more
  information than all the data hold);
- ``offset_chi2``: ``(p_w - p_b)^T P_b^-1 (p_w - p_b)``, the window's estimate from the batch
  MAP's;
- ``aligned``: (:func:`aligned_nees`, per seed) ``e^T P_w^-1 e`` of the window's landmarks after
  the rigid motion that best maps them onto the batch MAP's (Procrustes): the NEES the shape
  alone would give, without the offset of the gauge;
- ``ellipse turn`` (per seed): the median angle between the window's and the batch MAP's major
  axes (:func:`ellipse_turn`): a common turn is the information rotated as a whole;
- ``where``: ``map`` (a map landmark at the end) or ``window``; ``reactivations``: how often it
  was seen again after leaving the window.

Prints the means by class, per seed (with the NEES after the rigid fit), the latest-pose NEES
of the runs and the tracks that carry the mean.

Ablations of inv's prior (one suspect: the chart Jacobian the prior is re-expanded with, which
the policy takes as the identity). The prior is ``Q(eps^)`` with ``eps^ = (dtheta, C(-dtheta)
rho, C(-dtheta_a) delta)``; its exact Jacobian in the solver's increments is ``D`` =
:func:`turn_D` (a rotation ``C(-dtheta_i)`` per position block). ``gradient``: ``D^T (b + A
eps^)`` with the Hessian ``A``; ``chart``: ``D^T A D`` too (``D N_inv`` leaves the span of
``N_inv`` where the turns differ: nullity lost); ``uniform``: every position block turned by
the anchor's ``C(-dtheta_a)`` (:func:`uniform_D`; exact for the landmarks and for every pose
that turned with the anchor, and ``D N_inv = N_inv T`` with ``T`` a rotation of the translation
columns, so ``A N_inv = 0`` gives ``D^T A D N_inv = 0``: nullity kept); ``uniform-gradient``:
that turn on the gradient only. The patch applies in the solve, the covariances and the folds.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import gtsam
import numpy as np
from diagnose_inv import position_turns, procrustes

from swf_gtsam.batch import CONVERGE_ITERATIONS
from swf_gtsam.experiments.runner import WindowConfig, run_estimators
from swf_gtsam.geometry import rotation
from swf_gtsam.metrics import landmark_error, nees, pose_error_local
from swf_gtsam.simulation import SimulationConfig, simulate
from swf_gtsam.window.dense import scatter_add
from swf_gtsam.window.invariant import InvariantPrior
from swf_gtsam.window.map import parse_map_size


def turn_D(prior: InvariantPrior, eps: np.ndarray) -> np.ndarray:
    """``D = d eps^ / d eps`` of the prior's turned residual at ``eps^`` (dense).

    With ``eps^ = (dtheta, C(-dtheta) rho, C(-dtheta_a) delta)`` a solver increment ``e`` gives
    ``rho' = C(e_theta) rho + e_rho``, so ``eps^' = C(-dtheta) rho + C(-dtheta - e_theta)
    e_rho``: ``C(-dtheta)`` on each position block (the pose's own heading moved since the
    expansion point, the anchor's for a landmark), identity on headings, nothing else.
    """
    cols = prior.columns
    if not cols.pose.size:
        return np.eye(cols.size)
    return position_turns(cols, rotation(-eps[cols.pose + 2]))


def uniform_D(prior: InvariantPrior, eps: np.ndarray) -> np.ndarray:
    """:func:`turn_D` with every position block turned by the anchor's ``C(-dtheta_a)``."""
    cols = prior.columns
    D = np.eye(cols.size)
    if not cols.pose.size or cols.anchor < 0:
        return D
    C = rotation(-eps[cols.anchor])
    for o in np.concatenate([cols.pose, cols.point]).tolist():
        D[o : o + 2, o : o + 2] = C
    return D


def ablation_add(hessian: bool, uniform: bool = False):  # type: ignore[no-untyped-def]
    """``add_invariant_to`` with the exact chart gradient ``D^T (b + A eps^)`` (and ``D^T A D``)."""

    def add(self, H, g, layout, x_hat):  # type: ignore[no-untyped-def]
        if not self.keys:
            return self.constant
        cols, x = self._in_layout(layout, x_hat)
        eps = self._delta_flat(x)
        D = uniform_D(self, eps) if uniform else turn_D(self, eps)
        A = D.T @ self.information @ D if hessian else self.information
        scatter_add(H, g, cols, 0.5 * (A + A.T), D.T @ (self.gradient + self.information @ eps))
        return self._cost(eps)

    return add


def seeds_of(text: str) -> list[int]:
    """``"0-9"`` or ``"0,3,5"``."""
    if "-" in text:
        a, b = text.split("-")
        return list(range(int(a), int(b) + 1))
    return [int(s) for s in text.split(",")]


def quad(e: np.ndarray, P: np.ndarray) -> float:
    """``e^T P^-1 e``."""
    return float(e @ np.linalg.solve(P, e))


def ratio_eigs(P_w: np.ndarray, P_b: np.ndarray) -> list[float]:
    """Eigenvalues of ``P_b^-1/2 P_w P_b^-1/2``."""
    w, V = np.linalg.eigh(P_b)
    S = V @ np.diag(w**-0.5) @ V.T
    return np.linalg.eigvalsh(S @ P_w @ S).tolist()


def decompose_seed(seed: int, names: list[str], config: WindowConfig, steps: int) -> list[dict]:
    """Per-track rows of every window estimator on one seed."""
    stream = simulate(SimulationConfig(seed=seed, n_steps=steps))
    records = run_estimators(
        stream, ["batch", *names], config, final_iterations=CONVERGE_ITERATIONS
    )
    truth = stream.true_landmarks
    true_poses = stream.true_poses()
    batch = {lid: (est, cov) for (lid, _), (est, cov) in records["batch"].tracks.items()}
    rows = []
    for name in names:
        rec = records[name]
        pose_nees = float(
            np.nanmean(nees(pose_error_local(rec.pose_estimates, true_poses), rec.pose_covariances))
        )
        react: dict[int, int] = {}
        for _, lid, _ in rec.reactivations:
            react[lid] = react.get(lid, 0) + 1
        in_window = {int(gtsam.Symbol(k).index()) for k in rec.final_window}
        n_tracks: dict[int, int] = {}
        for lid, _ in rec.tracks:
            n_tracks[lid] = n_tracks.get(lid, 0) + 1
        for (lid, track), (est, cov) in rec.tracks.items():
            e_w = landmark_error(est, truth[lid])
            b_est, b_cov = batch[lid]
            e_b = landmark_error(b_est, truth[lid])
            d = np.asarray(est, dtype=float) - b_est
            rows.append(
                {
                    "seed": seed,
                    "estimator": name,
                    "landmark": lid,
                    "track": track,
                    "tracks_of_landmark": n_tracks[lid],
                    "where": "window" if lid in in_window else "map",
                    "reactivations": react.get(lid, 0),
                    "run_pose_nees": pose_nees,
                    "nees": quad(e_w, cov),
                    "nees_under_batch": quad(e_w, b_cov),
                    "batch_nees": quad(e_b, b_cov),
                    "eig": ratio_eigs(np.asarray(cov), np.asarray(b_cov)),
                    "offset_chi2": quad(d, b_cov),
                    "offset": d.tolist(),
                    "batch_estimate": np.asarray(b_est, dtype=float).tolist(),
                    "true": np.asarray(truth[lid], dtype=float).tolist(),
                    "covariance": np.asarray(cov, dtype=float).tolist(),
                    "batch_covariance": np.asarray(b_cov, dtype=float).tolist(),
                    "error": float(np.linalg.norm(e_w)),
                    "batch_error": float(np.linalg.norm(e_b)),
                }
            )
    return rows


def rigid_fit(w: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, float]:
    """Rows ``w`` moved by the rigid motion that best maps them onto ``b``; its angle."""
    R, cw, cb = procrustes(w, b)
    return (w - cw) @ R.T + cb, float(np.arctan2(R[1, 0], R[0, 0]))


def axis_turn(P_w: np.ndarray, P_b: np.ndarray) -> float:
    """The angle from ``P_b``'s major axis to ``P_w``'s, wrapped to ``[-pi/2, pi/2)``."""
    angles = []
    for P in (P_w, P_b):
        v = np.linalg.eigh(np.asarray(P, dtype=float))[1][:, 1]
        angles.append(np.arctan2(v[1], v[0]))
    return float((angles[0] - angles[1] + np.pi / 2) % np.pi - np.pi / 2)


def ellipse_turn(rows: list[dict[str, Any]], elongation: float = 2.0) -> float:
    """Median :func:`axis_turn` over tracks whose batch ellipse has axes squared >= 2:1.

    A common turn of all ellipses of a run is information rotated as a whole; the ratio 2 only
    skips nearly round ellipses, whose axes are not defined.
    """
    turns = []
    for x in rows:
        w = np.linalg.eigvalsh(np.asarray(x["batch_covariance"], dtype=float))
        if w[1] >= elongation * w[0]:
            turns.append(axis_turn(x["covariance"], x["batch_covariance"]))
    return float(np.median(turns)) if turns else float("nan")


def aligned_nees(rows: list[dict[str, Any]]) -> tuple[list[float], float]:
    """Per track of one seed and estimator, the NEES after the rigid fit onto the batch MAP."""
    b = np.array([x["batch_estimate"] for x in rows])
    w = b + np.array([x["offset"] for x in rows])
    fit, angle = rigid_fit(w, b)
    out = [
        quad(np.asarray(x["true"]) - f, np.asarray(x["covariance"]))
        for x, f in zip(rows, fit, strict=True)
    ]
    return out, angle


def summarize(rows: list[dict[str, Any]], name: str) -> None:
    """Print the means by class and the carriers."""
    r = [x for x in rows if x["estimator"] == name]
    if not r:
        return

    def line(label: str, sel: list[dict[str, Any]]) -> None:
        if not sel:
            print(f"  {label:34s} n=0")
            return
        fields = ("nees", "nees_under_batch", "batch_nees", "offset_chi2")
        a = np.array([[x[f] for f in fields] for x in sel])
        eig = np.array([x["eig"] for x in sel])
        print(
            f"  {label:34s} n={len(sel):4d} nees {a[:, 0].mean():6.2f}"
            f" (med {np.median(a[:, 0]):5.2f})"
            f"  under batch P {a[:, 1].mean():6.2f}  batch {a[:, 2].mean():5.2f}"
            f"  offset chi2 {a[:, 3].mean():6.2f}  eig(P_b^-1 P) med min/max "
            f"{np.median(eig[:, 0]):.3f}/{np.median(eig[:, 1]):.3f}"
        )

    print(f"{name}: {len(r)} tracks")
    line("all", r)
    line("map at the end", [x for x in r if x["where"] == "map"])
    line("window at the end", [x for x in r if x["where"] == "window"])
    line("re-observed after leaving", [x for x in r if x["reactivations"] > 0])
    line("never re-observed", [x for x in r if x["reactivations"] == 0])
    line(
        "map, never re-observed",
        [x for x in r if x["reactivations"] == 0 and x["where"] == "map"],
    )
    seeds = sorted({x["seed"] for x in r})
    print(
        "  per seed: nees / after the rigid fit onto the batch MAP / batch; fit angle (mrad);"
        " ellipse turn against the batch MAP's (median, mrad)"
    )
    al_all = []
    for s in seeds:
        sel = [x for x in r if x["seed"] == s]
        al, angle = aligned_nees(sel)
        al_all.extend(al)
        print(
            f"    seed {s}: {np.mean([x['nees'] for x in sel]):5.2f} / {np.mean(al):5.2f} /"
            f" {np.mean([x['batch_nees'] for x in sel]):5.2f}; {1e3 * angle:+6.2f};"
            f" {1e3 * ellipse_turn(sel):+6.1f}"
        )
    print(f"  all seeds after the rigid fit: {np.mean(al_all):.2f}")
    pose = [
        next(x["run_pose_nees"] for x in r if x["seed"] == s)
        for s in seeds
        if "run_pose_nees" in r[0]
    ]
    if pose:
        print(f"  latest-pose NEES, mean of runs: {np.mean(pose):.2f}")
    q = np.array([x["nees"] for x in r])
    order = np.argsort(-q)
    top = order[: max(1, len(q) // 20)]
    print(
        f"  top 5% of tracks carry {q[top].sum() / q.sum():.1%} of the sum; mean without them "
        f"{np.delete(q, top).mean():.2f}"
    )
    for i in order[:8]:
        x = r[i]
        print(
            f"    seed {x['seed']} l{x['landmark']} {x['where']:6s} react {x['reactivations']:3d}"
            f" nees {x['nees']:7.2f} under batch P {x['nees_under_batch']:7.2f} batch"
            f" {x['batch_nees']:5.2f} offset {x['offset_chi2']:7.2f} eig"
            f" {x['eig'][0]:.3f}/{x['eig'][1]:.3f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", default="0-9")
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--map-size", default="all")
    parser.add_argument("--estimators", default="inv")
    parser.add_argument("--out", default=None)
    parser.add_argument(
        "--ablation",
        default="none",
        choices=["none", "gradient", "chart", "uniform", "uniform-gradient"],
        help="inv's prior with the exact chart gradient D^T g (gradient) or D^T A D too (chart)",
    )
    args = parser.parse_args()
    if args.ablation != "none":
        InvariantPrior.add_invariant_to = ablation_add(  # type: ignore[method-assign]
            args.ablation in ("chart", "uniform"), args.ablation.startswith("uniform")
        )
    names = args.estimators.split(",")
    config = WindowConfig(map_size=parse_map_size(args.map_size))
    rows: list[dict[str, Any]] = []
    for seed in seeds_of(args.seeds):
        rows.extend(decompose_seed(seed, names, config, args.steps))
        print(f"seed {seed} done", flush=True)
        if args.out:
            with open(args.out, "w") as fh:
                json.dump(rows, fh)
    batch_rows = {(x["seed"], x["landmark"]): x["batch_nees"] for x in rows}
    print(f"batch: {len(batch_rows)} landmarks, nees {np.mean(list(batch_rows.values())):.2f}")
    for name in names:
        summarize(rows, name)


if __name__ == "__main__":
    main()
