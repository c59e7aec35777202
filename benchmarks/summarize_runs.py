"""Summarize the per-run files ``OUT/runs/run_<i>.json`` of a (possibly interrupted) study.

``swf-gtsam simulate`` writes one ``run_<i>.json`` per finished run (the run's few numbers per
estimator, :func:`swf_gtsam.experiments.montecarlo.run_summary`). This prints, per estimator,
over the runs found: the mean of the runs' latest-pose NEES means, the median of the runs'
landmark NEES means, the mean latest-pose position error, and how many runs had a position error
above 15 m. For a finished study, ``results.json`` and ``table1.md`` are the full account.

Usage: ``python benchmarks/summarize_runs.py OUT [--markdown]``
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

DIVERGED_M = 15.0


def summarize(out_dir: Path) -> tuple[list[int], dict[str, dict[str, float]]]:
    """The seeds found and, per estimator, the four numbers of the module docstring."""
    runs = [json.loads(p.read_text()) for p in sorted((out_dir / "runs").glob("run_*.json"))]
    seeds = sorted(r["seed"] for r in runs)
    table: dict[str, dict[str, float]] = {}
    for name in runs[0]["estimators"] if runs else []:
        rows = [r["estimators"][name] for r in runs]

        def values(field: str, rows: list[dict] = rows) -> np.ndarray:
            return np.array([np.nan if r[field] is None else r[field] for r in rows], dtype=float)

        table[name] = {
            "pose_nees_mean": float(np.nanmean(values("pose_nees_mean"))),
            "landmark_nees_median_of_runs": float(np.nanmedian(values("landmark_nees_mean"))),
            "position_error_mean_m": float(np.nanmean(values("position_error_mean"))),
            "runs_above_15m": int(np.sum(values("position_error_max") > DIVERGED_M)),
        }
    return seeds, table


def main(argv: list[str]) -> int:
    """Print the summary of ``argv[0]`` as a markdown table."""
    seeds, table = summarize(Path(argv[0]))
    if not seeds:
        print("no run_<i>.json found")
        return 1
    print(f"{len(seeds)} runs, seeds {seeds[0]}..{seeds[-1]}\n")
    print(
        "| estimator | pose NEES (mean of runs) | landmark NEES (median of runs) "
        "| latest-pose position error, mean (m) | runs above 15 m |"
    )
    print("|---|---|---|---|---|")
    for name, row in table.items():
        print(
            f"| {name} | {row['pose_nees_mean']:.2f} | {row['landmark_nees_median_of_runs']:.2f} "
            f"| {row['position_error_mean_m']:.2f} | {row['runs_above_15m']} |"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
