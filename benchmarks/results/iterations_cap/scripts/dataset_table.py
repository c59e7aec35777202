"""Side-by-side dataset results (newest-pose errors against the reference, landmark RMSE, NEES).

Usage: python dataset_table.py LABEL=DIR [LABEL=DIR ...]
"""
import json
import sys
from pathlib import Path

studies = [(a.split("=", 1)[0], Path(a.split("=", 1)[1])) for a in sys.argv[1:]]
res = {lab: json.loads((d / "results.json").read_text()) for lab, d in studies}
cols = [("pose_position_rmse", "newest-pose RMSE (m)"), ("position_error_mean", "mean error (m)"),
        ("position_error_max", "max error (m)"), ("position_error_final", "final error (m)"),
        ("landmark_rmse", "landmark RMSE (m)"), ("pose_nees", "pose NEES"),
        ("landmark_nees", "landmark NEES"), ("diverged_runs", "above 15 m")]
first = res[studies[0][0]]["estimators"]
cols = [(k, t) for k, t in cols if any(k in v for v in first.values())]
print("| policy | run | " + " | ".join(t for _, t in cols) + " |")
print("|---|---|" + "---|" * len(cols))
for e in first:
    if first[e].get("is_reference"):
        continue
    for lab, _ in studies:
        r = res[lab]["estimators"][e]
        cells = []
        for k, _ in cols:
            v = r.get(k)
            cells.append("-" if v is None else (str(v) if isinstance(v, int) else f"{v:.4f}"))
        print(f"| {e} | {lab} | " + " | ".join(cells) + " |")
