"""``swf-gtsam simulate ...`` that also counts how the windows' updates end (issue 19).

Usage (from the checkout, --jobs 1 so every run is in this process):
    PYTHONPATH=. python benchmarks/results/inv_update_cap/count_updates.py COUNTS.json simulate ...
Runs the command unchanged (the wrapper only reads each ``UpdateResult``; the warm-up's updates
are not counted) and writes per window policy: updates, solved (not skipped) updates, mean
iterations, updates ended converged, ended by ``max_update_step``, ended unconverged.
"""

import json
import sys
from collections import defaultdict

from swf_gtsam.cli import main
from swf_gtsam.experiments import montecarlo
from swf_gtsam.window import SlidingWindowSmoother

counts: dict = defaultdict(lambda: defaultdict(int))
active = [True]
real_update = SlidingWindowSmoother.update
real_warm_up = montecarlo.run_warm_up


def update(self, *args, **kwargs):
    r = real_update(self, *args, **kwargs)
    if active[0]:
        c = counts[self.config.linearization.value]
        c["updates"] += 1
        c["solved"] += not r.solve_skipped
        c["iterations"] += r.iterations
        c["converged"] += bool(r.converged)
        c["stopped_by_update_cap"] += r.stop_rule == "max_update_step"
        c["unconverged"] += not r.converged
    return r


def warm_up(*args, **kwargs):
    active[0] = False
    try:
        return real_warm_up(*args, **kwargs)
    finally:
        active[0] = True


SlidingWindowSmoother.update = update
montecarlo.run_warm_up = warm_up
code = main(sys.argv[2:])
out = {}
for policy, c in counts.items():
    n = c["updates"]
    out[policy] = {
        **c,
        "mean_iterations": c["iterations"] / n,
        "unconverged_fraction": c["unconverged"] / n,
        "update_cap_fraction": c["stopped_by_update_cap"] / n,
    }
with open(sys.argv[1], "w") as f:
    json.dump(out, f, indent=1)
print(json.dumps(out, indent=1))
sys.exit(code)
