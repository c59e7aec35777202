"""Landmark measurements from a pose: bearing, range, bearing-range, relative position.

Measurement model [8-11]: landmark ``i`` seen from pose ``j`` by a sensor at ``d`` in the robot
frame,

    p_rel = C(phi_R)^T (p_L - p_R) - d,      z = h(p_rel) + v,  v ~ N(0, R)

with ``h`` the bearing ``atan2(y, x)``, the range ``|p_rel|``, both, or ``p_rel`` itself.
Residual ``r = h(p_rel) - z`` (bearings wrapped), as GTSAM's ``BearingFactor2D`` /
``RangeFactor2D`` / ``BearingRangeFactor2D``. Jacobians in the global additive error state at
a linearization point ``x*`` [10-11]:

    p_rel_D_pose     = C(phi*)^T [-I2, -J (p*_L - p*_R)]
    p_rel_D_landmark = C(phi*)^T
    bearing_D_p_rel  = [-y, x] / (x^2 + y^2),      range_D_p_rel = [x, y] / |p_rel|

and ``error_D_state = h_D_p_rel(p_rel*) p_rel_D_state``. Without an offset the bearing and
range Jacobians do not depend on the heading; with one (UTIAS: ``d = [0.219, 0]``) they do.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, ClassVar

import numpy as np

from swf_gtsam.errors import DegenerateGeometryError, NonFiniteError
from swf_gtsam.factors import kernels
from swf_gtsam.factors.base import PlanarFactor, StateKind, key_name
from swf_gtsam.geometry import J, rotation, wrap_angle
from swf_gtsam.stream import MeasurementKind

__all__ = [
    "MeasurementFactor",
    "BearingFactor",
    "RangeFactor",
    "BearingRangeFactor",
    "RelativePositionFactor",
    "measurement_factor",
    "p_landmark_in_sensor",
]

MIN_SENSOR_DISTANCE = kernels.MIN_SENSOR_DISTANCE


def p_landmark_in_sensor(pose: np.ndarray, landmark: np.ndarray, offset: np.ndarray) -> np.ndarray:
    """``p_rel = C(phi)^T (p_L - p_R) - d`` for ``(N, 3)`` poses and ``(N, 2)`` landmarks."""
    return np.einsum("nji,nj->ni", rotation(pose[:, 2]), landmark - pose[:, :2]) - offset


class MeasurementFactor(PlanarFactor):
    """A measurement ``z = h(p_rel) + v`` of a ``Point2`` landmark from a ``Pose2``."""

    state_kinds = (StateKind.POSE, StateKind.POINT)
    kind: ClassVar[MeasurementKind]
    #: Which components of ``z`` are angles (wrapped in the residual).
    angle_rows: ClassVar[tuple[int, ...]] = ()

    def __init__(
        self,
        pose_key: int,
        landmark_key: int,
        measured: Any,
        noise_model: Any,
        sensor_offset: Any = None,
    ) -> None:
        def what() -> str:  # the factor's name, built only for an error message
            return f"{type(self).__name__}({key_name(pose_key)}, {key_name(landmark_key)})"

        z = np.asarray(measured, dtype=float).reshape(-1)
        if z.shape != (self.kind.dim,) or not np.isfinite(z).all():
            raise NonFiniteError(
                f"{what()}: measurement must be {self.kind.dim} finite numbers, got {z.tolist()}"
            )
        self._check_measurement(z, what)
        offset = np.zeros(2) if sensor_offset is None else np.asarray(sensor_offset, dtype=float)
        if offset.shape != (2,) or not np.isfinite(offset).all():
            raise NonFiniteError(f"{what()}: sensor offset must be 2 finite numbers, got {offset}")
        self.measured = z
        self.sensor_offset = offset
        super().__init__((pose_key, landmark_key), noise_model, self.kind.dim)

    def _check_measurement(self, z: np.ndarray, what: Callable[[], str]) -> None:
        """Reject physically impossible measurements (ranges <= 0); ``what()`` names the factor."""

    @staticmethod
    def _range_check(r: float, what: Callable[[], str]) -> None:
        if r <= 0.0:
            raise DegenerateGeometryError(f"{what()}: measured range must be > 0, got {r}")

    @classmethod
    def h(cls, p_rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Predicted measurement ``(N, d)`` and ``h_D_p_rel`` ``(N, d, 2)``."""
        raise NotImplementedError

    def parameters(self) -> dict[str, np.ndarray]:
        """Measured ``z`` and the sensor offset."""
        return {"z": self.measured, "offset": self.sensor_offset}

    @classmethod
    def kernel_inputs(
        cls, params: dict[str, np.ndarray], kinds: tuple[StateKind, ...]
    ) -> tuple[int, np.ndarray] | None:
        """The kind's code with ``[z, offset]`` per row (:mod:`swf_gtsam.factors.kernels`).

        None for a subclass with its own :meth:`evaluate` or ``h``: the kernel computes the
        package's four measurement models only.
        """
        own = cls.inherits(MeasurementFactor, "evaluate") and cls.inherits(_BY_KIND[cls.kind], "h")
        if not own:
            return None
        packed = np.concatenate([params["z"], params["offset"]], axis=1).astype(float)
        return _KERNEL_CODE[cls.kind], packed

    @classmethod
    def evaluate(
        cls,
        params: dict[str, np.ndarray],
        states_hat: Sequence[np.ndarray],
        states_star: Sequence[np.ndarray] | None,
        keys: np.ndarray,
    ) -> tuple[np.ndarray, list[np.ndarray] | None]:
        """Residual ``h(p_rel) - z`` at ``x_hat``; Jacobians [10-11] at ``x*``."""
        pose, landmark = states_hat
        offset = params["offset"]
        p_rel = p_landmark_in_sensor(pose, landmark, offset)
        cls._check_distance(p_rel, keys)
        z_pred, _ = cls.h(p_rel)
        r = z_pred - params["z"]
        for row in cls.angle_rows:
            r[:, row] = wrap_angle(r[:, row])
        if states_star is None:
            return r, None
        pose_s, landmark_s = states_star
        p_rel_s = p_landmark_in_sensor(pose_s, landmark_s, offset)
        cls._check_distance(p_rel_s, keys)
        _, h_D_p_rel = cls.h(p_rel_s)
        c_t = np.swapaxes(rotation(pose_s[:, 2]), 1, 2)
        n = pose.shape[0]
        p_rel_D_pose = np.empty((n, 2, 3))
        p_rel_D_pose[:, :, :2] = -c_t
        p_rel_D_pose[:, :, 2] = -np.einsum("nij,jk,nk->ni", c_t, J, landmark_s - pose_s[:, :2])
        error_D_pose = np.einsum("nij,njk->nik", h_D_p_rel, p_rel_D_pose)
        error_D_landmark = np.einsum("nij,njk->nik", h_D_p_rel, c_t)
        return r, [error_D_pose, error_D_landmark]

    @classmethod
    def _check_distance(cls, p_rel: np.ndarray, keys: np.ndarray) -> None:
        dist = np.linalg.norm(p_rel, axis=1)
        bad = np.flatnonzero(~(dist > MIN_SENSOR_DISTANCE))
        if cls.kind is not MeasurementKind.RELATIVE_POSITION and bad.size:
            i = int(bad[0])
            raise DegenerateGeometryError(
                f"{cls.__name__}({key_name(keys[i, 0])}, {key_name(keys[i, 1])}): landmark "
                f"coincides with the sensor (distance {dist[i]:.3g} m); bearing/range undefined"
            )


def _bearing(p_rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    x, y = p_rel[:, 0], p_rel[:, 1]
    r2 = x * x + y * y
    return np.arctan2(y, x), np.stack([-y / r2, x / r2], axis=1)


def _range(p_rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    rng = np.linalg.norm(p_rel, axis=1)
    return rng, p_rel / rng[:, None]


class BearingFactor(MeasurementFactor):
    """Bearing ``atan2(y, x)`` of the landmark in the sensor frame (GTSAM: ``BearingFactor2D``)."""

    kind = MeasurementKind.BEARING
    angle_rows = (0,)

    @classmethod
    def h(cls, p_rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Bearing and ``[-y, x] / (x^2 + y^2)``."""
        b, b_D = _bearing(p_rel)
        return b[:, None], b_D[:, None, :]


class RangeFactor(MeasurementFactor):
    """Range ``|p_rel|`` to the landmark (GTSAM: ``RangeFactor2D``)."""

    kind = MeasurementKind.RANGE

    def _check_measurement(self, z: np.ndarray, what: Callable[[], str]) -> None:
        self._range_check(float(z[0]), what)

    @classmethod
    def h(cls, p_rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Range and ``[x, y] / r``."""
        rng, r_D = _range(p_rel)
        return rng[:, None], r_D[:, None, :]


class BearingRangeFactor(MeasurementFactor):
    """Bearing then range (GTSAM: ``BearingRangeFactor2D``), ``z = [bearing, range]``."""

    kind = MeasurementKind.BEARING_RANGE
    angle_rows = (0,)

    def _check_measurement(self, z: np.ndarray, what: Callable[[], str]) -> None:
        self._range_check(float(z[1]), what)

    @classmethod
    def h(cls, p_rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``[bearing, range]`` and their stacked gradients (written in place: no stacking)."""
        x, y = p_rel[:, 0], p_rel[:, 1]
        r2 = x * x + y * y
        rng = np.sqrt(r2)
        z = np.empty((p_rel.shape[0], 2))
        z[:, 0] = np.arctan2(y, x)
        z[:, 1] = rng
        z_D = np.empty((p_rel.shape[0], 2, 2))
        z_D[:, 0, 0] = -y / r2
        z_D[:, 0, 1] = x / r2
        z_D[:, 1, :] = p_rel / rng[:, None]
        return z, z_D


class RelativePositionFactor(MeasurementFactor):
    """The landmark position in the sensor frame, ``z = p_rel``."""

    kind = MeasurementKind.RELATIVE_POSITION

    @classmethod
    def h(cls, p_rel: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``p_rel`` and the identity."""
        return p_rel.copy(), np.broadcast_to(np.eye(2), (p_rel.shape[0], 2, 2))


_KERNEL_CODE = {
    MeasurementKind.BEARING: kernels.BEARING,
    MeasurementKind.RANGE: kernels.RANGE,
    MeasurementKind.BEARING_RANGE: kernels.BEARING_RANGE,
    MeasurementKind.RELATIVE_POSITION: kernels.RELATIVE_POSITION,
}

_BY_KIND: dict[MeasurementKind, type[MeasurementFactor]] = {
    cls.kind: cls
    for cls in (BearingFactor, RangeFactor, BearingRangeFactor, RelativePositionFactor)
}


def measurement_factor(
    kind: MeasurementKind | str,
    pose_key: int,
    landmark_key: int,
    measured: Any,
    noise_model: Any,
    sensor_offset: Any = None,
) -> MeasurementFactor:
    """The measurement factor of the given kind (e.g. from a stream ``Observation``)."""
    cls = _BY_KIND[MeasurementKind(kind)]
    return cls(pose_key, landmark_key, measured, noise_model, sensor_offset)
