"""Old vs new of the replaced functions on a captured VP state, alternated (min of 15 x 2000)."""
import time, numpy as np
from capture import capture
from swf_gtsam.window import admission, solver as SO
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.factors.base import StateKind
from swf_gtsam.window.prior_kernels import flat_index
s, inputs, k = capture()
st = s._state; kept = s._kept
a, kw = inputs[k]
work = st.begin()
factors = admission.parse_factors(a[0]); values = admission.parse_values(a[1])
admission.admit(work, factors, values, admission.parse_timestamps(a[2] if len(a) > 2 else kw.get("timestamps")), (), timestamps_required=False)
lay = kept.layout; added = max(values)
layout, rows = work.solve_layout_after(lay, added)
sp = work.solve_prior()
def ab(name, old, new, n=2000, r=15):
    best = [np.inf, np.inf]
    for i in range(r):
        for j, f in enumerate((old, new) if i % 2 else (new, old)):
            t0 = time.thread_time()
            for _ in range(n): f()
            t = (time.thread_time() - t0) / n
            idx = 0 if f is old else 1
            best[idx] = min(best[idx], t)
    print(f"{name:30s} old {1e6*best[0]:7.2f}  new {1e6*best[1]:7.2f} us")
ab("zero_delta", lambda: {k_: np.zeros(kd.dim) for k_, kd in zip(layout.keys, layout.kinds)}, lambda: SO.zero_delta(layout))
import functools
@functools.cache
def z(d):
    o = np.zeros(d); o.setflags(write=False); return o
ab("zero_delta (old cached)", lambda: {k_: z(kd.dim) for k_, kd in zip(layout.keys, layout.kinds)}, lambda: SO.zero_delta(layout))
ab("solve_layout_after", lambda: work._solve_layout_after_scan(lay, added), lambda: work.solve_layout_after(lay, added))
pose = StateKind.POSE
def old_flat():
    codes = np.array([2 * k_.dim + (k_ is pose) for k_ in sp.kinds], dtype=np.int64)
    po, idx = flat_index(codes)
    x = np.concatenate([np.asarray(sp.expansion_point[k_], dtype=float) for k_ in sp.keys])
    return x, po, idx
def new_flat():
    sp.__dict__.pop("_flat", None); return sp._flat
ab("_flat", old_flat, new_flat)
x = kept.x_hat
where = np.array([max(r_, 0) for r_ in rows])
def old_gather():
    width = layout.width
    layout.__dict__.pop("_by_width", None)
    out = x[where, :width]
    for w, mine, _ in layout._by_width:
        if w < width: out[mine, w:] = 0.0
    return out
def new_gather():
    layout.__dict__.pop("_by_width", None)
    return layout.gather_rows(where, x)
ab("gather_rows (cold _by_width)", old_gather, new_gather)
