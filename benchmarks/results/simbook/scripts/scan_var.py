import sys, time, itertools, operator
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
held = {next(k for k, v in st.kinds.items() if v.is_landmark)}
h = next(iter(held))
vals = st.factors
def T(fn, n=2000):
    b = np.inf
    for _ in range(7):
        t0 = time.perf_counter()
        for _ in range(n): fn()
        b = min(b, (time.perf_counter() - t0) / n)
    return b * 1e6
print(len(vals))
print("isdisjoint comp", T(lambda: [f for f in vals.values() if not held.isdisjoint(f.keys)]))
print("in comp", T(lambda: [f for f in vals.values() if h in f.keys]))
ag = operator.attrgetter("keys")
print("compress", T(lambda: list(itertools.compress(vals.values(), map(operator.not_, map(held.isdisjoint, map(ag, vals.values())))))))
print("filterfalse", T(lambda: list(itertools.filterfalse(lambda f: held.isdisjoint(f.keys), vals.values()))))
print("slot scan in", T(lambda: [s for s, f in vals.items() if h in f.keys]))
