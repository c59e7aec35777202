import sys, time, itertools
sys.path.insert(0, "benchmarks")
import numpy as np
from profile_update import load, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window import admission as A
from swf_gtsam.keys import is_key, MAX_KEY
stream = load("sim", 200)
inputs, _ = record_updates(stream, "oc", WindowConfig())
fl = [list(a[0]) for a, kw in inputs[20:]]
def T(fn, reps=7):
    out = []
    for f in fl:
        b = np.inf
        for _ in range(reps):
            t0 = time.perf_counter(); fn(f); b = min(b, time.perf_counter() - t0)
        out.append(b)
    return 1e6*np.median(out)
def v2(factors):
    try:
        arrays = []
        for f in factors:
            R = f.noise.sqrt_information
            if R.shape != (f.dim, f.dim):
                return False
            arrays.extend(f.parameters().values())
            arrays.append(R)
        if not all(map(is_key, [k for f in factors for k in f.keys])):
            return False
        return bool(np.isfinite(np.concatenate(arrays, axis=None)).all())
    except Exception:
        return False
def v3(factors):
    try:
        arrays = []
        ext = arrays.extend; app = arrays.append
        keys = []
        for f in factors:
            R = f.noise.sqrt_information
            if R.shape != (f.dim, f.dim):
                return False
            ext(f.parameters().values())
            app(R)
            keys.extend(f.keys)
        for k in keys:
            if type(k) is not int or not 0 <= k < MAX_KEY:
                if not is_key(k): return False
        return bool(np.isfinite(np.concatenate(arrays, axis=None)).all())
    except Exception:
        return False
print("parse_factors", T(A.parse_factors))
print("old awf", T(A._all_well_formed))
print("v2", T(v2)); print("v3", T(v3))
print("from_gtsam list", T(lambda f: [A.from_gtsam(x) for x in f if x is not None]))
for f in fl[:50]:
    assert v2(f) and v3(f) and A._all_well_formed(f)
