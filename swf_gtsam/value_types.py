"""GTSAM's value types in the window: storage, GTSAM's retraction, the window's error state.

The window stores every state as a float array (:attr:`StateKind.width` long) and solves in
GTSAM's local increments at the current estimate (``value.retract(v)``, GTSAM's own). Its
Jacobians and its marginal prior live in one **global error state** per kind, the paper's
global additive error for planar SLAM extended to 3D as a world-frame perturbation:

============  ==================================  ======================================
kind          stored as                           global error ``d`` (first order)
============  ==================================  ======================================
``POSE``      ``[x, y, phi]``                     ``[dp; dphi]`` additive (the paper)
``POINT``     ``[x, y]``                          ``dp`` additive
``POSE3``     ``[R row-major (9), t (3)]``        ``[dtheta; dt]``: ``R = Exp(dtheta) R_e``,
                                                  ``t = t_e + dt`` (world frame, GTSAM's
                                                  ``[rotation; translation]`` order)
``ROT3``      ``R`` row-major (9)                 ``dtheta``: ``R = Exp(dtheta) R_e``
``SO3``       ``R`` row-major (9)                 as ``ROT3`` (``gtsam.SO3``)
``NAVSTATE``  ``[R (9), p (3), v (3)]``           ``[dtheta; dp; dv]``: as ``POSE3``, the
                                                  velocity additive in the world frame
``ROT2``      ``[theta]``                         ``dtheta`` additive (wrapped)
``UNIT3``     unit vector ``p`` (3)               none: GTSAM's local increment at the
                                                  state itself (below); ``std`` only
vectors       ``POINT3``, ``VECTORn``             additive
``DOUBLE``    ``[value]``                         additive
``BIAS``      ``[accelerometer (3), gyro (3)]``   additive (``ConstantBias.vector()``)
============  ==================================  ======================================

Why the world frame for SO(3): its basis is the same at every estimate, as the paper's global
error state is, so a Jacobian taken at a policy's point ``x*`` and one taken at ``x_hat`` act on
the same coordinates (design page section 6), and a global rigid motion is
``dtheta_i = w``, ``dt_i = w x t_i + v`` on every pose (the nullspace of a relative-only 3D
graph, 6-dimensional, depends on the estimate as the planar one does). SO(3) has no global
additive chart: the chart *difference* of a state from a point ``x_e`` is
``Log(R R_e^T)`` (:func:`chart_difference`), and its derivative in the global error state at
``R`` is the inverse left Jacobian ``J_l^-1(Log(R R_e^T))`` (:func:`chart_difference_D_global`),
not the identity. It is the identity only at ``R = R_e``.

GTSAM's local increment at ``x`` relates to the global error as ``d = T(x) v`` to first order
(:func:`global_D_local`): ``blockdiag(C(phi), 1)`` for a ``Pose2`` (design page section 6),
``blockdiag(R, R)`` for a ``Pose3`` (``x Exp(v)`` moves the rotation by ``R w`` in the world
frame and the translation by ``R u``), ``blockdiag(R, R, R)`` for a ``NavState`` (GTSAM's
``NavState.retract([w, u, n])`` moves the attitude by ``R w``, the position by ``R u`` and the
velocity by ``R n`` to first order), ``R`` for a ``Rot3`` / ``SO3``, the identity otherwise.

``Unit3`` (a direction on the sphere S^2, tangent dimension 2) has no global error state: a
2-dimensional basis of the tangent planes that is the same (or even continuous) at every point
does not exist (the hairy ball theorem), and GTSAM's own basis ``B(p)`` (``Unit3.basis()``) jumps
where the smallest component of ``p`` changes. Its "global" error at ``x`` is GTSAM's local
increment at ``x`` itself (``T = I``), which is only right where every Jacobian is taken at the
current estimate: the ``std`` policy (the smoother refuses a ``Unit3`` under ``pl`` / ``oc`` /
``inv``, whose Jacobian points differ from the estimate, in a basis the solve does not use).
Its chart difference from ``x_e`` is GTSAM's ``Unit3(x_e).localCoordinates(Unit3(x))``,
``d = y(c) B_e^T q`` with ``q = x``, ``c = p_e . q``, ``y(c) = acos(c) / sqrt(1 - c^2)`` (and
``B_e^T p_e = 0``); its derivative along the local increment ``v`` at ``q`` (``dq = B(q) v``,
GTSAM's retraction to first order) is ``B_e^T (y I + y'(c) q p_e^T) B(q)`` with ``y'(c) =
(c y - 1) / (1 - c^2)`` (:func:`chart_difference_D_global`).
"""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np

from swf_gtsam.errors import NonFiniteError, ValueTypeError
from swf_gtsam.factors.base import StateKind, key_name
from swf_gtsam.geometry import global_D_local as pose2_global_D_local
from swf_gtsam.geometry import wrap_angle

__all__ = [
    "to_gtsam",
    "from_gtsam_value",
    "read_value",
    "retract",
    "global_D_local",
    "global_D_local_rows",
    "rotation_of",
    "chart_difference",
    "chart_difference_D_global",
]

#: ``Values`` accessors tried in order, with the kind each gives (vectors last).
_ACCESSORS = (
    ("atPose2", StateKind.POSE),
    ("atPoint2", StateKind.POINT),
    ("atPose3", StateKind.POSE3),
    ("atPoint3", StateKind.POINT3),
    ("atRot2", StateKind.ROT2),
    ("atRot3", StateKind.ROT3),
    ("atSO3", StateKind.SO3),
    ("atUnit3", StateKind.UNIT3),
    ("atNavState", StateKind.NAVSTATE),
    ("atConstantBias", StateKind.BIAS),
    ("atDouble", StateKind.DOUBLE),
)
#: Kinds whose GTSAM retraction is vector addition.
_ADDITIVE = frozenset(
    {StateKind.POINT3, StateKind.DOUBLE, StateKind.BIAS}
    | {k for k in StateKind if k.value.startswith("vector")}
)
#: Kinds stored with a rotation matrix first (row-major, 9 entries), world-frame rotation error.
_ROTATION_FIRST = frozenset({StateKind.POSE3, StateKind.ROT3, StateKind.SO3, StateKind.NAVSTATE})


def to_gtsam(kind: StateKind, x: np.ndarray) -> Any:
    """The GTSAM value of a stored state (a ``Pose3``, ``Rot3``, ... or a numpy vector)."""
    if kind is StateKind.POSE:
        return gtsam.Pose2(float(x[0]), float(x[1]), float(x[2]))
    if kind is StateKind.POSE3:
        return gtsam.Pose3(gtsam.Rot3(np.reshape(x[:9], (3, 3))), np.asarray(x[9:12], dtype=float))
    if kind is StateKind.ROT3:
        return gtsam.Rot3(np.reshape(x[:9], (3, 3)))
    if kind is StateKind.SO3:
        return gtsam.SO3(np.reshape(np.asarray(x[:9], dtype=float), (3, 3)))
    if kind is StateKind.NAVSTATE:
        return gtsam.NavState(
            gtsam.Rot3(np.reshape(x[:9], (3, 3))),
            np.asarray(x[9:12], dtype=float),
            np.asarray(x[12:15], dtype=float),
        )
    if kind is StateKind.ROT2:
        return gtsam.Rot2(float(x[0]))
    if kind is StateKind.UNIT3:
        return gtsam.Unit3(np.asarray(x[:3], dtype=float))
    if kind is StateKind.DOUBLE:
        return float(x[0])
    if kind is StateKind.BIAS:
        return gtsam.imuBias.ConstantBias(
            np.asarray(x[:3], dtype=float), np.asarray(x[3:6], dtype=float)
        )
    return np.asarray(x[: kind.dim], dtype=float)


def _stored(value: Any, kind: StateKind) -> np.ndarray:
    if kind is StateKind.POSE3:
        return np.concatenate([value.rotation().matrix().ravel(), value.translation()])
    if kind in (StateKind.ROT3, StateKind.SO3):
        return np.asarray(value.matrix(), dtype=float).ravel()
    if kind is StateKind.NAVSTATE:
        return np.concatenate(
            [value.attitude().matrix().ravel(), value.position(), value.velocity()]
        )
    if kind is StateKind.ROT2:
        return np.array([value.theta()])
    if kind is StateKind.UNIT3:
        return np.asarray(value.point3(), dtype=float).reshape(-1)
    if kind is StateKind.POSE:
        return np.array([value.x(), value.y(), value.theta()])
    if kind is StateKind.BIAS:
        return np.asarray(value.vector(), dtype=float).reshape(-1)
    return np.asarray(value, dtype=float).reshape(-1)


def from_gtsam_value(value: Any, key: int) -> tuple[StateKind, np.ndarray]:
    """The kind and stored array of a GTSAM value object or a numpy vector.

    A vector of length 2 / 3 is a ``Point2`` / ``Point3`` (GTSAM's point types). A length-3
    array is *not* read as a ``Pose2`` here (the mapping form of ``newTheta`` does that). A
    Python ``float`` is a ``DOUBLE`` (GTSAM's ``double`` values), a 1-vector a ``VECTOR1``.

    Raises:
        ValueTypeError: not a value type the window holds.
        NonFiniteError: NaN or infinite entries.
    """
    kinds = {
        gtsam.Pose2: StateKind.POSE,
        gtsam.Pose3: StateKind.POSE3,
        gtsam.Rot2: StateKind.ROT2,
        gtsam.Rot3: StateKind.ROT3,
        gtsam.SO3: StateKind.SO3,
        gtsam.NavState: StateKind.NAVSTATE,
        gtsam.Unit3: StateKind.UNIT3,
        gtsam.imuBias.ConstantBias: StateKind.BIAS,
        float: StateKind.DOUBLE,
    }
    kind = kinds.get(type(value))
    if kind is None:
        try:
            arr = np.asarray(value, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise ValueTypeError(
                f"key {key_name(key)}: cannot hold a {type(value).__name__} (Pose2, Point2, "
                "Pose3, Point3, Rot2, Rot3, SO3, NavState, Unit3, double, "
                "imuBias.ConstantBias or a vector)"
            ) from exc
        kind = StateKind.vector(arr.size)
    out = _stored(value, kind)
    if not np.isfinite(out).all():
        raise NonFiniteError(f"key {key_name(key)}: value is not finite: {out.tolist()}")
    return kind, out


def read_value(values: gtsam.Values, key: int) -> tuple[StateKind, np.ndarray]:
    """The kind and stored array of ``values``' entry at ``key`` (see :data:`_ACCESSORS`)."""
    for accessor, _kind in _ACCESSORS:
        try:
            value = getattr(values, accessor)(key)
        except RuntimeError:
            continue
        return from_gtsam_value(value, key)
    try:
        return from_gtsam_value(values.atVector(key), key)
    except RuntimeError as exc:
        raise ValueTypeError(
            f"key {key_name(key)}: value is none of Pose2, Point2, Pose3, Point3, Rot2, Rot3, "
            "SO3, NavState, Unit3, double, imuBias.ConstantBias, Vector"
        ) from exc


def retract(kind: StateKind, x: np.ndarray, v: np.ndarray) -> np.ndarray:
    """``x.retract(v)`` by GTSAM (stored array in, stored array out)."""
    if kind in _ADDITIVE:
        return np.asarray(x, dtype=float) + v
    return _stored(to_gtsam(kind, x).retract(np.asarray(v, dtype=float)), kind)


def rotation_of(kind: StateKind, x: np.ndarray) -> np.ndarray:
    """The rotation matrix of a stored ``POSE3`` / ``ROT3`` / ``SO3`` / ``NAVSTATE``."""
    assert kind in _ROTATION_FIRST
    return np.reshape(np.asarray(x[:9], dtype=float), (3, 3))


def global_D_local(kind: StateKind, x: np.ndarray) -> np.ndarray:
    """``T(x)``: the global error per GTSAM local increment at ``x`` (module docstring)."""
    if kind is StateKind.POSE:
        return pose2_global_D_local(float(x[2]))
    if kind in _ROTATION_FIRST:
        return np.kron(np.eye(kind.dim // 3), rotation_of(kind, x))
    return np.eye(kind.dim)


def global_D_local_rows(kind: StateKind, x: np.ndarray) -> np.ndarray:
    """:func:`global_D_local` of every row of the stacked states ``x`` ``(N, width)``."""
    if kind in _ROTATION_FIRST:
        R = np.reshape(x[:, :9], (-1, 3, 3))
        out = np.zeros((len(x), kind.dim, kind.dim))
        for b in range(0, kind.dim, 3):
            out[:, b : b + 3, b : b + 3] = R
        return out
    return np.array([global_D_local(kind, row) for row in x]).reshape(len(x), kind.dim, kind.dim)


def chart_difference(kind: StateKind, x: np.ndarray, x_e: np.ndarray) -> np.ndarray:
    """The global error of ``x`` from ``x_e``: ``d`` with ``x = x_e (+) d`` (module docstring).

    ``Log(R R_e^T)`` for the rotations of ``POSE3`` / ``ROT3`` / ``SO3`` / ``NAVSTATE``, a
    wrapped difference for the angles of ``POSE`` / ``ROT2``, GTSAM's local coordinates at
    ``x_e`` for a ``UNIT3``, a plain difference otherwise.
    """
    x = np.asarray(x, dtype=float)
    x_e = np.asarray(x_e, dtype=float)
    if kind is StateKind.UNIT3:
        return np.asarray(
            gtsam.Unit3(x_e[:3]).localCoordinates(gtsam.Unit3(x[:3])), dtype=float
        ).reshape(2)
    if kind in _ROTATION_FIRST:
        R, R_e = rotation_of(kind, x), rotation_of(kind, x_e)
        w = gtsam.Rot3.Logmap(gtsam.Rot3(R @ R_e.T))
        return np.concatenate([w, x[9 : kind.width] - x_e[9 : kind.width]])
    d = x[: kind.dim] - x_e[: kind.dim]
    if kind is StateKind.POSE:
        d[2] = wrap_angle(d[2])
    elif kind is StateKind.ROT2:
        d[0] = wrap_angle(d[0])
    return d


def chart_difference_D_global(kind: StateKind, x: np.ndarray, x_e: np.ndarray) -> np.ndarray:
    """``d chart_difference(x (+) e, x_e) / d e`` at ``e = 0``, ``e`` the global error at ``x``.

    ``Log(Exp(e) Exp(w)) = w + J_l^-1(w) e + O(e^2)`` with ``w = Log(R R_e^T)``; GTSAM's
    ``Rot3.LogmapDerivative(w)`` is ``J_r^-1(w)`` and ``J_l^-1(w) = J_r^-1(-w)``. The identity
    for every other kind (and for the translation of a ``POSE3``, the position and velocity
    of a ``NAVSTATE``) but ``UNIT3``, whose ``e`` is the local increment at ``x`` (module
    docstring): ``B_e^T (y I + y'(c) q p_e^T) B(q)``.

    Raises:
        FloatingPointError: a ``UNIT3`` at the antipode of ``x_e``, where the chart is not
            differentiable (GTSAM returns a constant there).
    """
    if kind is StateKind.UNIT3:
        return _unit3_difference_D_local(np.asarray(x[:3], dtype=float), x_e[:3])
    if kind not in _ROTATION_FIRST:
        return np.eye(kind.dim)
    w = chart_difference(StateKind.ROT3, x[:9], x_e[:9])
    out = np.eye(kind.dim)
    out[:3, :3] = gtsam.Rot3.LogmapDerivative(-w)
    return out


def _unit3_difference_D_local(x: np.ndarray, x_e: np.ndarray) -> np.ndarray:
    """``d localCoordinates(x_e, retract(x, v)) / d v`` at ``v = 0`` (module docstring).

    The branches follow GTSAM's ``Unit3::localCoordinates``: ``y(c) = acos(c) / sqrt(1 - c^2)``,
    its first-order expansion ``1 - (c - 1) / 3`` (``y' = -1/3``) when ``1 - c^2`` is below
    the machine epsilon and ``c > 0``.
    """
    q_unit, e_unit = gtsam.Unit3(x), gtsam.Unit3(np.asarray(x_e, dtype=float))
    q = np.asarray(q_unit.point3(), dtype=float)
    p_e = np.asarray(e_unit.point3(), dtype=float)
    c = float(p_e @ q)
    z = 1.0 - c * c
    if z < np.finfo(float).eps:
        if c <= 0.0:
            raise FloatingPointError(
                "Unit3 chart difference at the antipode of its expansion point is undefined"
            )
        y, dy = 1.0 - (c - 1.0) / 3.0, -1.0 / 3.0
    else:
        y = float(np.arccos(c)) / np.sqrt(z)
        dy = (c * y - 1.0) / z
    B_e = np.asarray(e_unit.basis(), dtype=float)
    B_q = np.asarray(q_unit.basis(), dtype=float)
    return B_e.T @ (y * B_q + dy * np.outer(q, p_e @ B_q))  # type: ignore[no-any-return]
