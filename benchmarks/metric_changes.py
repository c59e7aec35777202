"""How far two ``simulate`` studies' accuracy numbers are apart, largest relative change first.

Usage: ``python benchmarks/metric_changes.py BEFORE_DIR AFTER_DIR [--top N]``.

Reads ``results.json`` (per estimator: landmark RMSE / NEES, pose position and heading RMSE,
pose NEES, their medians, diverged runs) and ``runs/run_*.json`` (per run and estimator: mean
pose NEES, mean and largest position error, landmark NEES). Prints every scalar accuracy
field that differs, with its absolute and relative change, the study-level table first, then
the largest per-run changes. Timing fields (``wall_time_s``, ``step_*``) are left out.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

#: study-level accuracy fields per estimator
STUDY_FIELDS = (
    "landmark_rmse",
    "landmark_nees",
    "landmark_nees_median",
    "pose_position_rmse",
    "pose_position_rmse_median",
    "pose_heading_rmse",
    "pose_nees",
    "pose_nees_median",
    "diverged_runs",
    "failed_runs",
    "landmark_tracks",
)
#: per-run accuracy fields per estimator
RUN_FIELDS = ("pose_nees_mean", "position_error_mean", "position_error_max", "landmark_nees_mean")


def _row(where: str, a: float, b: float) -> tuple[float, str]:
    rel = abs(b - a) / max(abs(a), 1e-300)
    return rel, f"| {where} | {a:.10g} | {b:.10g} | {b - a:+.3g} | {rel:.3g} |"


def changes(before: Path, after: Path) -> tuple[list[tuple[float, str]], list[tuple[float, str]]]:
    """(study rows, run rows): ``(relative change, markdown row)`` of every differing field."""
    a = json.loads((before / "results.json").read_text())["estimators"]
    b = json.loads((after / "results.json").read_text())["estimators"]
    study = []
    for est in sorted(set(a) & set(b)):
        for f in STUDY_FIELDS:
            if f in a[est] and f in b[est] and a[est][f] != b[est][f]:
                study.append(_row(f"{est} {f}", float(a[est][f]), float(b[est][f])))
    runs = []
    for path in sorted((before / "runs").glob("run_*.json")):
        other = after / "runs" / path.name
        if not other.exists():
            continue
        ra: Any = json.loads(path.read_text())["estimators"]
        rb: Any = json.loads(other.read_text())["estimators"]
        for est in sorted(set(ra) & set(rb)):
            for f in RUN_FIELDS:
                if f in ra[est] and f in rb[est] and ra[est][f] != rb[est][f]:
                    runs.append(
                        _row(f"{path.stem} {est} {f}", float(ra[est][f]), float(rb[est][f]))
                    )
    return sorted(study, key=lambda r: -r[0]), sorted(runs, key=lambda r: -r[0])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    parser.add_argument("--top", type=int, default=15)
    args = parser.parse_args(argv)
    study, runs = changes(args.before, args.after)
    head = "| field | before | after | change | relative |\n|---|---|---|---|---|"
    print(f"Study level: {len(study)} fields differ\n\n{head}")
    for _, row in study:
        print(row)
    print(f"\nPer run: {len(runs)} fields differ; the {min(args.top, len(runs))} largest\n\n{head}")
    for _, row in runs[: args.top]:
        print(row)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
