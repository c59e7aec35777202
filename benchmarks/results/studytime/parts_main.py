# ad-hoc timers of the study task, run from a checkout: PYTHONPATH=. python parts_main.py [RUN] (the script expects benchmarks/ below the current directory)
import sys, time, dataclasses
sys.path.insert(0, 'benchmarks')
from collections import defaultdict
from profile_study import timed
from swf_gtsam.experiments import montecarlo, runner
from swf_gtsam.simulation import SimulationConfig
from swf_gtsam import batch, front_end, dead_reckoning, initialization
from swf_gtsam.window import diagnostics, smoother
import scipy.stats._distn_infrastructure as di
PARTS = (
 ("batch optimize", batch.BatchMap, "optimize"),
 ("batch layout_groups", batch.BatchMap, "_layout_groups"),
 ("batch _system", batch.BatchMap, "_system"),
 ("batch _gradient", batch.BatchMap, "_gradient"),
 ("batch _factorize", batch, "_factorize"),
 ("batch cov", batch.BatchMap, "marginal_covariances"),
 ("batch add", batch.BatchMap, "add"),
 ("runner step_inputs", runner, "step_inputs"),
 ("prepare", runner.SharedFactors, "prepare"),
 ("win step", runner._WindowRun, "step"),
 ("win update", smoother.SlidingWindowSmoother, "update"),
 ("win cov", smoother.SlidingWindowSmoother, "marginal_covariances"),
 ("diag system", diagnostics.WindowDiagnostics, "system"),
 ("inverse_columns", diagnostics, "inverse_columns"),
 ("fe process", front_end.LandmarkFrontEnd, "process"),
 ("fe geometry", front_end.LandmarkFrontEnd, "_geometry_from"),
 ("admit_landmark", front_end, "admit_landmark"),
 ("ppf", di.rv_continuous, "ppf"),
 ("simulate", montecarlo, "simulate"),
 ("score", montecarlo, "score_run"),
 ("run_estimators", montecarlo, "run_estimators"),
)
config = montecarlo.ExperimentConfig(runs=1)
montecarlo.simulate_and_score(0, dataclasses.replace(config, simulation=SimulationConfig(n_steps=60)))
best = {}
for rep in range(2):
    totals = defaultdict(float); calls = defaultdict(int)
    t0 = time.process_time()
    with timed(totals, PARTS, time.process_time, calls):
        montecarlo.simulate_and_score(int(sys.argv[1]) if len(sys.argv) > 1 else 0, config)
    tot = time.process_time() - t0
    for l, _, _ in PARTS:
        best[l] = min(best.get(l, 1e9), totals[l])
    best['total'] = min(best.get('total', 1e9), tot)
for l, _, _ in PARTS:
    print(f"{l:24s} {best[l]:7.3f} s  {calls[l]:6d} calls")
print('total', best['total'])
