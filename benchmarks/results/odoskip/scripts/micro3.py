import timeit, numpy as np
from capture import capture
from swf_gtsam.window import admission, solver as SO, groups as G
s, inputs, k = capture()
st = s._state; kept = s._kept
a, kw = inputs[k]
work = st.begin()
factors = admission.parse_factors(a[0]); values = admission.parse_values(a[1])
admission.admit(work, factors, values, admission.parse_timestamps(a[2] if len(a) > 2 else kw.get("timestamps")), (), timestamps_required=False)
lay = kept.layout; added = max(values)
layout, rows = work.solve_layout_after(lay, added)
def t(name, f, n=3000):
    best = min(timeit.repeat(f, number=n, repeat=7)) / n
    print(f"{name:40s} {1e6*best:7.2f} us")
used = [g.backing[0].used for g, _ in kept.rows]
def reset():
    for (g, _), u in zip(kept.rows, used): g.backing[0].used = u
def eg():
    out = G.extend_groups(kept.rows, factors, layout); reset(); return out
t("extend_groups", eg)
t("reset", reset)
t("_by_signature", lambda: G._by_signature(factors))
fresh = G._by_signature(factors)
sig, members = next(iter(fresh.items()))
t("_stack_group", lambda: G._stack_group(members))
p3 = G._stack_group(members)
t("_finish_stack", lambda: G._finish_stack(sig, members, *p3))
stack = G._finish_stack(sig, members, *p3)
t("mask_tail x2", lambda: [G.mask_tail(m) for _, m in kept.rows])
for (g, m) in kept.rows:
    c, tail = G.mask_tail(m)
    issig = g.signature == sig
    def ap():
        out = G._appended(g, tail, stack if issig else None, layout); reset(); return out
    t(f"_appended {g.cls.__name__} {len(g.factors)} stack={issig}", ap)
    views = G._row_arrays(g)
    t("  _group_from_arrays", lambda: G._group_from_arrays(g, g.factors[tail:], g.robust[tail:], {n_: v[tail:] for n_, v in views.items()}, layout))
    kk = g.keys[tail:]
    t("  nodes", lambda: layout.nodes(kk))
    t("  FactorGroup only", lambda: G.FactorGroup(cls=g.cls, factors=g.factors, kinds=g.kinds, params=g.params, keys=g.keys, node=g.node, sqrt_information=g.sqrt_information, robust=g.robust, kernel=g.kernel, sig=g.sig))
t("signature sort", lambda: sorted({g.signature: 1 for g, _ in kept.rows}, key=G._signature_order))
