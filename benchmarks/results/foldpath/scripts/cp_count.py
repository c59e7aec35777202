import collections, functools, sys
from profile_update import load, record_updates, odometry_only
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
cnt = collections.Counter()
orig = functools.cached_property.__get__
ON = [False]
def get(self, inst, owner=None):
    if ON[0] and inst is not None:
        cnt[(owner.__qualname__ if owner else type(inst).__qualname__, self.attrname)] += 1
    return orig(self, inst, owner)
functools.cached_property.__get__ = get
stream = load("victoria-park", None)
config = WindowConfig(map_size=None)
inputs, asked = record_updates(stream, "oc", config)
odo = odometry_only(inputs)
sm = SlidingWindowSmoother(config=config.smoother_config("oc"))
for k, (a, kw) in enumerate(inputs):
    ON[0] = bool(odo[k]) and k > 300
    sm.update(*a, **kw)
    ON[0] = False
    if k < len(asked): sm.marginal_covariances(asked[k])
n = int(odo[301:].sum())
for key, c in cnt.most_common(): print(key, round(c / n, 2))
