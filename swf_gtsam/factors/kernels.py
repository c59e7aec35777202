"""Compiled (numba) linearization of the package's factor types, one group per call.

The window and the batch re-linearize every factor several times per update. The vectorized
``evaluate`` of each factor class is the reference (readable, documented, numerically
checked); this module computes the same residuals and Jacobians factor by factor in compiled
loops, whitens them, converts pose columns to GTSAM's local increments and forms the
per-factor normal-equation blocks in one call per factor group, which removes the ~100 small
numpy calls per group that dominated the update time. ``tests/test_kernels.py`` checks every
type against ``evaluate`` to 1e-12.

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

import numpy as np

from swf_gtsam.compiled import compiled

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


@_inline
def _wrap(a: float) -> float:
    return (a + np.pi) % (2.0 * np.pi) - np.pi


@_inline
def _p_rel(
    pose: np.ndarray, landmark: np.ndarray, p: np.ndarray, d: int, c: float, s: float
) -> tuple[float, float]:
    """``C(phi)^T (p_L - p_R) - offset`` (``c, s = cos, sin phi``); the offset follows ``z``."""
    dx, dy = landmark[0] - pose[0], landmark[1] - pose[1]
    return c * dx + s * dy - p[d], -s * dx + c * dy - p[d + 1]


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
def _residual(
    kind: int, p: np.ndarray, xs: np.ndarray, node: np.ndarray, r: np.ndarray, c: float, s: float
) -> bool:
    """Residual of one factor at the stacked states ``xs``; False if the geometry is degenerate.

    ``c, s``: cosine and sine of the heading of the factor's first pose in ``xs``.
    """
    if kind == ODOMETRY:
        a, b = xs[node[0]], xs[node[1]]
        dx, dy = b[0] - a[0], b[1] - a[1]
        r[0] = c * dx + s * dy - p[0]
        r[1] = -s * dx + c * dy - p[1]
        r[2] = _wrap(b[2] - a[2] - p[2])
        return True
    if kind == PRIOR_POSE:
        x = xs[node[0]]
        c, s = np.cos(p[2]), np.sin(p[2])
        dx, dy = x[0] - p[0], x[1] - p[1]
        r[0] = c * dx + s * dy
        r[1] = -s * dx + c * dy
        r[2] = _wrap(x[2] - p[2])
        return True
    if kind == PRIOR_POINT:
        x = xs[node[0]]
        r[0] = x[0] - p[0]
        r[1] = x[1] - p[1]
        return True
    d = r.shape[0]
    x, y = _p_rel(xs[node[0]], xs[node[1]], p, d, c, s)
    if kind != RELATIVE_POSITION and not np.sqrt(x * x + y * y) > MIN_SENSOR_DISTANCE:
        return False
    _h(kind, x, y, r)
    for k in range(d):
        r[k] -= p[k]
    if kind == BEARING or kind == BEARING_RANGE:
        r[0] = _wrap(r[0])
    return True


@_inline
def _jacobian(
    kind: int,
    p: np.ndarray,
    xs: np.ndarray,
    node: np.ndarray,
    jac: np.ndarray,
    h_D: np.ndarray,
    c: float,
    s: float,
) -> bool:
    """Global-error-state Jacobian ``d x D`` of one factor at ``xs``; False if degenerate.

    ``c, s``: cosine and sine of the heading of the factor's first pose in ``xs``.
    """
    jac[:] = 0.0
    if kind == ODOMETRY:
        a, b = xs[node[0]], xs[node[1]]
        vx, vy = b[0] - a[0], b[1] - a[1]
        # r_D_from = [[-C^T, -C^T J v], [0, 0, -1]], r_D_to = [[C^T, 0], [0, 0, 1]], J v = (-vy, vx)
        jac[0, 0], jac[0, 1] = -c, -s
        jac[1, 0], jac[1, 1] = s, -c
        jac[0, 2] = -(c * -vy + s * vx)
        jac[1, 2] = -(-s * -vy + c * vx)
        jac[2, 2] = -1.0
        jac[0, 3], jac[0, 4] = c, s
        jac[1, 3], jac[1, 4] = -s, c
        jac[2, 5] = 1.0
        return True
    if kind == PRIOR_POSE:
        c, s = np.cos(p[2]), np.sin(p[2])
        jac[0, 0], jac[0, 1] = c, s
        jac[1, 0], jac[1, 1] = -s, c
        jac[2, 2] = 1.0
        return True
    if kind == PRIOR_POINT:
        jac[0, 0] = 1.0
        jac[1, 1] = 1.0
        return True
    d = jac.shape[0]
    pose, landmark = xs[node[0]], xs[node[1]]
    x, y = _p_rel(pose, landmark, p, d, c, s)
    if kind != RELATIVE_POSITION and not np.sqrt(x * x + y * y) > MIN_SENSOR_DISTANCE:
        return False
    _h_D_p_rel(kind, x, y, h_D)
    vx, vy = landmark[0] - pose[0], landmark[1] - pose[1]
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
def _whitened(
    kind: int,
    p: np.ndarray,
    node: np.ndarray,
    R: np.ndarray,
    x_hat: np.ndarray,
    x_star: np.ndarray,
    pose_columns: np.ndarray,
    local: bool,
    same: bool,
    r: np.ndarray,
    jac: np.ndarray,
    h_D: np.ndarray,
    e: np.ndarray,
    jw: np.ndarray,
) -> bool:
    """``e = R r(x_hat)`` and ``jw = R J(x*) [T]`` of one factor; False if degenerate.

    ``same``: ``x_star`` is ``x_hat`` (the first pose's cosine and sine are computed once).
    """
    ok, c_hat, s_hat = _whitened_residual(kind, p, node, R, x_hat, pose_columns, r, e)
    if not ok:
        return False
    c_star, s_star = c_hat, s_hat
    if not same and pose_columns[0] >= 0:
        phi = x_star[node[0], 2]
        c_star, s_star = np.cos(phi), np.sin(phi)
    if not _jacobian(kind, p, x_star, node, jac, h_D, c_star, s_star):
        return False
    d, width = jac.shape
    if local:
        for j in range(node.shape[0]):
            o = pose_columns[j]
            if o >= 0:
                if j == 0:
                    c, s = c_hat, s_hat
                else:
                    phi = x_hat[node[j], 2]
                    c, s = np.cos(phi), np.sin(phi)
                for k in range(d):
                    j0, j1 = jac[k, o], jac[k, o + 1]
                    jac[k, o] = j0 * c + j1 * s
                    jac[k, o + 1] = -j0 * s + j1 * c
    for k in range(d):
        for col in range(width):
            acc = 0.0
            for m in range(d):
                acc += R[k, m] * jac[m, col]
            jw[k, col] = acc
    return True


@_inline
def _whitened_residual(
    kind: int,
    p: np.ndarray,
    node: np.ndarray,
    R: np.ndarray,
    x_hat: np.ndarray,
    pose_columns: np.ndarray,
    r: np.ndarray,
    e: np.ndarray,
) -> tuple[bool, float, float]:
    """``e = R r(x_hat)`` of one factor; ``(ok, cos, sin)`` of its first pose's heading."""
    c, s = 1.0, 0.0
    if pose_columns[0] >= 0:
        phi = x_hat[node[0], 2]
        c, s = np.cos(phi), np.sin(phi)
    if not _residual(kind, p, x_hat, node, r, c, s):
        return False, c, s
    d = r.shape[0]
    for k in range(d):
        acc = 0.0
        for m in range(d):
            acc += R[k, m] * r[m]
        e[k] = acc
    return True, c, s


@_inline
def _normal_terms(
    jw: np.ndarray, e: np.ndarray, g: np.ndarray, h: np.ndarray, with_h: bool
) -> float:
    """``g = jw^T e``, ``h = jw^T jw`` (if ``with_h``) of one factor; returns ``0.5 |e|^2``."""
    d, width = jw.shape
    sq = 0.0
    for k in range(d):
        sq += e[k] * e[k]
    for a in range(width):
        acc = 0.0
        for k in range(d):
            acc += jw[k, a] * e[k]
        g[a] = acc
        if not with_h:
            continue
        for b in range(a, width):
            acc = 0.0
            for k in range(d):
                acc += jw[k, a] * jw[k, b]
            h[a, b] = acc
            h[b, a] = acc
    return 0.5 * sq


@_inline
def _width(node: np.ndarray, pose_columns: np.ndarray) -> int:
    width = 0
    for j in range(node.shape[1]):
        width += 3 if pose_columns[j] >= 0 else 2
    return width


@_jit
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
        pose_columns: ``(k,)`` column offset in ``J_i`` of each pose slot, -1 for a point.
        local: Jacobians for GTSAM's local increments.
        with_h: False for the gradient only (``h`` is then empty, ``(N, 0, 0)``).

    Returns:
        ``e`` ``(N, d)``, ``g`` ``(N, D)``, ``h`` ``(N, D, D)``, ``err`` ``(N,)`` and ``bad``:
        the first factor whose sensor and landmark coincide, or -1.
    """
    n_f, d = sqrt_info.shape[0], sqrt_info.shape[1]
    width = _width(node, pose_columns)
    same = x_star is x_hat
    e = np.zeros((n_f, d))
    g = np.zeros((n_f, width))
    h = np.zeros((n_f, width, width)) if with_h else np.zeros((n_f, 0, 0))
    err = np.zeros(n_f)
    r = np.zeros(d)
    jac = np.zeros((d, width))
    h_D = np.zeros((2, 2))
    jw = np.zeros((d, width))
    for i in range(n_f):
        ok = _whitened(
            kind, params[i], node[i], sqrt_info[i], x_hat, x_star, pose_columns, local,
            same, r, jac, h_D, e[i], jw,
        )
        if not ok:
            return e, g, h, err, i
        err[i] = _normal_terms(jw, e[i], g[i], h[i], with_h)
    return e, g, h, err, -1


@_jit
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
) -> tuple[float, int]:
    """:func:`group_blocks` of a Gaussian group summed straight into a dense ``H``, ``g``.

    ``cols`` ``(N, D)`` are the layout columns of each factor's ``J`` columns. Returns the
    group's error and ``bad`` (as :func:`group_blocks`; ``H``, ``g`` are then incomplete).
    """
    n_f, d = sqrt_info.shape[0], sqrt_info.shape[1]
    width = _width(node, pose_columns)
    same = x_star is x_hat
    r = np.zeros(d)
    jac = np.zeros((d, width))
    h_D = np.zeros((2, 2))
    jw = np.zeros((d, width))
    e = np.zeros(d)
    g_i = np.zeros(width)
    h_i = np.zeros((width, width))
    error = 0.0
    for i in range(n_f):
        ok = _whitened(
            kind, params[i], node[i], sqrt_info[i], x_hat, x_star, pose_columns, local,
            same, r, jac, h_D, e, jw,
        )
        if not ok:
            return error, i
        error += _normal_terms(jw, e, g_i, h_i, True)
        ci = cols[i]
        for a in range(width):
            g[ci[a]] += g_i[a]
            for b in range(a, width):
                H[ci[a], ci[b]] += h_i[a, b]
                if b != a:
                    H[ci[b], ci[a]] += h_i[a, b]
    return error, -1


@_inline
def _errors_rows(
    kind: int,
    params: np.ndarray,
    node: np.ndarray,
    sqrt_info: np.ndarray,
    x_hat: np.ndarray,
    pose_columns: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, int]:
    """``(e, err, bad)`` of one factor group: whitened residuals and errors only."""
    n_f, d = sqrt_info.shape[0], sqrt_info.shape[1]
    e = np.zeros((n_f, d))
    err = np.zeros(n_f)
    r = np.zeros(d)
    for i in range(n_f):
        ok, _, _ = _whitened_residual(
            kind, params[i], node[i], sqrt_info[i], x_hat, pose_columns, r, e[i]
        )
        if not ok:
            return e, err, i
        sq = 0.0
        for k in range(d):
            sq += e[i, k] * e[i, k]
        err[i] = 0.5 * sq
    return e, err, -1


# The error kernel (evaluated at every trial step) calls its row loop with the type code as a
# compile-time constant: numba inlines the loop and its helpers and the branches on the type
# fold away, 2.4x faster than one loop testing every factor's code, bit for bit the same
# arithmetic. Done for the linearization kernels too, it gained 15-20% there but took over a
# minute to compile in a fresh environment, so those stay generic.


@_jit
def group_errors(
    kind: int,
    params: np.ndarray,
    node: np.ndarray,
    sqrt_info: np.ndarray,
    x_hat: np.ndarray,
    pose_columns: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, int]:
    """``(e, err, bad)`` of one factor group (:func:`_errors_rows`)."""
    if kind == ODOMETRY:
        return _errors_rows(ODOMETRY, params, node, sqrt_info, x_hat, pose_columns)
    if kind == BEARING:
        return _errors_rows(BEARING, params, node, sqrt_info, x_hat, pose_columns)
    if kind == RANGE:
        return _errors_rows(RANGE, params, node, sqrt_info, x_hat, pose_columns)
    if kind == BEARING_RANGE:
        return _errors_rows(BEARING_RANGE, params, node, sqrt_info, x_hat, pose_columns)
    if kind == RELATIVE_POSITION:
        return _errors_rows(RELATIVE_POSITION, params, node, sqrt_info, x_hat, pose_columns)
    if kind == PRIOR_POSE:
        return _errors_rows(PRIOR_POSE, params, node, sqrt_info, x_hat, pose_columns)
    return _errors_rows(PRIOR_POINT, params, node, sqrt_info, x_hat, pose_columns)
