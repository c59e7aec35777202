"""Check a batch MAP reference against an independent solver: GTSAM's Levenberg-Marquardt.

The reference's own factors (:meth:`~swf_gtsam.factors.base.PlanarFactor.as_gtsam`: the same
residuals and noise models) go into a ``gtsam.NonlinearFactorGraph``; GTSAM's
``LevenbergMarquardtOptimizer`` starts from the reference and runs to its own convergence. A
reference is trusted when LM neither moves any position (pose or landmark) by more than
:data:`MAX_POSITION_CHANGE_M` nor lowers the cost ``E = 1/2 sum_i |R_i^(-1/2) r_i|^2``
(GTSAM's ``graph.error``) by more than :data:`MAX_RELATIVE_COST_DECREASE` of itself. A reference
that stopped short of the minimum fails both (the benchmark's old Victoria Park reference, dead
reckoning moved by at most 20 m, has a cost of about 1.4e7 against the minimum's 1685).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any

import gtsam
import numpy as np

from swf_gtsam.batch import BatchMap
from swf_gtsam.factors.base import StateKind

__all__ = [
    "MAX_POSITION_CHANGE_M",
    "MAX_RELATIVE_COST_DECREASE",
    "ReferenceCheck",
    "check_reference",
    "reference_graph",
]

#: Largest position change (m) GTSAM's LM may make to a trusted reference.
MAX_POSITION_CHANGE_M = 0.01
#: Largest relative cost decrease ``(E_ref - E_lm) / E_ref`` GTSAM's LM may find.
MAX_RELATIVE_COST_DECREASE = 1e-6


@dataclass(frozen=True)
class ReferenceCheck:
    """GTSAM's LM started from a reference: what it changed.

    Attributes:
        max_position_change_m: largest ``|p_lm - p_ref|`` over every pose and landmark.
        max_heading_change_rad: largest ``|wrap(theta_lm - theta_ref)|`` over the poses.
        cost: GTSAM's ``graph.error`` at the reference.
        gtsam_cost: ``graph.error`` at LM's solution.
        relative_cost_decrease: ``(cost - gtsam_cost) / cost`` (negative: LM ended higher).
        gradient_max: largest component of the cost's gradient at the reference, from GTSAM's
            linearization (``gradientAtZero``), in the local tangent space.
        iterations: LM's iterations.
        states: poses and landmarks compared.
        factors: factors in the graph.
        passed: both limits hold (:data:`MAX_POSITION_CHANGE_M`,
            :data:`MAX_RELATIVE_COST_DECREASE`, or those given to :func:`check_reference`).
    """

    max_position_change_m: float
    max_heading_change_rad: float
    cost: float
    gtsam_cost: float
    relative_cost_decrease: float
    gradient_max: float
    iterations: int
    states: int
    factors: int
    passed: bool

    def as_dict(self) -> dict[str, Any]:
        """The fields as plain data."""
        return asdict(self)


def reference_graph(batch: BatchMap) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values]:
    """The batch's factors as GTSAM ``CustomFactor`` s and its estimate as ``gtsam.Values``."""
    graph = gtsam.NonlinearFactorGraph()
    for factor in batch.factors:
        graph.add(factor.as_gtsam())
    values = gtsam.Values()
    for key, kind in batch.kinds.items():
        x = batch.estimate[key]
        if kind is StateKind.POSE:
            values.insert(key, gtsam.Pose2(float(x[0]), float(x[1]), float(x[2])))
        else:
            values.insert(key, np.asarray(x[:2], dtype=float))
    return graph, values


def check_reference(
    batch: BatchMap,
    *,
    max_position_change_m: float = MAX_POSITION_CHANGE_M,
    max_relative_cost_decrease: float = MAX_RELATIVE_COST_DECREASE,
    max_iterations: int = 100,
) -> ReferenceCheck:
    """Start GTSAM's ``LevenbergMarquardtOptimizer`` at ``batch``'s estimate and compare.

    LM runs with a relative error tolerance of 1e-12 and no absolute one, so that it stops at
    its own minimum, not after the first small decrease. ``batch`` is not modified.
    """
    graph, values = reference_graph(batch)
    cost = float(graph.error(values))
    gradient = graph.linearize(values).gradientAtZero().vector()
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iterations)
    params.setRelativeErrorTol(1e-12)
    params.setAbsoluteErrorTol(0.0)
    optimizer = gtsam.LevenbergMarquardtOptimizer(graph, values, params)
    solved = optimizer.optimize()
    gtsam_cost = float(graph.error(solved))
    position_change = 0.0
    heading_change = 0.0
    for key, kind in batch.kinds.items():
        x = batch.estimate[key]
        if kind is StateKind.POSE:
            pose = solved.atPose2(key)
            p = np.array([pose.x(), pose.y()])
            dtheta = float(np.arctan2(np.sin(pose.theta() - x[2]), np.cos(pose.theta() - x[2])))
            heading_change = max(heading_change, abs(dtheta))
        else:
            p = np.asarray(solved.atPoint2(key), dtype=float)
        position_change = max(position_change, float(np.linalg.norm(p - x[:2])))
    relative = (cost - gtsam_cost) / cost if cost > 0.0 else 0.0
    return ReferenceCheck(
        max_position_change_m=position_change,
        max_heading_change_rad=heading_change,
        cost=cost,
        gtsam_cost=gtsam_cost,
        relative_cost_decrease=relative,
        gradient_max=float(np.max(np.abs(gradient))) if gradient.size else 0.0,
        iterations=int(optimizer.iterations()),
        states=len(batch.kinds),
        factors=len(batch.factors),
        passed=position_change <= max_position_change_m and relative <= max_relative_cost_decrease,
    )
