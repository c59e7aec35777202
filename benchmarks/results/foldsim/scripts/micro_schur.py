import pickle, sys, time, os
import numpy as np
import swf_gtsam.window.marginal_prior as MP
from swf_gtsam.window.fold_kernels import dropped_rhs, schur_terms
from swf_gtsam.window.dense import cholesky_factor, factored_solve
DATA = os.environ.get("DATA", "sim")
calls = pickle.load(open(f"/work/studies/s19/foldsim/schur_calls_{DATA}.pkl", "rb"))[100:300]
clock = time.perf_counter
def t(fn, reps=5):
    best = np.inf
    for _ in range(reps):
        t0 = clock()
        for c in calls: fn(c)
        best = min(best, clock() - t0)
    return 1e6 * best / len(calls)
def full(c): MP.schur_complement_leading(c[0], c[1], c[2], with_covariance=False)
pre = []
for H, g, n_m, _ in calls:
    rhs, _ = dropped_rhs(H, g, n_m); f = cholesky_factor(H[:n_m,:n_m], check_finite=False); sol = factored_solve(f, rhs)
    pre.append((H, g, n_m, rhs, f, sol, H[:n_m, n_m:]))
it = iter(range(0))
def p_rhs(c): dropped_rhs(c[0], c[1], c[2])
print("full", t(full))
print("dropped_rhs", t(p_rhs))
calls2 = calls
calls = pre
print("dpotrf", t(lambda c: cholesky_factor(c[0][:c[2],:c[2]], check_finite=False)))
print("dpotrs", t(lambda c: factored_solve(c[4], c[3])))
print("X=HmrT@S", t(lambda c: c[6].T @ c[5][:, :-1]))
print("v=HmrT@s", t(lambda c: c[6].T @ c[5][:, -1]))
print("schur_terms", t(lambda c: schur_terms(c[0], c[1], c[2], c[6].T @ c[5][:, :-1], c[6].T @ c[5][:, -1])))
print("dc", t(lambda c: -0.5 * float(c[1][:c[2]] @ c[5][:, -1])))
print("slices", t(lambda c: (c[0][:c[2],:c[2]], c[0][:c[2], c[2]:], c[5][:, :-1], c[5][:, -1])))
