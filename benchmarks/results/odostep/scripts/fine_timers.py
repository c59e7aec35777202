"""Finer phase timers of the odometry-only steps (VP first half, OC, map kept), skip on/off.

Usage (from a checkout): PYTHONPATH=.:benchmarks python fine_timers.py [skip 0/1] [replays]
Median over odometry-only steps of the per-step smallest of the replays (wall clock, ms),
inclusive times of wrapped functions; plus map / window sizes.
"""
import dataclasses, importlib, sys, time
import numpy as np
from profile_update import load, odometry_only, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother

skip = bool(int(sys.argv[1])) if len(sys.argv) > 1 else True
reps = int(sys.argv[2]) if len(sys.argv) > 2 else 3
W = [
    ("update", "swf_gtsam.window.smoother", "SlidingWindowSmoother", "update"),
    ("parse_factors", "swf_gtsam.window.admission", "", "parse_factors"),
    ("parse_values", "swf_gtsam.window.admission", "", "parse_values"),
    ("parse_timestamps", "swf_gtsam.window.admission", "", "parse_timestamps"),
    ("bind_state_kinds", "swf_gtsam.window.smoother", "", "bind_state_kinds"),
    ("begin", "swf_gtsam.window.state", "WindowState", "begin"),
    ("admit", "swf_gtsam.window.admission", "", "admit"),
    ("_check_value_types", "swf_gtsam.window.smoother", "SlidingWindowSmoother", "_check_value_types"),
    ("odometry_only_pose", "swf_gtsam.window.smoother", "", "odometry_only_pose"),
    ("optimize", "swf_gtsam.window.solver", "", "optimize"),
    ("  solve_layout", "swf_gtsam.window.state", "WindowState", "solve_layout"),
    ("  solve_factors", "swf_gtsam.window.state", "WindowState", "solve_factors"),
    ("  solve_groups", "swf_gtsam.window.solver", "", "solve_groups"),
    ("    extend_groups", "swf_gtsam.window.solver", "", "extend_groups"),
    ("  components", "swf_gtsam.window.policies", "LinearizationPolicy", "components"),
    ("  _skipped", "swf_gtsam.window.solver", "", "_skipped"),
    ("    window_error", "swf_gtsam.window.solver", "", "window_error"),
    ("      solve_prior", "swf_gtsam.window.state", "WindowState", "solve_prior"),
    ("      cost_at", "swf_gtsam.window.marginal_prior", "MarginalPrior", "cost_at"),
    ("  window_system", "swf_gtsam.window.solver", "", "window_system"),
    ("  stack", "swf_gtsam.window.layout", "StateLayout", "stack"),
    ("  split", "swf_gtsam.window.layout", "StateLayout", "split"),
    ("check_finite_state", "swf_gtsam.window.smoother", "", "check_finite_state"),
    ("marginalize", "swf_gtsam.window.marginalization", "", "marginalize"),
    ("  leaving_states", "swf_gtsam.window.marginalization", "", "leaving_states"),
    ("  jacobian_points", "swf_gtsam.window.policies", "ObservabilityConstrainedPolicy", "jacobian_points"),
    ("  fold_priors", "swf_gtsam.window.marginalization", "", "fold_priors"),
    ("commit", "swf_gtsam.window.state", "WindowState", "commit"),
]
config = WindowConfig(map_size=None)
inputs, _ = record_updates(load("victoria-park", None), "oc", config)
odo = odometry_only(inputs)
n = len(inputs)
cfg = dataclasses.replace(config.smoother_config("oc"), skip_solve_for_odometry=skip)
tot = {w[0]: np.full(n, np.inf) for w in W}
sizes = []
saved = []
cur = {}
step = [0]
def wrap(label, fn):
    clock = time.perf_counter
    def timed(*a, **kw):
        t0 = clock()
        try:
            return fn(*a, **kw)
        finally:
            cur[label] += clock() - t0
    return timed
for label, mod, owner, name in W:
    h = importlib.import_module(mod)
    if owner:
        h = getattr(h, owner)
    plain = h.__dict__[name] if isinstance(h, type) else getattr(h, name)
    saved.append((h, name, plain))
    setattr(h, name, wrap(label, plain))
for r in range(reps):
    s = SlidingWindowSmoother(config=cfg)
    for k, (a, kw) in enumerate(inputs):
        for w in W:
            cur[w[0]] = 0.0
        s.update(*a, **kw)
        for w in W:
            tot[w[0]][k] = min(tot[w[0]][k], cur[w[0]])
        if r == 0 and odo[k]:
            st = s.state
            sizes.append((len(st.map_keys), len(st.kinds) - len(st.map_keys), len(st.factors),
                          0 if st.prior is None else len(st.prior.keys)))
for h, name, plain in reversed(saved):
    setattr(h, name, plain)
sz = np.array(sizes)
print(f"skip={skip}: odometry-only {odo.sum()} of {n}; median map {np.median(sz[:,0])}, window states {np.median(sz[:,1])}, factors {np.median(sz[:,2])}, prior keys {np.median(sz[:,3])}")
for w in W:
    v = tot[w[0]][odo]
    print(f"{w[0]:28s} {1e3*np.median(v):.4f}")
