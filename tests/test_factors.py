"""Tests of the planar factors: Jacobians, GTSAM twins, constructors, bad input, robust noise.

Each factor case supplies only a constructor and a sampler of states (``FactorCase``); the
checks are shared and parametrized over the cases (symforce / jaxlie style).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import gtsam
import numpy as np
import pytest
from gtsam import symbol
from gtsam.utils.numerical_derivative import numericalDerivative11

from swf_gtsam import SwfError
from swf_gtsam.errors import (
    DegenerateGeometryError,
    NoiseModelError,
    NonFiniteError,
    SingularNoiseError,
    UnknownKeyError,
    ValueTypeError,
)
from swf_gtsam.factors import (
    BearingFactor,
    BearingRangeFactor,
    OdometryFactor,
    PlanarFactor,
    PriorFactor,
    RangeFactor,
    RelativePositionFactor,
    StateKind,
    measurement_factor,
)
from swf_gtsam.factors.base import stack_parameters
from swf_gtsam.factors.odometry import unicycle_increment
from swf_gtsam.geometry import global_D_local, rotation, wrap_angle
from swf_gtsam.noise import robust_sqrt_weights

X0, X1, L2 = symbol("x", 0), symbol("x", 1), symbol("l", 2)
N_RANDOM = 100


# --------------------------------------------------------------------------------------------
# cases: a constructor and a state sampler per factor
# --------------------------------------------------------------------------------------------


def random_pose(rng: np.random.Generator) -> np.ndarray:
    return np.array([*rng.uniform(-5, 5, 2), rng.uniform(-np.pi, np.pi)])


def compose(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    p = gtsam.Pose2(*a).compose(gtsam.Pose2(*b))
    return np.array([p.x(), p.y(), p.theta()])


def h_true(kind: type, pose: np.ndarray, landmark: np.ndarray, offset: np.ndarray) -> np.ndarray:
    p_rel = rotation(pose[2]).T @ (landmark - pose[:2]) - offset
    b, r = np.arctan2(p_rel[1], p_rel[0]), np.linalg.norm(p_rel)
    return {
        BearingFactor: np.array([b]),
        RangeFactor: np.array([r]),
        BearingRangeFactor: np.array([b, r]),
        RelativePositionFactor: p_rel,
    }[kind]


def measurement_states(
    rng: np.random.Generator, offset: np.ndarray, dist: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    pose = random_pose(rng)
    d = rng.uniform(0.5, 10.0) if dist is None else dist
    a = rng.uniform(-np.pi, np.pi)
    sensor = pose[:2] + rotation(pose[2]) @ offset
    landmark = sensor + rotation(pose[2]) @ (d * np.array([np.cos(a), np.sin(a)]))
    return pose, landmark


@dataclass(frozen=True)
class FactorCase:
    """A factor type: ``make(rng, states)`` builds a factor near ``states`` from ``sample(rng)``."""

    name: str
    sample: Callable[[np.random.Generator], list[np.ndarray]]
    make: Callable[[np.random.Generator, list[np.ndarray]], PlanarFactor]
    kinds: tuple[StateKind, ...]

    def draw(self, rng: np.random.Generator) -> tuple[PlanarFactor, list[np.ndarray]]:
        states = self.sample(rng)
        return self.make(rng, states), states


def _measurement_case(cls: type, offset: np.ndarray | None) -> FactorCase:
    off = np.zeros(2) if offset is None else offset
    dim = 2 if cls in (BearingRangeFactor, RelativePositionFactor) else 1

    def make(rng: np.random.Generator, s: list[np.ndarray]) -> PlanarFactor:
        z = h_true(cls, s[0], s[1], off) + 0.01 * rng.normal(size=dim)
        sig = rng.uniform(0.05, 0.3, dim)
        return cls(X1, L2, z, sig, sensor_offset=offset)

    return FactorCase(
        f"{cls.__name__}{'' if offset is None else '+offset'}",
        lambda rng: list(measurement_states(rng, off)),
        make,
        (StateKind.POSE, StateKind.POINT),
    )


def _odometry_make(rng: np.random.Generator, s: list[np.ndarray]) -> PlanarFactor:
    rel = gtsam.Pose2(*s[0]).between(gtsam.Pose2(*s[1]))
    u = np.array([rel.x(), rel.y(), rel.theta()]) + 0.01 * rng.normal(size=3)
    a = rng.normal(size=(3, 3))
    return OdometryFactor(X0, X1, u, 0.01 * a @ a.T + 1e-3 * np.eye(3))


def _odometry_sample(rng: np.random.Generator) -> list[np.ndarray]:
    a = random_pose(rng)
    u = np.array([*rng.uniform(-1, 1, 2), rng.uniform(-np.pi, np.pi)])
    return [a, compose(a, u)]


def _prior_pose_make(rng: np.random.Generator, s: list[np.ndarray]) -> PlanarFactor:
    mean = s[0] + 0.05 * rng.normal(size=3)
    return PriorFactor(X1, gtsam.Pose2(*mean), rng.uniform(0.05, 0.3, 3))


def _prior_point_make(rng: np.random.Generator, s: list[np.ndarray]) -> PlanarFactor:
    return PriorFactor(L2, s[0] + 0.05 * rng.normal(size=2), rng.uniform(0.05, 0.3, 2))


OFFSET = np.array([0.219, -0.05])
CASES = [
    FactorCase("OdometryFactor", _odometry_sample, _odometry_make, (StateKind.POSE,) * 2),
    FactorCase("PriorPose", lambda rng: [random_pose(rng)], _prior_pose_make, (StateKind.POSE,)),
    FactorCase(
        "PriorPoint", lambda rng: [rng.uniform(-5, 5, 2)], _prior_point_make, (StateKind.POINT,)
    ),
] + [
    _measurement_case(cls, off)
    for cls in (BearingFactor, RangeFactor, BearingRangeFactor, RelativePositionFactor)
    for off in (None, OFFSET)
]
MEASUREMENT_CASES = [c for c in CASES if c.kinds == (StateKind.POSE, StateKind.POINT)]


@pytest.fixture(params=CASES, ids=lambda c: c.name)
def case(request: pytest.FixtureRequest) -> FactorCase:
    return request.param


# --------------------------------------------------------------------------------------------
# helpers
# --------------------------------------------------------------------------------------------


def to_value(state: np.ndarray, kind: StateKind) -> gtsam.Pose2 | np.ndarray:
    return gtsam.Pose2(*state) if kind is StateKind.POSE else np.array(state, dtype=float)


def from_value(value: gtsam.Pose2 | np.ndarray) -> np.ndarray:
    if isinstance(value, gtsam.Pose2):
        return np.array([value.x(), value.y(), value.theta()])
    return np.asarray(value, dtype=float)


def make_values(factor: PlanarFactor, states: list[np.ndarray]) -> gtsam.Values:
    values = gtsam.Values()
    for key, s, kind in zip(factor.keys, states, factor.state_kinds, strict=True):
        if kind is StateKind.POSE:
            values.insert(key, gtsam.Pose2(*s))
        else:
            values.insert(key, np.asarray(s, dtype=float))
    return values


def numeric_local(
    factor: PlanarFactor, states: list[np.ndarray], delta: float = 1e-5
) -> list[np.ndarray]:
    """GTSAM's numerical derivative of the residual through retract at each state."""
    out = []
    for i, kind in enumerate(factor.state_kinds):

        def h(value: gtsam.Pose2 | np.ndarray, i: int = i) -> np.ndarray:
            s = list(states)
            s[i] = from_value(value)
            return factor.residual(*s)

        out.append(numericalDerivative11(h, to_value(states[i], kind), delta))
    return out


def numeric_global(
    factor: PlanarFactor, states: list[np.ndarray], delta: float = 1e-6
) -> list[np.ndarray]:
    """Central differences of the residual under the paper's global additive perturbation."""
    out = []
    for i, s in enumerate(states):
        cols = []
        for j in range(s.size):
            e = np.zeros(s.size)
            e[j] = delta
            plus, minus = list(states), list(states)
            plus[i], minus[i] = s + e, s - e
            diff = factor.residual(*plus) - factor.residual(*minus)
            cols.append(diff / (2 * delta))
        out.append(np.stack(cols, axis=1))
    return out


def assert_jac_close(an: np.ndarray, num: np.ndarray, tol: float, what: str) -> None:
    scale = 1.0 + float(np.abs(an).max())
    err = float(np.abs(an - num).max())
    assert err <= tol * scale, f"{what}: max error {err:.3g} (scale {scale:.3g})\n{an}\n{num}"


def whitened_system(
    factor: PlanarFactor, states: list[np.ndarray]
) -> tuple[np.ndarray, np.ndarray]:
    lin = factor.as_gtsam().linearize(make_values(factor, states))
    a, b = lin.jacobian()
    return np.asarray(a), np.asarray(b)


# --------------------------------------------------------------------------------------------
# Jacobians
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(("chart", "seed"), [("local", 1), ("global", 3)])
def test_jacobians_vs_numerical_derivative(case: FactorCase, chart: str, seed: int) -> None:
    """GTSAM-local and the paper's global Jacobians against central differences in the chart."""
    rng = np.random.default_rng(seed)
    for n in range(N_RANDOM):
        factor, states = case.draw(rng)
        if chart == "local":
            an, num = factor.jacobians_local(*states), numeric_local(factor, states)
        else:
            an, num = factor.jacobians_global(*states), numeric_global(factor, states)
        for i, (a, b) in enumerate(zip(an, num, strict=True)):
            assert_jac_close(a, b, 1e-7, f"{case.name} {chart} config {n} slot {i}")


def test_customfactor_linearize_is_whitened_local_jacobians(case: FactorCase) -> None:
    rng = np.random.default_rng(2)
    for _ in range(20):
        factor, states = case.draw(rng)
        a, b = whitened_system(factor, states)
        sqrt_info = factor.noise.sqrt_information
        np.testing.assert_allclose(
            a, sqrt_info @ np.hstack(factor.jacobians_local(*states)), rtol=1e-12, atol=1e-12
        )
        np.testing.assert_allclose(b, -sqrt_info @ factor.residual(*states), rtol=1e-12, atol=1e-12)
        r = sqrt_info @ factor.residual(*states)
        assert factor.error(make_values(factor, states)) == pytest.approx(0.5 * r @ r, rel=1e-12)


def test_local_is_global_times_global_D_local(case: FactorCase) -> None:
    rng = np.random.default_rng(4)
    factor, states = case.draw(rng)
    for g, loc, s, kind in zip(
        factor.jacobians_global(*states),
        factor.jacobians_local(*states),
        states,
        factor.state_kinds,
        strict=True,
    ):
        want = g @ global_D_local(s[2]) if kind is StateKind.POSE else g
        np.testing.assert_allclose(loc, want, atol=1e-14)


def test_linearize_global_splits_residual_point_and_linearization_point(case: FactorCase) -> None:
    rng = np.random.default_rng(5)
    factor, star = case.draw(rng)
    hat = [s + 0.01 * rng.normal(size=s.size) for s in star]
    r, jac = factor.linearize_global(hat, star)
    np.testing.assert_allclose(r, factor.residual(*hat), atol=1e-14)
    for a, b in zip(jac, factor.jacobians_global(*star), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-14)


HEADINGS = [np.pi - 1e-9, -np.pi + 1e-9, np.pi - 1e-4, -np.pi, 0.0, 1e-12]


@pytest.mark.parametrize("heading", HEADINGS)
def test_hard_places_heading_near_pi(case: FactorCase, heading: float) -> None:
    rng = np.random.default_rng(6)
    for _ in range(5):
        factor, states = case.draw(rng)
        states = [s.copy() for s in states]
        for s, kind in zip(states, case.kinds, strict=True):
            if kind is StateKind.POSE:
                s[2] = heading
        if case.name == "OdometryFactor":  # pose_to crosses +-pi too
            states[1][2] = wrap_angle(heading + 1e-3)
        factor = case.make(rng, states)
        for delta in (1e-5, 1e-7):
            for a, num in zip(
                factor.jacobians_local(*states), numeric_local(factor, states, delta), strict=True
            ):
                assert_jac_close(a, num, 1e-6 if delta == 1e-7 else 1e-7, case.name)
        for a, num in zip(
            factor.jacobians_global(*states), numeric_global(factor, states), strict=True
        ):
            assert_jac_close(a, num, 1e-7, case.name)


@pytest.mark.parametrize("offset", [None, OFFSET], ids=["no-offset", "offset"])
@pytest.mark.parametrize("cls", [BearingFactor, BearingRangeFactor])
def test_bearing_residual_wraps_near_pi(cls: type, offset: np.ndarray | None) -> None:
    off = np.zeros(2) if offset is None else offset
    pose = np.array([1.0, 2.0, 0.3])
    # landmark straight behind the sensor, slightly to the right: predicted bearing -pi + 1e-3
    sensor = pose[:2] + rotation(pose[2]) @ off
    rel = 3.0 * np.array([np.cos(-np.pi + 1e-3), np.sin(-np.pi + 1e-3)])
    landmark = sensor + rotation(pose[2]) @ rel
    z = [np.pi - 1e-3] if cls is BearingFactor else [np.pi - 1e-3, 3.0]
    factor = cls(X1, L2, z, [0.1] * len(z), sensor_offset=offset)
    r = factor.residual(pose, landmark)
    assert r[0] == pytest.approx(2e-3, abs=1e-9)
    # Jacobians straddling the +-pi cut stay continuous
    for a, num in zip(
        factor.jacobians_local(pose, landmark), numeric_local(factor, [pose, landmark]), strict=True
    ):
        assert_jac_close(a, num, 1e-7, cls.__name__)
    # same as GTSAM's twin without offset
    if offset is None:
        twin = twin_factor(factor)
        values = make_values(factor, [pose, landmark])
        assert factor.error(values) == pytest.approx(twin.error(values), rel=1e-12)


@pytest.mark.parametrize("offset", [None, OFFSET], ids=["no-offset", "offset"])
@pytest.mark.parametrize(
    "cls", [BearingFactor, RangeFactor, BearingRangeFactor, RelativePositionFactor]
)
@pytest.mark.parametrize("dist", [1e-3, 1e-5])
def test_landmark_close_to_sensor(cls: type, offset: np.ndarray | None, dist: float) -> None:
    rng = np.random.default_rng(7)
    off = np.zeros(2) if offset is None else offset
    for _ in range(10):
        pose, landmark = measurement_states(rng, off, dist=dist)
        z = h_true(cls, pose, landmark, off)
        factor = cls(X1, L2, z, [0.1] * z.size, sensor_offset=offset)
        np.testing.assert_allclose(factor.residual(pose, landmark), 0.0, atol=1e-9)
        states = [pose, landmark]
        delta = dist * 1e-3
        for a, num in zip(
            factor.jacobians_local(*states), numeric_local(factor, states, delta), strict=True
        ):
            assert_jac_close(a, num, 1e-5, f"{cls.__name__} at {dist} m")
        for a, num in zip(
            factor.jacobians_global(*states), numeric_global(factor, states, delta), strict=True
        ):
            assert_jac_close(a, num, 1e-5, f"{cls.__name__} at {dist} m")


# --------------------------------------------------------------------------------------------
# vectorized evaluation
# --------------------------------------------------------------------------------------------


def test_vectorized_evaluate_equals_single_evaluations(case: FactorCase) -> None:
    rng = np.random.default_rng(8)
    drawn = [case.draw(rng) for _ in range(40)]
    factors = [f for f, _ in drawn]
    hat = [np.stack([s[i] for _, s in drawn]) for i in range(len(case.kinds))]
    star = [h + 0.01 * rng.normal(size=h.shape) for h in hat]
    assert len({f.signature for f in factors}) == 1
    keys = np.array([f.keys for f in factors])
    r, jac = type(factors[0]).evaluate(stack_parameters(factors), hat, star, keys)
    assert jac is not None
    for n, f in enumerate(factors):
        r1, j1 = f.linearize_global([h[n] for h in hat], [s[n] for s in star])
        np.testing.assert_allclose(r[n], r1, atol=1e-14)
        for a, b in zip(jac, j1, strict=True):
            np.testing.assert_allclose(a[n], b, atol=1e-14)
    r_only, none = type(factors[0]).evaluate(stack_parameters(factors), hat, None, keys)
    assert none is None
    np.testing.assert_allclose(r_only, r, atol=0)


def test_pose_and_point_priors_have_different_signatures() -> None:
    a = PriorFactor(X1, gtsam.Pose2(1, 2, 3), [1, 1, 1])
    b = PriorFactor(L2, np.array([1.0, 2.0]), [1, 1])
    assert a.signature != b.signature
    assert a.state_kinds == (StateKind.POSE,) and b.state_kinds == (StateKind.POINT,)


def test_prior_pose_from_array_mean() -> None:
    a = PriorFactor(X1, np.array([1.0, 2.0, 0.5]), [1, 1, 1])
    b = PriorFactor(X1, gtsam.Pose2(1.0, 2.0, 0.5), [1, 1, 1])
    assert a.state_kinds == b.state_kinds == (StateKind.POSE,)
    np.testing.assert_allclose(a.mean, b.mean)


def test_measurement_factor_dispatch() -> None:
    f = measurement_factor("bearing_range", X1, L2, [0.1, 2.0], [0.1, 0.2], OFFSET)
    assert isinstance(f, BearingRangeFactor)
    np.testing.assert_allclose(f.sensor_offset, OFFSET)


@pytest.mark.parametrize("robust", [None, "huber", "cauchy"])
def test_vectorized_whitened_system_equals_customfactor(robust: str | None) -> None:
    """The window's path (evaluate, global->local, whiten, reweight) equals GTSAM's linearize."""
    rng = np.random.default_rng(9)
    factors, states = [], []
    for _ in range(30):
        pose, landmark = measurement_states(rng, np.zeros(2))
        z = h_true(BearingRangeFactor, pose, landmark, np.zeros(2)) + 0.3 * rng.normal(size=2)
        base = gtsam.noiseModel.Diagonal.Sigmas(rng.uniform(0.05, 0.3, 2))
        factors.append(BearingRangeFactor(X1, L2, z, robust_model(robust, base)))
        states.append([pose, landmark])
    hat = [np.stack([s[i] for s in states]) for i in range(2)]
    r, jac = BearingRangeFactor.evaluate(
        stack_parameters(factors), hat, hat, np.array([f.keys for f in factors])
    )
    assert jac is not None
    h = np.concatenate(
        [np.einsum("nij,njk->nik", jac[0], global_D_local(hat[0][:, 2])), jac[1]], axis=2
    )
    sqrt_info = np.stack([f.noise.sqrt_information for f in factors])
    e = np.einsum("nij,nj->ni", sqrt_info, r)
    a = np.einsum("nij,njk->nik", sqrt_info, h)
    w = robust_sqrt_weights([f.noise.robust for f in factors], e)
    if robust is None:
        assert w is None
        w = np.ones(len(factors))
    for n, f in enumerate(factors):
        a_g, b_g = whitened_system(f, states[n])
        np.testing.assert_allclose(w[n] * a[n], a_g, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(-w[n] * e[n], b_g, rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------------------------
# GTSAM twins
# --------------------------------------------------------------------------------------------


def twin_factor(factor: PlanarFactor, noise: object | None = None) -> gtsam.NonlinearFactor:
    """The native GTSAM factor with the same measurement (on the sensor pose key)."""
    model = factor.noise.model if noise is None else noise
    z = factor.measured if hasattr(factor, "measured") else None
    if isinstance(factor, BearingRangeFactor):
        return gtsam.BearingRangeFactor2D(X1, L2, gtsam.Rot2(z[0]), z[1], model)
    if isinstance(factor, BearingFactor):
        return gtsam.BearingFactor2D(X1, L2, gtsam.Rot2(z[0]), model)
    if isinstance(factor, RangeFactor):
        return gtsam.RangeFactor2D(X1, L2, z[0], model)
    if isinstance(factor, PriorFactor) and factor.dim == 2:
        return gtsam.PriorFactorPoint2(L2, factor.mean, model)
    raise AssertionError(f"no twin for {factor}")


TWIN_CASES = [c for c in MEASUREMENT_CASES if "RelativePosition" not in c.name]


@pytest.mark.parametrize("tcase", TWIN_CASES, ids=lambda c: c.name)
def test_measurement_factors_match_gtsam_twins(tcase: FactorCase) -> None:
    """Identical A, b and error as the native factor, on the sensor pose when there is an offset.

    With an offset ``O`` the native factor sees the sensor pose ``S = T O``; a local increment
    ``v`` of ``T`` moves ``S`` by ``Ad(O^-1) v``, so ``A_ours = A_native(S) Ad(O^-1)``.
    """
    rng = np.random.default_rng(10)
    for _ in range(N_RANDOM):
        factor, states = tcase.draw(rng)
        assert isinstance(factor, BearingFactor | RangeFactor | BearingRangeFactor)
        states = [states[0], states[1] + 0.2 * rng.normal(size=2)]  # non-zero residual
        offset_pose = gtsam.Pose2(*factor.sensor_offset, 0.0)
        twin_values = gtsam.Values()
        twin_values.insert(X1, gtsam.Pose2(*states[0]).compose(offset_pose))
        twin_values.insert(L2, states[1])
        twin = twin_factor(factor)
        a_t, b_t = twin.linearize(twin_values).jacobian()
        a_t[:, :3] = a_t[:, :3] @ offset_pose.inverse().AdjointMap()
        a, b = whitened_system(factor, states)
        np.testing.assert_allclose(a, a_t, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(b, b_t, rtol=1e-9, atol=1e-9)
        assert factor.error(make_values(factor, states)) == pytest.approx(
            twin.error(twin_values), rel=1e-9, abs=1e-12
        )


def robust_model(name: str | None, base: gtsam.noiseModel.Base) -> gtsam.noiseModel.Base:
    if name is None:
        return base
    est = {
        "huber": gtsam.noiseModel.mEstimator.Huber.Create(1.0),
        "cauchy": gtsam.noiseModel.mEstimator.Cauchy.Create(0.5),
    }[name]
    return gtsam.noiseModel.Robust.Create(est, base)


@pytest.mark.parametrize("robust", ["huber", "cauchy"])
@pytest.mark.parametrize(
    "tcase", [c for c in TWIN_CASES if "offset" not in c.name] + [CASES[2]], ids=lambda c: c.name
)
def test_robust_noise_matches_gtsam_twin(tcase: FactorCase, robust: str) -> None:
    rng = np.random.default_rng(11)
    for _ in range(30):
        factor, states = tcase.draw(rng)
        states = [s + 0.5 * rng.normal(size=s.size) for s in states]  # outliers and inliers
        model = robust_model(robust, factor.noise.model)
        ours = type(factor)(*_ctor_args(factor), model)
        assert ours.noise.robust is not None
        twin = twin_factor(ours, model)
        values = make_values(ours, states)
        a, b = ours.as_gtsam().linearize(values).jacobian()
        a_t, b_t = twin.linearize(values).jacobian()
        np.testing.assert_allclose(a, a_t, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(b, b_t, rtol=1e-9, atol=1e-9)
        assert ours.error(values) == pytest.approx(twin.error(values), rel=1e-9)


def _ctor_args(factor: PlanarFactor) -> tuple:
    if isinstance(factor, PriorFactor):
        return (factor.keys[0], factor.mean)
    return (*factor.keys, factor.measured)


class TestOdometryVsBetweenFactorPose2:
    """Our odometry residual vs GTSAM's ``BetweenFactorPose2`` (what holds, measured).

    Ours: ``r = [C(phi_a)^T (p_b - p_a) - u_p, wrap(phi_b - phi_a - u_phi)]`` (frame of pose
    k-1, the paper's); GTSAM: ``Logmap(u^-1 T_a^-1 T_b)`` (frame of the measured pose ``u``):
    ``r_g = [V(dphi)^-1 C(u_phi)^T r_p, r_phi]``. Findings:

    - at a zero residual the unwhitened Jacobians satisfy ``H_g = blockdiag(C(u_phi)^T, 1) H``:
      identical when ``u_phi = 0``, a rotation of the translation rows otherwise. The issue's
      "identical A and b where the residual is zero" holds only for ``u_phi = 0``; with an
      isotropic x-y sigma the information ``A^T A`` is identical (and b = 0) for any ``u_phi``.
    - elsewhere the errors ``0.5 |R r|^2`` differ by ``O(|r|^4)`` for an isotropic x-y sigma
      (``V^-1`` is a scaled rotation with scale ``1 + dphi^2/24``), by ``O(|r|^3)`` for an
      anisotropic sigma and ``u_phi = 0``, and by ``O(|r|^2)`` (the leading order: the noise is
      read in a frame rotated by ``u_phi``) for an anisotropic sigma and ``u_phi != 0``.
    """

    @staticmethod
    def _pair(
        u: np.ndarray, sigmas: list[float]
    ) -> tuple[OdometryFactor, gtsam.BetweenFactorPose2]:
        model = gtsam.noiseModel.Diagonal.Sigmas(np.array(sigmas))
        return OdometryFactor(X0, X1, u, model), gtsam.BetweenFactorPose2(
            X0, X1, gtsam.Pose2(*u), model
        )

    @staticmethod
    def _values(a: np.ndarray, b: gtsam.Pose2) -> gtsam.Values:
        v = gtsam.Values()
        v.insert(X0, gtsam.Pose2(*a))
        v.insert(X1, b)
        return v

    @pytest.mark.parametrize("u_phi", [0.0, 0.7, -2.5, np.pi - 1e-6])
    def test_zero_residual_jacobians(self, u_phi: float) -> None:
        rng = np.random.default_rng(12)
        for _ in range(N_RANDOM):
            u = np.array([*rng.uniform(-1, 1, 2), u_phi])
            a = random_pose(rng)
            sig = list(rng.uniform(0.05, 0.3, 3))
            ours, theirs = self._pair(u, sig)
            values = self._values(a, gtsam.Pose2(*a).compose(gtsam.Pose2(*u)))
            a_o, b_o = ours.as_gtsam().linearize(values).jacobian()
            a_g, b_g = theirs.linearize(values).jacobian()
            np.testing.assert_allclose(b_o, 0.0, atol=1e-12)
            np.testing.assert_allclose(b_g, 0.0, atol=1e-12)
            sqrt_info = np.diag(1.0 / np.array(sig))
            rot = global_D_local(u_phi).T
            h_o = np.linalg.solve(sqrt_info, a_o)
            h_g = np.linalg.solve(sqrt_info, a_g)
            np.testing.assert_allclose(h_g, rot @ h_o, atol=1e-9)
            if u_phi == 0.0:
                np.testing.assert_allclose(a_g, a_o, atol=1e-9)
            else:
                assert np.abs(a_g - a_o).max() > 1e-3
            # isotropic x-y: identical information
            ours_i, theirs_i = self._pair(u, [sig[0], sig[0], sig[2]])
            a_oi = ours_i.as_gtsam().linearize(values).jacobian()[0]
            a_gi = theirs_i.linearize(values).jacobian()[0]
            np.testing.assert_allclose(a_gi, rot @ a_oi, atol=1e-9)
            np.testing.assert_allclose(a_gi.T @ a_gi, a_oi.T @ a_oi, rtol=1e-9, atol=1e-8)

    @pytest.mark.parametrize(
        ("u_phi", "sigmas", "order"),
        [
            (0.0, [0.1, 0.1, 0.05], 4),
            (0.7, [0.1, 0.1, 0.05], 4),
            (0.0, [0.1, 0.3, 0.05], 3),
            (0.7, [0.1, 0.3, 0.05], 2),
        ],
    )
    def test_error_agreement_order(self, u_phi: float, sigmas: list[float], order: int) -> None:
        rng = np.random.default_rng(13)
        for _ in range(10):
            u = np.array([*rng.uniform(-1, 1, 2), u_phi])
            a = random_pose(rng)
            ours, theirs = self._pair(u, sigmas)
            b0 = gtsam.Pose2(*a).compose(gtsam.Pose2(*u))
            d = rng.normal(size=3)
            diffs = []
            for s in (4e-2, 2e-2, 1e-2):
                values = self._values(a, b0.retract(s * d))
                diffs.append(abs(ours.error(values) - theirs.error(values)))
            slopes = np.log2(np.array(diffs[:-1]) / np.array(diffs[1:]))
            np.testing.assert_allclose(slopes, order, atol=0.15)


# --------------------------------------------------------------------------------------------
# odometry constructors
# --------------------------------------------------------------------------------------------


def integrate_unicycle(v: float, omega: float, dt: float, steps: int = 20000) -> np.ndarray:
    h = dt / steps
    th = omega * h * (np.arange(steps) + 0.5)
    return np.array([np.sum(v * np.cos(th)) * h, np.sum(v * np.sin(th)) * h, omega * dt])


def test_unicycle_increment_continuous_at_series_switch() -> None:
    dt = 0.5
    for th in (1e-2, -1e-2):
        lo = unicycle_increment(1.3, th * (1 - 1e-12) / dt, dt)
        hi = unicycle_increment(1.3, th * (1 + 1e-12) / dt, dt)
        for a, b in zip(lo, hi, strict=True):
            np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-18)


@pytest.mark.parametrize(
    "omega", [0.0, 1e-9, 2e-6, -2e-6, 2e-2 * (1 - 1e-9), 2e-2 * (1 + 1e-9), 0.3, -2.0]
)
def test_unicycle_increment_and_jacobian(omega: float) -> None:
    v, dt = 1.3, 0.5
    u, u_D = unicycle_increment(v, omega, dt)
    np.testing.assert_allclose(u, integrate_unicycle(v, omega, dt), atol=1e-9)
    eps = 1e-6
    num = np.stack(
        [
            (unicycle_increment(v + eps, omega, dt)[0] - unicycle_increment(v - eps, omega, dt)[0])
            / (2 * eps),
            (unicycle_increment(v, omega + eps, dt)[0] - unicycle_increment(v, omega - eps, dt)[0])
            / (2 * eps),
        ],
        axis=1,
    )
    np.testing.assert_allclose(u_D, num, atol=1e-8)


def _unicycle_batch(v: np.ndarray, w: np.ndarray, dt: float) -> np.ndarray:
    th = w * dt
    return np.stack([v * np.sin(th) / w, v * (1 - np.cos(th)) / w, th], axis=1)


def test_from_unicycle_covariance_matches_monte_carlo() -> None:
    rng = np.random.default_rng(14)
    v, omega, dt, var_v, var_w, lat = 1.0, 0.8, 0.5, 0.01, 0.02, 1e-3
    f = OdometryFactor.from_unicycle(X0, X1, v, omega, dt, var_v, var_w, lateral_sigma=lat)
    np.testing.assert_allclose(f.u_measured, unicycle_increment(v, omega, dt)[0])
    n = 400_000
    samples = _unicycle_batch(
        v + np.sqrt(var_v) * rng.normal(size=n), omega + np.sqrt(var_w) * rng.normal(size=n), dt
    )
    mc = np.cov(samples.T)
    mc[1, 1] += lat**2
    np.testing.assert_allclose(f.noise.covariance, mc, rtol=0.03, atol=2e-6)


def test_from_wheel_speeds_covariance_matches_monte_carlo() -> None:
    rng = np.random.default_rng(15)
    vr, vl, axle, dt, sigma, lat = 1.1, 0.9, 0.5, 0.4, 0.05, 2e-3
    f = OdometryFactor.from_wheel_speeds(X0, X1, vr, vl, axle, dt, sigma, lateral_sigma=lat)
    np.testing.assert_allclose(
        f.u_measured, unicycle_increment((vr + vl) / 2, (vr - vl) / axle, dt)[0]
    )
    n = 400_000
    r = vr + sigma * rng.normal(size=n)
    left = vl + sigma * rng.normal(size=n)
    mc = np.cov(_unicycle_batch((r + left) / 2, (r - left) / axle, dt).T)
    mc[1, 1] += lat**2
    np.testing.assert_allclose(f.noise.covariance, mc, rtol=0.03, atol=2e-6)


@pytest.mark.parametrize("omega", [0.0, 0.8])
def test_singular_odometry_noise_raises(omega: float) -> None:
    with pytest.raises(SingularNoiseError, match="x0"):
        OdometryFactor.from_unicycle(X0, X1, 1.0, omega, 0.5, 0.01, 0.02, lateral_sigma=0.0)
    with pytest.raises(SingularNoiseError, match="x1"):
        OdometryFactor.from_wheel_speeds(
            X0, X1, 1.0, 1.0 - omega * 0.5, 0.5, 0.5, 0.05, lateral_sigma=0.0
        )


# --------------------------------------------------------------------------------------------
# bad input
# --------------------------------------------------------------------------------------------


def test_swf_error_is_value_error() -> None:
    assert issubclass(SwfError, ValueError)
    for exc in (
        NonFiniteError,
        NoiseModelError,
        SingularNoiseError,
        DegenerateGeometryError,
        ValueTypeError,
        UnknownKeyError,
    ):
        assert issubclass(exc, SwfError)


MEASUREMENT_CLASSES = [BearingFactor, RangeFactor, BearingRangeFactor, RelativePositionFactor]


def _good_z(cls: type) -> list[float]:
    return {
        BearingFactor: [0.1],
        RangeFactor: [2.0],
        BearingRangeFactor: [0.1, 2.0],
        RelativePositionFactor: [1.0, 2.0],
    }[cls]


@pytest.mark.parametrize("cls", MEASUREMENT_CLASSES)
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_measurement(cls: type, bad: float) -> None:
    z = _good_z(cls)
    z[-1] = bad
    with pytest.raises(NonFiniteError, match=r"x1.*l2.*(nan|inf)"):
        cls(X1, L2, z, [0.1] * len(z))


@pytest.mark.parametrize("cls", MEASUREMENT_CLASSES)
def test_non_finite_sensor_offset(cls: type) -> None:
    z = _good_z(cls)
    with pytest.raises(NonFiniteError, match=r"x1.*l2.*nan"):
        cls(X1, L2, z, [0.1] * len(z), sensor_offset=[0.1, np.nan])


def test_non_finite_odometry_and_prior() -> None:
    with pytest.raises(NonFiniteError, match=r"x0.*x1.*nan"):
        OdometryFactor(X0, X1, [1.0, np.nan, 0.0], [0.1] * 3)
    with pytest.raises(NonFiniteError, match=r"x1.*nan"):
        PriorFactor(X1, np.array([1.0, np.nan, 0.0]), [0.1] * 3)
    with pytest.raises(NonFiniteError, match=r"l2.*inf"):
        PriorFactor(L2, np.array([1.0, np.inf]), [0.1] * 2)


@pytest.mark.parametrize("sigma", [0.0, -0.1, np.nan, np.inf])
def test_bad_sigma(sigma: float) -> None:
    with pytest.raises(NoiseModelError, match=r"x1.*l2.*(0\.0|-0\.1|nan|inf)"):
        BearingRangeFactor(X1, L2, [0.1, 2.0], [0.1, sigma])
    with pytest.raises(NoiseModelError, match=r"x0.*x1"):
        OdometryFactor(X0, X1, [1.0, 0.0, 0.0], [0.1, sigma, 0.1])


@pytest.mark.parametrize("shape", [(2, 2), (3, 3, 1), (4,), (1, 3)])
def test_wrong_covariance_shape(shape: tuple[int, ...]) -> None:
    with pytest.raises(NoiseModelError, match=r"x0.*x1"):
        OdometryFactor(X0, X1, [1.0, 0.0, 0.0], np.ones(shape) * 0.01)


def test_wrong_noise_model_dimension() -> None:
    with pytest.raises(NoiseModelError, match=r"dimension 3.*expected 2"):
        BearingRangeFactor(X1, L2, [0.1, 2.0], gtsam.noiseModel.Isotropic.Sigma(3, 0.1))


@pytest.mark.parametrize("cls", [RangeFactor, BearingRangeFactor])
@pytest.mark.parametrize("rng_value", [0.0, -1.5])
def test_non_positive_range(cls: type, rng_value: float) -> None:
    z = [rng_value] if cls is RangeFactor else [0.1, rng_value]
    with pytest.raises(DegenerateGeometryError, match=rf"x1.*l2.*{rng_value}"):
        cls(X1, L2, z, [0.1] * len(z))


@pytest.mark.parametrize("offset", [None, OFFSET], ids=["no-offset", "offset"])
@pytest.mark.parametrize("cls", [BearingFactor, RangeFactor, BearingRangeFactor])
def test_landmark_at_sensor_raises(cls: type, offset: np.ndarray | None) -> None:
    off = np.zeros(2) if offset is None else offset
    pose = np.array([1.0, 2.0, 0.4])
    landmark = pose[:2] + rotation(pose[2]) @ off
    z = _good_z(cls)
    factor = cls(X1, L2, z, [0.1] * len(z), sensor_offset=offset)
    with pytest.raises(DegenerateGeometryError, match=r"x1.*l2.*distance [-0-9.e]+ m"):
        factor.residual(pose, landmark)
    with pytest.raises(DegenerateGeometryError, match=r"x1.*l2"):
        factor.as_gtsam().linearize(make_values(factor, [pose, landmark]))
    # only the linearization point coincides
    with pytest.raises(DegenerateGeometryError, match=r"x1.*l2"):
        factor.linearize_global([pose, landmark + 1.0], [pose, landmark])


def test_relative_position_defined_at_sensor() -> None:
    f = RelativePositionFactor(X1, L2, [0.0, 0.0], [0.1, 0.1])
    pose = np.array([1.0, 2.0, 0.4])
    np.testing.assert_allclose(f.residual(pose, pose[:2]), 0.0, atol=1e-15)


def test_wrong_value_types_in_values() -> None:
    f = BearingFactor(X1, L2, 0.1, [0.1])
    values = gtsam.Values()
    values.insert(X1, np.array([1.0, 2.0]))  # a Point2 where a Pose2 is expected
    values.insert(L2, np.array([3.0, 2.0]))
    with pytest.raises(ValueTypeError, match="x1"):
        f.states_from_values(values)
    with pytest.raises(UnknownKeyError, match="l2"):
        f.states_from_values(gtsam.Values())
