"""A synthetic 3D stream of GTSAM factors: a Pose3 chain with loop closures and Point3 landmarks.

For the 3D window's tests and benchmark (issue 20): every factor is one of GTSAM's own
(``PriorFactorPose3``, ``BetweenFactorPose3``, ``BearingRangeFactor3D``), so the window
linearizes all of them through GTSAM. The robot climbs a helix (a constant body-frame step with
turn, pitch and roll); step ``i`` brings pose ``X(i)``, its odometry from ``X(i-1)``, a
relative-pose loop closure from ``X(i - loop_gap)`` every ``loop_every`` steps, and a
bearing-range measurement of every landmark within ``sensing_range``. Initial values are what a
front end has: poses dead-reckoned from the noisy odometry, a landmark placed from its first
measurement at the dead-reckoned pose. Measurement noise is drawn from the noise models (seeded).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np

__all__ = ["Pose3Step", "Pose3Stream", "pose3_stream"]


@dataclass
class Pose3Step:
    """One update's inputs: ``smoother.update(graph, values, timestamps)``."""

    graph: gtsam.NonlinearFactorGraph
    values: gtsam.Values
    timestamps: dict[int, float]


@dataclass
class Pose3Stream:
    """The steps of :func:`pose3_stream` and the true poses / landmarks by key."""

    steps: list[Pose3Step]
    poses: dict[int, gtsam.Pose3] = field(default_factory=dict)
    landmarks: dict[int, np.ndarray] = field(default_factory=dict)


def pose3_stream(
    n_steps: int = 40,
    *,
    seed: int = 0,
    anchor: bool = True,
    loop_every: int = 3,
    loop_gap: int = 3,
    n_landmarks: int = 0,
    sensing_range: float = 6.0,
    odometry_sigmas: tuple[float, ...] = (0.02, 0.02, 0.02, 0.1, 0.1, 0.1),
    landmark_lag: float | None = None,
) -> Pose3Stream:
    """A seeded 3D stream (module docstring); ``anchor=False``: no prior at all (relative only).

    ``landmark_lag``: a landmark gets the time of every step that measures it, so that a
    smoother with that lag marginalizes it ``lag`` after it was last seen (GTSAM's rule: a key
    leaves after the first update whose newest time exceeds its own by more than the lag); seen
    again after that, it comes with a new value (a new track). None: landmarks have no
    timestamp and never leave by time.

    Poses are ``gtsam.symbol('x', i)``, landmarks ``gtsam.symbol('l', j)``; pose ``i`` has
    timestamp ``i``. Step 0 holds ``X(0)`` (and its prior) alone when ``anchor`` is set, else
    ``X(0)`` comes with ``X(1)`` in the first step (a prior-free first state has no factor).
    """
    rng = np.random.default_rng(seed)
    X, L = gtsam.symbol_shorthand.X, gtsam.symbol_shorthand.L
    odometry_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array(odometry_sigmas))
    prior_noise = gtsam.noiseModel.Diagonal.Sigmas(np.full(6, 1e-2))
    bearing_range_noise = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.02, 0.02, 0.1]))
    step = gtsam.Pose3(gtsam.Rot3.Ypr(0.25, 0.05, 0.08), np.array([1.0, 0.1, 0.1]))
    truth = [gtsam.Pose3(gtsam.Rot3.Ypr(0.5, -0.2, 0.3), np.array([5.0, -3.0, 2.0]))]
    for _ in range(1, n_steps):
        truth.append(truth[-1].compose(step))
    centre = np.mean([p.translation() for p in truth], axis=0)
    spread = np.ptp([p.translation() for p in truth], axis=0) / 2 + 1.0
    points = centre + rng.uniform(-1.0, 1.0, size=(n_landmarks, 3)) * spread

    def noisy(pose: gtsam.Pose3) -> gtsam.Pose3:
        return pose.compose(gtsam.Pose3.Expmap(rng.normal(size=6) * np.array(odometry_sigmas)))

    out = Pose3Stream([], {X(i): p for i, p in enumerate(truth)})
    out.landmarks = {L(j): p.copy() for j, p in enumerate(points)}
    estimate = truth[0]
    seen: dict[int, float] = {}  # landmark -> time of its last measurement
    for i in range(n_steps):
        graph, values, stamps = gtsam.NonlinearFactorGraph(), gtsam.Values(), {}
        if i == 0:
            if not anchor:
                continue  # X(0) goes with step 1: no factor touches it yet
            graph.add(gtsam.PriorFactorPose3(X(0), truth[0], prior_noise))
            values.insert(X(0), estimate)
            stamps[X(0)] = 0.0
        else:
            odometry = noisy(truth[i - 1].between(truth[i]))
            graph.add(gtsam.BetweenFactorPose3(X(i - 1), X(i), odometry, odometry_noise))
            estimate = estimate.compose(odometry)
            values.insert(X(i), estimate)
            stamps[X(i)] = float(i)
            if i >= loop_gap and i % loop_every == 0:
                j = i - loop_gap
                closure = noisy(truth[j].between(truth[i]))
                graph.add(gtsam.BetweenFactorPose3(X(j), X(i), closure, odometry_noise))
        for j, point in enumerate(points):
            local = truth[i].transformTo(point)
            distance = float(np.linalg.norm(local))
            if distance > sensing_range or distance < 0.5:
                continue
            sigmas = np.array([0.02, 0.02, 0.1])
            tangent = rng.normal(size=2) * sigmas[:2]
            bearing = gtsam.Unit3(local).retract(tangent)
            measured_range = distance + float(rng.normal() * sigmas[2])
            graph.add(
                gtsam.BearingRangeFactor3D(X(i), L(j), bearing, measured_range, bearing_range_noise)
            )
            expired = (
                landmark_lag is not None and L(j) in seen and seen[L(j)] < i - 1 - landmark_lag
            )
            if L(j) not in seen or expired:
                values.insert(L(j), estimate.transformFrom(bearing.point3() * measured_range))
            seen[L(j)] = float(i)
            if landmark_lag is not None:
                stamps[L(j)] = float(i)
        out.steps.append(Pose3Step(graph, values, stamps))
        if i == 1 and not anchor:  # X(0) joins step 1
            first = out.steps[-1]
            first.values.insert(X(0), truth[0])
            first.timestamps[X(0)] = 0.0
    return out
