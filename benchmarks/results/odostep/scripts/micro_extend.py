"""Micro timing of extend_groups / the skip path's pieces inside one odometry-only step.

Usage: PYTHONPATH=.:benchmarks python micro_extend.py [which odometry step]
The update of that step runs with wrappers that time each piece on the live arguments
(``extend_groups`` re-run with its buffers' ``used`` counters reset: the same writes).
"""
import cProfile, dataclasses, pstats, sys, timeit
import numpy as np
from profile_update import load, odometry_only, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window import groups as groups_mod, solver
from swf_gtsam.window.smoother import SlidingWindowSmoother

which = int(sys.argv[1]) if len(sys.argv) > 1 else 800
config = WindowConfig(map_size=None)
inputs, _ = record_updates(load("victoria-park", 1800), "oc", config)
odo = np.flatnonzero(odometry_only(inputs))
k = odo[which]
cfg = dataclasses.replace(config.smoother_config("oc"), skip_solve_for_odometry=True)
s = SlidingWindowSmoother(config=cfg)
for a, kw in inputs[:k]:
    s.update(*a, **kw)

def t(name, fn, n=2000):
    v = min(timeit.repeat(fn, number=n, repeat=5)) / n
    print(f"{name:40s} {1e6*v:8.2f} us")

plain = solver.extend_groups
def wrapped(kept, new, layout):
    used = [(g.backing[0], g.backing[0].used) for g, _ in kept if g.backing is not None]
    def run():
        for b, u in used:
            b.used = u
        return plain(kept, new, layout)
    print("groups", [(g.cls.__name__, len(g.factors), int(r.sum())) for g, r in kept])
    t("extend_groups", run)
    pr = cProfile.Profile(); pr.enable()
    for _ in range(3000): run()
    pr.disable(); pstats.Stats(pr).sort_stats("tottime").print_stats(18)
    return run()
solver.extend_groups = wrapped
s.update(*inputs[k][0], **inputs[k][1])

# pieces on the kept groups of the step
from swf_gtsam.window.groups import FactorGroup, _group_from_arrays, _row_arrays
kept = s._kept
g0 = kept.rows[1][0]
lay = kept.layout
arrays = _row_arrays(g0)
t("FactorGroup via _group_from_arrays", lambda: _group_from_arrays(g0, g0.factors, g0.robust, arrays, lay))
t("layout.nodes(keys)", lambda: lay.nodes(g0.keys))
m = kept.rows[1][1]
t("mask.any", lambda: m.any())
t("flatnonzero", lambda: np.flatnonzero(m))
