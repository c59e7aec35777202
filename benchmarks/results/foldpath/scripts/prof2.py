"""cProfile of odometry-only updates; callees of chosen functions."""
import cProfile, pstats, sys, io
from profile_update import load, record_updates, odometry_only
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
policy = "oc"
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
st.sort_stats("cumulative")
for name in sys.argv[1:]:
    st.print_callees(name)
