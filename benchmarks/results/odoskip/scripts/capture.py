"""Replay VP half (OC, map kept, skip on) to an odometry-only step after STEP; return the smoother,
the inputs and the index of that step (for micro-benchmarks of the skipped step's pieces)."""
import dataclasses, sys
import numpy as np
from profile_update import load, odometry_only, record_updates
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother

def capture(step=2500, skip=True):
    config = WindowConfig(map_size=None)
    inputs, _ = record_updates(load("victoria-park", None), "oc", config)
    odo = odometry_only(inputs)
    cfg = dataclasses.replace(config.smoother_config("oc"), skip_solve_for_odometry=skip)
    s = SlidingWindowSmoother(config=cfg)
    k = 0
    while True:
        a, kw = inputs[k]
        if k >= step and odo[k]:
            return s, inputs, k
        s.update(*a, **kw)
        k += 1
