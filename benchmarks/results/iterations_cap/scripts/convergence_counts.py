"""Per update: how the windows' solves end with the default cap and with 1 and 2 iterations.

Runs the paper's simulation (seeds 0..N-1, 1000 steps) through run_smoother per policy and
cap, wrapping SlidingWindowSmoother.update to read each UpdateResult. Prints per (policy, cap):
updates, mean iterations, share of updates that ended converged, share that stopped at the
cap unconverged.
Usage: PYTHONPATH=. python (from the checkout) convergence_counts.py N
"""
import sys

from swf_gtsam.experiments.runner import WindowConfig, run_smoother
from swf_gtsam.simulation import SimulationConfig, simulate
from swf_gtsam.window import SlidingWindowSmoother

log = []
real = SlidingWindowSmoother.update


def update(self, *a, **k):
    r = real(self, *a, **k)
    log.append(r)
    return r


SlidingWindowSmoother.update = update
n = int(sys.argv[1])
print("| policy | cap | updates | mean iterations | mean linear solves | converged | stopped at the cap unconverged |")
print("|---|---|---|---|---|---|---|")
for policy in ("std", "oc"):
    for cap in (10, 2, 1):
        log.clear()
        for seed in range(n):
            run_smoother(simulate(SimulationConfig(seed=seed)), policy, WindowConfig(iterations=cap))
        u = len(log)
        it = sum(r.iterations for r in log) / u
        ls = sum(r.intermediate_steps for r in log) / u
        conv = sum(r.converged for r in log) / u
        atcap = sum((not r.converged) and r.iterations == cap for r in log) / u
        print(f"| {policy} | {cap} | {u} | {it:.3f} | {ls:.3f} | {100*conv:.1f}% | {100*atcap:.1f}% |", flush=True)
