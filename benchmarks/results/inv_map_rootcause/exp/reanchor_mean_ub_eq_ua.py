"""How far does the re-anchoring move a prior's minimizer point (second order)?"""
import numpy as np, sys
sys.path.insert(0, '/work/wt/invmap/tests')
from test_invariant import KEYS, KINDS, random_flat, _estimate, additive_difference
from swf_gtsam.window.invariant import *
from swf_gtsam.window.layout import StateLayout

for seed in range(4):
    rng = np.random.default_rng(seed)
    cols_o = columns_of(KEYS, KINDS, 10); cols_n = columns_of(KEYS, KINDS, 11)
    v_e = random_flat(rng); c_o = v_e[0:2].copy(); c_n = v_e[0:2] + rng.normal(0, 1, 2)  # centre moves ~1 m
    R = rng.normal(size=(cols_o.size, cols_o.size)); A = R @ R.T + 0.1*np.eye(cols_o.size)
    for scale in (0.01, 0.1, 0.3):
        for same in (True, False):
            mu = rng.normal(0, scale, cols_o.size); mu[5] = mu[2]  # u_b = u_a
            est = _estimate(v_e)
            prior = InvariantPrior(keys=KEYS, kinds=KINDS, information=A, gradient=-A@mu,
                expansion_point=est, prior_estimates=est, anchor=10, centre=tuple(c_o))
            x_m = chart_retract(cols_o, v_e, mu, c_o)
            layout = StateLayout(KEYS, KINDS)
            pert = rng.normal(0, scale, cols_o.size); pert[5] = pert[2]
            v_hat = chart_retract(cols_o, v_e, pert, c_o)
            x_hat = layout.stack(_estimate(v_hat))
            H0 = np.zeros((cols_o.size,)*2); g0 = np.zeros(cols_o.size)
            H, g, _ = fold_system(H0, g0, prior, layout, x_hat, (InvariantFrame(10, tuple(c_o)) if same else InvariantFrame(11, tuple(c_n))))
            new = InvariantPrior(keys=KEYS, kinds=KINDS, information=H, gradient=g,
                expansion_point=_estimate(v_hat), prior_estimates=est, anchor=10 if same else 11, centre=tuple(c_o if same else c_n))
            mu_n = prior_minimizer(H, g, new.columns)
            x_m2 = chart_retract(cols_o if same else cols_n, v_hat, mu_n, c_o if same else c_n)
            print(seed, scale, same, np.abs(additive_difference(cols_o, x_m2, x_m)).max())
