"""Convert GTSAM's own planar factors into the package's factors.

Same measurement, same noise model (``gtsam.noiseModel.Robust`` kept as it is). Note the one
change of meaning: ``BetweenFactorPose2``'s residual is ``Logmap(z^-1 T_1^-1 T_2)``, expressed in
the frame of the *measured* pose, ours is the paper's residual in the frame of pose k-1. They
agree to first order at a zero residual up to the rotation ``C(u_phi)`` of the translation rows,
so a noise model that is not isotropic in x-y is read in a slightly different frame.
"""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np

from swf_gtsam.errors import UnsupportedFactorError
from swf_gtsam.factors.base import PlanarFactor, planar_factor_of
from swf_gtsam.factors.gtsam_factor import GtsamFactor
from swf_gtsam.factors.measurement import BearingFactor, BearingRangeFactor, RangeFactor
from swf_gtsam.factors.odometry import OdometryFactor
from swf_gtsam.factors.prior import PriorFactor

__all__ = ["from_gtsam", "CONVERTIBLE_TYPES"]

#: GTSAM factor types :func:`from_gtsam` understands.
CONVERTIBLE_TYPES = (
    gtsam.BetweenFactorPose2,
    gtsam.BearingFactor2D,
    gtsam.RangeFactor2D,
    gtsam.BearingRangeFactor2D,
    gtsam.PriorFactorPose2,
    gtsam.PriorFactorPoint2,
)


def from_gtsam(factor: Any) -> PlanarFactor:
    """The package factor equivalent to a GTSAM planar factor.

    Accepts the :data:`CONVERTIBLE_TYPES` (compiled kernels), the package's own factors and
    the ``CustomFactor`` s they made (returned as they are); any other ``gtsam.NonlinearFactor``
    is wrapped in a :class:`~swf_gtsam.factors.gtsam_factor.GtsamFactor` (linearized by GTSAM).

    Raises:
        UnsupportedFactorError: anything that is not a GTSAM factor (names the type and keys).
    """
    own = planar_factor_of(factor)
    if own is not None:
        return own
    if isinstance(factor, gtsam.BetweenFactorPose2):
        k = factor.keys()
        m = factor.measured()
        return OdometryFactor(k[0], k[1], [m.x(), m.y(), m.theta()], factor.noiseModel())
    if isinstance(factor, gtsam.BearingRangeFactor2D):
        k = factor.keys()
        br: Any = factor.measured()
        z = [br.bearing().theta(), br.range()]
        return BearingRangeFactor(k[0], k[1], z, factor.noiseModel())
    if isinstance(factor, gtsam.BearingFactor2D):
        k = factor.keys()
        return BearingFactor(k[0], k[1], factor.measured().theta(), factor.noiseModel())
    if isinstance(factor, gtsam.RangeFactor2D):
        k = factor.keys()
        return RangeFactor(k[0], k[1], factor.measured(), factor.noiseModel())
    if isinstance(factor, gtsam.PriorFactorPose2):
        return PriorFactor(factor.keys()[0], factor.prior(), factor.noiseModel())
    if isinstance(factor, gtsam.PriorFactorPoint2):
        return PriorFactor(
            factor.keys()[0], np.asarray(factor.prior(), dtype=float), factor.noiseModel()
        )
    if isinstance(factor, gtsam.NonlinearFactor):
        return GtsamFactor(factor)
    keys = []
    try:
        keys = [gtsam.DefaultKeyFormatter(int(k)) for k in factor.keys()]
    except (AttributeError, TypeError):
        pass
    raise UnsupportedFactorError(
        f"cannot convert a {type(factor).__name__} on keys {keys}: supported are "
        + ", ".join(t.__name__ for t in CONVERTIBLE_TYPES)
        + " and the package's own factors"
    )
