"""Warm-up: run every estimator once on a short simulated stream before a study is timed.

The window's linearization runs in numba kernels (:mod:`swf_gtsam.factors.kernels`) that are
compiled on their first use in an environment (tens of seconds) and loaded from numba's
on-disk cache afterwards (about a second). A study warms up in the parent process first, so
that the kernels are compiled once and cached before the workers start, and then in every
worker, so that loading them is not charged to the first estimator's time.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from functools import partial
from typing import Any

from swf_gtsam.experiments.runner import WindowConfig, run_estimators
from swf_gtsam.simulation import SimulationConfig, simulate
from swf_gtsam.stream import MeasurementKind, Stream

__all__ = ["WARM_UP_MESSAGE", "warm_up", "warm_up_task", "measurement_kinds"]

#: The one line a command prints while it warms up.
WARM_UP_MESSAGE = (
    "warm-up: compiling the numba kernels (first run in this environment; cached afterwards)"
)

# Steps beyond the window that the warm-up stream has, so that states are marginalized.
_EXTRA_STEPS = 6


def warm_up(
    window: WindowConfig,
    estimators: Sequence[str],
    kinds: Sequence[MeasurementKind] = (MeasurementKind.BEARING,),
) -> None:
    """Run ``estimators`` with ``window`` on a short simulated stream of each measurement kind.

    The stream is ``window.max_poses + 6`` steps long, so that poses and landmarks are
    marginalized and the batch MAP re-solves at least once; the results are discarded.
    """
    n_steps = window.max_poses + _EXTRA_STEPS
    short = dataclasses.replace(window, batch_every=min(window.batch_every, n_steps))
    for kind in kinds:
        stream = simulate(SimulationConfig(n_steps=n_steps, measurement_kind=kind, seed=0))
        run_estimators(stream, list(estimators), short)


def warm_up_task(
    window: WindowConfig,
    estimators: Sequence[str],
    kinds: Sequence[MeasurementKind] = (MeasurementKind.BEARING,),
) -> Any:
    """:func:`warm_up` as a picklable callable for the workers of ``map_unordered``."""
    return partial(warm_up, window, tuple(estimators), tuple(kinds))


def measurement_kinds(stream: Stream) -> tuple[MeasurementKind, ...]:
    """The measurement kinds that occur in ``stream``, in a fixed order."""
    seen = {obs.kind for step in stream.steps for obs in step.observations}
    return tuple(kind for kind in MeasurementKind if kind in seen)
