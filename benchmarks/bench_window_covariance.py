"""CPU time of the covariance the runner records after each window update (issue 22).

Run: ``PYTHONPATH=<checkout> python benchmarks/bench_window_covariance.py [--data sim|victoria-park]
[--policies std,pl,oc] [--steps N] [--repeats R]``.

Each policy's runner run is recorded once (:func:`profile_update.record_updates`: every
``update``'s arguments and the keys the runner asks covariances of), then replayed on a fresh
smoother; after each update the runner's ``marginal_covariances`` call is timed ``R`` times,
each on fresh diagnostics (nothing cached from the previous repeat), with
``time.process_time``, and the smallest is kept per step; so is the time of
``WindowDiagnostics.kept_system`` (the anchored system summed from the kept rows, the part of
the covariance that relinearizes). Prints per policy the mean over steps of both, in ms per
step, and the sum over the policies (the study runs std, pl and oc per step). The callables
exist on main too, so the same script times both sides of a change (``PYTHONPATH`` picks the
checkout; the script prints which).

``--ab`` (this branch only): in one process, per step, ``kept_system`` as it is (``H`` alone)
and with the full accumulation put back (:func:`accumulate_rows` and
:meth:`MarginalPrior.add_to` with a scratch gradient, the gradient and error formed and thrown
away as before), alternated repeat by repeat, so that the machine's drift and other processes
weigh on both alike.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
from profile_update import load, record_updates  # the script's folder is first on sys.path

import swf_gtsam
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.window.smoother import SlidingWindowSmoother


def replay_timed(
    policy: str, config: WindowConfig, inputs: list, asked: list, repeats: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per step the smallest CPU seconds of the runner's covariance call and of kept_system."""
    smoother = SlidingWindowSmoother(config=config.smoother_config(policy))
    t_cov = np.zeros(len(asked))
    t_kept = np.zeros(len(asked))
    clock = time.process_time
    for k, (args, kwargs) in enumerate(inputs):
        smoother.update(*args, **kwargs)
        if k >= len(asked):
            continue
        best_cov = best_kept = float("inf")
        for _ in range(repeats):
            smoother._diagnosis = None  # fresh diagnostics: what the runner's one call costs
            t0 = clock()
            smoother.marginal_covariances(asked[k])
            best_cov = min(best_cov, clock() - t0)
            smoother._diagnosis = None
            diagnostics = smoother._diagnostics()
            t0 = clock()
            diagnostics.kept_system()
            best_kept = min(best_kept, clock() - t0)
        smoother._diagnosis = None
        t_cov[k], t_kept[k] = best_cov, best_kept
    return t_cov, t_kept


@contextlib.contextmanager
def full_accumulation() -> Iterator[None]:
    """``kept_system`` with the gradient, the error and the prior's cost formed again."""
    from swf_gtsam.window import diagnostics
    from swf_gtsam.window.linear_system import accumulate_rows
    from swf_gtsam.window.marginal_prior import MarginalPrior

    def rows(*args: Any, **kwargs: Any) -> np.ndarray | None:
        summed = accumulate_rows(*args, **kwargs)
        return None if summed is None else summed[0]

    def prior(self: MarginalPrior, H: np.ndarray, *args: Any, **kwargs: Any) -> None:
        self.add_to(H, np.zeros(H.shape[0]), *args, **kwargs)

    plain_rows, plain_prior = diagnostics.accumulate_rows_hessian, MarginalPrior.add_hessian_to
    diagnostics.accumulate_rows_hessian = rows  # type: ignore[assignment]
    MarginalPrior.add_hessian_to = prior  # type: ignore[method-assign]
    try:
        yield
    finally:
        diagnostics.accumulate_rows_hessian = plain_rows
        MarginalPrior.add_hessian_to = plain_prior  # type: ignore[method-assign]


def replay_ab(
    policy: str, config: WindowConfig, inputs: list, asked: list, repeats: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per step the smallest CPU seconds of kept_system, H alone and the full accumulation."""
    smoother = SlidingWindowSmoother(config=config.smoother_config(policy))
    t_h = np.zeros(len(asked))
    t_full = np.zeros(len(asked))
    clock = time.process_time
    for k, (args, kwargs) in enumerate(inputs):
        smoother.update(*args, **kwargs)
        if k >= len(asked):
            continue
        best_h = best_full = float("inf")
        for _ in range(repeats):
            smoother._diagnosis = None
            diagnostics = smoother._diagnostics()
            t0 = clock()
            diagnostics.kept_system()
            best_h = min(best_h, clock() - t0)
            smoother._diagnosis = None
            diagnostics = smoother._diagnostics()
            with full_accumulation():
                t0 = clock()
                diagnostics.kept_system()
                best_full = min(best_full, clock() - t0)
        smoother._diagnosis = None
        t_h[k], t_full[k] = best_h, best_full
    return t_h, t_full


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--data", choices=("sim", "victoria-park"), default="sim")
    parser.add_argument("--policies", default=None, help="default: std,pl,oc (sim), oc (VP)")
    parser.add_argument("--steps", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--ab", action="store_true", help="H alone vs full, in one process")
    args = parser.parse_args(argv)
    policies = (args.policies or ("std,pl,oc" if args.data == "sim" else "oc")).split(",")
    config = WindowConfig(map_size=None) if args.data == "victoria-park" else WindowConfig()
    stream = load(args.data, args.steps)
    print(f"swf_gtsam from {swf_gtsam.__file__}")
    print(f"{args.data}, {args.steps} steps, best of {args.repeats} per step (CPU time)\n")
    if args.ab:
        print("| policy | kept_system, H alone, ms / step | with the full accumulation |")
    else:
        print("| policy | covariance ms / step | kept_system ms / step |")
    print("|---|---|---|")
    total_cov = total_kept = 0.0
    replay = replay_ab if args.ab else replay_timed
    for policy in policies:
        inputs, asked = record_updates(stream, policy, config)
        t_cov, t_kept = replay(policy, config, inputs, asked, args.repeats)
        total_cov += 1e3 * t_cov.mean()
        total_kept += 1e3 * t_kept.mean()
        print(f"| {policy} | {1e3 * t_cov.mean():.4f} | {1e3 * t_kept.mean():.4f} |")
    print(f"| sum | {total_cov:.4f} | {total_kept:.4f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
