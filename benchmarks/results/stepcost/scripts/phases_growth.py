"""Phase timers (profile_update.PhaseTimers) of VP half OC map all, odometry-only single-solve steps,
first 10% vs last 10%; per step the smallest of 3 replays. Run from a checkout: PYTHONPATH=.:benchmarks."""
import sys, time
import numpy as np
import profile_update
profile_update.TIMED = profile_update.TIMED + (
    ("      fold_map", "swf_gtsam.window.map_conditional", "", "fold_map"),
    ("      fold (marginalization)", "swf_gtsam.window.marginalization", "", "fold"),
    ("      carries_map", "swf_gtsam.window.marginalization", "", "carries_map"),
    ("      split_leaving", "swf_gtsam.window.marginalization", "", "split_leaving"),
)
from profile_update import TIMED, PhaseTimers, load, odometry_only, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
from swf_gtsam.window import solver

stream = load("victoria-park", None)
config = WindowConfig(map_size=None)
inputs, _ = record_updates(stream, "oc", config)
n = len(inputs)
odo = odometry_only(inputs)
sc = config.smoother_config("oc")
best = {label: np.full(n, np.inf) for label, *_ in TIMED}
solves = np.zeros(n, int)
for r in range(3):
    with PhaseTimers(n) as timers:
        sm = SlidingWindowSmoother(config=sc)
        for i, (a, kw) in enumerate(inputs):
            timers.step = i
            res = sm.update(*a, **kw)
            solves[i] = res.intermediate_steps
    for label in best:
        best[label] = np.minimum(best[label], timers.total[label])
k = n // 10
mask = odo & (solves == 1)
first = np.zeros(n, bool); first[:k] = True
last = np.zeros(n, bool); last[n - k:] = True
print(f"odometry-only 1-solve steps: first {int((mask & first).sum())}, last {int((mask & last).sum())}")
print(f"{'phase':36s} {'first ms':>9s} {'last ms':>9s}")
for label, *_ in TIMED:
    a, b = best[label][mask & first], best[label][mask & last]
    if np.isfinite(a).all() and (a.max() > 0 or b.max() > 0):
        print(f"{label:36s} {1e3*np.median(a):9.4f} {1e3*np.median(b):9.4f}")
allm = {"all first": first, "all last": last}
for name, m in allm.items():
    print(name, "update median %.4f ms, solves mean %.2f" % (1e3*np.median(best["update (total)"][m]), solves[m].mean()))
