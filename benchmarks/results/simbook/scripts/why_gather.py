"""Why the bearing group gathers on the sim: which dropped rows are not a prefix."""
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
orig = solver.extend_groups
stats = collections.Counter()
def ext(kept, new, layout):
    for g, m in kept:
        if g.cls.__name__ != "BearingFactor":
            continue
        count, tail = groups.mask_tail(m)
        if tail >= 0:
            stats["tail"] += 1; continue
        drop = np.flatnonzero(~m)
        first_kept = np.flatnonzero(m)[0]
        late = drop[drop > first_kept]  # dropped rows after a kept one: why not a prefix
        poses = {g.factors[i].keys[0] for i in drop}
        lms = {g.factors[i].keys[1] for i in late}
        # a late row whose landmark has no kept row: the landmark left
        kept_lms = {g.factors[i].keys[1] for i in np.flatnonzero(m)}
        stats["gather"] += 1
        stats["late rows of a landmark that left"] += sum(g.factors[i].keys[1] not in kept_lms for i in late)
        stats["late rows of the leaving pose(s), landmark stays"] += sum(g.factors[i].keys[1] in kept_lms for i in late)
    return orig(kept, new, layout)
solver.extend_groups = ext
sm = SlidingWindowSmoother(config=cfg.smoother_config("oc"))
for a, kw in inputs:
    sm.update(*a, **kw)
print(dict(stats))
