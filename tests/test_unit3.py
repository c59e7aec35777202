"""``Unit3`` values (directions, tangent dimension 2) in the window, ``std`` only.

The chart and its derivative (:mod:`swf_gtsam.value_types`) are checked by central differences
through GTSAM's own ``retract`` / ``localCoordinates``, at random points, at distances from the
expansion point down to GTSAM's first-order branch and near the points where GTSAM's tangent
basis jumps; a chain of directions runs through marginalization against
``gtsam.BatchFixedLagSmoother``; the policies whose Jacobian points are not the estimate refuse a
``Unit3`` by key and leave the smoother unchanged.
"""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np
import pytest

from swf_gtsam import value_types
from swf_gtsam.errors import ConfigurationError
from swf_gtsam.factors.base import StateKind
from swf_gtsam.window import SlidingWindowSmoother

U = StateKind.UNIT3
D = gtsam.symbol_shorthand.D
H = 1e-6  # central-difference step


def _central(f: Any, dim: int) -> np.ndarray:
    return np.column_stack([(f(H * e) - f(-H * e)) / (2 * H) for e in np.eye(dim)])


def _direction(rng: np.random.Generator) -> np.ndarray:
    p = rng.normal(size=3)
    return p / np.linalg.norm(p)


def _at_angle(x_e: np.ndarray, angle: float, rng: np.random.Generator) -> np.ndarray:
    """A direction at ``angle`` (rad) from ``x_e``, by GTSAM's retraction."""
    v = rng.normal(size=2)
    return value_types.retract(U, x_e, angle * v / np.linalg.norm(v))


def test_unit3_values_are_read_and_written_as_gtsam_holds_them() -> None:
    u = gtsam.Unit3(np.array([0.0, 0.1, 1.0]))
    kind, x = value_types.from_gtsam_value(u, D(0))
    assert kind is U and kind.dim == 2 and kind.width == 3
    np.testing.assert_array_equal(x, u.point3())
    values = gtsam.Values()
    values.insert(D(0), u)
    assert value_types.read_value(values, D(0))[0] is U
    assert value_types.to_gtsam(U, x).equals(u, 0.0)
    v = np.array([0.3, -0.2])
    np.testing.assert_array_equal(value_types.retract(U, x, v), u.retract(v).point3())
    np.testing.assert_array_equal(value_types.global_D_local(U, x), np.eye(2))


@pytest.mark.parametrize("scale", [1e-7, 0.3, 2.5])
def test_unit3_local_increment_is_its_global_error(scale: float) -> None:
    """``T = I``: the chart difference from ``x`` itself moves as the local increment."""
    rng = np.random.default_rng(3)
    for _ in range(4):
        x = _at_angle(_direction(rng), scale, rng)
        numeric = _central(
            lambda v, x=x: value_types.chart_difference(U, value_types.retract(U, x, v), x), 2
        )
        np.testing.assert_allclose(numeric, value_types.global_D_local(U, x), atol=1e-8)


@pytest.mark.parametrize("angle", [1e-9, 1e-4, 0.4, 1.5, 3.0])
def test_unit3_chart_difference_D_global_is_its_derivative(angle: float) -> None:
    """The analytic derivative against central differences of GTSAM's ``localCoordinates``
    along GTSAM's retraction at ``x`` (1e-9: GTSAM's first-order branch at ``x``)."""
    rng = np.random.default_rng(5)
    for _ in range(4):
        x_e = _direction(rng)
        x = _at_angle(x_e, angle, rng)
        D_analytic = value_types.chart_difference_D_global(U, x, x_e)
        numeric = _central(
            lambda v, x=x, x_e=x_e: value_types.chart_difference(
                U, value_types.retract(U, x, v), x_e
            ),
            2,
        )
        np.testing.assert_allclose(D_analytic, numeric, atol=1e-7)
        if angle > 1.0:
            assert np.abs(D_analytic @ D_analytic.T - np.eye(2)).max() > 0.05  # not a rotation


def test_unit3_chart_derivative_where_gtsams_basis_jumps() -> None:
    """GTSAM's basis ``B(p)`` depends on which component of ``p`` is smallest: on either side
    of ``|p_x| = |p_y|`` (the smallest two) the bases differ, the derivative follows each."""
    rng = np.random.default_rng(9)
    x_e = np.array([0.1, 0.12, 1.0]) / np.linalg.norm([0.1, 0.12, 1.0])
    for side in (-1e-9, 1e-9):
        x = np.array([0.2, 0.2 + side, 1.0])
        x /= np.linalg.norm(x)
        D_analytic = value_types.chart_difference_D_global(U, x, x_e)
        numeric = _central(
            lambda v, x=x: value_types.chart_difference(U, value_types.retract(U, x, v), x_e), 2
        )
        np.testing.assert_allclose(D_analytic, numeric, atol=1e-7)
    b_minus = gtsam.Unit3(np.array([0.2, 0.2 - 1e-9, 1.0])).basis()
    b_plus = gtsam.Unit3(np.array([0.2, 0.2 + 1e-9, 1.0])).basis()
    assert np.abs(b_minus - b_plus).max() > 0.1  # the jump is real
    del rng


def test_unit3_chart_difference_at_the_antipode_is_refused() -> None:
    x_e = np.array([0.0, 0.0, 1.0])
    with pytest.raises(FloatingPointError, match="antipode"):
        value_types.chart_difference_D_global(U, -x_e, x_e)


def _params() -> gtsam.LevenbergMarquardtParams:
    """LM to its end: no error tolerance, so the solve stops where its step vanishes."""
    params = gtsam.LevenbergMarquardtParams()
    params.setRelativeErrorTol(0.0)
    params.setAbsoluteErrorTol(0.0)
    params.setMaxIterations(100)
    return params


def _same_direction(a: int, b: int, sigma: float) -> gtsam.CustomFactor:
    """``r = Unit3(a).localCoordinates(Unit3(b))``: b is a (Jacobians by central differences,
    a test factor, not code under test)."""

    def error(this: gtsam.CustomFactor, values: gtsam.Values, jacobians: Any) -> np.ndarray:
        ua, ub = values.atUnit3(this.keys()[0]), values.atUnit3(this.keys()[1])
        r = np.asarray(ua.localCoordinates(ub), dtype=float)
        if jacobians is not None:
            jacobians[0] = _central(lambda v: np.asarray(ua.retract(v).localCoordinates(ub)), 2)
            jacobians[1] = _central(lambda v: np.asarray(ua.localCoordinates(ub.retract(v))), 2)
        return r

    return gtsam.CustomFactor(gtsam.noiseModel.Isotropic.Sigma(2, sigma), [a, b], error)


def _window_gradient(sm: SlidingWindowSmoother, factors: list[Any], at: gtsam.Values) -> np.ndarray:
    """Central differences of the window's cost at ``at`` along GTSAM's retraction of every
    active direction: the active factors' errors plus the marginal prior's quadratic in its
    chart difference from the expansion point (``c + b^T d + 0.5 d^T A d``)."""
    keys = sm.active_keys()
    prior = sm.marginal_prior()

    def cost(values: gtsam.Values) -> float:
        total = sum(f.error(values) for f in factors if all(values.exists(k) for k in f.keys()))
        if prior is not None and prior.keys:
            stored = {k: values.atUnit3(k).point3() for k in prior.keys}
            total += prior.linearize(stored, local=False)[2]
        return float(total)

    grad = []
    for key in keys:
        for e in np.eye(2):
            moved = []
            for sign in (1.0, -1.0):
                values = gtsam.Values(at)
                values.update(key, at.atUnit3(key).retract(sign * 1e-5 * e))
                moved.append(cost(values))
            grad.append((moved[0] - moved[1]) / 2e-5)
    return np.array(grad)


def test_unit3_chain_through_marginalization_is_the_window_minimum() -> None:
    """Directions measured one by one (``PriorFactorUnit3``) and tied to the last one, lag 2.5
    over 10 steps, std. After every update ours is a stationary point of the window's cost
    (active factors + the marginal prior in its chart at the expansion point), by central
    differences; ``gtsam.BatchFixedLagSmoother`` agrees to 1e-8 before anything is
    marginalized and to 1e-4 after: its ``LinearContainerFactor`` takes the chart's
    derivative as the identity (ours: :func:`chart_difference_D_global`), so it stops where
    the gradient of that cost is not zero, by the second-order term."""
    rng = np.random.default_rng(2)
    ours = SlidingWindowSmoother(2.5, _params(), linearization="std")
    theirs = gtsam.BatchFixedLagSmoother(2.5, _params())
    truth = gtsam.Unit3(np.array([0.3, -0.2, 1.0]))
    factors: list[Any] = []
    for i in range(10):
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        truth = truth.retract(rng.normal(size=2) * 0.05)
        measured = truth.retract(rng.normal(size=2) * 0.05)
        new = [gtsam.PriorFactorUnit3(D(i), measured, gtsam.noiseModel.Isotropic.Sigma(2, 0.1))]
        if i > 0:
            new.append(_same_direction(D(i - 1), D(i), 0.08))
        for f in new:
            graph.add(f)
        factors.extend(new)
        values.insert(D(i), measured.retract(rng.normal(size=2) * 0.1))
        stamps = gtsam.FixedLagSmootherKeyTimestampMap()
        stamps.insert((D(i), float(i)))
        ours.update(graph, values, {D(i): float(i)})
        theirs.update(graph, values, stamps)
        a, b = ours.calculateEstimate(), theirs.calculateEstimate()
        assert sorted(a.keys()) == sorted(b.keys())
        assert np.abs(_window_gradient(ours, factors, a)).max() < 1e-6, i
        marginalized = ours.marginal_prior() is not None
        assert b.localCoordinates(a).norm() < (1e-4 if marginalized else 1e-8), i
    assert np.abs(_window_gradient(ours, factors, b)).max() > 1e-4  # GTSAM's is not the minimum
    assert not a.exists(D(0)) and ours.marginal_prior() is not None
    assert isinstance(a.atUnit3(D(9)), gtsam.Unit3)
    cov = ours.marginalCovariance(D(9))
    assert cov.shape == (2, 2) and np.all(np.linalg.eigvalsh(cov) > 0)


@pytest.mark.parametrize("linearization", ["pl", "oc", "inv"])
def test_unit3_needs_std_and_nothing_changes(linearization: str) -> None:
    sm = SlidingWindowSmoother(2.5, linearization=linearization)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    u = gtsam.Unit3(np.array([0.0, 0.0, 1.0]))
    graph.add(gtsam.PriorFactorUnit3(D(0), u, gtsam.noiseModel.Isotropic.Sigma(2, 0.1)))
    values.insert(D(0), u)
    expected = "linearization 'std'" if linearization != "inv" else "Pose2 / Point2"
    with pytest.raises(ConfigurationError, match=rf"d0: .*{expected}"):
        sm.update(graph, values, {D(0): 0.0})
    assert sm.active_keys() == [] and sm.factor_indices() == []
