"""Per-step cost of the window with and without its map (design page section 9, issue 17).

Runs the window policies (default std and OC, in lockstep: same stream, same front end) over a
stream with ``map_size=0`` (the paper's window) and with the map (``--map-size``, default all),
and prints per estimator the median update time, the medians over the first and the last 10% of
the steps and their ratio, the OC / std ratio, and the number of map landmarks at the end. The
map block is eliminated once per step (a Cholesky of its ``2D x 2D`` block) and the map
landmarks are back-substituted after the solve, so the cost grows with ``D``.

    python benchmarks/map_cost.py [--data victoria-park|sim] [--steps N] [--repeats R]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from typing import Any

import numpy as np

from swf_gtsam.experiments import runner
from swf_gtsam.experiments.real_data import default_window, load_dataset
from swf_gtsam.experiments.runner import WindowConfig, run_estimators
from swf_gtsam.simulation import SimulationConfig, simulate
from swf_gtsam.window.map import parse_map_size


def _stream(data: str, steps: int | None) -> Any:
    if data == "sim":
        return simulate(SimulationConfig(n_steps=steps or 1000, seed=0))
    return load_dataset("victoria-park", half=True, max_steps=steps)


def _window(data: str) -> WindowConfig:
    return WindowConfig() if data == "sim" else default_window("victoria-park")


def measure(
    data: str, steps: int | None, map_size: int | None, policies: list[str], repeats: int
) -> dict[str, Any]:
    """Median over ``repeats`` of each statistic of the update times, per policy."""
    stream = _stream(data, steps)
    config = dataclasses.replace(_window(data), map_size=map_size)
    # the smoothers are kept to count their map landmarks at the end
    made: list[Any] = []
    original = runner.make_smoother

    def make(policy: str, cfg: WindowConfig) -> Any:
        made.append(original(policy, cfg))
        return made[-1]

    stats: dict[str, list[list[float]]] = {p: [] for p in policies}
    map_landmarks = 0
    runner.make_smoother = make  # type: ignore[assignment]
    try:
        for _ in range(repeats):
            made.clear()
            records = run_estimators(stream, policies, config)
            map_landmarks = len(made[0].map_keys())
            for p in policies:
                t = records[p].step_times
                tenth = max(t.size // 10, 1)
                first, last = float(np.median(t[:tenth])), float(np.median(t[-tenth:]))
                stats[p].append([float(np.median(t)), first, last, last / first])
    finally:
        runner.make_smoother = original  # type: ignore[assignment]
    out: dict[str, Any] = {
        "map_size": map_size,
        "steps": len(stream),
        "map_landmarks": map_landmarks,
    }
    for p in policies:
        med = np.median(np.array(stats[p]), axis=0)
        out[p] = {
            "step_median_ms": 1e3 * med[0],
            "first10_median_ms": 1e3 * med[1],
            "last10_median_ms": 1e3 * med[2],
            "last_over_first": med[3],
        }
    return out


def main() -> None:
    """Command line: print one JSON object per map size and the ratios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", default="victoria-park", choices=["victoria-park", "sim"])
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--map-size", default="all", help="N or all (compared with 0)")
    parser.add_argument("--policies", default="std,oc")
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    policies = args.policies.split(",")
    results = [
        measure(args.data, args.steps, size, policies, args.repeats)
        for size in (0, parse_map_size(args.map_size))
    ]
    for r in results:
        print(json.dumps(r))
    paper, mapped = results
    for p in policies:
        ratio = mapped[p]["step_median_ms"] / paper[p]["step_median_ms"]
        print(f"{p}: per-step median with the map / paper window = {ratio:.2f}")
    if "oc" in policies and "std" in policies:
        for r in results:
            ratio = r["oc"]["step_median_ms"] / r["std"]["step_median_ms"]
            print(f"map_size={r['map_size']}: OC / std per-step median (lockstep) = {ratio:.2f}")


if __name__ == "__main__":
    main()
