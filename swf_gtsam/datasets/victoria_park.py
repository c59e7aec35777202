"""The Victoria Park data set as shipped with GTSAM (``victoria_park.txt``), as a :class:`Stream`.

The file is read with ``gtsam.load2D`` after a line-by-line check
(:func:`~swf_gtsam.datasets._graph_text.check_graph_text`). Facts measured on the copy in the
gtsam 4.3 wheel (``gtsam/Data/victoria_park.txt``, 10,608 lines):

- 6,969 poses, 6,968 ``ODOMETRY`` lines, 3,640 ``LANDMARK`` lines, 151 landmarks (trees); no
  ``VERTEX`` lines and no times, so ``load2D`` starts pose 0 at the origin and initialises
  every other pose by chaining the odometry.
- Poses and landmarks share one integer id space in the file: landmark ids (5, 9, 32, ...) are
  skipped by the pose ids, so pose ids run 0..7119 with 151 holes. ``load2D`` keeps pose ``i``
  under the plain integer key ``i`` and landmark ``j`` under ``gtsam.symbol('l', j)``.
- Every odometry factor joins two poses that are consecutive in key order (4 -> 6 skips
  landmark 5), exactly one factor per consecutive pair, no loop closures.
- Every observation comes after the odometry into its pose (none at pose 0); at most two
  observations per pose; 3,331 poses observe something.
- Noise: odometry ``Q = diag(1e-4, 4e-6, 4e-6)`` (sigmas 0.01 m, 0.002 m, 0.002 rad) on every
  edge. ``LANDMARK x y cxx cxy cyy`` lines give the tree in the robot frame; ``load2D``
  converts them to bearing ``atan2(y, x)`` and range ``sqrt(x^2 + y^2)`` with sigmas
  ``sqrt(cxx / 10)`` = 0.2 rad and ``sqrt(cxx)`` = 0.632 m (its own rule of thumb, see
  ``gtsam/slam/dataset.cpp``), so ``R = diag(0.04, 0.4)`` with the bearing first.
- With ``half=True`` (the first ``6969 // 2 = 3484`` poses): 2,020 observations of 82 landmarks.

Mapping to the stream: step ``k`` is the ``k``-th pose in key order (its file id is
``metadata["pose_keys"][k]``); its odometry is the ``BetweenFactorPose2`` from the previous
pose, ``u = [x, y, theta]`` of the measured relative pose (the motion in the frame of pose
``k-1``) and ``Q = noiseModel().covariance()``; its observations are the
``BearingRangeFactor2D`` s on that pose, ``z = [bearing, range]``, ``R`` the factor's
covariance, ``landmark_id`` = the landmark's integer id in the file (``Symbol(key).index()``).
``time = k`` (one time unit per step). There is no ground truth. The estimate starts at the
file's first pose value (the origin) with prior sigmas :data:`INITIAL_POSE_SIGMA`.
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import gtsam
import numpy as np

from swf_gtsam.datasets._graph_text import check_graph_text
from swf_gtsam.errors import ConfigurationError, DataFormatError
from swf_gtsam.stream import MeasurementKind, Observation, Odometry, Step, Stream

__all__ = ["INITIAL_POSE_SIGMA", "load_victoria_park", "default_victoria_park_path"]

#: Prior sigmas ``[m, m, rad]`` on the first pose: the origin is a convention, not a
#: measurement, so it is anchored tightly (the map frame is defined by pose 0).
INITIAL_POSE_SIGMA = np.array([1e-3, 1e-3, 1e-3])


def default_victoria_park_path() -> Path:
    """The ``victoria_park.txt`` shipped with the installed gtsam wheel."""
    try:
        return Path(gtsam.findExampleDataFile("victoria_park.txt"))
    except (RuntimeError, ValueError) as exc:
        raise DataFormatError(f"victoria_park.txt: not found in the gtsam data: {exc}") from exc


def load_victoria_park(
    path: str | Path | None = None, *, half: bool = False, max_steps: int | None = None
) -> Stream:
    """Load Victoria Park (or any ``load2D`` file with one odometry chain) as a stream.

    Parameters
    ----------
    path:
        Text graph file; default :func:`default_victoria_park_path`.
    half:
        Keep only the first ``n_poses // 2`` poses (the first half of the run).
    max_steps:
        Keep at most this many steps (applied after ``half``).

    Odometry between poses ``a < b`` that are not consecutive in key order (loop closures)
    cannot be expressed in a stream; such factors are skipped and counted in
    ``metadata["skipped_between_factors"]``. A missing or duplicated odometry factor between
    consecutive poses raises :class:`DataFormatError`.
    """
    if max_steps is not None and max_steps < 1:
        raise ConfigurationError(f"max_steps must be >= 1, got {max_steps}")
    file = default_victoria_park_path() if path is None else Path(path)
    summary = check_graph_text(file)
    try:
        graph, values = gtsam.load2D(str(file))
    except (RuntimeError, ValueError) as exc:
        raise DataFormatError(f"{file}: gtsam.load2D failed: {exc}") from exc

    pose_keys = sorted(k for k in values.keys() if gtsam.Symbol(k).chr() == 0)
    if not pose_keys:
        raise DataFormatError(f"{file}: no poses")
    rank = {key: i for i, key in enumerate(pose_keys)}
    odometry, observations, skipped = _collect_factors(file, graph, rank)
    for i in range(1, len(pose_keys)):
        if i not in odometry:
            raise DataFormatError(
                f"{file}: no odometry between consecutive poses {pose_keys[i - 1]} and "
                f"{pose_keys[i]}"
            )

    n_keep = len(pose_keys) // 2 if half else len(pose_keys)
    if max_steps is not None:
        n_keep = min(n_keep, max_steps)
    n_keep = max(n_keep, 1)
    steps = tuple(
        Step(
            index=i,
            time=float(i),
            odometry=odometry.get(i) if i > 0 else None,
            observations=tuple(observations.get(i, ())),
        )
        for i in range(n_keep)
    )
    first = values.atPose2(pose_keys[0])
    kept_landmarks = {o.landmark_id for s in steps for o in s.observations}
    all_landmarks = {o.landmark_id for obs in observations.values() for o in obs}
    metadata = {
        "source": str(file),
        "half": half,
        "max_steps": max_steps,
        "time_unit": "step",
        "landmark_id": "integer landmark id of the file (gtsam.Symbol(key).index())",
        "pose_keys": tuple(pose_keys[:n_keep]),
        "n_poses_file": len(pose_keys),
        "n_odometry_file": len(odometry),
        "n_observations_file": sum(len(v) for v in observations.values()),
        "n_landmarks_file": len(all_landmarks),
        "n_steps": n_keep,
        "n_observations": sum(len(s.observations) for s in steps),
        "n_landmarks": len(kept_landmarks),
        "skipped_between_factors": skipped,
        "observations_before_pose": summary.observations_before_pose,
    }
    return Stream(
        name="victoria_park_half" if half else "victoria_park",
        steps=steps,
        initial_pose=np.array([first.x(), first.y(), first.theta()]),
        initial_pose_sigma=INITIAL_POSE_SIGMA.copy(),
        true_landmarks=None,
        metadata=metadata,
    )


def _collect_factors(
    file: Path, graph: gtsam.NonlinearFactorGraph, rank: dict[int, int]
) -> tuple[dict[int, Odometry], dict[int, list[Observation]], int]:
    """Sort the factors into odometry by target step and observations by step."""
    odometry: dict[int, Odometry] = {}
    observations: dict[int, list[Observation]] = defaultdict(list)
    skipped = 0
    for index in range(graph.size()):
        factor = graph.at(index)
        if isinstance(factor, gtsam.BetweenFactorPose2):
            key_from, key_to = factor.keys()
            step_from, step_to = rank.get(key_from), rank.get(key_to)
            if step_from is None or step_to is None:
                raise DataFormatError(f"{file}: odometry {key_from}->{key_to} joins a non-pose")
            if step_to != step_from + 1:
                skipped += 1
                continue
            if step_to in odometry:
                raise DataFormatError(f"{file}: two odometry factors {key_from}->{key_to}")
            relative = factor.measured()
            odometry[step_to] = Odometry(
                u=np.array([relative.x(), relative.y(), relative.theta()]),
                Q=_covariance(file, factor, 3),
            )
        elif isinstance(factor, gtsam.BearingRangeFactor2D):
            pose_key, landmark_key = factor.keys()
            step = rank.get(pose_key)
            if step is None:
                raise DataFormatError(f"{file}: observation from {pose_key}, not a pose")
            bearing_range = factor.measured()
            observations[step].append(
                Observation(
                    landmark_id=int(gtsam.Symbol(landmark_key).index()),
                    kind=MeasurementKind.BEARING_RANGE,
                    z=np.array([bearing_range.bearing().theta(), bearing_range.range()]),
                    R=_covariance(file, factor, 2),
                )
            )
        else:
            raise DataFormatError(f"{file}: unsupported factor {type(factor).__name__}")
    return odometry, dict(observations), skipped


def _covariance(file: Path, factor: gtsam.NoiseModelFactor, dim: int) -> np.ndarray:
    """The factor's Gaussian covariance (``load2D`` builds Gaussian/Diagonal models)."""
    model: Any = factor.noiseModel()  # Gaussian subclasses carry covariance()
    try:
        cov = np.array(model.covariance(), dtype=np.float64)
    except (AttributeError, RuntimeError) as exc:
        raise DataFormatError(
            f"{file}: factor on {list(factor.keys())} has a non-Gaussian noise model"
        ) from exc
    if cov.shape != (dim, dim) or not np.isfinite(cov).all():
        raise DataFormatError(f"{file}: factor on {list(factor.keys())} has a bad covariance")
    return cov
