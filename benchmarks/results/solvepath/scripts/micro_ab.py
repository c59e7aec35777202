"""Old and new code of this branch's changes on the same inputs in one process (VP half, OC,
map all, an odometry-only step after step 1500): per call the smallest mean of 7 x 2000 calls,
old and new alternated."""
import sys, time, itertools
import numpy as np
sys.path.insert(0, "benchmarks")
from profile_update import load, odometry_only, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
from swf_gtsam.window import solver, map as wmap
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.linear_system import whitened_errors
from swf_gtsam.factors.base import StateKind

stream = load("victoria-park", None)
config = WindowConfig(map_size=None)
inputs, _ = record_updates(stream, "oc", config)
odo = odometry_only(inputs)
cap = {}
orig_ws, orig_bs = solver.window_system, solver.back_substitute
def ws(policy, st, layout, groups, labels, x_hat, **kw):
    out = orig_ws(policy, st, layout, groups, labels, x_hat, **kw)
    if now and "ws" not in cap:
        cap["ws"] = (st, layout, groups, x_hat, kw.get("terms"), out)
    return out
def bs(wp, est, dx_w=None):
    if now and "bs" not in cap:
        cap["bs"] = (wp, dict(est), cap["ws"][1])
    return orig_bs(wp, est, dx_w)
solver.window_system, solver.back_substitute = ws, bs
s = SlidingWindowSmoother(config=config.smoother_config("oc"))
now = False
for k, (a, kw) in enumerate(inputs):
    now = bool(odo[k] and k > 1500)
    s.update(*a, **kw)
    if "bs" in cap:
        break
solver.window_system, solver.back_substitute = orig_ws, orig_bs
st, layout, groups, x_hat, terms, (H, g, error, _) = cap["ws"]
wp, est, _ = cap["bs"]
prior = terms.prior
lam = 1e-5
neg = -g

def old_window_error():
    e = 0.0
    for group in groups:
        e += float(whitened_errors(group, x_hat).sum())
    if prior is not None and prior.keys:
        e += prior.cost_at(layout, x_hat)
    return e
def old_split(lay, dx):
    b = list(itertools.accumulate((k.dim for k in lay.kinds), initial=0))
    return {k: dx[b[i]:b[i + 1]].copy() for i, k in enumerate(lay.keys)}
def old_layout_derived():
    kinds, keys = layout.kinds, layout.keys
    b = list(itertools.accumulate((k.dim for k in kinds), initial=0))
    np.array([k.dim for k in kinds], dtype=int); off = np.array(b[:-1], dtype=int)
    isp = np.array([k is StateKind.POSE for k in kinds]); all(k.planar for k in kinds)
    max([3, *(k.width for k in kinds)])
    np.array([i for i, k in enumerate(kinds) if not k.planar], dtype=np.int64)
    poses = np.flatnonzero(isp); points = np.flatnonzero([k is StateKind.POINT for k in kinds])
    (poses, off[poses][:, None] + np.arange(3), points, off[points][:, None] + np.arange(2))
    bw = {}
    for i, k in enumerate(kinds):
        bw.setdefault(k.width, []).append(i)
    tuple((w, np.array(r, dtype=np.int64), [keys[i] for i in r]) for w, r in sorted(bw.items()))
def new_layout_derived():
    L = StateLayout(layout.keys, layout.kinds)
    L._bounds; L.dims; L.offsets; L.is_pose; L.planar; L.width; L.generic_rows
    L.pose_point_columns; L._by_width
dx = solver.solve_damped(layout, H, lam, g, neg)
xs = layout.stack(est)
pairs = {
    "damped trial solve (n=%d)" % layout.size: (
        lambda: solver.solve_step(layout, solver.damped(H, lam), g),
        lambda: solver.solve_damped(layout, H, lam, g, neg)),
    "window_error": (old_window_error, lambda: solver.window_error(st, layout, groups, x_hat, prior)),
    "split (%d states)" % len(layout.keys): (lambda: old_split(layout, dx), lambda: layout.split(dx)),
    "back_substitute (map %d)" % len(wp.map_keys): (
        lambda: wmap.back_substitute(wp, est),
        lambda: wmap.back_substitute(wp, est, solver._prior_delta(wp.prior, layout, xs))),
    "layout derived data": (lambda: (StateLayout(layout.keys, layout.kinds), old_layout_derived()), new_layout_derived),
}
assert old_window_error() == solver.window_error(st, layout, groups, x_hat, prior)
def tm(f, n=2000):
    t0 = time.perf_counter()
    for _ in range(n): f()
    return (time.perf_counter() - t0) / n * 1e6
for name, (a, b) in pairs.items():
    ta, tb = [], []
    for _ in range(7):
        ta.append(tm(a)); tb.append(tm(b))
    print(f"{name}: old {min(ta):.2f} us, new {min(tb):.2f} us")
