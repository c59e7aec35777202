"""Replay VP half (OC, map all) to step K, capture the optimize inputs of odometry-only steps,
and time the parts of one LM trial in one process."""
import sys, time, pickle, dataclasses
import numpy as np
sys.path.insert(0, "benchmarks")
from profile_update import load, odometry_only, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
from swf_gtsam.window import solver

stream = load("victoria-park", None)
config = WindowConfig(map_size=None)
inputs, _ = record_updates(stream, "oc", config)
odo = odometry_only(inputs)
cfg = config.smoother_config("oc")
captured = []
orig = solver.window_system
def ws(policy, st, layout, groups, labels, x_hat, **kw):
    out = orig(policy, st, layout, groups, labels, x_hat, **kw)
    if capture_now:
        captured.append((policy, st, layout, groups, labels, x_hat, kw.get("terms"), out))
    return out
solver.window_system = ws
s = SlidingWindowSmoother(config=cfg)
capture_now = False
for k, (a, kw) in enumerate(inputs):
    capture_now = odo[k] and k > 1500
    s.update(*a, **kw)
    if len(captured) > 20:
        break
solver.window_system = orig
policy, st, layout, groups, labels, x_hat, terms, (H, g, error, _) = captured[-1]
print("n", layout.size, "groups", [(g_.cls.__name__, len(g_.keys)) for g_ in groups], "map", len(st.map_keys))
def tm(f, n=3000):
    best = 1e9
    for _ in range(5):
        t0 = time.perf_counter()
        for _ in range(n): f()
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6
lam = 1e-5
Hd = solver.damped(H, lam)
dx = solver.solve_step(layout, Hd, g)
xn = solver.retract(layout, x_hat, dx)
prior = terms.prior
print("damped", tm(lambda: solver.damped(H, lam)))
print("solve_step", tm(lambda: solver.solve_step(layout, Hd, g)))
print("retract", tm(lambda: solver.retract(layout, x_hat, dx)))
print("window_error", tm(lambda: solver.window_error(st, layout, groups, xn, prior)))
from swf_gtsam.window.linear_system import whitened_errors
for gr in groups:
    print(" whitened_errors", gr.cls.__name__, tm(lambda: whitened_errors(gr, xn)))
print(" prior.cost_at", tm(lambda: prior.cost_at(layout, xn)))
print("window_system", tm(lambda: solver.window_system(policy, st, layout, groups, labels, x_hat, terms=terms), 1000))
print(" jacobian_points", tm(lambda: policy.jacobian_points(x_hat, prior, layout, labels)))
print(" window_terms", tm(lambda: solver.window_terms(policy, st, layout)))
print(" solve_layout", tm(lambda: st.solve_layout()))
print(" components", tm(lambda: policy.components(len(layout.keys), [g_.node for g_ in groups])))
with open("/tmp/solvepath_capture.pkl", "wb") as fh:
    pass
import scipy.linalg
from swf_gtsam.window.dense import cholesky_factor, factored_solve
c = cholesky_factor(Hd, check_finite=False)
print("dpotrf", tm(lambda: scipy.linalg.lapack.dpotrf(Hd, lower=False, clean=False)))
HdF = np.asfortranarray(Hd)
print("dpotrf F overwrite", tm(lambda: scipy.linalg.lapack.dpotrf(HdF.copy(order='F'), lower=False, clean=False, overwrite_a=True)))
print("copyF", tm(lambda: HdF.copy(order='F')))
print("dpotrs", tm(lambda: scipy.linalg.lapack.dpotrs(c, -g, lower=False)))
print("isfinite diag", tm(lambda: np.isfinite(c.diagonal()).all()))
print("isfinite dx", tm(lambda: np.isfinite(dx).all()))
print("neg g", tm(lambda: -g))
print("sum", tm(lambda: float(np.zeros(20).sum())))
if hasattr(solver, "solve_damped"):
    neg = -g
    for lam_ in (0.0, 1e-5, 1e-3, 1.0, 1e5):
        a = solver.solve_step(layout, solver.damped(H, lam_), g)
        b = solver.solve_damped(layout, H, lam_, g, neg)
        assert a.tobytes() == b.tobytes(), lam_
    print("solve_damped", tm(lambda: solver.solve_damped(layout, H, lam, g, neg)))
    print("old damped+solve_step", tm(lambda: solver.solve_step(layout, solver.damped(H, lam), g)))
    for _ in range(3):
        print("solve_damped", tm(lambda: solver.solve_damped(layout, H, lam, g, neg)), "old", tm(lambda: solver.solve_step(layout, solver.damped(H, lam), g)))
print("window_error new", tm(lambda: solver.window_error(st, layout, groups, xn, prior)))
dxs = dx
print("split", tm(lambda: layout.split(dxs)), len(layout.keys))
print("unstack", tm(lambda: layout.unstack(x_hat)))

print("window_elimination", tm(lambda: st.window_elimination()))
print("solve_factors", tm(lambda: st.solve_factors()))
print("poses_oldest_first", tm(lambda: st.poses_oldest_first()))
