"""The planar factor interface shared by every factor of the package.

A factor has two faces:

- a ``gtsam.CustomFactor`` (:meth:`PlanarFactor.as_gtsam`) for users' graphs and optimizers,
  with Jacobians in GTSAM's local increment coordinates at the values it is given;
- vectorized numpy math (:meth:`PlanarFactor.evaluate`): all factors of one type at once, the
  residual at the current estimate ``x_hat`` and the Jacobians in the paper's **global additive**
  error state at the linearization points ``x*`` chosen by a policy (design page sections 5-6).
  It is the reference of the compiled kernels (:mod:`swf_gtsam.factors.kernels`) and the
  window's path for groups without one. The window does not linearize through the
  CustomFactor, which calls back into Python once per factor (``benchmarks/bench_factors.py``
  times the native GTSAM factor, the CustomFactor and this path).
"""

from __future__ import annotations

import weakref
from abc import ABC, abstractmethod
from collections.abc import Sequence
from enum import Enum
from typing import Any

import gtsam
import numpy as np

from swf_gtsam.derived import derived
from swf_gtsam.errors import NonFiniteError, UnknownKeyError, ValueTypeError
from swf_gtsam.geometry import global_D_local
from swf_gtsam.keys import format_key, parse_key
from swf_gtsam.noise import Noise, as_noise

__all__ = [
    "StateKind",
    "PlanarFactor",
    "key_name",
    "stack_parameters",
    "state_from_value",
    "planar_factor_of",
]

#: ``CustomFactor`` -> the ``PlanarFactor`` it wraps, so that our factors pushed into a
#: ``gtsam.NonlinearFactorGraph`` are recognised when they come back (pybind keeps the identity).
_WRAPPED: weakref.WeakKeyDictionary[gtsam.CustomFactor, PlanarFactor] = weakref.WeakKeyDictionary()


def planar_factor_of(factor: Any) -> PlanarFactor | None:
    """The package factor behind a ``CustomFactor`` made by :meth:`PlanarFactor.as_gtsam`."""
    if isinstance(factor, PlanarFactor):
        return factor
    try:
        return _WRAPPED.get(factor)
    except TypeError:
        return None


class StateKind(str, Enum):
    """The kinds of state a window holds.

    The planar SLAM states of the paper, ``POSE`` (``Pose2``, ``[x, y, phi]``) and ``POINT``
    (``Point2``), and the generic value types of GTSAM factors (:mod:`swf_gtsam.value_types`):
    ``POSE3``, ``POINT3``, ``ROT2``, ``ROT3``, ``SO3``, ``NAVSTATE`` (``gtsam.NavState``:
    attitude, position, velocity), ``UNIT3`` (``gtsam.Unit3``: a direction), plain vectors
    ``VECTOR<n>`` (a 2- or 3-vector is a ``Point2`` / ``Point3``: GTSAM's point types are its
    2- and 3-vectors), ``DOUBLE`` (a scalar) and ``BIAS`` (``gtsam.imuBias.ConstantBias``,
    ``[accelerometer, gyroscope]``).

    Plain attributes (read in the window's inner loop):

    - ``dim``: the tangent dimension (3 for a ``Pose2``, 6 for a ``Pose3``);
    - ``width``: the length of the stored array (a ``Pose3`` is ``[R row-major, t]``, 12);
    - ``planar``: a state of the paper's planar window (``POSE`` / ``POINT``);
    - ``is_pose``: a pose of the window (needs a timestamp under a lag, counted by
      ``max_poses``); ``is_landmark``: a landmark (held out until fixed, counted by
      ``max_landmarks``). A rotation or a vector is neither: it leaves by its timestamp only.
    """

    POSE = "pose"
    POINT = "point"
    POSE3 = "pose3"
    POINT3 = "point3"
    ROT2 = "rot2"
    ROT3 = "rot3"
    SO3 = "so3"
    NAVSTATE = "navstate"
    UNIT3 = "unit3"
    DOUBLE = "double"
    BIAS = "bias"
    VECTOR1 = "vector1"
    VECTOR4 = "vector4"
    VECTOR5 = "vector5"
    VECTOR6 = "vector6"
    VECTOR7 = "vector7"
    VECTOR8 = "vector8"
    VECTOR9 = "vector9"
    VECTOR10 = "vector10"
    VECTOR11 = "vector11"
    VECTOR12 = "vector12"

    dim: int
    width: int
    planar: bool
    is_pose: bool
    is_landmark: bool

    def __init__(self, value: str) -> None:
        dims = {
            "pose": 3, "point": 2, "pose3": 6, "point3": 3, "rot2": 1, "rot3": 3, "so3": 3,
            "navstate": 9, "unit3": 2, "double": 1, "bias": 6,
        }  # fmt: skip
        widths = {"pose3": 12, "rot3": 9, "so3": 9, "navstate": 15, "unit3": 3}
        self.dim = dims[value] if value in dims else int(value.removeprefix("vector"))
        self.width = widths.get(value, self.dim)
        self.planar = value in ("pose", "point")
        self.is_pose = value in ("pose", "pose3", "navstate")
        self.is_landmark = value in ("point", "point3")

    @classmethod
    def vector(cls, n: int) -> StateKind:
        """The kind of a plain ``n``-vector (``POINT`` / ``POINT3`` for 2 / 3).

        Raises:
            ValueTypeError: no kind for that length.
        """
        special = {2: cls.POINT, 3: cls.POINT3}
        if n in special:
            return special[n]
        try:
            return cls(f"vector{n}")
        except ValueError as exc:
            raise ValueTypeError(f"vectors of length {n} are not supported (1 to 12)") from exc


#: A readable key: GTSAM's symbol form (``x12``) where the key is a symbol; the one
#: formatter of :mod:`swf_gtsam.keys` under the name the factor modules use.
key_name = format_key


def state_from_value(value: Any, kind: StateKind, key: int) -> np.ndarray:
    """``[x, y, phi]`` or ``[x, y]`` from a ``gtsam.Pose2`` / ``gtsam.Point2`` / array.

    A pose given as an array ``[x, y, phi]`` is accepted as it is (heading not wrapped).

    Raises:
        ValueTypeError: the value does not fit the kind of state.
        NonFiniteError: the value has NaN or infinite entries.
    """
    if isinstance(value, gtsam.Pose2):
        if kind is not StateKind.POSE:
            raise ValueTypeError(f"key {key_name(key)}: expected a Point2, got a Pose2")
        arr = np.array([value.x(), value.y(), value.theta()])
    else:
        try:
            arr = np.asarray(value, dtype=float).reshape(-1)
        except (TypeError, ValueError) as exc:
            raise ValueTypeError(
                f"key {key_name(key)}: cannot read {type(value).__name__} as a {kind.value}"
            ) from exc
        if arr.shape != (kind.dim,):
            want = "Pose2 ([x, y, phi])" if kind is StateKind.POSE else "Point2 (2-vector)"
            raise ValueTypeError(
                f"key {key_name(key)}: expected a {want}, got {type(value).__name__} "
                f"of shape {arr.shape}"
            )
    if not np.isfinite(arr).all():
        raise NonFiniteError(f"key {key_name(key)}: value is not finite: {arr.tolist()}")
    return arr


def stack_parameters(factors: Sequence[PlanarFactor]) -> dict[str, np.ndarray]:
    """Stack the measurement parameters of same-type factors along a new first axis."""
    per_factor = [f.parameters() for f in factors]
    # np.array of same-shape arrays is np.stack's copy without its per-call argument checks,
    # which cost more than the copy of a few small arrays
    return {name: np.array([p[name] for p in per_factor]) for name in per_factor[0]}


class PlanarFactor(ABC):
    """A factor on planar poses / points with analytic Jacobians in the global error state.

    Subclasses set :attr:`state_kinds` and implement :meth:`parameters`, :meth:`evaluate`.
    """

    #: Kind of each state the factor connects, in key order (a class attribute, except for
    #: :class:`PriorFactor` which sets it per instance).
    state_kinds: tuple[StateKind, ...]

    def __init__(self, keys: Sequence[int], noise_model: Any, dim: int) -> None:
        self.keys: tuple[int, ...] = tuple(parse_key(k, type(self).__name__) for k in keys)
        if len(self.keys) != len(self.state_kinds):
            raise ValueTypeError(
                f"{type(self).__name__} takes {len(self.state_kinds)} keys, got {len(self.keys)}"
            )
        self.dim = dim
        self.noise: Noise = as_noise(noise_model, dim, self.describe)
        self._gtsam_factor: gtsam.CustomFactor | None = None

    def describe(self) -> str:
        """``Name(x1, l3)``: the factor type and its keys, for messages."""
        return f"{type(self).__name__}({', '.join(key_name(k) for k in self.keys)})"

    def __repr__(self) -> str:
        return self.describe()

    @property
    def signature(self) -> tuple[type, Any]:
        """Factors with equal signatures are stacked and evaluated together.

        ``(type, dim)`` for the package's types; the second entry is any comparable value
        (generic factors add their structure to it).
        """
        return (type(self), self.dim)

    @derived
    def group_key(self) -> tuple[Any, ...]:
        """``(*signature, state_kinds)``: the stacking key (computed once; both are fixed)."""
        return (*self.signature, self.state_kinds)

    @classmethod
    def inherits(cls, owner: type, name: str) -> bool:
        """Whether ``cls`` uses ``owner``'s classmethod ``name`` unchanged (no override)."""
        return getattr(cls, name).__func__ is getattr(owner, name).__func__  # type: ignore[no-any-return]

    @classmethod
    def kernel_inputs(
        cls, params: dict[str, np.ndarray], kinds: tuple[StateKind, ...]
    ) -> tuple[int, np.ndarray] | None:
        """Type code and ``(N, p)`` packed parameters for :mod:`swf_gtsam.factors.kernels`.

        None (the default, e.g. for a user's own factor type): the window evaluates the group
        with the vectorized :meth:`evaluate`.
        """
        return None

    @abstractmethod
    def parameters(self) -> dict[str, np.ndarray]:
        """The measurement and constants of this factor, one array per name."""

    @classmethod
    @abstractmethod
    def evaluate(
        cls,
        params: dict[str, np.ndarray],
        states_hat: Sequence[np.ndarray],
        states_star: Sequence[np.ndarray] | None,
        keys: np.ndarray,
    ) -> tuple[np.ndarray, list[np.ndarray] | None]:
        """Residuals at ``states_hat`` and global-error-state Jacobians at ``states_star``.

        Args:
            params: stacked :meth:`parameters` of N factors.
            states_hat: per key slot, the ``(N, dim)`` current estimates (residual point).
            states_star: per key slot, the ``(N, dim)`` linearization points, or None for no
                Jacobians.
            keys: ``(N, n_keys)`` keys, for error messages.

        Returns:
            ``r`` of shape ``(N, d)`` (unwhitened) and, per key slot, ``error_D_state`` of
            shape ``(N, d, dim)``.
        """

    # -- single-factor convenience -------------------------------------------------------

    def _evaluate_one(
        self, states_hat: Sequence[np.ndarray], states_star: Sequence[np.ndarray] | None
    ) -> tuple[np.ndarray, list[np.ndarray] | None]:
        params = {k: v[None] for k, v in self.parameters().items()}
        hat = [np.asarray(s, dtype=float)[None] for s in states_hat]
        star = (
            None if states_star is None else [np.asarray(s, dtype=float)[None] for s in states_star]
        )
        r, jac = self.evaluate(params, hat, star, np.array([self.keys]))
        return r[0], None if jac is None else [j[0] for j in jac]

    def residual(self, *states: np.ndarray) -> np.ndarray:
        """Unwhitened residual at the given states (one array per key)."""
        return self._evaluate_one(states, None)[0]

    def jacobians_global(self, *states: np.ndarray) -> list[np.ndarray]:
        """``error_D_state`` in the paper's global additive error state at the given point."""
        jac = self._evaluate_one(states, states)[1]
        assert jac is not None
        return jac

    def linearize_global(
        self, states_hat: Sequence[np.ndarray], states_star: Sequence[np.ndarray]
    ) -> tuple[np.ndarray, list[np.ndarray]]:
        """Residual at ``states_hat`` and global Jacobians at the linearization point."""
        r, jac = self._evaluate_one(states_hat, states_star)
        assert jac is not None
        return r, jac

    def jacobians_local(self, *states: np.ndarray) -> list[np.ndarray]:
        """Jacobians for GTSAM's local increments at ``states``: ``H_global @ global_D_local``."""
        jac = self.jacobians_global(*states)
        return [
            j @ global_D_local(s[2]) if kind is StateKind.POSE else j
            for j, s, kind in zip(jac, states, self.state_kinds, strict=True)
        ]

    # -- GTSAM face ----------------------------------------------------------------------

    def states_from_values(self, values: gtsam.Values) -> list[np.ndarray]:
        """Read this factor's states from a ``gtsam.Values``.

        Raises:
            UnknownKeyError: a key has no value.
            ValueTypeError: a value has the wrong type (e.g. a Point2 for a pose key).
        """
        out = []
        for key, kind in zip(self.keys, self.state_kinds, strict=True):
            if not values.exists(key):
                raise UnknownKeyError(f"{self.describe()}: no value for key {key_name(key)}")
            try:
                value = values.atPose2(key) if kind is StateKind.POSE else values.atPoint2(key)
            except RuntimeError as exc:
                want = "Pose2" if kind is StateKind.POSE else "Point2"
                raise ValueTypeError(
                    f"{self.describe()}: key {key_name(key)} does not hold a {want}"
                ) from exc
            out.append(state_from_value(value, kind, key))
        return out

    def as_gtsam(self) -> gtsam.CustomFactor:
        """The factor as a ``gtsam.CustomFactor`` (same residual, same noise model).

        The ``CustomFactor`` is made once and cached; it keeps this factor alive (its callback
        refers to it), so the pair lives as long as either is referenced, by Python or by a
        GTSAM graph.
        """
        if self._gtsam_factor is None:
            self._gtsam_factor = gtsam.CustomFactor(
                self.noise.model, list(self.keys), self._gtsam_error
            )
            _WRAPPED[self._gtsam_factor] = self
        return self._gtsam_factor

    def _gtsam_error(self, _: gtsam.CustomFactor, values: gtsam.Values, H: Any) -> np.ndarray:
        states = self.states_from_values(values)
        if H is None:
            return self.residual(*states)
        r, jac = self._evaluate_one(states, states)
        assert jac is not None
        for i, (j, s, kind) in enumerate(zip(jac, states, self.state_kinds, strict=True)):
            H[i] = j @ global_D_local(s[2]) if kind is StateKind.POSE else j
        return r

    def error(self, values: gtsam.Values) -> float:
        """GTSAM's ``error(values)``: 0.5 |R r|^2, or the robust loss of |R r|."""
        return float(self.as_gtsam().error(values))
