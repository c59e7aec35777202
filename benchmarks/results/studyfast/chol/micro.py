"""SuperLU (the batch's _factorize, ordering reused) vs sksparse_minimal's CHOLMOD on the batch's H."""
import sys, time
sys.path.insert(0, "/tmp/skm")
import numpy as np
from swf_gtsam import batch as bm
from swf_gtsam.experiments.parallel import single_blas_thread
from swf_gtsam.experiments.runner import WindowConfig, run_estimators
from swf_gtsam.simulation import SimulationConfig, simulate
from sksparse_minimal import SparseCholesky

seen = []
plain = bm.BatchMap._factorize
def rec(self, H):
    seen.append(H.copy())
    return plain(self, H)
bm.BatchMap._factorize = rec
with single_blas_thread():
    run_estimators(simulate(SimulationConfig(n_steps=1000, seed=0)), ["batch"], WindowConfig(), record_failures=False)
    bm.BatchMap._factorize = plain
    print(len(seen), "factorizations; last n =", seen[-1].shape[0], "nnz", seen[-1].nnz)
    t_lu = t_ch = 0.0
    clock = time.process_time
    worst = 0.0
    for H in seen:
        order = bm._ordering_of(H, bm._factorize(H))
        rhs = np.random.default_rng(0).standard_normal(H.shape[0])
        best_lu = best_ch = 1e9
        for _ in range(3):
            t0 = clock(); f = bm._factorize(H, order); x1 = f.solve(rhs); best_lu = min(best_lu, clock() - t0)
            t0 = clock(); c = SparseCholesky(H.tocsc()); x2 = c.solve_A(rhs); best_ch = min(best_ch, clock() - t0)
        t_lu += best_lu; t_ch += best_ch
        worst = max(worst, np.abs(x1 - x2).max() / np.abs(x1).max())
    print(f"SuperLU (ordering reused) {t_lu*1e3:.1f} ms total, CHOLMOD {t_ch*1e3:.1f} ms total, max rel diff of a solve {worst:.2e}")
