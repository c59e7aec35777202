"""Record VP (or sim) inputs once and replay: per-step CPU times, solves, and a cProfile."""
import sys, os, time, cProfile, pstats, dataclasses
import numpy as np
sys.path.insert(0, "benchmarks")
from profile_update import load, odometry_only, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother

data = sys.argv[1] if len(sys.argv) > 1 else "victoria-park"
policy = sys.argv[2] if len(sys.argv) > 2 else "oc"
repeats = int(sys.argv[3]) if len(sys.argv) > 3 else 3
prof = len(sys.argv) > 4 and sys.argv[4] == "prof"
stream = load(data, None)
config = WindowConfig(map_size=None) if data == "victoria-park" else WindowConfig()
inputs, _ = record_updates(stream, policy, config)
odo = odometry_only(inputs)
cfg = dataclasses.replace(config.smoother_config(policy), **{n: True for n in os.environ.get("SWITCHES", "").split(",") if n})

def replay(clock=time.thread_time):
    s = SlidingWindowSmoother(config=cfg)
    t = np.zeros(len(inputs)); res = []
    for k, (a, kw) in enumerate(inputs):
        t0 = clock(); res.append(s.update(*a, **kw)); t[k] = clock() - t0
    return t, res, s
import os
from swf_gtsam.window import solver as _solver, smoother as _sm, marginalization as _marg
_acc = {}
def _wrap(mod, name):
    f = getattr(mod, name)
    def w(*a, **k):
        t0 = time.perf_counter(); out = f(*a, **k); _acc[name] = _acc.get(name, 0.0) + time.perf_counter() - t0; return out
    setattr(mod, name, w)
import importlib
def _wrapcls(path):
    modname, clsname, name = path.rsplit(".", 2)
    cls = getattr(importlib.import_module(modname), clsname)
    f = cls.__dict__[name]
    def w(*a, **k):
        t0 = time.perf_counter(); out = f(*a, **k); _acc[clsname + "." + name] = _acc.get(clsname + "." + name, 0.0) + time.perf_counter() - t0; return out
    setattr(cls, name, w)
for spec in os.environ.get("TIME_METHODS", "").split(","):
    if spec: _wrapcls(spec)
for spec in os.environ.get("TIME_FUNCS", "").split(","):
    if spec:
        m, n = spec.split(":"); _wrap({"solver": _solver, "marg": _marg, "sm": _sm}[m], n)
replay()
best = np.full(len(inputs), np.inf)
for _ in range(repeats):
    t, res, s = replay()
    best = np.minimum(best, t)
solves = np.array([r.intermediate_steps for r in res]); its = np.array([r.iterations for r in res])
print(f"median {1e3*np.median(best):.3f} odo {1e3*np.median(best[odo]):.3f} other {1e3*np.median(best[~odo]):.3f} ms; solves/step {solves.mean():.3f} odo {solves[odo].mean():.3f}; iters odo {its[odo].mean():.3f}")
if _acc: print({k: round(1e3 * v / (repeats + 1) / len(inputs), 4) for k, v in _acc.items()}, "ms/step")
est = np.concatenate([s.state.estimate[k] for k in sorted(s.state.estimate)])
import hashlib; print("final estimate hash", hashlib.sha256(est.tobytes()).hexdigest()[:16])
if prof:
    pr = cProfile.Profile(); pr.enable(); replay(); pr.disable()
    pstats.Stats(pr).sort_stats("tottime").print_stats(40)
