"""The package's exceptions: one root, one subclass per kind of bad input.

Every exception derives from :class:`SwfError`, itself a :class:`ValueError`, so code written
against GTSAM's smoothers (which raise ``ValueError``/``RuntimeError`` on bad input) keeps
catching it. Messages name the offending key, value, file or line.
"""

from __future__ import annotations

__all__ = [
    "SwfError",
    "NonFiniteError",
    "NoiseModelError",
    "SingularNoiseError",
    "DegenerateGeometryError",
    "UnknownKeyError",
    "MarginalizedKeyError",
    "DuplicateKeyError",
    "TimestampError",
    "ValueTypeError",
    "UnsupportedFactorError",
    "FactorIndexError",
    "ConfigurationError",
    "SolverError",
    "DataFormatError",
    "CheckpointError",
    "OutputError",
]


class SwfError(ValueError):
    """Root of every error raised by ``swf_gtsam``."""


class NonFiniteError(SwfError):
    """A measurement, value or parameter is NaN or infinite."""


class NoiseModelError(SwfError):
    """A noise model or covariance is malformed: wrong shape, non-positive or non-finite."""


class SingularNoiseError(NoiseModelError):
    """A covariance is singular (GTSAM would silently turn a zero variance into infinite weight)."""


class DegenerateGeometryError(SwfError):
    """A measurement is undefined at the given point (e.g. landmark at the sensor, range <= 0)."""


class UnknownKeyError(SwfError):
    """A factor refers to a key that has no value (not given and not in the window)."""


class MarginalizedKeyError(UnknownKeyError):
    """A factor refers to a state that has already been marginalized out of the window."""


class DuplicateKeyError(SwfError):
    """A value is given for a key that is already active in the window."""


class TimestampError(SwfError):
    """A timestamp is missing, non-finite or goes backwards."""


class ValueTypeError(SwfError):
    """A value has the wrong type for its key (e.g. a Point2 where a factor expects a Pose2)."""


class UnsupportedFactorError(SwfError):
    """A factor type that the package cannot convert or handle."""


class FactorIndexError(SwfError):
    """A factor index (``factorsToRemove``) that names no active factor."""


class ConfigurationError(SwfError):
    """Invalid smoother, simulation or experiment configuration."""


class SolverError(SwfError):
    """The solve diverged or became indeterminate; the update was rolled back."""


class DataFormatError(SwfError):
    """A data file is missing or malformed (the message names the file and line)."""


class CheckpointError(SwfError):
    """A checkpoint file is corrupted, foreign or of a newer format version."""


class OutputError(SwfError):
    """An output path cannot be used: an existing file, not creatable or not writable."""
