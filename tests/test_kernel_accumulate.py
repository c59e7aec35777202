"""``kernels.group_accumulate``'s own compiled loops equal the general loop's dense mode bitwise.

The general loop (``_LOOPS[kind][0]`` with ``dense=True``) is what ``group_accumulate`` called
before it had its own entry points, which return ``(error, bad)`` only.
"""

from __future__ import annotations

import numpy as np
import pytest
from test_kernels import _factors, _layout, _states

from swf_gtsam.factors import kernels
from swf_gtsam.window.groups import group_factors


def _general(kind, params, node, sqrt_info, x_hat, x_star, local, cols, H, g, with_g):  # type: ignore[no-untyped-def]  # noqa: E501
    _, _, _, _, error, bad = kernels._LOOPS[kind][0](
        params, node, sqrt_info, x_hat, x_star, bool(local), True, bool(with_g), True, cols, H, g
    )
    return error, bad


def _columns(group, layout) -> np.ndarray:  # type: ignore[no-untyped-def]
    return np.ascontiguousarray(group.column_block(layout), dtype=np.int64)


@pytest.mark.parametrize("seed", range(8))
@pytest.mark.parametrize("local", [True, False])
@pytest.mark.parametrize("with_g", [True, False])
@pytest.mark.parametrize("same", [True, False])
def test_group_accumulate_equals_the_general_loop_bitwise(
    seed: int, local: bool, with_g: bool, same: bool
) -> None:
    rng = np.random.default_rng(seed)
    layout = _layout()
    x_hat, x_star = _states(rng)
    if same:
        x_star = x_hat  # the same array: the first pose's cosine and sine computed once
    groups = group_factors(_factors(rng), layout)
    codes = set()
    for group in groups:
        assert group.kernel is not None
        code, packed = group.kernel
        codes.add(code)
        cols = _columns(group, layout)
        H0 = rng.normal(size=(layout.size, layout.size))  # sums land on what is there
        g0 = rng.normal(size=layout.size)
        H_new, g_new, H_old, g_old = H0.copy(), g0.copy(), H0.copy(), g0.copy()
        args = (code, packed, group.node, group.sqrt_information, x_hat, x_star)
        new = kernels.group_accumulate(
            *args, group.pose_columns, local, cols, H_new, g_new, with_g=with_g
        )
        old = _general(*args, local, cols, H_old, g_old, with_g)
        assert new[1] == old[1] == -1
        assert np.float64(new[0]).tobytes() == np.float64(old[0]).tobytes()
        assert H_new.tobytes() == H_old.tobytes() and g_new.tobytes() == g_old.tobytes()
        assert not np.array_equal(H_new, H0)
    assert codes == set(kernels._ACCUMULATE)


def test_group_accumulate_reports_the_same_degenerate_factor() -> None:
    rng = np.random.default_rng(3)
    layout = _layout()
    x_hat, _ = _states(rng)
    groups = group_factors(_factors(rng), layout)
    measured = [
        g
        for g in groups
        if g.kernel is not None and g.node.shape[1] == 2 and g.kernel[0] != kernels.ODOMETRY
    ]
    assert len(measured) == 4
    for group in measured:
        code, packed = group.kernel
        i = group.node.shape[0] // 2
        x = x_hat.copy()
        # the landmark of factor i on its sensor (pose position plus the rotated offset)
        pose, lm = group.node[i]
        c, s = np.cos(x[pose, 2]), np.sin(x[pose, 2])
        d = kernels._dims.py_func(code)[0]
        off = packed[i, d : d + 2]
        x[lm, 0] = x[pose, 0] + c * off[0] - s * off[1]
        x[lm, 1] = x[pose, 1] + s * off[0] + c * off[1]
        cols = _columns(group, layout)
        H_new, g_new = np.zeros((layout.size, layout.size)), np.zeros(layout.size)
        H_old, g_old = H_new.copy(), g_new.copy()
        args = (code, packed, group.node, group.sqrt_information, x, x)
        new = kernels.group_accumulate(*args, group.pose_columns, True, cols, H_new, g_new)
        old = _general(*args, True, cols, H_old, g_old, True)
        if code == kernels.RELATIVE_POSITION:  # defined at any distance
            assert new[1] == old[1] == -1
        else:
            assert new[1] == old[1] and 0 <= new[1] <= i
        assert np.float64(new[0]).tobytes() == np.float64(old[0]).tobytes()
        assert H_new.tobytes() == H_old.tobytes() and g_new.tobytes() == g_old.tobytes()
