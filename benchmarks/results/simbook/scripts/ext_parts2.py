import sys, time
sys.path.insert(0, "/work/studies/s19/simbook/scripts")
import numpy as np
from capture import capture, restore
from swf_gtsam.window import groups as G
calls, _, _ = capture()
sub = calls[50:]
def timeit(fn, reps=7):
    best = np.full(len(sub), np.inf)
    for _ in range(reps):
        for i, c in enumerate(sub):
            restore(c[3]); t0 = time.perf_counter(); fn(c); t = time.perf_counter() - t0
            best[i] = min(best[i], t)
    return 1e6 * np.median(best)
print("extend_groups", timeit(lambda c: G.extend_groups(c[0], c[1], c[2])))
def stack(c):
    for sig, m in G._by_signature(c[1]).items():
        G._finish_stack(sig, m, *G._stack_group(m))
print("stack new", timeit(stack))
def stackp(c):
    for sig, m in G._by_signature(c[1]).items():
        G.stack_parameters(m)
print("  stack_parameters", timeit(stackp))
def stacks(c):
    for sig, m in G._by_signature(c[1]).items():
        np.array([f.noise.sqrt_information for f in m])
print("  sqrt", timeit(stacks))
def stackk(c):
    for sig, m in G._by_signature(c[1]).items():
        np.array([f.keys for f in m], dtype=np.int64).reshape(len(m), -1)
print("  keys", timeit(stackk))
def kin(c):
    for sig, m in G._by_signature(c[1]).items():
        p = G.stack_parameters(m)
        sig[0].kernel_inputs(p, sig[2])
print("  stack_parameters+kernel_inputs", timeit(kin))
# gather alone (bearing) and append alone (odometry)
def gath(c):
    for g, m in c[0]:
        if G.mask_tail(m)[1] < 0:
            G._gathered(g, [(g, m)], c[2])
print("gather kept (no new)", timeit(gath))
def nodes(c):
    for g in c[4]:
        c[2].nodes(g.keys)
print("nodes (all groups)", timeit(nodes))
def ctor(c):
    for g in c[4]:
        G._group_from_arrays(g, g.factors, g.robust, G._row_arrays(g), c[2])
print("_group_from_arrays (all groups, incl nodes)", timeit(ctor))
import itertools
bear = [(g, m) for c in sub for g, m in c[0] if G.mask_tail(m)[1] < 0]
def T2(fn, reps=7):
    best = np.full(len(bear), np.inf)
    for _ in range(reps):
        for i, (g, m) in enumerate(bear):
            t0 = time.perf_counter(); fn(g, m); t = time.perf_counter() - t0
            best[i] = min(best[i], t)
    return 1e6 * np.median(best)
print("rows", np.median([len(g.factors) for g, m in bear]))
print("gather", T2(lambda g, m: G._gathered(g, [(g, m)], sub[0][2]) if False else None))
def comp(g, m):
    n = int(np.count_nonzero(m))
    for a in G._row_arrays(g).values():
        buf = np.empty((2 * n + 16,) + a.shape[1:], dtype=a.dtype)
        a.compress(m, axis=0, out=buf[:n])
print("5 x empty+compress", T2(comp))
def lists(g, m):
    ml = m.tolist()
    list(itertools.compress(g.factors, ml))
print("factor list", T2(lists))
def nd(g, m):
    sub[0][2]
print("row_arrays", T2(lambda g, m: G._row_arrays(g)))
