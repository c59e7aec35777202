"""Nullspace of the window Hessian (design page sections 4-5): std 2, PL 3, OC 3, batch 3.

Run with ``-s`` to see the smallest eigenvalues of the diagonally scaled Hessians.
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from _streams import Driver, make_smoother, small_stream

from swf_gtsam.errors import ConfigurationError
from swf_gtsam.factors import MeasurementFactor, OdometryFactor
from swf_gtsam.window import SlidingWindowSmoother
from swf_gtsam.window.policies import Linearization

#: True zeros of the scaled Hessian sit at <= 1e-14 of the largest eigenvalue; the spurious
#: eigenvalue of std at 5e-13..1e-7 (design page section 4). A relative threshold in the gap.
ZERO = 1e-13


def nullity(spectrum: np.ndarray) -> int:
    return int(np.sum(spectrum < ZERO * spectrum[-1]))


def gap(spectrum: np.ndarray, n: int) -> float:
    """Ratio of the first non-zero to the largest zero eigenvalue (spectral gap)."""
    s = np.abs(spectrum)
    return float(s[n] / max(s[n - 1], 1e-300))


@pytest.fixture(scope="module")
def lockstep() -> dict[str, list[tuple[int, np.ndarray, int]]]:
    """std / pl / oc / batch on the same simulated stream; spectra at every 5th step."""
    stream = small_stream(100, seed=11)
    drivers = {
        p: Driver(stream, make_smoother(p, anchor_free_prior=True)) for p in ("std", "pl", "oc")
    }
    drivers["batch"] = Driver(
        stream, SlidingWindowSmoother(max_poses=10**6, linearization="std", anchor_free_prior=True)
    )
    out: dict[str, list[tuple[int, np.ndarray, int]]] = {p: [] for p in drivers}
    n_marg = 0
    for step in stream.steps:
        if step.index == 46:  # the dense batch grows: check it over the first 45 steps
            del drivers["batch"]
        marg = {p: d.step(step).marginalized_keys for p, d in drivers.items()}
        assert marg["std"] == marg["pl"] == marg["oc"], step.index
        assert marg.get("batch", ()) == ()
        n_marg += bool(marg["oc"])
        if step.index >= 25 and step.index % 5 == 0:
            for p, d in drivers.items():
                eig = d.smoother.scaled_spectrum(anchor=False)
                out[p].append((step.index, eig / eig[-1], len(eig)))
    assert n_marg >= 60
    return out


@pytest.mark.parametrize("policy,expected", [("std", 2), ("pl", 3), ("oc", 3), ("batch", 3)])
def test_nullspace_dimension(lockstep: dict, policy: str, expected: int) -> None:
    exceptions = []
    print(
        f"\n{policy}: smallest 4 scaled eigenvalues (relative to the largest), "
        f"expected nullity {expected}"
    )
    for step, eig, n in lockstep[policy]:
        k = nullity(eig)
        print(
            f"  step {step:3d} (dim {n}): {np.array2string(eig[:4], precision=2)} nullity {k}, "
            f"gap {gap(eig, expected):.1e}"
        )
        if k != expected:
            exceptions.append((step, eig[:4]))
    # every checked step; a std exception would be printed above (spurious eigenvalue below 1e-13)
    assert exceptions == [], f"{policy}: nullity differs at {exceptions}"
    assert min(gap(eig, expected) for _, eig, _ in lockstep[policy]) > 1e3


def test_nullspace_dimension_api_matches(lockstep: dict) -> None:
    stream = small_stream(30, seed=2)
    d = Driver(stream, make_smoother("oc", anchor_free_prior=True))
    d.run()
    assert d.smoother.nullspace_dimension(ZERO) == 3
    H, keys = d.smoother.window_hessian(anchor=False)
    assert H.shape[0] == sum(3 if chr(gtsam.Symbol(k).chr()) == "x" else 2 for k in keys)
    np.testing.assert_allclose(H, H.T, atol=1e-9 * np.abs(H).max())
    # with the anchor the window is fully determined
    assert d.smoother.nullspace_dimension(ZERO, anchor=True) == 0


def _with_policy(smoother: SlidingWindowSmoother, policy: str) -> SlidingWindowSmoother:
    config = smoother.config.replace(linearization=Linearization(policy))
    return SlidingWindowSmoother.from_state(config, smoother.state.copy())


def _jacobian_differences(smoother: SlidingWindowSmoother) -> dict[str, float]:
    """Max relative difference of OC's and PL's global Jacobians on the same window."""
    oc, pl = _with_policy(smoother, "oc"), _with_policy(smoother, "pl")
    p_oc, p_pl = oc.jacobian_points(), pl.jacobian_points()
    held = set(smoother.held_out_keys())
    diffs = {"measurement": 0.0, "odometry": 0.0}
    for f in smoother.state.factors.values():
        if any(k in held for k in f.keys) or len(f.keys) != 2:
            continue
        j_oc = f.linearize_global([p_oc[k] for k in f.keys], [p_oc[k] for k in f.keys])[1]
        j_pl = f.linearize_global([p_pl[k] for k in f.keys], [p_pl[k] for k in f.keys])[1]
        num = max(np.abs(a - b).max() for a, b in zip(j_oc, j_pl, strict=True))
        den = max(np.abs(a).max() for a in j_oc)
        kind = "measurement" if isinstance(f, MeasurementFactor) else "odometry"
        assert isinstance(f, MeasurementFactor | OdometryFactor)
        diffs[kind] = max(diffs[kind], num / den)
    return diffs


@pytest.mark.parametrize("offset", [(0.0, 0.0), (0.25, 0.05)])
def test_oc_vs_pl_jacobians(offset: tuple[float, float]) -> None:
    """OC's and PL's Jacobians on the same window (design page section 5).

    Without a sensor offset the measurement Jacobians depend only on the relative position,
    which the OC constraints fix: equal. The odometry Jacobian's ``C(phi*_(k-1))^T`` takes the
    current heading (OC) or the frozen prior heading (PL): they differ by that rotation. With a
    sensor offset the measurement Jacobians depend on the heading too. Nullspace 3 for both."""
    stream = small_stream(70, seed=5, sensor_offset=offset)
    d = Driver(stream, make_smoother("oc", anchor_free_prior=True))
    worst = {"measurement": 0.0, "odometry": 0.0}
    for step in stream.steps:
        d.step(step)
        if step.index >= 25 and step.index % 9 == 0:
            diffs = _jacobian_differences(d.smoother)
            worst = {k: max(worst[k], v) for k, v in diffs.items()}
            for policy in ("oc", "pl"):
                eig = _with_policy(d.smoother, policy).scaled_spectrum(anchor=False)
                assert nullity(eig / eig[-1]) == 3, (policy, step.index, eig[:4] / eig[-1])
    print(f"\nsensor offset {offset}: max relative |J_oc - J_pl| / |J_oc|: {worst}")
    if offset == (0.0, 0.0):
        assert worst["measurement"] < 1e-9
    else:
        assert worst["measurement"] > 1e-9
    assert worst["odometry"] > 1e-9  # the frozen headings
    assert worst["odometry"] < 0.5


@pytest.mark.parametrize("policy", ["std", "oc"])
def test_anchor_free_prior_is_optional_and_changes_nothing(policy: str, tmp_path) -> None:
    """Off (the default) only the anchored chain is kept; estimates and priors are bitwise equal."""
    stream = small_stream(45, seed=3)
    on = Driver(stream, make_smoother(policy, anchor_free_prior=True))
    off = Driver(stream, make_smoother(policy))
    on.run()
    off.run()
    a, b = on.smoother.state, off.smoother.state
    assert a.prior_free is not None and b.prior_free is None
    assert a.prior is not None and b.prior is not None
    np.testing.assert_array_equal(a.prior.information, b.prior.information)
    np.testing.assert_array_equal(a.prior.gradient, b.prior.gradient)
    assert a.estimate.keys() == b.estimate.keys()
    for k in a.estimate:
        np.testing.assert_array_equal(a.estimate[k], b.estimate[k])
    with pytest.raises(ConfigurationError, match="anchor_free_prior=True"):
        off.smoother.nullspace_dimension()
    assert off.smoother.nullspace_dimension(anchor=True) == 0
    # the setting survives a checkpoint
    loaded = SlidingWindowSmoother.load(off.smoother.save(tmp_path / "off.npz"))
    assert loaded.anchor_free_prior is False
    with pytest.raises(ConfigurationError, match="anchor_free_prior"):
        make_smoother(policy, anchor_free_prior="yes")
