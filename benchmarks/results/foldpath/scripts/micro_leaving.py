"""leaving_states with and without the solve's layout, on the states marginalize sees
(VP half, OC, map kept): per call the smallest of 5 timings, median over steps (us), and
whether both give the same lists."""
import time
import numpy as np
from profile_update import load, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window import marginalization as M
from swf_gtsam.window.smoother import SlidingWindowSmoother

stream = load("victoria-park", None)
config = WindowConfig(map_size=None)
inputs, asked = record_updates(stream, "oc", config)
plain = M.leaving_states
rows = []
def timed(cfg, st, layout=None):
    a = []; b = []
    for _ in range(5):
        t0 = time.perf_counter(); r0 = plain(cfg, st); t1 = time.perf_counter()
        r1 = plain(cfg, st, layout); t2 = time.perf_counter()
        a.append(t1 - t0); b.append(t2 - t1)
    assert r0 == r1
    rows.append((len(st.map_keys), min(a), min(b)))
    return r1
M.leaving_states = timed
sm = SlidingWindowSmoother(config=config.smoother_config("oc"))
for k, (a, kw) in enumerate(inputs):
    sm.update(*a, **kw)
    if k < len(asked): sm.marginal_covariances(asked[k])
r = np.array(rows[100:])
n = len(r) // 10
for name, part in (("all", r), ("first 10%", r[:n]), ("last 10%", r[-n:])):
    print(f"{name:10s} D median {np.median(part[:, 0]):.0f}: full scan {1e6*np.median(part[:, 1]):.2f} us, from layout {1e6*np.median(part[:, 2]):.2f} us")
