"""Planar SLAM factors with analytic Jacobians in the paper's global error state."""

from swf_gtsam.factors.base import PlanarFactor, StateKind, key_name, planar_factor_of
from swf_gtsam.factors.convert import CONVERTIBLE_TYPES, from_gtsam
from swf_gtsam.factors.gtsam_factor import GtsamFactor
from swf_gtsam.factors.measurement import (
    BearingFactor,
    BearingRangeFactor,
    MeasurementFactor,
    RangeFactor,
    RelativePositionFactor,
    measurement_factor,
)
from swf_gtsam.factors.odometry import OdometryFactor
from swf_gtsam.factors.prior import PriorFactor

__all__ = [
    "PlanarFactor",
    "StateKind",
    "key_name",
    "planar_factor_of",
    "from_gtsam",
    "CONVERTIBLE_TYPES",
    "GtsamFactor",
    "MeasurementFactor",
    "BearingFactor",
    "RangeFactor",
    "BearingRangeFactor",
    "RelativePositionFactor",
    "measurement_factor",
    "OdometryFactor",
    "PriorFactor",
]
