"""The sliding-window smoother: a drop-in for ``gtsam.BatchFixedLagSmoother``.

Each :meth:`SlidingWindowSmoother.update` (design page sections 3-6):

1. validates everything it is given (nothing changes if anything is wrong;
   :mod:`swf_gtsam.window.admission`);
2. adds the factors and values; a landmark whose measurements do not yet fix it (e.g. one
   bearing) is held out of the solve until they do;
3. runs Gauss-Newton (or Levenberg-Marquardt, from the GTSAM params) over the window: marginal
   prior + active factors, residuals at the current estimate, Jacobians at the points the
   linearization policy picks before every iteration (:mod:`swf_gtsam.window.solver`,
   :mod:`swf_gtsam.window.policies`);
4. marginalizes what leaves the window (:mod:`swf_gtsam.window.selection`) into a new
   Schur-complement prior (:mod:`swf_gtsam.window.marginalization`) whose dropped terms are
   linearised at the policy's points, recording ``x_breve`` as the prior estimates.

If anything raises after the state was touched, the update is rolled back: the smoother is
exactly as it was before the call (:class:`~swf_gtsam.window.state.WindowState`).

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
import os
import pathlib
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import gtsam
import numpy as np

from swf_gtsam import value_types
from swf_gtsam.errors import (
    ConfigurationError,
    MarginalizedKeyError,
    SolverError,
    UnknownKeyError,
    ValueTypeError,
)
from swf_gtsam.factors.base import StateKind, key_name
from swf_gtsam.factors.gtsam_factor import bind_state_kinds
from swf_gtsam.window import admission, checkpoint, guard, marginalization, solver
from swf_gtsam.window.config import SmootherConfig, is_nonnegative_number
from swf_gtsam.window.diagnostics import WindowDiagnostics, scaled_spectrum
from swf_gtsam.window.groups import GroupCache
from swf_gtsam.window.gtsam_export import insert_value, prior_as_gtsam
from swf_gtsam.window.marginal_prior import MarginalPrior
from swf_gtsam.window.odometry_shortcut import odometry_only_pose
from swf_gtsam.window.policies import Linearization, policy_for
from swf_gtsam.window.selection import OldLandmarkRule
from swf_gtsam.window.solver import KeptRows, UpdateResult
from swf_gtsam.window.state import WindowState, check_finite_state

__all__ = ["SlidingWindowSmoother", "UpdateResult"]

#: The window keywords' defaults (a ``config=`` smoother takes none of them).
_KEYWORD_DEFAULTS = {
    "lag": None,
    "max_poses": None,
    "max_landmarks": None,
    "min_old_landmarks": 2,
    "old_landmark_rule": "with_prior",
    "linearization": "oc",
    "max_step": None,
    "max_update_step": None,
    "anchor_free_prior": False,
    "map_size": 0,
    "runaway_guard": False,
    "stop_on_predicted_decrease": False,
    "stop_on_model_agreement": False,
    "skip_solve_for_odometry": False,
    "carry_lambda": False,
}
_NUMERICAL_FAILURES = (np.linalg.LinAlgError, FloatingPointError, ZeroDivisionError, OverflowError)


class SlidingWindowSmoother:
    """Fixed-lag smoother for planar SLAM with std / PL / OC linearization.

    Built from a :class:`~swf_gtsam.window.config.SmootherConfig` (``config=``) or, as
    ``gtsam.BatchFixedLagSmoother``, from a lag and GTSAM optimizer params plus the window
    keywords (the fields of the same name in ``SmootherConfig``, which documents them):

    ``SlidingWindowSmoother()`` is GTSAM's default: lag 0, LM with default parameters.

    Args:
        lag: time window (GTSAM's rule: states older than newest timestamp - lag leave);
            None without ``max_poses``: 0, as GTSAM's. Under a lag every pose needs a
            timestamp; a landmark may come without one and then never leaves by the lag (as
            in GTSAM, which marginalizes no key without a timestamp), only by
            ``max_landmarks``.
        params: ``gtsam.GaussNewtonParams`` or ``gtsam.LevenbergMarquardtParams``; iteration
            limit and tolerances are read from it when the smoother is built. Default:
            ``LevenbergMarquardtParams()``, as ``gtsam.BatchFixedLagSmoother``. LM damps a
            weakly anchored or gauge-free window through, as GTSAM's; a state that no factor
            touches raises ``SolverError`` (an under-determined new landmark is held out).
        max_poses, max_landmarks, min_old_landmarks, old_landmark_rule, linearization,
        max_step, max_update_step, anchor_free_prior, map_size, runaway_guard,
        stop_on_predicted_decrease, stop_on_model_agreement, skip_solve_for_odometry,
        carry_lambda: see
            :class:`SmootherConfig`.
        config: the whole configuration instead of the arguments above.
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
        max_update_step: float | None = None,
        anchor_free_prior: bool = False,
        map_size: int | None = 0,
        runaway_guard: bool = False,
        stop_on_predicted_decrease: bool = False,
        stop_on_model_agreement: bool = False,
        skip_solve_for_odometry: bool = False,
        carry_lambda: bool = False,
        config: SmootherConfig | None = None,
    ) -> None:
        window = {
            "lag": lag,
            "max_poses": max_poses,
            "max_landmarks": max_landmarks,
            "min_old_landmarks": min_old_landmarks,
            "old_landmark_rule": old_landmark_rule,
            "linearization": linearization,
            "max_step": max_step,
            "max_update_step": max_update_step,
            "anchor_free_prior": anchor_free_prior,
            "map_size": map_size,
            "runaway_guard": runaway_guard,
            "stop_on_predicted_decrease": stop_on_predicted_decrease,
            "stop_on_model_agreement": stop_on_model_agreement,
            "skip_solve_for_odometry": skip_solve_for_odometry,
            "carry_lambda": carry_lambda,
        }
        if config is None:
            if lag is None and max_poses is None:
                window["lag"] = 0.0  # GTSAM's default constructor: smootherLag 0
            config = SmootherConfig.from_gtsam_params(params, **window)
        elif params is not None or window != _KEYWORD_DEFAULTS:
            raise ConfigurationError("give either config or the lag / params / window keywords")
        elif not isinstance(config, SmootherConfig):
            raise ConfigurationError(f"config must be a SmootherConfig, got {config!r}")
        self.config = config
        self._state = WindowState()
        # the active factors as rows of the last solve's groups (derived data, see KeptRows)
        self._kept: KeptRows | None = None
        self._diagnosis: WindowDiagnostics | None = None
        # whether the last update's solve converged (skip_solve_for_odometry's precondition)
        self._converged = False
        # the lambda the last update's solve ended with (carry_lambda's start; None: none)
        self._lambda_final: float | None = None
        # stacked factor parameters reused across updates (derived data, keyed by identity)
        self._groups = GroupCache()

    @classmethod
    def from_state(cls, config: SmootherConfig, state: WindowState) -> SlidingWindowSmoother:
        """A smoother with ``config`` that continues from ``state`` (taken, not copied)."""
        smoother = cls(config=config)
        smoother._state = state
        return smoother

    # -- configuration (read-only views of ``config``) -----------------------------------

    @property
    def state(self) -> WindowState:
        """The window's state (read it; writing it bypasses every check)."""
        return self._state

    @property
    def kept_rows(self) -> KeptRows | None:
        """The active factors as rows of the last solve's groups (derived data, read only).

        The next update and the diagnostics start from them instead of regrouping; None
        before the first update, after a failed one or when they could not be read off.
        """
        return self._kept

    @property
    def linearization(self) -> Linearization:
        """The linearization policy's name."""
        return self.config.linearization

    @property
    def max_poses(self) -> int | None:
        """Poses kept at most (None: no count window)."""
        return self.config.max_poses

    @property
    def max_landmarks(self) -> int | None:
        """Active landmarks at most."""
        return self.config.max_landmarks

    @property
    def min_old_landmarks(self) -> int:
        """Old landmarks that stay when landmarks must go."""
        return self.config.min_old_landmarks

    @property
    def old_landmark_rule(self) -> OldLandmarkRule:
        """Which old landmarks stay."""
        return self.config.old_landmark_rule

    @property
    def max_step(self) -> float | None:
        """The step limit per iteration (m / rad), or None."""
        return self.config.max_step

    @property
    def anchor_free_prior(self) -> bool:
        """Whether the anchor-free copy of the prior is kept."""
        return self.config.anchor_free_prior

    @property
    def map_size(self) -> int | None:
        """Map landmarks kept at most (0: none; None: no limit)."""
        return self.config.map_size

    @property
    def runaway_guard(self) -> bool:
        """Whether runaway landmarks are taken out (:mod:`~swf_gtsam.window.guard`)."""
        return self.config.runaway_guard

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
        factors = admission.parse_factors(newFactors)
        values = admission.parse_values(newTheta)
        bind_state_kinds(factors, values, self._state.kinds, self._state.estimate)
        stamps = admission.parse_timestamps(timestamps)
        remove = admission.parse_factor_indices(factorsToRemove)
        config, policy = self.config, policy_for(self.config.linearization)
        saved = self._state
        work = saved.begin()
        kept = None if remove else self._kept
        converged_before = self._converged
        lambda_start = self._lambda_final if config.carry_lambda and converged_before else None
        held_out_before = set(work.held_out) if config.skip_solve_for_odometry else set()
        # the last solve's record, which the odometry shortcut and carry_lambda read: a
        # rejected update puts it back with the state
        last_solve = (self._kept, self._converged, self._lambda_final)
        # derived data describes the work state from here on
        self._kept, self._diagnosis, self._converged = None, None, False
        self._lambda_final = None
        try:
            self._state = work
            offsets = admission.admit(
                work, factors, values, stamps, remove, timestamps_required=config.lag is not None
            )
            slots = set(work.factors)
            start = dict(work.estimate) if config.runaway_guard else {}
            self._check_value_types(values)  # after admission's type checks (rolled back)
            shortcut = None
            if config.skip_solve_for_odometry and kept is not None and converged_before:
                shortcut = odometry_only_pose(work, factors, values, offsets, held_out_before)
                if shortcut is not None:
                    work.estimate[shortcut[0]] = shortcut[1]
            result, solved = solver.optimize(
                config, policy, work, self._groups, kept, factors,
                skip_solve=shortcut is not None, lambda_start=lambda_start,
                added_pose=None if shortcut is None else shortcut[0],
            )  # fmt: skip
            if result.dropped_keys:
                result, solved = self._drop_runaways(work, result, start)
            if shortcut is None:
                check_finite_state(work, "after the solve")
            else:
                # the skipped solve wrote the new pose alone; every other estimate and the
                # priors passed the last update's checks and were not written since
                check_finite_state(work, "after the solve", keys=(shortcut[0],), priors=False)
            # the landmarks the fold moves to the map are in the solve (not held out); without
            # a solve the map is compared as a whole
            in_map = set(work.map_keys) if solved is None else None
            pending = set(work.held_out)
            gone, self._kept = marginalization.marginalize(
                config, policy, work, solved, self._groups
            )
            result.marginalized_keys = tuple(gone)
            result.deleted_factor_indices = (*remove, *sorted(slots.difference(work.factors)))
            result.expired_pending_keys = tuple(k for k in gone if k in pending)
            if gone and work.prior is not None and work.prior.keys:
                result.marginal_factor_indices = (len(work.factors),)
            check_finite_state(work, "after marginalization", estimates=False)
            result.held_out_keys = tuple(sorted(work.held_out))
            result.map_entered_keys = tuple(
                sorted(work.map_keys - in_map)
                if in_map is not None
                else sorted(k for k in solved.layout.keys if k in work.map_keys)  # type: ignore[union-attr]
            )
            result.reactivated_keys = tuple(sorted(offsets))
            result.reactivated_prior_offsets = offsets
        except _NUMERICAL_FAILURES as exc:
            self._abort(saved, last_solve)
            raise SolverError(
                f"numerical failure in the solve ({type(exc).__name__}: {exc}); update rolled back"
            ) from exc
        except BaseException:
            self._abort(saved, last_solve)
            raise
        work.commit()
        self._converged = result.converged
        self._lambda_final = result.lambda_final
        return result

    def _drop_runaways(
        self, work: WindowState, result: UpdateResult, start: Mapping[int, np.ndarray]
    ) -> tuple[UpdateResult, solver.Solved | None]:
        """Take the runaways of ``result`` out of ``work`` and solve again, until none is left.

        Each new solve starts from ``start``, the estimates before this update's solve (the
        runaway may have dragged the other states). The iteration counts add up;
        ``dropped_keys`` lists every landmark dropped in this update.
        """
        config, policy = self.config, policy_for(self.config.linearization)
        dropped: list[int] = []
        iterations = steps = 0
        solved: solver.Solved | None = None
        while result.dropped_keys:
            guard.drop_landmarks(work, result.dropped_keys)
            dropped.extend(result.dropped_keys)
            iterations += result.iterations
            steps += result.intermediate_steps
            for key in work.estimate:
                work.estimate[key] = start[key]
            result, solved = solver.optimize(config, policy, work, self._groups)
        result.iterations += iterations
        result.intermediate_steps += steps
        result.dropped_keys = tuple(sorted(dropped))
        return result, solved

    def _check_value_types(self, values: Mapping[int, tuple[StateKind, np.ndarray]]) -> None:
        """``ConfigurationError`` for a value type the configuration cannot hold.

        ``inv``'s coordinates are planar (``planar_only`` policies), and map landmarks are
        planar (the map's back-substitution is additive): both refuse a ``Pose3``, ``Rot3``, ...
        A ``Unit3`` needs ``std`` (:mod:`swf_gtsam.value_types`: the sphere has no global chart).
        """
        other = next(((k, kind) for k, (kind, _) in values.items() if not kind.planar), None)
        if other is None:
            return
        key, kind = other
        if policy_for(self.config.linearization).planar_only:
            raise ConfigurationError(
                f"key {key_name(key)}: a {kind.value} value needs linearization 'std', 'pl' "
                f"(FEJ) or 'oc'; {self.config.linearization.value!r} is defined for Pose2 / "
                "Point2 states only"
            )
        if self.config.map_size != 0:
            raise ConfigurationError(
                f"key {key_name(key)}: a {kind.value} value needs map_size=0 (map landmarks "
                "are Point2 only)"
            )
        direction = next((k for k, (kd, _) in values.items() if kd is StateKind.UNIT3), None)
        if direction is not None and self.config.linearization is not Linearization.STD:
            raise ConfigurationError(  # no global chart on the sphere (value_types docstring)
                f"key {key_name(direction)}: a unit3 value needs linearization 'std' (Jacobians "
                f"at the estimate); {self.config.linearization.value!r} takes them elsewhere"
            )

    def _abort(
        self, saved: WindowState, last_solve: tuple[KeptRows | None, bool, float | None]
    ) -> None:
        """Roll back to ``saved`` (the state before the update) and its solve's record.

        ``last_solve``: the kept rows, the convergence and the final lambda of the last solve
        before the update, which describe ``saved`` again.
        """
        saved.rollback()
        self._state = saved
        self._kept, self._converged, self._lambda_final = last_solve
        self._diagnosis = None

    # ------------------------------------------------------------------ estimates

    def calculateEstimate(self, keys: Iterable[int] | None = None) -> gtsam.Values:  # noqa: N802
        """The current estimate of all active states and map landmarks (or of the given keys)."""
        st = self._state
        out = gtsam.Values()
        for key in st.kinds if keys is None else [int(k) for k in keys]:
            insert_value(out, key, st.kinds[self._require(key)], st.estimate[key])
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
        return self._estimate_as(key, StateKind.POSE)

    def calculateEstimatePoint2(self, key: int) -> np.ndarray:  # noqa: N802
        """The current estimate of a landmark."""
        return self._estimate_as(key, StateKind.POINT)  # type: ignore[no-any-return]

    def _estimate_as(self, key: int, kind: StateKind) -> Any:
        key = self._require(key)
        have = self._state.kinds[key]
        if have is not kind:
            raise ValueTypeError(f"key {key_name(key)} is a {have.value}, not a {kind.value}")
        value = value_types.to_gtsam(kind, self._state.estimate[key])
        return value.copy() if isinstance(value, np.ndarray) else value  # never a view

    def calculateEstimatePose3(self, key: int) -> gtsam.Pose3:  # noqa: N802
        """The current estimate of a ``Pose3``."""
        return self._estimate_as(key, StateKind.POSE3)

    def calculateEstimatePoint3(self, key: int) -> np.ndarray:  # noqa: N802
        """The current estimate of a ``Point3``."""
        return self._estimate_as(key, StateKind.POINT3)  # type: ignore[no-any-return]

    def calculateEstimateRot2(self, key: int) -> gtsam.Rot2:  # noqa: N802
        """The current estimate of a ``Rot2``."""
        return self._estimate_as(key, StateKind.ROT2)

    def calculateEstimateRot3(self, key: int) -> gtsam.Rot3:  # noqa: N802
        """The current estimate of a ``Rot3``."""
        return self._estimate_as(key, StateKind.ROT3)

    def calculateEstimateSO3(self, key: int) -> gtsam.SO3:  # noqa: N802
        """The current estimate of an ``SO3``."""
        return self._estimate_as(key, StateKind.SO3)

    def calculateEstimateNavState(self, key: int) -> gtsam.NavState:  # noqa: N802
        """The current estimate of a ``NavState``."""
        return self._estimate_as(key, StateKind.NAVSTATE)

    def calculateEstimateDouble(self, key: int) -> float:  # noqa: N802
        """The current estimate of a ``double``."""
        return self._estimate_as(key, StateKind.DOUBLE)  # type: ignore[no-any-return]

    def calculateEstimateConstantBias(self, key: int) -> gtsam.imuBias.ConstantBias:  # noqa: N802
        """The current estimate of an ``imuBias.ConstantBias``."""
        return self._estimate_as(key, StateKind.BIAS)

    def calculateEstimateVector(self, key: int) -> np.ndarray:  # noqa: N802
        """The current estimate as stored (``[x, y, theta]``, ``[x, y]``, a vector, ...).

        A ``Pose3`` as ``[R row-major, t]``, a ``Rot3`` as ``R`` row-major.
        """
        return self._state.estimate[self._require(key)].copy()

    def getLinearizationPoint(self) -> gtsam.Values:  # noqa: N802
        """The point residuals are evaluated at: the current estimate."""
        return self.calculateEstimate()

    def jacobian_points(self) -> dict[int, np.ndarray]:
        """The policy's Jacobian points ``x*`` of the active states at the current estimate."""
        return self._diagnostics().jacobian_points()

    def prior_estimates(self) -> dict[int, np.ndarray]:
        """The prior estimates ``x_breve`` recorded in the marginal prior."""
        prior = self._state.prior
        return {} if prior is None else {k: v.copy() for k, v in prior.prior_estimates.items()}

    def marginal_prior(self) -> MarginalPrior | None:
        """The current marginal prior (read only), map landmarks included."""
        return self._state.prior

    def getFactors(self) -> gtsam.NonlinearFactorGraph:  # noqa: N802
        """The active factors (as CustomFactors) in the order of their indices, then the prior.

        The marginal prior, if there is one, comes last as a ``gtsam.LinearContainerFactor``
        expanded at the current estimate (:func:`~swf_gtsam.window.gtsam_export.prior_as_gtsam`):
        at :meth:`calculateEstimate` its error, gradient and Hessian are the window's. So for
        ``std`` (every Jacobian at the current estimate) ``gtsam.Marginals(getFactors(),
        calculateEstimate())`` is :meth:`marginalCovariance`. For ``pl`` / ``oc`` GTSAM
        linearizes the active factors at the current estimate, not at the policy's Jacobian
        points, so it gives the std-linearized covariance of the same window and prior, not
        the policy's. The container is not a removable factor (:meth:`factor_indices` lists
        the active factors only).
        """
        st = self._state
        graph = gtsam.NonlinearFactorGraph()
        for slot in sorted(st.factors):
            graph.push_back(st.factors[slot].as_gtsam())
        if st.prior is not None and st.prior.keys:
            graph.push_back(prior_as_gtsam(st.prior, st.estimate))
        return graph

    def factor_indices(self) -> list[int]:
        """Indices (for ``factorsToRemove``) of the active factors, as in :meth:`getFactors`."""
        return sorted(self._state.factors)

    def getOrdering(self) -> gtsam.Ordering:  # noqa: N802
        """The order of the states in the solve (poses oldest first, then landmarks)."""
        ordering = gtsam.Ordering()
        for key in self._state.solve_layout().keys:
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
        return float("inf") if self.config.lag is None else self.config.lag

    def setSmootherLag(self, lag: float) -> None:  # noqa: N802
        """Change the time lag (takes effect at the next update)."""
        if not is_nonnegative_number(lag):
            raise ConfigurationError(f"lag must be finite and >= 0, got {lag!r}")
        self.config = self.config.replace(lag=float(lag))

    def params(self) -> gtsam.GaussNewtonParams | gtsam.LevenbergMarquardtParams:
        """The optimizer parameters (a new GTSAM object with the config's settings)."""
        return self.config.gtsam_params()

    def print(self, s: str = "") -> None:  # noqa: A003 - GTSAM's name
        """Print a summary of the window."""
        print(self.summary(s))

    def summary(self, s: str = "") -> str:
        """A one-paragraph description of the window."""
        st = self._state
        n_pose = sum(1 for k in st.kinds.values() if k.is_pose)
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
        a, b = self._state, other.state
        mine, theirs = self.config, other.config
        if (mine.linearization, mine.lag, mine.max_poses, mine.max_landmarks, mine.map_size) != (
            theirs.linearization,
            theirs.lag,
            theirs.max_poses,
            theirs.max_landmarks,
            theirs.map_size,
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

    def _diagnostics(self) -> WindowDiagnostics:
        if self._diagnosis is None:
            self._diagnosis = WindowDiagnostics(
                policy_for(self.config.linearization),
                self._state,
                self._groups,
                self._kept,
                anchor_free_prior=self.config.anchor_free_prior,
            )
        return self._diagnosis

    def window_hessian(self, anchor: bool = True) -> tuple[np.ndarray, list[int]]:
        """The Gauss-Newton Hessian of all active states, prior included, and its key order.

        In the solver's local increment coordinates, at the current estimate with the policy's
        Jacobian points; map landmarks are eliminated from the prior (its Schur complement onto
        the window, the marginal information of the active states). ``anchor=False`` uses the
        anchor-free copy of the prior chain and leaves out active ``PriorFactor`` s (design page
        section 3), so the nullspace can be measured.
        """
        return self._diagnostics().hessian(anchor=anchor)

    def nullspace_dimension(self, tol: float = 1e-10, anchor: bool = False) -> int:
        """Eigenvalues of the diagonally scaled window Hessian below ``tol`` times the largest."""
        eig = self.scaled_spectrum(anchor=anchor)
        return int(np.sum(eig < tol * eig[-1])) if eig.size else 0

    def scaled_spectrum(self, anchor: bool = False) -> np.ndarray:
        """Ascending eigenvalues of ``D^-1/2 H D^-1/2`` (``D = diag(H)``) of the window Hessian."""
        return scaled_spectrum(self.window_hessian(anchor=anchor)[0])

    def marginalCovariance(self, key: int) -> np.ndarray:  # noqa: N802
        """Marginal covariance of an active state in its tangent space at the current estimate.

        As ``gtsam.Marginals``: GTSAM's local frame for a ``Pose2``. The inverse of the window
        Hessian (prior + active terms, policy Jacobians), the basis of NEES.
        """
        return self._diagnostics().covariance(self._require_solved(key))

    def marginal_covariances(self, keys: Iterable[int]) -> dict[int, np.ndarray]:
        """:meth:`marginalCovariance` of several states at once.

        The same blocks of ``H^-1``, solved for the columns of ``keys`` only (not for the whole
        window) unless the whole inverse is already at hand.
        """
        wanted = [self._require_solved(k) for k in keys]
        return self._diagnostics().covariances(wanted)

    # ------------------------------------------------------------------ checkpoint

    def save(self, path: str | os.PathLike[str]) -> pathlib.Path:
        """Write the whole smoother to a versioned ``.npz`` + JSON checkpoint (no pickle).

        See :mod:`swf_gtsam.window.checkpoint` for the format. Raises ``CheckpointError`` if a
        factor or noise model cannot be saved exactly.
        """
        solve = checkpoint.SolveRecord(self._converged, self._kept is not None, self._lambda_final)
        return checkpoint.save_checkpoint(path, self.config, self._state, solve)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> SlidingWindowSmoother:
        """A smoother from :meth:`save`; it continues bit-identically.

        With whether the last solve converged, the lambda it ended with and its kept rows
        (rebuilt from the state), as the saved smoother had them. Raises ``CheckpointError`` for
        a corrupted, foreign or newer-version file.
        """
        config, state, solve = checkpoint.restore_checkpoint(path)
        smoother = cls.from_state(config, state)
        smoother._converged = solve.converged
        smoother._lambda_final = solve.lambda_final
        if solve.kept_rows:
            smoother._kept = checkpoint.rebuild_kept_rows(state, smoother._groups)
        return smoother

    def __deepcopy__(self, memo: dict[int, Any]) -> SlidingWindowSmoother:
        """A copy that continues as this smoother would, bit for bit.

        The state is copied; whether the last solve converged and the lambda it ended with are
        kept, and the kept rows rebuilt from the copied state as :meth:`load` does
        (:func:`~swf_gtsam.window.checkpoint.rebuild_kept_rows`). Caches start empty.
        """
        other = copy.copy(self)
        other._state = self._state.copy()
        other._diagnosis = None
        other._groups = GroupCache()
        if self._kept is not None:
            other._kept = checkpoint.rebuild_kept_rows(other._state, other._groups)
        return other
