"""Micro timings of the skip path's pieces at one odometry-only step of VP half (OC, map kept).

Usage: PYTHONPATH=.:benchmarks python micro.py [step_index_among_odometry_steps]
"""
import dataclasses, sys, timeit
import numpy as np
from profile_update import load, odometry_only, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window import admission, solver
from swf_gtsam.window.smoother import SlidingWindowSmoother
from swf_gtsam.window.state import check_finite_state
from swf_gtsam.window.odometry_shortcut import composed_pose, odometry_only_pose

which = int(sys.argv[1]) if len(sys.argv) > 1 else 800
config = WindowConfig(map_size=None)
inputs, _ = record_updates(load("victoria-park", 1800), "oc", config)
odo = np.flatnonzero(odometry_only(inputs))
k = odo[which]
cfg = dataclasses.replace(config.smoother_config("oc"), skip_solve_for_odometry=True)
s = SlidingWindowSmoother(config=cfg)
for a, kw in inputs[:k]:
    s.update(*a, **kw)
st = s.state
a, kw = inputs[k]
print("input types", [type(x).__name__ for x in a], list(kw))
def t(name, fn, n=2000):
    v = min(timeit.repeat(fn, number=n, repeat=5)) / n
    print(f"{name:40s} {1e6*v:8.2f} us")
t("parse_factors", lambda: admission.parse_factors(a[0]))
t("parse_values", lambda: admission.parse_values(a[1]))
t("begin", lambda: st.begin())
t("solve_layout", lambda: st.solve_layout())
lay = st.solve_layout()
t("solve_layout+index", lambda: st.solve_layout().index)
t("stack (fresh layout)", lambda: st.solve_layout().stack(st.estimate))
t("stack (same layout)", lambda: lay.stack(st.estimate))
t("split zeros", lambda: lay.split(np.zeros(lay.size)))
t("check_finite_state", lambda: check_finite_state(st, "x"))
t("check_finite_state priors", lambda: check_finite_state(st, "x", estimates=False))
f = admission.parse_factors(a[0])[0]
p = st.estimate[int(f.keys[0])]
t("composed_pose", lambda: composed_pose(p, f.u_measured))
t("solve_prior", lambda: st.solve_prior())
pr = st.solve_prior()
x = lay.stack(st.estimate)
t("cost_at (same layout)", lambda: pr.cost_at(lay, x))
t("cost_at (fresh layout)", lambda: pr.cost_at(st.solve_layout(), x))
t("fresh layout nodes", lambda: st.solve_layout().nodes(np.array(lay.keys)))
print("prior keys", len(pr.keys), "layout", len(lay.keys), "map", len(st.map_keys))
from swf_gtsam.window.layout import StateLayout
keys, kinds = lay.keys, lay.kinds
t("StateLayout()", lambda: StateLayout(keys, kinds))
t("StateLayout()._sorted", lambda: StateLayout(keys, kinds)._sorted)
t("StateLayout()._kind_data", lambda: StateLayout(keys, kinds)._kind_data)
t("StateLayout().offsets", lambda: StateLayout(keys, kinds).offsets)
ka = np.array(keys)
t("StateLayout().nodes", lambda: StateLayout(keys, kinds).nodes(ka))
t("same layout nodes", lambda: lay.nodes(ka))
t("poses_oldest_first", lambda: st.poses_oldest_first())
from swf_gtsam.window import odometry_shortcut as osc
facs = admission.parse_factors(a[0]); vals = admission.parse_values(a[1])
w = st.begin()
offs = admission.admit(w, facs, vals, admission.parse_timestamps(kw.get("timestamps", a[2] if len(a) > 2 else None)), [], timestamps_required=False)
hb = set(w.held_out)
t("odometry_only_pose", lambda: osc.odometry_only_pose(w, facs, vals, offs, hb))
t("composed_pose(fast)", lambda: osc.composed_pose(w.estimate[int(facs[0].keys[0])], facs[0].u_measured))
t("composed_pose_reference", lambda: osc.composed_pose_reference(w.estimate[int(facs[0].keys[0])], facs[0].u_measured))
