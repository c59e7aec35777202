"""cProfile of the odometry-only updates of VP half, OC, map kept (replay)."""
import cProfile, pstats, sys, time
import numpy as np
from profile_update import load, record_updates, odometry_only
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother

policy = sys.argv[1] if len(sys.argv) > 1 else "oc"
sort = sys.argv[2] if len(sys.argv) > 2 else "tottime"
stream = load("victoria-park", None)
config = WindowConfig(map_size=None)
inputs, asked = record_updates(stream, policy, config)
odo = odometry_only(inputs)
prof = cProfile.Profile()
sm = SlidingWindowSmoother(config=config.smoother_config(policy))
for k, (a, kw) in enumerate(inputs):
    if odo[k] and k > 60:
        prof.enable(); sm.update(*a, **kw); prof.disable()
    else:
        sm.update(*a, **kw)
    if k < len(asked):
        sm.marginal_covariances(asked[k])
st = pstats.Stats(prof)
print("odometry steps", int(odo[61:].sum()))
st.sort_stats(sort).print_stats(60)
