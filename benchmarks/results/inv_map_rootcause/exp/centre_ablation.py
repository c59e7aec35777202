"""Ablation: inv's centre at the centroid of the kept states (map included) instead of the anchor.

Runs benchmarks/diagnose_inv.py's main with InvariantPolicy.fold_frame patched.
"""
import sys
import numpy as np
sys.path.insert(0, "/work/wt/invmap/benchmarks")
from swf_gtsam.window import invariant
from swf_gtsam.window.invariant import InvariantFrame

def fold_frame(self, st, x_m):
    leaving = set(x_m)
    staying = [k for k in st.poses_oldest_first() if k not in leaving]
    if not staying:
        return InvariantFrame(None, (0.0, 0.0))
    pts = [np.asarray(v, dtype=float)[:2] for k, v in st.estimate.items() if k not in leaving]
    c = np.mean(pts, axis=0)
    return InvariantFrame(staying[0], (float(c[0]), float(c[1])))

invariant.InvariantPolicy.fold_frame = fold_frame
import diagnose_inv
diagnose_inv.main()
