import sys, time
sys.path.insert(0, "/work/studies/s19/simbook/scripts")
import numpy as np
from capture import capture, restore
from swf_gtsam.window import groups as G
calls, _, _ = capture()
def timeit(fn, reps=5):
    best = []
    for c in calls[50:]:
        b = np.inf
        for _ in range(reps):
            restore(c[3]); t0 = time.perf_counter(); fn(c); t = time.perf_counter() - t0
            b = min(b, t)
        best.append(b)
    return 1e6 * np.median(best)
print("extend_groups", timeit(lambda c: G.extend_groups(c[0], c[1], c[2])))
print("mask_tail x", timeit(lambda c: [G.mask_tail(m) for _, m in c[0]]))
print("by_sig", timeit(lambda c: G._by_signature(c[1])))
def stack(c):
    for sig, m in G._by_signature(c[1]).items():
        G._finish_stack(sig, m, *G._stack_group(m))
print("stack new", timeit(stack))
def stackonly(c):
    for sig, m in G._by_signature(c[1]).items():
        G._stack_group(m)
print("  _stack_group", timeit(stackonly))
def nodes(c):
    for g in c[4]:
        c[2].nodes(g.keys)
print("nodes of old keys (all rows)", timeit(nodes))
def flat(c):
    for g, m in c[0]:
        np.flatnonzero(m)
print("flatnonzero", timeit(flat))
def facts(c):
    for g, m in c[0]:
        i = np.flatnonzero(m)
        [g.factors[j] for j in i.tolist()]
print("factor list", timeit(facts))
def takes(c):
    for g, m in c[0]:
        i = np.flatnonzero(m)
        for a in G._row_arrays(g).values():
            a[i]
print("takes", timeit(takes))
def fg(c):
    for g in c[4]:
        G.FactorGroup(cls=g.cls, factors=g.factors, kinds=g.kinds, params=g.params, keys=g.keys, node=g.node, sqrt_information=g.sqrt_information, robust=g.robust, kernel=g.kernel, sig=g.sig)
print("FactorGroup ctor", timeit(fg))

def bufd(c):
    for g in c[4]:
        G._buffered(G._row_arrays(g), len(g.factors))
print("_buffered", timeit(bufd))
def concat(c):
    for g in c[4]:
        for a in G._row_arrays(g).values():
            np.concatenate([a, a[:3]])
print("concats", timeit(concat))
