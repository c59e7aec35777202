"""Numerical check of turn_chart: d eps~(x (+) e)/de at e = 0."""
import sys, numpy as np
sys.path.insert(0, '/work/wt/invmap/tests'); sys.path.insert(0, '/work/wt/invmap/benchmarks')
from test_invariant import KEYS, KINDS, random_flat, _estimate
from diagnose_inv import turn_chart
from swf_gtsam.window.invariant import *
for seed in range(3):
    rng = np.random.default_rng(seed)
    cols = columns_of(KEYS, KINDS, 12)
    v_e, c = random_flat(rng), rng.uniform(-10, 10, 2)
    R = rng.normal(size=(cols.size,)*2); A = R@R.T + np.eye(cols.size)
    mu = rng.normal(0, 0.3, cols.size); est = _estimate(v_e)
    pr = InvariantPrior(keys=KEYS, kinds=KINDS, information=A, gradient=-A@mu, expansion_point=est, prior_estimates=est, anchor=12, centre=tuple(c))
    x = chart_retract(cols, v_e, rng.normal(0, 0.5, cols.size), c)
    h = 1e-6; Dn = np.zeros((cols.size,)*2)
    for j in range(cols.size):
        e = np.zeros(cols.size); e[j] = h
        Dn[:, j] = (pr._delta_flat(chart_retract(cols, x, e, c)) - pr._delta_flat(chart_retract(cols, x, -e, c)))/(2*h)
    print(seed, np.abs(Dn - turn_chart(cols, pr._delta_flat(x), pr.mean_headings)).max())
