"""The full prior held as the window's prior and the map's conditional (design page section 9).

The marginal prior over the window states ``w`` and the map landmarks ``d`` (global additive
error state, ``dx = x - x_lin``) is, exactly,

    f(dx_w, dx_d) = f_w(dx_w) + 0.5 r^T P^-1 r,      r = dx_d + h + G dx_w,

with ``f_w`` the window's prior (the map block eliminated: what the window is solved with),
``[G, h] = A_dd^-1 [A_dw, b_d]`` the gain and ``P = A_dd^-1`` the map landmarks' covariance
given the window states. :class:`MappedPrior` keeps ``f_w``, ``[G, h]`` and ``P`` across steps
instead of the full ``A``: the window's fold, a landmark joining the map, a map landmark leaving
for good and a re-activated one change them by terms of the size of the change (the map's
second option of section 9), so a step costs ``O(D n)`` for the gain and ``O(D^2 k)`` for
``P`` (``n``: columns of the window prior, ``k``: columns that leave), not the ``O(D^3)`` of
eliminating the map block and the ``O(D^2 n)`` of carrying it through the fold:

- **fold** (:func:`fold_map`; states ``x_m`` leave, no active factor touches the map): the
  map block and ``x_m`` can be eliminated in either order, so ``f_w' = Schur_{x_m}(f_w + dropped
  factors)``; with ``dx_m = -(s + S dx_r)`` that Schur complement's conditional of ``x_m`` and
  ``Sigma_m = A_mm^-1``: ``h' = h - G_m s``, ``G' = G_r - G_m S``, ``P' = P + G_m Sigma_m G_m^T``;
- **joining the map** (landmarks ``n`` of ``f_w'``): eliminated from ``f_w'`` (``dx_n = -(k + K
  dx_rest)``, ``Sigma_n = A_nn^-1``): their rows are ``[K, k]``, ``P_nn = Sigma_n``, ``P_dn =
  -G_n Sigma_n``; the others' ``h -= G_n k``, ``G -= G_n K``, ``P += G_n Sigma_n G_n^T``;
- **leaving for good** (the map's budget): rows and columns deleted (marginalizing a Gaussian
  in covariance form); the window's prior does not change;
- **re-activation** (:meth:`MappedPrior.eliminated`, landmarks ``r`` seen again): ``f_w`` gains
  ``0.5 r_r^T P_rr^-1 r_r``; the others, conditioned on ``r``: ``K = P_dr P_rr^-1``,
  ``[G, h] -= K [G_r, h_r]``, columns ``-K`` on ``r``, ``P -= K P_rd``.

In exact arithmetic every result is that of the full prior's elimination (``map.eliminate_map``
every step, :data:`FACTORED_MAP` off); in floating point the sums run in another order.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from swf_gtsam.derived import derived
from swf_gtsam.factors.base import StateKind
from swf_gtsam.window.dense import cholesky_solve
from swf_gtsam.window.fold_kernels import gain_update, map_columns, symmetrized
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.marginal_prior import (
    MarginalPrior,
    schur_complement_leading,
    schur_complement_with_covariance,
    schur_complement_with_gain,
)
from swf_gtsam.window.prior_kernels import all_finite

__all__ = ["FACTORED_MAP", "MapCovariance", "WindowPrior", "MappedPrior", "fold_map"]

#: Whether folds carry the map as a conditional (:func:`fold_map`). Off: the full prior, map
#: block included, is folded and its map block eliminated every step (the reference the
#: equivalence tests compare against).
FACTORED_MAP = True


@dataclass(frozen=True)
class MapCovariance:
    """The map's covariance given the window, ``P = P_0 + sum_i U_i C_i U_i^T``, formed when read.

    Every fold adds a term of rank ``n_m`` and every landmark joining the map one of rank 2
    (module docstring); they are kept as terms (``O(D k)`` a step) and summed (``O(D^2 r)``,
    one product) only when their ranks ``r`` add up to more than :data:`_MAX_PENDING` times
    ``P``'s size (memory bounded; amortized ``O(D^2 k)`` flops per step of rank ``k``, in one
    BLAS product every ``~D / k`` steps) or when the whole ``P`` is read (the full prior); a
    re-activation reads its columns and a covariance its diagonal blocks from the terms. Rows
    are only appended between sums: ``P_0`` and every ``U_i`` are zero below their rows.

    Attributes:
        base: ``P_0``, ``(n_0, n_0)``.
        terms: ``(U_i, C_i)``, ``U_i`` ``(n_i, r_i)`` with ``n_0 <= n_1 <= ... <= size``.
        size: rows of ``P``.
        finite: whether every entry of the base and the terms is finite.
        rank: the terms' ranks added up.
    """

    base: np.ndarray
    terms: tuple[tuple[np.ndarray, np.ndarray], ...]
    size: int
    finite: bool
    rank: int = 0

    @classmethod
    def of(cls, P: np.ndarray) -> MapCovariance:
        """``P`` itself (no terms)."""
        return cls(P, (), P.shape[0], bool(np.isfinite(P).all()))

    def plus(self, U: np.ndarray, C: np.ndarray, *, finite: bool | None = None) -> MapCovariance:
        """``P + U C U^T`` (``U`` has at least ``size`` rows; new rows are zero in ``P``).

        ``finite``: whether ``U`` and ``C`` are finite, if the caller knows (else checked).
        """
        if finite is None:
            finite = bool(np.isfinite(U).all() and np.isfinite(C).all())
        finite = self.finite and finite
        rank = self.rank + C.shape[0]
        out = MapCovariance(self.base, (*self.terms, (U, C)), U.shape[0], finite, rank)
        if rank > _MAX_PENDING * max(out.size, 32):
            return MapCovariance.of(out.matrix)
        return out

    @derived
    def matrix(self) -> np.ndarray:
        """``P``, ``(size, size)``."""
        n, n_0 = self.size, self.base.shape[0]
        if not self.terms:
            return self.base
        P = np.zeros((n, n))
        P[:n_0, :n_0] = self.base
        U_all, UC_all = np.zeros((n, self.rank)), np.zeros((n, self.rank))
        at = 0
        for U, C in self.terms:
            cols = slice(at, at + C.shape[0])
            U_all[: U.shape[0], cols] = U
            UC_all[: U.shape[0], cols] = U @ C
            at += C.shape[0]
        P += UC_all @ U_all.T
        return _symmetric(P)

    def rows(self, keep: np.ndarray) -> MapCovariance:
        """``P[keep][:, keep]`` (``keep`` ascending): rows and columns deleted."""
        if not self.terms:
            return MapCovariance.of(self.base[np.ix_(keep, keep)])
        n_0 = self.base.shape[0]
        terms = tuple((U[keep[keep < U.shape[0]]], C) for U, C in self.terms)
        base = self.base[np.ix_(keep[keep < n_0], keep[keep < n_0])]
        return MapCovariance(base, terms, keep.size, self.finite, self.rank)

    def _at(self, U: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """Rows ``rows`` of ``U`` zero-padded to ``size`` rows."""
        out = np.zeros((rows.size, U.shape[1]))
        here = rows < U.shape[0]
        out[here] = U[rows[here]]
        return out

    def columns(self, cols: np.ndarray) -> np.ndarray:
        """``P[:, cols]`` without summing the terms (``O(size * rank)``)."""
        out = np.zeros((self.size, cols.size))
        n_0 = self.base.shape[0]
        here = cols < n_0
        out[:n_0, here] = self.base[:, cols[here]]
        for U, C in self.terms:
            out[: U.shape[0]] += U @ (C @ self._at(U, cols).T)
        return out

    def diagonal_blocks(self, at: Sequence[int]) -> np.ndarray:
        """``(m, 2, 2)``: the diagonal blocks of the landmarks at positions ``at``."""
        rows = _pairs(at)
        m = len(at)
        out = np.zeros((m, 2, 2))
        n_0 = self.base.shape[0]
        base_rows = rows[rows < n_0].reshape(-1, 2)
        inside = np.flatnonzero((rows < n_0).reshape(-1, 2).all(axis=1))
        out[inside] = self.base[base_rows[:, :, None], base_rows[:, None, :]]
        for U, C in self.terms:
            V = self._at(U, rows).reshape(m, 2, -1)
            out += np.einsum("lir,rs,ljs->lij", V, C, V)
        return out


#: Pending ranks of a :class:`MapCovariance` beyond which its terms are summed (times its size).
_MAX_PENDING = 1


@dataclass(frozen=True)
class WindowPrior:
    """The full prior with its map block eliminated (:func:`~swf_gtsam.window.map.eliminate_map`).

    Attributes:
        source: the full prior (window states and map landmarks).
        map_keys: the eliminated map landmarks, in the order of their columns in the gain.
        prior: the window's prior, over ``source``'s other states.
        map_point: ``(2D,)`` the map landmarks' expansion point, stacked.
        gain: ``(2D, n_w + 1)``: ``A_dd^-1 [A_dw, b_d]``.
        map_information: ``(2D, 2D)``: ``A_dd`` (None when only its inverse is held).
        requested: the map landmarks asked to eliminate (those not in ``source`` ignored).
        covariance_held: ``A_dd^-1``, the map landmarks' covariance given the window states
            (None: computed from ``map_information`` when asked, :attr:`covariance`).
    """

    source: MarginalPrior
    map_keys: tuple[int, ...]
    prior: MarginalPrior
    map_point: np.ndarray
    gain: np.ndarray
    map_information: np.ndarray | None
    requested: frozenset[int]
    covariance_held: MapCovariance | None = None

    @derived
    def covariance(self) -> MapCovariance:
        """``A_dd^-1``, the map's covariance given the window prior's states."""
        if self.covariance_held is not None:
            return self.covariance_held
        assert self.map_information is not None
        n = self.map_information.shape[0]
        if n == 0:
            return MapCovariance.of(np.zeros((0, 0)))
        return MapCovariance.of(cholesky_solve(self.map_information, np.eye(n)))

    @property
    def map_covariance(self) -> np.ndarray:
        """``(2D, 2D)``: ``A_dd^-1`` as a matrix."""
        return self.covariance.matrix

    @derived
    def map_estimates(self) -> Mapping[int, np.ndarray]:
        """The map landmarks' prior estimates ``x_breve`` (read only), in ``map_keys`` order.

        The source's own map estimates when it is a :class:`MappedPrior` whose map landmarks
        are exactly these, in this order (every map landmark eliminated: the usual step); else
        read off the source's map, without forming every state's, when it holds them all.
        """
        source = self.source
        if isinstance(source, MappedPrior):
            held = source.map_estimates
            if source.map_keys == self.map_keys and (
                source.estimates_in_order or tuple(held) == self.map_keys
            ):
                return held
            if all(k in held for k in self.map_keys):
                return {k: held[k] for k in self.map_keys}
        return {k: source.prior_estimates[k] for k in self.map_keys}


def _pairs(at: Sequence[int]) -> np.ndarray:
    """The two rows of each map landmark at positions ``at``."""
    a = np.asarray(at, dtype=np.int64)
    return (2 * a[:, None] + np.arange(2)).ravel()


def _symmetric(M: np.ndarray) -> np.ndarray:
    return 0.5 * (M + M.T)


class MappedPrior(MarginalPrior):
    """A marginal prior over window states and map landmarks, held as ``f_w``, ``[G, h]``, ``P``.

    A :class:`MarginalPrior` whose fields (``keys``: the window prior's then the map's,
    ``information``, ``gradient``, ``constant``, ...) are those of the full prior; the dense
    ones are formed only when read (checkpoint, export, the runaway guard), the window's solve
    and fold never read them (:meth:`eliminated`, :func:`fold_map`).
    """

    def __init__(
        self,
        window: MarginalPrior,
        map_keys: tuple[int, ...],
        map_point: np.ndarray,
        gain: np.ndarray,
        covariance: MapCovariance,
        map_estimates: Mapping[int, np.ndarray],
        *,
        estimates_in_order: bool = False,
    ) -> None:
        for name, value in (
            ("window", window),
            ("map_keys", map_keys),
            ("map_point", map_point),
            ("gain", gain),
            ("covariance", covariance),
            ("map_estimates", map_estimates),
            ("estimates_in_order", estimates_in_order),
        ):
            object.__setattr__(self, name, value)

    window: MarginalPrior
    map_keys: tuple[int, ...]
    map_point: np.ndarray
    gain: np.ndarray
    covariance: MapCovariance
    map_estimates: Mapping[int, np.ndarray]
    #: Whether ``map_estimates``' keys are ``map_keys`` in that order (known to the maker;
    #: False: not known, compared where it matters).
    estimates_in_order: bool = False

    # the full prior's fields, derived (frozen: computed once)
    @property  # type: ignore[override]
    def keys(self) -> tuple[int, ...]:  # type: ignore[override]
        """The window prior's states, then the map landmarks."""
        return self.window.keys + self.map_keys

    @property  # type: ignore[override]
    def kinds(self) -> tuple[StateKind, ...]:  # type: ignore[override]
        """Their kinds (map landmarks: points)."""
        return self.window.kinds + (StateKind.POINT,) * len(self.map_keys)

    @derived
    def planar(self) -> bool:
        """The window prior's (map landmarks are planar points)."""
        return self.window.planar

    @derived  # type: ignore[override]
    def expansion_point(self) -> dict[int, np.ndarray]:  # type: ignore[override]
        """``x_lin`` of every state."""
        out = dict(self.window.expansion_point)
        out.update({k: self.map_point[2 * i : 2 * i + 2] for i, k in enumerate(self.map_keys)})
        return out

    @derived  # type: ignore[override]
    def prior_estimates(self) -> dict[int, np.ndarray]:  # type: ignore[override]
        """``x_breve`` of every state."""
        out = dict(self.window.prior_estimates)
        out.update(self.map_estimates)
        return out

    @property  # type: ignore[override]
    def information(self) -> np.ndarray:  # type: ignore[override]
        """The full ``A`` (formed when read)."""
        return self._full[0]

    @property  # type: ignore[override]
    def gradient(self) -> np.ndarray:  # type: ignore[override]
        """The full ``b`` (formed when read)."""
        return self._full[1]

    @property  # type: ignore[override]
    def constant(self) -> float:  # type: ignore[override]
        """The full prior's constant."""
        return self._full[2]

    @derived
    def _full(self) -> tuple[np.ndarray, np.ndarray, float]:
        """The full prior's ``(A, b, c)`` from the window's prior and the map's conditional.

        ``A_dd = P^-1``, ``A_dw = A_dd G``, ``A_ww = A_w + G^T A_dd G``, ``b_d = A_dd h``,
        ``b_w = b_w' + G^T b_d``, ``c = c_w + 0.5 h^T b_d`` (the module docstring's ``f``).
        """
        G, h = self.gain[:, :-1], self.gain[:, -1]
        P = self.covariance.matrix
        A_dd = _symmetric(cholesky_solve(P, np.eye(P.shape[0])))
        A_dw = A_dd @ G
        b_d = A_dd @ h
        A = np.block([[self.window.information + G.T @ A_dw, A_dw.T], [A_dw, A_dd]])
        b = np.concatenate([self.window.gradient + G.T @ b_d, b_d])
        return _symmetric(A), b, self.window.constant + 0.5 * float(h @ b_d)

    def is_finite(self) -> bool:
        """Whether the window's prior, the gain and the map's covariance are finite."""
        return bool(self.window.is_finite() and all_finite(self.gain) and self.covariance.finite)

    def eliminated(self, requested: frozenset[int]) -> WindowPrior:
        """The prior with the map landmarks ``requested`` eliminated (the others re-activated).

        Re-activated map landmarks ``r`` (map landmarks not requested) join the window's prior:
        ``f_w + 0.5 (dx_r + h_r + G_r dx_w)^T P_rr^-1 (...)``, states after the window's; the
        others are conditioned on them (module docstring). Requested keys that are not map
        landmarks of this prior are ignored.
        """
        if requested.issuperset(self.map_keys):
            return WindowPrior(
                self,
                self.map_keys,
                self.window,
                self.map_point,
                self.gain,
                None,
                requested,
                self.covariance,
            )
        here = [i for i, k in enumerate(self.map_keys) if k in requested]
        out = [i for i, k in enumerate(self.map_keys) if k not in requested]
        d, r = _pairs(here), _pairs(out)
        gain = self.gain
        P_r = self.covariance.columns(r)
        P_dr = P_r[d]
        Q = _symmetric(cholesky_solve(_symmetric(P_r[r]), np.eye(r.size)))
        G_r, h_r = gain[r, :-1], gain[r, -1]
        QG = Q @ G_r
        Qh = Q @ h_r
        w = self.window
        back = tuple(self.map_keys[i] for i in out)
        A = np.block([[w.information + G_r.T @ QG, QG.T], [QG, Q]])
        reactivated = MarginalPrior(
            keys=w.keys + back,
            kinds=w.kinds + (StateKind.POINT,) * len(back),
            information=_symmetric(A),
            gradient=np.concatenate([w.gradient + G_r.T @ Qh, Qh]),
            expansion_point={**w.expansion_point, **{k: self.expansion_point[k] for k in back}},
            prior_estimates={**w.prior_estimates, **{k: self.map_estimates[k] for k in back}},
            constant=w.constant + 0.5 * float(h_r @ Qh),
        )
        K = P_dr @ Q
        gain_d = np.hstack([gain[d, :-1] - K @ G_r, -K, (gain[d, -1] - K @ h_r)[:, None]])
        return WindowPrior(
            self,
            tuple(self.map_keys[i] for i in here),
            reactivated,
            self.map_point[d],
            gain_d,
            None,
            requested,
            self.covariance.rows(d).plus(P_dr, -Q),
        )

    def retract_points(
        self, keys: Sequence[int], dx: np.ndarray, estimate: Mapping[int, np.ndarray]
    ) -> np.ndarray:
        """As :meth:`MarginalPrior.retract_points`; all map landmarks: ``map_point + dx``."""
        if tuple(keys) == self.map_keys:
            return self.map_point + dx
        return super().retract_points(keys, dx, estimate)


def fold_map(
    H: np.ndarray,
    g: np.ndarray,
    layout: StateLayout,
    n_leaving: int,
    old: WindowPrior | None,
    to_map: frozenset[int],
    evicted: frozenset[int],
    estimate: Mapping[int, np.ndarray],
    prior_estimates: Mapping[int, np.ndarray],
    constant: float,
    *,
    old_terms: tuple[np.ndarray, np.ndarray] | None = None,
    x_hat: np.ndarray | None = None,
) -> MarginalPrior:
    """The fold's new prior with the map carried as a conditional (module docstring).

    Args:
        H: the fold's Hessian over ``layout`` (its first ``n_leaving`` states leave), in the
            global error state at ``estimate``, the old window prior (``old.prior``; without a
            map the old prior) added.
        g: its gradient.
        layout: the fold's states, leaving ones first.
        n_leaving: how many states of ``layout`` leave.
        old: the old prior with its map eliminated (None: no map before this fold).
        to_map: landmarks that join the map now (those the fold does not keep are ignored).
        evicted: map landmarks that leave for good now.
        estimate: the current estimate (the new expansion point of the window's states).
        prior_estimates: ``x_breve`` of the kept states.
        constant: the fold's cost at ``estimate`` (factors and old prior).
        old_terms: ``old.prior.delta_in(layout, x_hat)`` if known (the old window prior's
            columns in ``layout`` and its difference at ``estimate``).
        x_hat: ``estimate`` stacked on ``layout`` (None: stacked here if needed).

    Returns:
        a :class:`MappedPrior`, or the window's prior if no map landmark is left.
    """
    n = layout.size
    x_r = layout.keys[n_leaving:]
    n_m = layout.start(n_leaving)
    carried = old is not None and bool(old.map_keys)
    kept_cols, left_cols = slice(n_m, n), slice(0, n_m)
    Sigma_m: np.ndarray | None = None  # A_mm^-1, for the map's covariance
    gain_kept: np.ndarray | None = None  # [G, h] when formed at once
    if carried and n_m:
        A_p, b_p, dc, sol, Sigma_m = schur_complement_leading(H, g, n_m, with_covariance=True)
    else:
        A_p, b_p, dc, sol = schur_complement_with_gain(H, g, kept_cols, left_cols)
    estimates: Mapping[int, np.ndarray]
    if carried:
        assert old is not None
        keys, gain, P = old.map_keys, old.gain, old.covariance
        point, estimates = old.map_point, old.map_estimates
        if not evicted.isdisjoint(keys):
            stay = [i for i, k in enumerate(keys) if k not in evicted]
            rows = _pairs(stay)
            keys = tuple(keys[i] for i in stay)
            gain, P, point = gain[rows], P.rows(rows), point[rows]
            estimates = {k: estimates[k] for k in keys}
        # h at the fold's point (dx_w = (x - x_hat) + (x_hat - x_lin)), G on the layout's columns
        if old_terms is None:
            stacked = layout.stack(estimate) if x_hat is None else x_hat
            old_terms = old.prior.delta_in(layout, stacked)
        cols, delta = old_terms
        G_delta = gain[:, :-1] @ delta
        # G_all[:, cols] = gain[:, :-1] into zeros, and whether its leaving columns are finite
        G_all, finite_m = map_columns(gain, np.asarray(cols, dtype=np.int64), n, n_m)
        G_m = G_all[:, :n_m]
        if n_m:
            assert Sigma_m is not None
            # [G - G_m S, (h + G delta) - G_m s]: the new gain formed at once
            gain_kept = gain_update(G_all, n_m, G_m @ sol[:, :-1], gain, G_delta, G_m @ sol[:, -1])
            C, finite_c = symmetrized(Sigma_m)
            P = P.plus(G_m, C, finite=finite_m and finite_c)
        else:
            G, h = G_all[:, n_m:], gain[:, -1] + G_delta
    else:
        keys, point, estimates = (), np.zeros(0), {}
        G, h = np.zeros((0, n - n_m)), np.zeros(0)
        P = MapCovariance.of(np.zeros((0, 0)))
    joining = [k for k in x_r if k in to_map] if to_map else []
    window_keys = x_r
    if joining and gain_kept is not None:
        G, h = gain_kept[:, :-1], gain_kept[:, -1]
        gain_kept = None
    if joining:
        offsets = dict(
            zip(x_r, itertools.accumulate(layout.dims[n_leaving:], initial=0), strict=False)
        )
        drop = np.array([offsets[k] + j for k in joining for j in range(2)], dtype=np.int64)
        stays = np.ones(n - n_m, dtype=bool)
        stays[drop] = False
        keep = np.flatnonzero(stays)  # np.setdiff1d(np.arange(n - n_m), drop)
        A_p, b_p, dc_n, sol_n, Sigma_n = joining_schur(A_p, b_p, keep, drop)
        dc += dc_n
        G_n, G = G[:, drop], G[:, keep]
        h = np.concatenate([h - G_n @ sol_n[:, -1], sol_n[:, -1]])
        G = np.vstack([G - G_n @ sol_n[:, :-1], sol_n[:, :-1]])
        P = P.plus(np.vstack([-G_n, np.eye(drop.size)]), Sigma_n)
        keys = keys + tuple(joining)
        point = np.concatenate([point, *(np.asarray(estimate[k], dtype=float) for k in joining)])
        estimates = {**estimates, **{k: prior_estimates[k] for k in joining}}
        gone = set(joining)
        window_keys = tuple(k for k in x_r if k not in gone)
    kinds = layout.kinds[n_leaving:]
    if joining:
        kind_of = dict(zip(x_r, kinds, strict=True))
        kinds = tuple(kind_of[k] for k in window_keys)
    window = MarginalPrior(
        keys=window_keys,
        kinds=kinds,
        information=A_p,
        gradient=b_p,
        expansion_point={k: estimate[k].copy() for k in window_keys},
        prior_estimates={k: prior_estimates[k] for k in window_keys},
        constant=constant + dc,
    )
    if not keys:
        return window
    if gain_kept is None:
        gain_kept = np.column_stack([G, h])
    # the estimates follow the keys: the old map's (in its order, less the evicted ones),
    # then the joining landmarks' (unless a key came twice: then their counts differ)
    in_order = len(estimates) == len(keys)
    return MappedPrior(window, keys, point, gain_kept, P, estimates, estimates_in_order=in_order)


def joining_schur(
    A: np.ndarray, b: np.ndarray, keep: np.ndarray, drop: np.ndarray
) -> tuple[np.ndarray, np.ndarray, float, np.ndarray, np.ndarray]:
    """The landmarks ``drop`` eliminated from ``f_w'``: ``(A', b', dc, [K, k], Sigma_n)``.

    :func:`schur_complement_with_gain` of the ``drop`` columns and ``Sigma_n = sym(A_nn^-1)``
    (``solve_dropped(A_nn, I)`` symmetrized), both from one factorization of ``A_nn``
    (:func:`schur_complement_with_covariance`: the same ``dpotrf`` of the same block, the
    pseudo-inverse when it fails; the same errors for a block that is not finite).
    """
    A_p, b_p, dc, sol, sigma = schur_complement_with_covariance(A, b, keep, drop)
    return A_p, b_p, dc, sol, _symmetric(sigma)


def checkpoint_arrays(prior: MappedPrior, name: str) -> dict[str, np.ndarray]:
    """The map's conditional of ``prior`` as checkpoint arrays ``{name}.map.*`` (exact).

    ``.keys`` (``uint64``), ``.point``, ``.gain``, ``.estimates`` (``(D, 2)``, ``x_breve``),
    ``.base`` (``P_0``) and the pending terms of :class:`MapCovariance`: ``.terms.U``
    (``(size, r)``, the ``U_i`` side by side, zero below their rows), ``.terms.C`` (``(r,
    max r_i)``, the ``C_i`` one below the other), ``.terms.rows`` and ``.terms.ranks``
    (``int64``): enough to continue bit for bit.
    """
    cov = prior.covariance
    ranks = [c.shape[0] for _, c in cov.terms]
    U = np.zeros((cov.size, sum(ranks)))
    C = np.zeros((sum(ranks), max(ranks, default=0)))
    at = 0
    for (u, c), r in zip(cov.terms, ranks, strict=True):
        U[: u.shape[0], at : at + r] = u
        C[at : at + r, :r] = c
        at += r
    p = f"{name}.map"
    return {
        f"{p}.keys": np.array(prior.map_keys, dtype=np.uint64),
        f"{p}.point": np.asarray(prior.map_point, dtype=np.float64),
        f"{p}.gain": np.asarray(prior.gain, dtype=np.float64),
        f"{p}.estimates": np.array(
            [prior.map_estimates[k] for k in prior.map_keys], dtype=np.float64
        ).reshape(-1, 2),
        f"{p}.base": np.asarray(cov.base, dtype=np.float64),
        f"{p}.terms.U": U,
        f"{p}.terms.C": C,
        f"{p}.terms.rows": np.array([u.shape[0] for u, _ in cov.terms], dtype=np.int64),
        f"{p}.terms.ranks": np.array(ranks, dtype=np.int64),
    }


def from_checkpoint_arrays(
    arrays: Mapping[str, np.ndarray], name: str, window: MarginalPrior
) -> MappedPrior:
    """The prior written by :func:`checkpoint_arrays` over the window's prior ``window``.

    Raises:
        ValueError: the arrays do not fit together (missing ones: ``KeyError``).
    """
    p = f"{name}.map"
    keys = tuple(int(k) for k in arrays[f"{p}.keys"].astype(np.uint64))
    point = arrays[f"{p}.point"].astype(np.float64).copy()
    gain = arrays[f"{p}.gain"].astype(np.float64).copy()
    estimates = arrays[f"{p}.estimates"].astype(np.float64)
    base = arrays[f"{p}.base"].astype(np.float64).copy()
    U, C = arrays[f"{p}.terms.U"].astype(np.float64), arrays[f"{p}.terms.C"].astype(np.float64)
    rows, ranks = arrays[f"{p}.terms.rows"].tolist(), arrays[f"{p}.terms.ranks"].tolist()
    n, n_w = 2 * len(keys), int(sum(k.dim for k in window.kinds))
    if (
        point.shape != (n,)
        or gain.shape != (n, n_w + 1)
        or estimates.shape != (len(keys), 2)
        or base.ndim != 2
        or base.shape[0] != base.shape[1]
        or U.shape != (n, sum(ranks))
        or C.shape[0] != sum(ranks)
        or len(rows) != len(ranks)
        or any(not base.shape[0] <= r <= n for r in rows)
    ):
        raise ValueError(f"{p}: shapes do not match its keys")
    terms = []
    at = 0
    for r, k in zip(rows, ranks, strict=True):
        terms.append((U[:r, at : at + k].copy(), C[at : at + k, :k].copy()))
        at += k
    finite = bool(np.isfinite(base).all()) and all(
        bool(np.isfinite(u).all() and np.isfinite(c).all()) for u, c in terms
    )
    size = n if terms else base.shape[0]
    cov = MapCovariance(base, tuple(terms), size, finite, int(sum(ranks)))
    if cov.size != n:
        raise ValueError(f"{p}: covariance of {cov.size} rows for {len(keys)} landmarks")
    x_breve = {k: estimates[i].copy() for i, k in enumerate(keys)}
    return MappedPrior(window, keys, point, gain, cov, x_breve)
