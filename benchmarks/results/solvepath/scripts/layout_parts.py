import sys, time
import numpy as np
sys.path.insert(0, "benchmarks")
from profile_update import load, odometry_only, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
from swf_gtsam.window.layout import StateLayout
stream = load("victoria-park", None)
config = WindowConfig(map_size=None)
inputs, _ = record_updates(stream, "oc", config)
s = SlidingWindowSmoother(config=config.smoother_config("oc"))
for k, (a, kw) in enumerate(inputs[:1700]):
    s.update(*a, **kw)
st = s.state
def tm(f, n=3000):
    best = 1e9
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n): f()
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6
print("kinds", len(st.kinds), "map", len(st.map_keys))
print("solve_layout", tm(st.solve_layout))
print("poses_oldest_first", tm(st.poses_oldest_first))
kinds = st.kinds
print("points", tm(lambda: sorted(k for k in kinds.keys() - st.map_keys - st.held_out if not kinds[k].is_pose)))
keys = st.solve_layout().keys
print("kinds tuple", tm(lambda: tuple(kinds[k] for k in keys)))
print("StateLayout", tm(lambda: StateLayout(keys, tuple(kinds[k] for k in keys))))
lay = st.solve_layout()
print("stack (fresh layout)", tm(lambda: StateLayout(keys, lay.kinds).stack(st.estimate)))
print("stack (warm)", tm(lambda: lay.stack(st.estimate)))
order = st.pose_order
print("is_pose attr", tm(lambda: [kinds[k].is_pose for k in keys]))
props = ["_bounds", "index", "dims", "offsets", "is_pose", "planar", "width", "generic_rows", "_sorted", "pose_point_columns", "_by_width", "_dim_runs"]
for p in props:
    if not hasattr(StateLayout, p): continue
    def f(p=p):
        L = StateLayout(keys, lay.kinds)
        getattr(L, p)
    print(p, round(tm(f) - tm(lambda: StateLayout(keys, lay.kinds)), 2))
def allp():
    L = StateLayout(keys, lay.kinds)
    for p in props:
        if hasattr(StateLayout, p): getattr(L, p)
print("all", tm(allp))
