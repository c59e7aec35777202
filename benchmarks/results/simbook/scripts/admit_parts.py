import sys, time
sys.path.insert(0, "benchmarks")
import numpy as np
from profile_update import load, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
from swf_gtsam.window import admission as A
from swf_gtsam.window import smoother as S
stream = load("sim", 400)
cfg = WindowConfig()
inputs, _ = record_updates(stream, "oc", cfg)
caps = []
orig = A.admit
def adm(st, factors, values, stamps, remove, **kw):
    caps.append((st.copy(), factors, values, stamps, remove, kw))
    return orig(st, factors, values, stamps, remove, **kw)
A.admit = adm
sm = SlidingWindowSmoother(config=cfg.smoother_config("oc"))
for a, kw in inputs: sm.update(*a, **kw)
A.admit = orig
def T(fn, reps=5, sel=None):
    out = []
    for c in caps[30:]:
        b = np.inf
        for _ in range(reps):
            st = c[0].copy()
            t0 = time.perf_counter(); fn(st, c); b = min(b, time.perf_counter() - t0)
        out.append(b)
    return np.array(out) * 1e6
t = T(lambda st, c: A.admit(st, c[1], c[2], c[3], c[4], **c[5]))
print("admit median", np.median(t), "mean", t.mean())
hu = A.update_held_out
A.update_held_out = lambda st: None
t2 = T(lambda st, c: A.admit(st, c[1], c[2], c[3], c[4], **c[5]))
A.update_held_out = hu
print("admit w/o held_out median", np.median(t2), "mean", t2.mean())
# held_out alone, on the state after admit
def after(st, c):
    pass
out = []; nonempty = 0
for c in caps[30:]:
    st = c[0].copy(); A.update_held_out = lambda s: None
    A.admit(st, c[1], c[2], c[3], c[4], **c[5]); A.update_held_out = hu
    if st.held_out: nonempty += 1
    b = np.inf
    for _ in range(5):
        s2 = st.copy(); t0 = time.perf_counter(); hu(s2); b = min(b, time.perf_counter() - t0)
    out.append(b)
out = np.array(out)*1e6
print("update_held_out mean", out.mean(), "nonempty steps", nonempty, "of", len(out), "mean when nonempty", out[out > 1].mean())
# parts of update_held_out on the nonempty steps
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.linear_system import accumulate, group_factors
sts = []
for c in caps[30:]:
    st = c[0].copy(); A.update_held_out = lambda s: None
    A.admit(st, c[1], c[2], c[3], c[4], **c[5]); A.update_held_out = hu
    if st.held_out: sts.append(st)
def TT(fn):
    out = []
    for st in sts:
        b = np.inf
        for _ in range(7):
            t0 = time.perf_counter(); fn(st); b = min(b, time.perf_counter() - t0)
        out.append(b)
    return 1e6*np.mean(out)
print("n touching", np.mean([sum(1 for f in st.factors.values() if not st.held_out.isdisjoint(f.keys)) for st in sts]), "held", np.mean([len(s.held_out) for s in sts]), "factors", np.mean([len(s.factors) for s in sts]))
print("scan", TT(lambda st: [f for f in st.factors.values() if not st.held_out.isdisjoint(f.keys)]))
def upto_layout(st):
    held = st.held_out
    touching = [f for f in st.factors.values() if not held.isdisjoint(f.keys)]
    keys = tuple(dict.fromkeys(k for f in touching for k in f.keys))
    layout = StateLayout(keys, tuple(st.kinds[k] for k in keys))
    x = layout.stack(st.estimate)
    return touching, layout, x
print("scan+layout+stack", TT(upto_layout))
def upto_groups(st):
    touching, layout, x = upto_layout(st)
    groups = group_factors(touching, layout)
    return groups, layout, x
print("+groups", TT(upto_groups))
def upto_acc(st):
    groups, layout, x = upto_groups(st)
    for g in groups:
        g.robust, g.gaussian = [None] * len(g.factors), True
    return accumulate(groups, layout, x, x, local=False)[0], layout
print("+accumulate", TT(upto_acc))
print("full", TT(lambda st: hu(st.copy())))
print("copy", TT(lambda st: st.copy()))
