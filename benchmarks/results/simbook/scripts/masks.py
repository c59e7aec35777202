import sys, collections
sys.path.insert(0, "benchmarks")
import numpy as np
from profile_update import load, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
from swf_gtsam.window import groups, solver
stream = load("sim", 400)
cfg = WindowConfig()
inputs, asked = record_updates(stream, "oc", cfg)
orig = groups.extend_groups
log = []
def ext(kept, new, layout):
    for g, m in kept:
        c, t = groups.mask_tail(m)
        drop = np.flatnonzero(~m)
        log.append((g.cls.__name__, len(m), c, t, drop.tolist()[:8], g.backing is not None and g.backing[2] == g.backing[0].used))
    return orig(kept, new, layout)
solver.extend_groups = ext
sm = SlidingWindowSmoother(config=cfg.smoother_config("oc"))
for a, kw in inputs:
    sm.update(*a, **kw)
for r in log[300:330]: print(r)
print(collections.Counter((r[0], r[3] >= 0) for r in log))
