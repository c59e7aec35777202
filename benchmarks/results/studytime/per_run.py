import sys, time, dataclasses
from swf_gtsam.experiments import montecarlo
from swf_gtsam.simulation import SimulationConfig
config = montecarlo.ExperimentConfig(runs=1)
montecarlo.simulate_and_score(0, dataclasses.replace(config, simulation=SimulationConfig(n_steps=60)))
for run in [int(a) for a in sys.argv[1:]]:
    t0 = time.process_time(); w0 = time.perf_counter()
    montecarlo.simulate_and_score(run, config)
    print(run, round(time.process_time() - t0, 2), round(time.perf_counter() - w0, 2), flush=True)
