"""The batch re-solves' iterations: fresh factorizations, chord steps and their sizes."""
import numpy as np
from swf_gtsam import batch as bm
from swf_gtsam.experiments.parallel import single_blas_thread
from swf_gtsam.experiments.runner import WindowConfig, run_estimators
from swf_gtsam.simulation import SimulationConfig, simulate

log = []
plain_step, plain_fact = bm._step, bm.BatchMap._factorize
def step(lu, g):
    dx, w = plain_step(lu, g); log.append(("s", w)); return dx, w
def fact(self, H):
    log.append(("F", 0.0)); return plain_fact(self, H)
plain_opt = bm.BatchMap.optimize
def opt(self):
    log.append(("|", 0.0)); return plain_opt(self)
bm._step, bm.BatchMap._factorize, bm.BatchMap.optimize = step, fact, opt
with single_blas_thread():
    run_estimators(simulate(SimulationConfig(n_steps=1000, seed=0)), ["batch"], WindowConfig(), record_failures=False)
solves = []
for kind, w in log:
    if kind == "|": solves.append([])
    else: solves[-1].append(kind if kind == "F" else f"{w:.0e}")
for s in solves[::5]:
    print(" ".join(s))
print("fresh factorizations per solve:", np.mean([s.count("F") for s in solves]), "steps per solve:", np.mean([len(s) - s.count("F") for s in solves]))
