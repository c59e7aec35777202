"""Per-step derived data of the fold's new window prior: time of each first computation
(VP half, OC, map kept; the window prior after step 2000), us, smallest of 200."""
import time, copy
import numpy as np
from profile_update import load, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
from swf_gtsam.window.marginal_prior import MarginalPrior

stream = load("victoria-park", None)
config = WindowConfig(map_size=None)
inputs, asked = record_updates(stream, "oc", config)
sm = SlidingWindowSmoother(config=config.smoother_config("oc"))
for k, (a, kw) in enumerate(inputs[:2001]):
    sm.update(*a, **kw)
st = sm.state
wp = st.solve_prior()
layout = st.solve_layout()
x_hat = layout.stack(st.estimate)
print(type(st.prior).__name__, type(wp).__name__, len(wp.keys), len(st.map_keys))
def fresh():
    return MarginalPrior(keys=wp.keys, kinds=wp.kinds, information=wp.information, gradient=wp.gradient,
                         expansion_point=dict(wp.expansion_point), prior_estimates=dict(wp.prior_estimates), constant=wp.constant)
def t(fn, n=200):
    best = 1e9
    for _ in range(n):
        p = fresh(); t0 = time.perf_counter(); fn(p); best = min(best, time.perf_counter() - t0)
    return best * 1e6
print("construct", t(lambda p: fresh()))
print("_flat", t(lambda p: p._flat))
print("_estimate_arrays", t(lambda p: p._estimate_arrays))
print("_compiled_flat (planar)", t(lambda p: p._compiled_flat))
print("_in_layout", t(lambda p: (p._flat, p._compiled_flat, p._in_layout(layout, x_hat))))
print("estimates_in", t(lambda p: (p._estimate_arrays, p.estimates_in(layout))))
print("is_finite", t(lambda p: p.is_finite()))
print("exp copies", t(lambda p: {k: st.estimate[k].copy() for k in p.keys}))
import itertools, timeit
from swf_gtsam.factors.base import StateKind
p = fresh()
def tt(s, n=20000):
    return timeit.timeit(s, number=n) / n * 1e6
dims = p.dims
print("dims", tt(lambda: p.dims))
print("offsets", tt(lambda: list(itertools.accumulate(dims, initial=0))[: len(dims)]))
offsets = list(itertools.accumulate(dims, initial=0))[: len(dims)]
print("poses", tt(lambda: [o for o, k in zip(offsets, p.kinds, strict=True) if k is StateKind.POSE]))
print("x_lin", tt(lambda: np.concatenate([np.asarray(p.expansion_point[k], dtype=float) for k in p.keys])))
def rest():
    sizes = np.array(dims, dtype=np.int64)
    state = np.repeat(np.arange(len(dims), dtype=np.int64), sizes)
    starts = np.repeat(np.array(offsets, dtype=np.int64), sizes)
    within = np.arange(state.size, dtype=np.int64) - starts
    return np.stack([state, within])
print("index arrays", tt(rest))
pe = p.prior_estimates
poses = [k for k, kind in zip(p.keys, p.kinds) if kind is StateKind.POSE]
print(len(poses), "poses")
print("np.array list", tt(lambda: np.array([np.asarray(pe[k], dtype=float) for k in poses])))
print("concatenate", tt(lambda: np.concatenate([np.asarray(pe[k], dtype=float) for k in poses]).reshape(-1, 3)))
print("pairs etc", tt(lambda: ([k for k, kind in zip(p.keys, p.kinds) if kind is StateKind.POSE], [k for k, kind in zip(p.keys, p.kinds) if kind is StateKind.POINT])))
print("np.array keys", tt(lambda: np.array(poses, dtype=np.int64)))
a = np.zeros(3)
print("setflags", tt(lambda: a.setflags(write=False)))
q = fresh(); q._in_layout(layout, x_hat); q.estimates_in(layout)
print("_in_layout hit", tt(lambda: q._in_layout(layout, x_hat)))
print("estimates_in hit", tt(lambda: q.estimates_in(layout)))
print("is_finite (window)", tt(lambda: q.is_finite()))
print("MappedPrior is_finite", tt(lambda: st.prior.is_finite()), st.prior.gain.shape)
print("layout.stack", tt(lambda: layout.stack(st.estimate)))
