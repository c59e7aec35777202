"""Bootstrap CI of mean(inv landmark NEES) / mean(batch landmark NEES) over the 50 runs.

Per-run means parsed from decompose_landmark_nees.py's per-seed lines ("seed S: inv / fit / batch").
"""
import re, sys
import numpy as np

files = sys.argv[1:]
inv, batch = {}, {}
for f in files:
    for line in open(f):
        m = re.match(r"\s+seed (\d+):\s+([\d.]+) /\s+([\d.]+) /\s+([\d.]+);", line)
        if m:
            s = int(m.group(1)); inv[s] = float(m.group(2)); batch[s] = float(m.group(4))
seeds = sorted(inv)
a = np.array([inv[s] for s in seeds]); b = np.array([batch[s] for s in seeds])
print(f"runs {len(seeds)} (seeds {seeds[0]}-{seeds[-1]}): inv {a.mean():.3f}, batch {b.mean():.3f}, ratio {a.mean()/b.mean():.3f}")
rng = np.random.default_rng(0)
idx = rng.integers(0, len(seeds), size=(20000, len(seeds)))
r = a[idx].mean(1) / b[idx].mean(1)
lo, hi = np.percentile(r, [2.5, 97.5])
print(f"paired bootstrap (20000 resamples of runs, rng seed 0): ratio 95% CI [{lo:.3f}, {hi:.3f}]; P(ratio <= 1.3) = {(r <= 1.3).mean():.3f}")
d = a - 1.3 * b
print(f"inv - 1.3 batch per run: mean {d.mean():.3f}, t-interval 95% [{d.mean()-1.96*d.std(ddof=1)/np.sqrt(len(d)):.3f}, {d.mean()+1.96*d.std(ddof=1)/np.sqrt(len(d)):.3f}]")
print("per-run (seed inv batch):", " ".join(f"{s}:{inv[s]:.2f}/{batch[s]:.2f}" for s in seeds))
