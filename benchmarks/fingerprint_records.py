"""A bitwise fingerprint of every per-step record of lockstep runs (to compare two checkouts).

Run: ``PYTHONPATH=. python benchmarks/fingerprint_records.py STEPS MAP_SIZE ESTIMATORS``
(``MAP_SIZE`` an integer or ``all``; ``ESTIMATORS`` comma-separated, e.g. ``batch,std,pl,oc``).

For seeds 0 and 1 the simulated stream of ``STEPS`` steps is run through
:func:`~swf_gtsam.experiments.runner.run_estimators` (the paper's window, ``map_size``) and, per
estimator, the sha256 of its records is printed: the pose estimates and covariances of every
step, every track's estimate and covariance, the keys marginalized at each step, the final
window and the batch MAP's final poses. Two checkouts that print the same lines gave bitwise
the same runs (``compare_results.py`` compares only the scored means). BLAS runs on one thread
(:func:`~swf_gtsam.experiments.parallel.single_blas_thread`), as in the studies' workers: with
two threads ``inv`` with the map prints other hashes.
"""

from __future__ import annotations

import hashlib
import sys

import numpy as np

from swf_gtsam.experiments.parallel import single_blas_thread
from swf_gtsam.experiments.runner import WindowConfig, run_estimators
from swf_gtsam.simulation import SimulationConfig, simulate


def main(argv: list[str]) -> None:
    """Print ``seed estimator sha256[:16]`` per run and estimator."""
    steps, map_size = int(argv[0]), None if argv[1] == "all" else int(argv[1])
    names = argv[2].split(",")
    for seed in (0, 1):
        stream = simulate(SimulationConfig(n_steps=steps, seed=seed))
        records = run_estimators(stream, names, WindowConfig(map_size=map_size))
        for name in names:
            r = records[name]
            h = hashlib.sha256()
            h.update(r.pose_estimates.tobytes())
            h.update(r.pose_covariances.tobytes())
            for key in sorted(r.tracks):
                x, P = r.tracks[key]
                h.update(repr(key).encode())
                h.update(np.asarray(x).tobytes())
                h.update(np.asarray(P).tobytes())
            h.update(repr(r.marginalized).encode())
            for key in sorted(r.final_window or {}):
                x, P = r.final_window[key]
                h.update(np.asarray(x).tobytes())
                h.update(np.asarray(P).tobytes())
            if r.final_poses is not None:
                h.update(r.final_poses.tobytes())
            print(seed, name, h.hexdigest()[:16])


if __name__ == "__main__":
    with single_blas_thread():
        main(sys.argv[1:])
