"""The window as GTSAM objects: estimates as ``gtsam.Values``, the marginal prior as a factor.

The marginal prior is stored in the paper's global additive error state about its expansion
point ``x_lin`` (:mod:`swf_gtsam.window.marginal_prior`), a chart that does not depend on the
estimate. ``gtsam.LinearContainerFactor`` instead keeps a Gaussian factor in GTSAM's local chart
at its own linearization point and, linearized at another point ``x``, keeps its Hessian and
only shifts its linear term by ``localCoordinates(x)`` (design page section 6). The two agree
to first order only where the container's linearization point is the estimate it is asked at.

:func:`prior_as_gtsam` therefore exports the prior **expanded at the current estimate**
``x_hat``: with ``T = blockdiag(C(phi_hat), 1, ..., I2, ...)`` (``d global = T d local``),

    G = T^T A_p T,    g = -T^T (b_p + A_p (x_hat - x_lin)),    f = 2 cost(x_hat),

a ``gtsam.HessianFactor`` (GTSAM's error ``0.5 (dx^T G dx - 2 g^T dx + f)``) in a
``gtsam.LinearContainerFactor`` whose linearization point is ``x_hat``. At ``x_hat`` its
error, gradient and Hessian are exactly the prior's as the window's solver sees them; away
from ``x_hat`` it follows GTSAM's container (Hessian frozen in the local chart at ``x_hat``),
so it is a snapshot: call ``getFactors()`` again after the next update.

For states that are not planar ``T`` is :func:`swf_gtsam.value_types.global_D_local` and the
chart derivative ``D(x_hat)`` of the prior's world-frame chart (``J_l^-1`` on SO(3)) is applied
as well: ``G = (D T)^T A_p (D T)`` (:meth:`MarginalPrior.linearize` at the estimate).
"""

from __future__ import annotations

from collections.abc import Mapping

import gtsam
import numpy as np

from swf_gtsam import value_types
from swf_gtsam.factors.base import StateKind
from swf_gtsam.window.marginal_prior import MarginalPrior

__all__ = ["insert_value", "values_of", "prior_as_gtsam"]


def insert_value(values: gtsam.Values, key: int, kind: StateKind, x: np.ndarray) -> None:
    """Insert a state as GTSAM holds it: a ``Pose2`` ``[x, y, phi]``, a ``Point2``, a ``Pose3``...

    (:func:`swf_gtsam.value_types.to_gtsam` for the types that are not planar).
    """
    if kind is StateKind.POSE:
        values.insert(key, gtsam.Pose2(*x))
    elif kind is StateKind.POINT:
        values.insert(key, np.asarray(x, dtype=float))
    else:
        values.insert(key, value_types.to_gtsam(kind, x))


def values_of(
    keys: tuple[int, ...], kinds: tuple[StateKind, ...], estimate: Mapping[int, np.ndarray]
) -> gtsam.Values:
    """The estimates of ``keys`` as a ``gtsam.Values``."""
    out = gtsam.Values()
    for key, kind in zip(keys, kinds, strict=True):
        insert_value(out, key, kind, estimate[key])
    return out


def prior_as_gtsam(
    prior: MarginalPrior, estimate: Mapping[int, np.ndarray]
) -> gtsam.LinearContainerFactor:
    """The marginal prior as a ``gtsam.LinearContainerFactor`` expanded at ``estimate``.

    See the module docstring for the chart. The joint ``HessianFactor`` is summed from one
    single-key factor per state (its diagonal block, linear term and, on the first, the
    constant) and one two-key factor per pair of states (their off-diagonal block): Python's
    GTSAM builds a many-key ``HessianFactor`` only by combining a ``GaussianFactorGraph``.
    """
    A, grad, cost = prior.linearize(estimate, local=True)
    keys = [int(k) for k in prior.keys]
    offsets = np.concatenate([[0], np.cumsum(prior.dims)])
    blocks = [slice(int(offsets[i]), int(offsets[i + 1])) for i in range(len(keys))]
    graph = gtsam.GaussianFactorGraph()
    for i, (key, rows) in enumerate(zip(keys, blocks, strict=True)):
        graph.push_back(
            gtsam.HessianFactor(key, A[rows, rows], -grad[rows], 2.0 * cost if i == 0 else 0.0)
        )
    for i in range(len(keys)):
        for j in range(i + 1, len(keys)):
            bi, bj = blocks[i], blocks[j]
            ni, nj = bi.stop - bi.start, bj.stop - bj.start
            graph.push_back(
                gtsam.HessianFactor(
                    keys[i],
                    keys[j],
                    np.zeros((ni, ni)),
                    A[bi, bj],
                    np.zeros(ni),
                    np.zeros((nj, nj)),
                    np.zeros(nj),
                    0.0,
                )  # fmt: skip
            )
    joint = gtsam.HessianFactor(graph)
    return gtsam.LinearContainerFactor(joint, values_of(prior.keys, prior.kinds, estimate))
