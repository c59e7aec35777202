"""In a real replay (VP half, OC, map kept), the time inside each replaced/new function, per
odometry-only step (us, mean over steps > 300; timer overhead ~0.1 us per call), both modes."""
import functools, sys, time
import numpy as np
sys.argv = [sys.argv[0], "0"]
src = open("/work/studies/s15/foldpath/scripts/ab_inproc.py").read().split("stream = load(")[0]
exec(src)
from profile_update import load, record_updates, odometry_only
stream = load("victoria-park", None)
config = WindowConfig(map_size=None)
inputs, asked = record_updates(stream, "oc", config)
odo = odometry_only(inputs)
clock = time.perf_counter
acc = {}
ON = [False]
def timed(name, fn):
    def w(*a, **k):
        t0 = clock(); r = fn(*a, **k)
        if ON[0]: acc[name] = acc.get(name, 0.0) + clock() - t0
        return r
    return w
for rep in range(3):
    for replaced in (True, False):
        mode(replaced)
        tag = "replaced" if replaced else "new"
        flat = MarginalPrior.__dict__["_flat"].func
        est = MarginalPrior.__dict__["_estimate_arrays"].func
        cp(MarginalPrior, "_flat", timed((tag, "_flat"), flat))
        cp(MarginalPrior, "_estimate_arrays", timed((tag, "_estimate_arrays"), est))
        MarginalPrior.is_finite = timed((tag, "is_finite window"), MarginalPrior.is_finite)
        MappedPrior.is_finite = timed((tag, "is_finite mapped"), MappedPrior.is_finite)
        M.leaving_states = timed((tag, "leaving_states"), M.leaving_states)
        M.fold_keys = timed((tag, "fold_keys"), M.fold_keys)
        MC.joining_schur = timed((tag, "joining"), MC.joining_schur)
        sm = SlidingWindowSmoother(config=config.smoother_config("oc"))
        for k, (a, kw) in enumerate(inputs):
            ON[0] = rep > 0 and bool(odo[k]) and k > 300
            sm.update(*a, **kw)
            ON[0] = False
            if k < len(asked): sm.marginal_covariances(asked[k])
n = 2 * int(odo[301:].sum())
names = sorted({k[1] for k in acc})
for name in names:
    r, w = acc.get(("replaced", name), 0) / n * 1e6, acc.get(("new", name), 0) / n * 1e6
    print(f"{name:20s} replaced {r:7.2f} us/step  new {w:7.2f} us/step  saved {r - w:6.2f}")
