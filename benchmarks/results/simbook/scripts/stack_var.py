import sys, time, itertools
sys.path.insert(0, "benchmarks")
import numpy as np
from profile_update import load, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.factors.base import stack_parameters
stream = load("sim", 60)
inputs, _ = record_updates(stream, "oc", WindowConfig())
m = [f for f in inputs[50][0][0] if type(f).__name__ == "BearingFactor"]
print(len(m))
def T(fn, n=3000):
    b = np.inf
    for _ in range(7):
        t0 = time.perf_counter()
        for _ in range(n): fn()
        b = min(b, (time.perf_counter() - t0) / n)
    return b * 1e6
n = len(m)
print("keys np.array", T(lambda: np.array([f.keys for f in m], dtype=np.int64).reshape(n, -1)))
print("keys fromiter", T(lambda: np.fromiter(itertools.chain.from_iterable([f.keys for f in m]), dtype=np.int64, count=2 * n).reshape(n, 2)))
print("sqrt np.array", T(lambda: np.array([f.noise.sqrt_information for f in m])))
print("sqrt concat", T(lambda: np.concatenate([f.noise.sqrt_information for f in m]).reshape(n, 1, 1)))
print("stack_parameters", T(lambda: stack_parameters(m)))
print("params concat", T(lambda: {k: np.concatenate(v).reshape(n, -1) for k, v in zip(("z", "offset"), zip(*[tuple(f.parameters().values()) for f in m]))}))
print("uptime", open("/proc/loadavg").read())
