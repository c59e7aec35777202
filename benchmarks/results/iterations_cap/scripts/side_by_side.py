"""Side-by-side Table I numbers of simulate studies and paired CIs against the first.

Usage: PYTHONPATH=. python benchmarks/results/iterations_cap/scripts/side_by_side.py LABEL=DIR [LABEL=DIR ...]
Per estimator: pose NEES mean (median), landmark NEES mean, pose position RMSE, landmark RMSE,
diverged runs; then per window estimator the paired bootstrap 95% CI (pair_runs.paired) of
each study minus the first, per-run pose NEES mean, landmark NEES mean, mean position error.
"""
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[3]))  # benchmarks/
from pair_runs import paired  # noqa: E402

studies = [(a.split("=", 1)[0], Path(a.split("=", 1)[1])) for a in sys.argv[1:]]
res = {lab: json.loads((d / "results.json").read_text()) for lab, d in studies}
ests = list(res[studies[0][0]]["estimators"])
print("| estimator | study | pose NEES mean (median) | landmark NEES mean | pose position RMSE (m) | landmark RMSE (m) | diverged runs | failed | step median (ms) |")
print("|---|---|---|---|---|---|---|---|---|")
for e in ests:
    for lab, _ in studies:
        r = res[lab]["estimators"].get(e)
        if r is None:
            continue
        step = r.get("step_median_s")
        step = f"{1e3 * step:.3f}" if step is not None else "-"
        print(f"| {e} | {lab} | {r['pose_nees']:.4f} ({r['pose_nees_median']:.4f}) | {r['landmark_nees']:.4f} "
              f"| {r['pose_position_rmse']:.4f} | {r['landmark_rmse']:.4f} | {r['diverged_runs']} | {r['failed_runs']} | {step} |")
print()
base_lab, base_dir = studies[0]
print(f"Paired per run (study - {base_lab}), mean difference [95% CI]:")
print()
print("| estimator | study | runs | pose NEES | landmark NEES | mean position error (m) |")
print("|---|---|---|---|---|---|")
for e in ests:
    if e == "batch":
        continue
    for lab, d in studies[1:]:
        t = paired(d, e, base_dir, e)
        cells = [f"{t[f]['mean_diff']:+.4g} [{t[f]['lo']:+.4g}, {t[f]['hi']:+.4g}]"
                 for f in ("pose_nees_mean", "landmark_nees_mean", "position_error_mean")]
        print(f"| {e} | {lab} | {t['pose_nees_mean']['runs']} | " + " | ".join(cells) + " |")
