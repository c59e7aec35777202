"""Seed 0, cap 2: which updates converge, per policy (a check of convergence_counts.md)."""
from swf_gtsam.experiments.runner import WindowConfig, run_smoother
from swf_gtsam.simulation import SimulationConfig, simulate
from swf_gtsam.window import SlidingWindowSmoother

log = []
real = SlidingWindowSmoother.update
SlidingWindowSmoother.update = lambda self, *a, **k: log.append(real(self, *a, **k)) or log[-1]
stream = simulate(SimulationConfig(seed=0))
pat = {}
for policy in ("std", "oc"):
    log.clear()
    run_smoother(stream, policy, WindowConfig(iterations=2))
    pat[policy] = [r.converged for r in log]
    print(policy, sum(pat[policy]), [r.iterations for r in log[:12]], [round(r.error, 6) for r in log[100:104]])
print("same pattern:", pat["std"] == pat["oc"], "differing updates:", sum(a != b for a, b in zip(pat["std"], pat["oc"])))
