"""The prior's heading tension in ``inv``'s folds: simulation against Victoria Park (issue 19).

    PYTHONPATH=. python benchmarks/inv_heading_tension.py --data sim|vp [--seed 0]
        [--steps 1000] [--turn expansion|minimizer]

Runs ``inv`` alone with the map kept (the simulation's map study or the dataset command's
Victoria Park window) and, at every fold, measures on the old prior at the fold's estimate:

- ``mu_theta``: the largest heading of the prior's minimizer ``mu = -A^-1 b``
  (:func:`~swf_gtsam.window.invariant.prior_minimizer`): how far the prior alone would turn
  the estimate (its heading tension);
- the residual's turn about the minimizer against the turn by the heading moved since the
  expansion point: ``|A (eps_min - eps_exp)|`` with ``eps_min`` turned by ``dtheta -
  mu_theta`` and ``eps_exp`` by ``dtheta`` (:func:`~swf_gtsam.window.invariant.about_mean`),
  the change of the prior's gradient between the two;
- the largest landmark lever ``|p_L - c|`` (the distance of a prior landmark from the centre).

``--turn`` picks the code's turn (``expansion``: as it is; ``minimizer``: issue 19's first fix).
Prints medians, 90% / 99% quantiles and maxima.
"""

from __future__ import annotations

import argparse
import dataclasses
import functools
from typing import Any

import numpy as np

from swf_gtsam.experiments.real_data import default_window, load_dataset
from swf_gtsam.experiments.runner import WindowConfig, run_estimators
from swf_gtsam.geometry import wrap_angle
from swf_gtsam.simulation import SimulationConfig, simulate
from swf_gtsam.window import marginalization
from swf_gtsam.window.invariant import (
    InvariantPrior,
    about_mean,
    chart_difference,
    prior_minimizer,
)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", choices=["sim", "vp"], default="sim")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--turn", choices=["expansion", "minimizer"], default="expansion")
    args = parser.parse_args()
    if args.data == "sim":
        stream = simulate(SimulationConfig(seed=args.seed, n_steps=args.steps))
        config = WindowConfig(map_size=None)
    else:
        stream = load_dataset("victoria-park", half=True, max_steps=args.steps)
        config = dataclasses.replace(default_window("victoria-park"), map_size=None)
    if args.turn == "minimizer":

        def mean_headings(self: InvariantPrior) -> np.ndarray:
            if not self.keys:
                return np.zeros(0)
            return prior_minimizer(self.information, self.gradient, self.columns)[
                self.columns.pose + 2
            ]

        prop = functools.cached_property(mean_headings)
        prop.__set_name__(InvariantPrior, "turn_headings")
        InvariantPrior.turn_headings = prop  # type: ignore[assignment]
    rows: list[dict[str, float]] = []
    fold_system = marginalization.fold_system

    def traced(H, g, old, layout, x_hat, frame):  # type: ignore[no-untyped-def]
        if isinstance(old, InvariantPrior) and old.keys and old.anchor is not None:
            _, x = old._in_layout(layout, x_hat)
            cols, c = old.columns, np.array(old.centre)
            mu = prior_minimizer(old.information, old.gradient, cols)
            eps = chart_difference(cols, x, old._flat[0], c)
            t_min = about_mean(cols, eps, mu[cols.pose + 2])
            t_exp = about_mean(cols, eps, np.zeros(cols.pose.size))
            lever = 0.0
            if cols.point.size:
                pts = x[cols.point[:, None] + np.arange(2)] - c
                lever = float(np.hypot(pts[:, 0], pts[:, 1]).max())
            rows.append(
                {
                    "mu_theta": float(np.abs(wrap_angle(mu[cols.pose + 2])).max()),
                    "turn_difference": float(np.linalg.norm(old.information @ (t_min - t_exp))),
                    "lever": lever,
                }
            )
        return fold_system(H, g, old, layout, x_hat, frame)

    marginalization.fold_system = traced  # type: ignore[assignment]
    records: Any = run_estimators(stream, ["inv"], config, record_failures=False)
    err = records["inv"].pose_estimates
    print(
        f"{args.data} seed {args.seed if args.data == 'sim' else '-'}, {len(stream)} steps, map "
        f"kept, turn {args.turn}: {len(rows)} folds (final pose {np.round(err[-1], 2).tolist()})"
    )
    for field in ("mu_theta", "turn_difference", "lever"):
        v = np.array([r[field] for r in rows])
        q = np.quantile(v, [0.5, 0.9, 0.99])
        print(f"  {field:16s} median {q[0]:.3g}  p90 {q[1]:.3g}  p99 {q[2]:.3g}  max {v.max():.3g}")


if __name__ == "__main__":
    main()
