"""The batch MAP's run with CHORD_BELOW at 1e-3 (as is) and larger, alternated in one process."""
import sys, time
import numpy as np
from swf_gtsam import batch as bm
from swf_gtsam.experiments.parallel import single_blas_thread
from swf_gtsam.experiments.runner import WindowConfig, run_estimators
from swf_gtsam.simulation import SimulationConfig, simulate

values = [float(v) for v in sys.argv[1].split(",")]
seeds = [int(s) for s in sys.argv[2].split(",")]
with single_blas_thread():
    for seed in seeds:
        stream = simulate(SimulationConfig(n_steps=1000, seed=seed))
        best = {v: 1e9 for v in values}; recs = {}
        for _ in range(2):
            for v in values:
                bm.CHORD_BELOW = v
                t0 = time.process_time()
                recs[v] = run_estimators(stream, ["batch"], WindowConfig(), record_failures=False)["batch"]
                best[v] = min(best[v], time.process_time() - t0)
        ref = recs[values[0]]
        for v in values:
            r = recs[v]
            dp = np.nanmax(np.abs(r.pose_estimates - ref.pose_estimates))
            sc = ~np.isnan(ref.pose_covariances[:, 0, 0])
            dc = max(np.linalg.norm(a - b) / np.linalg.norm(b) for a, b in zip(r.pose_covariances[sc], ref.pose_covariances[sc]))
            dl = max(np.abs(r.tracks[k][0] - ref.tracks[k][0]).max() for k in ref.tracks)
            print(f"seed {seed} CHORD_BELOW {v:g}: {best[v]:.3f} s CPU; max |pose diff| {dp:.1e}, landmarks {dl:.1e}, cov rel {dc:.1e}, final iterations {r.final_iterations}")
