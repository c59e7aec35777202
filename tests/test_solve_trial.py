"""LM's trial path (damped solve, error, step split) equals the code it stands in for, bitwise."""

from __future__ import annotations

import numpy as np
import pytest

from swf_gtsam.errors import DegenerateGeometryError, SolverError
from swf_gtsam.factors import BearingRangeFactor, OdometryFactor, PriorFactor, StateKind
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.linear_system import accumulate, group_factors, whitened_errors
from swf_gtsam.window.solver import damped, solve_damped, solve_step, window_error
from tests.test_kernels import _factors, _layout, _states


def _outcome(fn, *args):  # type: ignore[no-untyped-def]
    """``("ok", bytes of the result)`` or ``(exception type, message)``."""
    try:
        return "ok", np.asarray(fn(*args)).tobytes()
    except (SolverError, ValueError, np.linalg.LinAlgError) as exc:
        return type(exc).__name__, str(exc)


def _system(rng: np.random.Generator) -> tuple[StateLayout, np.ndarray, np.ndarray]:
    """A window system as the solver builds it: accumulated factors, not exactly symmetric."""
    layout = _layout()
    x_hat, x_star = _states(rng)
    groups = group_factors(_factors(rng), layout)
    H, g, _ = accumulate(groups, layout, x_hat, x_star, local=True)
    # the prior's terms are summed in another order: H need not be symmetric to the last bit
    n = layout.size
    H = H + 1e-3 * np.eye(n)
    H[np.triu_indices(n, 1)] *= 1.0 + 1e-15 * rng.normal(size=n * (n - 1) // 2)
    return layout, H, g


@pytest.mark.parametrize("seed", range(8))
def test_solve_damped_is_solve_step_of_the_damped_matrix(seed: int) -> None:
    rng = np.random.default_rng(seed)
    layout, H, g = _system(rng)
    assert not np.array_equal(H, H.T)  # the factor must read the same triangle
    for lam in (0.0, 1e-9, 1e-5, 1e-2, 1.0, 1e3, 1e8):
        expected = _outcome(solve_step, layout, damped(H, lam), g)
        assert expected[0] == "ok"
        assert _outcome(solve_damped, layout, H, lam, g, -g) == expected
    H_before, g_before = H.copy(), g.copy()
    solve_damped(layout, H, 1e-5, g, -g)
    assert np.array_equal(H, H_before) and np.array_equal(g, g_before)  # inputs untouched


def test_solve_damped_raises_what_solve_step_raises() -> None:
    rng = np.random.default_rng(11)
    layout, H, g = _system(rng)
    n = layout.size
    cases = []
    indefinite = H.copy()
    indefinite[4, 4] = -50.0
    cases.append((indefinite, g, 1e-5))
    untouched = H.copy()
    cols = layout.columns(layout.keys[2])
    untouched[cols, :] = 0.0
    untouched[:, cols] = 0.0
    cases.append((untouched, g, 0.0))
    for bad in (np.nan, np.inf):
        for where in ("H", "g", "diag"):
            Hb, gb = H.copy(), g.copy()
            if where == "H":
                Hb[3, n - 2] = bad
            elif where == "g":
                gb[n - 3] = bad
            else:
                Hb[5, 5] = bad
            cases.append((Hb, gb, 1e-5))
    # finite H and g whose step overflows to inf
    cases.append((H * 1e-10, g / np.abs(g).max() * 1e300, 0.0))
    for Hc, gc, lam in cases:
        expected = _outcome(solve_step, layout, damped(Hc, lam), gc)
        assert expected[0] != "ok"
        assert _outcome(solve_damped, layout, Hc, lam, gc, -gc) == expected


def _window_error_reference(groups, x_hat):  # type: ignore[no-untyped-def]
    """The groups' part of :func:`window_error` as the general path sums it."""
    error = 0.0
    for group in groups:
        error += float(whitened_errors(group, x_hat).sum())
    return error


@pytest.mark.parametrize("robust", [False, True])
@pytest.mark.parametrize("seed", range(4))
def test_window_error_equals_the_sum_of_whitened_errors(seed: int, robust: bool) -> None:
    rng = np.random.default_rng(seed)
    layout = _layout()
    x_hat, _ = _states(rng)
    factors = _factors(rng, robust=robust)
    # enough rows in one group for numpy's pairwise sum (8 terms and more)
    factors += [
        OdometryFactor(k % 5, k % 5 + 1, rng.normal(size=3), np.eye(3) * (1 + k)) for k in range(20)
    ]
    groups = group_factors(factors, layout)
    assert any(len(gr.keys) >= 8 for gr in groups)
    assert any(not gr.gaussian for gr in groups) == robust
    got = window_error(None, layout, groups, x_hat, None)  # type: ignore[arg-type]
    assert got == _window_error_reference(groups, x_hat)
    assert isinstance(got, float)


def test_window_error_names_a_degenerate_geometry() -> None:
    layout = StateLayout((0, 1), (StateKind.POSE, StateKind.POINT))
    factors = [
        PriorFactor(0, [2.0, 3.0, 0.4], np.eye(3)),
        BearingRangeFactor(0, 1, [0.0, 1.0], np.eye(2)),
    ]
    groups = group_factors(factors, layout)
    x = np.array([[2.0, 3.0, 0.4], [2.0, 3.0, 0.0]])  # the landmark sits on the sensor
    with pytest.raises(DegenerateGeometryError, match="coincides") as ours:
        window_error(None, layout, groups, x, None)  # type: ignore[arg-type]
    with pytest.raises(DegenerateGeometryError) as reference:
        _window_error_reference(groups, x)
    assert str(ours.value) == str(reference.value)


def _split_reference(layout: StateLayout, dx: np.ndarray) -> dict[int, np.ndarray]:
    bounds = [0, *np.cumsum([k.dim for k in layout.kinds]).tolist()]
    return {k: dx[bounds[i] : bounds[i + 1]].copy() for i, k in enumerate(layout.keys)}


@pytest.mark.parametrize("seed", range(6))
def test_split_equals_the_per_state_copies(seed: int) -> None:
    rng = np.random.default_rng(seed)
    choices = (StateKind.POSE, StateKind.POINT, StateKind.POSE3, StateKind.POINT3)
    kinds = tuple(choices[int(i)] for i in rng.integers(0, 4, size=int(rng.integers(1, 12))))
    keys = tuple(int(k) for k in rng.permutation(100)[: len(kinds)])
    layout = StateLayout(keys, kinds)
    dx = rng.normal(size=layout.size)
    got, ref = layout.split(dx), _split_reference(layout, dx)
    assert list(got) == list(ref)
    for k in ref:
        assert got[k].dtype == ref[k].dtype and got[k].shape == ref[k].shape
        assert got[k].tobytes() == ref[k].tobytes()
        assert not np.shares_memory(got[k], dx)
    before = {k: v.copy() for k, v in got.items()}
    for k in got:  # writing one block changes no other block and not dx
        got[k][:] = -1.0
        assert all(np.array_equal(got[j], before[j]) for j in got if j != k)
        got[k][:] = before[k]
    assert np.array_equal(dx, np.concatenate([ref[k] for k in keys]))


@pytest.mark.parametrize("policy", ["std", "pl", "oc", "inv"])
def test_back_substitute_from_the_solve_equals_from_the_estimate(policy: str) -> None:
    """The map's back substitution with the window prior's difference read from the solve's
    ``x_hat`` gives the landmarks the estimate mapping gives, bit for bit, in every update."""
    from _streams import Driver, make_smoother, small_stream

    from swf_gtsam.window import solver

    plain = solver.back_substitute
    given = []

    def checked(wp, estimate, dx_w=None):  # type: ignore[no-untyped-def]
        ours = plain(wp, estimate, dx_w)
        reference = plain(wp, estimate)
        assert list(ours) == list(reference)
        assert all(ours[k].tobytes() == reference[k].tobytes() for k in ours)
        given.append(dx_w is not None)
        return ours

    solver.back_substitute = checked  # type: ignore[assignment]
    try:
        Driver(small_stream(120, seed=1), make_smoother(policy, map_size=None)).run()
    finally:
        solver.back_substitute = plain  # type: ignore[assignment]
    assert sum(given) > 20  # the map was kept and the solve's difference used


def _layout_reference(layout: StateLayout) -> dict[str, object]:
    """The layout's derived data as computed from its kinds and keys one by one."""
    kinds, keys = layout.kinds, layout.keys
    bounds = [0, *np.cumsum([k.dim for k in kinds]).tolist()]
    offsets = np.array(bounds[:-1], dtype=int)
    poses = np.flatnonzero([k is StateKind.POSE for k in kinds])
    points = np.flatnonzero([k is StateKind.POINT for k in kinds])
    by_width: dict[int, list[int]] = {}
    for i, k in enumerate(kinds):
        by_width.setdefault(k.width, []).append(i)
    return {
        "size": bounds[-1],
        "starts": bounds,
        "dims": np.array([k.dim for k in kinds], dtype=int),
        "offsets": offsets,
        "is_pose": np.array([k is StateKind.POSE for k in kinds]),
        "planar": all(k.planar for k in kinds),
        "width": max([3, *(k.width for k in kinds)]),
        "generic_rows": np.array([i for i, k in enumerate(kinds) if not k.planar], dtype=np.int64),
        "pose_point_columns": (
            poses,
            offsets[poses][:, None] + np.arange(3),
            points,
            offsets[points][:, None] + np.arange(2),
        ),  # fmt: skip
        "by_width": [
            (w, np.array(rows, dtype=np.int64), [keys[i] for i in rows])
            for w, rows in sorted(by_width.items())
        ],
    }


def _same_array(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)


@pytest.mark.parametrize("seed", range(10))
def test_layouts_of_the_same_kinds_share_their_derived_data(seed: int) -> None:
    rng = np.random.default_rng(seed)
    choices = (StateKind.POSE, StateKind.POINT, StateKind.POSE3, StateKind.POINT3)
    kinds = tuple(choices[int(i)] for i in rng.integers(0, 4, size=int(rng.integers(0, 12))))
    a = StateLayout(tuple(range(len(kinds))), kinds)
    b = StateLayout(tuple(int(k) for k in rng.permutation(1000)[: len(kinds)]), tuple(kinds))
    for layout in (a, b, StateLayout(b.keys, list(kinds))):  # type: ignore[arg-type]
        ref = _layout_reference(layout)
        assert layout.size == ref["size"]
        assert [layout.start(i) for i in range(len(kinds) + 1)] == ref["starts"]
        for name in ("dims", "offsets", "is_pose", "generic_rows"):
            assert _same_array(getattr(layout, name), ref[name]), name  # type: ignore[arg-type]
            assert not getattr(layout, name).flags.writeable
        assert layout.planar == ref["planar"] and layout.width == ref["width"]
        got = layout.pose_point_columns
        assert all(_same_array(x, y) for x, y in zip(got, ref["pose_point_columns"], strict=True))
        assert len(layout._by_width) == len(ref["by_width"])  # type: ignore[arg-type]
        for (w, rows, ks), (w_r, rows_r, ks_r) in zip(
            layout._by_width,
            ref["by_width"],
            strict=True,  # type: ignore[arg-type]
        ):
            assert w == w_r and _same_array(rows, rows_r) and list(ks) == ks_r
        x = rng.normal(size=(len(kinds), layout.width))
        assert layout.unstack(x).keys() == set(layout.keys)
    assert a.offsets is b.offsets  # shared, hence read-only
    with pytest.raises(ValueError, match="read-only"):
        a.offsets[0] = 1
