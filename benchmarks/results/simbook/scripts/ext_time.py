import sys, time
sys.path.insert(0, "/work/studies/s19/simbook/scripts")
import numpy as np
from capture import capture, restore
from swf_gtsam.window import groups as G
calls, _, _ = capture()
best = np.full(len(calls), np.inf)
for r in range(9):
    for i, c in enumerate(calls):
        restore(c[3]); t0 = time.perf_counter(); G.extend_groups(c[0], c[1], c[2]); t = time.perf_counter() - t0
        best[i] = min(best[i], t)
print("extend_groups median us", 1e6 * np.median(best[50:]), "mean", 1e6 * best[50:].mean())
