"""Real data sets as streams (:class:`swf_gtsam.stream.Stream`): Victoria Park and UTIAS."""

from swf_gtsam.datasets.utias import (
    BENCHMARK_END_TIME,
    BENCHMARK_START_TIME,
    BENCHMARK_SUBSAMPLE,
    UTIAS_SLICE,
    load_utias,
    resolve_utias_path,
)
from swf_gtsam.datasets.victoria_park import default_victoria_park_path, load_victoria_park

__all__ = [
    "BENCHMARK_END_TIME",
    "BENCHMARK_START_TIME",
    "BENCHMARK_SUBSAMPLE",
    "UTIAS_SLICE",
    "default_victoria_park_path",
    "load_utias",
    "load_victoria_park",
    "resolve_utias_path",
]
