import sys, cProfile, pstats, io
sys.path.insert(0, "benchmarks")
from profile_update import load, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
stream = load("sim", 400)
cfg = WindowConfig()
inputs, asked = record_updates(stream, "oc", cfg)
def run():
    sm = SlidingWindowSmoother(config=cfg.smoother_config("oc"))
    for a, kw in inputs:
        sm.update(*a, **kw)
run()
pr = cProfile.Profile(); pr.enable(); run(); pr.disable()
s = io.StringIO(); ps = pstats.Stats(pr, stream=s)
for fn in sys.argv[1:]:
    ps.print_callers(fn)
print(s.getvalue())
