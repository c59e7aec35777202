"""extend_groups of main and of the branch on the same inputs, interleaved per step (CPU time)."""
import sys, time, importlib.util
import numpy as np
sys.path.insert(0, "benchmarks")
from profile_update import load, odometry_only, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window import solver, groups as branch_groups
from swf_gtsam.window.smoother import SlidingWindowSmoother
spec = importlib.util.spec_from_file_location("main_groups", "/work/main/swf_gtsam/window/groups.py")
main_groups = importlib.util.module_from_spec(spec); sys.modules["main_groups"] = main_groups; spec.loader.exec_module(main_groups)
main_groups.FactorGroup = branch_groups.FactorGroup
stream = load("victoria-park", None)
cfg = WindowConfig(map_size=None)
inputs, _ = record_updates(stream, "oc", cfg)
odo = odometry_only(inputs)
t_main, t_branch = [], []
plain = solver.extend_groups
clock = time.thread_time
def both(kept, new, layout):
    t0 = clock(); main_groups.extend_groups(kept, new, layout); t1 = clock()
    out = plain(kept, new, layout); t2 = clock()
    t_main.append(t1 - t0); t_branch.append(t2 - t1)
    return out
solver.extend_groups = both
for rep in range(3):
    t_main.clear(); t_branch.clear()
    sm = SlidingWindowSmoother(config=cfg.smoother_config("oc"))
    for a, kw in inputs: sm.update(*a, **kw)
    if rep == 0: bm, bb = np.array(t_main), np.array(t_branch)
    else: bm, bb = np.minimum(bm, t_main), np.minimum(bb, t_branch)
print(f"extend_groups per call, median of per-call smallest of 3 (ms): main {1e3*np.median(bm):.4f}, branch {1e3*np.median(bb):.4f}, ratio {np.median(bb)/np.median(bm):.3f}; calls {bm.size}")
q = bm.size // 10
print(f"first 10%: main {1e3*np.median(bm[:q]):.4f} branch {1e3*np.median(bb[:q]):.4f}; last 10%: main {1e3*np.median(bm[-q:]):.4f} branch {1e3*np.median(bb[-q:]):.4f}")
