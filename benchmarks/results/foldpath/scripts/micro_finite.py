import timeit, numpy as np
from swf_gtsam.window.prior_kernels import finite_terms, all_finite
rng = np.random.default_rng(0)
A = rng.normal(size=(24, 24)); b = rng.normal(size=24); G = rng.normal(size=(134, 25))
old_w = lambda: bool(np.isfinite(A).all() and np.isfinite(b).all())
new_w = lambda: finite_terms(A, b)
old_m = lambda: old_w() and bool(np.isfinite(G).all())
new_m = lambda: new_w() and all_finite(G)
new_w(); new_m()
res = {k: [] for k in ("old_w", "new_w", "old_m", "new_m")}
for _ in range(7):
    for k, f in (("old_w", old_w), ("new_w", new_w), ("old_m", old_m), ("new_m", new_m)):
        res[k].append(timeit.timeit(f, number=20000) / 20000 * 1e6)
for k, v in res.items(): print(k, f"{min(v):.2f} us")
