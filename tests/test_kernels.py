"""The compiled group kernels equal the factors' vectorized ``evaluate`` (the reference)."""

from __future__ import annotations

import copy

import gtsam
import numpy as np
import pytest

from swf_gtsam.errors import DegenerateGeometryError
from swf_gtsam.factors import (
    BearingFactor,
    BearingRangeFactor,
    OdometryFactor,
    PlanarFactor,
    PriorFactor,
    RangeFactor,
    RelativePositionFactor,
    StateKind,
)
from swf_gtsam.window.linear_system import (
    FactorGroup,
    StateLayout,
    accumulate,
    evaluate_whitened,
    group_factors,
    whitened_errors,
)

N_POSES, N_POINTS = 6, 5


def _layout() -> StateLayout:
    keys = tuple(range(N_POSES + N_POINTS))
    kinds = tuple(StateKind.POSE if k < N_POSES else StateKind.POINT for k in keys)
    return StateLayout(keys, kinds)


def _states(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    x_hat = np.zeros((N_POSES + N_POINTS, 3))
    x_hat[:, :2] = rng.uniform(-10, 10, size=(N_POSES + N_POINTS, 2))
    x_hat[:N_POSES, 2] = rng.uniform(-np.pi, np.pi, N_POSES)
    x_star = x_hat.copy()
    x_star[:, :2] += rng.normal(scale=0.3, size=(N_POSES + N_POINTS, 2))
    x_star[:N_POSES, 2] += rng.normal(scale=0.2, size=N_POSES)
    return x_hat, x_star


def _noise(rng: np.random.Generator, d: int) -> np.ndarray:
    a = rng.normal(size=(d, d))
    return a @ a.T + d * np.eye(d)  # a full covariance: R is not diagonal


def _factors(rng: np.random.Generator, robust: bool = False) -> list[PlanarFactor]:
    out: list[PlanarFactor] = []
    for k in range(N_POSES - 1):
        out.append(OdometryFactor(k, k + 1, rng.normal(size=3), _noise(rng, 3)))
    offset = np.array([0.219, -0.05])
    for k in range(N_POSES):
        lm = N_POSES + int(rng.integers(N_POINTS))
        z1, z2 = rng.normal(size=1), np.array([rng.normal(), rng.uniform(1, 5)])
        out.append(BearingFactor(k, lm, z1, _noise(rng, 1), offset))
        out.append(RangeFactor(k, lm, np.abs(z1) + 1.0, _noise(rng, 1)))
        out.append(BearingRangeFactor(k, lm, z2, _noise(rng, 2), offset))
        out.append(RelativePositionFactor(k, lm, rng.normal(size=2), _noise(rng, 2)))
    out.append(PriorFactor(0, rng.normal(size=3), _noise(rng, 3)))
    out.append(PriorFactor(N_POSES, rng.normal(size=2), _noise(rng, 2)))
    if robust:
        huber = gtsam.noiseModel.mEstimator.Huber.Create(0.5)
        model = gtsam.noiseModel.Robust.Create(huber, gtsam.noiseModel.Isotropic.Sigma(2, 0.3))
        out += [
            BearingRangeFactor(k, N_POSES + k % N_POINTS, [0.3, 2.0], model) for k in range(N_POSES)
        ]
    return out


def _reference(group: FactorGroup, x_hat: np.ndarray, x_star: np.ndarray, local: bool):
    e, jw, errors = evaluate_whitened(group, x_hat, x_star, local=local)
    jac = np.concatenate(jw, axis=2)
    return jac, e, errors


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("local", [True, False])
def test_kernel_blocks_equal_the_vectorized_evaluation(seed: int, local: bool) -> None:
    from swf_gtsam.factors import kernels

    rng = np.random.default_rng(seed)
    layout = _layout()
    x_hat, x_star = _states(rng)
    groups = group_factors(_factors(rng), layout)
    assert {g.cls for g in groups} == {
        OdometryFactor,
        BearingFactor,
        RangeFactor,
        BearingRangeFactor,
        RelativePositionFactor,
        PriorFactor,
    }
    for group in groups:
        assert group.kernel is not None
        code, packed = group.kernel
        e, g, h, err, bad = kernels.group_blocks(
            code,
            packed,
            group.node,
            group.sqrt_information,
            x_hat,
            x_star,
            group.pose_columns,
            local,
        )
        assert bad == -1
        jac, e_ref, err_ref = _reference(group, x_hat, x_star, local)
        scale = max(1.0, float(np.abs(jac).max()))
        np.testing.assert_allclose(e, e_ref, rtol=0, atol=1e-12 * max(1.0, np.abs(e_ref).max()))
        np.testing.assert_allclose(err, err_ref, rtol=1e-12, atol=1e-12)
        g_ref = np.einsum("nd,ndk->nk", e_ref, jac)
        h_ref = np.einsum("ndi,ndj->nij", jac, jac)
        np.testing.assert_allclose(g, g_ref, rtol=0, atol=1e-11 * scale * max(1, np.abs(e).max()))
        np.testing.assert_allclose(h, h_ref, rtol=0, atol=1e-11 * scale**2)
        assert np.array_equal(h, np.swapaxes(h, 1, 2))  # exactly symmetric
        e_only, err_only, bad = kernels.group_errors(
            code, packed, group.node, group.sqrt_information, x_hat, group.pose_columns
        )
        assert bad == -1
        assert np.array_equal(e_only, e) and np.array_equal(err_only, err)


_PLAIN: dict[type, type] = {}


def _without_kernel(f: PlanarFactor) -> PlanarFactor:
    """The same factor as an instance of a subclass without a kernel (the vectorized path)."""
    cls = type(f)
    if cls not in _PLAIN:
        _PLAIN[cls] = type(f"Plain{cls.__name__}", (cls,), {"kernel_inputs": _no_kernel})
    twin = copy.copy(f)
    twin.__class__ = _PLAIN[cls]
    twin.__dict__.pop("group_key", None)
    return twin


@classmethod  # type: ignore[misc]
def _no_kernel(cls, params, kinds):  # type: ignore[no-untyped-def]
    return None


@pytest.mark.parametrize("robust", [False, True])
def test_window_system_same_with_and_without_kernels(robust: bool) -> None:
    rng = np.random.default_rng(7)
    layout = _layout()
    x_hat, x_star = _states(rng)
    factors = _factors(rng, robust=robust)
    plain = [_without_kernel(f) for f in factors]
    fast_groups = group_factors(factors, layout)
    plain_groups = group_factors(plain, layout)
    assert all(g.kernel is None for g in plain_groups)
    assert all(g.kernel is not None for g in fast_groups)
    for local in (True, False):
        H, g, err = accumulate(fast_groups, layout, x_hat, x_star, local=local)
        H_p, g_p, err_p = accumulate(plain_groups, layout, x_hat, x_star, local=local)
        np.testing.assert_allclose(H, H_p, rtol=0, atol=1e-10 * np.abs(H).max())
        np.testing.assert_allclose(g, g_p, rtol=0, atol=1e-10 * np.abs(g).max())
        assert err == pytest.approx(err_p, rel=1e-12)
    plain_by_type = {(g.cls.__mro__[1], g.kinds): g for g in plain_groups}
    for a in fast_groups:
        b = plain_by_type[(a.cls, a.kinds)]
        np.testing.assert_allclose(
            whitened_errors(a, x_hat), whitened_errors(b, x_hat), rtol=1e-12, atol=1e-14
        )
    assert any(not g.gaussian for g in fast_groups) == robust


def test_kernel_path_raises_the_named_degenerate_geometry_error() -> None:
    layout = StateLayout((0, 1), (StateKind.POSE, StateKind.POINT))
    factor = BearingRangeFactor(0, 1, [0.0, 1.0], np.eye(2))
    (group,) = group_factors([factor], layout)
    x = np.array([[2.0, 3.0, 0.4], [2.0, 3.0, 0.0]])  # the landmark sits on the sensor
    with pytest.raises(DegenerateGeometryError, match=r"BearingRangeFactor\(.*coincides"):
        accumulate([group], layout, x, x, local=True)
    with pytest.raises(DegenerateGeometryError, match="coincides"):
        whitened_errors(group, x)


class _ShiftedBearing(BearingFactor):
    """A user's subclass with its own measurement model: the kernel must not stand in for it."""

    @classmethod
    def h(cls, p_rel):  # type: ignore[no-untyped-def]
        z, z_D = super().h(p_rel)
        return z + 0.25, z_D


def test_subclasses_with_their_own_maths_are_not_compiled() -> None:
    rng = np.random.default_rng(3)
    layout = _layout()
    x_hat, x_star = _states(rng)
    ours = _ShiftedBearing(0, N_POSES, [0.1], [0.05])
    plain = BearingFactor(0, N_POSES, [0.1], [0.05])
    (g_ours,) = group_factors([ours], layout)
    (g_plain,) = group_factors([plain], layout)
    assert g_ours.kernel is None and g_plain.kernel is not None
    e_ours = whitened_errors(g_ours, x_hat)
    r = ours.residual(x_hat[0], x_hat[N_POSES, :2])
    assert e_ours[0] == pytest.approx(0.5 * (r[0] / 0.05) ** 2, rel=1e-12)
    assert e_ours[0] != pytest.approx(whitened_errors(g_plain, x_hat)[0], rel=1e-3)


def test_compiled_falls_back_to_no_cache(monkeypatch: pytest.MonkeyPatch) -> None:
    """Where numba finds no writable cache location it raises; the loop is compiled uncached."""
    import numba

    from swf_gtsam import compiled as compiled_module

    real = numba.njit
    seen = []

    def njit(**options):  # type: ignore[no-untyped-def]
        seen.append(options["cache"])
        if options["cache"]:
            raise RuntimeError("cannot cache function 'f': no locator available for file")
        return real(**options)

    monkeypatch.setattr(compiled_module.numba, "njit", njit)

    def twice(x: float) -> float:
        return 2.0 * x

    fast = compiled_module.compiled(twice)
    assert fast(1.5) == 3.0 and seen == [True, False]
    seen.clear()
    inlined = compiled_module.compiled(inline=True)(twice)
    assert inlined(1.5) == 3.0 and seen == [True, False]
