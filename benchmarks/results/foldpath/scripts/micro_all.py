"""In-process A/B of the replaced code and the new code, on the states of a Victoria Park run
(first half, OC, map kept, step 2500): per function the smallest of 7 timings of N calls (us)."""
import sys, timeit, itertools
import numpy as np
sys.path.insert(0, "/work/wt/foldpath/tests")
from profile_update import load, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
from swf_gtsam.window import marginalization as M
from swf_gtsam.window.marginal_prior import MarginalPrior
from swf_gtsam.window.map_conditional import joining_schur
from test_prior_flat import _numpy_index, _numpy_estimate_arrays
from test_joining_schur import _two_factorizations
from test_fold_scans import _fold_keys_by_filter

stream = load("victoria-park", None)
config = WindowConfig(map_size=None)
inputs, asked = record_updates(stream, "oc", config)
sm = SlidingWindowSmoother(config=config.smoother_config("oc"))
for k, (a, kw) in enumerate(inputs[:2500]):
    sm.update(*a, **kw)
    if k < len(asked): sm.marginal_covariances(asked[k])
st = sm.state
cfg = sm.config
layout = st.solve_layout()
wp = st.solve_prior()
print(f"state at step 2500: {len(st.map_keys)} map landmarks, {len(st.kinds)} states, window prior {len(wp.keys)} states, gain {st.prior.gain.shape}")

def fresh():
    return MarginalPrior(keys=wp.keys, kinds=wp.kinds, information=wp.information, gradient=wp.gradient,
                         expansion_point=dict(wp.expansion_point), prior_estimates=dict(wp.prior_estimates), constant=wp.constant)
def old_flat(p):
    x_lin = np.concatenate([np.asarray(p.expansion_point[k], dtype=float) for k in p.keys])
    return (x_lin, *_numpy_index(p.kinds))
def new_flat(p):
    return MarginalPrior._flat.func(p)
def old_finite_w(p):
    return bool(np.isfinite(p.information).all() and np.isfinite(p.gradient).all())
mp = st.prior
def old_finite_m():
    return old_finite_w(mp.window) and bool(np.isfinite(mp.gain).all()) and mp.covariance.finite
rng = np.random.default_rng(0)
J = rng.normal(size=(30, 26)); A = J.T @ J; b = J.T @ rng.normal(size=30)
drop = np.array([12, 13]); keep = np.setdiff1d(np.arange(26), drop)
dropped = [f for f in st.factors.values() if layout.keys[0] in f.keys]
p = fresh()
pairs = [
    ("leaving_states", lambda: M.leaving_states(cfg, st), lambda: M.leaving_states(cfg, st, layout)),
    ("_flat", lambda: old_flat(p), lambda: new_flat(p)),
    ("_estimate_arrays", lambda: _numpy_estimate_arrays(p), lambda: MarginalPrior._estimate_arrays.func(p)),
    ("is_finite window prior", lambda: old_finite_w(p), lambda: p.is_finite()),
    ("is_finite MappedPrior", old_finite_m, lambda: mp.is_finite()),
    ("joining Schur (26 cols, 1 landmark)", lambda: _two_factorizations(A, b, keep, drop), lambda: joining_schur(A, b, keep, drop)),
    ("fold_keys", lambda: _fold_keys_by_filter(dropped, wp, [layout.keys[0]]), lambda: M.fold_keys(dropped, wp, [layout.keys[0]])),
]
for name, old, new in pairs:
    o, n = [], []
    for _ in range(7):
        o.append(timeit.timeit(old, number=2000) / 2000 * 1e6)
        n.append(timeit.timeit(new, number=2000) / 2000 * 1e6)
    print(f"{name:38s} replaced {min(o):7.2f} us   new {min(n):7.2f} us   saved {min(o) - min(n):6.2f} us")
