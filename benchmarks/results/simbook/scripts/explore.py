import sys, collections
sys.path.insert(0, "benchmarks")
from profile_update import load, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
from swf_gtsam.window import admission
import numpy as np
stream = load("sim", 400)
cfg = WindowConfig()
inputs, asked = record_updates(stream, "oc", cfg)
a, kw = inputs[100]
print(type(a[0]), len(a[0]), [type(f).__name__ for f in a[0]][:5], type(a[1]), kw.keys(), len(a))
print(a[1] if not hasattr(a[1], 'keys') else list(a[1].keys())[:5])
sm = SlidingWindowSmoother(config=cfg.smoother_config("oc"))
held = []; nfac=[]; nkinds=[]; touching=[]
orig = admission.update_held_out
def uho(st):
    held.append(len(st.held_out)); nfac.append(len(st.factors)); nkinds.append(len(st.kinds))
    touching.append(sum(1 for f in st.factors.values() if not st.held_out.isdisjoint(f.keys)))
    return orig(st)
admission.update_held_out = uho
for a, kw in inputs:
    sm.update(*a, **kw)
print("held", np.mean(held), np.percentile(held,[0,50,100]), "nfac", np.mean(nfac), "kinds", np.mean(nkinds), "touching", np.mean(touching))
st = sm.state
print(collections.Counter(type(f).__name__ for f in st.factors.values()))
print(len(st.map_keys), len(st.held_out), len(st.kinds))
