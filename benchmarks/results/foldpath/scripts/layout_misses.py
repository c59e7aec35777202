"""Per odometry-only step: how often MarginalPrior._for_layout builds (cache misses), by name,
and how many distinct (prior, layout) pairs ask."""
import collections
from profile_update import load, record_updates, odometry_only
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
from swf_gtsam.window.marginal_prior import MarginalPrior
import traceback
plain = MarginalPrior._for_layout
ON = [False]
hits = collections.Counter(); builds = collections.Counter(); where = collections.Counter()
def counted(self, name, layout, build):
    if ON[0]:
        cached = self.__dict__.get(name)
        if cached is None or cached[0] is not layout:
            builds[name] += 1
            st = traceback.extract_stack(limit=4)
            where[(name, st[0].name, st[1].name, cached is None)] += 1
        else:
            hits[name] += 1
    return plain(self, name, layout, build)
MarginalPrior._for_layout = counted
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
print("builds/step", {k: round(v / n, 2) for k, v in builds.items()}, "hits/step", {k: round(v / n, 2) for k, v in hits.items()})
for key, c in where.most_common(12): print(key, round(c / n, 2))
