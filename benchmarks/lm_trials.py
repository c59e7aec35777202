"""What the window's LM does per update: accepted and rejected trials, and their sizes.

Run: ``PYTHONPATH=. python benchmarks/lm_trials.py [--data sim|victoria-park] [--policy oc]
[--steps N] [--option NAME ...]``.

The stream is recorded through the runner (as :mod:`profile_update`) and replayed on a fresh
smoother whose solver functions are observed (``window_system``, ``solve_step`` /
``solve_damped``, ``window_error``; no change to what they compute). Per trial: the error
before the step, the error after it, the model's predicted decrease ``-g.dx - 1/2 dx.H.dx``
(``H`` undamped) and whether LM kept it. Printed: solves per step, rejected trials per step,
where in the solve the rejected trials sit (last trials of a converged solve or not), their
actual and predicted relative error changes against the relative error tolerance.
``--option`` switches a boolean :class:`~swf_gtsam.window.config.SmootherConfig` field on
for the replay (with a stopping switch on and ``max_step`` set the solver limits the step
after the solve: the predicted decrease printed is then that of the step before the limit).
A skipped solve (``skip_solve_for_odometry``) has no trial and counts 0 solves.
"""

from __future__ import annotations

import argparse
import dataclasses
from typing import Any

import numpy as np
from profile_update import load, odometry_only, record_updates

from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window import solver
from swf_gtsam.window.smoother import SlidingWindowSmoother


def trace(policy: str, config: WindowConfig, inputs: Any, options: dict[str, bool]) -> list[Any]:
    """Per update: (result, list of trials ``(error, new_error, predicted)``)."""
    trials: list[list[float]] = []
    last: dict[str, Any] = {}
    plain_system, plain_step, plain_error = (
        solver.window_system,
        solver.solve_step,
        solver.window_error,
    )
    plain_damped = solver.solve_damped

    def window_system(*args: Any, **kwargs: Any) -> Any:
        out = plain_system(*args, **kwargs)
        last["H"], last["g"], last["error"] = out[0], out[1], out[2]
        return out

    def stepped(dx: Any) -> Any:
        Hu, gu = last["H"], last["g"]
        last["pred"] = float(-gu @ dx - 0.5 * dx @ Hu @ dx)
        last["stepped"] = True
        return dx

    def solve_step(layout: Any, H: Any, g: Any, max_step: Any = None) -> Any:
        return stepped(plain_step(layout, H, g, max_step))

    def solve_damped(layout: Any, H: Any, lam: float, g: Any, neg_g: Any) -> Any:
        return stepped(plain_damped(layout, H, lam, g, neg_g))

    def window_error(*args: Any) -> float:
        e = plain_error(*args)
        # a trial is a solved step followed by its error; a skipped solve evaluates the
        # error without a step (no trial)
        if last.pop("stepped", False):
            trials.append([last["error"], e, last["pred"]])
        return e

    cfg = dataclasses.replace(config.smoother_config(policy), **options)
    sm = SlidingWindowSmoother(config=cfg)
    out = []
    solver.window_system, solver.solve_step, solver.window_error = (
        window_system,
        solve_step,
        window_error,
    )
    solver.solve_damped = solve_damped
    try:
        for args, kwargs in inputs:
            trials.clear()
            res = sm.update(*args, **kwargs)
            # an accepted trial's error is the next system's error: keep the error as given
            out.append((res, [list(t) for t in trials]))
    finally:
        solver.window_system, solver.solve_step, solver.window_error = (
            plain_system,
            plain_step,
            plain_error,
        )
        solver.solve_damped = plain_damped
    return out


def summary(out: list[Any], odo: np.ndarray, rel_tol: float) -> str:
    """The printed table."""
    solves = np.array([r.intermediate_steps for r, _ in out])
    its = np.array([r.iterations for r, _ in out])
    rej, rej_last, rej_small, rej_pred_small, acc_pred_small = 0, 0, 0, 0, 0
    acc, acc_small = 0, 0
    ratios = []
    for _, trials in out:
        n = len(trials)
        for i, (e0, e1, pred) in enumerate(trials):
            kept = e1 <= e0
            if kept:
                acc += 1
                acc_small += abs(e0 - e1) <= rel_tol * e0
                acc_pred_small += pred <= rel_tol * e0
                continue
            rej += 1
            rej_last += i >= n - 2
            rej_small += abs(e0 - e1) < rel_tol * e0
            rej_pred_small += pred <= rel_tol * e0
            ratios.append((e1 - e0) / max(e0, 1e-300))
    r = np.array(ratios) if ratios else np.zeros(1)
    lines = [
        f"steps {len(out)}; solves/step {solves.mean():.3f} (odometry-only "
        f"{solves[odo].mean() if odo.any() else 0:.3f}, others "
        f"{solves[~odo].mean() if (~odo).any() else 0:.3f}); iterations/step {its.mean():.3f}; "
        f"solves skipped {sum(r.solve_skipped for r, _ in out)}; stopped by a rule "
        f"{sum(bool(r.stop_rule) for r, _ in out)}",
        f"trials: accepted {acc} ({acc_small} with |change| <= tol*error, {acc_pred_small} "
        f"predicted <= tol*error), rejected {rej} ({rej / len(out):.3f}/step)",
        f"rejected: among the last 2 trials of their solve {rej_last}; |change| < tol*error "
        f"{rej_small}; predicted decrease <= tol*error {rej_pred_small}",
        f"rejected relative increase (e1-e0)/e0: median {np.median(r):.3g}, 90% "
        f"{np.quantile(r, 0.9):.3g}, max {r.max():.3g} (tol {rel_tol:g})",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", choices=("sim", "victoria-park"), default="victoria-park")
    parser.add_argument("--policy", default="oc")
    parser.add_argument("--steps", type=int, default=None)
    parser.add_argument("--option", action="append", default=[])
    parser.add_argument("--dump", type=int, default=0, help="print the trials of N steps")
    args = parser.parse_args(argv)
    stream = load(args.data, args.steps)
    config = WindowConfig(map_size=None) if args.data == "victoria-park" else WindowConfig()
    inputs, _ = record_updates(stream, args.policy, config)
    odo = odometry_only(inputs)
    rel_tol = config.smoother_config(args.policy).relative_error_tol
    for options in [{}] + ([{o: True for o in args.option}] if args.option else []):
        out = trace(args.policy, config, inputs, options)
        print(f"## {args.data} {args.policy} options {options or 'none'}")
        print(summary(out, odo, rel_tol))
        for k in range(min(args.dump, len(out))):
            res, trials = out[k + len(out) // 2]
            print(
                k + len(out) // 2,
                "odo" if odo[k + len(out) // 2] else "   ",
                " ".join(f"[{e0:.6g}->{e1:.6g} pred {p:.2g}]" for e0, e1, p in trials),
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
