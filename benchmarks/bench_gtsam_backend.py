"""Per-step cost of the generic GTSAM backend against the compiled kernels, same stream.

Run: ``python benchmarks/bench_gtsam_backend.py [steps] [policy]`` (default 200 steps, ``oc``).

The paper's simulation through :func:`~swf_gtsam.experiments.runner.run_smoother` twice, in
one process: once as it is (the package's factors, compiled kernels), once with every factor
handed to the window as a :class:`~swf_gtsam.factors.gtsam_factor.GtsamFactor` of its own
``CustomFactor`` (the same residual and Jacobians, linearized by GTSAM one factor at a time).
Prints the median and total ``update`` time per step of both, their ratio, and the largest
difference of the newest pose between the two (the same math: it should be ~1e-9 or less).
"""

from __future__ import annotations

import sys
from typing import Any

import numpy as np

from swf_gtsam.experiments import runner
from swf_gtsam.factors.base import PlanarFactor
from swf_gtsam.factors.gtsam_factor import GtsamFactor
from swf_gtsam.simulation import SimulationConfig, simulate
from swf_gtsam.window.smoother import SlidingWindowSmoother


class ThroughGtsam(SlidingWindowSmoother):
    """A smoother that receives every package factor as a GTSAM factor."""

    def update(self, newFactors: Any = None, *args: Any, **kwargs: Any) -> Any:  # noqa: N803
        wrapped = [
            GtsamFactor(f.as_gtsam()) if isinstance(f, PlanarFactor) else f
            for f in (newFactors or [])
        ]
        return super().update(wrapped, *args, **kwargs)


def main(steps: int = 200, policy: str = "oc") -> dict[str, float]:
    stream = simulate(SimulationConfig(n_steps=steps, seed=0))
    records = {}
    original = runner.make_smoother
    for name in ("compiled", "gtsam"):
        if name == "gtsam":
            runner.make_smoother = lambda p, c: ThroughGtsam(config=c.smoother_config(p))  # type: ignore[assignment]
        try:
            records[name] = runner.run_smoother(stream, policy)
        finally:
            runner.make_smoother = original
    out: dict[str, float] = {}
    for name, rec in records.items():
        t = np.asarray(rec.step_times, dtype=float)
        out[f"{name}_median_ms"] = 1e3 * float(np.median(t))
        out[f"{name}_total_s"] = float(t.sum())
    out["ratio_median"] = out["gtsam_median_ms"] / out["compiled_median_ms"]
    out["ratio_total"] = out["gtsam_total_s"] / out["compiled_total_s"]
    a = np.asarray(records["compiled"].pose_estimates, dtype=float)
    b = np.asarray(records["gtsam"].pose_estimates, dtype=float)
    out["max_pose_difference"] = float(np.max(np.abs(a - b)))
    for key, value in out.items():
        print(f"{key}: {value:.6g}")
    return out


if __name__ == "__main__":
    main(*(int(a) if i == 0 else a for i, a in enumerate(sys.argv[1:])))  # type: ignore[arg-type]
