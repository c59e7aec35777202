"""Any ``gtsam.NonlinearFactor`` on the window's states, linearized by GTSAM itself.

:class:`GtsamFactor` wraps a factor the package has no kernel for (a user's ``CustomFactor``,
``BetweenFactorPoint2``, ``RangeFactorPose2``, an expression factor, ...). Its
:meth:`~GtsamFactor.evaluate` is the window's generic linearization (the ``GTSAM`` backend of
:mod:`swf_gtsam.window.gtsam_backend`), in the same global error state as every other factor:

- residual at the current estimate: ``r = unwhitenedError(x_hat)`` (the window whitens it with
  the factor's noise model and applies robust weights at ``x_hat``, as for its own factors);
- Jacobian at the Jacobian point ``x*``: GTSAM's ``linearize(x*)`` of a copy of the factor with a
  unit noise model gives ``A_local(x*)``, the derivative for GTSAM's increment at ``x*``
  (for a ``Pose2``: ``x* compose Expmap(v)``). Design page section 6's trap: that chart belongs
  to ``x*``, not to ``x_hat``. With ``d global = blockdiag(C(phi*), 1) v`` to first order,

      error_D_global(x*) = A_local(x*) blockdiag(C(phi*), 1)^T          (points: A_local),

  and the window converts it to its increment at ``x_hat`` like every other Jacobian. For the
  other value types (:mod:`swf_gtsam.value_types`) ``blockdiag(C(phi*), 1)`` becomes their
  ``T(x*)``: ``blockdiag(R*, R*)`` for a ``Pose3``, ``R*`` for a ``Rot3``, the identity for
  points, ``Rot2`` and vectors.

A factor without a noise model (not a ``NoiseModelFactor``) is linearized as GTSAM whitens it
(its ``-b`` at ``x_hat`` is the whitened residual) and gets a unit noise model here. A group's
factors go to GTSAM as one graph (kept across calls), linearized once per point, all blocks read
off one dense Jacobian; a robust ``CustomFactor`` goes alone. The Python around the GTSAM calls
makes this path cost more per factor than the compiled kernels
(``benchmarks/bench_gtsam_backend.py``).
"""

from __future__ import annotations

import itertools
import weakref
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import gtsam
import numpy as np

from swf_gtsam import value_types
from swf_gtsam.errors import UnsupportedFactorError
from swf_gtsam.factors.base import PlanarFactor, StateKind, key_name
from swf_gtsam.geometry import global_D_local

__all__ = [
    "GtsamFactor",
    "bind_state_kinds",
    "classify_relative",
    "rigid_motion_invariant",
    "ABSOLUTE_TYPE_PREFIXES",
    "ANCHORING_TYPE_PREFIXES",
    "is_anchoring",
    "RELATIVE_TYPES",
    "PINNED_POINTS",
]

#: The stacked-parameter prefix (``<prefix>0``, ``<prefix>1``, ... per key slot) of a group's own
#: Jacobian points: an absolute group under OC / ``inv`` carries PL's points in its parameters
#: and :meth:`GtsamFactor.evaluate` takes them instead of the window's.
PINNED_POINTS = "pinned_star"

#: GTSAM types that fix (part of) the gauge: priors, GPS, world-frame differences of points and
#: vectors (a translation leaves them unchanged, a rotation does not).
ABSOLUTE_TYPE_PREFIXES = (
    "PriorFactor",
    "GPSFactor",
    "PoseTranslationPrior",
    "PoseRotationPrior",
    "BetweenFactorPoint",
    "BetweenFactorVector",
    "BetweenFactorDouble",
)
#: GTSAM priors on one value (any value type): the anchoring terms that the anchor-free prior
#: chain leaves out (design page section 3), as it leaves out the package's ``PriorFactor``.
ANCHORING_TYPE_PREFIXES = ("PriorFactor", "PoseTranslationPrior", "PoseRotationPrior")
#: GTSAM types whose error is invariant to a global rigid motion of all their values: relative
#: poses and rotations, ranges and bearings measured from a pose.
RELATIVE_TYPES = (
    "BetweenFactorPose2",
    "BetweenFactorPose3",
    "BetweenFactorRot2",
    "BetweenFactorRot3",
    "BetweenFactorSO3",
    "RangeFactor2D",
    "RangeFactor3D",
    "RangeFactorPose2",
    "RangeFactorPose3",
    "BearingFactor2D",
    "BearingFactor3D",
    "BearingFactorPose2",
    "BearingRangeFactor2D",
    "BearingRangeFactor3D",
    "BearingRangeFactorPose2",
    "BearingRangeFactorPose3",
)
#: The numerical test: this many seeded random rigid motions, and the tolerance on the change of
#: the unwhitened error, relative to the scale of the error and of the values.
_TEST_MOTIONS = 2
_TEST_SEED = 20
_TEST_TOLERANCE = 1e-8

_HANDLES = itertools.count(1)
#: handle -> factor: :meth:`GtsamFactor.evaluate` reaches the GTSAM objects through its stacked
#: parameters (one handle per factor), as the window stacks parameters of a group.
_BY_HANDLE: weakref.WeakValueDictionary[int, GtsamFactor] = weakref.WeakValueDictionary()


class GtsamFactor(PlanarFactor):
    """A ``gtsam.NonlinearFactor`` in the window, linearized through GTSAM.

    Policies: std and PL (first estimates) for every factor. OC and ``inv`` choose their
    Jacobian points (or coordinates) for factors invariant to a global rigid motion only
    (design page sections 5 and 10): the window gives those points to *relative* factors and
    PL's points (``x_breve``) to *absolute* ones (priors, GPS-like positions, world-frame
    differences such as ``BetweenFactorPoint2``), which fix the gauge anyway
    (:meth:`~swf_gtsam.window.policies.LinearizationPolicy.at_absolute_points`).
    :attr:`relative` says which a factor is (:func:`classify_relative`): declared by the
    user (``relative=True/False``), else by its GTSAM type, else by a numerical test at
    admission.

    Args:
        factor: the GTSAM factor (kept, not copied; :meth:`as_gtsam` returns it).
        relative: whether its error is invariant to a global rigid motion of all its values;
            None (default): decided at admission (:func:`classify_relative`).

    The kinds of its states (``Pose2``, ``Point2``, ``Pose3``, ...) come from the values when
    the factor is admitted (:func:`bind_state_kinds`).
    """

    def __init__(self, factor: Any, relative: bool | None = None) -> None:
        if not isinstance(factor, gtsam.NonlinearFactor):
            raise UnsupportedFactorError(f"not a gtsam.NonlinearFactor: {type(factor).__name__}")
        self.factor: Any = factor
        #: invariant to a global rigid motion (True), absolute (False), not yet known (None:
        #: the window's points, as for the package's own factors)
        self.relative: bool | None = None if relative is None else bool(relative)
        #: how :attr:`relative` was decided: "declared", "type" or "test"
        self.relative_source: str | None = None if relative is None else "declared"
        keys = [int(k) for k in factor.keys()]
        self.state_kinds = (StateKind.POSE,) * len(keys)  # placeholder until bound
        dim = int(factor.dim())
        # the unwhitened Jacobian: linearize a unit-noise copy where GTSAM can clone the
        # factor; else (a CustomFactor) un-whiten GTSAM's whitened one (_unwhiten)
        self._unit: Any = None
        if isinstance(factor, gtsam.NoiseModelFactor):
            noise: Any = factor.noiseModel()
            try:
                self._unit = factor.cloneWithNewNoiseModel(gtsam.noiseModel.Unit.Create(dim))
            except RuntimeError:
                self._unit = None
            self._whitened = False
        else:
            noise = np.ones(dim)
            self._unit = factor
            self._whitened = True
        self.handle = next(_HANDLES)
        _BY_HANDLE[self.handle] = self
        super().__init__(keys, noise, dim)

    def describe(self) -> str:
        """``GtsamFactor[CustomFactor](x1, l3)``."""
        keys = ", ".join(key_name(k) for k in self.keys)
        return f"GtsamFactor[{type(self.factor).__name__}]({keys})"

    @property
    def signature(self) -> tuple[type, tuple[int, int, int]]:
        """Generic factors of one residual dimension, :attr:`relative` and :attr:`anchoring`.

        The second entry (the residual dimension for the package's own types) is the
        comparable ``(dim, relative: -1 unknown / 0 / 1, anchoring: 0 / 1)``: the window's
        groups order and stack by ``(type, that entry, kinds)``.
        """
        rel = -1 if self.relative is None else int(self.relative)
        return (type(self), (self.dim, rel, int(self.anchoring)))

    @property
    def anchoring(self) -> bool:
        """A GTSAM prior (:data:`ANCHORING_TYPE_PREFIXES`): left out of the anchor-free prior."""
        return type(self.factor).__name__.startswith(ANCHORING_TYPE_PREFIXES)

    def set_relative(self, relative: bool, source: str) -> None:
        """Record :attr:`relative` (and how it was decided); the stacking key follows."""
        if relative != self.relative:
            self.__dict__.pop("group_key", None)  # cached from the signature
        self.relative, self.relative_source = bool(relative), source

    def bind(self, kinds: Sequence[StateKind]) -> None:
        """Set the kinds of the factor's states (read from the values at admission)."""
        kinds = tuple(kinds)
        if kinds != self.state_kinds:
            self.state_kinds = kinds
            self.__dict__.pop("group_key", None)  # cached from the kinds

    def parameters(self) -> dict[str, np.ndarray]:
        """The factor's handle (the window stacks it; :meth:`evaluate` looks the factor up)."""
        return {"handle": np.array([float(self.handle)])}

    def as_gtsam(self) -> Any:
        """The wrapped GTSAM factor itself."""
        return self.factor

    def _values(self, states: Sequence[np.ndarray]) -> gtsam.Values:
        values = gtsam.Values()
        for key, kind, x in zip(self.keys, self.state_kinds, states, strict=True):
            _insert(values, key, kind, x)
        return values

    def residual_at(self, states: Sequence[np.ndarray]) -> np.ndarray:
        """``unwhitenedError`` at the states (whitened for a factor without noise model)."""
        values = self._values(states)
        if self._whitened:
            return -np.asarray(self.factor.linearize(values).jacobian()[1], dtype=float)
        return np.asarray(self.factor.unwhitenedError(values), dtype=float).reshape(-1)

    def jacobians_at(self, states: Sequence[np.ndarray]) -> list[np.ndarray]:
        """``error_D_state`` in the global error state at the states (module docstring)."""
        values = self._values(states)
        if self._unit is not None:
            A = np.asarray(self._unit.linearize(values).jacobian()[0], dtype=float)
        else:
            A_whitened = np.asarray(self.factor.linearize(values).jacobian()[0], dtype=float)
            A = self._unwhiten(A_whitened, values)
        return self._global_blocks(A, states)

    def linearize_at(
        self, hat: Sequence[np.ndarray], star: Sequence[np.ndarray]
    ) -> tuple[np.ndarray, list[np.ndarray]]:
        """Residual at ``hat`` and global Jacobians at ``star``: one GTSAM call at one point.

        Where ``star`` is ``hat`` and GTSAM's ``linearize`` gives the unwhitened residual too
        (a unit-noise clone, a factor without noise model, or a Gaussian model to undo), its
        ``b = -r`` is used; otherwise :meth:`residual_at` and :meth:`jacobians_at`.
        """
        gaussian = self.noise.robust is None
        if (self._unit is not None or gaussian) and all(
            np.array_equal(a, b) for a, b in zip(hat, star, strict=True)
        ):
            values = self._values(hat)
            if self._unit is not None:
                A, b = self._unit.linearize(values).jacobian()
            else:
                A_w, b_w = self.factor.linearize(values).jacobian()
                R = self.noise.sqrt_information
                A, b = np.linalg.solve(R, A_w), np.linalg.solve(R, b_w)
            r = -np.asarray(b, dtype=float).reshape(-1)
            return r, self._global_blocks(np.asarray(A, dtype=float), hat)
        return self.residual_at(hat), self.jacobians_at(star)

    def _global_blocks(self, A: np.ndarray, states: Sequence[np.ndarray]) -> list[np.ndarray]:
        """``A`` (GTSAM's chart at ``states``, columns in key order) per state, global."""
        out = []
        col = 0
        for kind, x in zip(self.state_kinds, states, strict=True):
            block = A[:, col : col + kind.dim]
            col += kind.dim
            if kind is StateKind.POSE:
                block = block @ global_D_local(float(x[2])).T
            elif not kind.planar:  # T(x)^-1 = T(x)^T (rotation blocks)
                block = block @ value_types.global_D_local(kind, x).T
            out.append(block)
        return out

    def _unwhiten(self, A_whitened: np.ndarray, values: gtsam.Values) -> np.ndarray:
        """``R^-1 A_w / sqrt(w)``: undo GTSAM's whitening (and robust weight) at the point."""
        R = self.noise.sqrt_information
        A = np.linalg.solve(R, A_whitened)
        if self.noise.robust is not None:
            e = R @ np.asarray(self.factor.unwhitenedError(values), dtype=float).reshape(-1)
            w = float(self.noise.robust.weight(float(np.linalg.norm(e))))
            A = A / np.sqrt(w)
        return A

    @property
    def in_one_graph(self) -> bool:
        """Whether one ``linearize`` gives its unwhitened residual and Jacobian.

        True for a unit-noise clone, no noise model, or a Gaussian model to undo; a group of
        such factors is linearized by one ``NonlinearFactorGraph.linearize`` per point.
        """
        return self._unit is not None or self.noise.robust is None

    @property
    def linearized_factor(self) -> Any:
        """The factor :func:`_evaluate_graph` puts into GTSAM's graph (unit clone or itself)."""
        return self._unit if self._unit is not None else self.factor

    @classmethod
    def evaluate(
        cls,
        params: dict[str, np.ndarray],
        states_hat: Sequence[np.ndarray],
        states_star: Sequence[np.ndarray] | None,
        keys: np.ndarray,
    ) -> tuple[np.ndarray, list[np.ndarray] | None]:
        """Residuals at ``states_hat``, global Jacobians at ``states_star``.

        Factors that fit :attr:`in_one_graph` go to GTSAM as one graph, linearized once at
        ``x_hat`` (residuals, and Jacobians where ``x* = x_hat``) and once at ``x*`` if it
        differs; the others (a robust ``CustomFactor``) one by one.
        """
        factors, rows, plan = _members(np.asarray(params["handle"]).reshape(-1), keys)
        kinds = factors[0].state_kinds
        if states_star is not None and PINNED_POINTS + "0" in params:  # absolute, under OC/inv
            states_star = [params[f"{PINNED_POINTS}{j}"] for j in range(len(kinds))]
        n, d = len(factors), factors[0].dim
        r = np.empty((n, d))
        jacs = None if states_star is None else [np.empty((n, d, k.dim)) for k in kinds]
        if plan is not None:
            _evaluate_graph(plan, kinds, d, rows, states_hat, states_star, r, jacs)
        if rows.size == n:
            return r, jacs
        for i, f in enumerate(factors):
            if f.in_one_graph:
                continue
            hat = [s[i] for s in states_hat]
            if states_star is None or jacs is None:
                r[i] = f.residual_at(hat)
                continue
            r[i], per = f.linearize_at(hat, [s[i] for s in states_star])
            for j, block in enumerate(per):
                jacs[j][i] = block
        return r, jacs


def _insert(values: gtsam.Values, key: int, kind: StateKind, x: np.ndarray) -> None:
    """Insert a stored state as its GTSAM type (:func:`swf_gtsam.value_types.to_gtsam`)."""
    if kind is StateKind.POSE:
        values.insert(key, gtsam.Pose2(float(x[0]), float(x[1]), float(x[2])))
    elif kind is StateKind.POINT:
        values.insert(key, np.asarray(x[:2], dtype=float))
    else:
        values.insert(key, value_types.to_gtsam(kind, x))


class _GraphPlan(NamedTuple):
    """A group's rows as one GTSAM graph, and where each row's blocks sit in its Jacobian."""

    graph: gtsam.NonlinearFactorGraph
    ordering: gtsam.Ordering
    #: per key of the ordering, in order: (key, slot, first row) to read its state from
    first_rows: list[tuple[int, int, int]]
    #: (N, d, D): the columns of each row's slots in ``GaussianFactorGraph.jacobian(ordering)``
    columns: np.ndarray
    #: rows whose whitening GTSAM applied and the window undoes, and their ``R``
    undo: np.ndarray
    sqrt_information: np.ndarray
    #: the last linearization: ``[states as bytes, A, b]`` (LM evaluates the error at a trial
    #: point and, if it takes the step, linearizes there again)
    last: list[Any]


#: The members of the last groups evaluated, by their handles (a window's groups repeat over
#: an update's iterations): the factors, the rows in one graph and that graph's plan.
_MEMBERS: OrderedDict[bytes, tuple[list[GtsamFactor], np.ndarray, _GraphPlan | None]] = (
    OrderedDict()
)
_MAX_MEMBERS = 64


def _members(
    handles: np.ndarray, keys: np.ndarray
) -> tuple[list[GtsamFactor], np.ndarray, _GraphPlan | None]:
    """The factors of a group's ``handles``, the rows :attr:`in_one_graph` and their plan."""
    tag = handles.tobytes()
    cached = _MEMBERS.get(tag)
    if cached is not None:
        _MEMBERS.move_to_end(tag)
        return cached
    factors = [_BY_HANDLE[int(h)] for h in handles]
    rows = np.array([i for i, f in enumerate(factors) if f.in_one_graph], dtype=np.int64)
    plan = _plan([factors[i] for i in rows.tolist()], keys[rows]) if rows.size else None
    cached = (factors, rows, plan)
    _MEMBERS[tag] = cached
    if len(_MEMBERS) > _MAX_MEMBERS:
        _MEMBERS.popitem(last=False)
    return cached


def _plan(factors: list[GtsamFactor], row_keys: np.ndarray) -> _GraphPlan:
    """The :class:`_GraphPlan` of ``factors`` (all :attr:`~GtsamFactor.in_one_graph`)."""
    kinds = factors[0].state_kinds
    graph = gtsam.NonlinearFactorGraph()
    for f in factors:
        graph.push_back(f.linearized_factor)
    ordering = gtsam.Ordering()
    first_rows: list[tuple[int, int, int]] = []
    offset: dict[int, int] = {}
    width = 0
    for j, kind in enumerate(kinds):
        for i, key in enumerate(row_keys[:, j].tolist()):
            if key not in offset:
                offset[key] = width
                width += kind.dim
                ordering.push_back(key)
                first_rows.append((key, j, i))
    slot_cols = [
        np.array([offset[k] for k in row_keys[:, j].tolist()])[:, None] + np.arange(kind.dim)
        for j, kind in enumerate(kinds)
    ]
    cols = np.concatenate(slot_cols, axis=1)  # (N, D)
    d = factors[0].dim
    undo = np.array([i for i, f in enumerate(factors) if f._unit is None], dtype=np.int64)
    R = np.array([factors[i].noise.sqrt_information for i in undo.tolist()]).reshape(-1, d, d)
    columns = np.repeat(cols[:, None, :], d, axis=1)
    return _GraphPlan(graph, ordering, first_rows, columns, undo, R, [None, None, None])


def _evaluate_graph(
    plan: _GraphPlan,
    kinds: Sequence[StateKind],
    d: int,
    rows: np.ndarray,
    states_hat: Sequence[np.ndarray],
    states_star: Sequence[np.ndarray] | None,
    r: np.ndarray,
    jacs: list[np.ndarray] | None,
) -> None:
    """:meth:`GtsamFactor.evaluate` of the ``rows`` whose factors are :attr:`in_one_graph`.

    The rows go to GTSAM as one graph (:class:`_GraphPlan`, kept across calls), linearized at
    a ``gtsam.Values`` of their states; all blocks are read off one dense
    ``GaussianFactorGraph.jacobian(ordering)`` (the same numbers as each factor's own
    ``jacobian()``, in one call).
    """
    n = rows.size
    whole = n == len(r)  # every row in the graph: no copies of the states
    hat = list(states_hat) if whole else [s[rows] for s in states_hat]

    def linearized(states: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
        tag = b"".join(np.ascontiguousarray(x).tobytes() for x in states)
        if plan.last[0] == tag:
            return plan.last[1], plan.last[2]  # read only below
        values = gtsam.Values()
        for key, j, i in plan.first_rows:
            _insert(values, key, kinds[j], states[j][i])
        A_full, b_full = plan.graph.linearize(values).jacobian(plan.ordering)
        A = np.take_along_axis(np.reshape(A_full, (n, d, -1)), plan.columns, axis=2)
        b = np.reshape(b_full, (n, d))
        if plan.undo.size:  # un-whiten GTSAM's whitened system
            R = plan.sqrt_information
            A[plan.undo] = np.linalg.solve(R, A[plan.undo])
            b[plan.undo] = np.linalg.solve(R, b[plan.undo][:, :, None])[:, :, 0]
        plan.last[:] = [tag, A, b]
        return A, b

    A_hat, b_hat = linearized(hat)
    r[rows] = -b_hat
    if states_star is None or jacs is None:
        return
    star = list(states_star) if whole else [s[rows] for s in states_star]
    same = all(a is b or np.array_equal(a, b) for a, b in zip(hat, star, strict=True))
    A = A_hat if same else linearized(star)[0]
    col = 0
    for j, kind in enumerate(kinds):
        block = A[:, :, col : col + kind.dim]
        col += kind.dim
        if kind is StateKind.POSE:
            block = np.matmul(block, np.swapaxes(global_D_local(star[j][:, 2]), 1, 2))
        elif not kind.planar:  # T(x*)^-1 = T(x*)^T (rotation blocks)
            T = value_types.global_D_local_rows(kind, star[j])
            block = np.matmul(block, np.swapaxes(T, 1, 2))
        jacs[j][rows] = block


def bind_state_kinds(
    factors: Sequence[PlanarFactor],
    new_values: Mapping[int, tuple[StateKind, np.ndarray]],
    window_kinds: Mapping[int, StateKind],
    window_estimate: Mapping[int, np.ndarray],
) -> None:
    """Give every :class:`GtsamFactor` the kinds of its keys' values (new ones first).

    Each is evaluated once at those values: a factor that GTSAM cannot evaluate on them (e.g. a
    ``BetweenFactorPose3`` on ``Pose2`` keys) raises ``UnsupportedFactorError`` naming it. A key
    without a value anywhere is left to admission (``UnknownKeyError``).
    """
    for f in factors:
        if not isinstance(f, GtsamFactor):
            continue
        known = [
            new_values[k][0] if k in new_values else window_kinds.get(k, placeholder)
            for k, placeholder in zip(f.keys, f.state_kinds, strict=True)
        ]
        f.bind(known)  # the known keys' kinds, so that admission names the unknown key
        if not all(k in new_values or k in window_kinds for k in f.keys):
            continue
        states = [new_values[k][1] if k in new_values else window_estimate[k] for k in f.keys]
        try:
            r = f.residual_at(states)
        except RuntimeError as exc:
            reason = str(exc).strip().splitlines()[0] if str(exc).strip() else repr(exc)
            kinds = ", ".join(k.value for k in f.state_kinds)
            raise UnsupportedFactorError(
                f"{f.describe()}: GTSAM cannot evaluate it on the values of its keys "
                f"({kinds}): {reason}"
            ) from exc
        if r.shape != (f.dim,):
            raise UnsupportedFactorError(
                f"{f.describe()}: error has shape {r.shape}, its dim() is {f.dim}"
            )
        if f.relative is None:
            f.set_relative(*classify_relative(f, states))


def is_anchoring(f: PlanarFactor) -> bool:
    """A prior that anchors the window: the package's ``PriorFactor`` or a GTSAM prior.

    The anchor-free prior chain and the anchor-free window leave these out (design page
    section 3); a GPS-like factor is a measurement and stays.
    """
    from swf_gtsam.factors.prior import PriorFactor

    return isinstance(f, PriorFactor) or (isinstance(f, GtsamFactor) and f.anchoring)


def classify_relative(f: GtsamFactor, states: Sequence[np.ndarray]) -> tuple[bool, str]:
    """Whether ``f`` is invariant to a global rigid motion, and how that was decided.

    The rule (README "Your own factors, 3D values"), in order:

    1. declared by the user (``GtsamFactor(factor, relative=...)``): as declared;
    2. a GTSAM type of :data:`ABSOLUTE_TYPE_PREFIXES` (priors, GPS, world-frame differences):
       absolute; of :data:`RELATIVE_TYPES`: relative;
    3. anything else (a ``CustomFactor``, an expression factor, ...): relative iff
       :func:`rigid_motion_invariant` at the values it is admitted with (``states``), i.e. its
       unwhitened error does not change when all its values move by a seeded random global
       ``SE(2)`` (planar values) or ``SE(3)`` (3D values) motion. A factor on plain vectors,
       on planar and 3D values at once, or that GTSAM cannot evaluate at the moved values is
       absolute (a rigid motion of a vector is not defined; PL's points are valid for every
       factor, so "absolute" is the safe answer). So is a factor on a ``NavState`` unless
       declared: a global rotation ``w`` moves a velocity by ``w x v``, a direction that depends
       on the estimate and that OC's constraint does not cover; PL's points keep it.
    """
    name = type(f.factor).__name__
    if name.startswith(ABSOLUTE_TYPE_PREFIXES):
        return False, "type"
    if name in RELATIVE_TYPES:
        return True, "type"
    return rigid_motion_invariant(f, states), "test"


def rigid_motion_invariant(f: GtsamFactor, states: Sequence[np.ndarray]) -> bool:
    """``|e(g . x) - e(x)|_inf <= 1e-8 (1 + |e(x)|_inf + |x|_inf)`` for seeded random ``g``.

    ``g . x`` moves every value of the factor by one global rigid motion ``g`` (rotation ``R``,
    translation ``t``): a pose to ``g x``, a point to ``R p + t``, a rotation to ``R R_x``.
    ``g`` is ``SE(2)`` (angle uniform in ``[-pi, pi)``, ``t ~ N(0, 10^2 I)``) if every value is
    planar, ``SE(3)`` (rotation ``Exp(w)``, ``w ~ N(0, I)``, same ``t``) if every value is
    3D; :data:`_TEST_MOTIONS` motions from a fixed seed, so the answer is reproducible.
    """
    kinds = f.state_kinds
    planar = {StateKind.POSE, StateKind.POINT, StateKind.ROT2}
    spatial = {StateKind.POSE3, StateKind.POINT3, StateKind.ROT3, StateKind.SO3}
    if all(k in planar for k in kinds):
        three_d = False
    elif all(k in spatial for k in kinds):
        three_d = True
    else:
        return False
    e0 = f.residual_at(states)
    scale = 1.0 + float(np.max(np.abs(e0), initial=0.0))
    scale += max(float(np.max(np.abs(x), initial=0.0)) for x in states)
    rng = np.random.default_rng(_TEST_SEED)
    for _ in range(_TEST_MOTIONS):
        t = rng.normal(0.0, 10.0, 3 if three_d else 2)
        if three_d:
            g3 = gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(0.0, 1.0, 3)), t)
            moved = [_moved3(g3, k, x) for k, x in zip(kinds, states, strict=True)]
        else:
            g2 = gtsam.Pose2(float(t[0]), float(t[1]), float(rng.uniform(-np.pi, np.pi)))
            moved = [_moved2(g2, k, x) for k, x in zip(kinds, states, strict=True)]
        try:
            e1 = f.residual_at(moved)
        except RuntimeError:
            return False
        if not np.all(np.abs(e1 - e0) <= _TEST_TOLERANCE * scale):
            return False
    return True


def _moved2(g: gtsam.Pose2, kind: StateKind, x: np.ndarray) -> np.ndarray:
    """A stored planar state moved by the global ``SE(2)`` motion ``g``."""
    if kind is StateKind.POSE:
        m = g.compose(gtsam.Pose2(float(x[0]), float(x[1]), float(x[2])))
        return np.array([m.x(), m.y(), m.theta()])
    if kind is StateKind.POINT:
        return np.asarray(g.transformFrom(np.asarray(x[:2], dtype=float)), dtype=float)
    rot = gtsam.Rot2.fromAngle(g.theta()).compose(gtsam.Rot2.fromAngle(float(x[0])))
    return np.array([rot.theta()])


def _moved3(g: gtsam.Pose3, kind: StateKind, x: np.ndarray) -> np.ndarray:
    """A stored 3D state moved by the global ``SE(3)`` motion ``g``."""
    if kind is StateKind.POINT3:
        return np.asarray(g.transformFrom(np.asarray(x[:3], dtype=float)), dtype=float)
    if kind is StateKind.SO3:
        return (g.rotation().matrix() @ value_types.rotation_of(kind, x)).ravel()
    value = value_types.to_gtsam(kind, x)
    moved = g.compose(value) if kind is StateKind.POSE3 else g.rotation().compose(value)
    return value_types.from_gtsam_value(moved, 0)[1]
