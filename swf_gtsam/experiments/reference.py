"""The batch MAP reference over a stream, built as the tools build it, with its solver.

:func:`batch_reference` feeds a :class:`~swf_gtsam.batch.BatchMap` step by step exactly as
:func:`~swf_gtsam.experiments.runner.run_batch` does (the same front end, factors and initial
values; re-solved every ``batch_every`` steps), ends with a solve to convergence
(:func:`~swf_gtsam.batch.converge`), and returns the solved ``BatchMap`` beside the record, so
that the reference can be checked against GTSAM
(:func:`~swf_gtsam.reference_check.check_reference`). The record is bitwise that of
``run_batch(stream, config, final_iterations=final_iterations)`` (timing fields aside).
"""

from __future__ import annotations

from collections.abc import Callable

from swf_gtsam.batch import CONVERGE_ITERATIONS, BatchMap
from swf_gtsam.experiments.runner import BatchRun, RunRecord, SharedFactors, WindowConfig
from swf_gtsam.front_end import LandmarkFrontEnd
from swf_gtsam.stream import Stream

__all__ = ["batch_reference"]


def batch_reference(
    stream: Stream,
    config: WindowConfig | None = None,
    *,
    final_iterations: int | None = CONVERGE_ITERATIONS,
    progress: Callable[[int], None] | None = None,
) -> tuple[RunRecord, BatchMap]:
    """The converged batch MAP over the whole stream and its record.

    ``final_iterations=None`` makes the last solve an ordinary re-solve (``batch_iterations``
    at most, convergence not required), as in the Monte Carlo study.

    Raises:
        SolverError: the final solve did not converge within ``final_iterations``.
    """
    config = config or WindowConfig()
    n = len(stream)
    run = BatchRun(n, config, final_iterations)
    shared = SharedFactors(stream, config.max_poses)
    front_end = LandmarkFrontEnd(window=config.max_poses)
    for k, step in enumerate(stream.steps):
        shared.prepare(k)
        run.step(k, front_end.process(step), shared)  # the batch marginalizes nothing
        shared.step_done(k)
        if progress is not None:
            progress(k)
    run.finish()
    return run.record, run.batch
