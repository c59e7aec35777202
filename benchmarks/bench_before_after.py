"""Two checkouts of the package side by side in one process: per-step ``update`` and covariance.

Run: ``python benchmarks/bench_before_after.py BEFORE_DIR AFTER_DIR [--data sim|victoria-park]
[--policy oc] [--steps N] [--rounds R] [--map-size N|all]``.

Each directory is a checkout (it holds ``swf_gtsam/`` and ``benchmarks/``). Both packages are
imported into this process under their own module objects; each records the runner's
``update`` inputs of the stream with its own code (``profile_update.record_updates``), then the
two are replayed on ``R`` fresh smoothers each, alternating per step and round (``before``,
``after``, ``before``, ... at every step), so that the machine's drift reaches both alike. Per
step the smallest of the ``R`` times (``update``; the runner's covariance after it), then medians
and the after / before ratios. The estimates after every step are compared bitwise and the largest
difference printed.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np


def load_checkout(root: Path) -> dict[str, ModuleType]:
    """``profile_update`` and the package's modules of the checkout ``root`` (own objects)."""
    for name in [m for m in sys.modules if m == "swf_gtsam" or m.startswith("swf_gtsam.")]:
        del sys.modules[name]
    sys.modules.pop("profile_update", None)
    sys.modules.pop("bench_isam2", None)
    sys.path[:0] = [str(root), str(root / "benchmarks")]
    try:
        profile = importlib.import_module("profile_update")
        runner = importlib.import_module("swf_gtsam.experiments.runner")
        smoother = importlib.import_module("swf_gtsam.window.smoother")
    finally:
        del sys.path[:2]
    return {"profile": profile, "runner": runner, "smoother": smoother}


def main() -> None:
    """Print the medians and ratios."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("before", type=Path)
    parser.add_argument("after", type=Path)
    parser.add_argument("--data", choices=("sim", "victoria-park"), default="sim")
    parser.add_argument("--policy", default="oc")
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--map-size", default="0")
    args = parser.parse_args()
    sides: dict[str, dict[str, Any]] = {}
    for label, root in (("before", args.before), ("after", args.after)):
        mods = load_checkout(root.resolve())
        WindowConfig = mods["runner"].WindowConfig  # noqa: N806
        map_size = None if args.map_size == "all" else int(args.map_size)
        config = WindowConfig(map_size=map_size)
        stream = mods["profile"].load(args.data, args.steps)
        inputs, asked = mods["profile"].record_updates(stream, args.policy, config)
        Smoother = mods["smoother"].SlidingWindowSmoother  # noqa: N806
        smoothers = [
            Smoother(config=config.smoother_config(args.policy)) for _ in range(args.rounds)
        ]
        sides[label] = {"inputs": inputs, "asked": asked, "smoothers": smoothers}
        print(f"{label}: {mods['smoother'].__file__}")
    n = min(len(s["inputs"]) for s in sides.values())
    t_update = {label: np.full((args.rounds, n), np.inf) for label in sides}
    t_cov = {label: np.full((args.rounds, n), np.inf) for label in sides}
    worst = 0.0
    for k in range(n):
        for r in range(args.rounds):
            for label, side in sides.items():
                args_k, kwargs_k = side["inputs"][k]
                sm = side["smoothers"][r]
                t0 = time.perf_counter()
                sm.update(*args_k, **kwargs_k)
                t1 = time.perf_counter()
                sm.marginal_covariances(side["asked"][k])
                t_update[label][r, k] = t1 - t0
                t_cov[label][r, k] = time.perf_counter() - t1
        est = [side["smoothers"][0].state.estimate for side in sides.values()]
        for key, x in est[0].items():
            worst = max(worst, float(np.max(np.abs(x - est[1][key]))))
    print(f"{args.data}, {args.policy}, {n} steps, {args.rounds} rounds per side, alternating")
    for name, table in (("update", t_update), ("covariance", t_cov)):
        med = {label: float(np.median(t.min(axis=0))) * 1e3 for label, t in table.items()}
        ratio = np.median(table["after"].min(axis=0) / table["before"].min(axis=0))
        print(
            f"{name}: before {med['before']:.3f} ms, after {med['after']:.3f} ms (medians); "
            f"median of per-step after / before {ratio:.3f}"
        )
    both = {label: (t_update[label] + t_cov[label]).min(axis=0) for label in sides}
    print(
        f"update + covariance: median after / before "
        f"{np.median(both['after'] / both['before']):.3f}; largest estimate difference {worst:.3g}"
    )


if __name__ == "__main__":
    main()
