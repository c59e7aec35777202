"""The batch covariance call's parts: H at the final estimate, the factorization, the solves."""
import time
import numpy as np
from swf_gtsam import batch as bm
from swf_gtsam.experiments.parallel import single_blas_thread
from swf_gtsam.experiments.runner import WindowConfig, run_estimators
from swf_gtsam.simulation import SimulationConfig, simulate
from swf_gtsam.window.linear_system import accumulate_sparse

acc = {"system": 0.0, "hessian_only": 0.0, "factor": 0.0, "solve": 0.0, "calls": 0}
plain = bm.BatchMap.marginal_covariances
def timed(self, keys):
    clock = time.process_time
    layout, groups, pattern = self._layout_groups()
    x = layout.stack(self.estimate)
    t0 = clock(); H = self._system(x)[0]; acc["system"] += clock() - t0
    t0 = clock(); f = self._factorize(H); acc["factor"] += clock() - t0
    self._factor = f
    t0 = clock(); out = plain(self, keys); acc["solve"] += clock() - t0
    acc["calls"] += 1
    return out
bm.BatchMap.marginal_covariances = timed
with single_blas_thread():
    run_estimators(simulate(SimulationConfig(n_steps=1000, seed=0)), ["batch"], WindowConfig(), record_failures=False)
print({k: (round(v * 1e3, 1) if k != "calls" else v) for k, v in acc.items()}, "ms total per run")
