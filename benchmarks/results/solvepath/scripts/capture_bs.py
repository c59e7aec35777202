"""Capture back_substitute's inputs at an odometry-only step (VP half, OC, map all); time parts."""
import sys, time
import numpy as np
sys.path.insert(0, "benchmarks")
from profile_update import load, odometry_only, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
from swf_gtsam.window import solver, map as wmap

stream = load("victoria-park", None)
config = WindowConfig(map_size=None)
inputs, _ = record_updates(stream, "oc", config)
odo = odometry_only(inputs)
cfg = config.smoother_config("oc")
cap = []
orig = solver.back_substitute
def bs(wp, est):
    out = orig(wp, est)
    if now: cap.append((wp, dict(est)))
    return out
solver.back_substitute = bs
orig_opt = solver.optimize
s = SlidingWindowSmoother(config=cfg)
now = False
for k, (a, kw) in enumerate(inputs):
    now = odo[k] and k > 1500
    s.update(*a, **kw)
    if len(cap) > 3: break
solver.back_substitute = orig
wp, est = cap[-1]
def tm(f, n=3000):
    best = 1e9
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n): f()
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6
print("map", len(wp.map_keys), "prior keys", len(wp.prior.keys))
print("back_substitute", tm(lambda: wmap.back_substitute(wp, est)))
print(" delta", tm(lambda: wp.prior.delta(est)))
dx_w = wp.prior.delta(est)
print(" gain", tm(lambda: -(wp.gain[:, -1] + wp.gain[:, :-1] @ dx_w)))
dx_d = -(wp.gain[:, -1] + wp.gain[:, :-1] @ dx_w)
print(" retract_points", tm(lambda: wp.source.retract_points(wp.map_keys, dx_d, est)))
x_d = wp.source.retract_points(wp.map_keys, dx_d, est)
print(" dict", tm(lambda: dict(zip(wp.map_keys, x_d.reshape(-1, 2), strict=True))))
print(" est.update", tm(lambda: dict(est).update(dict(zip(wp.map_keys, x_d.reshape(-1, 2), strict=True)))))
print(" copy est", tm(lambda: dict(est)))
