"""inv with an option against a default, seed by seed, without the batch MAP (issue 19).

Usage: python pair_inv_only.py OPTION_RUNS DEFAULT_RUNS; each a directory of simulate's
``runs/run_*.json`` with ``inv``. Prints, over the seeds in both, inv's landmark and latest-pose
NEES, mean and worst position error both ways with the paired difference (option - default) and
its bootstrap 95% CI (20000 resamples, rng seed 0), and the runs above 15 m.
"""

import sys

import numpy as np
from pair_runs import ci, runs


def main(option_dir: str, default_dir: str) -> None:
    option, default = runs(option_dir), runs(default_dir)
    seeds = sorted(set(option) & set(default))
    print(f"inv, {len(seeds)} seeds ({seeds[0]}-{seeds[-1]})")
    for metric in ("landmark_nees_mean", "pose_nees_mean", "position_error_mean",
                   "position_error_max"):  # fmt: skip
        c = np.array([option[s]["inv"][metric] for s in seeds])
        d = np.array([default[s]["inv"][metric] for s in seeds])
        lo, hi = ci(c - d)
        print(
            f"{metric}: default {d.mean():.3f}, option {c.mean():.3f}; paired "
            f"difference {np.mean(c - d):+.3f} [{lo:+.3f}, {hi:+.3f}]"
        )
    print(f"runs above 15 m: default {int((d > 15).sum())}, option {int((c > 15).sum())}")


if __name__ == "__main__":
    main(*sys.argv[1:3])
