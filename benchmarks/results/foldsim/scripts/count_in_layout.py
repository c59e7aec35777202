"""Calls of MarginalPrior._in_layout per step and how many build the rows (VP half, OC, map kept)."""
import os, sys, dataclasses
sys.path.insert(0, "/work/wt/foldsim/benchmarks")
import numpy as np
from profile_update import load, record_updates, odometry_only
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
from swf_gtsam.window.marginal_prior import MarginalPrior
DATA = os.environ.get("DATA", "victoria-park")
stream = load(DATA, 400 if DATA == "sim" else 2000)
config = WindowConfig() if DATA == "sim" else WindowConfig(map_size=None)
inputs, asked = record_updates(stream, "oc", config)
odo = odometry_only(inputs)
calls = [0]; builds = [0]; shapes = {}
plain = MarginalPrior._in_layout; plain_b = MarginalPrior._layout_rows_of
def c(self, layout, x):
    calls[0] += 1
    key = (x.ndim, x.shape[1] if x.ndim == 2 else None, x.flags.c_contiguous, layout.width)
    shapes[key] = shapes.get(key, 0) + 1
    return plain(self, layout, x)
def b(self, layout):
    builds[0] += 1
    return plain_b(self, layout)
MarginalPrior._in_layout = c; MarginalPrior._layout_rows_of = b
cfg = config.smoother_config("oc")
if len(sys.argv) > 1:
    cfg = dataclasses.replace(cfg, skip_solve_for_odometry=True)
sm = SlidingWindowSmoother(config=cfg)
per = {True: [0, 0, 0], False: [0, 0, 0]}
for k, (a, kw) in enumerate(inputs):
    c0, b0 = calls[0], builds[0]
    sm.update(*a, **kw)
    per[bool(odo[k])][0] += 1; per[bool(odo[k])][1] += calls[0] - c0; per[bool(odo[k])][2] += builds[0] - b0
for o, (n, cc, bb) in per.items():
    print(f"odometry-only={o}: {n} steps, {cc/max(n,1):.2f} calls/step, {bb/max(n,1):.2f} builds/step")
print(shapes)
