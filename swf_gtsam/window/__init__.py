"""The sliding window: linear system, marginal prior, policies, selection, smoother."""

from swf_gtsam.window.marginal_prior import MarginalPrior, schur_complement
from swf_gtsam.window.policies import Linearization, oc_positions, oc_positions_lagrange
from swf_gtsam.window.selection import OldLandmarkRule
from swf_gtsam.window.smoother import SlidingWindowSmoother, UpdateResult

__all__ = [
    "MarginalPrior",
    "schur_complement",
    "Linearization",
    "oc_positions",
    "oc_positions_lagrange",
    "OldLandmarkRule",
    "SlidingWindowSmoother",
    "UpdateResult",
]
