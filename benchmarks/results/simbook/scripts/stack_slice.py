import sys, time
sys.path.insert(0, "benchmarks")
import numpy as np
from profile_update import load, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
stream = load("sim", 150)
cfg = WindowConfig()
inputs, _ = record_updates(stream, "oc", cfg)
sm = SlidingWindowSmoother(config=cfg.smoother_config("oc"))
for a, kw in inputs: sm.update(*a, **kw)
st = sm.state
lay = st.solve_layout()
x = lay.stack(st.estimate)
def T(fn, n=5000):
    b = np.inf
    for _ in range(7):
        t0 = time.perf_counter()
        for _ in range(n): fn()
        b = min(b, (time.perf_counter() - t0) / n)
    return b * 1e6
print([(w, r.tolist()) for w, r, _ in lay._kind_data.by_width])
print("stack", T(lambda: lay.stack(st.estimate)), "unstack", T(lambda: lay.unstack(x)))
bw = lay._by_width
def stack2():
    out = np.zeros((len(lay.keys), lay.width))
    for width, rows, keys in bw:
        out[rows[0]:rows[-1]+1, :width] = np.concatenate([st.estimate[k] for k in keys]).reshape(-1, width)
    return out
def unstack2():
    o = {}
    for width, rows, keys in bw:
        o.update(zip(keys, list(x[rows[0]:rows[-1]+1, :width].copy())))
    return o
assert stack2().tobytes() == lay.stack(st.estimate).tobytes()
print("stack slice", T(stack2), "unstack slice", T(unstack2))
est = st.estimate
def conc():
    for width, rows, keys in bw:
        np.concatenate([est[k] for k in keys])
print("concats", T(conc))
