"""Per-step CPU of OC on VP half (map all), with the step's linear solves and observations."""
import sys, time
import numpy as np
sys.path.insert(0, "benchmarks")
import bench_isam2 as bench
import bench_lockstep as lock
from swf_gtsam.window import solver

stream = bench.load_stream("victoria-park", None)
rec = lock.record_ours(stream, "oc", bench.bench_config(None))
n = len(rec.steps)
count = [0]
plain = solver.solve_step
def counted(*a, **k):
    count[0] += 1
    return plain(*a, **k)
solver.solve_step = counted
best = np.full(n, np.inf); solves = np.zeros(n, int); maps = np.zeros(n, int)
for r in range(2):
    sm = rec.fresh()
    for i, step in enumerate(rec.steps):
        count[0] = 0
        c0 = time.process_time_ns()
        step(sm)
        best[i] = min(best[i], time.process_time_ns() - c0)
        solves[i] = count[0]; maps[i] = len(sm.state.map_keys)
obs = np.array([len(s.observations) for s in stream.steps])
k = n // 10
for name, sl in (("first", slice(0, k)), ("last", slice(n - k, n))):
    print(name, "median ms %.3f" % (np.median(best[sl]) / 1e6), "solves mean %.2f" % solves[sl].mean(),
          "obs mean %.2f" % obs[sl].mean(), "map D %d-%d" % (maps[sl].min(), maps[sl].max()),
          "window states %d" % len(sm.state.estimate))
    for s in (1, 2, 3, 4):
        m = (solves[sl] == s) & (obs[sl] == 0)
        if m.sum():
            print("   odometry-only, %d solves: n=%d median %.3f ms" % (s, m.sum(), np.median(best[sl][m]) / 1e6))
np.savez("/work/studies/s13/stepcost/split.npz", best=best, solves=solves, maps=maps, obs=obs)
