"""Tests of landmark admission: dead-reckoned relative geometry and the statistical tests."""

from __future__ import annotations

import math

import gtsam
import numpy as np
import pytest
from scipy.stats import chi2

from swf_gtsam.dead_reckoning import (
    compose_D,
    inverse,
    inverse_D_pose,
    poses_in_newest_frame,
)
from swf_gtsam.errors import ConfigurationError
from swf_gtsam.front_end import LandmarkFrontEnd
from swf_gtsam.geometry import apply_odometry as compose
from swf_gtsam.initialization import (
    InitializationSettings,
    admit_bearings,
    bearing_D_pose,
    triangulate_bearings,
)
from swf_gtsam.stream import MeasurementKind, Observation, Odometry, Step, Stream

SIGMA_B = math.radians(10.0)


def numerical_jacobian(f, x: np.ndarray, h: float = 1e-6) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Central differences of ``f`` at ``x`` (additive coordinates)."""
    cols = []
    for i in range(x.size):
        e = np.zeros_like(x)
        e[i] = h
        cols.append((np.asarray(f(x + e)) - np.asarray(f(x - e))) / (2 * h))
    return np.column_stack(cols)


HEADINGS = (0.3, -2.0, math.pi - 1e-9, -math.pi + 1e-9)


@pytest.mark.parametrize("phi", HEADINGS)
def test_compose_and_inverse_jacobians(phi: float) -> None:
    rng = np.random.default_rng(int(abs(phi) * 1000))
    a = np.array([*rng.normal(size=2) * 5, phi])
    b = np.array([*rng.normal(size=2) * 3, -phi / 2])
    composed_D_a, composed_D_b = compose_D(a, b)
    np.testing.assert_allclose(
        composed_D_a, numerical_jacobian(lambda x: compose(x, b), a), atol=1e-8
    )
    np.testing.assert_allclose(
        composed_D_b, numerical_jacobian(lambda x: compose(a, x), b), atol=1e-8
    )
    np.testing.assert_allclose(inverse_D_pose(a), numerical_jacobian(inverse, a), atol=1e-8)
    np.testing.assert_allclose(compose(a, inverse(a)), np.zeros(3), atol=1e-12)


def test_relative_poses_and_their_covariance() -> None:
    """The chain against composing world poses, and its covariance against the numerical
    Jacobian of the relative poses in the increments, ``sum_j G_j Q_j G_j^T``."""
    rng = np.random.default_rng(5)
    m = 12
    increments = [np.array([0.5, rng.normal(0, 0.01), rng.normal(0.05, 0.3)]) for _ in range(m)]
    covariances = []
    for _ in range(m):
        a = rng.normal(size=(3, 3)) * 0.01
        covariances.append(a @ a.T + 1e-6 * np.eye(3))
    poses, cov = poses_in_newest_frame(increments, covariances)
    world = [np.array([2.0, -1.0, 3.0])]
    for u in increments:
        world.append(compose(world[-1], u))
    for j in range(m + 1):
        np.testing.assert_allclose(poses[j], compose(inverse(world[m]), world[j]), atol=1e-12)
    flat = np.concatenate(increments)

    def chain(x: np.ndarray) -> np.ndarray:
        return poses_in_newest_frame(list(x.reshape(m, 3)), covariances)[0].ravel()

    g = numerical_jacobian(chain, flat)
    q = np.zeros((3 * m, 3 * m))
    for j, c in enumerate(covariances):
        q[3 * j : 3 * j + 3, 3 * j : 3 * j + 3] = c
    full = g @ q @ g.T
    for j in range(m + 1):
        np.testing.assert_allclose(
            cov[j], full[3 * j : 3 * j + 3, 3 * j : 3 * j + 3], rtol=1e-6, atol=1e-12
        )
    assert np.all(cov[m] == 0) and np.all(poses[m] == 0)


@pytest.mark.parametrize("phi", HEADINGS)
def test_bearing_D_pose(phi: float) -> None:
    offset = np.array([0.3, -0.2])
    point = np.array([4.0, 2.5])

    def bearing(pose: np.ndarray) -> float:
        c, s = math.cos(pose[2]), math.sin(pose[2])
        sensor = pose[:2] + np.array([c * offset[0] - s * offset[1], s * offset[0] + c * offset[1]])
        d = point - sensor
        return float((math.atan2(d[1], d[0]) - pose[2] + math.pi) % (2 * math.pi) - math.pi)

    pose = np.array([1.0, -0.5, phi])
    # differences of wrapped bearings: the point is chosen away from the +-pi cut
    np.testing.assert_allclose(
        bearing_D_pose(pose, offset, point), numerical_jacobian(bearing, pose)[0], atol=1e-8
    )


def _bearings(poses: np.ndarray, landmark: np.ndarray) -> np.ndarray:
    d = landmark - poses[:, :2]
    return np.arctan2(d[:, 1], d[:, 0]) - poses[:, 2]


def test_admission_covariance_equals_gtsam_marginal() -> None:
    """``P`` against GTSAM's marginal of the point given fixed poses and the same bearings."""
    poses = np.array([[-8.0, 0.0, 0.1], [-4.0, 0.5, 0.0], [0.0, 0.0, -0.2], [2.0, -0.3, 0.4]])
    landmark = np.array([0.5, 5.0])
    bearings = _bearings(poses, landmark) + np.array([0.02, -0.03, 0.01, 0.0])
    variances = np.array([1.0, 2.0, 1.0, 0.5]) * SIGMA_B**2
    admitted = admit_bearings(
        poses, bearings, variances, settings=InitializationSettings(gauss_newton_steps=30)
    )
    assert admitted is not None and admitted.covariance is not None
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    lkey = gtsam.symbol("l", 0)
    for i, (pose, b, var) in enumerate(zip(poses, bearings, variances, strict=True)):
        key = gtsam.symbol("x", i)
        graph.add(
            gtsam.PriorFactorPose2(
                key, gtsam.Pose2(*pose), gtsam.noiseModel.Isotropic.Sigma(3, 1e-9)
            )
        )
        graph.add(
            gtsam.BearingFactor2D(
                key, lkey, gtsam.Rot2(b), gtsam.noiseModel.Isotropic.Sigma(1, math.sqrt(var))
            )
        )
        values.insert(key, gtsam.Pose2(*pose))
    values.insert(lkey, gtsam.Point2(*admitted.position))
    result = gtsam.GaussNewtonOptimizer(graph, values).optimize()
    np.testing.assert_allclose(result.atPoint2(lkey), admitted.position, atol=1e-9)
    marginal = gtsam.Marginals(graph, result).marginalCovariance(lkey)
    np.testing.assert_allclose(admitted.covariance, marginal, rtol=1e-6)
    assert admitted.dof == 2
    assert admitted.chi2 == pytest.approx(2 * graph.error(result), rel=1e-6)


def test_chi_square_gate_refuses_inconsistent_bearings() -> None:
    poses = np.array(
        [[-6.0, 0.0, 0.0], [-3.0, 0.0, 0.0], [0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [6.0, 0.0, 0.0]]
    )
    landmark = np.array([0.0, 5.0])
    variances = np.full(5, SIGMA_B**2)
    bearings = _bearings(poses, landmark)
    assert admit_bearings(poses, bearings, variances) is not None
    wrong = bearings.copy()
    wrong[2] += math.radians(60.0)  # a 6-sigma outlier: the geometric rule still accepts
    assert triangulate_bearings(poses, wrong) is not None
    assert admit_bearings(poses, wrong, variances) is None
    # the same bearing is consistent if the pose of its ray is that uncertain in heading
    pose_cov = np.zeros((5, 3, 3))
    pose_cov[2, 2, 2] = 24.0 * SIGMA_B**2
    assert admit_bearings(poses, wrong, variances, pose_covariances=pose_cov) is not None


def test_confidence_region_must_lie_in_front_of_every_sensor() -> None:
    # three rays from almost the same spot and one 9 m on: 79 degrees of parallax, exact
    # bearings, but at 10 degrees noise the depth of the near rays is not determined
    poses = np.column_stack([np.array([-10.0, -9.5, -9.0, 0.0]), np.zeros(4), np.zeros(4)])
    landmark = np.array([0.0, 2.0])
    bearings = _bearings(poses, landmark)
    assert triangulate_bearings(poses, bearings) is not None
    variances = np.full(4, SIGMA_B**2)
    assert admit_bearings(poses, bearings, variances) is None
    # the statistic is the stated one: sigma_d / d above 1 / sqrt(chi2_2(0.99)) on some ray
    d = landmark - poses[:, :2]
    j = np.column_stack([-d[:, 1], d[:, 0]]) / np.sum(d * d, axis=1)[:, None]
    cov = np.linalg.inv(j.T @ j / SIGMA_B**2)
    los = d / np.linalg.norm(d, axis=1)[:, None]
    ratio = np.sqrt(np.einsum("ni,ij,nj->n", los, cov, los)) / np.linalg.norm(d, axis=1)
    assert ratio.max() > 1.0 / math.sqrt(chi2.ppf(0.99, 2))
    # ten times more accurate bearings fix the depth
    assert admit_bearings(poses, bearings, variances / 100.0) is not None
    # one more ray from the far side fixes it too
    more = np.vstack([poses, [2.0, 0.0, 0.0]])
    assert admit_bearings(more, _bearings(more, landmark), np.full(5, SIGMA_B**2)) is not None


def test_admission_input_validation() -> None:
    poses = np.zeros((3, 3))
    with pytest.raises(ConfigurationError, match="bearing_variances"):
        admit_bearings(poses, np.zeros(3), np.array([1.0, 0.0, 1.0]))
    with pytest.raises(ConfigurationError, match="pose_covariances"):
        admit_bearings(poses, np.zeros(3), np.ones(3), pose_covariances=np.zeros((2, 3, 3)))
    with pytest.raises(ConfigurationError, match="confidence"):
        InitializationSettings(confidence=1.0)


def _straight_stream(
    n: int, step: float, landmark: np.ndarray, seen_at: dict[int, float], start_x: float
) -> Stream:
    """Noise-free drive along +x; landmark 0 seen at the steps of ``seen_at`` with the given
    bearing perturbation (rad) added to the exact bearing; sigma 10 degrees stated."""
    q = np.diag([1e-4, 1e-6, 1e-4])
    steps = []
    for k in range(n):
        pose = np.array([start_x + step * k, 0.0, 0.0])
        obs: tuple[Observation, ...] = ()
        if k in seen_at:
            d = landmark - pose[:2]
            b = math.atan2(d[1], d[0]) + seen_at[k]
            obs = (
                Observation(0, MeasurementKind.BEARING, np.array([b]), np.array([[SIGMA_B**2]])),
            )
        odometry = None if k == 0 else Odometry(np.array([step, 0.0, 0.0]), q)
        steps.append(Step(k, float(k), odometry, obs, pose))
    return Stream(
        "scripted", tuple(steps), np.array([start_x, 0.0, 0.0]), np.full(3, 1e-3), {0: landmark}
    )


def test_scripted_poor_geometry_waits_then_enters() -> None:
    """The geometric rule would admit at step 20 (79 degrees of parallax); the admission test
    holds the landmark out until the ray from step 24 fixes its depth."""
    landmark = np.array([0.0, 2.0])
    stream = _straight_stream(
        28, 0.5, landmark, {0: 0.0, 1: 0.0, 2: 0.0, 20: 0.0, 24: 0.0}, start_x=-10.0
    )
    front_end = LandmarkFrontEnd(window=30)
    entries = {}
    for step in stream:
        fs = front_end.process(step)
        if step.index in (0, 1, 2, 20):
            assert [o.landmark_id for o in fs.held_out] == [0] and fs.entering == ()
            assert fs.observations == ()
        for e in fs.entering:
            entries[e.landmark_id] = (fs.index, e)
    # what the old rule (geometry only) decided at step 20
    poses = np.array([s.true_pose for s in stream.steps if s.index in (0, 1, 2, 20)])
    assert triangulate_bearings(poses, _bearings(poses, landmark)) is not None
    index, entry = entries[0]
    assert index == 24 and [i for i, _ in entry.earlier] == [0, 1, 2, 20]
    true_anchor = stream.steps[24].true_pose
    assert true_anchor is not None
    np.testing.assert_allclose(entry.initial_value(true_anchor), landmark, atol=1e-6)


def test_scripted_outlier_waits_until_it_leaves_the_window() -> None:
    landmark = np.array([0.0, 5.0])
    seen = {k: 0.0 for k in range(0, 25, 2)}
    seen[4] = math.radians(60.0)  # one wrong bearing, inside the window at step 12
    stream = _straight_stream(26, 1.0, landmark, seen, start_x=-12.0)
    steps = LandmarkFrontEnd.run(stream, window=10)
    entered = [(fs.index, e) for fs in steps for e in fs.entering]
    assert len(entered) == 1
    index, entry = entered[0]
    # without the outlier the exact bearings would have entered as soon as the parallax allows
    clean = LandmarkFrontEnd.run(
        _straight_stream(26, 1.0, landmark, {k: 0.0 for k in seen}, start_x=-12.0), window=10
    )
    clean_index = next(fs.index for fs in clean if fs.entering)
    assert clean_index == 12 and index == 14  # the first step with step 4 out of the window
    assert [i for i, _ in entry.earlier] == [6, 8, 10, 12]
    true_anchor = stream.steps[14].true_pose
    assert true_anchor is not None
    np.testing.assert_allclose(entry.initial_value(true_anchor), landmark, atol=1e-6)


def test_full_window_holds_new_landmarks_instead_of_pushing_out_seen_ones() -> None:
    """With ``max_landmarks`` the window never has to marginalize a landmark the current pose
    sees to make room: admissible landmarks wait instead, and enter at a later sighting."""
    from swf_gtsam.simulation import SimulationConfig, simulate

    stream = simulate(SimulationConfig(n_steps=300, seed=4))
    cap, protect = 4, 2
    front_end = LandmarkFrontEnd(max_landmarks=cap, protect_earliest=protect)
    waited: set[int] = set()
    entered_after_wait: set[int] = set()
    for step in stream:
        fs = front_end.process(step)
        seen = {o.landmark_id for o in step.observations}
        entering = {e.landmark_id for e in fs.entering}
        assert not set(fs.waiting_for_room) & entering
        assert not set(fs.waiting_for_room) & front_end.active_landmarks
        entered_after_wait |= entering & waited
        waited |= set(fs.waiting_for_room)
        # the window's rule: marginalize unprotected landmarks down to the cap, least recently
        # seen first; here every one it needs is one that this step does not observe
        active = sorted(front_end.active_landmarks, key=lambda k: (front_end._active[k], k))
        excess = len(active) - cap
        unseen = [k for k in active[protect:] if k not in seen]
        assert excess <= len(unseen)
        for k in unseen[: max(excess, 0)]:
            front_end.landmark_marginalized(k)
    assert waited and entered_after_wait  # the cap binds on this stream, and waiting ends
    # without the cap the same stream admits landmarks that would push out seen ones
    assert all(fs.waiting_for_room == () for fs in LandmarkFrontEnd.run(stream))
    with pytest.raises(ConfigurationError, match="max_landmarks"):
        LandmarkFrontEnd(max_landmarks=0)


# --- per-state step limit (issue 18, part 2) ---------------------------------------------------


def test_step_limit_is_per_state() -> None:
    from swf_gtsam.window.solver import limit_step_per_state

    offsets = np.array([0, 3, 5, 8])  # pose, point, pose, point
    dx = np.array([0.2, -0.1, 0.05, 4.0, -3.0, 0.3, 0.2, -2.5, 0.9, 0.1])
    out, limited = limit_step_per_state(offsets, dx, 1.0)
    assert limited.tolist() == [False, True, True, False]
    np.testing.assert_array_equal(out[:3], dx[:3])  # other states move by their full step
    np.testing.assert_array_equal(out[8:], dx[8:])
    np.testing.assert_allclose(out[3:5], dx[3:5] / 4.0, rtol=1e-15)  # direction kept
    np.testing.assert_allclose(out[5:8], dx[5:8] / 2.5, rtol=1e-15)
    assert np.max(np.abs(out)) <= 1.0
    same, none = limit_step_per_state(offsets, dx, 10.0)
    assert same is dx and not none.any()


def test_one_far_landmark_does_not_shrink_the_other_states_steps() -> None:
    """A window whose one landmark starts 30 m off: with the per-state limit the first
    iteration moves every other state as the unlimited step does; only the landmark is cut."""
    from swf_gtsam.factors import StateKind
    from swf_gtsam.window.layout import StateLayout
    from swf_gtsam.window.solver import solve_step

    rng = np.random.default_rng(1)
    layout = StateLayout((1, 2, 3), (StateKind.POSE, StateKind.POINT, StateKind.POINT))
    a = rng.normal(size=(7, 7))
    H = a @ a.T + 7 * np.eye(7)
    target = np.array([0.1, -0.2, 0.05, 30.0, -20.0, 0.3, 0.4])
    g = -H @ target
    full = solve_step(layout, H, g)
    np.testing.assert_allclose(full, target, atol=1e-12)
    limited = solve_step(layout, H, g, 1.0)
    np.testing.assert_array_equal(limited[[0, 1, 2, 5, 6]], full[[0, 1, 2, 5, 6]])
    np.testing.assert_allclose(np.max(np.abs(limited[3:5])), 1.0)
    np.testing.assert_allclose(
        limited[3:5] / np.linalg.norm(limited[3:5]), full[3:5] / np.linalg.norm(full[3:5])
    )


def test_batch_step_limit_is_per_state() -> None:
    """The batch MAP: a landmark 40 m off moves 1 m in the first iteration while the poses
    take their full Gauss-Newton step (the global rule would have scaled them by 1/40)."""
    from swf_gtsam.batch import BatchMap
    from swf_gtsam.factors import BearingFactor, OdometryFactor, PriorFactor, StateKind

    x0, x1, lm = int(gtsam.symbol("x", 0)), int(gtsam.symbol("x", 1)), int(gtsam.symbol("l", 0))
    truth_l = np.array([3.0, 4.0])
    poses = [np.array([0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0])]
    factors = [
        PriorFactor(x0, poses[0], np.full(3, 1e-3)),
        OdometryFactor(x0, x1, np.array([1.0, 0.0, 0.0]), np.diag([1e-4, 1e-4, 1e-4])),
    ]
    for key, pose in ((x0, poses[0]), (x1, poses[1])):
        d = truth_l - pose[:2]
        factors.append(BearingFactor(key, lm, [math.atan2(d[1], d[0])], np.array([[1e-4]])))
    start = [
        (x0, StateKind.POSE, poses[0] + [0.0, 0.0, 0.0]),
        (x1, StateKind.POSE, poses[1] + [0.05, -0.03, 0.01]),
        (lm, StateKind.POINT, truth_l + [28.0, 28.0]),
    ]

    def one_iteration(max_step: float | None) -> dict[int, np.ndarray]:
        batch = BatchMap(max_iterations=1, max_step=max_step)
        batch.add(factors, start)
        batch.optimize()
        return {k: batch.estimate[k].copy() for k in (x0, x1, lm)}

    free, limited = one_iteration(None), one_iteration(1.0)
    for key in (x0, x1):
        np.testing.assert_array_equal(limited[key], free[key])
    moved = limited[lm] - (truth_l + [28.0, 28.0])
    assert np.max(np.abs(moved)) == pytest.approx(1.0)
    assert np.max(np.abs(free[lm] - (truth_l + [28.0, 28.0]))) > 1.0


def test_runner_holds_new_landmarks_instead_of_marginalizing_seen_ones() -> None:
    """``WindowConfig(hold_new_landmarks=True)`` with the ``"earliest"`` rule (which the front
    end predicts exactly): no landmark the current pose sees is marginalized; without it some
    are. The batch MAP's front end is not capped."""
    from swf_gtsam.experiments.runner import WindowConfig, run_batch, run_estimators
    from swf_gtsam.simulation import SimulationConfig, simulate

    stream = simulate(SimulationConfig(n_steps=120, seed=4))
    seen_marginalized = {}
    for hold in (False, True):
        # a cap of 6 (paper: 10) binds often within 120 steps
        config = WindowConfig(
            max_landmarks=6, old_landmark_rule="earliest", hold_new_landmarks=hold, batch_every=40
        )
        records = run_estimators(stream, ["batch", "std"], config)
        count = 0
        for step, keys in zip(stream, records["std"].marginalized, strict=True):
            seen = {int(gtsam.symbol("l", o.landmark_id)) for o in step.observations}
            count += len(seen & set(keys))
        seen_marginalized[hold] = count
        alone = run_batch(stream, config)
        np.testing.assert_array_equal(records["batch"].final_poses, alone.final_poses)
    assert seen_marginalized[False] > 0 and seen_marginalized[True] == 0
