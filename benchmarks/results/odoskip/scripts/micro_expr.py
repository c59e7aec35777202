"""Old vs new expressions on a captured VP state (thread time, alternated, min)."""
import time, operator, itertools, numpy as np
from itertools import compress, repeat
from capture import capture
import swf_gtsam.window.state as S
s, inputs, k = capture()
st = s._state
def ab(name, f_old, f_new, n=3000, r=21):
    a, b = f_old(), f_new()
    if isinstance(a, dict):
        assert list(a) == list(b) and all(np.asarray(a[x]).tobytes() == np.asarray(b[x]).tobytes() for x in a), name
    elif a is not None:
        assert a == b, name
    best = [np.inf, np.inf]
    for i in range(r):
        for f in ((f_old, f_new) if i % 2 else (f_new, f_old)):
            t0 = time.thread_time()
            for _ in range(n): f()
            t = (time.thread_time() - t0) / n
            j = 0 if f is f_old else 1
            best[j] = min(best[j], t)
    print(f"{name:34s} old {1e6*best[0]:7.2f}  new {1e6*best[1]:7.2f} us")
gone = st.solve_layout().keys[0]
keys_of = operator.attrgetter("keys")
F = st.factors
ab("dropped slots", lambda: [x for x, f in F.items() if gone in f.keys],
   lambda: list(compress(F, map(operator.contains, map(keys_of, F.values()), repeat(gone)))))
lay = st.solve_layout(); mk = st.map_keys
ab("map entered", lambda: tuple(sorted(x for x in lay.keys if x in mk)), lambda: tuple(sorted(filter(mk.__contains__, lay.keys))))
est = st.estimate; wk = tuple(x for x in lay.keys[1:])
copy = operator.methodcaller("copy")
ab("expansion copies", lambda: {x: est[x].copy() for x in wk}, lambda: dict(zip(wk, map(copy, map(est.__getitem__, wk)))))
pe = dict(est)
ab("prior estimates", lambda: {x: pe[x] for x in wk}, lambda: dict(zip(wk, map(pe.__getitem__, wk))))
kinds = st.kinds
ab("kinds tuple", lambda: tuple(kinds[x] for x in wk), lambda: tuple(map(kinds.__getitem__, wk)))
key = lay.keys[-1]
ab("finite one key", lambda: S.check_finite_state(st, "x", keys=(key,), priors=False), lambda: S.check_finite_state(st, "x", keys=(key,), priors=False))
ab("begin", lambda: st.copy(), lambda: st.copy())
ab("set copy held", lambda: set(st.held_out), lambda: set(st.held_out))
