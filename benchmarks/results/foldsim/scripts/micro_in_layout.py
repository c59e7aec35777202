"""_in_layout and estimates_in: the replaced code (tests/test_prior_layout_rows.py's references
plus the closure and _for_layout cache they ran through) and the new, alternated in one
process on a 20-state prior (2 poses, 18 points) in a 30-state layout; thread time, the
smallest of 7 x 100000 calls."""
import sys, time
sys.path.insert(0, "/work/wt/foldsim/tests")
import numpy as np
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.marginal_prior import MarginalPrior
from swf_gtsam.factors.base import StateKind

P, Q = StateKind.POSE, StateKind.POINT
keys = tuple(range(20)); kinds = tuple(P if k < 2 else Q for k in keys)
n = sum(k.dim for k in kinds)
ep = {k: np.random.rand(3 if kd is P else 2) for k, kd in zip(keys, kinds)}
pr = MarginalPrior(keys, kinds, np.eye(n), np.zeros(n), ep, dict(ep))
lk = tuple(range(-5, 25)); lay = StateLayout(lk, tuple(P if k < 2 else Q for k in lk))
x = np.random.rand(len(lk), lay.width)


def old_in_layout(self, layout, x_hat):
    def rows():
        state, within = self._flat[2]
        nodes = layout.nodes(np.array(self.keys, dtype=np.int64))[state]
        return layout.offsets[nodes] + within, nodes, within
    cols, nodes, within = self._for_layout("_old_layout_rows", layout, rows)
    return cols, x_hat[nodes, within]


def old_estimates_in(self, layout):
    def held(keys, x):
        here = np.fromiter((k in layout.index for k in keys.tolist()), bool, keys.size)
        return layout.nodes(keys[here]), x[here]
    def rows():
        pose_keys, pose_x, point_keys, point_x = self._estimate_arrays
        try:
            return layout.nodes(pose_keys), pose_x, layout.nodes(point_keys), point_x
        except KeyError:
            return (*held(pose_keys, pose_x), *held(point_keys, point_x))
    return self._for_layout("_old_estimate_rows", layout, rows)


for a, b in ((old_in_layout(pr, lay, x), pr._in_layout(lay, x)),):
    assert all(u.tobytes() == v.tobytes() for u, v in zip(a, b))
clock = time.thread_time
cases = (
    ("_in_layout replaced", lambda: old_in_layout(pr, lay, x)),
    ("_in_layout new", lambda: pr._in_layout(lay, x)),
    ("estimates_in replaced", lambda: old_estimates_in(pr, lay)),
    ("estimates_in new", lambda: pr.estimates_in(lay)),
)
best = {name: np.inf for name, _ in cases}
for _ in range(7):
    for name, fn in cases:
        t0 = clock()
        for _ in range(100000):
            fn()
        best[name] = min(best[name], clock() - t0)
for name, _ in cases:
    print(f"{name:24s} {best[name] * 1e6 / 100000:.3f} us")
