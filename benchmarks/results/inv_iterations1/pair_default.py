"""inv with the map at ``--iterations 1`` against the recorded default, seed by seed (issue 19).

Usage: python pair_default.py CAPPED_RUNS DEFAULT_RUNS; each a directory of simulate's
``runs/run_*.json``, the capped one with ``batch`` and ``inv``, the default one with ``inv`` (the
batch MAP is not capped: the capped run's is the default's). Prints, over the seeds in both, the
means of inv's landmark and
latest-pose NEES both ways with the paired difference (capped - default) and its bootstrap 95%
CI (20000 resamples, rng seed 0), and the landmark NEES ratio to the batch MAP both ways.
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


def main(capped_dir: str, default_dir: str) -> None:
    capped, default = runs(capped_dir), runs(default_dir)
    seeds = sorted(set(capped) & set(default))
    print(f"{len(seeds)} seeds ({seeds[0]}-{seeds[-1]})")
    b = np.array([capped[s]["batch"]["landmark_nees_mean"] for s in seeds])
    for metric in ("landmark_nees_mean", "pose_nees_mean", "position_error_max"):
        c = np.array([capped[s]["inv"][metric] for s in seeds])
        d = np.array([default[s]["inv"][metric] for s in seeds])
        lo, hi = ci(c - d)
        print(f"inv {metric}: default {d.mean():.3f}, --iterations 1 {c.mean():.3f}; paired "
              f"difference {np.mean(c - d):+.3f} [{lo:+.3f}, {hi:+.3f}]")
        if metric == "landmark_nees_mean":
            print(f"  ratio to the batch MAP ({b.mean():.3f}): default {d.mean() / b.mean():.3f}, "
                  f"--iterations 1 {c.mean() / b.mean():.3f} (target <= 1.3)")
    bp = np.array([capped[s]["batch"]["pose_nees_mean"] for s in seeds])
    print(f"batch MAP pose NEES mean {bp.mean():.3f}")


if __name__ == "__main__":
    main(*sys.argv[1:3])
