"""sha256 of every per-step record of Victoria Park half, map all (the lockstep's configuration)."""
import hashlib, sys
import numpy as np
from swf_gtsam.datasets import load_victoria_park
from swf_gtsam.experiments.runner import WindowConfig, run_estimators
names = sys.argv[1].split(",")
stream = load_victoria_park(half=True, max_steps=int(sys.argv[2]) if len(sys.argv) > 2 else None)
records = run_estimators(stream, names, WindowConfig(map_size=None))
for name in names:
    r = records[name]
    h = hashlib.sha256()
    h.update(r.pose_estimates.tobytes()); h.update(r.pose_covariances.tobytes())
    for key in sorted(r.tracks):
        x, P = r.tracks[key]
        h.update(repr(key).encode()); h.update(np.asarray(x).tobytes()); h.update(np.asarray(P).tobytes())
    h.update(repr(r.marginalized).encode())
    for key in sorted(r.final_window or {}):
        x, P = r.final_window[key]
        h.update(np.asarray(x).tobytes()); h.update(np.asarray(P).tobytes())
    print("vp", name, h.hexdigest()[:16])
