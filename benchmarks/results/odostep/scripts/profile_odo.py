"""cProfile of the odometry-only steps of Victoria Park's first half (OC, map kept), skip on.

Usage (from a checkout): PYTHONPATH=.:benchmarks python profile_odo.py [top] [skip 0/1]
The stream is recorded with the default window, replayed once on a fresh smoother with
``skip_solve_for_odometry`` (default on); only the odometry-only steps run under the profiler.
"""
import cProfile, dataclasses, pstats, sys, time
import numpy as np
from profile_update import load, odometry_only, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother

top = int(sys.argv[1]) if len(sys.argv) > 1 else 40
skip = bool(int(sys.argv[2])) if len(sys.argv) > 2 else True
config = WindowConfig(map_size=None)
inputs, _ = record_updates(load("victoria-park", None), "oc", config)
odo = odometry_only(inputs)
cfg = dataclasses.replace(config.smoother_config("oc"), skip_solve_for_odometry=skip)
for rep in range(2):
    s = SlidingWindowSmoother(config=cfg)
    prof = cProfile.Profile()
    t = np.zeros(len(inputs))
    for k, (a, kw) in enumerate(inputs):
        if odo[k] and rep == 1:
            prof.enable(); s.update(*a, **kw); prof.disable()
        else:
            t0 = time.thread_time(); s.update(*a, **kw); t[k] = time.thread_time() - t0
print("odometry steps", odo.sum(), "median (unprofiled rep 0 is only non-odo)")
st = pstats.Stats(prof)
st.sort_stats("tottime").print_stats(top)
st.sort_stats("cumulative").print_stats(top)
