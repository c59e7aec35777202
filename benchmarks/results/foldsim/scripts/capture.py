"""Capture the arguments of schur_complement_leading calls in a sim (or VP) OC run."""
import os, pickle, sys
sys.path.insert(0, "/work/wt/foldsim/benchmarks")
import numpy as np
from profile_update import load, record_updates
from swf_gtsam.experiments.runner import WindowConfig
import swf_gtsam.window.marginal_prior as MP
import swf_gtsam.window.marginalization as M
DATA = os.environ.get("DATA", "sim")
calls = []
plain = MP.schur_complement_leading
def wrapped(H, g, n_m, *, with_covariance):
    calls.append((H.copy(), g.copy(), n_m, with_covariance))
    return plain(H, g, n_m, with_covariance=with_covariance)
M.schur_complement_leading = wrapped
import swf_gtsam.window.map_conditional as MC
MC.schur_complement_leading = wrapped
stream = load(DATA, 400 if DATA == "sim" else 1500)
config = WindowConfig() if DATA == "sim" else WindowConfig(map_size=None)
record_updates(stream, "oc", config)
print(len(calls), {(c[0].shape[0], c[2]) for c in calls[:50]})
pickle.dump(calls, open(f"/work/studies/s19/foldsim/schur_calls_{DATA}.pkl", "wb"))
