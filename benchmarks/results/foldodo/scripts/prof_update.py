"""cProfile restricted to marginalize() on odometry-only steps, VP half, OC, map kept."""
import cProfile, pstats, sys, io
import numpy as np
from profile_update import load, record_updates, odometry_only
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
import swf_gtsam.window.marginalization as M
import swf_gtsam.window.smoother as S

policy = sys.argv[1] if len(sys.argv) > 1 else "oc"
stream = load("victoria-park", None)
config = WindowConfig(map_size=None)
inputs, asked = record_updates(stream, policy, config)
odo = odometry_only(inputs)
prof = cProfile.Profile()
plain = M.marginalize
state = {"on": False}
def wrapped_u(plain_u, *a, **kw):
    if state["on"]:
        prof.enable()
        try:
            return plain_u(*a, **kw)
        finally:
            prof.disable()
    return plain_u(*a, **kw)
def wrapped(*a, **kw):
    if state["on"]:
        prof.enable()
        try:
            return plain(*a, **kw)
        finally:
            prof.disable()
    return plain(*a, **kw)
import swf_gtsam.window.smoother as SM
SM.SlidingWindowSmoother.update = (lambda plain: (lambda self, *a, **kw: wrapped_u(plain, self, *a, **kw)))(SM.SlidingWindowSmoother.update)
sm = SlidingWindowSmoother(config=config.smoother_config(policy))
n = 0
for k, (args, kwargs) in enumerate(inputs):
    state["on"] = bool(odo[k]) and k > 300
    n += state["on"]
    sm.update(*args, **kwargs)
    if k < len(asked):
        sm.marginal_covariances(asked[k])
print("profiled steps", n)
st = pstats.Stats(prof)
st.sort_stats("tottime").print_stats(70)
st.sort_stats("cumulative").print_stats(45)
