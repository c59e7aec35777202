import sys, time
sys.path.insert(0, "benchmarks")
import numpy as np
from profile_update import load, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
from swf_gtsam.window.layout import StateLayout
stream = load("sim", 150)
cfg = WindowConfig()
inputs, _ = record_updates(stream, "oc", cfg)
sm = SlidingWindowSmoother(config=cfg.smoother_config("oc"))
for a, kw in inputs: sm.update(*a, **kw)
st = sm.state
def T(fn, n=3000):
    b = np.inf
    for _ in range(7):
        t0 = time.perf_counter()
        for _ in range(n): fn()
        b = min(b, (time.perf_counter() - t0) / n)
    return b * 1e6
def new_layout():
    kinds, order = st.kinds, st.pose_order
    dec = [(v, k) for k, v in order.items() if (kind := kinds.get(k)) is not None and kind.is_pose]
    dec.sort()
    poses = [k for _, k in dec]
    points = sorted(k for k in kinds.keys() - st.map_keys - st.held_out if not kinds[k].is_pose)
    keys = (*poses, *points)
    return StateLayout(keys, tuple(map(kinds.__getitem__, keys)))
assert new_layout() == st.solve_layout()
print("solve_layout", T(st.solve_layout), "new", T(new_layout))
print("poses_oldest_first", T(st.poses_oldest_first))
print("StateLayout ctor", T(lambda: StateLayout((1,2), ())))
