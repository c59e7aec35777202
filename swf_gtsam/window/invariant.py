"""The invariant policy ``inv``: error coordinates whose unobservable directions never move.

Design page section 10. The standard SWF loses the rotation direction of its nullspace because
``N(x)`` of planar SLAM moves with the point it is evaluated at. In these error coordinates
``eps`` the unobservable directions are constant, so every Jacobian is evaluated at the
current estimate (std's accuracy) and the window Hessian keeps nullity 3:

- a pose's error in the world frame, rotation about a centre ``c`` (fixed between
  marginalizations): ``phi = phi_hat + dtheta``, ``p = c + C(dtheta) (p_hat - c) + rho``; to
  first order ``dp = rho + J (p_hat - c) dtheta``, ``dphi = dtheta``;
- a landmark's error relative to the rotation error of one **anchor pose** ``a`` of the
  window: ``p_L = c + C(dtheta_a) (p_L_hat - c) + delta``; ``dp_L = delta + J (p_L_hat - c)
  dtheta_a``.

Property (the docstring's proof, checked by the tests): write the additive error as
``dx = M(x_hat) eps``, ``M = I + E`` with ``E`` the levers ``J (p - c)`` into the heading
columns (the pose's own, the anchor's for a landmark). A global rigid motion (rotation ``a``
about ``c``, then a translation ``t``) is ``eps = (t, a)`` on every pose and ``delta = t`` on
every landmark, whatever ``x_hat``: its columns ``N_inv`` (:func:`rigid_nullspace`) are
constant, and ``M N_inv = N(x_hat)``, the additive nullspace of section 2 about ``c``. So for a
factor invariant to rigid motions, ``H_add N(x_hat) = 0`` gives ``(H_add M) N_inv = 0`` at every
``x_hat``; the marginal prior is a Schur complement of such terms and keeps ``N_inv`` (stored as
it is, section 10's "chart Jacobian taken as identity"), and so does every re-anchoring, which
maps ``N_inv`` into its own span (:func:`reanchor_map`).

The pieces: the flat coordinate maps (:func:`additive_D_invariant`, :func:`local_D_invariant`,
:func:`reanchor_map`, :func:`chart_difference`, :func:`chart_retract`); the prior in these
coordinates (:class:`InvariantPrior`); the solver's increments (:class:`InvariantChart`); the
fold's coordinate change (:func:`fold_system`); the policy (:class:`InvariantPolicy`).
"""

from __future__ import annotations

import functools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, NamedTuple

import numpy as np
import scipy.linalg

from swf_gtsam.errors import ConfigurationError
from swf_gtsam.factors.base import StateKind, key_name
from swf_gtsam.geometry import rotation, wrap_angle
from swf_gtsam.window import invariant_kernels as kernels
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.linear_system import accumulate
from swf_gtsam.window.marginal_prior import MarginalPrior
from swf_gtsam.window.policies import (
    Linearization,
    StandardPolicy,
    register_policy,
)
from swf_gtsam.window.solver import limit_step_per_state

if TYPE_CHECKING:
    from swf_gtsam.window.groups import FactorGroup
    from swf_gtsam.window.state import WindowState

__all__ = [
    "InvariantFrame",
    "Columns",
    "columns_of",
    "columns_in",
    "Levers",
    "levers",
    "additive_D_invariant",
    "local_D_invariant",
    "reanchor_map",
    "chart_difference",
    "chart_retract",
    "rigid_nullspace",
    "InvariantPrior",
    "prior_minimizer",
    "about_mean",
    "InvariantChart",
    "InvariantPolicy",
    "fold_frame",
    "fold_system",
    "with_anchor",
    "layout_flat",
]


@dataclass(frozen=True)
class InvariantFrame:
    """The coordinates' two choices: the anchor pose of every landmark and the centre ``c``.

    ``anchor`` None: no pose to anchor to (landmarks then take plain additive errors).
    """

    anchor: int | None
    centre: tuple[float, float]
    #: ``(sum x, sum y, count)`` of the positions landmarks had when they left the window, over
    #: every fold so far (:func:`fold_frame`; carried by the prior)
    departed: tuple[float, float, float] = (0.0, 0.0, 0.0)


class Columns(NamedTuple):
    """Where the states sit in a flat tangent vector."""

    pose: np.ndarray  # (P,) first column of each pose
    point: np.ndarray  # (Q,) first column of each landmark
    anchor: int  # the anchor's heading column, -1 for none
    size: int


def columns_of(keys: Sequence[int], kinds: Sequence[StateKind], anchor: int | None) -> Columns:
    """Where the states ``keys`` sit, stacked in order.

    ``ConfigurationError`` if the anchor is not one of them.
    """
    dims = np.array([k.dim for k in kinds], dtype=np.int64)
    offsets = np.concatenate([[0], np.cumsum(dims)[:-1]]).astype(np.int64)
    is_pose = np.array([k is StateKind.POSE for k in kinds], dtype=bool)
    col = -1
    if anchor is not None:
        try:
            i = list(keys).index(anchor)
        except ValueError:
            raise ConfigurationError(
                f"inv: the anchor pose {key_name(anchor)} is not among the states"
            ) from None
        col = int(offsets[i]) + 2
    return Columns(offsets[is_pose], offsets[~is_pose], col, int(dims.sum()))


def columns_in(layout: StateLayout, anchor: int | None) -> Columns:
    """:func:`columns_of` ``(layout.keys, layout.kinds, anchor)``, from the layout's offsets."""
    if not layout.keys:
        return columns_of(layout.keys, layout.kinds, anchor)
    offsets, is_pose = layout.offsets, layout.is_pose
    col = -1
    if anchor is not None:
        i = layout.index.get(anchor)
        if i is None:
            raise ConfigurationError(
                f"inv: the anchor pose {key_name(anchor)} is not among the states"
            )
        col = int(offsets[i]) + 2
    return Columns(offsets[is_pose], offsets[~is_pose], col, layout.size)


class Levers(NamedTuple):
    """A change of variables ``I + E`` whose ``E`` maps heading columns into position rows.

    ``E = scatter(E_h)``: ``E[:, heading] = E_h``, every other column zero. Every map of this
    module has that form (:func:`levers`), so ``E E' = 0`` for any two of them and products
    with a dense ``H`` cost ``O(n^2 P)`` (``P`` poses) instead of ``O(n^3)``.
    """

    heading: np.ndarray  # (P,) the heading columns
    E_h: np.ndarray  # (n, P)

    def apply(self, eps: np.ndarray) -> np.ndarray:
        """``(I + E) eps``."""
        return eps + self.E_h @ eps[self.heading]

    def dense(self) -> np.ndarray:
        """``I + E`` as a dense matrix."""
        out = np.eye(self.E_h.shape[0])
        out[:, self.heading] += self.E_h
        return out

    def __neg__(self) -> Levers:  # the inverse: (I + E)^-1 = I - E since E E = 0
        return Levers(self.heading, -self.E_h)

    def __sub__(self, other: Levers) -> Levers:  # (I + E)(I - E') = I + E - E'
        return Levers(self.heading, self.E_h - other.E_h)


def levers(cols: Columns, v: np.ndarray, centre: np.ndarray) -> Levers:
    """``M = I + E`` at the flat estimate ``v``.

    ``E`` holds ``J (p - c)`` from each pose's heading into its position rows, and from the
    anchor's heading into every landmark's.
    """
    c = np.asarray(centre, dtype=float)
    v = np.asarray(v, dtype=float)
    E_h = kernels.lever_columns(cols.pose, cols.point, cols.anchor, cols.size, v, c)
    return Levers(cols.pose + 2, E_h)


def additive_D_invariant(
    cols: Columns, v: np.ndarray, centre: np.ndarray, *, inverse: bool = False
) -> np.ndarray:
    """``M = d(additive error)/d(eps)`` at the flat estimate ``v``: ``dx = M eps`` (dense).

    ``M = I + E``: pose rows ``[[I2, J (p - c)], [0, 1]]``, landmark rows ``I2`` on ``delta`` and
    ``J (p_L - c)`` on the anchor's ``dtheta``. ``E`` maps heading columns into position rows,
    so ``E E = 0`` and ``M^-1 = I - E`` (``inverse=True``).
    """
    M = levers(cols, v, centre)
    return (-M if inverse else M).dense()


def _local_rotation(cols: Columns, v: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``blockdiag(C(phi)^T, 1, ..., I2, ...) x`` (``x`` a vector or rows): additive -> local."""
    out = np.array(x, dtype=float)
    if cols.pose.size:
        C = rotation(v[cols.pose + 2])  # (P, 2, 2)
        shape = (-1,) + (1,) * (out.ndim - 1)
        px, py = out[cols.pose], out[cols.pose + 1]
        out[cols.pose] = C[:, 0, 0].reshape(shape) * px + C[:, 1, 0].reshape(shape) * py
        out[cols.pose + 1] = C[:, 0, 1].reshape(shape) * px + C[:, 1, 1].reshape(shape) * py
    return out


def local_D_invariant(cols: Columns, v: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """``K``: GTSAM's local increment per invariant increment, ``v_local = K eps`` (dense).

    ``K = blockdiag(C(phi)^T, 1, ..., I2, ...) M``, exact at a zero increment (GTSAM's
    ``Pose2`` increment is ``C(phi)^T dp``, ``dphi``; a landmark's is ``dp``).
    """
    return _local_rotation(cols, v, levers(cols, v, centre).dense())


def reanchor_map(
    cols_old: Columns,
    centre_old: np.ndarray,
    cols_new: Columns,
    centre_new: np.ndarray,
    v: np.ndarray,
) -> Levers:
    """``L``: ``eps_old = L eps_new`` at the flat estimate ``v`` (same states, new frame).

    ``L = M_old^-1 M_new = I + E_new - E_old`` (``E_old E_new = 0``): a pose's
    ``rho_old = rho_new + J (c_old - c_new) dtheta``; a landmark's ``delta_old = delta_new +
    J (p_L - c_new) dtheta_b - J (p_L - c_old) dtheta_a`` (section 10's ``delta' = delta +
    J p_L (dtheta_a - dtheta_b)`` at ``c = 0``). It maps the span of ``N_inv`` onto itself for any
    ``v``: the prior before and after describes the same Gaussian in the additive error.
    """
    return levers(cols_new, v, centre_new) - levers(cols_old, v, centre_old)


def chart_difference(
    cols: Columns, v: np.ndarray, v_e: np.ndarray, centre: np.ndarray
) -> np.ndarray:
    """``eps`` with ``v = v_e (+) eps`` (section 10's chart; inverse of :func:`chart_retract`).

    Poses: ``dtheta = wrap(phi - phi_e)``, ``rho = p - c - C(dtheta) (p_e - c)``; landmarks:
    ``dtheta_a = wrap(phi_a - phi_a_e)``, ``delta = p_L - c - C(dtheta_a) (p_L_e - c)``.
    """
    c = np.asarray(centre, dtype=float)
    eps = np.asarray(v, dtype=float) - v_e
    if cols.pose.size:
        dth = wrap_angle(eps[cols.pose + 2])
        eps[cols.pose + 2] = dth
        pos = cols.pose[:, None] + np.arange(2)
        eps[pos] = v[pos] - c - np.einsum("nij,nj->ni", rotation(dth), v_e[pos] - c)
    if cols.point.size and cols.anchor >= 0:
        dth_a = float(wrap_angle(v[cols.anchor] - v_e[cols.anchor]))
        pos = cols.point[:, None] + np.arange(2)
        eps[pos] = v[pos] - c - (v_e[pos] - c) @ rotation(dth_a).T
    return eps


def chart_retract(cols: Columns, v: np.ndarray, eps: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """The flat estimate ``v (+) eps``: ``phi + dtheta`` (wrapped), ``c + C(dtheta) (p - c) + rho``.

    Landmarks turn with the anchor's ``dtheta``. A rigid motion ``eps = N_inv w`` moves the
    whole configuration rigidly.
    """
    c = np.asarray(centre, dtype=float)
    out = np.asarray(v, dtype=float) + eps
    if cols.pose.size:
        dth = eps[cols.pose + 2]
        out[cols.pose + 2] = wrap_angle(v[cols.pose + 2] + dth)
        pos = cols.pose[:, None] + np.arange(2)
        out[pos] = c + np.einsum("nij,nj->ni", rotation(dth), v[pos] - c) + eps[pos]
    if cols.point.size and cols.anchor >= 0:
        pos = cols.point[:, None] + np.arange(2)
        out[pos] = c + (v[pos] - c) @ rotation(eps[cols.anchor]).T + eps[pos]
    return out


def rigid_nullspace(cols: Columns) -> np.ndarray:
    """``N_inv`` ``(n, 3)``: translation x, y and rotation about ``c``, constant in ``eps``.

    Translation ``e_j``: ``(e_j, 0)`` on every pose, ``e_j`` on every landmark; rotation:
    ``(0, 0, 1)`` on every pose, ``0`` on every landmark (section 10).
    """
    N = np.zeros((cols.size, 3))
    for j in range(2):
        N[cols.pose + j, j] = 1.0
        N[cols.point + j, j] = 1.0
    N[cols.pose + 2, 2] = 1.0
    return N


def transform_system(H: np.ndarray, g: np.ndarray, M: Levers) -> tuple[np.ndarray, np.ndarray]:
    """``(M^T H M, M^T g)``: a system moved to the variables ``eps`` of ``dx = M eps``.

    ``M = I + E``: ``H + E^T H + H E + E^T H E`` with ``E`` non-zero in the heading columns only.
    """
    h, E_h = M.heading, M.E_h
    out = kernels.transform_hessian(np.ascontiguousarray(H, dtype=float), h, E_h)
    g_out = np.array(g, dtype=float)
    g_out[h] += E_h.T @ g
    return out, g_out


def layout_flat(layout: StateLayout, x: np.ndarray) -> np.ndarray:
    """The ``(n, 3)`` stacked states of ``layout`` as one tangent-sized vector."""
    return kernels.flat_states(x, *layout.pose_point_columns, layout.size)


def _unflat(layout: StateLayout, v: np.ndarray, like: np.ndarray) -> np.ndarray:
    return kernels.stacked_states(v, like, *layout.pose_point_columns)


def prior_minimizer(information: np.ndarray, gradient: np.ndarray, cols: Columns) -> np.ndarray:
    """``mu = -A^-1 b``, the minimizer of ``b^T eps + 0.5 eps^T A eps`` (minimum norm).

    A least-squares solve by rank-revealing QR (LAPACK ``gelsy``): a prior holding landmarks
    seen from one direction only is singular or nearly so, and a Cholesky solve there moved
    the headings of ``mu`` enough (1e-6 m in the window) that keeping map landmarks no longer
    left the window's estimates alone (``tests/test_map.py``). A prior without its anchoring
    terms (``A N_inv = 0``: the anchor-free prior of the diagnostics, whose ``b`` is orthogonal
    to ``N_inv``) takes the minimizer without a rigid-motion part, ``(A + s N N^T) mu = -b``.
    """
    if not gradient.size:
        return np.zeros(0)
    N = rigid_nullspace(cols)
    scale = max(float(np.abs(information).max()), 1e-300)
    A = information
    if np.abs(information @ N).max() <= 1e-9 * scale:
        A = information + (scale / 3.0) * (N @ N.T)
    return -scipy.linalg.lstsq(A, gradient, lapack_driver="gelsy", check_finite=False)[0]


def about_mean(cols: Columns, eps: np.ndarray, mean_headings: np.ndarray) -> np.ndarray:
    """``eps`` with its positions turned by ``C(-(dtheta - mean_headings))``.

    ``u = dtheta - mean_headings`` (a pose's own, the anchor's for a landmark): ``eps~ =
    (dtheta, C(-u) rho, C(-u_a) delta)``. The prior (:class:`InvariantPrior`) takes
    ``mean_headings = 0``, the turn by the heading moved since its expansion point
    (:attr:`InvariantPrior.turn_headings`): ``Q(eps~)`` is then invariant to a rotation about
    ``c`` and equal to the stored quadratic up to ``dtheta rho``. With the headings of the
    prior's minimizer ``mu`` (:func:`prior_minimizer`; issue 19's first fix) a Gauss-Newton
    step on the prior alone lands on ``x_e (+) mu`` exactly, but every residual is turned by the
    heading tension ``mu_theta``; on Victoria Park with the map that made inv the least accurate
    window (``benchmarks/diagnose_inv_vp.py``).
    """
    out = np.array(eps, dtype=float)
    if not cols.pose.size:
        return out
    C = rotation(-wrap_angle(out[cols.pose + 2] - mean_headings))  # (P, 2, 2)
    pos = cols.pose[:, None] + np.arange(2)
    out[pos] = np.einsum("nij,nj->ni", C, out[pos])
    if cols.point.size and cols.anchor >= 0:
        a = int(np.flatnonzero(cols.pose + 2 == cols.anchor)[0])
        pts = cols.point[:, None] + np.arange(2)
        out[pts] = out[pts] @ C[a].T
    return out


# ----------------------------------------------------------------------------- the prior


@dataclass(frozen=True)
class InvariantPrior(MarginalPrior):
    """A marginal prior ``c + b^T eps + 0.5 eps^T A eps`` in the invariant coordinates.

    ``eps`` is :func:`chart_difference` of the estimate from the expansion point in the
    prior's frame (``anchor``, ``centre``). In the solver's increments (the same frame) its
    Hessian is ``A`` as stored and its gradient ``b + A eps``: the chart's exact Jacobian
    ``D = [[I2, J rho], [0, 1]]`` per pose is taken as identity (design page section 10: with
    ``D^T A D`` the nullity drops back to 2). :meth:`linearize` converts to GTSAM's local
    increments (``local=True``) or the global additive error (``local=False``) exactly at the
    estimate, for export and for comparing with the other policies' priors.
    """

    anchor: int | None = None
    centre: tuple[float, float] = (0.0, 0.0)
    departed: tuple[float, float, float] = (0.0, 0.0, 0.0)

    @property
    def frame(self) -> InvariantFrame:
        """The prior's coordinates."""
        return InvariantFrame(self.anchor, self.centre, self.departed)

    @functools.cached_property
    def columns(self) -> Columns:
        """:class:`Columns` of the prior's states (its anchor must be one of them)."""
        return columns_of(self.keys, self.kinds, self.anchor if self.keys else None)

    @functools.cached_property
    def turn_headings(self) -> np.ndarray:
        """The headings the residual's turn is measured from: ``0``, the expansion point's.

        With ``u = dtheta`` (:func:`about_mean` about zero) the positions of the residual are
        turned by the heading moved since the expansion point, ``eps^ = (dtheta, C(-dtheta)
        rho, C(-dtheta_a) delta)``: invariant to a rotation about ``c`` (as ``Q(eps~)`` about
        the minimizer, which it replaces) and equal to the plain ``eps`` up to ``dtheta rho``.
        About the minimizer (``u = dtheta - mu_theta``) the turn was the prior's heading
        tension ``mu_theta`` times ``rho``: on Victoria Park ``mu_theta`` reached 0.1 rad for
        tens of steps of a loop closure and the map landmarks' gradients were turned by it at
        every fold (issue 19, ``benchmarks/results/README.md``, "inv on Victoria Park").
        """
        return np.zeros(len(self.columns.pose) if self.keys else 0)

    def _delta_flat(self, x: np.ndarray) -> np.ndarray:
        """``eps^``: the chart difference from the expansion point, turned by its own heading.

        :func:`chart_difference` turned by :func:`about_mean` about :attr:`turn_headings`; the
        prior is ``Q(eps^)``.
        """
        cols = self.columns
        return kernels.prior_difference(
            x,
            self._flat[0],
            cols.pose,
            cols.point,
            cols.anchor,
            np.array(self.centre),
            self.turn_headings,
        )

    def _linearize_flat(
        self, x: np.ndarray, *, local: bool
    ) -> tuple[np.ndarray, np.ndarray, float]:
        eps = self._delta_flat(x)
        grad = self.gradient + self.information @ eps
        cost = self._cost(eps)
        # eps = K^-1 v (local) or M^-1 dx (additive): A' = K^-T A K^-1, g' = K^-T g
        if local:
            K_inv = np.linalg.inv(local_D_invariant(self.columns, x, np.array(self.centre)))
        else:
            K_inv = additive_D_invariant(self.columns, x, np.array(self.centre), inverse=True)
        A = K_inv.T @ self.information @ K_inv
        return 0.5 * (A + A.T), K_inv.T @ grad, cost

    def add_invariant_to(
        self, H: np.ndarray, g: np.ndarray, layout: StateLayout, x_hat: np.ndarray
    ) -> float:
        """Add ``A`` and ``b + A eps`` (the solver's increments) into ``layout``'s system."""
        if not self.keys:
            return self.constant
        cols, x = self._in_layout(layout, x_hat)
        eps = self._delta_flat(x)
        return kernels.add_prior_terms(
            H, g, cols, self.constant, self.gradient, self.information, eps
        )

    def global_D_local(self, estimate: Mapping[int, np.ndarray]) -> np.ndarray:
        """The prior's increment per solver increment: the identity (see the class)."""
        return np.eye(self.columns.size)

    def retract_points(
        self, keys: Sequence[int], dx: np.ndarray, estimate: Mapping[int, np.ndarray]
    ) -> np.ndarray:
        """Landmarks ``p = c + C(dtheta_a) (p_e - c) + delta`` from ``dx = eps^`` (stacked).

        ``dx`` is the prior's ``eps^`` (:meth:`_delta_flat`): ``delta = C(u_a) dx`` with
        ``u_a = dtheta_a`` less the anchor's :attr:`turn_headings` (:func:`about_mean`).
        """
        c = np.array(self.centre)
        p_e = np.concatenate([np.asarray(self.expansion_point[k], dtype=float) for k in keys])
        if self.anchor is None or not len(keys):
            return p_e + dx
        a = self.anchor
        dth = float(wrap_angle(estimate[a][2] - self.expansion_point[a][2]))
        i = int(np.flatnonzero(self.columns.pose + 2 == self.columns.anchor)[0])
        u = float(wrap_angle(dth - self.turn_headings[i]))
        turned = (p_e.reshape(-1, 2) - c) @ rotation(dth).T + c
        delta = np.asarray(dx, dtype=float).reshape(-1, 2) @ rotation(u).T
        return (turned + delta).reshape(-1)

    def map_lever(
        self, wp_keys: Sequence[int], keys: Sequence[int], estimate: Mapping[int, np.ndarray]
    ) -> np.ndarray:
        """``(2m, n_w)``: ``J (p_L - c)`` of map landmarks ``keys`` at the anchor's heading.

        ``wp_keys`` are the window states of the eliminated prior (the anchor among them):
        a map landmark's additive error is ``delta + J (p_L - c) dtheta_a``.
        """
        kinds = [StateKind.POSE if len(estimate[k]) == 3 else StateKind.POINT for k in wp_keys]
        cols = columns_of(wp_keys, kinds, self.anchor)
        out = np.zeros((2 * len(keys), cols.size))
        if cols.anchor >= 0:
            c = np.array(self.centre)
            for i, k in enumerate(keys):
                p = np.asarray(estimate[k], dtype=float)
                out[2 * i, cols.anchor] = -(p[1] - c[1])
                out[2 * i + 1, cols.anchor] = p[0] - c[0]
        return out


# ----------------------------------------------------------------------------- the solver


class InvariantChart:
    """The solver's increments ``eps`` on a layout, in one frame (constant over a solve)."""

    def __init__(self, layout: StateLayout, frame: InvariantFrame) -> None:
        self.layout = layout
        self.frame = frame
        self.centre = np.array(frame.centre, dtype=float)
        self.cols = columns_in(layout, frame.anchor)
        self._at: tuple[np.ndarray, np.ndarray, Levers] | None = None

    def at(self, x_hat: np.ndarray) -> tuple[np.ndarray, Levers]:
        """The flat estimate and ``M`` at ``x_hat``.

        Kept for the last ``x_hat`` asked: an iteration's system, step limit and retraction
        share them.
        """
        if self._at is None or self._at[0] is not x_hat:
            v = layout_flat(self.layout, x_hat)
            self._at = (x_hat, v, levers(self.cols, v, self.centre))
        return self._at[1], self._at[2]

    def system(
        self,
        st: WindowState,
        groups: Sequence[FactorGroup],
        x_hat: np.ndarray,
        *,
        anchor: bool = True,
    ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
        """Window ``H``, ``g`` in ``eps``, error, and the Jacobian points (``x_hat``).

        Factors at the current estimate in the additive error, moved by ``M(x_hat)``
        (:func:`transform_system`); the prior (``anchor=False``: its anchor-free copy) added as
        stored (:meth:`InvariantPrior.add_invariant_to`).
        """
        groups = INVARIANT.at_absolute_points(groups, x_hat, st.solve_prior(), self.layout)
        H, g, error = accumulate(groups, self.layout, x_hat, x_hat, local=False)
        H, g = transform_system(H, g, self.at(x_hat)[1])
        prior = st.solve_prior(anchor=anchor)
        if prior is not None:
            error += _as_invariant(prior, self.frame).add_invariant_to(H, g, self.layout, x_hat)
        return H, g, error, x_hat

    def retract(self, x_hat: np.ndarray, eps: np.ndarray) -> np.ndarray:
        """``x_hat (+) eps`` (:func:`chart_retract`)."""
        cols = self.cols
        v = kernels.chart_retract(
            self.at(x_hat)[0], eps, cols.pose, cols.point, cols.anchor, self.centre
        )
        return _unflat(self.layout, v, x_hat)

    def limit_step(self, x_hat: np.ndarray, eps: np.ndarray, max_step: float) -> np.ndarray:
        """``eps`` whose additive change ``M eps`` is limited per state (section 10).

        A heading step moves every position by ``|p - c| dtheta``: the limit of
        :func:`~swf_gtsam.window.solver.limit_step_per_state` acts on ``dx = M eps`` and the
        limited ``dx`` is taken back by ``M^-1``.
        """
        M = self.at(x_hat)[1]
        limited, which = limit_step_per_state(self.layout.offsets, M.apply(eps), max_step)
        if not which.any():
            return eps
        return (-M).apply(limited)

    def local_rows(self, x_hat: np.ndarray, keys: Sequence[int]) -> np.ndarray:
        """Rows of ``K`` (:func:`local_D_invariant`) of the states ``keys``, dense."""
        rows = self.layout.column_indices(keys)
        v = layout_flat(self.layout, x_hat)
        M = levers(self.cols, v, self.centre)
        K = np.zeros((rows.size, self.layout.size))
        K[np.arange(rows.size), rows] = 1.0
        K[:, M.heading] += M.E_h[rows]
        # rotate the position rows of poses into GTSAM's local frame
        at = {int(r): i for i, r in enumerate(rows.tolist())}
        C = rotation(v[self.cols.pose + 2])
        for p, o in enumerate(self.cols.pose.tolist()):
            if o in at:
                i = at[o]
                K[i : i + 2] = C[p].T @ K[i : i + 2]
        return K

    def local_step(self, x_hat: np.ndarray, eps: np.ndarray) -> np.ndarray:
        """``K eps``: a step as GTSAM's local increments (for ``getDelta``)."""
        v = layout_flat(self.layout, x_hat)
        return _local_rotation(self.cols, v, levers(self.cols, v, self.centre).apply(eps))


def _require_invariant(prior: MarginalPrior) -> InvariantPrior:
    """``prior``, checked to be an :class:`InvariantPrior`."""
    if not isinstance(prior, InvariantPrior):
        raise ConfigurationError(
            "inv: the marginal prior is not in the invariant coordinates (a state from another "
            "policy cannot be continued with linearization='inv')"
        )
    return prior


def _as_invariant(prior: MarginalPrior, frame: InvariantFrame) -> InvariantPrior:
    """``prior``, checked to be an :class:`InvariantPrior` in ``frame``."""
    prior = _require_invariant(prior)
    if prior.keys and prior.frame != frame:
        raise ConfigurationError(f"inv: prior frame {prior.frame} differs from {frame}")
    return prior


def _window_frame(st: WindowState, layout: StateLayout) -> InvariantFrame:
    """The prior's frame, or (no prior yet) the oldest pose and its position."""
    if st.prior is not None and st.prior.keys:
        return _require_invariant(st.prior).frame
    poses = [k for k, kind in zip(layout.keys, layout.kinds, strict=True) if kind is StateKind.POSE]
    if not poses:
        return InvariantFrame(None, (0.0, 0.0))
    p = st.estimate[poses[0]]
    return InvariantFrame(poses[0], (float(p[0]), float(p[1])))


# ----------------------------------------------------------------------------- marginalization


def fold_frame(st: WindowState, x_m: Sequence[int]) -> InvariantFrame:
    """The new prior's frame: anchor the oldest pose that stays, centre at a centroid.

    ``x_m``: the states that leave the window, landmarks that go to the map included.

    Re-anchoring at every marginalization that drops the anchor. The centre ``c`` is the
    centroid of the positions of the window's states that stay (poses and active landmarks;
    not the held-out ones) and of every landmark that has left the window, at the position it
    had when it left (a running sum carried by the prior, ``InvariantFrame.departed``):
    ``c = argmin sum_i |p_i - c|^2``. The levers ``|p_i - c|`` set the chart's curvature (a
    heading turn ``u`` of the window against a fixed state costs ``~u^2 |p_i - c| / 2`` of
    position that the quadratic prior does not see; design page section 10 moved the centre
    to the anchor for the poses' levers), and the departed landmarks are what a loop closure
    turns the window against (issue 19, ``benchmarks/results/README.md``). Their positions are
    taken when they leave, whether they go to the map or are dropped, so keeping the map
    changes no estimate of the others (design page section 9). Any constant centre keeps
    ``N_inv``.
    """
    leaving = set(x_m)
    staying = [k for k in st.poses_oldest_first() if k not in leaving]
    old = st.prior
    sx, sy, n = old.departed if isinstance(old, InvariantPrior) else (0.0, 0.0, 0.0)
    for k in x_m:
        if st.kinds[k].is_landmark:
            p = np.asarray(st.estimate[k], dtype=float)
            sx, sy, n = sx + float(p[0]), sy + float(p[1]), n + 1.0
    departed = (sx, sy, n)
    if not staying:
        return InvariantFrame(None, (0.0, 0.0), departed)
    out = leaving | st.held_out | st.map_keys
    keys = [k for k in st.kinds if k not in out]
    total = np.sum([np.asarray(st.estimate[k], dtype=float)[:2] for k in keys], axis=0)
    c = (total + np.array([sx, sy])) / (len(keys) + n)
    return InvariantFrame(staying[0], (float(c[0]), float(c[1])), departed)


def with_anchor(
    keys: tuple[tuple[int, ...], tuple[int, ...]], frame: InvariantFrame
) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """Fold keys whose kept states include the anchor (a landmark's error refers to it)."""
    x_m, x_r = keys
    if frame.anchor is None or frame.anchor in x_r or not x_r:
        return keys
    return x_m, (*x_r, frame.anchor)


def fold_system(
    H: np.ndarray,
    g: np.ndarray,
    old: MarginalPrior | None,
    layout: StateLayout,
    x_hat: np.ndarray,
    frame: InvariantFrame,
) -> tuple[np.ndarray, np.ndarray, float]:
    """The fold's system in the new frame, old prior included; and the old prior's cost.

    ``H``, ``g``: the dropped factors in the additive error at ``x_hat``, moved by
    ``M_new(x_hat)``. The old prior (its own frame, Hessian as stored) is moved by the
    re-anchoring map ``L`` (:func:`reanchor_map`): ``L^T A L``, ``L^T g``. Its Schur complement
    is then the prior of the dropped terms in the new anchor's coordinates.
    """
    v = layout_flat(layout, x_hat)
    cols_new = columns_in(layout, frame.anchor)
    centre_new = np.array(frame.centre)
    H, g = transform_system(H, g, levers(cols_new, v, centre_new))
    if old is None or not old.keys:
        return H, g, 0.0 if old is None else old.constant
    prior = _require_invariant(old)
    H_old, g_old = np.zeros_like(H), np.zeros_like(g)
    cost = prior.add_invariant_to(H_old, g_old, layout, x_hat)
    cols_old = columns_in(layout, prior.anchor)
    L = reanchor_map(cols_old, np.array(prior.centre), cols_new, centre_new, v)
    H_L, g_L = transform_system(H_old, g_old, L)
    return H + H_L, g + g_L, cost


# ----------------------------------------------------------------------------- the policy


class InvariantPolicy(StandardPolicy):
    """``inv``: every Jacobian at the current estimate, in the invariant coordinates.

    The solver steps in ``eps`` (:class:`InvariantChart`), the prior is an
    :class:`InvariantPrior`, every fold re-anchors (:func:`fold_frame`, :func:`fold_system`).
    """

    name = Linearization.INV
    #: The coordinates are written for Pose2 / Point2 (honoured where the base class reads it).
    planar_only = True
    #: absolute generic factors at PL's points (:meth:`LinearizationPolicy.at_absolute_points`)
    relative_only = True

    def __init__(self) -> None:
        self._last: InvariantChart | None = None

    def window_chart(self, st: WindowState, layout: StateLayout) -> InvariantChart:
        """The solver's increments on ``layout`` in the prior's frame (the last one kept)."""
        frame = _window_frame(st, layout)
        last = self._last
        if last is None or last.layout is not layout or last.frame != frame:
            last = self._last = InvariantChart(layout, frame)
        return last

    def fold_frame(self, st: WindowState, x_m: Sequence[int]) -> InvariantFrame:
        """:func:`fold_frame`."""
        return fold_frame(st, x_m)


#: The registered ``inv`` policy.
INVARIANT = InvariantPolicy()
register_policy(INVARIANT)
