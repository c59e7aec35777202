import time, numpy as np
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
layout.nodes(np.zeros(0, dtype=np.int64)) if False else None
used = [g.backing[0].used for g, _ in kept.rows]
def reset():
    for (g, _), u in zip(kept.rows, used): g.backing[0].used = u
def old():
    out = G.extend_groups(kept.rows, factors, layout); reset(); return out
def new():
    moved = SO._moved_rows(rows, len(lay.keys))
    out = G.extend_groups(kept.rows, factors, layout, moved=moved); reset(); return out
o, nn = old(), new()
for x, y in zip(o, nn):
    assert x.node.tobytes() == y.node.tobytes()
print("appended?", [g.backing is not None for g in o])
def ab(name, f_old, f_new, n=2000, r=21):
    best = [np.inf, np.inf]
    for i in range(r):
        for f in ((f_old, f_new) if i % 2 else (f_new, f_old)):
            t0 = time.thread_time()
            for _ in range(n): f()
            t = (time.thread_time() - t0) / n
            j = 0 if f is f_old else 1
            best[j] = min(best[j], t)
    print(f"{name:30s} old {1e6*best[0]:7.2f}  new {1e6*best[1]:7.2f} us")
ab("extend_groups", old, new)
g0 = kept.rows[0][0]
c, tail = G.mask_tail(kept.rows[0][1])
moved = SO._moved_rows(rows, len(lay.keys))
kk = g0.keys[tail:]
ab("nodes vs moved", lambda: layout.nodes(kk), lambda: G._moved_nodes(g0.node[tail:], moved, None, layout))
ab("_moved_rows", lambda: None, lambda: SO._moved_rows(rows, len(lay.keys)))
