"""The sliding window: config, state, admission, solver, marginalization, policies, diagnostics.

The data path of one update: :mod:`~swf_gtsam.window.admission` (check and insert) ->
:mod:`~swf_gtsam.window.solver` (LM / GN at the policy's Jacobian points,
:mod:`~swf_gtsam.window.policies`) -> :mod:`~swf_gtsam.window.marginalization` (what leaves,
:mod:`~swf_gtsam.window.selection`; the Schur-complement prior,
:mod:`~swf_gtsam.window.marginal_prior`). The linear systems are built by
:mod:`~swf_gtsam.window.linear_system` over :mod:`~swf_gtsam.window.groups` of factors on a
:mod:`~swf_gtsam.window.layout`. :class:`SlidingWindowSmoother` is the GTSAM-facing facade.
"""

from swf_gtsam.window.config import SmootherConfig, Solver
from swf_gtsam.window.marginal_prior import MarginalPrior, schur_complement
from swf_gtsam.window.policies import (
    Linearization,
    LinearizationPolicy,
    oc_positions,
    oc_positions_lagrange,
    policy_for,
    register_policy,
)
from swf_gtsam.window.selection import OldLandmarkRule
from swf_gtsam.window.smoother import SlidingWindowSmoother, UpdateResult
from swf_gtsam.window.state import WindowState

__all__ = [
    "SmootherConfig",
    "Solver",
    "MarginalPrior",
    "schur_complement",
    "Linearization",
    "LinearizationPolicy",
    "policy_for",
    "register_policy",
    "oc_positions",
    "oc_positions_lagrange",
    "OldLandmarkRule",
    "SlidingWindowSmoother",
    "UpdateResult",
    "WindowState",
]
