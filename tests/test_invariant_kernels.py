"""The compiled loops of ``inv`` (:mod:`swf_gtsam.window.invariant_kernels`), exactly.

Each kernel against the numpy code it replaces, bit for bit: the numpy functions that stay in
:mod:`swf_gtsam.window.invariant` (``chart_difference``, ``about_mean``, ``chart_retract``) and,
for the functions whose bodies now call a kernel (``levers``, ``transform_system``,
``layout_flat``, the prior's terms), their former numpy bodies kept below as ``_reference``
functions. The lever columns are a Jacobian: checked against central differences of the chart.
"""

from __future__ import annotations

import numpy as np
import pytest

from swf_gtsam.errors import ConfigurationError
from swf_gtsam.factors import StateKind
from swf_gtsam.geometry import wrap_angle
from swf_gtsam.window import invariant_kernels as kernels
from swf_gtsam.window.dense import scatter_add
from swf_gtsam.window.invariant import (
    Columns,
    Levers,
    _unflat,
    about_mean,
    chart_difference,
    chart_retract,
    columns_in,
    columns_of,
    layout_flat,
    levers,
    transform_system,
)
from swf_gtsam.window.layout import StateLayout

P, Q = StateKind.POSE, StateKind.POINT


# ----------------------------------------------------------------------------- references
# The numpy bodies that the kernels replaced, unchanged.


def _levers_reference(cols: Columns, v: np.ndarray, centre: np.ndarray) -> Levers:
    c = np.asarray(centre, dtype=float)
    heading = cols.pose + 2
    E_h = np.zeros((cols.size, heading.size))
    j = np.arange(heading.size)
    E_h[cols.pose, j] = -(v[cols.pose + 1] - c[1])  # J (p - c) = (-(y - c_y), x - c_x)
    E_h[cols.pose + 1, j] = v[cols.pose] - c[0]
    if cols.point.size and cols.anchor >= 0:
        a = int(np.flatnonzero(heading == cols.anchor)[0])
        E_h[cols.point, a] = -(v[cols.point + 1] - c[1])
        E_h[cols.point + 1, a] = v[cols.point] - c[0]
    return Levers(heading, E_h)


def _transform_system_reference(
    H: np.ndarray, g: np.ndarray, M: Levers
) -> tuple[np.ndarray, np.ndarray]:
    h, E_h = M.heading, M.E_h
    HE = H @ E_h  # (n, P)
    out = H.copy()
    out[:, h] += HE
    out[h, :] += HE.T
    out[np.ix_(h, h)] += E_h.T @ HE
    g_out = np.array(g, dtype=float)
    g_out[h] += E_h.T @ g
    return 0.5 * (out + out.T), g_out


def _layout_flat_reference(layout: StateLayout, x: np.ndarray) -> np.ndarray:
    poses, pose_cols, points, point_cols = layout.pose_point_columns
    v = np.zeros(layout.size)
    v[pose_cols] = x[poses]
    v[point_cols] = x[points, :2]
    return v


def _unflat_reference(layout: StateLayout, v: np.ndarray, like: np.ndarray) -> np.ndarray:
    poses, pose_cols, points, point_cols = layout.pose_point_columns
    out = like.copy()
    out[poses] = v[pose_cols]
    out[points, :2] = v[point_cols]
    return out


def _prior_terms_reference(
    H: np.ndarray,
    g: np.ndarray,
    cols: np.ndarray,
    constant: float,
    b: np.ndarray,
    A: np.ndarray,
    eps: np.ndarray,
) -> float:
    scatter_add(H, g, cols, A, b + A @ eps)
    return constant + float(b @ eps) + 0.5 * float(eps @ A @ eps)


# ----------------------------------------------------------------------------- cases


def random_case(
    rng: np.random.Generator,
    n_pose: int,
    n_point: int,
    *,
    anchored: bool = True,
    near_pi: bool = False,
) -> tuple[Columns, list[int], list[StateKind], np.ndarray, np.ndarray]:
    """Random states in a random order, their columns (anchor: a random pose) and centre."""
    kinds = [P] * n_pose + [Q] * n_point
    rng.shuffle(kinds)  # type: ignore[arg-type]
    keys = list(range(100, 100 + len(kinds)))
    poses = [k for k, kind in zip(keys, kinds, strict=True) if kind is P]
    anchor = int(rng.choice(poses)) if anchored and poses else None
    cols = columns_of(keys, kinds, anchor)
    v = (
        np.concatenate(
            [
                np.r_[rng.uniform(-50, 50, 2), rng.uniform(-np.pi, np.pi)]
                if k is P
                else rng.uniform(-50, 50, 2)
                for k in kinds
            ]
        )
        if kinds
        else np.zeros(0)
    )
    if near_pi and cols.pose.size:  # headings within a few ulps of +-pi
        v[cols.pose + 2] = (
            rng.choice([-1.0, 1.0], cols.pose.size)
            * np.nextafter(np.pi, 0.0)
            * (1.0 - rng.integers(0, 3, cols.pose.size) * 1e-16)
        )
    return cols, keys, kinds, v, rng.uniform(-20, 20, 2)


CASES = [
    (6, 5, True),
    (1, 0, True),
    (1, 4, True),
    (20, 10, True),
    (4, 3, False),
    (3, 0, False),
    (0, 3, False),
]


def perturbed(rng: np.random.Generator, cols: Columns, v: np.ndarray, scale: float) -> np.ndarray:
    out = v + rng.normal(0, scale, v.size)
    out[cols.pose + 2] = wrap_angle(out[cols.pose + 2] + rng.uniform(-3, 3, cols.pose.size))
    return out


# ----------------------------------------------------------------------------- exact tests


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize(("n_pose", "n_point", "anchored"), CASES)
def test_levers_equal_the_numpy_reference(
    seed: int, n_pose: int, n_point: int, anchored: bool
) -> None:
    rng = np.random.default_rng(seed)
    cols, _, _, v, centre = random_case(rng, n_pose, n_point, anchored=anchored)
    got, want = levers(cols, v, centre), _levers_reference(cols, v, centre)
    np.testing.assert_array_equal(got.heading, want.heading)
    np.testing.assert_array_equal(got.E_h, want.E_h)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize(("n_pose", "n_point", "anchored"), CASES)
def test_transform_system_equals_the_numpy_reference(
    seed: int, n_pose: int, n_point: int, anchored: bool
) -> None:
    rng = np.random.default_rng(10 + seed)
    cols, _, _, v, centre = random_case(rng, n_pose, n_point, anchored=anchored)
    root = rng.normal(size=(cols.size, cols.size))
    H, g = root.T @ root, rng.normal(size=cols.size)
    H[0, -1] += 1.0  # not symmetric: the symmetrization is part of the map
    M = levers(cols, v, centre)
    got, want = transform_system(H, g, M), _transform_system_reference(H, g, M)
    np.testing.assert_array_equal(got[0], want[0])
    np.testing.assert_array_equal(got[1], want[1])


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize(("n_pose", "n_point", "anchored"), CASES)
def test_layout_flat_and_back_equal_the_numpy_reference(
    seed: int, n_pose: int, n_point: int, anchored: bool
) -> None:
    rng = np.random.default_rng(20 + seed)
    _, keys, kinds, _, _ = random_case(rng, n_pose, n_point, anchored=anchored)
    layout = StateLayout(tuple(keys), tuple(kinds))
    x = rng.normal(size=(len(keys), 3))
    np.testing.assert_array_equal(layout_flat(layout, x), _layout_flat_reference(layout, x))
    v = rng.normal(size=layout.size)
    np.testing.assert_array_equal(_unflat(layout, v, x), _unflat_reference(layout, v, x))


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize(("n_pose", "n_point", "anchored"), [*CASES, (0, 0, False)])
def test_columns_in_equals_columns_of(seed: int, n_pose: int, n_point: int, anchored: bool) -> None:
    rng = np.random.default_rng(25 + seed)
    cols, keys, kinds, _, _ = random_case(rng, n_pose, n_point, anchored=anchored)
    layout = StateLayout(tuple(keys), tuple(kinds))
    at = {int(o) + 2: k for k, o in zip(keys, layout.offsets, strict=True)}
    anchor = at[cols.anchor] if cols.anchor >= 0 else None
    got = columns_in(layout, anchor)
    want = columns_of(keys, kinds, anchor)
    for a, b in zip(got, want, strict=True):
        np.testing.assert_array_equal(a, b)
        assert np.asarray(a).dtype == np.asarray(b).dtype
    if keys:
        with pytest.raises(ConfigurationError, match="anchor pose"):
            columns_in(layout, 99)


@pytest.mark.parametrize("near_pi", [False, True])
@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize(("n_pose", "n_point", "anchored"), CASES)
def test_prior_difference_equals_chart_difference_about_mean(
    seed: int, n_pose: int, n_point: int, anchored: bool, near_pi: bool
) -> None:
    rng = np.random.default_rng(30 + seed)
    cols, _, _, v_e, centre = random_case(rng, n_pose, n_point, anchored=anchored, near_pi=near_pi)
    for scale in (1e-7, 0.3, 20.0):
        v = perturbed(rng, cols, v_e, scale)
        mean_headings = rng.uniform(-4, 4, cols.pose.size)
        want = about_mean(cols, chart_difference(cols, v, v_e, centre), mean_headings)
        got = kernels.prior_difference(
            v, v_e, cols.pose, cols.point, cols.anchor, centre, mean_headings
        )
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("near_pi", [False, True])
@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize(("n_pose", "n_point", "anchored"), CASES)
def test_chart_retract_kernel_equals_chart_retract(
    seed: int, n_pose: int, n_point: int, anchored: bool, near_pi: bool
) -> None:
    rng = np.random.default_rng(40 + seed)
    cols, _, _, v, centre = random_case(rng, n_pose, n_point, anchored=anchored, near_pi=near_pi)
    for scale in (1e-7, 0.3, 5.0):
        eps = rng.normal(0, scale, cols.size)
        want = chart_retract(cols, v, eps, centre)
        got = kernels.chart_retract(v, eps, cols.pose, cols.point, cols.anchor, centre)
        np.testing.assert_array_equal(got, want)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize(("n_pose", "n_point", "anchored"), CASES)
def test_prior_terms_equal_the_numpy_reference(
    seed: int, n_pose: int, n_point: int, anchored: bool
) -> None:
    rng = np.random.default_rng(50 + seed)
    cols, _, _, v, _ = random_case(rng, n_pose, n_point, anchored=anchored)
    m = cols.size
    root = rng.normal(size=(m, m))
    A, b, eps = root.T @ root, rng.normal(size=m), rng.normal(size=m)
    n = m + 7
    where = np.sort(rng.choice(n, m, replace=False)).astype(np.int64)
    rng.shuffle(where)
    H0, g0 = rng.normal(size=(n, n)), rng.normal(size=n)
    H1, g1, H2, g2 = H0.copy(), g0.copy(), H0.copy(), g0.copy()
    cost = kernels.add_prior_terms(H1, g1, where, 1.25, b, A, eps)
    want = _prior_terms_reference(H2, g2, where, 1.25, b, A, eps)
    assert cost == want
    np.testing.assert_array_equal(H1, H2)
    np.testing.assert_array_equal(g1, g2)


# ----------------------------------------------------------------------------- the Jacobian


@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize(("n_pose", "n_point", "anchored"), [(6, 5, True), (3, 2, False)])
def test_lever_columns_are_the_derivative_of_the_chart(
    seed: int, n_pose: int, n_point: int, anchored: bool
) -> None:
    """``M = I + E`` (the kernel's ``E_h``) is ``d(v (+) eps)/d eps`` at ``eps = 0``.

    Central differences of the compiled retraction, headings differenced with wrapping.
    """
    rng = np.random.default_rng(60 + seed)
    cols, _, _, v, centre = random_case(rng, n_pose, n_point, anchored=anchored)
    M = np.eye(cols.size)
    M[:, cols.pose + 2] += kernels.lever_columns(
        cols.pose, cols.point, cols.anchor, cols.size, v, centre
    )
    step = 1e-6
    numeric = np.zeros_like(M)
    for j in range(cols.size):
        e = np.zeros(cols.size)
        e[j] = step
        plus = kernels.chart_retract(v, e, cols.pose, cols.point, cols.anchor, centre)
        minus = kernels.chart_retract(v, -e, cols.pose, cols.point, cols.anchor, centre)
        d = plus - minus
        d[cols.pose + 2] = wrap_angle(d[cols.pose + 2])
        numeric[:, j] = d / (2 * step)
    np.testing.assert_allclose(M, numeric, atol=1e-7)


def test_transform_hessian_is_the_dense_change_of_variables() -> None:
    """``M^T H M`` with the dense ``M = I + E`` (rounding only)."""
    rng = np.random.default_rng(70)
    cols, _, _, v, centre = random_case(rng, 8, 6)
    root = rng.normal(size=(cols.size, cols.size))
    H = root.T @ root
    E_h = kernels.lever_columns(cols.pose, cols.point, cols.anchor, cols.size, v, centre)
    M = np.eye(cols.size)
    M[:, cols.pose + 2] += E_h
    got = kernels.transform_hessian(H, cols.pose + 2, E_h)
    np.testing.assert_allclose(got, M.T @ H @ M, rtol=1e-12, atol=1e-9)


# ----------------------------------------------------------------------------- the warm-up


def test_the_warm_up_of_inv_runs_every_kernel() -> None:
    """A fresh process that warms up ``inv`` has compiled (or loaded) every kernel.

    :func:`~swf_gtsam.experiments.warmup.warm_up` runs the estimators on a short stream so that
    no timed step loads a kernel; a kernel it does not reach has no signature afterwards.
    """
    import subprocess
    import sys

    script = (
        "from swf_gtsam.experiments.runner import WindowConfig\n"
        "from swf_gtsam.experiments.warmup import warm_up\n"
        "from swf_gtsam.window import invariant_kernels as k\n"
        "warm_up(WindowConfig(), ['inv'])\n"
        "print(' '.join(n for n in k.__all__ if not getattr(k, n).signatures))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, check=True, timeout=600
    )
    assert out.stdout.strip() == "", f"kernels not run by the warm-up: {out.stdout.strip()}"
