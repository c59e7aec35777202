"""An update that only adds a pose by odometry: its solution without a solve.

``SmootherConfig.skip_solve_for_odometry``. Most steps of a robot's stream carry one odometry
factor ``f(x_a, x_new)`` from a pose of the window to a new pose and nothing else (Victoria
Park: 1638 of 3484 steps). Every policy's solve looks for a zero of its system vector ``G(x)``
(the ``g`` the solver builds): the gradient ``sum J^T r`` with the Jacobians at the policy's
points (std: ``x_hat``; PL, OC: design page section 5), plus the prior's ``b + A dx``; for
``inv`` the same in its coordinates, ``M^T g_add`` plus the prior's ``b + A eps`` (the chart
Jacobian taken as identity, so ``G`` is not a gradient there either). The last solve
converged: ``G_old(x_hat) ~ 0``. The new factor's residual is ``r(x_a, x_new) = [C(phi_a)^T
(p_new - p_a) - u_p, wrap(phi_new - phi_a - u_phi)]`` (design page section 1) and the new pose
enters no other term. With ``x_new = x_a (+) u`` (:func:`composed_pose`: ``p_a + C(phi_a)
u_p``, ``phi_a + u_phi``):

- ``r = 0``: the new factor adds ``J^T r = 0`` to ``G`` whatever its Jacobian (point, noise
  model, kernel); the new pose's rows of ``G`` are that term alone, so they are 0;
- std: the old terms' Jacobians stay at ``x_hat``, their residuals are unchanged, and so is
  the prior's term: the old rows of ``G`` are ``G_old(x_hat)``;
- PL: the Jacobian points of the old states do not change (``x_breve`` of the prior's states,
  ``x_hat`` of the others): again ``G_old(x_hat)``;
- OC (design page section 5): the new pose joins the constraint-graph component of ``x_a``
  with ``p_hat - p_breve = 0``; the component's mean of ``p_hat - p_breve`` (the rigid shift
  of its Jacobian points [34-44]) changes by the same vector for all its states. A rigid
  translation of both points of a two-state term (an edge: both in one component) leaves its
  Jacobian unchanged (it depends on position differences and headings), one-state planar
  terms have Jacobians that do not depend on the position, absolute generic ones sit at PL's
  points (not shifted): again ``G_old(x_hat)``;
- ``inv``: the frame (anchor, centre) is the prior's, or before any prior the oldest pose's
  (without a prior ``G = M^T g_add`` and ``M`` is invertible, so its zeros do not depend on
  the frame); the new pose's lever ``J (p_new - c)`` enters only its own heading column of
  ``M``, so the old columns of ``M^T g_add`` and the prior's term are unchanged: again
  ``G_old(x_hat)``.

So the old estimate with the composed pose solves the new system exactly when the old one was
solved exactly. The last solve met its tolerances only (``relative_error_tol``): a full solve of
this update would make one more small step from there, which the shortcut leaves out, so the
results move at the tolerance's level. The fold between the two updates keeps the stationary
point (a Schur complement of a system with ``g = 0`` has ``g = 0``), and so keeps the map
landmarks where the last back-substitution put them.

Refused (the update is solved as usual) unless every condition holds: the option is on; the
previous update converged (or was itself skipped after one that did); its factors are known
as rows of its solve (no ``factorsToRemove``, no failed update in between); the update brings
exactly one factor, an ``OdometryFactor`` itself (not a subclass with its own residual), from a
pose in the solve to a pose that is the update's only new value; no landmark is re-activated
and the held-out set did not change.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from swf_gtsam.factors.base import PlanarFactor, StateKind
from swf_gtsam.factors.odometry import OdometryFactor
from swf_gtsam.window.state import WindowState

__all__ = ["composed_pose", "odometry_only_pose"]

_TWO_PI = 2.0 * math.pi


def composed_pose(pose_from: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``[p + C(phi) u_p, wrap(phi + u_phi)]``: the pose at which the odometry residual is 0.

    Bitwise ``[p + rotation(phi) @ u_p, wrap_angle(phi + u_phi)]`` with the package's
    :func:`~swf_gtsam.geometry.rotation` and :func:`~swf_gtsam.geometry.wrap_angle` (the
    definition; ``tests/test_odometry_step_fast.py`` compares the two): ``C(phi)`` from the
    same ``np.cos`` / ``np.sin`` of the heading and multiplied by the same ``@``; the wrap
    ``(a + pi) mod 2 pi - pi`` (``+pi`` to ``-pi``) in Python floats, whose ``%`` is numpy's
    (``fmod``, then ``+ 2 pi`` when the signs differ, ``+0`` for a zero).
    """
    p = np.asarray(pose_from, dtype=float)
    u = np.asarray(u, dtype=float)
    phi = p[2]
    c, s = np.cos(phi), np.sin(phi)
    out = np.empty(3)
    out[:2] = p[:2] + np.array(((c, -s), (s, c))) @ u[:2]
    w = (float(phi + u[2]) + math.pi) % _TWO_PI - math.pi
    out[2] = -math.pi if w >= math.pi else w
    return out


def odometry_only_pose(
    st: WindowState,
    factors: Sequence[PlanarFactor],
    values: Mapping[int, tuple[StateKind, np.ndarray]],
    reactivated: Mapping[int, float],
    held_out_before: set[int],
) -> tuple[int, np.ndarray] | None:
    """The new pose's key and composed estimate if the update is an odometry-only step.

    ``st`` is the window after admission; ``factors``, ``values`` the update's (parsed),
    ``reactivated`` the map landmarks it re-activated, ``held_out_before`` the held-out set
    before it. None when any of the module's conditions on the update itself fails (the
    caller checks the option, the previous solve and the removals).
    """
    if len(factors) != 1 or type(factors[0]) is not OdometryFactor or reactivated:
        return None
    factor = factors[0]
    key_from, key_to = (int(k) for k in factor.keys)
    if set(values) != {key_to} or values[key_to][0] is not StateKind.POSE or key_from == key_to:
        return None
    if st.held_out != held_out_before or key_from not in st.kinds:
        return None
    if st.kinds[key_from] is not StateKind.POSE or key_from in st.map_keys:
        return None
    return key_to, composed_pose(st.estimate[key_from], factor.u_measured)
