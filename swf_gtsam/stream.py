"""The measurement stream shared by the simulator, the data-set loaders and the estimators.

A stream is a time-ordered sequence of :class:`Step` s. Step ``k`` carries the odometry from pose
``k-1`` to pose ``k`` (``None`` for the first step), the observations taken at pose ``k`` and,
when known, the true pose. All quantities are plain numpy arrays in SI units and radians:

- a pose is ``[x, y, phi]`` in the global frame;
- odometry ``u = [u_x, u_y, u_phi]`` is the motion from pose ``k-1`` to ``k`` expressed in the
  frame of pose ``k-1`` (design page section 1, paper eq. 2-4), with covariance ``Q`` (3x3);
- an observation of landmark ``landmark_id`` is ``z`` of the given kind with covariance ``R``,
  taken by a sensor at ``sensor_offset`` in the robot frame.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

__all__ = ["MeasurementKind", "Odometry", "Observation", "Step", "Stream"]


class MeasurementKind(str, Enum):
    """What an observation measures of the landmark position in the sensor frame."""

    BEARING = "bearing"
    RANGE = "range"
    BEARING_RANGE = "bearing_range"
    RELATIVE_POSITION = "relative_position"

    @property
    def dim(self) -> int:
        """Dimension of the measurement vector."""
        return {"bearing": 1, "range": 1, "bearing_range": 2, "relative_position": 2}[self.value]


@dataclass(frozen=True)
class Odometry:
    """Odometry ``u`` (motion k-1 -> k in frame k-1) with its 3x3 covariance ``Q``."""

    u: np.ndarray
    Q: np.ndarray


@dataclass(frozen=True)
class Observation:
    """One measurement of a landmark from the current pose.

    ``z`` has ``kind.dim`` entries (bearing first for bearing-range), ``R`` is its covariance.
    """

    landmark_id: int
    kind: MeasurementKind
    z: np.ndarray
    R: np.ndarray
    sensor_offset: np.ndarray = field(default_factory=lambda: np.zeros(2))


@dataclass(frozen=True)
class Step:
    """Everything that arrives at time step ``index``."""

    index: int
    time: float
    odometry: Odometry | None
    observations: tuple[Observation, ...]
    true_pose: np.ndarray | None = None


@dataclass(frozen=True)
class Stream:
    """A whole run: steps, the first pose and its prior, and the ground truth where known.

    ``initial_pose`` is where the estimate starts (the true first pose in simulation and for
    UTIAS), anchored by a prior with standard deviations ``initial_pose_sigma``.
    """

    name: str
    steps: tuple[Step, ...]
    initial_pose: np.ndarray
    initial_pose_sigma: np.ndarray
    true_landmarks: Mapping[int, np.ndarray] | None = None
    metadata: Mapping[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.steps)

    def __iter__(self) -> Iterator[Step]:
        return iter(self.steps)

    @property
    def has_ground_truth(self) -> bool:
        """True when every step carries its true pose."""
        return all(step.true_pose is not None for step in self.steps)

    def true_poses(self) -> np.ndarray:
        """The true poses as an ``(n, 3)`` array (NaN rows where unknown)."""
        return np.array(
            [s.true_pose if s.true_pose is not None else np.full(3, np.nan) for s in self.steps]
        )
