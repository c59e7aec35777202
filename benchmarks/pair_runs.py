"""Paired comparison of two estimators recorded in two studies of the same seeds.

``swf-gtsam simulate`` writes one ``OUT/runs/run_<i>.json`` per run. When an estimator is
re-run alone on the same seeds (``--estimators inv``: the same streams), this pairs its runs
with another study's by seed and prints, for the per-run pose and landmark NEES means, the
paired bootstrap 95% interval of the mean difference ``a - b``
(:func:`swf_gtsam.metrics.bootstrap_mean_diff_ci`, as ``table1.md`` does within one study).

Usage: ``python benchmarks/pair_runs.py DIR_A NAME_A DIR_B NAME_B``
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from swf_gtsam.metrics import bootstrap_mean_diff_ci

FIELDS = ("pose_nees_mean", "landmark_nees_mean", "position_error_mean")


def per_seed(out_dir: Path, name: str) -> dict[int, dict[str, float]]:
    """Seed -> the estimator's per-run numbers, from ``out_dir/runs/run_*.json``."""
    out = {}
    for path in sorted((out_dir / "runs").glob("run_*.json")):
        run = json.loads(path.read_text())
        if name in run["estimators"]:
            out[int(run["seed"])] = run["estimators"][name]
    return out


def paired(dir_a: Path, name_a: str, dir_b: Path, name_b: str) -> dict[str, dict[str, float]]:
    """Per field: the number of seeds in both, the mean difference and its 95% interval."""
    a, b = per_seed(dir_a, name_a), per_seed(dir_b, name_b)
    seeds = sorted(set(a) & set(b))
    table = {}
    for field in FIELDS:
        xa = np.array([a[s][field] for s in seeds], dtype=float)
        xb = np.array([b[s][field] for s in seeds], dtype=float)
        ci = bootstrap_mean_diff_ci(xa, xb)  # drops pairs with a NaN on either side
        table[field] = {"runs": ci.n_pairs, "mean_diff": ci.mean_diff, "lo": ci.lo, "hi": ci.hi}
    return table


def main(argv: list[str]) -> int:
    """Print the paired table of ``DIR_A NAME_A DIR_B NAME_B``."""
    if len(argv) != 4:
        print(__doc__.strip().splitlines()[-1])
        return 2
    dir_a, name_a, dir_b, name_b = Path(argv[0]), argv[1], Path(argv[2]), argv[3]
    table = paired(dir_a, name_a, dir_b, name_b)
    print(f"| {name_a} - {name_b} | runs | mean | 95% CI |")
    print("|---|---|---|---|")
    for field, row in table.items():
        print(
            f"| {field} | {row['runs']} | {row['mean_diff']:.4g} "
            f"| [{row['lo']:.4g}, {row['hi']:.4g}] |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
