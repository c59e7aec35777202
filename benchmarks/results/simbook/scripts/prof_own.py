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
ps = pstats.Stats(pr)
rows = []
for (file, line, fn), (cc, nc, tt, ct, callers) in ps.stats.items():
    if any(s in file for s in sys.argv[1:]):
        rows.append((tt, ct, nc, f"{file.split('swf_gtsam/')[-1]}:{line}({fn})"))
rows.sort(reverse=True)
for tt, ct, nc, name in rows[:40]:
    print(f"{1e3*tt/400:8.4f} {1e3*ct/400:8.4f} {nc/400:6.1f}  {name}")
