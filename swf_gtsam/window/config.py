"""Every knob of the sliding window and its solver, in one frozen value.

:class:`SmootherConfig` is what a :class:`~swf_gtsam.window.smoother.SlidingWindowSmoother` is
built from, what the experiment runner hands it, what the CLI options fill in and what a
checkpoint header stores (:meth:`SmootherConfig.to_dict` is the header's ``config`` object).
Names are Enums, not strings; a string is accepted and converted (``ConfigurationError`` names
a bad one). The defaults are those of ``gtsam.BatchFixedLagSmoother``: no window size (give
``lag`` or ``max_poses``), Levenberg-Marquardt with GTSAM's default parameters.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from enum import Enum
from typing import Any

import gtsam
import numpy as np

from swf_gtsam.errors import ConfigurationError
from swf_gtsam.window.map import parse_map_size
from swf_gtsam.window.policies import Linearization, parse_linearization
from swf_gtsam.window.selection import OldLandmarkRule, parse_old_landmark_rule

__all__ = ["Solver", "parse_solver", "SmootherConfig", "SOLVER_SWITCHES", "INV_MAX_UPDATE_STEP"]

GtsamParams = gtsam.GaussNewtonParams | gtsam.LevenbergMarquardtParams


class Solver(str, Enum):
    """The window's nonlinear solver (:mod:`swf_gtsam.window.solver`)."""

    #: Gauss-Newton (the design page's and the paper's choice).
    GN = "gn"
    #: Levenberg-Marquardt: a step is kept only if it lowers the error.
    LM = "lm"


def parse_solver(value: Solver | str) -> Solver:
    """A :class:`Solver` from its name; ``ConfigurationError`` naming a bad one."""
    try:
        return Solver(value)
    except ValueError as exc:
        raise ConfigurationError(f"solver must be 'gn' or 'lm', got {value!r}") from exc


_DEFAULT_LM = gtsam.LevenbergMarquardtParams()

#: ``inv``'s cap on one update's change of any position (m) / heading (rad) when
#: ``SmootherConfig.max_update_step`` is None. Chosen on simulated seeds 50-69 with the map
#: kept, by a rule written down before the last candidates finished (0.25 / 0.5 / 1.0: landmark
#: NEES 1.13 / 1.11 / 1.21 x the batch MAP's, 11% / 4.5% / 1.1% of the updates capped), then
#: measured on the other seeds (``benchmarks/results/README.md``, "inv with a per-update
#: correction cap").
INV_MAX_UPDATE_STEP = 0.5

#: The per-step work switches of :class:`SmootherConfig` (booleans, off by default).
SOLVER_SWITCHES = (
    "stop_on_predicted_decrease",
    "stop_on_model_agreement",
    "skip_solve_for_odometry",
    "carry_lambda",
)


@dataclass(frozen=True)
class SmootherConfig:
    """The window and its solver (design page sections 3-8).

    Window (which states leave, :mod:`swf_gtsam.window.selection`):
        lag: time window (GTSAM's rule: states older than newest timestamp - lag leave).
        max_poses: count window (the paper): keep the newest ``max_poses`` poses (>= 2).
        max_landmarks: keep at most this many active landmarks (least recently seen leave).
        min_old_landmarks: old landmarks that stay when landmarks must go (section 8).
        old_landmark_rule: which old landmarks stay (:class:`OldLandmarkRule`).
        linearization: the Jacobian points of the active terms (:class:`Linearization`).
        anchor_free_prior: also keep the anchor-free copy of the marginal prior (section 3:
            the same chain without ``PriorFactor`` terms), which the nullspace diagnostics
            need. It costs a second Schur complement per marginalization, changes no estimate.
        map_size: map landmarks kept at most (design page section 9, :mod:`swf_gtsam.window.map`;
            ``0``: none, the paper's window and ``gtsam.BatchFixedLagSmoother``'s behaviour,
            bit for bit; ``None``: no limit). A landmark that the cap, the old-landmark rule or
            the time lag would marginalize becomes a map landmark instead: a state held only by
            the marginal prior (its factors are folded into the prior as before), not counted
            by ``max_landmarks``. A factor on a map landmark re-activates it (same key, same
            estimate; a value for it is a ``DuplicateKeyError``); in time-lag mode it takes the
            timestamp given in that update, else the newest timestamp of the poses of its new
            factors. Beyond the budget the least recently seen map landmark is marginalized
            for good (a later sighting then starts a new track). Held-out landmarks and poses
            are never kept.
        runaway_guard: take a landmark that runs away out of the window with its factors
            (:mod:`swf_gtsam.window.guard`: its step hits ``max_step`` or its whitened
            residuals fail a 0.999 chi-square gate in 3 consecutive iterations of a solve),
            marginalize it out of the prior, solve again from the estimates before the
            update, and name it in ``UpdateResult.dropped_keys``; its key may come back with a
            new value as a new track. Off by default: a drop-in never drops a user's factors.

    Solver (:mod:`swf_gtsam.window.solver`; the names of GTSAM's optimizer parameters):
        solver: Gauss-Newton or Levenberg-Marquardt (:class:`Solver`).
        max_step: if set, no position moves more than this (m) in one iteration, and no
            heading more than ``max_step`` rad; per state: a state over it is scaled down
            alone, the others keep their full steps (:func:`~swf_gtsam.window.solver.
            limit_step_per_state`).
        max_update_step: if set, no position moves more than this (m), and no heading more
            than this (rad), over one update's iterations: the additive change ``x - x_0`` of
            the solve's states from where the update started (headings wrapped; design page
            section 10: limits act on the additive change, also in ``inv``'s chart). A trial
            step that would take a state beyond it is scaled down as a whole (a trust region
            in the max norm of the accumulated change; the step's direction is kept), and once
            such a step is accepted the solve ends there unconverged (``UpdateResult.stop_rule``
            ``"max_update_step"``); the next update continues from it
            (:func:`~swf_gtsam.window.solver.cap_update_step`). Map landmarks outside the solve
            follow by back-substitution, uncapped. None (the default) takes the policy's cap
            (:attr:`update_step_cap`): :data:`INV_MAX_UPDATE_STEP` for ``inv``, none for std /
            PL / OC; ``math.inf`` is no cap for any policy.
        max_iterations, relative_error_tol, absolute_error_tol, error_tol: as GTSAM's
            ``NonlinearOptimizerParams`` (``error_tol`` is carried, not used).
        lambda_initial, lambda_factor, lambda_upper_bound: LM's damping schedule;
        lambda_lower_bound, diagonal_damping, use_fixed_lambda_factor: carried into
            :meth:`gtsam_params` (the solver damps with ``lambda I``).

    Per-step work (off by default: each moves results at the level of
    ``relative_error_tol``, so every recorded result stays bitwise as it was; the measurements
    are in ``benchmarks/results/README.md``, "Solver stopping rules and the odometry step"):
        stop_on_predicted_decrease: before a trial step is evaluated, stop the solve if the
            decrease the quadratic model predicts for it (``-g.dx - 1/2 dx.H.dx``,
            :func:`~swf_gtsam.window.solver.predicted_decrease`, free once ``dx`` is solved)
            is at most ``relative_error_tol * error``; the step is not taken. The trial GTSAM's
            convergence test would judge converged (accepted, relative decrease below the
            tolerance) or end the lambda search on (rejected, error change below it) is then
            not evaluated, nor are the damped retries of a near-converged rejected step:
            measured, most rejected LM trials are such final trials whose error rises by
            rounding noise. Differs from GTSAM where the model is wrong by more than the
            tolerance about that last step.
        stop_on_model_agreement: after an accepted step that no ``max_step`` limit shortened,
            taken with lambda at most ``lambda_initial`` (a Gauss-Newton step up to negligible
            damping), stop if its actual decrease agrees with the predicted one within
            ``relative_error_tol * error``. Near a minimum the model's error after a full
            Gauss-Newton step is third order in the step, the decrease still available after
            it fourth order (the remaining gradient is second order), so agreement within the
            tolerance says the next step would decrease by less than it: the system at the new
            estimate is not built and the final near-zero trial not solved. A heuristic bound,
            not GTSAM's test; measured against GTSAM's LM minimum in the results README.
        skip_solve_for_odometry: an update that brings exactly one ``OdometryFactor`` from a
            pose in the solve to a new pose (its only value), nothing removed, no landmark
            re-activated, after an update whose solve converged, is not solved: the new pose
            is composed from the odometry (zero residual) and every other state keeps its
            estimate (:mod:`~swf_gtsam.window.odometry_shortcut`, which gives the argument for
            std, PL, OC and ``inv``). ``UpdateResult.solve_skipped`` says when. Whether the
            last solve converged is saved in a checkpoint (format version >= 5) and kept by a
            copy; a loaded older file does not know it and solves its first odometry step, so
            that run can differ from an uninterrupted one at the tolerance's level.
        carry_lambda: with LM, an update's solve starts its damping at the lambda the last
            update's solve ended with (``UpdateResult.lambda_final``: after an accepted step
            the reduced lambda, after GTSAM's rejected-step stop the lambda of that trial), not
            below ``lambda_initial``, when that solve converged; otherwise at
            ``lambda_initial``, as GTSAM's LM does in every update. With PL and OC the solve's
            fixed point is not the error's minimum: a converged solve often ends with a lambda
            search whose trials raise the error until the step is small enough, and the next
            update, nearly the same system, repeats that search from ``lambda_initial``; with
            the switch its first trial is at the lambda where the last search ended. A step
            that needs little damping (a new observation) then starts more damped, and each
            accepted step divides lambda by ``lambda_factor``. Kept by a copy and saved in a
            checkpoint (format version 6; a loaded version 5 file starts at ``lambda_initial``).

    With both ``lag`` and ``max_poses`` a state leaves when either rule says so.
    """

    lag: float | None = None
    max_poses: int | None = None
    max_landmarks: int | None = None
    min_old_landmarks: int = 2
    old_landmark_rule: OldLandmarkRule = OldLandmarkRule.WITH_PRIOR
    linearization: Linearization = Linearization.OC
    max_step: float | None = None
    max_update_step: float | None = None
    anchor_free_prior: bool = False
    map_size: int | None = 0
    runaway_guard: bool = False
    stop_on_predicted_decrease: bool = False
    stop_on_model_agreement: bool = False
    skip_solve_for_odometry: bool = False
    carry_lambda: bool = False
    solver: Solver = Solver.LM
    max_iterations: int = int(_DEFAULT_LM.getMaxIterations())
    relative_error_tol: float = float(_DEFAULT_LM.getRelativeErrorTol())
    absolute_error_tol: float = float(_DEFAULT_LM.getAbsoluteErrorTol())
    error_tol: float = float(_DEFAULT_LM.getErrorTol())
    lambda_initial: float = float(_DEFAULT_LM.getlambdaInitial())
    lambda_factor: float = float(_DEFAULT_LM.getlambdaFactor())
    lambda_upper_bound: float = float(_DEFAULT_LM.getlambdaUpperBound())
    lambda_lower_bound: float = float(_DEFAULT_LM.getlambdaLowerBound())
    diagonal_damping: bool = bool(_DEFAULT_LM.getDiagonalDamping())
    use_fixed_lambda_factor: bool = bool(_DEFAULT_LM.getUseFixedLambdaFactor())

    def __post_init__(self) -> None:
        lag, max_poses, max_landmarks = self.lag, self.max_poses, self.max_landmarks
        if lag is None and max_poses is None:
            raise ConfigurationError("give a time lag, max_poses, or both")
        if lag is not None and not is_nonnegative_number(lag):
            raise ConfigurationError(f"lag must be finite and >= 0, got {lag!r}")
        if max_poses is not None and (int(max_poses) != max_poses or max_poses < 2):
            raise ConfigurationError(f"max_poses must be an integer >= 2, got {max_poses!r}")
        if max_landmarks is not None and (int(max_landmarks) != max_landmarks or max_landmarks < 0):
            raise ConfigurationError(
                f"max_landmarks must be an integer >= 0, got {max_landmarks!r}"
            )
        min_old = self.min_old_landmarks
        if int(min_old) != min_old or min_old < 0:
            raise ConfigurationError(f"min_old_landmarks must be >= 0, got {min_old!r}")
        rule = parse_old_landmark_rule(self.old_landmark_rule)
        linearization = parse_linearization(self.linearization)
        max_step = self.max_step
        if max_step is not None and not (np.isfinite(max_step) and max_step > 0):
            raise ConfigurationError(f"max_step must be finite and > 0, got {max_step!r}")
        cap = parse_update_cap(self.max_update_step)
        if not isinstance(self.anchor_free_prior, bool | np.bool_):
            raise ConfigurationError(
                f"anchor_free_prior must be True or False, got {self.anchor_free_prior!r}"
            )
        if not isinstance(self.runaway_guard, bool | np.bool_):
            raise ConfigurationError(
                f"runaway_guard must be True or False, got {self.runaway_guard!r}"
            )
        for name in SOLVER_SWITCHES:
            if not isinstance(getattr(self, name), bool | np.bool_):
                raise ConfigurationError(
                    f"{name} must be True or False, got {getattr(self, name)!r}"
                )
        normal = {
            "lag": None if lag is None else float(lag),
            "max_poses": None if max_poses is None else int(max_poses),
            "max_landmarks": None if max_landmarks is None else int(max_landmarks),
            "min_old_landmarks": int(min_old),
            "old_landmark_rule": rule,
            "linearization": linearization,
            "anchor_free_prior": bool(self.anchor_free_prior),
            "map_size": parse_map_size(self.map_size),
            "max_update_step": cap,
            "runaway_guard": bool(self.runaway_guard),
            **{name: bool(getattr(self, name)) for name in SOLVER_SWITCHES},
            "solver": parse_solver(self.solver),
            "max_iterations": int(self.max_iterations),
        }
        for name, value in normal.items():
            object.__setattr__(self, name, value)

    @property
    def update_step_cap(self) -> float | None:
        """The cap on one update's change the solver applies (None: none).

        ``max_update_step`` if given (``math.inf``: none), else the policy's:
        :data:`INV_MAX_UPDATE_STEP` for ``inv``, whose prior is re-expanded at each fold with
        the identity for its chart Jacobian (design page section 10), an approximation whose
        error grows with the correction the fold absorbs; none for std / PL / OC, the paper's.
        """
        cap = self.max_update_step
        if cap is None:
            return INV_MAX_UPDATE_STEP if self.linearization is Linearization.INV else None
        return None if np.isinf(cap) else cap

    # -- GTSAM's optimizer parameters ------------------------------------------------------

    @classmethod
    def from_gtsam_params(cls, params: Any, **window: Any) -> SmootherConfig:
        """The config of GTSAM optimizer ``params`` (None: LM defaults) and window settings.

        ``ConfigurationError`` if ``params`` is neither ``GaussNewtonParams`` nor
        ``LevenbergMarquardtParams``.
        """
        if params is None:
            params = gtsam.LevenbergMarquardtParams()
        if not isinstance(params, GtsamParams):
            raise ConfigurationError(
                f"params must be GaussNewtonParams or LevenbergMarquardtParams, got "
                f"{type(params).__name__}"
            )
        return cls(**window, **_solver_fields(params))

    def gtsam_params(self) -> gtsam.GaussNewtonParams | gtsam.LevenbergMarquardtParams:
        """A new GTSAM optimizer parameters object with these settings."""
        params: Any
        if self.solver is Solver.LM:
            params = gtsam.LevenbergMarquardtParams()
            params.setlambdaInitial(float(self.lambda_initial))
            params.setlambdaFactor(float(self.lambda_factor))
            params.setlambdaUpperBound(float(self.lambda_upper_bound))
            params.setlambdaLowerBound(float(self.lambda_lower_bound))
            params.setDiagonalDamping(bool(self.diagonal_damping))
            params.setUseFixedLambdaFactor(bool(self.use_fixed_lambda_factor))
        else:
            params = gtsam.GaussNewtonParams()
        params.setMaxIterations(int(self.max_iterations))
        params.setRelativeErrorTol(float(self.relative_error_tol))
        params.setAbsoluteErrorTol(float(self.absolute_error_tol))
        params.setErrorTol(float(self.error_tol))
        return params

    def replace(self, **changes: Any) -> SmootherConfig:
        """A copy with some fields changed (checked again)."""
        return dataclasses.replace(self, **changes)

    # -- plain data (checkpoint header) -----------------------------------------------------

    def to_dict(self) -> dict[str, Any]:
        """The config as JSON-ready data: the window fields and a ``params`` object.

        This is the ``config`` object of a checkpoint header (format version 3, see
        :mod:`swf_gtsam.window.checkpoint`); Gauss-Newton params carry no ``lambda_*`` fields.
        """
        params: dict[str, Any] = {
            "type": "LevenbergMarquardt" if self.solver is Solver.LM else "GaussNewton",
            "max_iterations": int(self.max_iterations),
            "relative_error_tol": float(self.relative_error_tol),
            "absolute_error_tol": float(self.absolute_error_tol),
            "error_tol": float(self.error_tol),
        }
        if self.solver is Solver.LM:
            params.update(
                lambda_initial=float(self.lambda_initial),
                lambda_factor=float(self.lambda_factor),
                lambda_upper_bound=float(self.lambda_upper_bound),
                lambda_lower_bound=float(self.lambda_lower_bound),
                diagonal_damping=bool(self.diagonal_damping),
                use_fixed_lambda_factor=bool(self.use_fixed_lambda_factor),
            )
        # written only when set: headers of files without the cap stay as they were
        cap: dict[str, Any] = {}
        if self.max_update_step is not None:
            cap["max_update_step"] = cap_to_json(self.max_update_step)
        return {
            "lag": self.lag,
            "max_poses": self.max_poses,
            "max_landmarks": self.max_landmarks,
            "min_old_landmarks": self.min_old_landmarks,
            "old_landmark_rule": self.old_landmark_rule.value,
            "linearization": self.linearization.value,
            "max_step": None if self.max_step is None else float(self.max_step),
            **cap,
            "anchor_free_prior": self.anchor_free_prior,
            "map_size": self.map_size,
            "runaway_guard": self.runaway_guard,
            **{name: getattr(self, name) for name in SOLVER_SWITCHES},
            "params": params,
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> SmootherConfig:
        """The config of :meth:`to_dict`'s data.

        ``anchor_free_prior`` may be missing (checkpoint format version 1, whose smoothers
        always kept the anchor-free prior): then it is True. ``map_size`` may be missing
        (versions 1 and 2 had no map): then it is 0. ``runaway_guard`` may be missing (files
        written before the guard existed): then it is False; so are the per-step switches
        (``stop_on_predicted_decrease``, ``stop_on_model_agreement``,
        ``skip_solve_for_odometry``) of files written before them; ``max_update_step``
        is written only when set (missing: None).
        """
        p = data["params"]
        lm: dict[str, Any] = {}
        if p["type"] == "LevenbergMarquardt":
            solver = Solver.LM
            lm = {
                "lambda_initial": float(p["lambda_initial"]),
                "lambda_factor": float(p["lambda_factor"]),
                "lambda_upper_bound": float(p["lambda_upper_bound"]),
                "lambda_lower_bound": float(p["lambda_lower_bound"]),
                "diagonal_damping": bool(p["diagonal_damping"]),
                "use_fixed_lambda_factor": bool(p["use_fixed_lambda_factor"]),
            }
        elif p["type"] == "GaussNewton":
            solver = Solver.GN
        else:
            raise ConfigurationError(f"unknown optimizer params type {p['type']!r}")
        return cls(
            lag=data["lag"],
            max_poses=data["max_poses"],
            max_landmarks=data["max_landmarks"],
            min_old_landmarks=data["min_old_landmarks"],
            old_landmark_rule=data["old_landmark_rule"],
            linearization=data["linearization"],
            max_step=data["max_step"],
            max_update_step=cap_from_json(data.get("max_update_step")),
            anchor_free_prior=data.get("anchor_free_prior", True),
            map_size=data.get("map_size", 0),
            runaway_guard=data.get("runaway_guard", False),
            **{name: bool(data.get(name, False)) for name in SOLVER_SWITCHES},
            solver=solver,
            max_iterations=int(p["max_iterations"]),
            relative_error_tol=float(p["relative_error_tol"]),
            absolute_error_tol=float(p["absolute_error_tol"]),
            error_tol=float(p["error_tol"]),
            **lm,
        )


def _solver_fields(params: Any) -> dict[str, Any]:
    """The :class:`SmootherConfig` solver fields of GTSAM optimizer parameters."""
    out: dict[str, Any] = {
        "max_iterations": int(params.getMaxIterations()),
        "relative_error_tol": float(params.getRelativeErrorTol()),
        "absolute_error_tol": float(params.getAbsoluteErrorTol()),
        "error_tol": float(params.getErrorTol()),
    }
    if isinstance(params, gtsam.LevenbergMarquardtParams):
        out.update(
            solver=Solver.LM,
            lambda_initial=float(params.getlambdaInitial()),
            lambda_factor=float(params.getlambdaFactor()),
            lambda_upper_bound=float(params.getlambdaUpperBound()),
            lambda_lower_bound=float(params.getlambdaLowerBound()),
            diagonal_damping=bool(params.getDiagonalDamping()),
            use_fixed_lambda_factor=bool(params.getUseFixedLambdaFactor()),
        )
    else:
        out["solver"] = Solver.GN
    return out


def cap_to_json(cap: float) -> float | str:
    """``max_update_step`` for a JSON file: ``"inf"`` for no cap (JSON has no infinity)."""
    return "inf" if np.isinf(cap) else float(cap)


def cap_from_json(value: Any) -> Any:
    """:func:`cap_to_json`'s inverse (None, a number, or ``"inf"``)."""
    return float("inf") if value == "inf" else value


def parse_update_cap(value: Any) -> float | None:
    """``max_update_step`` as a float (None stays None); ``ConfigurationError`` naming it.

    A real number > 0, ``inf`` included (no cap); not a bool, not NaN.
    """
    if value is None:
        return None
    number = not isinstance(value, bool) and isinstance(
        value, int | float | np.integer | np.floating
    )
    if not (number and value > 0.0):
        raise ConfigurationError(f"max_update_step must be > 0 (inf: no cap), got {value!r}")
    return float(value)


def is_nonnegative_number(x: Any) -> bool:
    """A finite real number >= 0 (not a bool, not a params object)."""
    if isinstance(x, bool) or not isinstance(x, int | float | np.integer | np.floating):
        return False
    return bool(np.isfinite(x) and x >= 0.0)
