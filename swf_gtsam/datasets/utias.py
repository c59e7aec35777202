"""The UTIAS "Lost in the Woods" data set (``dataset2.mat``) as a :class:`Stream`.

Fields (see ``/work/shared/data/README.md``): times ``t``, wheel odometry ``v``, ``om``, laser
range/bearing ``r``, ``b`` to 17 tubes (``r == 0``: not seen), true landmarks ``l``, Vicon
truth ``x_true, y_true, th_true`` valid where ``true_valid``, laser offset ``d`` and the noise
variances ``r_var, b_var, v_var, om_var``.

Odometry. Raw step ``j`` (``t[j-1] -> t[j]``) holds ``v[j-1], om[j-1]`` over
``dt = t[j] - t[j-1]`` (zero-order hold; measured against the truth over the whole run this fits
the heading change better than ``om[j]``: per-step RMS 0.0067 rad against 0.0088 rad) and moves
on an arc (:mod:`swf_gtsam.datasets._unicycle`):

    u_j = [v dt sin(a)/a, v dt (1 - cos a)/a, a],   a = om dt
    Q_j = G diag(v_var, om_var) G^T + diag(0, lateral_sigma^2, 0),   G = du_j/d[v, om]

With ``subsample=k`` only every ``k``-th raw step is kept; the odometry of a kept step is the
composition ``u_(i+1) (+) ... (+) u_(i+k)`` of the raw motions since the previous kept step,
expressed in the frame of that pose, with its covariance propagated to first order (each raw
step contributes its own lateral variance, so ``Q`` is positive definite). Observations are
those of the kept raw step only; the ones in between are dropped.

Observations: every ``r[i, j] != 0`` gives landmark ``j`` (0..16), kind ``BEARING_RANGE``,
``z = [b, r]``, ``R = diag(b_var, r_var)``, ``sensor_offset = [d, 0]``, i.e. the model

    p_rel = C(theta)^T (p_L - p_R) - [d, 0],    z = [atan2(p_rel_y, p_rel_x), |p_rel|]

Checked on the full run against the truth (59,970 observations at valid steps): bearing
residual mean 0.0033 rad, std 0.0255 rad (sigma 0.0259), range residual mean -0.0001 m, std
0.0327 m (sigma 0.0300); no systematic bias. The odometry has one: the true motion runs about
0.08 rad to the right of the true heading (lateral drift of about 8 % of the distance
travelled, about 2 mm per raw step at the mean speed), which a unicycle cannot produce and
``lateral_sigma`` covers only partly.

Ground truth: ``true_pose = [x_true, y_true, wrap(th_true)]`` where ``true_valid`` (else
``None``), ``true_landmarks = {j: l[j]}``. The estimate starts at the true pose of the first
kept step (no alignment), with prior sigmas :data:`INITIAL_POSE_SIGMA`. ``time`` is ``t``.

Benchmark/CLI default: :data:`BENCHMARK_SUBSAMPLE` = 5 (2 Hz) over the whole run,
:data:`BENCHMARK_START_TIME` = 0 s to :data:`BENCHMARK_END_TIME` = ``None`` (the end,
1260.8 s): 2,522 steps. The truth has 28 short gaps (at most 3.9 s), so no window needs to
avoid them. The function itself defaults to every raw step (``subsample=1``).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import scipy.io
from scipy.io.matlab import MatReadError

from swf_gtsam.datasets._unicycle import arc_increments, compose_increments, step_covariances
from swf_gtsam.errors import ConfigurationError, DataFormatError
from swf_gtsam.geometry import wrap_angle
from swf_gtsam.stream import MeasurementKind, Observation, Odometry, Step, Stream

__all__ = [
    "BENCHMARK_END_TIME",
    "BENCHMARK_START_TIME",
    "BENCHMARK_SUBSAMPLE",
    "INITIAL_POSE_SIGMA",
    "UTIAS_ENV_VAR",
    "UTIAS_SEARCH_PATHS",
    "UTIAS_SLICE",
    "check_data_file",
    "load_utias",
    "resolve_utias_path",
]

BENCHMARK_SUBSAMPLE = 5
BENCHMARK_START_TIME = 0.0
BENCHMARK_END_TIME: float | None = None
#: Prior sigmas ``[m, m, rad]`` on the first pose: it is the Vicon truth, good to ~1 mm.
INITIAL_POSE_SIGMA = np.array([1e-3, 1e-3, 1e-3])
UTIAS_ENV_VAR = "SWF_GTSAM_UTIAS"

#: Where the full file is found without ``--data-file`` or ``$SWF_GTSAM_UTIAS``, relative to
#: the working directory: the team's shared copy, or a copy in ``./data``.
UTIAS_SEARCH_PATHS = (
    Path("..") / "shared" / "data" / "utias_lost_in_the_woods" / "dataset2.mat",
    Path("data") / "dataset2.mat",
    Path("dataset2.mat"),
)
#: The first 1,500 raw steps (150 s) of ``dataset2.mat``, shipped with the package.
UTIAS_SLICE = Path(__file__).resolve().parent / "data" / "utias_slice.mat"
#: Where the full data set comes from (for the messages).
UTIAS_SOURCE = (
    "the UTIAS 'Lost in the Woods' data set, e.g. gallery/dataset2.mat of "
    "github.com/MillerTangPersonal/BayesFilterGallery"
)
_SERIES = ("t", "v", "om", "x_true", "y_true", "th_true", "true_valid")
_SCALARS = ("d", "r_var", "b_var", "v_var", "om_var")
# Times closer than this to a window bound count as inside it (t is a sum of 0.1 s steps).
_TIME_TOL = 1e-6


def check_data_file(path: str | Path, what: str = "--data-file") -> Path:
    """``path`` if it names an existing file; else :class:`DataFormatError` saying why."""
    file = Path(path)
    if file.is_dir():
        raise DataFormatError(f"{what} {file}: is a directory, not a data file")
    if not file.is_file():
        raise DataFormatError(f"{what} {file}: file not found")
    return file


def resolve_utias_path(path: str | Path | None = None) -> Path:
    """Find ``dataset2.mat``: ``path``, else ``$SWF_GTSAM_UTIAS``, the full file, the slice.

    The full file is looked for at :data:`UTIAS_SEARCH_PATHS` relative to the working
    directory; the last resort is :data:`UTIAS_SLICE`, the first 150 s shipped with the
    package. A given ``path`` or ``$SWF_GTSAM_UTIAS`` must name an existing file.

    Raises:
        DataFormatError: ``path`` or ``$SWF_GTSAM_UTIAS`` names no file (the message says
            where the data comes from).
    """
    if path is not None:
        return _given(path, "data file")
    env = os.environ.get(UTIAS_ENV_VAR)
    if env:
        return _given(env, f"${UTIAS_ENV_VAR}")  # an explicit setting is not second-guessed
    for candidate in (Path.cwd() / p for p in UTIAS_SEARCH_PATHS):
        if candidate.is_file():
            return candidate.resolve()
    if UTIAS_SLICE.is_file():
        return UTIAS_SLICE
    raise DataFormatError(
        f"dataset2.mat not found (${UTIAS_ENV_VAR} unset, not in "
        f"{', '.join(str(p) for p in UTIAS_SEARCH_PATHS)}, and the package's slice "
        f"{UTIAS_SLICE} is missing); get {UTIAS_SOURCE}"
    )


def _given(path: str | Path, what: str) -> Path:
    try:
        return check_data_file(path, what)
    except DataFormatError as exc:
        raise DataFormatError(f"{exc}; expected dataset2.mat of {UTIAS_SOURCE}") from None


def load_utias(
    path: str | Path | None = None,
    *,
    subsample: int = 1,
    start_time: float | None = None,
    end_time: float | None = None,
    lateral_sigma: float = 1e-3,
) -> Stream:
    """Load "Lost in the Woods" in ``[start_time, end_time]`` [s], every ``subsample``-th step.

    ``lateral_sigma`` [m] is the lateral-slip standard deviation added per raw (0.1 s) step.
    """
    if subsample < 1:
        raise ConfigurationError(f"subsample must be >= 1, got {subsample}")
    if not (np.isfinite(lateral_sigma) and lateral_sigma > 0):
        raise ConfigurationError(f"lateral_sigma must be finite and > 0, got {lateral_sigma}")
    file = resolve_utias_path(path)
    data = _read_mat(file)
    t = data["t"]
    lo = -np.inf if start_time is None else start_time - _TIME_TOL
    hi = np.inf if end_time is None else end_time + _TIME_TOL
    window = np.flatnonzero((t >= lo) & (t <= hi))
    if window.size == 0:
        raise ConfigurationError(
            f"no data between start_time={start_time} and end_time={end_time} "
            f"(data spans {t[0]:.1f}..{t[-1]:.1f} s)"
        )
    kept = window[::subsample]
    valid = data["true_valid"] != 0
    if not valid[kept[0]]:
        later = kept[valid[kept]]
        hint = f"; next valid kept step at t={t[later[0]]:.1f} s" if later.size else ""
        raise ConfigurationError(f"no ground truth at the first step t={t[kept[0]]:.1f} s{hint}")

    u, jac = arc_increments(data["v"][:-1], data["om"][:-1], np.diff(t))
    q = step_covariances(jac, data["v_var"], data["om_var"], lateral_sigma)
    truth = np.stack([data["x_true"], data["y_true"], wrap_angle(data["th_true"])], axis=1)
    steps = tuple(
        Step(
            index=n,
            time=float(t[i]),
            odometry=None if n == 0 else _odometry(u, q, kept[n - 1], i),
            observations=_observations(data, i),
            true_pose=truth[i].copy() if valid[i] else None,
        )
        for n, i in enumerate(kept)
    )
    landmarks = {j: data["l"][j].copy() for j in range(data["l"].shape[0])}
    metadata = _metadata(file, data, steps, kept, subsample, lateral_sigma)
    metadata.update(start_time=start_time, end_time=end_time)
    return Stream(
        name="utias_lost_in_the_woods",
        steps=steps,
        initial_pose=truth[kept[0]].copy(),
        initial_pose_sigma=INITIAL_POSE_SIGMA.copy(),
        true_landmarks=landmarks,
        metadata=metadata,
    )


def _odometry(u: np.ndarray, q: np.ndarray, previous: int, current: int) -> Odometry:
    """Odometry from raw step ``previous`` to ``current``: raw motions ``previous+1..current``.

    Raw motion ``j`` (``t[j-1] -> t[j]``) is row ``j - 1`` of ``u`` and ``q``.
    """
    if current == previous + 1:
        return Odometry(u=u[previous].copy(), Q=q[previous].copy())
    total, cov = compose_increments(u[previous:current], q[previous:current])
    return Odometry(u=total, Q=cov)


def _observations(data: dict[str, Any], i: int) -> tuple[Observation, ...]:
    """The range-bearing observations of raw step ``i`` (landmarks with ``r != 0``)."""
    r_row, b_row = data["r"][i], data["b"][i]
    offset = np.array([data["d"], 0.0])
    noise = np.diag([data["b_var"], data["r_var"]])
    return tuple(
        Observation(
            landmark_id=int(j),
            kind=MeasurementKind.BEARING_RANGE,
            z=np.array([b_row[j], r_row[j]]),
            R=noise.copy(),
            sensor_offset=offset.copy(),
        )
        for j in np.flatnonzero(r_row)
    )


def _metadata(
    file: Path,
    data: dict[str, Any],
    steps: tuple[Step, ...],
    kept: np.ndarray,
    subsample: int,
    lateral_sigma: float,
) -> dict[str, Any]:
    """Loader settings, noise parameters and data statistics for the stream."""
    dt = float(np.median(np.diff(data["t"])))
    return {
        "source": str(file),
        "subsample": subsample,
        "lateral_sigma": lateral_sigma,
        "raw_dt": dt,
        "rate_hz": 1.0 / (dt * subsample),
        "raw_indices": tuple(int(i) for i in kept),
        "n_raw_steps_file": int(data["t"].size),
        "n_observations_file": int(np.count_nonzero(data["r"])),
        "n_steps": len(steps),
        "n_observations": sum(len(s.observations) for s in steps),
        "n_landmarks": int(data["l"].shape[0]),
        "n_steps_without_truth": sum(s.true_pose is None for s in steps),
        "sensor_offset_d": data["d"],
        "r_var": data["r_var"],
        "b_var": data["b_var"],
        "v_var": data["v_var"],
        "om_var": data["om_var"],
        "odometry_input": "raw step j uses v[j-1], om[j-1] over t[j]-t[j-1] (arc)",
        "benchmark_defaults": {
            "subsample": BENCHMARK_SUBSAMPLE,
            "start_time": BENCHMARK_START_TIME,
            "end_time": BENCHMARK_END_TIME,
        },
    }


def _read_mat(file: Path) -> dict[str, Any]:
    """Read and validate the fields; raise :class:`DataFormatError` naming file and field."""
    if not file.is_file():
        raise DataFormatError(f"{file}: file not found")
    try:
        raw = scipy.io.loadmat(str(file))
    except (OSError, ValueError, TypeError, NotImplementedError, MatReadError) as exc:
        raise DataFormatError(f"{file}: not a readable .mat file: {exc}") from exc

    def field(name: str) -> np.ndarray:
        if name not in raw:
            raise DataFormatError(f"{file}: missing field {name!r}")
        try:
            value = np.asarray(raw[name], dtype=float)
        except (TypeError, ValueError) as exc:
            raise DataFormatError(f"{file}: field {name!r} is not numeric") from exc
        if not np.isfinite(value).all():
            raise DataFormatError(f"{file}: field {name!r} has non-finite values")
        return value

    data: dict[str, Any] = {}
    n = field("t").size
    for name in _SERIES:
        value = field(name)
        if value.shape not in ((n, 1), (1, n)):
            raise DataFormatError(
                f"{file}: field {name!r} has shape {value.shape}, expected ({n}, 1)"
            )
        data[name] = value.ravel()
    landmarks = field("l")
    if landmarks.ndim != 2 or landmarks.shape[1] != 2:
        raise DataFormatError(f"{file}: field 'l' has shape {landmarks.shape}, expected (L, 2)")
    data["l"] = landmarks
    for name in ("r", "b"):
        value = field(name)
        if value.shape != (n, landmarks.shape[0]):
            raise DataFormatError(
                f"{file}: field {name!r} has shape {value.shape}, "
                f"expected ({n}, {landmarks.shape[0]})"
            )
        data[name] = value
    for name in _SCALARS:
        value = field(name)
        if value.size != 1 or value.item() < 0 or (name != "d" and value.item() == 0):
            raise DataFormatError(f"{file}: field {name!r} must be one positive number")
        data[name] = float(value.item())
    if n < 1 or np.any(np.diff(data["t"]) <= 0):
        raise DataFormatError(f"{file}: field 't' must be non-empty and strictly increasing")
    if np.any(data["r"] < 0):
        raise DataFormatError(f"{file}: field 'r' has negative ranges")
    return data
