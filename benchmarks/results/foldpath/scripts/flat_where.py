import functools, collections
from profile_update import load, record_updates, odometry_only
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
from swf_gtsam.window.marginal_prior import MarginalPrior
where = collections.Counter(); phase = ["-"]
for name in ("_flat", "_estimate_arrays"):
    fn = MarginalPrior.__dict__[name].func
    def w(self, fn=fn, name=name):
        where[(name, phase[0])] += 1
        return fn(self)
    prop = functools.cached_property(w); prop.__set_name__(MarginalPrior, name); setattr(MarginalPrior, name, prop)
stream = load("victoria-park", 800)
config = WindowConfig(map_size=None)
inputs, asked = record_updates(stream, "oc", config)
where.clear()
sm = SlidingWindowSmoother(config=config.smoother_config("oc"))
for k, (a, kw) in enumerate(inputs):
    phase[0] = "update"; sm.update(*a, **kw)
    phase[0] = "covariance"
    if k < len(asked): sm.marginal_covariances(asked[k])
print(len(inputs), dict(where))
