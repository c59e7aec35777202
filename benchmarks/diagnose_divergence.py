"""Trace one simulated run: the latest pose's error beside dead reckoning's.

    python benchmarks/diagnose_divergence.py --seed 0 --policy oc [--solver gn|lm] [--iterations 10]

Prints, every 50 steps, the window's position and heading error beside dead reckoning's and the
window's 1-sigma position uncertainty, then the worst error of both.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from swf_gtsam.experiments.runner import WindowConfig, run_smoother
from swf_gtsam.geometry import apply_odometry, wrap_angle
from swf_gtsam.simulation import SimulationConfig, simulate


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--policy", default="oc", choices=["std", "pl", "oc"])
    parser.add_argument("--solver", default=WindowConfig.solver, choices=["gn", "lm"])
    parser.add_argument("--iterations", type=int, default=10)
    parser.add_argument("--steps", type=int, default=1000)
    args = parser.parse_args()
    stream = simulate(SimulationConfig(seed=args.seed, n_steps=args.steps))
    true = stream.true_poses()
    config = WindowConfig(iterations=args.iterations, solver=args.solver)
    start = time.perf_counter()
    record = run_smoother(stream, args.policy, config)
    wall = time.perf_counter() - start
    dead = [np.asarray(stream.initial_pose, dtype=float)]
    for step in stream.steps[1:]:
        assert step.odometry is not None
        dead.append(apply_odometry(dead[-1], step.odometry.u))
    dr = np.array(dead)
    err = np.linalg.norm(record.pose_estimates[:, :2] - true[:, :2], axis=1)
    dr_err = np.linalg.norm(dr[:, :2] - true[:, :2], axis=1)
    print("step  window_err  heading_err | dead_reckoning_err  heading_err | window_1sigma")
    for k in range(0, len(stream), 50):
        sigma = np.sqrt(np.trace(record.pose_covariances[k][:2, :2]))
        print(
            f"{k:4d}  {err[k]:8.2f} m  {wrap_angle(record.pose_estimates[k, 2] - true[k, 2]):+.3f} "
            f"| {dr_err[k]:8.2f} m  {wrap_angle(dr[k, 2] - true[k, 2]):+.3f} | {sigma:.2f} m"
        )
    print(
        f"worst window error {err.max():.2f} m at step {int(err.argmax())}; "
        f"dead reckoning worst {dr_err.max():.2f} m; wall {wall:.1f} s"
    )


if __name__ == "__main__":
    main()
