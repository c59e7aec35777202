"""How often the window's per-step solve stops at its iteration cap, Gauss-Newton against LM.

    python benchmarks/solver_convergence.py --seeds 10 [--steps 1000] [--policies std,pl,oc]

For every seed (the paper's simulated scenario, seed ``0 .. seeds-1``), solver (``gn``, ``lm``)
and policy, the runner's default window (:class:`~swf_gtsam.experiments.runner.WindowConfig`,
at most 10 iterations per step) is run and every ``update``'s iteration count is recorded.
Printed per solver and policy, over all seeds: mean iterations per step, the share of steps that
used all 10 (a solve that had not met its relative-error tolerance when it was stopped; a step
that converged in exactly 10 also counts, so this is an upper bound), the share of those in the
last 20% of the run, the worst latest-pose position error (median over seeds) and the seeds
whose worst error passed 15 m (``diverged``, as in the Monte Carlo study). Deterministic: the
same arguments print the same numbers (apart from the wall time).
"""

from __future__ import annotations

import argparse
import time
from typing import Any

import numpy as np
from bench_isam2 import run_ours  # this folder's benchmark: iterations counted per update

from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.simulation import SimulationConfig, simulate

DIVERGED_M = 15.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=10)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--policies", default="std,pl,oc")
    args = parser.parse_args(argv)
    policies = args.policies.split(",")
    rows: dict[tuple[str, str], dict[str, list[Any]]] = {}
    start = time.perf_counter()
    for seed in range(args.seeds):
        stream = simulate(SimulationConfig(seed=seed, n_steps=args.steps))
        truth = stream.true_poses()
        for solver in ("gn", "lm"):
            config = WindowConfig(solver=solver)
            for policy in policies:
                out = run_ours(stream, policy, config)
                its, est = out["iterations"].astype(int), out["latest"]
                err = np.linalg.norm(est[:, :2] - truth[:, :2], axis=1)
                capped = its >= config.iterations
                late = np.arange(len(its)) >= 0.8 * len(its)
                row = rows.setdefault(
                    (solver, policy),
                    {"its": [], "cap": [], "late": [], "worst": [], "diverged": []},
                )
                row["its"].append(its.mean())
                row["cap"].append(capped.mean())
                row["late"].append(capped[late].sum() / max(capped.sum(), 1))
                row["worst"].append(err.max())
                if err.max() > DIVERGED_M:
                    row["diverged"].append(seed)
        print(f"seed {seed} done ({time.perf_counter() - start:.0f} s)", flush=True)
    print()
    print(f"{args.seeds} seeds x {args.steps} steps, at most 10 iterations per step")
    print(
        "| solver | policy | iterations/step | steps at the cap | of those in the last 20% "
        "| worst error, median (m) | diverged seeds |"
    )
    print("|---|---|---|---|---|---|---|")
    for (solver, policy), row in rows.items():
        print(
            f"| {solver} | {policy} | {np.mean(row['its']):.2f} | {100 * np.mean(row['cap']):.1f}% "
            f"| {100 * np.mean(row['late']):.0f}% | {np.median(row['worst']):.1f} "
            f"| {len(row['diverged'])} {row['diverged']} |"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
