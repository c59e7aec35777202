"""Trace where ``inv`` departs from OC on Victoria Park with the map kept (issue 19).

    PYTHONPATH=. python benchmarks/diagnose_inv_vp.py [--steps 1700] [--policies oc,inv]
        [--reference FILE.npz] [--out FILE.json] [--from-step 1400]

The reference is the dataset command's: the batch MAP's final solution over the first half
(:func:`~swf_gtsam.experiments.real_data.run_dataset_with_records`'s ``batch`` run with
``REFERENCE_ITERATIONS``), computed once and cached in ``--reference``. The windows then run
in lockstep over the first ``--steps`` steps of the half, with the dataset's window and the map
kept (``map_size`` all). Per step and policy it records:

- the newest pose's position error against the reference and its heading error;
- the update's iterations and final error (LM convergence);
- the landmarks re-activated, each with its distance to its prior estimate (the runner's
  ``reactivations``), its error against the reference before the update (as the map held it)
  and after;
- for ``inv``, at every fold, the old prior's residual (``benchmarks/diagnose_inv.py``'s
  :func:`prior_residual`: largest pose ``|rho|``, landmark ``|delta|``, heading) and the
  anchor's distance to the farthest map landmark;
- the RMSE over the map landmarks' current estimates against the reference every 50 steps.

Prints a per-step table from ``--from-step`` (every ``--every`` steps and at every step with a
re-activation) and a summary; ``--out`` writes the series as JSON.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
import json
import sys
import time
from pathlib import Path
from typing import Any

import gtsam
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from diagnose_inv import prior_residual  # noqa: E402

from swf_gtsam.experiments import runner  # noqa: E402
from swf_gtsam.experiments.real_data import (  # noqa: E402
    REFERENCE_ITERATIONS,
    default_window,
    load_dataset,
)
from swf_gtsam.experiments.runner import pose_key, run_estimators  # noqa: E402
from swf_gtsam.geometry import wrap_angle  # noqa: E402
from swf_gtsam.window import marginalization  # noqa: E402
from swf_gtsam.window.invariant import (  # noqa: E402
    InvariantPrior,
    chart_difference,
    prior_minimizer,
)


def reference(path: Path) -> tuple[np.ndarray, dict[int, np.ndarray]]:
    """The batch MAP's final poses and landmarks over the first half (cached in ``path``)."""
    if path.exists():
        z = np.load(path)
        return z["poses"], {int(i): p for i, p in zip(z["lids"], z["points"], strict=True)}
    stream = load_dataset("victoria-park", half=True)
    config = dataclasses.replace(default_window("victoria-park"), map_size=None)
    rec = run_estimators(stream, ["batch"], config, final_iterations=REFERENCE_ITERATIONS)["batch"]
    lids = sorted(lid for lid, _ in rec.tracks)
    points = np.array([rec.tracks[(lid, 0)][0] for lid in lids])
    np.savez(path, poses=rec.final_poses, lids=np.array(lids), points=points)
    return np.asarray(rec.final_poses), dict(zip(lids, points, strict=True))


def main() -> None:  # noqa: C901 - a script's one loop
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=1700)
    parser.add_argument("--policies", default="oc,inv")
    parser.add_argument("--reference", default="/tmp/vp_half_reference.npz")
    parser.add_argument("--from-step", type=int, default=1400)
    parser.add_argument("--every", type=int, default=20)
    parser.add_argument("--map-every", type=int, default=50, help="map RMSE every N steps")
    parser.add_argument(
        "--ablation",
        default="none",
        choices=["none", "plain", "about-minimizer"],
        help="inv's prior residual: plain (chart difference, no turn) or about-minimizer (turned "
        "by the heading still to go to the prior's minimizer, u = dtheta - mu_theta: the code "
        "before issue 19's Victoria Park fix); none: the code as it is",
    )
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    ref_poses, ref_lm = reference(Path(args.reference))
    names = args.policies.split(",")
    stream = load_dataset("victoria-park", half=True, max_steps=args.steps)
    config = dataclasses.replace(default_window("victoria-park"), map_size=None)

    rows: dict[str, dict[int, dict[str, Any]]] = {n: {} for n in names}
    folds: list[dict[str, float]] = []
    step = runner._WindowRun.step

    def traced(self: Any, k: int, fe: Any, shared: Any) -> Any:
        sm = self.smoother
        name = self.record.name
        results: list[Any] = []
        update = sm.update
        map_before = {key: sm.calculateEstimateVector(key) for key in sm.map_keys()}

        def wrapped(*a: Any, **kw: Any) -> Any:
            out = update(*a, **kw)
            results.append(out)
            return out

        sm.update = wrapped
        folds.clear()
        try:
            out = step(self, k, fe, shared)
        finally:
            del sm.update
        res = results[0]
        est = sm.calculateEstimateVector(pose_key(k))
        row: dict[str, Any] = {
            "err": float(np.hypot(*(est[:2] - ref_poses[k, :2]))),
            "head": float(wrap_angle(est[2] - ref_poses[k, 2])),
            "iters": int(res.iterations),
            "error": float(res.error),
        }
        react = []
        for key, offset in res.reactivated_prior_offsets.items():
            lid = int(gtsam.Symbol(key).index())
            after = sm.calculateEstimateVector(key)
            before = map_before.get(key, after)
            r = ref_lm[lid]
            react.append(
                {
                    "lid": lid,
                    "offset": float(offset),
                    "err_before": float(np.hypot(*(before - r))),
                    "err_after": float(np.hypot(*(after - r))),
                }
            )
        row["react"] = react
        if folds:
            row.update(folds[0])
        moved = [
            np.hypot(*(sm.calculateEstimateVector(key) - x))
            for key, x in map_before.items()
            if key in set(sm.map_keys())
        ]
        row["map_moved_mean"] = float(np.mean(moved)) if moved else 0.0
        row["map_moved_max"] = float(np.max(moved)) if moved else 0.0
        if k % args.map_every == 0:
            mk = sm.map_keys()
            errs = [
                np.hypot(*(sm.calculateEstimateVector(key) - ref_lm[gtsam.Symbol(key).index()]))
                for key in mk
            ]
            row["map_rmse"] = float(np.sqrt(np.mean(np.square(errs)))) if errs else float("nan")
            row["map_n"] = len(errs)
            if mk:
                prior = sm.marginal_prior()
                anchor = getattr(prior, "anchor", None)
                if anchor is not None:
                    a = sm.calculateEstimateVector(anchor)[:2]
                    row["map_far"] = float(
                        max(np.hypot(*(sm.calculateEstimateVector(key) - a)) for key in mk)
                    )
        rows[name][k] = row
        return out

    fold_system = marginalization.fold_system

    def traced_fold(H, g, old, layout, x_hat, frame):  # type: ignore[no-untyped-def]
        if isinstance(old, InvariantPrior) and not folds:
            row = prior_residual(old, layout, x_hat)
            if old.keys and old.anchor is not None:
                _, x = old._in_layout(layout, x_hat)
                cols = old.columns
                dth = wrap_angle(x[cols.pose + 2] - old._flat[0][cols.pose + 2])
                mu = prior_minimizer(old.information, old.gradient, cols)
                row["u_max"] = float(np.abs(wrap_angle(dth - old.turn_headings)).max())
                row["mu_heading_max"] = float(np.abs(mu[cols.pose + 2]).max())
            folds.append(row)
        return fold_system(H, g, old, layout, x_hat, frame)

    if args.ablation == "plain":

        def plain(self: InvariantPrior, x: np.ndarray) -> np.ndarray:
            cols = self.columns
            return chart_difference(cols, x, self._flat[0], np.array(self.centre))

        InvariantPrior._delta_flat = plain  # type: ignore[method-assign]
    elif args.ablation == "about-minimizer":

        def mean_headings(self: InvariantPrior) -> np.ndarray:
            if not self.keys:
                return np.zeros(0)
            mu = prior_minimizer(self.information, self.gradient, self.columns)
            return mu[self.columns.pose + 2]

        InvariantPrior.turn_headings = functools.cached_property(mean_headings)  # type: ignore[assignment]
        InvariantPrior.turn_headings.__set_name__(InvariantPrior, "turn_headings")
    marginalization.fold_system = traced_fold  # type: ignore[assignment]
    runner._WindowRun.step = traced  # type: ignore[method-assign]
    t0 = time.perf_counter()
    run_estimators(stream, names, config, record_failures=False)
    wall = time.perf_counter() - t0
    n = len(stream)
    print(f"Victoria Park, first {n} steps of the half, map kept, wall {wall:.0f} s")
    err = {nm: np.array([rows[nm][k]["err"] for k in range(n)]) for nm in names}
    for nm in names:
        e = err[nm]
        print(
            f"  {nm:4s} newest-pose RMSE {np.sqrt(np.mean(e**2)):.3f} m, "
            f"steps with LM at the iteration cap "
            f"{sum(rows[nm][k]['iters'] >= config.iterations for k in range(n))}"
        )
    if len(names) == 2:
        a, b = names
        d = err[b] - err[a]
        for t in (0.1, 0.3, 1.0, 2.0):
            first = np.flatnonzero(d > t)
            print(f"  first step {b} - {a} error > {t} m: {int(first[0]) if first.size else None}")
    print("  step  " + "  ".join(f"{nm}: err head iters" for nm in names) + "  react")
    for k in range(args.from_step, n):
        any_react = any(rows[nm][k]["react"] for nm in names)
        if k % args.every and not any_react:
            continue
        parts = []
        for nm in names:
            r = rows[nm][k]
            parts.append(f"{r['err']:6.2f} {r['head']:+.4f} {r['iters']:2d}")
        re = []
        for nm in names:
            re.append(
                nm
                + ":"
                + ",".join(
                    f"l{x['lid']}(off {x['offset']:.2f} "
                    f"e {x['err_before']:.2f}->{x['err_after']:.2f})"
                    for x in rows[nm][k]["react"]
                )
            )
        extra = ""
        if "inv" in rows and "rho_max" in rows["inv"][k]:
            r = rows["inv"][k]
            extra = (
                f" inv-res rho {r['rho_max']:.2f} delta {r.get('delta_max', 0):.2f} "
                f"head {r['heading_max']:.3f}"
            )
        if "map_rmse" in rows[names[-1]][k]:
            extra += " map rmse " + " ".join(
                f"{nm} {rows[nm][k]['map_rmse']:.2f}/{rows[nm][k].get('map_n', 0)}" for nm in names
            )
        print(f"  {k:5d}  " + "   ".join(parts) + "  " + " ".join(re) + extra)
    if args.out:
        with open(args.out, "w") as fh:
            json.dump({"args": vars(args), "rows": {nm: rows[nm] for nm in names}}, fh)


if __name__ == "__main__":
    main()
