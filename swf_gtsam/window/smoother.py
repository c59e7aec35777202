"""The sliding-window smoother: a drop-in for ``gtsam.BatchFixedLagSmoother``.

Each :meth:`SlidingWindowSmoother.update` (design page sections 3-6):

1. validates everything it is given (nothing changes if anything is wrong);
2. adds the factors and values; a landmark whose measurements do not yet fix it (e.g. one
   bearing) is held out of the solve until they do;
3. runs Gauss-Newton (or Levenberg-Marquardt, from the GTSAM params) over the window: marginal
   prior + active factors, residuals at the current estimate, Jacobians at the points the
   linearization policy picks before every iteration (:mod:`swf_gtsam.window.policies`);
4. marginalizes what leaves the window (:mod:`swf_gtsam.window.selection`) into a new
   Schur-complement prior (:mod:`swf_gtsam.window.marginal_prior`) whose dropped terms are
   linearised at the policy's points, recording ``x_breve`` as the prior estimates.

If anything raises after the state was touched, the update is rolled back: the smoother is
exactly as it was before the call.

With ``map_size=0`` (the default, the paper's window) marginalized landmarks close no loops: a
factor on a marginalized landmark key comes with a new value for that key and re-admits it as a
new state (a new *track*); its old information stays in the prior, nothing is double counted,
and the link between the two tracks is lost.

With ``map_size`` > 0 or ``None`` a landmark that would be marginalized becomes a *map landmark*
(:mod:`swf_gtsam.window.map`, design page section 9): a state held only by the prior. A factor on
it re-activates it (a loop closure: same key, same estimate, no new value). Beyond the budget the
least recently seen map landmark is marginalized for good.
"""

from __future__ import annotations

import copy
import dataclasses
import itertools
import os
import pathlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import gtsam
import numpy as np

from swf_gtsam.errors import (
    ConfigurationError,
    DuplicateKeyError,
    FactorIndexError,
    MarginalizedKeyError,
    NoiseModelError,
    NonFiniteError,
    SolverError,
    TimestampError,
    UnknownKeyError,
    UnsupportedFactorError,
    ValueTypeError,
)
from swf_gtsam.factors.base import PlanarFactor, StateKind, key_name, state_from_value
from swf_gtsam.factors.convert import from_gtsam
from swf_gtsam.factors.prior import PriorFactor
from swf_gtsam.geometry import retract_rows
from swf_gtsam.window.dense import cholesky_factor, cholesky_solve, factored_solve
from swf_gtsam.window.linear_system import (
    FactorGroup,
    GroupCache,
    StateLayout,
    accumulate,
    accumulate_row_subsets,
    accumulate_rows,
    accumulate_subsets,
    extend_groups,
    group_factors,
    whitened_errors,
)
from swf_gtsam.window.map import (
    MapSize,
    WindowPrior,
    back_substitute,
    eliminate_map,
    map_covariances,
    parse_map_size,
    split_leaving,
)
from swf_gtsam.window.marginal_prior import MarginalPrior, schur_complement
from swf_gtsam.window.policies import (
    Linearization,
    constraint_components,
    jacobian_points,
    parse_linearization,
)
from swf_gtsam.window.selection import (
    OldLandmarkRule,
    expired_by_lag,
    landmarks_over_count,
    parse_old_landmark_rule,
    poses_over_count,
)
from swf_gtsam.window.staged import StagedMap

__all__ = ["SlidingWindowSmoother", "UpdateResult"]

#: A landmark is held out of the solve while its measurement information is this close to
#: singular (smallest / largest eigenvalue of its 2x2 block): one bearing gives exactly 0.
UNDERCONSTRAINED_RATIO = 1e-8


@dataclass
class UpdateResult:
    """What one update did, with the accessors of ``gtsam.FixedLagSmootherResult``."""

    iterations: int = 0
    error: float = 0.0
    nonlinear_variables: int = 0
    intermediate_steps: int = 0
    marginalized_keys: tuple[int, ...] = ()
    held_out_keys: tuple[int, ...] = ()
    #: landmarks that left the window for the map in this update (ascending)
    map_entered_keys: tuple[int, ...] = ()
    #: map landmarks a factor of this update re-activated (ascending)
    reactivated_keys: tuple[int, ...] = ()
    #: per re-activated landmark: distance (m) from its current estimate to its prior estimate
    #: ``x_breve``, the Jacobian point PL and OC use for it (design page section 9)
    reactivated_prior_offsets: dict[int, float] = field(default_factory=dict)

    def getIterations(self) -> int:  # noqa: N802 - GTSAM's name
        """Gauss-Newton / LM iterations."""
        return self.iterations

    def getError(self) -> float:  # noqa: N802
        """Total error (active factors + marginal prior) at the new estimate."""
        return self.error

    def getNonlinearVariables(self) -> int:  # noqa: N802
        """Number of states in the solve."""
        return self.nonlinear_variables

    def getLinearVariables(self) -> int:  # noqa: N802
        """Always 0: every state is relinearized (GTSAM's meaning)."""
        return 0

    def getIntermediateSteps(self) -> int:  # noqa: N802
        """Linear solves, LM retries included."""
        return self.intermediate_steps


class _Solved(NamedTuple):
    """The window as :meth:`SlidingWindowSmoother._optimize` left it (same keys and factors)."""

    layout: StateLayout
    labels: np.ndarray | None
    x_hat: np.ndarray
    groups: list[FactorGroup]


@dataclass
class _State:
    """Everything an update may change.

    The window's maps are copied for the transaction, the run-long ones staged (:meth:`begin`).
    """

    estimate: dict[int, np.ndarray] = field(default_factory=dict)
    kinds: dict[int, StateKind] = field(default_factory=dict)
    timestamps: dict[int, float] = field(default_factory=dict)
    factors: dict[int, PlanarFactor] = field(default_factory=dict)
    next_slot: int = 0
    prior: MarginalPrior | None = None
    prior_free: MarginalPrior | None = None
    # these two grow with the run: shared by an update's working state, writes staged
    marginalized: StagedMap[int, StateKind] = field(default_factory=StagedMap)
    tracks: StagedMap[int, int] = field(default_factory=StagedMap)
    held_out: set[int] = field(default_factory=set)
    # map landmarks: states (in kinds/estimate) held only by the prior, outside the solve
    map_keys: set[int] = field(default_factory=set)
    # derived: the prior (and its anchor-free copy) with the map block eliminated
    window_prior: WindowPrior | None = None
    window_prior_free: WindowPrior | None = None
    last_seen: dict[int, int] = field(default_factory=dict)
    entry_order: dict[int, int] = field(default_factory=dict)
    pose_order: dict[int, tuple[float, int]] = field(default_factory=dict)
    sequence: int = 0
    delta: dict[int, np.ndarray] = field(default_factory=dict)

    def copy(self) -> _State:
        """An independent copy."""
        return self._with(self.marginalized.copy(), self.tracks.copy())

    def begin(self) -> _State:
        """The working state of an update; end it with :meth:`commit` or :meth:`rollback`.

        The window's maps are copied, the run-long maps (:class:`StagedMap`) shared, so that
        an update costs O(window), not O(history).
        """
        assert not self.marginalized.pending and not self.tracks.pending
        return self._with(self.marginalized, self.tracks)

    def commit(self) -> None:
        """Apply the update's staged writes (the update succeeded)."""
        self.marginalized.commit()
        self.tracks.commit()

    def rollback(self) -> None:
        """Drop the update's staged writes (the update failed)."""
        self.marginalized.rollback()
        self.tracks.rollback()

    def _with(self, marginalized: StagedMap[int, StateKind], tracks: StagedMap[int, int]) -> _State:
        return _State(
            estimate=dict(self.estimate),
            kinds=dict(self.kinds),
            timestamps=dict(self.timestamps),
            factors=dict(self.factors),
            next_slot=self.next_slot,
            prior=self.prior,
            prior_free=self.prior_free,
            marginalized=marginalized,
            tracks=tracks,
            held_out=set(self.held_out),
            map_keys=set(self.map_keys),
            window_prior=self.window_prior,
            window_prior_free=self.window_prior_free,
            last_seen=dict(self.last_seen),
            entry_order=dict(self.entry_order),
            pose_order=dict(self.pose_order),
            sequence=self.sequence,
            delta=dict(self.delta),
        )


class SlidingWindowSmoother:
    """Fixed-lag smoother for planar SLAM with std / PL / OC linearization.

    Args:
        lag: time window (GTSAM's rule: states older than newest timestamp - lag leave).
        params: ``gtsam.GaussNewtonParams`` or ``gtsam.LevenbergMarquardtParams``; iteration
            limit and tolerances are taken from it. Default: ``LevenbergMarquardtParams()``,
            as ``gtsam.BatchFixedLagSmoother``. With LM the undamped window is still checked
            once per update, so a state that nothing constrains raises ``SolverError``.
        max_poses: count window (the paper): keep the newest ``max_poses`` poses.
        max_landmarks: keep at most this many active landmarks (least recently seen leave).
        min_old_landmarks: old landmarks that stay when landmarks must go (section 8).
        old_landmark_rule: ``"with_prior"`` or ``"earliest"`` (see ``window.selection``).
        linearization: ``"std"``, ``"pl"`` or ``"oc"`` (or a ``Linearization``).
        max_step: if set, no position moves more than this (m) in one iteration, and no
            heading more than ``max_step`` rad (a step limit that keeps the filters stable).
        anchor_free_prior: also keep the anchor-free copy of the marginal prior (design page
            section 3: the same chain without ``PriorFactor`` terms), which the nullspace
            diagnostics need (``window_hessian(anchor=False)``, :meth:`nullspace_dimension`,
            :meth:`scaled_spectrum`). Off by default: it costs a second Schur complement per
            marginalization and changes no estimate.
        map_size: map landmarks kept at most (design page section 9; ``0``: none, the paper's
            window and ``gtsam.BatchFixedLagSmoother``'s behaviour, bit for bit; ``None``: no
            limit). A landmark that the cap, the old-landmark rule or the time lag would
            marginalize becomes a map landmark instead: a state held only by the marginal
            prior (its factors are folded into the prior as before), not counted by
            ``max_landmarks``, listed by :meth:`map_keys`, included in
            :meth:`calculateEstimate` and :meth:`marginalCovariance`. A factor on a map
            landmark re-activates it (same key, same estimate; a value for it is a
            ``DuplicateKeyError``); in time-lag mode it takes the timestamp given in that
            update, else the newest timestamp of the poses of its new factors. Beyond the
            budget the least recently seen map landmark is marginalized for good (a later
            sighting then starts a new track). Held-out landmarks and poses are never kept.

    With both ``lag`` and ``max_poses`` a state leaves when either rule says so.
    """

    def __init__(
        self,
        lag: float | None = None,
        params: gtsam.LevenbergMarquardtParams | gtsam.GaussNewtonParams | None = None,
        *,
        max_poses: int | None = None,
        max_landmarks: int | None = None,
        min_old_landmarks: int = 2,
        old_landmark_rule: OldLandmarkRule | str = "with_prior",
        linearization: Linearization | str = "oc",
        max_step: float | None = None,
        anchor_free_prior: bool = False,
        map_size: MapSize = 0,
    ) -> None:
        if lag is None and max_poses is None:
            raise ConfigurationError("give a time lag, max_poses, or both")
        if lag is not None and not _is_nonnegative_number(lag):
            raise ConfigurationError(f"lag must be finite and >= 0, got {lag!r}")
        if max_poses is not None and (int(max_poses) != max_poses or max_poses < 2):
            raise ConfigurationError(f"max_poses must be an integer >= 2, got {max_poses!r}")
        if max_landmarks is not None and (int(max_landmarks) != max_landmarks or max_landmarks < 0):
            raise ConfigurationError(
                f"max_landmarks must be an integer >= 0, got {max_landmarks!r}"
            )
        if int(min_old_landmarks) != min_old_landmarks or min_old_landmarks < 0:
            raise ConfigurationError(f"min_old_landmarks must be >= 0, got {min_old_landmarks!r}")
        if max_step is not None and not (np.isfinite(max_step) and max_step > 0):
            raise ConfigurationError(f"max_step must be finite and > 0, got {max_step!r}")
        if params is None:
            params = gtsam.LevenbergMarquardtParams()
        if not isinstance(params, gtsam.GaussNewtonParams | gtsam.LevenbergMarquardtParams):
            raise ConfigurationError(
                f"params must be GaussNewtonParams or LevenbergMarquardtParams, got "
                f"{type(params).__name__}"
            )
        self._lag = None if lag is None else float(lag)
        self._params = params
        self.max_poses = None if max_poses is None else int(max_poses)
        self.max_landmarks = None if max_landmarks is None else int(max_landmarks)
        self.min_old_landmarks = int(min_old_landmarks)
        self.old_landmark_rule = parse_old_landmark_rule(old_landmark_rule)
        self.linearization = parse_linearization(linearization)
        self.max_step = max_step
        if not isinstance(anchor_free_prior, bool | np.bool_):
            raise ConfigurationError(
                f"anchor_free_prior must be True or False, got {anchor_free_prior!r}"
            )
        self.anchor_free_prior = bool(anchor_free_prior)
        self.map_size = parse_map_size(map_size)
        self._state = _State()
        self._cache: dict[str, Any] = {}
        # stacked factor parameters reused across updates (derived data, keyed by identity)
        self._groups = GroupCache()

    # ------------------------------------------------------------------ update

    def update(
        self,
        newFactors: Any = None,  # noqa: N803 - GTSAM's argument names
        newTheta: Any = None,  # noqa: N803
        timestamps: Mapping[int, float] | Any = None,
        factorsToRemove: Sequence[int] = (),  # noqa: N803
    ) -> UpdateResult:
        """Add factors, values and timestamps, solve, marginalize what leaves the window.

        Either applies completely or raises a :class:`~swf_gtsam.SwfError` and leaves the
        smoother exactly as before.
        """
        factors = self._parse_factors(newFactors)
        values = self._parse_values(newTheta)
        stamps = self._parse_timestamps(timestamps)
        remove = _parse_factor_indices(factorsToRemove)
        saved = self._state
        work = saved.begin()
        # the active factors as rows of the last solve's groups (left by the last update)
        kept = None if remove else self._cache.get("kept")
        # derived data (self._cache) describes the work state from here on; marginalization
        # leaves the active factors' rows of the solve's groups there ("kept")
        self._cache = {}
        try:
            self._state = work
            offsets = self._insert(work, factors, values, stamps, remove)
            result, solved = self._optimize(work, kept, factors)
            _check_finite_state(work, "after the solve")
            in_map = set(work.map_keys)
            result.marginalized_keys = tuple(self._marginalize(work, solved))
            _check_finite_state(work, "after marginalization")
            result.held_out_keys = tuple(sorted(work.held_out))
            result.map_entered_keys = tuple(sorted(work.map_keys - in_map))
            result.reactivated_keys = tuple(sorted(offsets))
            result.reactivated_prior_offsets = offsets
        except (np.linalg.LinAlgError, FloatingPointError, ZeroDivisionError, OverflowError) as exc:
            saved.rollback()
            self._state = saved
            self._cache = {}
            raise SolverError(
                f"numerical failure in the solve ({type(exc).__name__}: {exc}); update rolled back"
            ) from exc
        except BaseException:
            saved.rollback()
            self._state = saved
            self._cache = {}
            raise
        work.commit()
        return result

    # -- input parsing (no state change) ----------------------------------------------

    @staticmethod
    def _parse_factors(new_factors: Any) -> list[PlanarFactor]:
        if new_factors is None:
            return []
        items: list[Any]
        if isinstance(new_factors, gtsam.NonlinearFactorGraph):
            items = [new_factors.at(i) for i in range(new_factors.size())]
        elif isinstance(new_factors, PlanarFactor):
            items = [new_factors]
        else:
            try:
                items = list(new_factors)
            except TypeError as exc:
                raise UnsupportedFactorError(
                    f"newFactors must be a NonlinearFactorGraph or an iterable of factors, got "
                    f"{type(new_factors).__name__}"
                ) from exc
        out = [from_gtsam(f) for f in items if f is not None]
        for f in out:
            _check_factor(f)
        return out

    @staticmethod
    def _parse_values(new_theta: Any) -> dict[int, tuple[StateKind, np.ndarray]]:
        out: dict[int, tuple[StateKind, np.ndarray]] = {}
        if new_theta is None:
            return out
        if isinstance(new_theta, gtsam.Values):
            for key in new_theta.keys():
                out[int(key)] = _read_gtsam_value(new_theta, int(key))
            return out
        if not isinstance(new_theta, Mapping):
            raise ValueTypeError(
                f"newTheta must be a gtsam.Values or a mapping key -> value, got "
                f"{type(new_theta).__name__}"
            )
        for raw_key, value in new_theta.items():
            key = _parse_key(raw_key, "newTheta")
            kind = (
                StateKind.POSE
                if isinstance(value, gtsam.Pose2) or np.size(value) == 3
                else (StateKind.POINT)
            )
            out[key] = (kind, state_from_value(value, kind, key))
        return out

    @staticmethod
    def _parse_timestamps(timestamps: Any) -> dict[int, float]:
        if timestamps is None:
            return {}
        items = timestamps.items() if hasattr(timestamps, "items") else timestamps
        out = {}
        try:
            pairs = [(k, t) for k, t in items]
        except (TypeError, ValueError) as exc:
            raise TimestampError(
                f"timestamps must be a mapping key -> time, got {type(timestamps).__name__}"
            ) from exc
        for raw_key, raw_t in pairs:
            key = _parse_key(raw_key, "timestamps")
            if isinstance(raw_t, bool) or not isinstance(
                raw_t, int | float | np.integer | np.floating
            ):
                raise TimestampError(
                    f"key {key_name(key)}: timestamp must be a number, got {raw_t!r}"
                )
            t = float(raw_t)
            if not np.isfinite(t):
                raise TimestampError(f"key {key_name(key)}: timestamp is not finite ({t})")
            out[key] = t
        return out

    # -- insertion ----------------------------------------------------------------------

    def _insert(
        self,
        st: _State,
        factors: list[PlanarFactor],
        values: dict[int, tuple[StateKind, np.ndarray]],
        stamps: dict[int, float],
        remove: list[int],
    ) -> dict[int, float]:
        """Validate and apply the update's inputs; the re-activated map landmarks' offsets."""
        st.sequence += 1
        seq = st.sequence
        newest_pose_time = max(
            (
                st.timestamps[k]
                for k in st.kinds
                if st.kinds[k] is StateKind.POSE and k in st.timestamps
            ),
            default=-np.inf,
        )
        for key, (kind, _x) in values.items():
            if key in st.kinds:
                where = "as a map landmark" if key in st.map_keys else "in the window"
                raise DuplicateKeyError(f"key {key_name(key)} already has a value {where}")
            if key in st.marginalized and (
                kind is StateKind.POSE or st.marginalized[key] is StateKind.POSE
            ):
                raise MarginalizedKeyError(
                    f"key {key_name(key)}: pose was marginalized and cannot be re-admitted"
                )
            if self._lag is not None and key not in stamps:
                raise TimestampError(f"key {key_name(key)}: timestamp missing (time-based window)")
            if kind is StateKind.POSE and key in stamps and stamps[key] < newest_pose_time:
                raise TimestampError(
                    f"key {key_name(key)}: timestamp {stamps[key]} goes backwards (newest pose "
                    f"at {newest_pose_time})"
                )
        for key, t in stamps.items():
            if key not in values and key not in st.kinds:
                raise UnknownKeyError(f"timestamp for key {key_name(key)}, which has no value")
            if key in st.timestamps and t < st.timestamps[key]:
                raise TimestampError(
                    f"key {key_name(key)}: timestamp {t} goes backwards from {st.timestamps[key]}"
                )
        for slot in remove:
            if int(slot) not in st.factors:
                raise FactorIndexError(f"factorsToRemove: no active factor with index {slot}")
        reactivated = _reactivated(st.map_keys, factors)
        for key in stamps:
            if key in st.map_keys and key not in reactivated:
                raise TimestampError(
                    f"timestamp for key {key_name(key)}, a map landmark that no factor of this "
                    "update re-activates"
                )
        for f in factors:
            for key, kind in zip(f.keys, f.state_kinds, strict=True):
                have = values[key][0] if key in values else st.kinds.get(key)
                if have is None:
                    if key in st.marginalized:
                        raise MarginalizedKeyError(
                            f"{f.describe()}: key {key_name(key)} was marginalized"
                            + (
                                " (give a new value to re-admit the landmark as a new track)"
                                if st.marginalized[key] is StateKind.POINT
                                else ""
                            )
                        )
                    raise UnknownKeyError(f"{f.describe()}: key {key_name(key)} has no value")
                if have is not kind:
                    raise ValueTypeError(
                        f"{f.describe()}: key {key_name(key)} is a {have.value}, the factor "
                        f"expects a {kind.value}"
                    )
        # -- all checks passed: apply
        for slot in remove:
            del st.factors[int(slot)]
        for key, (kind, x) in values.items():
            if key in st.marginalized:
                del st.marginalized[key]
                st.tracks[key] = st.tracks.get(key, 0) + 1
            else:
                st.tracks.setdefault(key, 0)
            st.estimate[key] = x
            st.kinds[key] = kind
            stamp = stamps.get(key)
            if stamp is not None:
                st.timestamps[key] = stamp
            if kind is StateKind.POSE:
                st.pose_order[key] = (seq if stamp is None else stamp, seq)
            else:
                st.entry_order[key] = seq
                st.last_seen[key] = seq
                st.held_out.add(key)
        for key, t in stamps.items():
            if key not in values:
                st.timestamps[key] = t
                if st.kinds[key] is StateKind.POSE:
                    st.pose_order[key] = (t, st.pose_order[key][1])
        for f in factors:
            st.factors[st.next_slot] = f
            st.next_slot += 1
            for key, kind in zip(f.keys, f.state_kinds, strict=True):
                if kind is StateKind.POINT:
                    st.last_seen[key] = seq
        offsets = self._reactivate(st, reactivated, factors) if reactivated else {}
        self._update_held_out(st)
        return offsets

    @staticmethod
    def _reactivate(
        st: _State, keys: Sequence[int], factors: Sequence[PlanarFactor]
    ) -> dict[int, float]:
        """Map landmarks ``keys`` become window landmarks again (a loop closure).

        A timestamp given in the update is kept; otherwise (if any) the newest timestamp of the
        poses of its new factors, so that a time-lag window keeps it as long as those poses.
        Returns, per key, the distance from its estimate to its prior estimate ``x_breve``.
        """
        offsets = {}
        for key in keys:
            st.map_keys.discard(key)
            assert st.prior is not None
            offsets[key] = float(
                np.linalg.norm(st.estimate[key] - st.prior.prior_estimates[key])
            )
            if key in st.timestamps:
                continue
            times = [
                st.timestamps[k]
                for f in factors
                if key in f.keys
                for k, kind in zip(f.keys, f.state_kinds, strict=True)
                if kind is StateKind.POSE and k in st.timestamps
            ]
            if times:
                st.timestamps[key] = max(times)
        return offsets

    def _update_held_out(self, st: _State) -> None:
        """Hold out landmarks whose measurements do not fix them (checked at the estimate).

        A held-out landmark's information is the 2x2 diagonal block of the Gauss-Newton
        Hessian of the factors on it (global error state, at the estimate), without robust
        reweighting: whether measurements fix a landmark does not depend on their residuals.
        """
        if not st.held_out:
            return
        in_prior = set(st.prior.keys) if st.prior is not None else set()
        held = st.held_out
        touching = [f for f in st.factors.values() if not held.isdisjoint(f.keys)]
        keys = tuple(dict.fromkeys(k for f in touching for k in f.keys))
        layout = StateLayout(keys, tuple(st.kinds[k] for k in keys))
        x = layout.stack(st.estimate)
        groups = [
            dataclasses.replace(g, robust=[None] * len(g.factors))
            for g in group_factors(touching, layout)
        ]
        H = accumulate(groups, layout, x, x, local=False)[0]
        for key in list(held):
            if key in layout.index:
                cols = layout.columns(key)
                eig = np.linalg.eigvalsh(H[cols, cols])
            else:
                eig = np.zeros(2)
            if key in in_prior or (eig[-1] > 0 and eig[0] > UNDERCONSTRAINED_RATIO * eig[-1]):
                held.discard(key)

    # ------------------------------------------------------------------ solve

    def _solve_keys(self, st: _State) -> StateLayout:
        poses = sorted(
            (k for k, kind in st.kinds.items() if kind is StateKind.POSE),
            key=lambda k: (st.pose_order[k], k),
        )
        points = sorted(
            k
            for k, kind in st.kinds.items()
            if kind is StateKind.POINT and k not in st.held_out and k not in st.map_keys
        )
        keys = tuple(poses + points)
        return StateLayout(keys, tuple(st.kinds[k] for k in keys))

    def _solve_factors(self, st: _State) -> list[PlanarFactor]:
        if not st.held_out:
            return list(st.factors.values())
        held = st.held_out
        return [f for f in st.factors.values() if held.isdisjoint(f.keys)]

    @staticmethod
    def _window_prior(st: _State, *, anchor: bool = True) -> MarginalPrior | None:
        """The prior the window is solved with: the marginal prior, map block eliminated.

        Without map landmarks it is the marginal prior itself. The elimination is computed
        once per prior and map (kept in the state: derived data).
        """
        prior = st.prior if anchor else st.prior_free
        if prior is None or not st.map_keys:
            return prior
        cached = st.window_prior if anchor else st.window_prior_free
        if cached is None or cached.source is not prior or cached.requested != st.map_keys:
            cached = eliminate_map(prior, st.map_keys)
            if anchor:
                st.window_prior = cached
            else:
                st.window_prior_free = cached
        return cached.prior

    def _jacobian_points(
        self, st: _State, layout: StateLayout, x_hat: np.ndarray, labels: np.ndarray | None
    ) -> np.ndarray:
        """``x*`` for every state of the layout under the smoother's policy."""
        prior = self._window_prior(st)
        if self.linearization is Linearization.STD or prior is None:
            return x_hat
        oc = self.linearization is Linearization.OC
        assert labels is not None or not oc
        return jacobian_points(x_hat, *prior.estimates_in(layout), labels if oc else None)

    def _components(self, layout: StateLayout, groups: Sequence[FactorGroup]) -> np.ndarray | None:
        """Constraint-graph components (OC only: the other policies do not use them).

        The edges are the two-state factors of ``groups`` (grouped for ``layout``).
        """
        return self._components_of(layout, [g.node for g in groups])

    def _components_of(self, layout: StateLayout, nodes: Sequence[np.ndarray]) -> np.ndarray | None:
        """:meth:`_components` from the groups' ``node`` arrays (rows in ``layout``)."""
        if self.linearization is not Linearization.OC:
            return None
        pairs = [node for node in nodes if node.shape[1] == 2]
        edges = np.concatenate(pairs) if pairs else np.zeros((0, 2), dtype=np.int64)
        return constraint_components(len(layout.keys), edges)

    def _system(
        self,
        st: _State,
        layout: StateLayout,
        groups: Sequence[FactorGroup],
        labels: np.ndarray | None,
        x_hat: np.ndarray,
        *,
        anchor: bool = True,
    ) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
        """Window ``H``, ``g`` (local increments), error and the Jacobian points used."""
        x_star = self._jacobian_points(st, layout, x_hat, labels)
        H, g, error = accumulate(groups, layout, x_hat, x_star, local=True)
        prior = self._window_prior(st, anchor=anchor)
        if prior is not None:
            error += prior.add_to(H, g, layout, x_hat, local=True)
        return H, g, error, x_star

    def _error_at(
        self, st: _State, layout: StateLayout, groups: Sequence[FactorGroup], x_hat: np.ndarray
    ) -> float:
        error = 0.0
        for group in groups:
            error += float(whitened_errors(group, x_hat).sum())
        prior = self._window_prior(st)
        if prior is not None and prior.keys:
            error += prior.cost_at(layout, x_hat)
        return error

    def _optimize(
        self,
        st: _State,
        kept: Sequence[tuple[FactorGroup, np.ndarray]] | None = None,
        new: Sequence[PlanarFactor] = (),
    ) -> tuple[UpdateResult, _Solved | None]:
        """Solve the window; also returns its layout, components and final ``(n, 3)`` estimate.

        ``kept``: the factors before this update's ``new`` ones, as rows of the last solve's
        groups; used to group the window without stacking them again when the solve's factors
        are exactly those followed by the new ones (no landmark left the held-out set).
        """
        layout = self._solve_keys(st)
        factors = self._solve_factors(st)
        result = UpdateResult(nonlinear_variables=len(layout.keys))
        if not layout.keys:
            return result, None
        groups = None
        if kept is not None:
            new_solve = [f for f in new if st.held_out.isdisjoint(f.keys)]
            n_kept = sum(int(rows.sum()) for _, rows in kept)
            if len(factors) == n_kept + len(new_solve) and factors[n_kept:] == new_solve:
                groups = extend_groups(kept, new_solve, layout)
        if groups is None:
            groups = group_factors(factors, layout, self._groups)
        labels = self._components(layout, groups)
        x_hat = layout.stack(st.estimate)
        is_lm = isinstance(self._params, gtsam.LevenbergMarquardtParams)
        max_iter = int(self._params.getMaxIterations())
        rel_tol = float(self._params.getRelativeErrorTol())
        abs_tol = float(self._params.getAbsoluteErrorTol())
        lm: Any = self._params
        lam = float(lm.getlambdaInitial()) if is_lm else 0.0
        lam_factor = float(lm.getlambdaFactor()) if is_lm else 1.0
        lam_max = float(lm.getlambdaUpperBound()) if is_lm else 0.0
        H, g, error, _ = self._system(st, layout, groups, labels, x_hat)
        if is_lm:
            # LM's damping would hide a state that nothing constrains: the undamped window
            # must be positive definite, as Gauss-Newton's first step requires
            self._check_system(layout, H, g)
            self._factor(layout, H)
        dx = np.zeros(layout.size)
        for it in range(max_iter):
            result.iterations += 1
            while True:
                result.intermediate_steps += 1
                dx = self._solve_step(layout, _damped(H, lam) if is_lm else H, g)
                x_new = self._retract(layout, x_hat, dx)
                new_error = self._error_at(st, layout, groups, x_new)
                if not np.isfinite(new_error):
                    raise SolverError(
                        f"error became non-finite after a step; {self._worst_key(layout, dx)}"
                    )
                if not is_lm or new_error <= error or lam >= lam_max:
                    break
                if abs(error - new_error) < rel_tol * error:
                    # as GTSAM's LevenbergMarquardtOptimizer: a rejected step that changes the
                    # error by less than relativeErrorTol * error ends the lambda search
                    break
                lam *= lam_factor
            if is_lm and new_error > error:
                break
            if is_lm:
                lam = max(lam / lam_factor, 1e-12)
            x_hat = x_new
            decrease = error - new_error
            # new_error is bitwise the error the system at x_hat would report (same residuals,
            # same sums), so convergence is decided before building a system that would go unused
            error = new_error
            if (
                np.max(np.abs(dx)) < 1e-10
                or abs(decrease) <= rel_tol * max(abs(error + decrease), 1e-300)
                or error <= abs_tol
                or it == max_iter - 1
            ):
                break
            H, g, error, _ = self._system(st, layout, groups, labels, x_hat)
        for i, key in enumerate(layout.keys):
            st.estimate[key] = x_hat[i, : layout.kinds[i].dim].copy()
        st.delta = {key: dx[layout.columns(key)].copy() for key in layout.keys}
        if st.map_keys:
            self._window_prior(st)
            assert st.window_prior is not None
            st.estimate.update(back_substitute(st.window_prior, st.estimate))
        result.error = error
        return result, _Solved(layout, labels, x_hat, groups)

    def _check_system(self, layout: StateLayout, H: np.ndarray, g: np.ndarray) -> None:
        """``SolverError`` naming the first state whose rows of ``H`` or ``g`` are not finite."""
        if not (np.isfinite(H).all() and np.isfinite(g).all()):
            bad = np.flatnonzero(~np.isfinite(g) | ~np.all(np.isfinite(H), axis=1))
            raise SolverError(
                f"linear system is not finite at {self._key_of_column(layout, int(bad[0]))}"
            )

    def _factor(self, layout: StateLayout, H: np.ndarray) -> np.ndarray:
        """Cholesky factor of a finite ``H``; ``SolverError`` naming an unconstrained state."""
        try:
            return cholesky_factor(H, check_finite=False)
        except (np.linalg.LinAlgError, ValueError) as exc:
            eig, vec = np.linalg.eigh(H)
            col = int(np.argmax(np.abs(vec[:, 0])))
            raise SolverError(
                f"indeterminate system (smallest eigenvalue {eig[0]:.3g}): "
                f"{self._key_of_column(layout, col)} is not constrained"
            ) from exc

    def _solve_step(self, layout: StateLayout, H: np.ndarray, g: np.ndarray) -> np.ndarray:
        """The Gauss-Newton step ``H^-1 (-g)`` (clipped to ``max_step``).

        ``H`` and ``g`` are checked for non-finite entries only when the solve fails: a
        non-finite ``H`` either fails the factorization or leaves a non-finite diagonal in the
        factor, a non-finite ``g`` gives a non-finite step; each then raises the named error of
        :meth:`_check_system`.
        """
        try:
            factor = cholesky_factor(H, check_finite=False)
        except (np.linalg.LinAlgError, ValueError):
            factor = None
        if factor is None or not np.isfinite(factor.diagonal()).all():
            self._check_system(layout, H, g)
            factor = self._factor(layout, H)
        dx = factored_solve(factor, -g)
        if not np.isfinite(dx).all():
            self._check_system(layout, H, g)
            raise SolverError(f"step is not finite; {self._worst_key(layout, dx)}")
        if self.max_step is not None:
            worst = np.max(np.abs(dx)) if dx.size else 0.0
            if worst > self.max_step:
                dx = dx * (self.max_step / worst)
        return dx

    @staticmethod
    def _key_of_column(layout: StateLayout, col: int) -> str:
        i = int(np.searchsorted(layout.offsets, col, side="right") - 1)
        return f"key {key_name(layout.keys[i])}"

    def _worst_key(self, layout: StateLayout, dx: np.ndarray) -> str:
        bad = np.where(np.isfinite(dx), np.abs(dx), np.inf)
        return f"largest step at {self._key_of_column(layout, int(np.argmax(bad)))}"

    @staticmethod
    def _retract(layout: StateLayout, x: np.ndarray, dx: np.ndarray) -> np.ndarray:
        poses, pose_cols, points, point_cols = layout.pose_point_columns
        return retract_rows(x, dx, poses, pose_cols, points, point_cols)

    # ------------------------------------------------------------------ marginalization

    def _leaving(self, st: _State) -> tuple[list[int], list[int]]:
        poses = sorted(
            (k for k, kind in st.kinds.items() if kind is StateKind.POSE),
            key=lambda k: (st.pose_order[k], k),
        )
        landmarks = [
            k for k, kind in st.kinds.items() if kind is StateKind.POINT and k not in st.map_keys
        ]
        leave: set[int] = set()
        if self._lag is not None:
            leave.update(expired_by_lag(st.timestamps, self._lag))
        if self.max_poses is not None:
            leave.update(poses_over_count(poses, self.max_poses))
        if self.max_landmarks is not None:
            candidates = [k for k in landmarks if k not in st.held_out]
            with_prior = set(st.prior.keys) if st.prior is not None else set()
            leave.update(
                landmarks_over_count(
                    candidates,
                    st.last_seen,
                    st.entry_order,
                    with_prior,
                    leave,
                    self.max_landmarks,
                    self.min_old_landmarks,
                    self.old_landmark_rule,
                )
            )
        leaving_poses = [k for k in poses if k in leave]
        leaving_points = sorted(k for k in landmarks if k in leave)
        # a held-out landmark whose observing pose leaves leaves with it
        for f in st.factors.values() if st.held_out else ():
            if any(k in leave for k in f.keys):
                for k in f.keys:
                    if k in st.held_out and k not in leave:
                        leave.add(k)
                        leaving_points.append(k)
        return leaving_poses, leaving_points

    def _marginalize(self, st: _State, solved: _Solved | None = None) -> list[int]:
        """Fold the leaving states into the prior (``solved``: :meth:`_optimize`'s window).

        Returns the states marginalized for good. A landmark going to the map is folded like a
        leaving one but kept in ``x_R`` (and added to ``st.map_keys``); a map landmark beyond
        the budget is one more state of ``x_M`` (only the old prior has it).
        """
        leaving_poses, leaving_points = self._leaving(st)
        to_map: list[int] = []
        if self.map_size != 0:
            to_map, leaving_points, evicted = split_leaving(
                leaving_points,
                {k for k in leaving_points if k not in st.held_out},
                st.map_keys,
                st.last_seen,
                self.map_size,
            )
            leaving_points = leaving_points + evicted
        x_m = leaving_poses + leaving_points
        if not x_m and not to_map:
            if solved is not None:
                self._cache["kept"] = [
                    (g, np.ones(len(g.factors), dtype=bool)) for g in solved.groups
                ]
                self._cache["kept_layout"] = solved.layout
            return []
        drop = set(x_m).union(to_map)
        dropped_slots = [s for s, f in st.factors.items() if not drop.isdisjoint(f.keys)]
        dropped = [st.factors[s] for s in dropped_slots]
        # Jacobian points of the policy over the whole active window at the final estimate
        if solved is None:
            layout_all = self._solve_keys(st)
            groups = group_factors(self._solve_factors(st), layout_all, self._groups)
            labels = self._components(layout_all, groups)
            x_hat_all = layout_all.stack(st.estimate)
        else:
            layout_all, labels, x_hat_all, groups = solved
        # the dropped factors as rows of the solve's groups, if they are all there (a factor
        # on a held-out landmark is not)
        leaving = np.zeros(len(layout_all.keys), dtype=bool)
        leaving[[layout_all.index[k] for k in drop if k in layout_all.index]] = True
        dropped_rows = [leaving[g.node].any(axis=1) for g in groups]
        from_groups = list(zip(groups, dropped_rows, strict=True))
        if sum(int(m.sum()) for m in dropped_rows) != len(dropped):
            from_groups = []
        x_star_all = self._jacobian_points(st, layout_all, x_hat_all, labels)
        points = {
            k: x_star_all[i, : layout_all.kinds[i].dim] for i, k in enumerate(layout_all.keys)
        }
        for k in itertools.chain(st.held_out, st.map_keys):
            points[k] = st.estimate[k]
        new_prior, free_prior = self._fold_both(st, dropped, x_m, points, from_groups)
        if from_groups:
            self._cache["kept"] = [(g, ~m) for g, m in from_groups if not m.all()]
            self._cache["kept_layout"] = layout_all
        for s in dropped_slots:
            del st.factors[s]
        for k in x_m:
            st.marginalized[k] = st.kinds.pop(k)
            st.estimate.pop(k)
            st.timestamps.pop(k, None)
            st.pose_order.pop(k, None)
            st.last_seen.pop(k, None)
            st.entry_order.pop(k, None)
            st.held_out.discard(k)
            st.delta.pop(k, None)
            st.map_keys.discard(k)
        for k in to_map:
            st.map_keys.add(k)
            st.timestamps.pop(k, None)
            st.delta.pop(k, None)
        st.prior = new_prior
        st.prior_free = free_prior
        return x_m

    def _fold_both(
        self,
        st: _State,
        dropped: Sequence[PlanarFactor],
        x_m: Sequence[int],
        points: Mapping[int, np.ndarray],
        from_groups: Sequence[tuple[FactorGroup, np.ndarray]] = (),
    ) -> tuple[MarginalPrior | None, MarginalPrior | None]:
        """The new prior and its anchor-free copy (no ``PriorFactor`` terms, design page 3).

        Both are Schur complements of ``x_m`` over the same dropped factors. When both priors
        have the same states (the usual case) every dropped factor is linearized once and each
        prior sums its own subset (bitwise what two separate folds give). Without
        ``anchor_free_prior`` only the anchored prior is built (bitwise the same).
        ``from_groups``: the dropped factors as rows of the solve's groups (optional).
        """
        keys_with = _fold_keys(dropped, st.prior, x_m)
        if not self.anchor_free_prior:
            folded = self._fold(st, keys_with, dropped, points, [(None, st.prior)], from_groups)
            return folded[0], None
        others = [f for f in dropped if not isinstance(f, PriorFactor)]
        keys_free = _fold_keys(others, st.prior_free, x_m)
        if keys_with == keys_free:
            anchored, free = self._fold(
                st,
                keys_with,
                dropped,
                points,
                [(None, st.prior), (PriorFactor, st.prior_free)],
                from_groups,
            )
            return anchored, free
        return (
            self._fold(st, keys_with, dropped, points, [(None, st.prior)])[0],
            self._fold(st, keys_free, others, points, [(None, st.prior_free)])[0],
        )

    def _fold(
        self,
        st: _State,
        keys: tuple[tuple[int, ...], tuple[int, ...]],
        dropped: Sequence[PlanarFactor],
        points: Mapping[int, np.ndarray],
        outputs: Sequence[tuple[type[PlanarFactor] | None, MarginalPrior | None]],
        from_groups: Sequence[tuple[FactorGroup, np.ndarray]] = (),
    ) -> list[MarginalPrior]:
        """Schur complements of the states ``keys[0]`` onto ``keys[1]`` (paper eq. 21-23).

        One prior per ``(excluded factor type, old prior)`` of ``outputs``: the dropped factors
        (less those of the excluded type) and the old prior, linearized with residuals at the
        estimate and Jacobians at ``points``. Prior estimates of kept states come from the
        anchored chain (``st.prior``) if it has them, else from the current estimate.
        """
        x_m_here, x_r = keys
        layout = StateLayout(x_m_here + x_r, tuple(st.kinds[k] for k in x_m_here + x_r))
        x_hat = layout.stack(st.estimate)
        x_star = layout.stack(points)
        picks = [(g, rows) for g, rows in from_groups if rows.any()]
        groups = [g for g, _ in picks] if picks else group_factors(list(dropped), layout)
        masks = [
            [excluded is None or not issubclass(g.cls, excluded) for g in groups]
            for excluded, _ in outputs
        ]
        systems = (
            accumulate_row_subsets(picks, layout, x_hat, x_star, masks, local=False)
            if picks
            else accumulate_subsets(groups, layout, x_hat, x_star, masks, local=False)
        )
        n_m = int(sum(layout.dims[: len(x_m_here)]))
        prior_estimates = {}
        for k in x_r:
            if st.prior is not None and k in st.prior.prior_estimates:
                prior_estimates[k] = st.prior.prior_estimates[k]
            else:
                prior_estimates[k] = st.estimate[k].copy()
        out = []
        for (H, g, error), (_, old) in zip(systems, outputs, strict=True):
            if old is not None:
                error += old.add_to(H, g, layout, x_hat, local=False)
            A_p, b_p, dc = schur_complement(H, g, slice(n_m, layout.size), slice(0, n_m))
            out.append(
                MarginalPrior(
                    keys=x_r,
                    kinds=tuple(st.kinds[k] for k in x_r),
                    information=A_p,
                    gradient=b_p,
                    expansion_point={k: st.estimate[k].copy() for k in x_r},
                    prior_estimates=dict(prior_estimates),
                    constant=error + dc,
                )
            )
        return out

    # ------------------------------------------------------------------ estimates

    def calculateEstimate(self, keys: Iterable[int] | None = None) -> gtsam.Values:  # noqa: N802
        """The current estimate of all active states and map landmarks (or of the given keys)."""
        st = self._state
        out = gtsam.Values()
        for key in st.kinds if keys is None else [int(k) for k in keys]:
            _insert_value(out, key, st.kinds[self._require(key)], st.estimate[key])
        return out

    def _require_solved(self, key: int) -> int:
        """:meth:`_require`, and the state is in the solve (not held out)."""
        key = self._require(key)
        if key in self._state.held_out:
            raise UnknownKeyError(
                f"key {key_name(key)} is held out of the solve (not yet constrained)"
            )
        return key

    def _require(self, key: int) -> int:
        key = int(key)
        if key not in self._state.kinds:
            if key in self._state.marginalized:
                raise MarginalizedKeyError(f"key {key_name(key)} was marginalized")
            raise UnknownKeyError(f"key {key_name(key)} is not in the window")
        return key

    def calculateEstimatePose2(self, key: int) -> gtsam.Pose2:  # noqa: N802
        """The current estimate of a pose."""
        key = self._require(key)
        if self._state.kinds[key] is not StateKind.POSE:
            raise ValueTypeError(f"key {key_name(key)} is a point, not a Pose2")
        return gtsam.Pose2(*self._state.estimate[key])

    def calculateEstimatePoint2(self, key: int) -> np.ndarray:  # noqa: N802
        """The current estimate of a landmark."""
        key = self._require(key)
        if self._state.kinds[key] is not StateKind.POINT:
            raise ValueTypeError(f"key {key_name(key)} is a pose, not a Point2")
        return self._state.estimate[key].copy()

    def calculateEstimateVector(self, key: int) -> np.ndarray:  # noqa: N802
        """The current estimate as a vector (``[x, y, theta]`` or ``[x, y]``)."""
        return self._state.estimate[self._require(key)].copy()

    def getLinearizationPoint(self) -> gtsam.Values:  # noqa: N802
        """The point residuals are evaluated at: the current estimate."""
        return self.calculateEstimate()

    def jacobian_points(self) -> dict[int, np.ndarray]:
        """The policy's Jacobian points ``x*`` of the active states at the current estimate."""
        layout, _, _, x_star = self._window_system(anchor=True)
        return {k: x_star[i, : layout.kinds[i].dim].copy() for i, k in enumerate(layout.keys)}

    def prior_estimates(self) -> dict[int, np.ndarray]:
        """The prior estimates ``x_breve`` recorded in the marginal prior."""
        prior = self._state.prior
        return {} if prior is None else {k: v.copy() for k, v in prior.prior_estimates.items()}

    def marginal_prior(self) -> MarginalPrior | None:
        """The current marginal prior (read only), map landmarks included."""
        return self._state.prior

    def getFactors(self) -> gtsam.NonlinearFactorGraph:  # noqa: N802
        """The active factors (as CustomFactors), in the order of their indices."""
        graph = gtsam.NonlinearFactorGraph()
        for slot in sorted(self._state.factors):
            graph.push_back(self._state.factors[slot].as_gtsam())
        return graph

    def factor_indices(self) -> list[int]:
        """Indices (for ``factorsToRemove``) of the active factors, as in :meth:`getFactors`."""
        return sorted(self._state.factors)

    def getOrdering(self) -> gtsam.Ordering:  # noqa: N802
        """The order of the states in the solve (poses oldest first, then landmarks)."""
        ordering = gtsam.Ordering()
        for key in self._solve_keys(self._state).keys:
            ordering.push_back(key)
        return ordering

    def getDelta(self) -> gtsam.VectorValues:  # noqa: N802
        """The last Gauss-Newton step (local increments)."""
        out = gtsam.VectorValues()
        for key, d in self._state.delta.items():
            out.insert(key, d)
        return out

    def timestamps(self) -> dict[int, float]:
        """Timestamps of the active states."""
        return dict(self._state.timestamps)

    def smootherLag(self) -> float:  # noqa: N802
        """The time lag (``inf`` for a count-only window)."""
        return float("inf") if self._lag is None else self._lag

    def setSmootherLag(self, lag: float) -> None:  # noqa: N802
        """Change the time lag (takes effect at the next update)."""
        if not _is_nonnegative_number(lag):
            raise ConfigurationError(f"lag must be finite and >= 0, got {lag!r}")
        self._lag = float(lag)

    def params(self) -> gtsam.GaussNewtonParams | gtsam.LevenbergMarquardtParams:
        """The optimizer parameters."""
        return self._params

    def print(self, s: str = "") -> None:  # noqa: A003 - GTSAM's name
        """Print a summary of the window."""
        print(self.summary(s))

    def summary(self, s: str = "") -> str:
        """A one-paragraph description of the window."""
        st = self._state
        n_pose = sum(1 for k in st.kinds.values() if k is StateKind.POSE)
        return (
            f"{s}SlidingWindowSmoother({self.linearization.value}): {n_pose} poses, "
            f"{len(st.kinds) - n_pose} landmarks ({len(st.held_out)} held out), "
            f"{len(st.factors)} factors, prior on {0 if st.prior is None else len(st.prior.keys)} "
            f"states, {len(st.map_keys)} map landmarks, {len(st.marginalized)} marginalized"
        )

    def equals(self, other: Any, tol: float = 1e-9) -> bool:
        """Same configuration, same active keys and estimates within ``tol``."""
        if not isinstance(other, SlidingWindowSmoother):
            return False
        a, b = self._state, other._state
        if (self.linearization, self._lag, self.max_poses, self.max_landmarks, self.map_size) != (
            other.linearization,
            other._lag,
            other.max_poses,
            other.max_landmarks,
            other.map_size,
        ):
            return False
        if a.kinds != b.kinds or a.map_keys != b.map_keys or sorted(a.factors) != sorted(b.factors):
            return False
        return all(np.allclose(a.estimate[k], b.estimate[k], atol=tol, rtol=0) for k in a.estimate)

    def track(self, key: int) -> int:
        """How many times the landmark key was re-admitted after marginalization (0 at first)."""
        return self._state.tracks.get(int(key), 0)

    def active_keys(self) -> list[int]:
        """Keys of the states in the window (held-out landmarks included), ascending.

        Map landmarks are not in the window: see :meth:`map_keys`.
        """
        st = self._state
        return sorted(k for k in st.estimate if k not in st.map_keys)

    def map_keys(self) -> list[int]:
        """Map landmarks (states held only by the marginal prior), ascending."""
        return sorted(self._state.map_keys)

    def holds(self, key: int) -> bool:
        """Whether the smoother holds a state for ``key`` (window or map landmark).

        A factor on such a key needs no new value (a front end's question, design page 9).
        """
        return int(key) in self._state.kinds

    def held_out_keys(self) -> list[int]:
        """Landmarks waiting for enough measurements to enter the solve."""
        return sorted(self._state.held_out)

    def is_marginalized(self, key: int) -> bool:
        """Whether the key's state was marginalized for good (and not re-admitted).

        A map landmark is not marginalized (:meth:`map_keys`).
        """
        return int(key) in self._state.marginalized

    # ------------------------------------------------------------------ covariance, diagnostics

    def _window_system(
        self, *, anchor: bool
    ) -> tuple[StateLayout, np.ndarray, np.ndarray, np.ndarray]:
        if not anchor and not self.anchor_free_prior:
            raise ConfigurationError(
                "the anchor-free window (anchor=False) needs the anchor-free prior: construct "
                "the smoother with anchor_free_prior=True"
            )
        cache_key = f"system_{anchor}"
        if cache_key not in self._cache and anchor:
            kept_system = self._kept_system()
            if kept_system is not None:
                self._cache[cache_key] = kept_system
        if cache_key not in self._cache:
            st = self._state
            layout = self._solve_keys(st)
            factors = self._solve_factors(st)
            if not anchor:
                factors = [f for f in factors if not isinstance(f, PriorFactor)]
            groups = group_factors(factors, layout, self._groups if anchor else None)
            labels = self._components(layout, groups)
            x_hat = layout.stack(st.estimate)
            H, g, _, x_star = self._system(st, layout, groups, labels, x_hat, anchor=anchor)
            self._cache[cache_key] = (layout, H, g, x_star)
        return self._cache[cache_key]  # type: ignore[no-any-return]

    def _kept_system(self) -> tuple[StateLayout, np.ndarray, np.ndarray, np.ndarray] | None:
        """The anchored window system from the last solve's kept rows, without regrouping them.

        The kept factors touch no marginalized state, so they are linearized on the solve's
        layout (:func:`accumulate_rows`) and the window's rows and columns taken out; the same
        sums in the same order as linearizing ``kept`` regrouped for the window (bitwise).
        None where that does not apply (no solve to start from, robust or non-compiled groups,
        a degenerate geometry): the window is then grouped anew.
        """
        kept = self._cache.get("kept")
        solve_layout = self._cache.get("kept_layout")
        if kept is None or solve_layout is None:
            return None
        st = self._state
        layout = self._solve_keys(st)
        in_solve = solve_layout.nodes(np.array(layout.keys, dtype=np.int64))
        to_window = np.full(len(solve_layout.keys), -1, dtype=np.int64)
        to_window[in_solve] = np.arange(len(layout.keys))
        labels = self._components_of(layout, [to_window[g.node[rows]] for g, rows in kept])
        x_hat = layout.stack(st.estimate)
        x_star = self._jacobian_points(st, layout, x_hat, labels)
        solve_hat = np.zeros((len(solve_layout.keys), 3))
        solve_hat[in_solve] = x_hat
        solve_star = solve_hat
        if x_star is not x_hat:
            solve_star = np.zeros_like(solve_hat)
            solve_star[in_solve] = x_star
        summed = accumulate_rows(kept, solve_layout, solve_hat, solve_star, local=True)
        if summed is None:
            return None
        H_solve, g_solve, _ = summed
        cols = solve_layout.column_indices(layout.keys)
        H, g = H_solve[np.ix_(cols, cols)], g_solve[cols]
        prior = self._window_prior(st)
        if prior is not None:
            prior.add_to(H, g, layout, x_hat, local=True)
        return layout, H, g, x_star

    def window_hessian(self, anchor: bool = True) -> tuple[np.ndarray, list[int]]:
        """The Gauss-Newton Hessian of all active states, prior included, and its key order.

        In the solver's local increment coordinates, at the current estimate with the policy's
        Jacobian points; map landmarks are eliminated from the prior (its Schur complement onto
        the window, the marginal information of the active states). ``anchor=False`` uses the anchor-free copy of the prior chain and leaves
        out active ``PriorFactor`` s (design page section 3), so the nullspace can be measured.
        """
        layout, H, _, _ = self._window_system(anchor=anchor)
        return H.copy(), list(layout.keys)

    def nullspace_dimension(self, tol: float = 1e-10, anchor: bool = False) -> int:
        """Eigenvalues of the diagonally scaled window Hessian below ``tol`` times the largest."""
        eig = self.scaled_spectrum(anchor=anchor)
        return int(np.sum(eig < tol * eig[-1])) if eig.size else 0

    def scaled_spectrum(self, anchor: bool = False) -> np.ndarray:
        """Ascending eigenvalues of ``D^-1/2 H D^-1/2`` (``D = diag(H)``) of the window Hessian."""
        H, _ = self.window_hessian(anchor=anchor)
        d = np.sqrt(np.clip(np.diag(H), 1e-300, None))
        return np.linalg.eigvalsh(H / d[:, None] / d[None, :])

    def marginalCovariance(self, key: int) -> np.ndarray:  # noqa: N802
        """Marginal covariance of an active state in its tangent space at the current estimate.

        As ``gtsam.Marginals``: GTSAM's local frame for a ``Pose2``. The inverse of the window
        Hessian (prior + active terms, policy Jacobians), the basis of NEES.
        """
        key = self._require_solved(key)
        if key in self._state.map_keys:
            return self._map_covariances([key])[key]
        if "covariance" not in self._cache:
            layout, H, _, _ = self._window_system(anchor=True)
            cov = _inverse_columns(H, np.eye(layout.size))
            self._cache["covariance"] = (layout, 0.5 * (cov + cov.T))
        layout, cov = self._cache["covariance"]
        cols = layout.columns(key)
        return cov[cols, cols].copy()  # type: ignore[no-any-return]

    def marginal_covariances(self, keys: Iterable[int]) -> dict[int, np.ndarray]:
        """:meth:`marginalCovariance` of several states at once.

        The same blocks of ``H^-1``, solved for the columns of ``keys`` only (not for the whole
        window) unless the whole inverse is already at hand.
        """
        wanted = [self._require_solved(k) for k in keys]
        in_map = [k for k in wanted if k in self._state.map_keys]
        if in_map:
            from_map = self._map_covariances(in_map)
            rest = self.marginal_covariances(k for k in wanted if k not in from_map)
            return {k: from_map[k] if k in from_map else rest[k] for k in wanted}
        if "covariance" in self._cache or not wanted:
            return {key: self.marginalCovariance(key) for key in wanted}
        layout, H, _, _ = self._window_system(anchor=True)
        picked = layout.column_indices(wanted)
        rhs = np.zeros((layout.size, picked.size))
        rhs[picked, np.arange(picked.size)] = 1.0
        sol = _inverse_columns(H, rhs)[picked]
        out = {}
        start = 0
        for key in wanted:
            dim = self._state.kinds[key].dim
            block = sol[start : start + dim, start : start + dim]
            out[key] = 0.5 * (block + block.T)
            start += dim
        return out

    def _map_covariances(self, keys: Sequence[int]) -> dict[int, np.ndarray]:
        """Marginal covariances of map landmarks (:func:`.map.map_covariances`).

        Blocks of the inverse of the full (window + marginal prior) Hessian.
        """
        st = self._state
        self._window_prior(st)
        assert st.window_prior is not None
        layout, H, _, _ = self._window_system(anchor=True)
        cols = layout.column_indices(st.window_prior.prior.keys)

        def covariance_times(rhs: np.ndarray) -> np.ndarray:
            full = np.zeros((layout.size, rhs.shape[1]))
            full[cols] = rhs
            return _inverse_columns(H, full)[cols]

        try:
            return map_covariances(st.window_prior, st.estimate, keys, covariance_times)
        except np.linalg.LinAlgError as exc:
            raise SolverError("map block of the prior is singular: covariance undefined") from exc

    # ------------------------------------------------------------------ checkpoint

    def save(self, path: str | os.PathLike[str]) -> pathlib.Path:
        """Write the whole smoother to a versioned ``.npz`` + JSON checkpoint (no pickle).

        See :mod:`swf_gtsam.window.checkpoint` for the format. Raises ``CheckpointError`` if a
        factor or noise model cannot be saved exactly.
        """
        from swf_gtsam.window.checkpoint import save_smoother

        return save_smoother(self, path)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> SlidingWindowSmoother:
        """A smoother from :meth:`save`; it continues bit-identically.

        Raises ``CheckpointError`` for a corrupted, foreign or newer-version file.
        """
        from swf_gtsam.window.checkpoint import load_smoother

        return load_smoother(cls, path)  # type: ignore[no-any-return]

    def __deepcopy__(self, memo: dict[int, Any]) -> SlidingWindowSmoother:
        other = copy.copy(self)
        other._state = self._state.copy()
        other._cache = {}
        other._groups = GroupCache()
        return other


def _reactivated(map_keys: set[int], factors: Sequence[PlanarFactor]) -> list[int]:
    """The map landmarks that ``factors`` touch, ascending."""
    if not map_keys:
        return []
    return sorted({k for f in factors for k in f.keys if k in map_keys})


def _fold_keys(
    dropped: Sequence[PlanarFactor], old: MarginalPrior | None, x_m: Sequence[int]
) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The leaving states a fold eliminates and the states it keeps, in first-seen order."""
    involved = [k for f in dropped for k in f.keys]
    if old is not None:
        involved += list(old.keys)
    drop = set(x_m)
    present = set(involved)
    x_r = tuple(dict.fromkeys(k for k in involved if k not in drop))
    return tuple(k for k in x_m if k in present), x_r


def _inverse_columns(H: np.ndarray, rhs: np.ndarray) -> np.ndarray:
    """``H^-1 rhs`` for the window's covariance; ``SolverError`` if ``H`` is singular."""
    try:
        return cholesky_solve(H, rhs)
    except np.linalg.LinAlgError as exc:
        raise SolverError("window Hessian is singular: covariance undefined") from exc


def _damped(H: np.ndarray, lam: float) -> np.ndarray:
    """``H + lam I`` (Levenberg-Marquardt's damping, as GTSAM's without diagonal damping)."""
    out = H.copy()
    out.flat[:: H.shape[0] + 1] += lam
    return out


def _read_gtsam_value(values: gtsam.Values, key: int) -> tuple[StateKind, np.ndarray]:
    try:
        return StateKind.POSE, state_from_value(values.atPose2(key), StateKind.POSE, key)
    except RuntimeError:
        pass
    try:
        return StateKind.POINT, state_from_value(values.atPoint2(key), StateKind.POINT, key)
    except RuntimeError as exc:
        raise ValueTypeError(f"key {key_name(key)}: value is neither a Pose2 nor a Point2") from exc


def _insert_value(values: gtsam.Values, key: int, kind: StateKind, x: np.ndarray) -> None:
    if kind is StateKind.POSE:
        values.insert(key, gtsam.Pose2(*x))
    else:
        values.insert(key, np.asarray(x, dtype=float))


def _is_nonnegative_number(x: Any) -> bool:
    """A finite real number >= 0 (not a bool, not a params object)."""
    if isinstance(x, bool) or not isinstance(x, int | float | np.integer | np.floating):
        return False
    return bool(np.isfinite(x) and x >= 0.0)


_MAX_KEY = 2**64


def _is_key(key: Any) -> bool:
    """Whether ``key`` is a GTSAM key: an integer in ``[0, 2^64)`` (not a bool, not a float)."""
    return (
        not isinstance(key, bool)
        and isinstance(key, int | np.integer)
        and 0 <= int(key) < _MAX_KEY
    )


def _parse_key(key: Any, where: str) -> int:
    """A GTSAM key as an ``int``; ``ValueTypeError`` naming ``where`` for anything else."""
    if not _is_key(key):
        raise ValueTypeError(f"{where}: {key!r} is not a GTSAM key (an integer in [0, 2^64))")
    return int(key)


def _parse_factor_indices(indices: Any) -> list[int]:
    """``factorsToRemove`` as integers; ``FactorIndexError`` naming a bad entry."""
    try:
        items = list(indices)
    except TypeError as exc:
        raise FactorIndexError(
            f"factorsToRemove must be a sequence of indices, got {indices!r}"
        ) from exc
    out = []
    for i in items:
        if isinstance(i, bool) or not isinstance(i, int | np.integer):
            raise FactorIndexError(f"factorsToRemove: {i!r} is not a factor index")
        out.append(int(i))
    return out


def _check_factor(f: PlanarFactor) -> None:
    """A factor's measurement and noise are finite and well-shaped (also if mutated later)."""
    for name, value in f.parameters().items():
        if not np.isfinite(value).all():
            raise NonFiniteError(
                f"{f.describe()}: {name} is not finite: {np.asarray(value).tolist()}"
            )
    R = f.noise.sqrt_information
    if R.shape != (f.dim, f.dim) or not np.isfinite(R).all():
        raise NoiseModelError(
            f"{f.describe()}: square-root information must be finite {f.dim}x{f.dim}, got "
            f"{np.asarray(R).tolist()}"
        )
    for key in f.keys:
        if not _is_key(key):  # described only when it fails: describing costs more than checking
            _parse_key(key, f.describe())


def _check_finite_state(st: _State, when: str) -> None:
    """Divergence guard: every estimate and the marginal prior are finite."""
    if st.estimate and not np.isfinite(np.concatenate(list(st.estimate.values()))).all():
        for key, x in st.estimate.items():
            if not np.isfinite(x).all():
                raise SolverError(
                    f"estimate of key {key_name(key)} is not finite {when} (diverged)"
                )
    for prior in (st.prior, st.prior_free):
        if prior is not None and not (
            np.isfinite(prior.information).all() and np.isfinite(prior.gradient).all()
        ):
            bad = next(
                (k for k in prior.keys if not np.isfinite(prior.expansion_point[k]).all()),
                prior.keys[0] if prior.keys else 0,
            )
            raise SolverError(f"marginal prior is not finite {when} (near key {key_name(bad)})")
