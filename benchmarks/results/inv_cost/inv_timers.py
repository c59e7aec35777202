"""CPU-time wrappers around inv's own functions (and std's counterparts) during replayed updates.

Run from the repository root: ``OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 PYTHONPATH=. python
benchmarks/results/inv_cost/inv_timers.py inv|std [STEPS]``. Reuses ``profile_update.py``'s
recording and replay with its timer list replaced and its clock set to ``time.process_time``;
per function and step the smallest of 3 replays, summed over steps (inclusive times; every
wrapper adds ~1-2 us per call; calls made by the runner's covariance after each update are
counted too, their time is in the function rows but not in ``update (total)``).
"""

from __future__ import annotations

import importlib
import sys
import time
import types

import numpy as np

sys.path.insert(0, "benchmarks")
import profile_update as pu  # noqa: E402

from swf_gtsam.experiments.runner import WindowConfig  # noqa: E402
from swf_gtsam.simulation import SimulationConfig, simulate  # noqa: E402

INV, S = "swf_gtsam.window.invariant", "swf_gtsam.window.solver"
M, P = "swf_gtsam.window.marginalization", "swf_gtsam.window.marginal_prior"
#: (label, module, owner, name) as in ``profile_update.TIMED``; missing ones are skipped.
WANTED = (
    ("update (total)", "swf_gtsam.window.smoother", "SlidingWindowSmoother", "update"),
    ("optimize", S, "", "optimize"),
    ("window_system", S, "", "window_system"),
    ("accumulate(inv)", INV, "", "accumulate"),
    ("accumulate(std)", S, "", "accumulate"),
    ("window_error", S, "", "window_error"),
    ("solve_step", S, "", "solve_step"),
    ("Chart.system", INV, "InvariantChart", "system"),
    ("Chart.at", INV, "InvariantChart", "at"),
    ("Chart.retract", INV, "InvariantChart", "retract"),
    ("Chart.limit_step", INV, "InvariantChart", "limit_step"),
    ("Chart.local_step", INV, "InvariantChart", "local_step"),
    ("Chart.__init__", INV, "InvariantChart", "__init__"),
    ("window_chart", INV, "InvariantPolicy", "window_chart"),
    ("transform_system", INV, "", "transform_system"),
    ("levers", INV, "", "levers"),
    ("layout_flat", INV, "", "layout_flat"),
    ("_unflat", INV, "", "_unflat"),
    ("columns_of", INV, "", "columns_of"),
    ("chart_difference", INV, "", "chart_difference"),
    ("chart_retract", INV, "", "chart_retract"),
    ("about_mean", INV, "", "about_mean"),
    ("prior_minimizer", INV, "", "prior_minimizer"),
    ("add_invariant_to", INV, "InvariantPrior", "add_invariant_to"),
    ("_delta_flat", INV, "InvariantPrior", "_delta_flat"),
    ("_linearize_flat", INV, "InvariantPrior", "_linearize_flat"),
    ("cost_at", P, "MarginalPrior", "cost_at"),
    ("add_to", P, "MarginalPrior", "add_to"),
    ("marginalize", M, "", "marginalize"),
    ("fold_priors", M, "", "fold_priors"),
    ("fold_system", M, "", "fold_system"),
    ("fold_frame", INV, "InvariantPolicy", "fold_frame"),
    ("schur_complement", M, "", "schur_complement"),
)


def present(row: tuple[str, str, str, str]) -> bool:
    """Whether the function of ``row`` exists (as its caller looks it up)."""
    holder = importlib.import_module(row[1])
    if row[2]:
        holder = getattr(holder, row[2])
        return row[3] in holder.__dict__
    return hasattr(holder, row[3])


def main() -> None:
    policy = sys.argv[1] if len(sys.argv) > 1 else "inv"
    steps = int(sys.argv[2]) if len(sys.argv) > 2 else 400
    pu.time = types.SimpleNamespace(perf_counter=time.process_time)  # CPU time
    pu.TIMED = tuple(row for row in WANTED if present(row))
    config = WindowConfig()
    inputs, asked = pu.record_updates(
        simulate(SimulationConfig(n_steps=steps, seed=0)), policy, config
    )
    n = len(inputs)
    pu.replay(policy, config, inputs[:60], asked)
    phase: dict[str, np.ndarray] = {}
    for _ in range(3):
        with pu.PhaseTimers(n) as timers:
            pu.replay(policy, config, inputs, asked, timers)
        for label, t in timers.total.items():
            phase[label] = np.minimum(phase[label], t) if label in phase else t
    plain = np.min(np.stack([pu.replay(policy, config, inputs, asked)[0] for _ in range(3)]), 0)
    print(
        f"{policy}: plain update median {1e3 * np.median(plain):.3f} ms, "
        f"mean {1e3 * plain.mean():.3f}"
    )
    for label, *_ in pu.TIMED:
        calls = timers.calls[label]
        if calls:
            total = phase[label].sum()
            print(
                f"{label:22s} {1e3 * total / n:7.3f} ms/step  {calls:6d} calls  "
                f"{1e6 * total / calls:7.1f} us/call"
            )


if __name__ == "__main__":
    main()
