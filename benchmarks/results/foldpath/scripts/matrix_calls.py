import time, sys
import numpy as np
from profile_update import load, record_updates, odometry_only
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
from swf_gtsam.window import map_conditional as mc
import functools
orig = mc.MapCovariance.__dict__["matrix"].func
log = []
def matrix(self):
    t = time.perf_counter(); out = orig(self); log.append((self.size, self.rank, len(self.terms), time.perf_counter() - t)); return out
mc.MapCovariance.matrix = functools.cached_property(matrix); mc.MapCovariance.matrix.__set_name__(mc.MapCovariance, "matrix")
stream = load("victoria-park", None)
config = WindowConfig(map_size=None)
inputs, asked = record_updates(stream, "oc", config)
log.clear()
sm = SlidingWindowSmoother(config=config.smoother_config("oc"))
t_all = 0
for k, (a, kw) in enumerate(inputs):
    sm.update(*a, **kw)
    if k < len(asked): sm.marginal_covariances(asked[k])
print(len(inputs), "steps", len(log), "matrix calls, total s", sum(l[3] for l in log))
for l in log[::max(1, len(log)//15)]: print(l)
