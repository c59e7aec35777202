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

__all__ = ["GtsamFactor", "bind_state_kinds"]

_HANDLES = itertools.count(1)
#: handle -> factor: :meth:`GtsamFactor.evaluate` reaches the GTSAM objects through its stacked
#: parameters (one handle per factor), as the window stacks parameters of a group.
_BY_HANDLE: weakref.WeakValueDictionary[int, GtsamFactor] = weakref.WeakValueDictionary()


class GtsamFactor(PlanarFactor):
    """A ``gtsam.NonlinearFactor`` in the window, linearized through GTSAM.

    Args:
        factor: the GTSAM factor (kept, not copied; :meth:`as_gtsam` returns it).

    Policies: std and PL (first estimates) for every factor. OC moves the Jacobian points of
    every factor to its constraint-graph points (design page section 5), which keeps the
    nullspace only for factors invariant to a global rigid motion (relative measurements:
    ``RangeFactorPose2``, a relative-pose ``CustomFactor``). Absolute factors (priors,
    GPS-like positions, world-frame differences such as ``BetweenFactorPoint2``) fix the gauge
    and OC says nothing about them (section 10); the window does not tell the two apart, so
    an absolute factor under OC is linearized at OC's points, not PL's. For the absolute
    factors above the global-frame Jacobian is constant, so the point does not matter.

    The kinds of its states (``Pose2``, ``Point2``, ``Pose3``, ...) come from the values when
    the factor is admitted (:func:`bind_state_kinds`).
    """

    def __init__(self, factor: Any) -> None:
        if not isinstance(factor, gtsam.NonlinearFactor):
            raise UnsupportedFactorError(f"not a gtsam.NonlinearFactor: {type(factor).__name__}")
        self.factor: Any = factor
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
    def signature(self) -> tuple[type, int]:
        """Generic factors of one residual dimension stack together (kinds split them)."""
        return (type(self), self.dim)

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
