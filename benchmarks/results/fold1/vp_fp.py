"""sha256 of every step's estimate and marginal prior on Victoria Park's first half (map kept or not).

usage: vp_fp.py MAP_SIZE POLICIES [STEPS] [OPTION...]  (PYTHONPATH=<tree>:<tree>/benchmarks)
"""

import dataclasses
import hashlib
import sys

sys.path.insert(0, "benchmarks")
import numpy as np
from profile_update import load, record_updates

from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother


def prior_bytes(p):
    out = []
    if p is None:
        return [b"none"]
    w = getattr(p, "window", None)
    if w is not None:
        out += prior_bytes(w)
        out += [
            np.asarray(p.map_keys, dtype=np.int64).tobytes(),
            p.map_point.tobytes(),
            p.gain.tobytes(),
            p.covariance.base.tobytes(),
        ]
        out += [u.tobytes() + c.tobytes() for u, c in p.covariance.terms]
        return out
    out += [
        np.asarray(p.keys, dtype=np.int64).tobytes(),
        np.ascontiguousarray(p.information).tobytes(),
        p.gradient.tobytes(),
        np.float64(p.constant).tobytes(),
    ]
    out += [
        np.asarray(p.expansion_point[k]).tobytes() + np.asarray(p.prior_estimates[k]).tobytes()
        for k in p.keys
    ]
    return out


map_size = None if sys.argv[1] == "all" else int(sys.argv[1])
policies = sys.argv[2].split(",")
steps = int(sys.argv[3]) if len(sys.argv) > 3 else None
options = sys.argv[4:]
stream = load("victoria-park", steps)
config = WindowConfig(map_size=map_size)
for policy in policies:
    inputs, _ = record_updates(stream, policy, config)
    cfg = dataclasses.replace(config.smoother_config(policy), **{o: True for o in options})
    s = SlidingWindowSmoother(config=cfg)
    h = hashlib.sha256()
    for a, kw in inputs:
        r = s.update(*a, **kw)
        st = s._state
        for k in sorted(st.estimate):
            h.update(np.int64(k).tobytes())
            h.update(np.asarray(st.estimate[k]).tobytes())
        for b in prior_bytes(st.prior):
            h.update(b)
        h.update(repr((r.marginalized_keys, r.intermediate_steps)).encode())
    print(policy, map_size, len(inputs), h.hexdigest()[:16], flush=True)
