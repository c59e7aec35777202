"""Mean per-run pose NEES of an estimator against the chi-square 95% band for N runs.

Usage: python pose_nees_band.py ESTIMATOR RUNS_DIR [RUNS_DIR ...] (simulate's ``runs/``
folders). The band for N runs of a consistent 3-dof estimate is chi2(3N) quantiles / N.
"""

import json
import sys
from pathlib import Path

import numpy as np
from scipy.stats import chi2


def main(argv: list[str]) -> None:
    name, folders = argv[0], argv[1:]
    parts = []
    for folder in folders:
        runs = [json.loads(f.read_text()) for f in sorted(Path(folder).glob("run_*.json"))]
        values = np.array([r["estimators"][name]["pose_nees_mean"] for r in runs])
        parts.append((folder, values, [r["seed"] for r in runs]))
    if len(parts) > 1:
        parts.append(("all", np.concatenate([p[1] for p in parts]), sum((p[2] for p in parts), [])))
    for label, values, seeds in parts:
        n = len(values)
        lo, hi = chi2.ppf([0.025, 0.975], 3 * n) / n
        print(f"{name} {label} (seeds {min(seeds)}-{max(seeds)}): {n} runs, pose NEES mean "
              f"{values.mean():.3f}, band [{lo:.2f}, {hi:.2f}]")


if __name__ == "__main__":
    main(sys.argv[1:])
