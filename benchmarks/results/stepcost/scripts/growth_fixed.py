"""cProfile cumulative per step over odometry-only single-solve steps, first vs last 10%."""
import sys, cProfile, pstats
from pathlib import Path
sys.path.insert(0, "benchmarks")
import numpy as np
import bench_isam2 as bench
import bench_lockstep as lock
d = np.load("/work/studies/s13/stepcost/split.npz")
mask = (d["obs"] == 0) & (d["solves"] == 1)
stream = bench.load_stream("victoria-park", None)
rec = lock.record_ours(stream, "oc", bench.bench_config(None))
n = len(rec.steps); k = n // 10
sm = rec.fresh()
for s in rec.steps: s(sm)
sm = rec.fresh()
profs = {"first": cProfile.Profile(), "last": cProfile.Profile()}
cnt = {"first": 0, "last": 0}
for i, s in enumerate(rec.steps):
    part = "first" if i < k else "last" if i >= n - k else None
    if part and mask[i]:
        cnt[part] += 1
        profs[part].enable(); s(sm); profs[part].disable()
    else:
        s(sm)
def table(p, c):
    out = {}
    for (f, l, nm), (cc, nc, tt, ct, _) in pstats.Stats(p).stats.items():
        out[f"{Path(f).name}:{l}({nm})"] = (tt / c, ct / c, nc / c)
    return out
a, b = table(profs["first"], cnt["first"]), table(profs["last"], cnt["last"])
print("steps", cnt)
rows = sorted(((b.get(x, (0, 0, 0))[0] - a.get(x, (0, 0, 0))[0], x) for x in a.keys() | b.keys()), reverse=True)
print("by own time growth: grow_us first_own last_own last_cum calls")
for g, x in rows[:40]:
    A, B = a.get(x, (0, 0, 0)), b.get(x, (0, 0, 0))
    print(f"{1e6*g:8.2f} {1e6*A[0]:8.2f} {1e6*B[0]:8.2f} {1e6*B[1]:8.2f} {B[2]:6.2f} {x}")
rows = sorted(((b.get(x, (0, 0, 0))[1] - a.get(x, (0, 0, 0))[1], x) for x in a.keys() | b.keys()), reverse=True)
print("by cumulative growth")
for g, x in rows[:45]:
    A, B = a.get(x, (0, 0, 0)), b.get(x, (0, 0, 0))
    print(f"{1e6*g:8.2f} {1e6*A[1]:8.2f} {1e6*B[1]:8.2f} {B[2]:6.2f} {x}")
