"""The loop-closure move against each policy's prior: turn the window's poses, keep the map.

Runs seed S to step K (std and inv in lockstep), then for the final marginal priors (map
included) evaluates 2 (Q(x(u)) - Q(x(0))) where x(u) turns every pose of the prior by u about
the anchor's position (inv's centre) and leaves every landmark where it is. The same
information in two charts: a difference beyond a quadratic in u is the chart's curvature.
"""
import sys
import numpy as np
from swf_gtsam.experiments import runner
from swf_gtsam.experiments.runner import WindowConfig, run_estimators
from swf_gtsam.simulation import SimulationConfig, simulate
from swf_gtsam.window.map import parse_map_size
from swf_gtsam.geometry import rotation

seed, K = int(sys.argv[1]), int(sys.argv[2])
stream = simulate(SimulationConfig(seed=seed, n_steps=K))
made = {}
make = runner.make_smoother
def hook(policy, cfg):
    sm = make(policy, cfg); made[policy] = sm; return sm
runner.make_smoother = hook
run_estimators(stream, ["std", "inv"], WindowConfig(map_size=parse_map_size("all")), record_failures=False)
inv = made["inv"].state
c = np.asarray(inv.estimate[inv.prior.anchor], dtype=float)[:2]  # turn about the anchor pose
print("inv prior: anchor", inv.prior.anchor, "centre", inv.prior.centre, "turned about", c, "states", len(inv.prior.keys), "map", len(inv.map_keys))
def turned(est, keys, u):
    out = {}
    for k in keys:
        x = np.array(est[k], dtype=float)
        if x.size == 3:
            x[:2] = c + rotation(u) @ (x[:2] - c); x[2] += u
        out[k] = x
    return out
for name in ("std", "inv"):
    st = made[name].state
    p = st.prior
    q0 = p.linearize({k: st.estimate[k] for k in p.keys}, local=False)[2]
    row = []
    for u in (-0.1, -0.05, -0.02, 0.02, 0.05, 0.1):
        q = p.linearize(turned(st.estimate, p.keys, u), local=False)[2]
        row.append(2 * (q - q0))
    lev = [np.linalg.norm(np.asarray(st.estimate[k])[:2] - c) for k in p.keys if len(st.estimate[k]) == 2]
    print(f"{name}: poses {sum(len(st.estimate[k]) == 3 for k in p.keys)}, landmarks {len(lev)} (lever median {np.median(lev):.1f} m, max {max(lev):.1f}); 2 dQ at u = -0.1 -0.05 -0.02 0.02 0.05 0.1:", " ".join(f"{r:9.1f}" for r in row))
