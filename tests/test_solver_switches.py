"""The per-step solver switches of ``SmootherConfig`` (issue 22).

``stop_on_predicted_decrease``, ``stop_on_model_agreement``, ``skip_solve_for_odometry``: the
quadratic model's predicted decrease, the switches off being the default path bit for bit,
the skipped odometry solve against the full solve, validation and checkpoints.
"""

from __future__ import annotations

import copy
import dataclasses
import hashlib
from pathlib import Path
from typing import Any

import gtsam
import numpy as np
import pytest
from _streams import Driver, hash_window_step, is_landmark, make_smoother, small_stream

from swf_gtsam.errors import ConfigurationError
from swf_gtsam.experiments.runner import WindowConfig
from swf_gtsam.factors import OdometryFactor, PriorFactor
from swf_gtsam.stream import Stream
from swf_gtsam.window import SlidingWindowSmoother, solver
from swf_gtsam.window.config import SOLVER_SWITCHES, SmootherConfig
from swf_gtsam.window.odometry_shortcut import composed_pose
from swf_gtsam.window.policies import policy_for

POLICIES = ("std", "pl", "oc", "inv")


def sparse_stream(n_steps: int = 90, seed: int = 3) -> Stream:
    """The paper's simulation with the observations of two steps in three removed.

    The removed steps bring one odometry factor and their new pose only.
    """
    stream = small_stream(n_steps, seed=seed)
    steps = tuple(
        s if s.index % 3 == 0 else dataclasses.replace(s, observations=()) for s in stream.steps
    )
    return dataclasses.replace(stream, steps=steps)


def digest(policy: str, stream: Stream, **switches: Any) -> str:
    """A bitwise fingerprint of the run: every estimate, prior and error after every step."""
    sm = make_smoother(policy, **switches)
    h = hashlib.sha256()
    Driver(stream, sm).run(callback=lambda _k, result: hash_window_step(h, sm, result))
    return h.hexdigest()


# --------------------------------------------------------------------------- predicted decrease


def test_predicted_decrease_is_the_quadratic_model_exactly() -> None:
    """For ``e(x) = 1/2 |A x - b|^2`` the model is the cost: any step's decrease is predicted."""
    rng = np.random.default_rng(7)
    A = rng.normal(size=(9, 5))
    b = rng.normal(size=9)

    def e(x: np.ndarray) -> float:
        return 0.5 * float(np.sum((A @ x - b) ** 2))

    x0 = rng.normal(size=5)
    g, H = A.T @ (A @ x0 - b), A.T @ A
    for lam in (0.0, 1e-3, 1.0, 100.0):
        dx = np.linalg.solve(H + lam * np.eye(5), -g)
        actual = e(x0) - e(x0 + dx)
        assert solver.predicted_decrease(H, g, dx) == pytest.approx(actual, rel=1e-12)
        assert solver.predicted_decrease(H, g, dx) > 0.0
    dx = rng.normal(size=5)  # not a descent step: the model is still exact
    assert solver.predicted_decrease(H, g, dx) == pytest.approx(e(x0) - e(x0 + dx), rel=1e-12)


def _linear_window(policy: str) -> SlidingWindowSmoother:
    """Three points, a point prior and point differences: a linear-Gaussian window."""
    sm = SlidingWindowSmoother(max_poses=5, linearization=policy)
    noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.5, 0.3]))
    factors = [
        PriorFactor(1, np.array([0.0, 0.0]), np.array([1.0, 0.8])),
        gtsam.BetweenFactorPoint2(1, 2, np.array([1.0, 0.2]), noise),
        gtsam.BetweenFactorPoint2(2, 3, np.array([0.5, -0.7]), noise),
        gtsam.BetweenFactorPoint2(1, 3, np.array([1.4, -0.4]), noise),
        gtsam.PriorFactorPoint2(3, np.array([1.7, -0.2]), gtsam.noiseModel.Isotropic.Sigma(2, 0.7)),
    ]
    values = gtsam.Values()
    for key, p in ((1, [0.3, 0.1]), (2, [0.9, 0.0]), (3, [1.2, -0.9])):
        values.insert(key, np.array(p))
    sm.update(factors, values)
    return sm


@pytest.mark.parametrize("policy", POLICIES)
def test_predicted_decrease_on_a_linear_gaussian_window(policy: str) -> None:
    """The window's own ``H``, ``g`` and error: the predicted decrease of an LM step away from
    the solution is the decrease of the window's error, to rounding."""
    sm = _linear_window(policy)
    st, pol = sm.state, policy_for(policy)
    layout = st.solve_layout()
    groups = solver.solve_groups(st, layout, st.solve_factors(), None, None, ())
    labels = pol.components(len(layout.keys), [grp.node for grp in groups])
    rng = np.random.default_rng(3)
    x = layout.stack(st.estimate).copy()
    x[:, :2] += rng.normal(scale=0.4, size=(x.shape[0], 2))
    H, g, error, _ = solver.window_system(pol, st, layout, groups, labels, x)
    assert error == pytest.approx(solver.window_error(st, layout, groups, x), rel=1e-14)
    for lam in (0.0, 1e-2, 10.0):
        dx = solver.solve_step(layout, solver.damped(H, lam), g)
        x_new = solver.retract(layout, x, dx)
        actual = error - solver.window_error(st, layout, groups, x_new)
        assert actual > 1e-3
        assert solver.predicted_decrease(H, g, dx) == pytest.approx(actual, rel=1e-10)


# --------------------------------------------------------------------------- switches off


@pytest.mark.parametrize("policy", POLICIES)
def test_switches_off_are_the_default_path_bitwise(policy: str) -> None:
    """Switched off explicitly (also as numpy booleans, also through the runner's config) a
    run is bitwise the default one; each switch on changes it (the fingerprint sees it)."""
    stream = sparse_stream(60)
    base = digest(policy, stream)
    off = {name: np.False_ for name in SOLVER_SWITCHES}
    assert digest(policy, stream, **off) == base
    assert digest(policy, stream, **{name: False for name in SOLVER_SWITCHES}) == base
    for name in SOLVER_SWITCHES:
        if name == "carry_lambda" and policy == "inv":
            # here inv's solves end damped only at lambda_upper_bound after an all-rejected
            # lambda search: a carried start reaches the same last trial, the same result
            # (the switch itself: tests/test_carry_lambda.py)
            continue
        assert digest(policy, stream, **{name: True}) != base, name


def test_runner_config_without_switches_is_the_default_config() -> None:
    window = WindowConfig()
    for policy in POLICIES:
        cfg = window.smoother_config(policy)
        assert all(getattr(cfg, name) is False for name in SOLVER_SWITCHES)
        assert cfg == WindowConfig(solver_switches=[]).smoother_config(policy)
    assert "solver_switches" not in window.as_dict()  # results.json as before the switches
    on = WindowConfig(solver_switches=["skip_solve_for_odometry", "skip_solve_for_odometry"])
    assert on.solver_switches == ("skip_solve_for_odometry",)
    assert on.as_dict()["solver_switches"] == ["skip_solve_for_odometry"]
    assert on.smoother_config("oc").skip_solve_for_odometry is True


# --------------------------------------------------------------------------- skipped solve


def test_composed_pose_zeroes_the_odometry_residual() -> None:
    from swf_gtsam.factors.odometry import odometry_residual

    rng = np.random.default_rng(1)
    for _ in range(20):
        a = np.array([*rng.normal(scale=5.0, size=2), rng.uniform(-np.pi, np.pi)])
        u = np.array([*rng.normal(scale=1.0, size=2), rng.uniform(-3.0, 3.0)])
        r = odometry_residual(a[None], composed_pose(a, u)[None], u[None])
        np.testing.assert_allclose(r, 0.0, atol=1e-12)


def _full_twin(sm: SlidingWindowSmoother) -> SlidingWindowSmoother:
    """A copy of ``sm`` that solves every update."""
    twin = copy.deepcopy(sm)
    twin.config = dataclasses.replace(sm.config, skip_solve_for_odometry=False)
    return twin


def _odometry_only(factors: list[Any]) -> bool:
    """Whether an update brings one factor, an odometry factor (and so its new pose only)."""
    return len(factors) == 1 and type(factors[0]) is OdometryFactor


def _report(driver: Driver, result: Any) -> None:
    """:meth:`Driver.step`'s report of marginalized landmarks to the front end."""
    for key in result.marginalized_keys + result.dropped_keys:
        lid = int(gtsam.Symbol(key).index())
        if is_landmark(key) and lid in driver.front_end.active_landmarks:
            driver.front_end.landmark_marginalized(lid)
    driver.results.append(result)


@pytest.mark.parametrize("map_size", [0, None])
@pytest.mark.parametrize("policy", POLICIES)
def test_skipped_odometry_steps_are_the_full_solve_within_tolerance(
    policy: str, map_size: int | None
) -> None:
    """Lockstep: at every step the skipping window skips, a copy solves the same update in
    full. The skipped estimate's error exceeds the full solve's by at most
    ``relative_error_tol`` of it (the solver's own tolerance: the full solve stops on a
    relative decrease below it), and the skip happens on every odometry step after a
    converged solve. With the map (``map_size=None``) the skip leaves the map landmarks where
    the last back-substitution put them; the full solve moves them."""
    stream = sparse_stream(90)
    sm = make_smoother(policy, skip_solve_for_odometry=True, map_size=map_size)
    tol = sm.config.relative_error_tol
    driver = Driver(stream, sm)
    odometry_steps = skipped = after_unconverged = after_cap = 0
    gaps: list[float] = []
    moves: list[float] = []
    for step in stream.steps:
        factors, values, stamps = driver.inputs(step)
        odometry_only = _odometry_only(factors)
        twin = _full_twin(sm)
        result = sm.update(factors, values, stamps)
        _report(driver, result)
        odometry_steps += odometry_only
        if odometry_only and not driver.results[-2].converged:
            after_unconverged += 1
            after_cap += driver.results[-2].stop_rule == "max_update_step"
        assert result.solve_skipped == (odometry_only and driver.results[-2].converged), step.index
        if not result.solve_skipped:
            assert result.intermediate_steps > 0
            continue
        skipped += 1
        assert result.iterations == 0 and result.intermediate_steps == 0 and result.converged
        full = twin.update(factors, values, stamps)
        assert not full.solve_skipped
        # the twin regroups the factors (a copy keeps no rows of the last solve) and starts
        # from the driver's initial pose (the same composition, heading not wrapped): its
        # error differs by rounding (relative 1e-12; absolute 1e-20 while the window fits its
        # data exactly, the first steps)
        rounding = 1e-12 * result.error + 1e-20
        assert full.error <= result.error + rounding, step.index
        assert result.error - full.error <= tol * result.error + rounding, step.index
        if result.error > 1e-9:
            gaps.append((result.error - full.error) / result.error)
        a, b = sm.state.estimate, twin.state.estimate
        assert a.keys() == b.keys()
        d = np.concatenate([b[k] - a[k] for k in sorted(a)])
        moves.append(float(np.max(np.abs(d))))
    if map_size is None:
        assert sm.state.map_keys  # the map was in use
    print(
        f"{policy} map_size={map_size}: {skipped} of {odometry_steps} odometry steps skipped; "
        f"relative error gap max {max(gaps):.3g}; largest estimate change {max(moves):.3g}"
    )
    # the odometry steps not skipped followed an unconverged solve: at most 2, besides those
    # after an update that inv's update cap ended (std / PL / OC have no cap by default)
    assert odometry_steps > 40 and skipped == odometry_steps - after_unconverged
    assert after_unconverged - after_cap <= 2
    assert after_cap == 0 or policy == "inv"


def test_skip_follows_only_a_converged_solve() -> None:
    """With ``max_iterations=1`` many solves stop unconverged: the odometry step after such a
    solve is solved, the one after a converged solve is skipped."""
    stream = sparse_stream(45)
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(1)
    sm = make_smoother("oc", skip_solve_for_odometry=True, params=params)
    driver = Driver(stream, sm)
    odometry = []
    for step in stream.steps:
        factors, values, stamps = driver.inputs(step)
        odometry.append(_odometry_only(factors))
        _report(driver, sm.update(factors, values, stamps))
    res = driver.results
    refused = taken = 0
    for k in range(1, len(res)):
        assert res[k].solve_skipped == (odometry[k] and res[k - 1].converged), k
        refused += odometry[k] and not res[k - 1].converged
        taken += res[k].solve_skipped
    assert refused > 0 and taken > 0


# --------------------------------------------------------------------------- validation


@pytest.mark.parametrize("name", SOLVER_SWITCHES)
def test_switch_validation_names_the_field(name: str) -> None:
    for bad in (1, "yes", None, 0.0):
        with pytest.raises(ConfigurationError, match=name):
            SmootherConfig(max_poses=5, **{name: bad})
        with pytest.raises(ConfigurationError, match=name):
            SlidingWindowSmoother(max_poses=5, **{name: bad})


def test_runner_switch_names_are_validated() -> None:
    with pytest.raises(ConfigurationError, match="'skip_solve'"):
        WindowConfig(solver_switches=("skip_solve",))
    with pytest.raises(ConfigurationError, match="solver_switches"):
        WindowConfig(solver_switches="skip_solve_for_odometry")  # type: ignore[arg-type]


def test_cli_solver_switch_option() -> None:
    from swf_gtsam.cli import build_parser

    parser = build_parser()
    args = parser.parse_args(
        [
            "simulate",
            "--runs",
            "1",
            "--solver-switch",
            "skip_solve_for_odometry",
            "--solver-switch",
            "stop_on_model_agreement",
        ]
    )
    assert args.solver_switch == ["skip_solve_for_odometry", "stop_on_model_agreement"]
    assert parser.parse_args(["simulate", "--runs", "1"]).solver_switch == []
    with pytest.raises(SystemExit):
        parser.parse_args(["simulate", "--solver-switch", "skip_solve"])


# --------------------------------------------------------------------------- checkpoints


def test_checkpoint_keeps_the_switches(tmp_path: Path) -> None:
    stream = sparse_stream(30)
    switches = {name: True for name in SOLVER_SWITCHES}
    sm = make_smoother("oc", **switches)
    Driver(stream, sm).run(20)
    loaded = SlidingWindowSmoother.load(sm.save(tmp_path / "switches.npz"))
    assert loaded.config == sm.config
    assert all(getattr(loaded.config, name) is True for name in SOLVER_SWITCHES)
    data = sm.config.to_dict()
    assert all(data[name] is True for name in SOLVER_SWITCHES)
    old = {k: v for k, v in data.items() if k not in SOLVER_SWITCHES}  # a file from before
    assert all(getattr(SmootherConfig.from_dict(old), name) is False for name in SOLVER_SWITCHES)
