"""Thread-time wrappers around fold / admission parts; VP half OC map kept; median over
odometry-only steps of the per-step smallest of R replays (ms). Wrapper overhead included."""
import sys, time
import numpy as np
import profile_update as pu
from profile_update import load, record_updates, odometry_only
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother

pu.TIMED = (
    ("update", "swf_gtsam.window.smoother", "SlidingWindowSmoother", "update"),
    ("parse_factors", "swf_gtsam.window.admission", "", "parse_factors"),
    ("parse_values", "swf_gtsam.window.admission", "", "parse_values"),
    ("bind_state_kinds", "swf_gtsam.window.smoother", "", "bind_state_kinds"),
    ("begin", "swf_gtsam.window.state", "WindowState", "begin"),
    ("admit", "swf_gtsam.window.admission", "", "admit"),
    ("optimize", "swf_gtsam.window.solver", "", "optimize"),
    ("check_finite_state", "swf_gtsam.window.smoother", "", "check_finite_state"),
    ("marginalize", "swf_gtsam.window.marginalization", "", "marginalize"),
    ("  leaving_states", "swf_gtsam.window.marginalization", "", "leaving_states"),
    ("  split_leaving", "swf_gtsam.window.marginalization", "", "split_leaving"),
    ("  jacobian_points", "swf_gtsam.window.policies", "ObservabilityConstrainedPolicy", "jacobian_points"),
    ("  fold_priors", "swf_gtsam.window.marginalization", "", "fold_priors"),
    ("    carries_map", "swf_gtsam.window.marginalization", "", "carries_map"),
    ("    fold_keys", "swf_gtsam.window.marginalization", "", "fold_keys"),
    ("    fold", "swf_gtsam.window.marginalization", "", "fold"),
    ("      columns_in", "swf_gtsam.window.layout", "StateLayout", "columns_in"),
    ("      rows_on", "swf_gtsam.window.marginalization", "", "accumulate_row_subsets_on"),
    ("      add_to_mapped", "swf_gtsam.window.marginal_prior", "MarginalPrior", "add_to_mapped"),
    ("      add_to_mapped_delta", "swf_gtsam.window.marginal_prior", "MarginalPrior", "add_to_mapped_delta"),
    ("      schur_leading(no map)", "swf_gtsam.window.marginalization", "", "schur_complement_leading"),
    ("      fold_map", "swf_gtsam.window.map_conditional", "", "fold_map"),
    ("        schur_leading", "swf_gtsam.window.map_conditional", "", "schur_complement_leading"),
    ("        P.plus", "swf_gtsam.window.map_conditional", "MapCovariance", "plus"),
    ("  leave", "swf_gtsam.window.state", "WindowState", "leave"),
    ("commit", "swf_gtsam.window.state", "WindowState", "commit"),
)
policy = sys.argv[1] if len(sys.argv) > 1 else "oc"
R = int(sys.argv[2]) if len(sys.argv) > 2 else 3
import os
DATA = os.environ.get("DATA", "victoria-park")
stream = load(DATA, None)
config = WindowConfig() if DATA == "sim" else WindowConfig(map_size=None)
inputs, asked = record_updates(stream, policy, config)
odo = odometry_only(inputs)
n = len(inputs)
best = {}
for r in range(R):
    with pu.PhaseTimers(n) as timers:
        pu.replay(policy, config, inputs, asked, timers)
    for label, t in timers.total.items():
        best[label] = np.minimum(best[label], t) if label in best else t
    calls = dict(timers.calls)
tenth = n // 10
sel = np.ones(n, bool) if DATA == "sim" else odo
for label, t in best.items():
    t = t * 1e3
    if DATA == "sim":
        print(f"{label:28s} all {np.median(t):.4f}  mean {np.mean(t):.4f}  calls/step {calls[label]/n:.2f}")
        continue
    print(f"{label:28s} odo {np.median(t[odo]):.4f}  odo-first10 {np.median(t[:tenth][odo[:tenth]]):.4f}  odo-last10 {np.median(t[-tenth:][odo[-tenth:]]):.4f}  calls/step {calls[label]/n:.2f}")
