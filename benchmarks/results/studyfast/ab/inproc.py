"""The study's per-run task (montecarlo.simulate_and_score) with the options off / window_last+batch /
window_final+batch, alternated in one process, per arm the smallest process_time; BLAS one thread."""
import sys, time
from swf_gtsam.experiments import montecarlo
from swf_gtsam.experiments.montecarlo import ExperimentConfig
from swf_gtsam.experiments.parallel import single_blas_thread
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.simulation import SimulationConfig

runs = [int(r) for r in sys.argv[1].split(",")]
repeats = int(sys.argv[2])
steps = int(sys.argv[3]) if len(sys.argv) > 3 else 1000
arms = {"off": (), "last": ("batch", "window_last"), "final": ("batch", "window_final")}
base = ExperimentConfig(runs=1, seed=0, estimators=("batch", "std", "pl", "oc"), simulation=SimulationConfig(n_steps=steps))
import dataclasses
cfgs = {a: dataclasses.replace(base, window=WindowConfig(covariance_from_solve=o)) for a, o in arms.items()}
best = {(a, r): 1e9 for a in arms for r in runs}
with single_blas_thread():
    montecarlo.simulate_and_score(0, cfgs["off"])  # warm
    for rep in range(repeats):
        order = list(arms) if rep % 2 == 0 else list(arms)[::-1]
        for r in runs:
            for a in order:
                t0 = time.process_time()
                montecarlo.simulate_and_score(r, cfgs[a])
                best[(a, r)] = min(best[(a, r)], time.process_time() - t0)
for a in arms:
    tot = sum(best[(a, r)] for r in runs)
    print(f"{a:5s}: " + " ".join(f"run {r} {best[(a, r)]:.2f} s" for r in runs) + f"; total {tot:.2f} s ({tot / sum(best[('off', r)] for r in runs) - 1:+.1%} against off)")
