"""inv (or another window) with an option against a default, seed by seed (issue 19).

Usage: python pair_runs.py OPTION_RUNS DEFAULT_RUNS [ESTIMATOR]; each a directory of simulate's
``runs/run_*.json`` (the option's with ``batch`` beside the estimator, default ``inv``). Prints,
over the seeds in both, the estimator's landmark and latest-pose NEES, mean and worst position
error both ways with the paired difference (option - default) and its bootstrap 95% CI (20000
resamples, rng seed 0), the landmark NEES ratio to the batch MAP both ways, and the runs above
15 m. (``inv_iterations1/pair_default.py`` with the estimator as an argument.)
"""

import json
import sys
from pathlib import Path

import numpy as np


def runs(folder: str) -> dict[int, dict]:
    return {
        (r := json.loads(f.read_text()))["seed"]: r["estimators"]
        for f in sorted(Path(folder).glob("run_*.json"))
    }


def ci(d: np.ndarray) -> tuple[float, float]:
    idx = np.random.default_rng(0).integers(0, len(d), size=(20000, len(d)))
    lo, hi = np.percentile(d[idx].mean(1), [2.5, 97.5])
    return float(lo), float(hi)


def main(option_dir: str, default_dir: str, name: str = "inv") -> None:
    option, default = runs(option_dir), runs(default_dir)
    seeds = sorted(set(option) & set(default))
    print(f"{name}, {len(seeds)} seeds ({seeds[0]}-{seeds[-1]})")
    b = np.array([option[s]["batch"]["landmark_nees_mean"] for s in seeds])
    for metric in (
        "landmark_nees_mean",
        "pose_nees_mean",
        "position_error_mean",
        "position_error_max",
    ):
        c = np.array([option[s][name][metric] for s in seeds])
        d = np.array([default[s][name][metric] for s in seeds])
        lo, hi = ci(c - d)
        print(
            f"{metric}: default {d.mean():.3f}, option {c.mean():.3f}; paired "
            f"difference {np.mean(c - d):+.3f} [{lo:+.3f}, {hi:+.3f}]"
        )
        if metric == "landmark_nees_mean":
            print(
                f"  ratio to the batch MAP ({b.mean():.3f}): default {d.mean() / b.mean():.3f}, "
                f"option {c.mean() / b.mean():.3f}"
            )
        if metric == "position_error_max":
            print(f"  runs above 15 m: default {int((d > 15).sum())}, option {int((c > 15).sum())}")
    bp = np.array([option[s]["batch"]["pose_nees_mean"] for s in seeds])
    print(f"batch MAP pose NEES mean {bp.mean():.3f}")


if __name__ == "__main__":
    main(*sys.argv[1:4])
