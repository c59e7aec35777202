import timeit, numpy as np, sys
sys.argv = ["x"]
exec(open("/work/studies/s15/foldpath/scripts/micro_prior.py").read().split("def t(fn")[0])
from swf_gtsam.factors.base import StateKind
POSE, POINT = StateKind.POSE, StateKind.POINT
def old(p):
    pairs = list(zip(p.keys, p.kinds, strict=True))
    poses = [k for k, kind in pairs if kind is StateKind.POSE]
    points = [k for k, kind in pairs if kind is StateKind.POINT]
    out = (np.array(poses, dtype=np.int64), p._stacked_estimates(poses).reshape(-1, 3),
           np.array(points, dtype=np.int64), p._stacked_estimates(points).reshape(-1, 2))
    for a in out: a.setflags(write=False)
    return out
def new(p):
    poses, points = [], []
    for k, kind in zip(p.keys, p.kinds, strict=True):
        if kind is POSE: poses.append(k)
        elif kind is POINT: points.append(k)
    est = p.prior_estimates
    out = (np.array(poses, dtype=np.int64), np.array([np.asarray(est[k], dtype=float) for k in poses]).reshape(-1, 3),
           np.array(points, dtype=np.int64), np.array([np.asarray(est[k], dtype=float) for k in points]).reshape(-1, 2))
    for a in out: a.setflags(write=False)
    return out
p = wp
a, b = old(p), new(p)
assert all(x.tobytes() == y.tobytes() and x.shape == y.shape and x.dtype == y.dtype for x, y in zip(a, b))
r = {"old": [], "new": []}
for _ in range(7):
    r["old"].append(timeit.timeit(lambda: old(p), number=5000) / 5000 * 1e6)
    r["new"].append(timeit.timeit(lambda: new(p), number=5000) / 5000 * 1e6)
print({k: round(min(v), 2) for k, v in r.items()}, len(p.keys))
