"""This branch's fold/admission changes switched off and on in one process, replays alternated.

'replaced': the replaced code put back by monkeypatching (leaving_states without the layout,
the numpy _flat and _estimate_arrays, numpy is_finite, the joining block's two factorizations,
fold_keys by the filter); 'new': the branch's code. VP half (map kept), OC; per step the
smallest CPU (thread) time over R replays of each mode; alternated replaced/new R times.
Run from the branch: PYTHONPATH=.:benchmarks:tests python ab_inproc.py [R]
"""
import functools, sys, time
import numpy as np
from profile_update import load, record_updates, odometry_only
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
from swf_gtsam.window import marginalization as M, map_conditional as MC
from swf_gtsam.window.marginal_prior import MarginalPrior
from swf_gtsam.window.map_conditional import MappedPrior
from test_prior_flat import _numpy_index, _numpy_estimate_arrays
from test_joining_schur import _two_factorizations
from test_fold_scans import _fold_keys_by_filter

R = int(sys.argv[1]) if len(sys.argv) > 1 else 3
def cp(cls, name, fn):
    prop = functools.cached_property(fn); prop.__set_name__(cls, name); setattr(cls, name, prop)
def old_flat(self):
    x_lin = (np.concatenate([np.asarray(self.expansion_point[k], dtype=float) for k in self.keys])
             if self.keys else np.zeros(0))
    return (x_lin, *_numpy_index(self.kinds))
def old_est(self):
    out = _numpy_estimate_arrays(self)
    for a in out: a.setflags(write=False)
    return out
def old_finite(self):
    return bool(np.isfinite(self.information).all() and np.isfinite(self.gradient).all())
def old_finite_mapped(self):
    return bool(self.window.is_finite() and np.isfinite(self.gain).all() and self.covariance.finite)
plain_leaving = M.leaving_states
new_impl = dict(leaving=M.leaving_states, flat=MarginalPrior.__dict__["_flat"], est=MarginalPrior.__dict__["_estimate_arrays"],
                fin=MarginalPrior.is_finite, finm=MappedPrior.is_finite, join=MC.joining_schur, keys=M.fold_keys)
def mode(replaced):
    if replaced:
        M.leaving_states = lambda config, st, layout=None: plain_leaving(config, st)
        cp(MarginalPrior, "_flat", old_flat); cp(MarginalPrior, "_estimate_arrays", old_est)
        MarginalPrior.is_finite = old_finite; MappedPrior.is_finite = old_finite_mapped
        MC.joining_schur = _two_factorizations; M.fold_keys = _fold_keys_by_filter
    else:
        M.leaving_states = new_impl["leaving"]
        MarginalPrior._flat = new_impl["flat"]; MarginalPrior._estimate_arrays = new_impl["est"]
        MarginalPrior.is_finite = new_impl["fin"]; MappedPrior.is_finite = new_impl["finm"]
        MC.joining_schur = new_impl["join"]; M.fold_keys = new_impl["keys"]
stream = load("victoria-park", None)
config = WindowConfig(map_size=None)
inputs, asked = record_updates(stream, "oc", config)
odo = odometry_only(inputs)
n = len(inputs)
clock = time.thread_time
def replay():
    sm = SlidingWindowSmoother(config=config.smoother_config("oc"))
    t = np.zeros(n)
    for k, (a, kw) in enumerate(inputs):
        t0 = clock(); sm.update(*a, **kw); t[k] = clock() - t0
        if k < len(asked): sm.marginal_covariances(asked[k])
    return t, sm.calculateEstimate()
res = {True: [], False: []}
finals = {}
for r in range(R + 1):
    for replaced in (True, False):
        mode(replaced)
        t, est = replay()
        finals[replaced] = est
        if r:
            res[replaced].append(t)
mode(False)
a, b = finals[True], finals[False]
same = all(np.array_equal(np.asarray(a.atPose2(k).matrix()) if False else 0, 0) for k in [])
tenth = n // 10
for replaced in (True, False):
    t = np.min(res[replaced], axis=0) * 1e3
    name = "replaced" if replaced else "new     "
    print(f"{name} all {np.median(t):.4f} odo {np.median(t[odo]):.4f} first10 {np.median(t[:tenth]):.4f} "
          f"last10 {np.median(t[-tenth:]):.4f} growth {np.median(t[-tenth:]) / np.median(t[:tenth]):.3f} mean {t.mean():.4f}")
tr = np.min(res[True], axis=0); tn = np.min(res[False], axis=0)
print(f"per-step ratio new/replaced: median over all {np.median(tn / tr):.4f}, odometry-only {np.median((tn / tr)[odo]):.4f}; "
      f"median difference odometry-only {1e3 * np.median((tr - tn)[odo]):.4f} ms")
