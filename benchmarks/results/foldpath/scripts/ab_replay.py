"""Replay VP half (map kept) updates of one policy; per-step CPU time (smallest of R replays).

Run from a checkout: PYTHONPATH=TREE:TREE/benchmarks python ab_replay.py [policy] [R]
Prints medians over all steps, odometry-only steps, first / last 10%.
"""
import sys, time
import numpy as np
from profile_update import load, record_updates, odometry_only
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother

policy = sys.argv[1] if len(sys.argv) > 1 else "oc"
R = int(sys.argv[2]) if len(sys.argv) > 2 else 3
data = sys.argv[3] if len(sys.argv) > 3 else "victoria-park"
stream = load(data, None)
config = WindowConfig(map_size=None) if data == "victoria-park" else WindowConfig()
inputs, asked = record_updates(stream, policy, config)
odo = odometry_only(inputs)
n = len(inputs)
clock = time.thread_time
ts = []
for r in range(R + 1):
    sm = SlidingWindowSmoother(config=config.smoother_config(policy))
    t = np.zeros(n)
    for k, (a, kw) in enumerate(inputs):
        t0 = clock(); sm.update(*a, **kw); t[k] = clock() - t0
        if k < len(asked):
            sm.marginal_covariances(asked[k])
    if r:
        ts.append(t)
t = np.min(ts, axis=0) * 1e3
tenth = n // 10
print(f"{data} {policy} n={n} all {np.median(t):.4f} odo {np.median(t[odo]):.4f} "
      f"first10 {np.median(t[:tenth]):.4f} last10 {np.median(t[-tenth:]):.4f} "
      f"growth {np.median(t[-tenth:]) / np.median(t[:tenth]):.3f} mean {t.mean():.4f}")
