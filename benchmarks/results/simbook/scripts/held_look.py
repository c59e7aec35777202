import sys
sys.path.insert(0, "benchmarks")
import numpy as np
from profile_update import load, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
from swf_gtsam.window import admission as A
stream = load("sim", 400)
cfg = WindowConfig()
inputs, _ = record_updates(stream, "oc", cfg)
hu = A.update_held_out
rows = []
def wrap(st):
    before = set(st.held_out)
    n = {k: sum(1 for f in st.factors.values() if k in f.keys) for k in before}
    hu(st)
    if before: rows.append((st.sequence, {k: (n[k], k in st.held_out) for k in before}))
A.update_held_out = wrap
sm = SlidingWindowSmoother(config=cfg.smoother_config("oc"))
for a, kw in inputs: sm.update(*a, **kw)
for r in rows[:40]: print(r)
