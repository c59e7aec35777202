"""The compiled damped trial solve equals scipy's ``dpotrf`` + ``dpotrs`` path, bit for bit."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from swf_gtsam.window import trial_kernel
from swf_gtsam.window.dense import damped_factor, finite_factor_and_step
from swf_gtsam.window.solver import solve_damped
from swf_gtsam.window.trial_kernel import damped_step
from tests.test_solve_trial import _system

LAMBDAS = (0.0, 1e-12, 1e-9, 1e-5, 1e-2, 1.0, 1e3, 1e8)
#: The comparisons with the scipy path need the compiled solve to run on this SciPy.
needs_int32_lapack = pytest.mark.skipif(
    not trial_kernel.LAPACK_INT32, reason="this SciPy's LAPACK does not take 32-bit integers"
)


def _reference(H: np.ndarray, lam: float, neg_g: np.ndarray) -> np.ndarray | None:
    """The step of the scipy path (``damped_factor``, ``dpotrs``, finiteness), else None."""
    factor = damped_factor(H, lam)
    if factor is None:
        return None
    x, info = scipy.linalg.lapack.dpotrs(factor, neg_g, lower=False)
    if info != 0 or not finite_factor_and_step(factor, x):
        return None
    return np.asarray(x)


def _spd(rng: np.random.Generator, n: int) -> np.ndarray:
    """A random SPD matrix of a wide spread of scales, not exactly symmetric."""
    A = rng.normal(size=(n, n)) * np.exp(rng.normal(size=n))
    H = A @ A.T + 1e-6 * np.eye(n)
    if n > 1:  # as the solver's accumulated systems: the triangles differ in the last bits
        H[np.triu_indices(n, 1)] *= 1.0 + 1e-15 * rng.normal(size=n * (n - 1) // 2)
    return H


def _check(H: np.ndarray, lam: float, neg_g: np.ndarray) -> bool:
    """Assert the kernel's outcome equals the reference's; whether the step succeeded."""
    H_before, g_before = H.copy(), neg_g.copy()
    expected = _reference(H, lam, neg_g)
    x, ok = damped_step(H, lam, neg_g)
    assert ok == (expected is not None)
    if expected is not None:
        assert x.dtype == expected.dtype and x.shape == expected.shape
        assert x.tobytes() == expected.tobytes()
    assert H.tobytes() == H_before.tobytes() and neg_g.tobytes() == g_before.tobytes()
    return ok


@needs_int32_lapack
@pytest.mark.parametrize("seed", range(4))
def test_damped_step_is_bitwise_the_scipy_path(seed: int) -> None:
    rng = np.random.default_rng(seed)
    sizes = [*range(1, 30), *rng.integers(30, 201, size=25).tolist(), 200]
    solved = 0
    for n in sizes:
        H = _spd(rng, int(n))
        neg_g = rng.normal(size=int(n)) * 10.0 ** rng.integers(-6, 6)
        for lam in LAMBDAS:
            solved += _check(H, lam, neg_g)
    assert solved == len(sizes) * len(LAMBDAS)  # every one of these systems is solved


@needs_int32_lapack
@pytest.mark.parametrize("seed", range(3))
def test_damped_step_fails_where_the_scipy_path_fails(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    failures = 0
    for n in [1, 2, 3, 7, 16, 40, 83, 130, 200]:
        base = _spd(rng, n)
        neg_g = rng.normal(size=n)
        cases = []
        indefinite = base.copy()
        indefinite[n // 2, n // 2] = -1e3 * abs(base).max()
        cases.append((indefinite, neg_g, 1e-5))
        rank_deficient = rng.normal(size=(n, max(n // 2, 1)))
        cases.append((rank_deficient @ rank_deficient.T, neg_g, 0.0))
        for bad in (np.nan, np.inf, -np.inf):
            for where in ("upper", "lower", "diag", "g"):
                Hb, gb = base.copy(), neg_g.copy()
                i, j = sorted(rng.integers(0, n, size=2).tolist())
                if where == "upper":
                    Hb[i, j] = bad
                elif where == "lower":
                    Hb[j, i] = bad  # not read by the upper factorization
                elif where == "diag":
                    Hb[i, i] = bad
                else:
                    gb[i] = bad
                cases.append((Hb, gb, 1e-5))
        # finite H and g whose step overflows
        cases.append((base * 1e-300, neg_g / np.abs(neg_g).max() * 1e300, 0.0))
        for Hc, gc, lam in cases:
            failures += not _check(Hc, lam, gc)
    assert failures > 9 * 10  # the failing branches were taken


@needs_int32_lapack
def test_damped_step_accepts_non_contiguous_inputs() -> None:
    rng = np.random.default_rng(7)
    H = _spd(rng, 50)
    neg_g = rng.normal(size=100)[::2]
    Hf = np.asfortranarray(H)
    x, ok = damped_step(Hf, 1e-3, neg_g)
    expected = _reference(H, 1e-3, np.ascontiguousarray(neg_g))
    assert ok and expected is not None and x.tobytes() == expected.tobytes()


@needs_int32_lapack
def test_damped_step_reads_only_the_upper_triangle() -> None:
    """As ``dpotrf`` ("U") on the Fortran copy: ``H``'s strict lower triangle is not read."""
    rng = np.random.default_rng(8)
    H = _spd(rng, 30)
    neg_g = rng.normal(size=30)
    bad = H.copy()
    bad[np.tril_indices(30, -1)] = np.nan
    clean, ok = damped_step(H, 1e-5, neg_g)
    x, ok_bad = damped_step(bad, 1e-5, neg_g)
    assert ok and ok_bad and x.tobytes() == clean.tobytes()
    assert _check(bad, 1e-5, neg_g)


@pytest.mark.parametrize(
    "case", ["neg_g float32", "neg_g short", "H int64", "H not square", "neg_g 2-D", "order 0"]
)
def test_damped_step_leaves_inputs_lapack_cannot_take_to_the_checked_path(case: str) -> None:
    # LAPACK reads raw buffers: another dtype or a short vector would be read past its end
    rng = np.random.default_rng(7)
    H, neg_g = _spd(rng, 12), rng.normal(size=12)
    if case == "neg_g float32":
        neg_g = neg_g.astype(np.float32)
    elif case == "neg_g short":
        neg_g = neg_g[:10]
    elif case == "H int64":
        H = np.rint(H * 100).astype(np.int64)
    elif case == "H not square":
        H = H[:, :11]
    elif case == "neg_g 2-D":
        neg_g = neg_g.reshape(12, 1)
    else:
        H, neg_g = np.zeros((0, 0)), np.zeros(0)
    H_before, g_before = H.copy(), neg_g.copy()
    x, ok = damped_step(H, 1e-3, neg_g)
    assert not ok
    assert H.tobytes() == H_before.tobytes() and neg_g.tobytes() == g_before.tobytes()


def test_solve_damped_with_a_float32_gradient_is_the_scipy_paths_step() -> None:
    # the checked path converts as scipy's dpotrs wrapper did: the same step, bit for bit
    rng = np.random.default_rng(11)
    layout, H, g = _system(rng)
    g32 = g.astype(np.float32)
    for lam in (0.0, 1e-5, 1.0):
        expected = _reference(H, lam, -g32)
        assert expected is not None
        assert solve_damped(layout, H, lam, g32, -g32).tobytes() == expected.tobytes()


def _config(record: object) -> object:
    def show_config(mode: str = "stdout") -> object:
        assert mode == "dicts"
        if isinstance(record, Exception):
            raise record
        return record

    return show_config


@pytest.mark.parametrize(
    ("record", "int32"),
    [
        ({"Build Dependencies": {"lapack": {"has ilp64": False}}}, True),
        ({"Build Dependencies": {"lapack": {"has ilp64": "False"}}}, True),
        ({"Build Dependencies": {"lapack": {"has ilp64": True}}}, False),
        (
            {
                "Build Dependencies": {
                    "lapack": {"has ilp64": False},
                    "blas": {"cython blas ilp64": "True"},
                }
            },
            False,
        ),
        ({"Build Dependencies": {"lapack": {}}}, False),  # no record: not guessed
        ({"Build Dependencies": {}}, False),
        (KeyError("no such mode"), False),
    ],
)
def test_lapack_integer_size_is_read_from_scipys_build_record(
    monkeypatch: pytest.MonkeyPatch, record: object, int32: bool
) -> None:
    monkeypatch.setattr(trial_kernel.scipy, "show_config", _config(record))
    assert trial_kernel.lapack_takes_int32() is int32


def test_without_an_int32_lapack_every_solve_takes_the_scipy_path(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    rng = np.random.default_rng(3)
    layout, H, g = _system(rng)
    expected = {lam: solve_damped(layout, H, lam, g, -g).tobytes() for lam in (0.0, 1e-5, 1.0)}
    monkeypatch.setattr(trial_kernel, "LAPACK_INT32", False)
    assert not damped_step(H, 1e-5, -g)[1]
    for lam, step in expected.items():
        assert solve_damped(layout, H, lam, g, -g).tobytes() == step
