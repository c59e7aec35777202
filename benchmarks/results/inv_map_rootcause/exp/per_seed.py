"""Per-seed inv with the map: main's recorded per-run files against the branch's."""
import glob, json, sys
import numpy as np
before = {}
for f in glob.glob('/work/main/benchmarks/results/inv_map_bias/map_runs/run_*.json'):
    d = json.load(open(f)); before[d['seed']] = d['estimators']['inv']
after = {}
for f in sys.argv[1:]:
    for g in glob.glob(f + '/runs/run_*.json'):
        d = json.load(open(g)); after[d['seed']] = d['estimators']['inv']
keys = ('pose_nees_mean', 'landmark_nees_mean', 'position_error_mean')
rows = []
for s in sorted(after):
    b, a = before[s], after[s]
    rows.append([b[k] for k in keys] + [a[k] for k in keys])
    print(f"seed {s}: " + " / ".join(f"{b[k]:.2f}" for k in keys) + "  ->  " + " / ".join(f"{a[k]:.2f}" for k in keys))
r = np.array(rows)
print(f"mean over {len(rows)} seeds: " + " / ".join(f"{x:.2f}" for x in r[:, :3].mean(0)) + "  ->  " + " / ".join(f"{x:.2f}" for x in r[:, 3:].mean(0)))
print("after pose NEES median over seeds %.2f" % np.median(r[:, 3]))
