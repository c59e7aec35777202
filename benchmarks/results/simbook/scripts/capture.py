"""Capture the sim OC run's extend_groups inputs (with buffer ends) for micro timings."""
import sys
sys.path.insert(0, "benchmarks")
import numpy as np
from profile_update import load, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother
from swf_gtsam.window import groups, solver

def capture(steps=400, data="sim", policy="oc"):
    stream = load(data, steps)
    cfg = WindowConfig() if data == "sim" else WindowConfig(map_size=None)
    inputs, asked = record_updates(stream, policy, cfg)
    orig = solver.extend_groups
    calls = []
    def ext(kept, new, layout):
        useds = [(g.backing[0], g.backing[0].used) if g.backing is not None else None for g, _ in kept]
        out = orig(kept, new, layout)
        calls.append((list(kept), list(new), layout, useds, out))
        return out
    solver.extend_groups = ext
    try:
        sm = SlidingWindowSmoother(config=cfg.smoother_config(policy))
        for a, kw in inputs:
            sm.update(*a, **kw)
    finally:
        solver.extend_groups = orig
    return calls, inputs, cfg

def restore(useds):
    for u in useds:
        if u is not None:
            u[0].used = u[1]
