"""Checkpoint / restore of a sliding window: its :class:`SmootherConfig` and :class:`WindowState`.

A checkpoint is **one ``.npz`` file** (``numpy.savez``, uncompressed, no pickled objects; read
with ``np.load(allow_pickle=False)``) that holds everything a
:class:`~swf_gtsam.window.smoother.SlidingWindowSmoother` needs to continue bit-identically: its
configuration (:meth:`SmootherConfig.to_dict`) and the whole
:class:`~swf_gtsam.window.state.WindowState` (estimates, factors, marginal priors, window
bookkeeping). Nothing in it is executable. Factor types are written and rebuilt through a
registry (:func:`register_factor_type`: type name -> class and constructor from parameters).

Format (version :data:`FORMAT_VERSION` = 6)
-------------------------------------------

``header`` (``uint8``)
    UTF-8 JSON object::

        {"format": "swf_gtsam.checkpoint", "version": 6, "swf_gtsam": "0.1.0",
         "config": {"lag": float | null, "max_poses": int | null, "max_landmarks": int | null,
                    "min_old_landmarks": int, "old_landmark_rule": "with_prior" | "earliest",
                    "linearization": "std" | "pl" | "oc" | "inv", "max_step": float | null,
                    "anchor_free_prior": bool,   # version 2; version 1 files: true
                    "map_size": int | null,      # version 3; older files: 0
                    "runaway_guard": bool,       # optional; missing: false
                    "params": {"type": "GaussNewton" | "LevenbergMarquardt",
                               "max_iterations": int, "relative_error_tol": float,
                               "absolute_error_tol": float, "error_tol": float,
                               # LM only:
                               "lambda_initial", "lambda_factor", "lambda_upper_bound",
                               "lambda_lower_bound": float, "diagonal_damping": bool,
                               "use_fixed_lambda_factor": bool}},
         "state": {"next_slot": int, "sequence": int, "has_prior": bool,
                   "has_prior_free": bool},
         "solve": {"converged": bool, "kept_rows": bool,     # version 5 (see below)
                   "lambda_final": float | null},          # version 6
         "factors": [{"slot": int, "type": a registered type name (the package's:
                              "OdometryFactor" | "BearingFactor" | "RangeFactor"
                              | "BearingRangeFactor" | "RelativePositionFactor" | "PriorFactor"),
                      "keys": [int, ...],
                      "parameters": {name: [offset, shape]},   # into factors.parameters
                      "noise": {"model": "Unit" | "Isotropic" | "Diagonal" | "Gaussian",
                                "dim": int, "data": [offset, size],   # into factors.noise
                                "robust": null | {"type": "Huber" | "Cauchy" | ...,
                                                  "parameter": float | null,
                                                  "reweight": "Block" | "Scalar"}}}]}

    The JSON floats are written with Python's ``repr`` (exact round trip). Noise data: nothing
    (``Unit``), ``sigma`` (``Isotropic``), the sigmas (``Diagonal``) or the row-major
    square-root information ``R`` (``Gaussian``).

Arrays (keys are ``uint64``; kinds ``uint8``, 0 = pose, 1 = point; every map is stored in its
insertion order, which the smoother's summation order depends on)
    ``factors.parameters``, ``factors.noise`` (``float64``): the concatenated data above;
    ``estimate.*``, ``delta.*``: vector maps as ``.keys``, ``.sizes`` (``int64``), ``.data``;
    ``kinds.*``, ``marginalized.*``: ``.keys``, ``.values`` (``uint8``);
    ``timestamps.*``: ``.keys``, ``.values`` (``float64``);
    ``tracks.*``, ``last_seen.*``, ``entry_order.*``: ``.keys``, ``.values`` (``int64``);
    ``pose_order.*``: ``.keys``, ``.time`` (``float64``), ``.seq`` (``int64``);
    ``held_out.keys``; ``map_keys.keys`` (version 3; the map landmarks, ascending);
    ``prior.*`` and ``prior_free.*`` (if present): ``.keys``, ``.kinds``, ``.information``,
    ``.gradient``, ``.constant`` (shape ``(1,)``), and the vector maps
    ``.expansion_point.*``, ``.prior_estimates.*``; for the ``inv`` policy's priors (in its
    invariant coordinates, :class:`~swf_gtsam.window.invariant.InvariantPrior`) also
    ``.centre`` (``float64``, shape ``(2,)``), ``.anchor`` (``uint64``, shape ``(1,)``, or
    ``(0,)`` for none) and ``.departed`` (``float64``, shape ``(3,)``: the centre's running sum
    of the landmarks that left; read as zeros when missing). Version 4: a prior whose map is
    held as a conditional (:class:`~swf_gtsam.window.map_conditional.MappedPrior`) writes its
    window's prior in these arrays and the map in ``.map.*``
    (:func:`~swf_gtsam.window.map_conditional.checkpoint_arrays`).

The last solve (``solve``, version 5; :class:`SolveRecord`)
    ``converged``: whether the last update's solve converged (``UpdateResult.converged``; the
    precondition of ``SmootherConfig.skip_solve_for_odometry``); ``kept_rows``: whether the
    smoother held the active factors as rows of that solve (``SlidingWindowSmoother.kept_rows``,
    which the next update groups its window from and the covariances sum the window system
    from). The rows themselves are not stored: they are the window's solve factors grouped on
    its solve layout, rebuilt on load (:func:`rebuild_kept_rows`), which gives the same groups
    in the same order as the rows the uninterrupted smoother kept, so the next update and every
    covariance continue bit for bit. A value other than ``true`` / ``false``, or ``kept_rows``
    on a window with no state to solve, is refused naming the field. Files of versions 1-4 do
    not know whether the last solve converged: they load as not converged (the first odometry
    step after the restore is solved in full, as before version 5) with the kept rows rebuilt
    when the window has states to solve; everything but the shortcut's first step continues bit
    for bit. ``lambda_final`` (version 6): the LM lambda the last update's solve ended with
    (``UpdateResult.lambda_final``), where ``SmootherConfig.carry_lambda`` starts the next
    solve; ``null`` when there is none (no update yet, a failed update). It must be ``null`` or
    a finite number ``>= 0``, else it is refused naming ``solve.lambda_final``. Version 5 files
    load with ``null``: with ``carry_lambda`` the first solve after the restore then starts at
    ``lambda_initial`` (everything else continues bit for bit).

Robust noise models: GTSAM's Python API has no accessor for an M-estimator's parameter, so it is
read from the estimator's own ``serialize()`` text; the estimator is rebuilt as
``Type.Create(parameter, reweight)`` and its ``serialize()`` compared with the original. If they
differ (an estimator with more than one free parameter, a custom one), :meth:`save` raises
:class:`~swf_gtsam.errors.CheckpointError` instead of writing a checkpoint that loses it. Every
Gaussian part is checked the same way (rebuilt, ``R`` compared bit for bit).

A file that is not an ``.npz`` (random bytes, truncated, garbled), an ``.npz`` without this
header (foreign), or a header with a newer ``version`` raises ``CheckpointError``.
"""

from __future__ import annotations

import io
import json
import math
import os
import zipfile
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, NamedTuple

import gtsam
import numpy as np

from swf_gtsam.errors import CheckpointError, SwfError
from swf_gtsam.factors.base import PlanarFactor, StateKind, key_name
from swf_gtsam.factors.measurement import (
    BearingFactor,
    BearingRangeFactor,
    MeasurementFactor,
    RangeFactor,
    RelativePositionFactor,
)
from swf_gtsam.factors.odometry import OdometryFactor
from swf_gtsam.factors.prior import PriorFactor
from swf_gtsam.window.config import SmootherConfig
from swf_gtsam.window.groups import GroupCache, group_factors
from swf_gtsam.window.invariant import InvariantPrior
from swf_gtsam.window.map_conditional import MappedPrior, checkpoint_arrays, from_checkpoint_arrays
from swf_gtsam.window.marginal_prior import MarginalPrior
from swf_gtsam.window.policies import Linearization
from swf_gtsam.window.solver import KeptRows
from swf_gtsam.window.staged import StagedMap
from swf_gtsam.window.state import WindowState

__all__ = [
    "FORMAT",
    "FORMAT_VERSION",
    "FactorBuilder",
    "SolveRecord",
    "Restored",
    "register_factor_type",
    "save_checkpoint",
    "load_checkpoint",
    "restore_checkpoint",
    "rebuild_kept_rows",
]

#: The ``format`` field of the header.
FORMAT = "swf_gtsam.checkpoint"
#: The newest format version this module reads and the one it writes.
FORMAT_VERSION = 6


class SolveRecord(NamedTuple):
    """What a smoother knows about its last solve beyond its state (header field ``solve``).

    ``converged``: the last update's solve converged; ``kept_rows``: its active factors are
    held as rows of that solve (:class:`~swf_gtsam.window.solver.KeptRows`); ``lambda_final``:
    the LM lambda that solve ended with (``SmootherConfig.carry_lambda``'s next start; None:
    none).
    """

    converged: bool = False
    kept_rows: bool = False
    lambda_final: float | None = None


#: The record of a smoother that has not solved (or whose last update failed).
NO_SOLVE = SolveRecord()


class Restored(NamedTuple):
    """A checkpoint's contents: configuration, window state and the last solve's record."""

    config: SmootherConfig
    state: WindowState
    solve: SolveRecord


_KIND_CODE = {StateKind.POSE: 0, StateKind.POINT: 1}
_CODE_KIND = {0: StateKind.POSE, 1: StateKind.POINT}
_MEST = gtsam.noiseModel.mEstimator

#: Rebuilds a factor from its keys, its ``parameters()`` and its GTSAM noise model.
FactorBuilder = Callable[[list[int], dict[str, np.ndarray], Any], PlanarFactor]
_FACTOR_TYPES: dict[str, tuple[type[PlanarFactor], FactorBuilder]] = {}


def register_factor_type(cls: type[PlanarFactor], build: FactorBuilder) -> None:
    """Make factors of type ``cls`` (exactly) savable, under the name ``cls.__name__``.

    ``build(keys, parameters, noise_model)`` must give back an equal factor from the keys,
    the arrays of ``factor.parameters()`` and the noise model.
    """
    _FACTOR_TYPES[cls.__name__] = (cls, build)


register_factor_type(
    OdometryFactor, lambda keys, p, model: OdometryFactor(keys[0], keys[1], p["u"], model)
)
register_factor_type(PriorFactor, lambda keys, p, model: PriorFactor(keys[0], p["mean"], model))


def _measurement_builder(cls: type[MeasurementFactor]) -> FactorBuilder:
    return lambda keys, p, model: cls(keys[0], keys[1], p["z"], model, p["offset"])


for _cls in (BearingFactor, RangeFactor, BearingRangeFactor, RelativePositionFactor):
    register_factor_type(_cls, _measurement_builder(_cls))


# ----------------------------------------------------------------------------- writing


class _Writer:
    """Collects arrays and the JSON header."""

    def __init__(self) -> None:
        self.arrays: dict[str, np.ndarray] = {}
        self.params: list[np.ndarray] = []
        self.params_size = 0
        self.noise: list[np.ndarray] = []
        self.noise_size = 0

    def add_params(self, x: np.ndarray) -> list[Any]:
        x = np.asarray(x, dtype=np.float64)
        entry = [self.params_size, list(x.shape)]
        self.params.append(x.reshape(-1))
        self.params_size += x.size
        return entry

    def add_noise(self, x: np.ndarray) -> list[int]:
        x = np.asarray(x, dtype=np.float64).reshape(-1)
        entry = [self.noise_size, int(x.size)]
        self.noise.append(x)
        self.noise_size += x.size
        return entry

    def vector_map(self, name: str, m: Mapping[int, np.ndarray]) -> None:
        keys = list(m)
        self.arrays[f"{name}.keys"] = np.array(keys, dtype=np.uint64)
        vals = [np.asarray(m[k], dtype=np.float64).reshape(-1) for k in keys]
        self.arrays[f"{name}.sizes"] = np.array([v.size for v in vals], dtype=np.int64)
        self.arrays[f"{name}.data"] = np.concatenate(vals) if vals else np.zeros(0)

    def scalar_map(self, name: str, m: Mapping[int, Any], dtype: Any) -> None:
        keys = list(m)
        self.arrays[f"{name}.keys"] = np.array(keys, dtype=np.uint64)
        if dtype is np.uint8:
            vals: list[Any] = [_KIND_CODE[m[k]] for k in keys]
        else:
            vals = [m[k] for k in keys]
        self.arrays[f"{name}.values"] = np.array(vals, dtype=dtype)


def _robust_json(robust: Any, what: str) -> dict[str, Any]:
    """Type, parameter and reweight scheme of an M-estimator, verified by rebuilding it."""
    name = type(robust).__name__
    cls = getattr(_MEST, name, None)
    try:
        text = str(robust.serialize())
    except (RuntimeError, AttributeError) as exc:
        raise CheckpointError(f"{what}: cannot read the {name} robust estimator") from exc
    tokens = text.split("\n", 1)[1].split() if "\n" in text else []
    # "<class ids 0 0 0> <reweight> <parameter> [derived fields]"
    parameter: float | None = None
    reweight = "Block"
    try:
        reweight = "Block" if int(tokens[3]) == 1 else "Scalar"
        if len(tokens) > 4:
            parameter = float(tokens[4])
    except (IndexError, ValueError):
        cls = None
    entry = {"type": name, "parameter": parameter, "reweight": reweight}
    if cls is None or (parameter is not None and not math.isfinite(parameter)):
        raise CheckpointError(
            f"{what}: the parameter of the {name} robust estimator cannot be read from the "
            "gtsam Python API; refusing to write a checkpoint that would lose it"
        )
    try:
        rebuilt = _robust_from_json(entry)
        same = str(rebuilt.serialize()) == text
    except (SwfError, RuntimeError, TypeError, ValueError):
        same = False
    if not same:
        raise CheckpointError(
            f"{what}: the {name} robust estimator has parameters beyond the one the checkpoint "
            "can carry (rebuilt estimator differs); refusing to lose them"
        )
    return entry


def _noise_json(w: _Writer, factor: PlanarFactor) -> dict[str, Any]:
    what = factor.describe()
    model = factor.noise.model
    base = model.noise() if isinstance(model, gtsam.noiseModel.Robust) else model
    robust = factor.noise.robust
    if isinstance(base, gtsam.noiseModel.Unit):
        kind, data = "Unit", np.zeros(0)
    elif isinstance(base, gtsam.noiseModel.Isotropic):
        kind, data = "Isotropic", np.asarray(base.sigmas(), dtype=float)[:1]
    elif isinstance(base, gtsam.noiseModel.Diagonal):
        kind, data = "Diagonal", np.asarray(base.sigmas(), dtype=float)
    elif type(base) is gtsam.noiseModel.Gaussian:
        kind, data = "Gaussian", np.asarray(base.R(), dtype=float)
    else:
        raise CheckpointError(f"{what}: noise model {type(base).__name__} cannot be saved")
    entry: dict[str, Any] = {"model": kind, "dim": int(base.dim()), "data": None, "robust": None}
    rebuilt = _base_noise(kind, int(base.dim()), data)
    if type(rebuilt) is not type(base) or not np.array_equal(
        np.asarray(rebuilt.R()), np.asarray(base.R())
    ):
        raise CheckpointError(f"{what}: the {kind} noise model does not rebuild exactly")
    entry["data"] = w.add_noise(data)
    if robust is not None:
        entry["robust"] = _robust_json(robust, what)
    return entry


def _factor_json(w: _Writer, slot: int, factor: PlanarFactor) -> dict[str, Any]:
    name = type(factor).__name__
    if _FACTOR_TYPES.get(name, (None,))[0] is not type(factor):
        raise CheckpointError(f"{factor.describe()}: factor type {name} cannot be saved")
    return {
        "slot": int(slot),
        "type": name,
        "keys": [int(k) for k in factor.keys],
        "parameters": {k: w.add_params(v) for k, v in factor.parameters().items()},
        "noise": _noise_json(w, factor),
    }


def _write_prior(w: _Writer, name: str, prior: MarginalPrior) -> None:
    if isinstance(prior, MappedPrior):  # the window's prior here, the map's conditional apart
        w.arrays.update(checkpoint_arrays(prior, name))
        prior = prior.window
    w.arrays[f"{name}.keys"] = np.array(prior.keys, dtype=np.uint64)
    w.arrays[f"{name}.kinds"] = np.array([_KIND_CODE[k] for k in prior.kinds], dtype=np.uint8)
    w.arrays[f"{name}.information"] = np.asarray(prior.information, dtype=np.float64)
    w.arrays[f"{name}.gradient"] = np.asarray(prior.gradient, dtype=np.float64)
    w.arrays[f"{name}.constant"] = np.array([prior.constant], dtype=np.float64)
    w.vector_map(f"{name}.expansion_point", prior.expansion_point)
    w.vector_map(f"{name}.prior_estimates", prior.prior_estimates)
    if isinstance(prior, InvariantPrior):
        w.arrays[f"{name}.centre"] = np.array(prior.centre, dtype=np.float64)
        anchor = [] if prior.anchor is None else [prior.anchor]
        w.arrays[f"{name}.anchor"] = np.array(anchor, dtype=np.uint64)
        w.arrays[f"{name}.departed"] = np.array(prior.departed, dtype=np.float64)


def save_checkpoint(
    path: str | os.PathLike[str],
    config: SmootherConfig,
    st: WindowState,
    solve: SolveRecord = NO_SOLVE,
) -> Path:
    """Write a window to ``path`` (see the module docstring); returns the path written.

    ``solve``: the smoother's record of its last solve (default: none, as a smoother that
    has not updated).

    The file is written to a temporary name and renamed, so an interrupted save never leaves
    a half-written checkpoint under ``path``.

    Raises:
        CheckpointError: a factor or noise model that cannot be saved exactly.
    """
    from swf_gtsam import __version__

    for source in (st.kinds, st.marginalized):
        for key, kind in source.items():
            if kind not in _KIND_CODE:
                raise CheckpointError(
                    f"key {key_name(key)}: a {kind.value} state cannot be saved (checkpoints "
                    "hold Pose2 / Point2 windows only)"
                )
    w = _Writer()
    factors = [_factor_json(w, slot, f) for slot, f in st.factors.items()]
    w.arrays["factors.parameters"] = (
        np.concatenate(w.params) if w.params else np.zeros(0, dtype=np.float64)
    )
    w.arrays["factors.noise"] = np.concatenate(w.noise) if w.noise else np.zeros(0)
    w.vector_map("estimate", st.estimate)
    w.vector_map("delta", st.delta)
    w.scalar_map("kinds", st.kinds, np.uint8)
    w.scalar_map("marginalized", st.marginalized, np.uint8)
    w.scalar_map("timestamps", st.timestamps, np.float64)
    w.scalar_map("tracks", st.tracks, np.int64)
    w.scalar_map("last_seen", st.last_seen, np.int64)
    w.scalar_map("entry_order", st.entry_order, np.int64)
    w.arrays["pose_order.keys"] = np.array(list(st.pose_order), dtype=np.uint64)
    w.arrays["pose_order.time"] = np.array(
        [float(v[0]) for v in st.pose_order.values()], dtype=np.float64
    )
    w.arrays["pose_order.seq"] = np.array([v[1] for v in st.pose_order.values()], dtype=np.int64)
    w.arrays["held_out.keys"] = np.array(list(st.held_out), dtype=np.uint64)
    w.arrays["map_keys.keys"] = np.array(sorted(st.map_keys), dtype=np.uint64)
    if st.prior is not None:
        _write_prior(w, "prior", st.prior)
    if st.prior_free is not None:
        _write_prior(w, "prior_free", st.prior_free)
    header = {
        "format": FORMAT,
        "version": FORMAT_VERSION,
        "swf_gtsam": __version__,
        "config": config.to_dict(),
        "state": {
            "next_slot": int(st.next_slot),
            "sequence": int(st.sequence),
            "has_prior": st.prior is not None,
            "has_prior_free": st.prior_free is not None,
        },
        "solve": {
            "converged": bool(solve.converged),
            "kept_rows": bool(solve.kept_rows),
            "lambda_final": None if solve.lambda_final is None else float(solve.lambda_final),
        },
        "factors": factors,
    }
    text = json.dumps(header, allow_nan=False)
    w.arrays["header"] = np.frombuffer(text.encode("utf-8"), dtype=np.uint8)
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        np.savez(fh, **w.arrays)  # type: ignore[arg-type]
    os.replace(tmp, path)
    return path


# ----------------------------------------------------------------------------- reading


def _base_noise(kind: str, dim: int, data: np.ndarray) -> Any:
    if kind == "Unit":
        return gtsam.noiseModel.Unit.Create(dim)
    if kind == "Isotropic":
        return gtsam.noiseModel.Isotropic.Sigma(dim, float(data[0]))
    if kind == "Diagonal":
        return gtsam.noiseModel.Diagonal.Sigmas(np.asarray(data, dtype=float), False)
    if kind == "Gaussian":
        return gtsam.noiseModel.Gaussian.SqrtInformation(
            np.asarray(data, dtype=float).reshape(dim, dim), False
        )
    raise CheckpointError(f"unknown noise model {kind!r}")


def _robust_from_json(entry: Mapping[str, Any]) -> Any:
    name = str(entry["type"])
    cls = getattr(_MEST, name, None)
    if cls is None or not hasattr(cls, "Create"):
        raise CheckpointError(f"unknown robust estimator {name!r}")
    scheme = cls.ReweightScheme.Block if entry["reweight"] == "Block" else cls.ReweightScheme.Scalar
    if entry["parameter"] is None:
        return cls.Create()
    return cls.Create(float(entry["parameter"]), scheme)


def _noise_from_json(entry: Mapping[str, Any], noise: np.ndarray) -> Any:
    offset, size = entry["data"]
    data = noise[int(offset) : int(offset) + int(size)]
    if data.size != int(size):
        raise CheckpointError("noise data out of range")
    base = _base_noise(str(entry["model"]), int(entry["dim"]), data)
    if entry["robust"] is None:
        return base
    return gtsam.noiseModel.Robust.Create(_robust_from_json(entry["robust"]), base)


def _factor_from_json(entry: Mapping[str, Any], params: np.ndarray, noise: np.ndarray) -> Any:
    p: dict[str, np.ndarray] = {}
    for name, (offset, shape) in entry["parameters"].items():
        size = int(np.prod(shape)) if shape else 1
        chunk = params[int(offset) : int(offset) + size]
        if chunk.size != size:
            raise CheckpointError("factor parameters out of range")
        p[str(name)] = chunk.reshape(shape).copy()
    model = _noise_from_json(entry["noise"], noise)
    keys = [int(k) for k in entry["keys"]]
    kind = str(entry["type"])
    if kind not in _FACTOR_TYPES:
        raise CheckpointError(f"unknown factor type {kind!r}")
    return _FACTOR_TYPES[kind][1](keys, p, model)


class _Reader:
    def __init__(self, data: Mapping[str, np.ndarray]) -> None:
        self.data = data

    def get(self, name: str) -> np.ndarray:
        if name not in self.data:
            raise CheckpointError(f"array {name!r} missing")
        return self.data[name]

    def keys(self, name: str) -> list[int]:
        return [int(k) for k in self.get(f"{name}.keys").astype(np.uint64)]

    def vector_map(self, name: str) -> dict[int, np.ndarray]:
        keys = self.keys(name)
        sizes = self.get(f"{name}.sizes")
        data = self.get(f"{name}.data")
        if len(sizes) != len(keys) or int(np.sum(sizes)) != data.size:
            raise CheckpointError(f"{name}: sizes do not match the data")
        out: dict[int, np.ndarray] = {}
        offset = 0
        for k, n in zip(keys, sizes, strict=True):
            out[k] = data[offset : offset + int(n)].astype(np.float64).copy()
            offset += int(n)
        return out

    def scalar_map(self, name: str) -> list[tuple[int, Any]]:
        keys = self.keys(name)
        values = self.get(f"{name}.values")
        if len(values) != len(keys):
            raise CheckpointError(f"{name}: keys and values differ in length")
        return list(zip(keys, values.tolist(), strict=True))

    def kind_map(self, name: str) -> dict[int, StateKind]:
        return {k: _CODE_KIND[int(v)] for k, v in self.scalar_map(name)}

    def prior(self, name: str) -> MarginalPrior:
        keys = tuple(self.keys(name))
        kinds = tuple(_CODE_KIND[int(c)] for c in self.get(f"{name}.kinds"))
        info = self.get(f"{name}.information").astype(np.float64)
        grad = self.get(f"{name}.gradient").astype(np.float64)
        n = sum(k.dim for k in kinds)
        if len(kinds) != len(keys) or info.shape != (n, n) or grad.shape != (n,):
            raise CheckpointError(f"{name}: shapes do not match its keys")
        fields = {
            "keys": keys,
            "kinds": kinds,
            "information": info.copy(),
            "gradient": grad.copy(),
            "expansion_point": self.vector_map(f"{name}.expansion_point"),
            "prior_estimates": self.vector_map(f"{name}.prior_estimates"),
            "constant": float(self.get(f"{name}.constant")[0]),
        }
        if f"{name}.map.keys" in self.data:  # version 4: the map held as a conditional
            try:
                return from_checkpoint_arrays(self.data, name, MarginalPrior(**fields))  # type: ignore[arg-type]
            except (KeyError, ValueError) as exc:
                raise CheckpointError(f"{name}: map conditional is malformed ({exc})") from exc
        if f"{name}.centre" not in self.data:
            return MarginalPrior(**fields)  # type: ignore[arg-type]
        centre = self.get(f"{name}.centre").astype(np.float64)
        anchor = [int(k) for k in self.get(f"{name}.anchor").astype(np.uint64)]
        if centre.shape != (2,) or len(anchor) > 1 or not set(anchor) <= set(keys):
            raise CheckpointError(f"{name}: invariant frame (centre, anchor) is malformed")
        departed = (0.0, 0.0, 0.0)  # files written before the running sum existed
        if f"{name}.departed" in self.data:
            d = self.get(f"{name}.departed").astype(np.float64)
            if d.shape != (3,):
                raise CheckpointError(f"{name}: invariant frame (departed) is malformed")
            departed = (float(d[0]), float(d[1]), float(d[2]))
        return InvariantPrior(
            **fields,  # type: ignore[arg-type]
            anchor=anchor[0] if anchor else None,
            centre=(float(centre[0]), float(centre[1])),
            departed=departed,
        )


def _read_npz(path: Path) -> dict[str, np.ndarray]:
    try:
        raw = path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read checkpoint ({exc})") from exc
    try:
        with np.load(io.BytesIO(raw), allow_pickle=False) as npz:
            return {name: npz[name] for name in npz.files}
    except (
        OSError,
        ValueError,
        EOFError,
        KeyError,
        zipfile.BadZipFile,
        zipfile.LargeZipFile,
        UnicodeDecodeError,
    ) as exc:
        raise CheckpointError(
            f"{path}: not a swf_gtsam checkpoint (not a readable .npz: {exc})"
        ) from exc


def _header(path: Path, data: Mapping[str, np.ndarray]) -> dict[str, Any]:
    raw = data.get("header")
    if raw is None or raw.dtype != np.uint8 or raw.ndim != 1:
        raise CheckpointError(f"{path}: not a swf_gtsam checkpoint (no header)")
    try:
        header = json.loads(raw.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CheckpointError(f"{path}: checkpoint header is garbled ({exc})") from exc
    if not isinstance(header, dict) or header.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not a swf_gtsam checkpoint (foreign header)")
    version = header.get("version")
    if not isinstance(version, int) or version < 1:
        raise CheckpointError(f"{path}: checkpoint version {version!r} is invalid")
    if version > FORMAT_VERSION:
        raise CheckpointError(
            f"{path}: checkpoint format version {version} is newer than this swf_gtsam reads "
            f"(<= {FORMAT_VERSION}); upgrade swf_gtsam"
        )
    return header


def load_checkpoint(path: str | os.PathLike[str]) -> tuple[SmootherConfig, WindowState]:
    """The config and window state of a file written by :func:`save_checkpoint`.

    Raises:
        CheckpointError: the file is unreadable, truncated, garbled, foreign, of a newer
            version, or inconsistent.
    """
    restored = restore_checkpoint(path)
    return restored.config, restored.state


def _solve_record(header: Mapping[str, Any], st: WindowState) -> SolveRecord:
    """The header's ``solve`` field; files before version 5: not converged (module docstring)."""
    if header["version"] < 5:
        return SolveRecord(converged=False, kept_rows=bool(st.solve_layout().keys))
    fields = SolveRecord._fields if header["version"] >= 6 else ("converged", "kept_rows")
    entry = header.get("solve")
    if not isinstance(entry, dict) or set(entry) != set(fields):
        raise CheckpointError(
            f"field 'solve' must be an object with the fields {list(fields)}, got {entry!r}"
        )
    for name in ("converged", "kept_rows"):
        if not isinstance(entry[name], bool):
            raise CheckpointError(
                f"field 'solve.{name}' must be true or false, got {entry[name]!r}"
            )
    lam = entry.get("lambda_final")
    if lam is not None and (
        isinstance(lam, bool)
        or not isinstance(lam, (int, float))
        or not math.isfinite(lam)
        or lam < 0
    ):
        raise CheckpointError(
            f"field 'solve.lambda_final' must be null or a finite number >= 0, got {lam!r}"
        )
    record = SolveRecord(
        converged=entry["converged"],
        kept_rows=entry["kept_rows"],
        lambda_final=None if lam is None else float(lam),
    )
    if record.kept_rows and not st.solve_layout().keys:
        raise CheckpointError(
            "field 'solve.kept_rows' is true, but the window has no state to solve"
        )
    return record


def rebuild_kept_rows(st: WindowState, group_cache: GroupCache | None = None) -> KeptRows:
    """The kept rows of a restored window: its solve factors grouped on its solve layout.

    Every row kept (the fold that followed the last solve already removed the others), the
    layout the window's solve layout and ``x_hat`` its estimates stacked on it (the solve's
    final estimate: the fold moves no window state). The groups are those the next update
    would make by grouping the window anew (:func:`~swf_gtsam.window.groups.group_factors`
    puts any subset of factors in the same canonical order), which is what extending the
    uninterrupted smoother's rows gives.
    """
    layout = st.solve_layout()
    groups = group_factors(st.solve_factors(), layout, group_cache)
    rows = [(g, np.ones(len(g.factors), dtype=bool)) for g in groups]
    return KeptRows(rows, layout, layout.stack(st.estimate))


def restore_checkpoint(path: str | os.PathLike[str]) -> Restored:
    """The config, window state and last solve's record of a file (:func:`save_checkpoint`).

    Nothing outside the returned objects is touched, so a refused file changes no smoother.

    Raises:
        CheckpointError: the file is unreadable, truncated, garbled, foreign, of a newer
            version, or inconsistent (a bad ``solve`` field is named).
    """
    path = Path(path)
    data = _read_npz(path)
    header = _header(path, data)
    try:
        cfg = dict(header["config"])
        if header["version"] < 2:  # version 1 smoothers always kept the anchor-free prior
            cfg["anchor_free_prior"] = True
        config = SmootherConfig.from_dict(cfg)
        r = _Reader(data)
        params = r.get("factors.parameters").astype(np.float64)
        noise = r.get("factors.noise").astype(np.float64)
        meta = header["state"]
        st = WindowState()
        st.factors = {
            int(e["slot"]): _factor_from_json(e, params, noise) for e in header["factors"]
        }
        st.estimate = r.vector_map("estimate")
        st.delta = r.vector_map("delta")
        st.kinds = r.kind_map("kinds")
        st.marginalized = StagedMap(r.kind_map("marginalized").items())
        st.timestamps = {k: float(v) for k, v in r.scalar_map("timestamps")}
        st.tracks = StagedMap((k, int(v)) for k, v in r.scalar_map("tracks"))
        st.last_seen = {k: int(v) for k, v in r.scalar_map("last_seen")}
        st.entry_order = {k: int(v) for k, v in r.scalar_map("entry_order")}
        keys = r.keys("pose_order")
        times = r.get("pose_order.time").tolist()
        seqs = r.get("pose_order.seq").tolist()
        if not len(keys) == len(times) == len(seqs):
            raise CheckpointError("pose_order: lengths differ")
        st.pose_order = {k: (float(t), int(s)) for k, t, s in zip(keys, times, seqs, strict=True)}
        st.held_out = set(r.keys("held_out"))
        st.map_keys = set(r.keys("map_keys")) if header["version"] >= 3 else set()
        if st.map_keys and config.map_size == 0:
            raise CheckpointError("map landmarks stored, but map_size is 0")
        st.next_slot = int(meta["next_slot"])
        st.sequence = int(meta["sequence"])
        st.prior = r.prior("prior") if meta["has_prior"] else None
        st.prior_free = r.prior("prior_free") if meta["has_prior_free"] else None
        if st.prior_free is not None and not config.anchor_free_prior:
            raise CheckpointError("anchor-free prior stored, but anchor_free_prior is off")
        invariant = config.linearization is Linearization.INV
        for prior in (st.prior, st.prior_free):
            if prior is not None and isinstance(prior, InvariantPrior) != invariant:
                raise CheckpointError(
                    f"marginal prior coordinates do not match linearization "
                    f"{config.linearization.value!r}"
                )
        _check_consistent(st)
        solve = _solve_record(header, st)
    except CheckpointError as exc:
        raise CheckpointError(f"{path}: corrupted checkpoint: {exc}") from exc
    except (SwfError, KeyError, TypeError, ValueError, IndexError, AttributeError) as exc:
        raise CheckpointError(
            f"{path}: corrupted checkpoint ({type(exc).__name__}: {exc})"
        ) from exc
    return Restored(config, st, solve)


def _check_consistent(st: WindowState) -> None:
    """Cross-checks that catch a garbled file which still parses."""
    if set(st.estimate) != set(st.kinds):
        raise CheckpointError("estimate and kinds name different keys")
    for k, x in st.estimate.items():
        if x.shape != (st.kinds[k].dim,) or not np.isfinite(x).all():
            raise CheckpointError(f"estimate of key {k} has a bad shape or is not finite")
    for f in st.factors.values():
        for k, kind in zip(f.keys, f.state_kinds, strict=True):
            if st.kinds.get(k) is not kind:
                raise CheckpointError(f"{f.describe()} refers to a key not in the window")
    if not set(st.pose_order) <= set(st.kinds) or not st.held_out <= set(st.kinds):
        raise CheckpointError("window bookkeeping names keys not in the window")
    if any(kind.is_pose and k not in st.pose_order for k, kind in st.kinds.items()):
        # the solve orders the poses by pose_order alone (WindowState.poses_oldest_first)
        raise CheckpointError("a pose of the window has no pose_order entry")
    if any(s >= st.next_slot for s in st.factors):
        raise CheckpointError("factor slot beyond next_slot")
    for prior in (st.prior, st.prior_free):
        if prior is not None and not set(prior.keys) <= set(st.kinds):
            raise CheckpointError("marginal prior on keys not in the window")
    in_prior = set(st.prior.keys) if st.prior is not None else set()
    if not st.map_keys <= in_prior or any(st.kinds[k] is not StateKind.POINT for k in st.map_keys):
        raise CheckpointError("map landmarks that are not landmarks of the marginal prior")
    touched = {k for f in st.factors.values() for k in f.keys}
    if not st.map_keys.isdisjoint(touched) or not st.map_keys.isdisjoint(st.held_out):
        raise CheckpointError("map landmarks with active factors or held out")
    if not st.map_keys.isdisjoint(st.timestamps):
        raise CheckpointError("map landmarks with a timestamp")
