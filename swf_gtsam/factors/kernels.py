"""Compiled (numba) linearization of the package's factor types, one group per call.

The window and the batch re-linearize every factor several times per update. The vectorized
``evaluate`` of each factor class is the reference (readable, documented, numerically
checked); this module computes the same residuals and Jacobians factor by factor in compiled
loops, whitens them, converts pose columns to GTSAM's local increments and forms the
per-factor normal-equation blocks in one call per factor group, where the reference path
makes ~100 small numpy calls per group whose overhead outweighs their arithmetic.
``tests/test_kernels.py`` checks every type against ``evaluate`` to 1e-12.

Per factor ``i`` with slots ``a`` (column offset ``o_a`` in ``J_i``):

    e_i = R_i r_i(x_hat),     Jw_i = R_i [r_D_x_a(x*)  T_a],      T_a = blockdiag(C(phi_hat_a), 1)

(``T_a`` only with ``local`` and for poses; design page section 6), and the outputs are
``e_i``, ``g_i = Jw_i^T e_i`` (``D``), ``h_i = Jw_i^T Jw_i`` (``D x D``) and
``err_i = 0.5 |e_i|^2``. Robust reweighting is left to the caller (it needs GTSAM's
M-estimators): ``sqrt(w)`` scales ``e`` and ``Jw``, so ``w`` scales ``g`` and ``h``.

Type codes and packed parameters (one row per factor):

- ``ODOMETRY``: ``u`` (3); slots pose, pose.
- ``BEARING``, ``RANGE``, ``BEARING_RANGE``, ``RELATIVE_POSITION``: ``z`` (d), sensor offset
  (2); slots pose, point.
- ``PRIOR_POSE``: mean (3); ``PRIOR_POINT``: mean (2); one slot.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from swf_gtsam.compiled import compiled
from swf_gtsam.geometry import wrap_angle_scalar

__all__ = [
    "ODOMETRY",
    "BEARING",
    "RANGE",
    "BEARING_RANGE",
    "RELATIVE_POSITION",
    "PRIOR_POSE",
    "PRIOR_POINT",
    "MIN_SENSOR_DISTANCE",
    "group_accumulate",
    "group_blocks",
    "group_errors",
    "errors_loop",
]

ODOMETRY = 0
BEARING = 1
RANGE = 2
BEARING_RANGE = 3
RELATIVE_POSITION = 4
PRIOR_POSE = 5
PRIOR_POINT = 6

#: Below this distance (m) between sensor and landmark bearing and range are undefined.
MIN_SENSOR_DISTANCE = 1e-9

_jit = compiled
_inline = compiled(inline=True)

# Each type has its own compiled factor loops (``_LOOPS``), built from the generic loops
# ``_linearize_rows`` / ``_errors_rows`` with the type's residual and Jacobian functions and its
# type code as compile-time constants. So those functions are inlined, no loop tests a factor's
# type code per factor, the loops over the residual dimension ``d`` and the Jacobian width ``D``
# (:func:`_dims`) have constant bounds and are unrolled, and state and parameter rows are read
# by index (array views would cost a reference count each). The arithmetic is that of one
# generic loop, bit for bit; a type's loops are compiled (or loaded from the cache) the first
# time a group of that type is evaluated.


@_inline
def _dims(kind: int) -> tuple[int, int]:
    """``(d, D)``: residual dimension and Jacobian width of a type."""
    if kind == ODOMETRY:
        return 3, 6
    if kind == BEARING or kind == RANGE:
        return 1, 5
    if kind == BEARING_RANGE or kind == RELATIVE_POSITION:
        return 2, 5
    if kind == PRIOR_POSE:
        return 3, 3
    return 2, 2


# -- residuals ``r`` and global-error-state Jacobians ``d x D`` of factor ``i`` at the stacked
# states ``xs``, per type. ``c, s``: cosine and sine of the heading of the factor's first pose
# in ``xs``. Each returns False if the geometry is degenerate; all take the type code.


@_inline
def _odometry_residual(
    kind: int,
    p: np.ndarray,
    i: int,
    node: np.ndarray,
    xs: np.ndarray,
    c: float,
    s: float,
    r: np.ndarray,
) -> bool:
    a, b = node[i, 0], node[i, 1]
    dx, dy = xs[b, 0] - xs[a, 0], xs[b, 1] - xs[a, 1]
    r[0] = c * dx + s * dy - p[i, 0]
    r[1] = -s * dx + c * dy - p[i, 1]
    r[2] = wrap_angle_scalar(xs[b, 2] - xs[a, 2] - p[i, 2])
    return True


@_inline
def _odometry_jacobian(
    kind: int,
    p: np.ndarray,
    i: int,
    node: np.ndarray,
    xs: np.ndarray,
    c: float,
    s: float,
    jac: np.ndarray,
    h_D: np.ndarray,
) -> bool:
    a, b = node[i, 0], node[i, 1]
    vx, vy = xs[b, 0] - xs[a, 0], xs[b, 1] - xs[a, 1]
    # r_D_from = [[-C^T, -C^T J v], [0, 0, -1]], r_D_to = [[C^T, 0], [0, 0, 1]], J v = (-vy, vx)
    jac[:] = 0.0
    jac[0, 0], jac[0, 1] = -c, -s
    jac[1, 0], jac[1, 1] = s, -c
    jac[0, 2] = -(c * -vy + s * vx)
    jac[1, 2] = -(-s * -vy + c * vx)
    jac[2, 2] = -1.0
    jac[0, 3], jac[0, 4] = c, s
    jac[1, 3], jac[1, 4] = -s, c
    jac[2, 5] = 1.0
    return True


@_inline
def _prior_pose_residual(
    kind: int,
    p: np.ndarray,
    i: int,
    node: np.ndarray,
    xs: np.ndarray,
    c: float,
    s: float,
    r: np.ndarray,
) -> bool:
    a = node[i, 0]
    c, s = np.cos(p[i, 2]), np.sin(p[i, 2])
    dx, dy = xs[a, 0] - p[i, 0], xs[a, 1] - p[i, 1]
    r[0] = c * dx + s * dy
    r[1] = -s * dx + c * dy
    r[2] = wrap_angle_scalar(xs[a, 2] - p[i, 2])
    return True


@_inline
def _prior_pose_jacobian(
    kind: int,
    p: np.ndarray,
    i: int,
    node: np.ndarray,
    xs: np.ndarray,
    c: float,
    s: float,
    jac: np.ndarray,
    h_D: np.ndarray,
) -> bool:
    c, s = np.cos(p[i, 2]), np.sin(p[i, 2])
    jac[:] = 0.0
    jac[0, 0], jac[0, 1] = c, s
    jac[1, 0], jac[1, 1] = -s, c
    jac[2, 2] = 1.0
    return True


@_inline
def _prior_point_residual(
    kind: int,
    p: np.ndarray,
    i: int,
    node: np.ndarray,
    xs: np.ndarray,
    c: float,
    s: float,
    r: np.ndarray,
) -> bool:
    a = node[i, 0]
    r[0] = xs[a, 0] - p[i, 0]
    r[1] = xs[a, 1] - p[i, 1]
    return True


@_inline
def _prior_point_jacobian(
    kind: int,
    p: np.ndarray,
    i: int,
    node: np.ndarray,
    xs: np.ndarray,
    c: float,
    s: float,
    jac: np.ndarray,
    h_D: np.ndarray,
) -> bool:
    jac[:] = 0.0
    jac[0, 0] = 1.0
    jac[1, 1] = 1.0
    return True


@_inline
def _p_rel(
    xs: np.ndarray, a: int, b: int, p: np.ndarray, i: int, d: int, c: float, s: float
) -> tuple[float, float]:
    """``C(phi)^T (p_L - p_R) - offset`` of pose row ``a`` and landmark row ``b`` of ``xs``.

    ``c, s = cos, sin phi``; the offset follows ``z`` in row ``i`` of ``p``.
    """
    dx, dy = xs[b, 0] - xs[a, 0], xs[b, 1] - xs[a, 1]
    return c * dx + s * dy - p[i, d], -s * dx + c * dy - p[i, d + 1]


@_inline
def _h(kind: int, x: float, y: float, out: np.ndarray) -> None:
    """Predicted measurement of ``p_rel = (x, y)`` into ``out``."""
    if kind == BEARING:
        out[0] = np.arctan2(y, x)
    elif kind == RANGE:
        out[0] = np.sqrt(x * x + y * y)
    elif kind == BEARING_RANGE:
        out[0] = np.arctan2(y, x)
        out[1] = np.sqrt(x * x + y * y)
    else:
        out[0] = x
        out[1] = y


@_inline
def _h_D_p_rel(kind: int, x: float, y: float, out: np.ndarray) -> None:
    """``h_D_p_rel`` (``d x 2``) at ``p_rel = (x, y)`` into ``out``."""
    r2 = x * x + y * y
    if kind == BEARING or kind == BEARING_RANGE:
        out[0, 0] = -y / r2
        out[0, 1] = x / r2
    if kind == RANGE or kind == BEARING_RANGE:
        row = 0 if kind == RANGE else 1
        rng = np.sqrt(r2)
        out[row, 0] = x / rng
        out[row, 1] = y / rng
    if kind == RELATIVE_POSITION:
        out[0, 0] = 1.0
        out[0, 1] = 0.0
        out[1, 0] = 0.0
        out[1, 1] = 1.0


@_inline
def _measurement_residual(
    kind: int,
    p: np.ndarray,
    i: int,
    node: np.ndarray,
    xs: np.ndarray,
    c: float,
    s: float,
    r: np.ndarray,
) -> bool:
    d = _dims(kind)[0]
    x, y = _p_rel(xs, node[i, 0], node[i, 1], p, i, d, c, s)
    if kind != RELATIVE_POSITION and not np.sqrt(x * x + y * y) > MIN_SENSOR_DISTANCE:
        return False
    _h(kind, x, y, r)
    for k in range(d):
        r[k] -= p[i, k]
    if kind == BEARING or kind == BEARING_RANGE:
        r[0] = wrap_angle_scalar(r[0])
    return True


@_inline
def _measurement_jacobian(
    kind: int,
    p: np.ndarray,
    i: int,
    node: np.ndarray,
    xs: np.ndarray,
    c: float,
    s: float,
    jac: np.ndarray,
    h_D: np.ndarray,
) -> bool:
    d = _dims(kind)[0]
    a, b = node[i, 0], node[i, 1]
    x, y = _p_rel(xs, a, b, p, i, d, c, s)
    if kind != RELATIVE_POSITION and not np.sqrt(x * x + y * y) > MIN_SENSOR_DISTANCE:
        return False
    _h_D_p_rel(kind, x, y, h_D)
    vx, vy = xs[b, 0] - xs[a, 0], xs[b, 1] - xs[a, 1]
    # p_rel_D_pose = C^T [-I2, -J v], p_rel_D_landmark = C^T, with C^T = [[c, s], [-s, c]]
    m00, m01, m10, m11 = c, s, -s, c
    t0 = -(m00 * -vy + m01 * vx)
    t1 = -(m10 * -vy + m11 * vx)
    for k in range(d):
        hx, hy = h_D[k, 0], h_D[k, 1]
        jac[k, 0] = -(hx * m00 + hy * m10)
        jac[k, 1] = -(hx * m01 + hy * m11)
        jac[k, 2] = hx * t0 + hy * t1
        jac[k, 3] = hx * m00 + hy * m10
        jac[k, 4] = hx * m01 + hy * m11
    return True


@_inline
def _whitened_residual(
    residual: Any,
    kind: int,
    p: np.ndarray,
    i: int,
    node: np.ndarray,
    R: np.ndarray,
    x_hat: np.ndarray,
    r: np.ndarray,
    e: np.ndarray,
) -> tuple[bool, float, float]:
    """``e = R_i r_i(x_hat)``; ``(ok, cos, sin)`` of the factor's first pose's heading."""
    c, s = 1.0, 0.0
    if kind != PRIOR_POINT:
        phi = x_hat[node[i, 0], 2]
        c, s = np.cos(phi), np.sin(phi)
    if not residual(kind, p, i, node, x_hat, c, s, r):
        return False, c, s
    d = _dims(kind)[0]
    for k in range(d):
        acc = 0.0
        for m in range(d):
            acc += R[i, k, m] * r[m]
        e[k] = acc
    return True, c, s


@_inline
def _rotate_columns(jac: np.ndarray, d: int, o: int, c: float, s: float) -> None:
    """``jac[:, o:o+2] = jac[:, o:o+2] C(phi)`` (``c, s = cos, sin phi``): local pose columns."""
    for k in range(d):
        j0, j1 = jac[k, o], jac[k, o + 1]
        jac[k, o] = j0 * c + j1 * s
        jac[k, o + 1] = -j0 * s + j1 * c


@_inline
def _whitened(
    residual: Any,
    jacobian: Any,
    kind: int,
    p: np.ndarray,
    i: int,
    node: np.ndarray,
    R: np.ndarray,
    x_hat: np.ndarray,
    x_star: np.ndarray,
    local: bool,
    same: bool,
    r: np.ndarray,
    jac: np.ndarray,
    h_D: np.ndarray,
    e: np.ndarray,
    jw: np.ndarray,
) -> bool:
    """``e = R_i r_i(x_hat)`` and ``jw = R_i J_i(x*) [T]`` of factor ``i``; False if degenerate.

    ``same``: ``x_star`` is ``x_hat`` (the first pose's cosine and sine are computed once).
    """
    ok, c_hat, s_hat = _whitened_residual(residual, kind, p, i, node, R, x_hat, r, e)
    if not ok:
        return False
    c_star, s_star = c_hat, s_hat
    if not same and kind != PRIOR_POINT:
        phi = x_star[node[i, 0], 2]
        c_star, s_star = np.cos(phi), np.sin(phi)
    if not jacobian(kind, p, i, node, x_star, c_star, s_star, jac, h_D):
        return False
    d, width = _dims(kind)
    if local and kind != PRIOR_POINT:
        # the first slot is a pose (columns 0, 1, 2); so is the second of an odometry factor
        _rotate_columns(jac, d, 0, c_hat, s_hat)
        if kind == ODOMETRY:
            phi = x_hat[node[i, 1], 2]
            _rotate_columns(jac, d, 3, np.cos(phi), np.sin(phi))
    for k in range(d):
        for col in range(width):
            acc = 0.0
            for m in range(d):
                acc += R[i, k, m] * jac[m, col]
            jw[k, col] = acc
    return True


@_inline
def _linearize_rows(
    residual: Any,
    jacobian: Any,
    kind: int,
    params: np.ndarray,
    node: np.ndarray,
    sqrt_info: np.ndarray,
    x_hat: np.ndarray,
    x_star: np.ndarray,
    local: bool,
    with_h: bool,
    with_g: bool,
    dense: bool,
    cols: np.ndarray,
    H: np.ndarray,
    g: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, float, int]:
    """The factor loop of :func:`group_blocks` and (``dense``) :func:`group_accumulate`.

    Returns ``(e, g, h, err, error, bad)``: per-factor outputs (empty if ``dense``), the
    group's error and ``bad``. ``dense``: ``J^T e`` and ``J^T J`` go straight into ``g``,
    ``H`` at the columns ``cols``; else into the per-factor ``g``, ``h``. ``with_g=False``
    (``dense`` only): ``J^T J`` alone (``g`` untouched, the error 0); ``H`` receives the
    same terms in the same order.
    """
    n_f = sqrt_info.shape[0]
    d, width = _dims(kind)
    same = x_star is x_hat
    rows = 0 if dense else n_f
    e_out = np.zeros((rows, d))
    g_out = np.zeros((rows, width))
    h_out = np.zeros((rows, width, width)) if with_h else np.zeros((rows, 0, 0))
    err = np.zeros(rows)
    r = np.zeros(d)
    jac = np.zeros((d, width))
    h_D = np.zeros((2, 2))
    jw = np.zeros((d, width))
    e = np.zeros(d)
    error = 0.0
    for i in range(n_f):
        ok = _whitened(
            residual,
            jacobian,
            kind,
            params,
            i,
            node,
            sqrt_info,
            x_hat,
            x_star,
            local,
            same,
            r,
            jac,
            h_D,
            e,
            jw,
        )
        if not ok:
            return e_out, g_out, h_out, err, error, i
        if with_g:
            sq = 0.0
            for k in range(d):
                sq += e[k] * e[k]
            if dense:
                error += 0.5 * sq
            else:
                err[i] = 0.5 * sq
                for k in range(d):
                    e_out[i, k] = e[k]
        for a in range(width):
            if with_g:
                acc = 0.0
                for k in range(d):
                    acc += jw[k, a] * e[k]
                if dense:
                    g[cols[i, a]] += acc
                else:
                    g_out[i, a] = acc
            if not with_h:
                continue
            for b in range(a, width):
                acc = 0.0
                for k in range(d):
                    acc += jw[k, a] * jw[k, b]
                if dense:
                    ca, cb = cols[i, a], cols[i, b]
                    H[ca, cb] += acc
                    if b != a:
                        H[cb, ca] += acc
                else:
                    h_out[i, a, b] = acc
                    h_out[i, b, a] = acc
    return e_out, g_out, h_out, err, error, -1


@_inline
def _errors_rows(
    residual: Any,
    kind: int,
    params: np.ndarray,
    node: np.ndarray,
    sqrt_info: np.ndarray,
    x_hat: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, int]:
    """The factor loop of :func:`group_errors`."""
    n_f = sqrt_info.shape[0]
    d = _dims(kind)[0]
    e = np.zeros((n_f, d))
    err = np.zeros(n_f)
    r = np.zeros(d)
    e_i = np.zeros(d)
    for i in range(n_f):
        ok, _, _ = _whitened_residual(residual, kind, params, i, node, sqrt_info, x_hat, r, e_i)
        if not ok:
            return e, err, i
        sq = 0.0
        for k in range(d):
            e[i, k] = e_i[k]
            sq += e_i[k] * e_i[k]
        err[i] = 0.5 * sq
    return e, err, -1


# -- one compiled loop per type and kernel, each compiled (or loaded from the cache) the first
# time a group of that type is evaluated; arguments as ``_linearize_rows``, ``_errors_rows``.
# ``_<type>_accumulate`` is the dense ``_linearize_rows`` (``with_h``, ``dense``) returning
# only ``(error, bad)``: the same inlined loop, without the four empty per-factor outputs that
# would be allocated and converted to numpy arrays on every call.
# fmt: off
@_jit
def _odometry_linearize(p, node, R, x_hat, x_star, local, with_h, with_g, dense, cols, H, g):  # type: ignore[no-untyped-def]  # noqa: E501
    return _linearize_rows(_odometry_residual, _odometry_jacobian, ODOMETRY, p, node, R, x_hat, x_star, local, with_h, with_g, dense, cols, H, g)  # noqa: E501


@_jit
def _bearing_linearize(p, node, R, x_hat, x_star, local, with_h, with_g, dense, cols, H, g):  # type: ignore[no-untyped-def]  # noqa: E501
    return _linearize_rows(_measurement_residual, _measurement_jacobian, BEARING, p, node, R, x_hat, x_star, local, with_h, with_g, dense, cols, H, g)  # noqa: E501


@_jit
def _range_linearize(p, node, R, x_hat, x_star, local, with_h, with_g, dense, cols, H, g):  # type: ignore[no-untyped-def]  # noqa: E501
    return _linearize_rows(_measurement_residual, _measurement_jacobian, RANGE, p, node, R, x_hat, x_star, local, with_h, with_g, dense, cols, H, g)  # noqa: E501


@_jit
def _bearing_range_linearize(p, node, R, x_hat, x_star, local, with_h, with_g, dense, cols, H, g):  # type: ignore[no-untyped-def]  # noqa: E501
    return _linearize_rows(_measurement_residual, _measurement_jacobian, BEARING_RANGE, p, node, R, x_hat, x_star, local, with_h, with_g, dense, cols, H, g)  # noqa: E501


@_jit
def _relative_position_linearize(p, node, R, x_hat, x_star, local, with_h, with_g, dense, cols, H, g):  # type: ignore[no-untyped-def]  # noqa: E501
    return _linearize_rows(_measurement_residual, _measurement_jacobian, RELATIVE_POSITION, p, node, R, x_hat, x_star, local, with_h, with_g, dense, cols, H, g)  # noqa: E501


@_jit
def _prior_pose_linearize(p, node, R, x_hat, x_star, local, with_h, with_g, dense, cols, H, g):  # type: ignore[no-untyped-def]  # noqa: E501
    return _linearize_rows(_prior_pose_residual, _prior_pose_jacobian, PRIOR_POSE, p, node, R, x_hat, x_star, local, with_h, with_g, dense, cols, H, g)  # noqa: E501


@_jit
def _prior_point_linearize(p, node, R, x_hat, x_star, local, with_h, with_g, dense, cols, H, g):  # type: ignore[no-untyped-def]  # noqa: E501
    return _linearize_rows(_prior_point_residual, _prior_point_jacobian, PRIOR_POINT, p, node, R, x_hat, x_star, local, with_h, with_g, dense, cols, H, g)  # noqa: E501


@_jit
def _odometry_accumulate(p, node, R, x_hat, x_star, local, with_g, cols, H, g):  # type: ignore[no-untyped-def]  # noqa: E501
    return _linearize_rows(_odometry_residual, _odometry_jacobian, ODOMETRY, p, node, R, x_hat, x_star, local, True, with_g, True, cols, H, g)[4:]  # noqa: E501


@_jit
def _bearing_accumulate(p, node, R, x_hat, x_star, local, with_g, cols, H, g):  # type: ignore[no-untyped-def]  # noqa: E501
    return _linearize_rows(_measurement_residual, _measurement_jacobian, BEARING, p, node, R, x_hat, x_star, local, True, with_g, True, cols, H, g)[4:]  # noqa: E501


@_jit
def _range_accumulate(p, node, R, x_hat, x_star, local, with_g, cols, H, g):  # type: ignore[no-untyped-def]  # noqa: E501
    return _linearize_rows(_measurement_residual, _measurement_jacobian, RANGE, p, node, R, x_hat, x_star, local, True, with_g, True, cols, H, g)[4:]  # noqa: E501


@_jit
def _bearing_range_accumulate(p, node, R, x_hat, x_star, local, with_g, cols, H, g):  # type: ignore[no-untyped-def]  # noqa: E501
    return _linearize_rows(_measurement_residual, _measurement_jacobian, BEARING_RANGE, p, node, R, x_hat, x_star, local, True, with_g, True, cols, H, g)[4:]  # noqa: E501


@_jit
def _relative_position_accumulate(p, node, R, x_hat, x_star, local, with_g, cols, H, g):  # type: ignore[no-untyped-def]  # noqa: E501
    return _linearize_rows(_measurement_residual, _measurement_jacobian, RELATIVE_POSITION, p, node, R, x_hat, x_star, local, True, with_g, True, cols, H, g)[4:]  # noqa: E501


@_jit
def _prior_pose_accumulate(p, node, R, x_hat, x_star, local, with_g, cols, H, g):  # type: ignore[no-untyped-def]  # noqa: E501
    return _linearize_rows(_prior_pose_residual, _prior_pose_jacobian, PRIOR_POSE, p, node, R, x_hat, x_star, local, True, with_g, True, cols, H, g)[4:]  # noqa: E501


@_jit
def _prior_point_accumulate(p, node, R, x_hat, x_star, local, with_g, cols, H, g):  # type: ignore[no-untyped-def]  # noqa: E501
    return _linearize_rows(_prior_point_residual, _prior_point_jacobian, PRIOR_POINT, p, node, R, x_hat, x_star, local, True, with_g, True, cols, H, g)[4:]  # noqa: E501


@_jit
def _odometry_errors(p, node, R, x_hat):  # type: ignore[no-untyped-def]
    return _errors_rows(_odometry_residual, ODOMETRY, p, node, R, x_hat)


@_jit
def _bearing_errors(p, node, R, x_hat):  # type: ignore[no-untyped-def]
    return _errors_rows(_measurement_residual, BEARING, p, node, R, x_hat)


@_jit
def _range_errors(p, node, R, x_hat):  # type: ignore[no-untyped-def]
    return _errors_rows(_measurement_residual, RANGE, p, node, R, x_hat)


@_jit
def _bearing_range_errors(p, node, R, x_hat):  # type: ignore[no-untyped-def]
    return _errors_rows(_measurement_residual, BEARING_RANGE, p, node, R, x_hat)


@_jit
def _relative_position_errors(p, node, R, x_hat):  # type: ignore[no-untyped-def]
    return _errors_rows(_measurement_residual, RELATIVE_POSITION, p, node, R, x_hat)


@_jit
def _prior_pose_errors(p, node, R, x_hat):  # type: ignore[no-untyped-def]
    return _errors_rows(_prior_pose_residual, PRIOR_POSE, p, node, R, x_hat)


@_jit
def _prior_point_errors(p, node, R, x_hat):  # type: ignore[no-untyped-def]
    return _errors_rows(_prior_point_residual, PRIOR_POINT, p, node, R, x_hat)
# fmt: on

#: Per type code: its compiled linearization and error loops.
_LOOPS: dict[int, tuple[Any, Any]] = {
    ODOMETRY: (_odometry_linearize, _odometry_errors),
    BEARING: (_bearing_linearize, _bearing_errors),
    RANGE: (_range_linearize, _range_errors),
    BEARING_RANGE: (_bearing_range_linearize, _bearing_range_errors),
    RELATIVE_POSITION: (_relative_position_linearize, _relative_position_errors),
    PRIOR_POSE: (_prior_pose_linearize, _prior_pose_errors),
    PRIOR_POINT: (_prior_point_linearize, _prior_point_errors),
}

#: Per type code: its compiled dense accumulation (:func:`group_accumulate`).
_ACCUMULATE: dict[int, Any] = {
    ODOMETRY: _odometry_accumulate,
    BEARING: _bearing_accumulate,
    RANGE: _range_accumulate,
    BEARING_RANGE: _bearing_range_accumulate,
    RELATIVE_POSITION: _relative_position_accumulate,
    PRIOR_POSE: _prior_pose_accumulate,
    PRIOR_POINT: _prior_point_accumulate,
}

# the dense outputs' placeholders when the per-factor blocks are asked for
_NO_COLS = np.zeros((0, 0), dtype=np.int64)
_NO_H = np.zeros((0, 0))
_NO_G = np.zeros(0)


def group_blocks(
    kind: int,
    params: np.ndarray,
    node: np.ndarray,
    sqrt_info: np.ndarray,
    x_hat: np.ndarray,
    x_star: np.ndarray,
    pose_columns: np.ndarray,
    local: bool,
    with_h: bool = True,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, int]:
    """``(e, g, h, err, bad)`` of one factor group (module docstring).

    Args:
        kind: the type code.
        params: ``(N, p)`` packed parameters.
        node: ``(N, k)`` layout rows of the factors' states.
        sqrt_info: ``(N, d, d)`` square-root informations ``R_i``.
        x_hat: ``(n, 3)`` estimates (residuals; the local increments' base point).
        x_star: ``(n, 3)`` Jacobian points.
        pose_columns: ``(k,)`` column offset in ``J_i`` of each pose slot, -1 for a point
            (implied by ``kind``; kept for the callers' uniform signature).
        local: Jacobians for GTSAM's local increments.
        with_h: False for the gradient only (``h`` is then empty, ``(N, 0, 0)``).

    Returns:
        ``e`` ``(N, d)``, ``g`` ``(N, D)``, ``h`` ``(N, D, D)``, ``err`` ``(N,)`` and ``bad``:
        the first factor whose sensor and landmark coincide, or -1.
    """
    e, g, h, err, _, bad = _LOOPS[kind][0](
        params,
        node,
        sqrt_info,
        x_hat,
        x_star,
        bool(local),
        bool(with_h),
        True,
        False,
        _NO_COLS,
        _NO_H,
        _NO_G,
    )
    return e, g, h, err, bad


def group_accumulate(
    kind: int,
    params: np.ndarray,
    node: np.ndarray,
    sqrt_info: np.ndarray,
    x_hat: np.ndarray,
    x_star: np.ndarray,
    pose_columns: np.ndarray,
    local: bool,
    cols: np.ndarray,
    H: np.ndarray,
    g: np.ndarray,
    with_g: bool = True,
) -> tuple[float, int]:
    """:func:`group_blocks` of a Gaussian group summed straight into a dense ``H``, ``g``.

    ``cols`` ``(N, D)`` are the layout columns of each factor's ``J`` columns. Returns the
    group's error and ``bad`` (as :func:`group_blocks`; ``H``, ``g`` are then incomplete).
    ``with_g=False``: ``H`` alone, bitwise the ``H`` of the full call (``g`` is not written,
    the error returned is 0).
    """
    error, bad = _ACCUMULATE[kind](
        params, node, sqrt_info, x_hat, x_star, bool(local), bool(with_g), cols, H, g
    )
    return error, bad


def errors_loop(kind: int) -> Any:
    """The compiled loop of :func:`group_errors` for the type code ``kind``.

    Called as ``loop(params, node, sqrt_info, x_hat)``, it returns what :func:`group_errors`
    returns (for a caller that evaluates many groups per call and skips the lookup).
    """
    return _LOOPS[kind][1]


def group_errors(
    kind: int,
    params: np.ndarray,
    node: np.ndarray,
    sqrt_info: np.ndarray,
    x_hat: np.ndarray,
    pose_columns: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, int]:
    """``(e, err, bad)`` of one factor group: whitened residuals and errors only."""
    return _LOOPS[kind][1](params, node, sqrt_info, x_hat)  # type: ignore[no-any-return]
