import timeit, copy
from capture import capture
import swf_gtsam.window.solver as SO, swf_gtsam.window.groups as G
from swf_gtsam.window.layout import StateLayout
s, inputs, k = capture()
st = s._state; kept = s._kept
print("kept layout", len(kept.layout.keys))
def t(name, f, n=2000):
    best = min(timeit.repeat(f, number=n, repeat=5)) / n
    print(f"{name:40s} {1e6*best:7.2f} us")
# the next step's skip path pieces, on a begin() copy
a, kw = inputs[k]
work = st.begin()
from swf_gtsam.window import admission
factors = admission.parse_factors(a[0]); values = admission.parse_values(a[1])
lay = kept.layout
added = max(values)  # the new pose key
admission.admit(work, factors, values, admission.parse_timestamps(a[2] if len(a) > 2 else kw.get("timestamps")), (), timestamps_required=False)
after = work.solve_layout_after(lay, added)
print(after is not None)
t("solve_layout_after", lambda: work.solve_layout_after(lay, added))
layout, rows = after
t("StateLayout(keys,kinds)", lambda: StateLayout(layout.keys, layout.kinds))
t("_stacked_after", lambda: SO._stacked_after(layout, rows, kept.x_hat, work.estimate, added))
t("zero_delta", lambda: SO.zero_delta(layout))
g0 = kept.rows[0][0]
gk = g0.keys[kept.rows[0][1]]
def fresh_nodes():
    L = StateLayout(layout.keys, layout.kinds); return L.nodes(gk)
t("fresh layout + nodes(group keys)", fresh_nodes)
t("layout.nodes(group keys) warm", lambda: layout.nodes(gk))
sp = work.solve_prior()
x_hat = SO._stacked_after(layout, rows, kept.x_hat, work.estimate, added)
groups = SO.solve_groups(work, layout, work.solve_factors(), None, kept, factors)
t("window_error", lambda: SO.window_error(work, layout, groups, x_hat, sp))
t("window_error groups only", lambda: SO.window_error(work, layout, groups, x_hat, None))
t("cost_at warm", lambda: sp.cost_at(layout, x_hat))
def cold():
    sp.__dict__.pop("_flat", None); sp.__dict__.pop("_layout_rows", None); return sp.cost_at(layout, x_hat)
t("cost_at cold", cold)
def cold_flat():
    sp.__dict__.pop("_flat", None); return sp._flat
t("_flat", cold_flat)
t("solve_prior", lambda: work.solve_prior())
from swf_gtsam.window.policies import policy_for
pol = policy_for("oc")
t("components", lambda: pol.components(len(layout.keys), [g.node for g in groups]))
labels = pol.components(len(layout.keys), [g.node for g in groups])
t("jacobian_points", lambda: pol.jacobian_points(x_hat, sp, layout, labels))
import swf_gtsam.window.state as S
t("check_finite_state new pose", lambda: S.check_finite_state(work, "x", keys=(added,), priors=False))
t("check_finite_state after marg (priors)", lambda: S.check_finite_state(work, "x", estimates=False))
t("begin", lambda: st.begin())
t("solve_factors", lambda: work.solve_factors())
t("dropped slot scan", lambda: [s_ for s_, f in work.factors.items() if 5 in f.keys])

t("mask_tail", lambda: G.mask_tail(kept.rows[0][1]))
t("FactorGroup via _group_from_arrays", lambda: G._group_from_arrays(g0, g0.factors, g0.robust, G._row_arrays(g0), layout))
t("_row_arrays", lambda: G._row_arrays(g0))
t("_by_signature(new)", lambda: G._by_signature(factors))
def stack():
    fresh = G._by_signature(factors)
    for sig, members in fresh.items():
        G._finish_stack(sig, members, *G._stack_group(members))
t("stack new", stack)
print([ (type(g).__name__, len(g.factors), m.sum()) for g, m in kept.rows])
