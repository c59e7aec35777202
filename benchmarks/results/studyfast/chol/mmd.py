"""How the batch's SuperLU time splits: the first factorization per pattern (MMD order) vs the
ones with the order reused; and an order carried over from the previous pattern (new states last)."""
import sys, time
import numpy as np, scipy.sparse.linalg
from swf_gtsam import batch as bm
from swf_gtsam.experiments.parallel import single_blas_thread
from swf_gtsam.experiments.runner import WindowConfig, run_estimators
from swf_gtsam.simulation import SimulationConfig, simulate

calls = []
plain = bm._factorize
def rec(H, ordering=None):
    t0 = time.process_time(); f = plain(H, ordering); calls.append((ordering is None, time.process_time() - t0, H.copy() if ordering is None else None))
    return f
bm._factorize = rec
with single_blas_thread():
    run_estimators(simulate(SimulationConfig(n_steps=1000, seed=0)), ["batch"], WindowConfig(), record_failures=False)
bm._factorize = plain
first = [c for c in calls if c[0]]; rest = [c for c in calls if not c[0]]
print(f"{len(first)} MMD factorizations {sum(c[1] for c in first)*1e3:.0f} ms, {len(rest)} with the order reused {sum(c[1] for c in rest)*1e3:.0f} ms")
# carried order: previous pattern's perm with new columns appended
clock = time.process_time
t_mmd = t_car = 0.0; fill_mmd = fill_car = 0
prev_perm = None
for _, _, H in first:
    n = H.shape[0]
    best = 1e9
    for _ in range(3):
        t0 = clock(); lu = scipy.sparse.linalg.splu(H, permc_spec="MMD_AT_PLUS_A", **bm._SPLU_OPTIONS); best = min(best, clock() - t0)
    t_mmd += best; fill_mmd += lu.L.nnz
    perm = np.argsort(lu.perm_c)
    if prev_perm is not None:
        carried = np.concatenate([prev_perm, np.arange(prev_perm.size, n)])
        P = H[carried][:, carried].tocsc()
        best = 1e9
        for _ in range(3):
            t0 = clock(); lu2 = scipy.sparse.linalg.splu(P, permc_spec="NATURAL", **bm._SPLU_OPTIONS); best = min(best, clock() - t0)
        t_car += best; fill_car += lu2.L.nnz
    else:
        t_car += best; fill_car += lu.L.nnz
    prev_perm = perm
print(f"first factorizations: MMD {t_mmd*1e3:.0f} ms (L nnz {fill_mmd}), carried order {t_car*1e3:.0f} ms (L nnz {fill_car})")
