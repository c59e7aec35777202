"""cProfile restricted to marginalize() on odometry-only steps, VP half, OC, map kept."""
import cProfile, pstats, sys, io
import numpy as np
from profile_update import load, record_updates, odometry_only
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
import swf_gtsam.window.marginalization as M
import swf_gtsam.window.smoother as S

policy = sys.argv[1] if len(sys.argv) > 1 else "oc"
import os
DATA = os.environ.get("DATA", "victoria-park")
stream = load(DATA, None)
config = WindowConfig() if DATA == "sim" else WindowConfig(map_size=None)
inputs, asked = record_updates(stream, policy, config)
odo = odometry_only(inputs)
prof = cProfile.Profile()
plain = M.marginalize
state = {"on": False}
def wrapped(*a, **kw):
    if state["on"]:
        prof.enable()
        try:
            return plain(*a, **kw)
        finally:
            prof.disable()
    return plain(*a, **kw)
M.marginalize = wrapped
sm = SlidingWindowSmoother(config=config.smoother_config(policy))
n = 0
for k, (args, kwargs) in enumerate(inputs):
    state["on"] = (k > 50) if DATA == "sim" else (bool(odo[k]) and k > 300)
    n += state["on"]
    sm.update(*args, **kwargs)
    if k < len(asked):
        sm.marginal_covariances(asked[k])
print("profiled steps", n)
st = pstats.Stats(prof)
st.sort_stats("tottime").print_stats(45)
st.sort_stats("cumulative").print_stats(45)
st.sort_stats("tottime")
st.print_callers("_numba_unpickle")
st.print_callers("functools.py:981")
st.print_callees("marginalize")
st.print_callees(r"\(fold\)")
st.print_callees("fold_map")
