"""Test helpers: feed a simulated :class:`~swf_gtsam.stream.Stream` to a smoother.

Poses are keyed ``gtsam.symbol('x', k)``, landmarks ``gtsam.symbol('l', id)``; the first pose is
anchored by a :class:`PriorFactor`. Landmarks enter as the :class:`LandmarkFrontEnd` decides,
initialized from the smoother's own pose estimates; landmarks the smoother marginalizes (or its
runaway guard drops) are reported back to the front end.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gtsam
import numpy as np

from swf_gtsam.factors import OdometryFactor, PriorFactor, StateKind, measurement_factor
from swf_gtsam.front_end import LandmarkFrontEnd
from swf_gtsam.simulation import SimulationConfig, simulate
from swf_gtsam.stream import Observation, Stream
from swf_gtsam.window import SlidingWindowSmoother, UpdateResult


def X(k: int) -> int:  # noqa: N802
    """Pose key of step k."""
    return int(gtsam.symbol("x", k))


def L(i: int) -> int:  # noqa: N802
    """Landmark key of landmark id i."""
    return int(gtsam.symbol("l", i))


def is_landmark(key: int) -> bool:
    """Whether a key is a landmark symbol."""
    return chr(gtsam.Symbol(key).chr()) == "l"


def small_stream(n_steps: int = 120, seed: int = 0, **kw: Any) -> Stream:
    """The paper's circle simulation, shortened."""
    return simulate(SimulationConfig(n_steps=n_steps, seed=seed, **kw))


def measurement(k: int, obs: Observation) -> Any:
    """The factor of an observation from pose k."""
    return measurement_factor(obs.kind, X(k), L(obs.landmark_id), obs.z, obs.R, obs.sensor_offset)


def compose(pose: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The motion model [2-4]."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    return np.array([pose[0] + c * u[0] - s * u[1], pose[1] + s * u[0] + c * u[1], pose[2] + u[2]])


@dataclass
class Driver:
    """Feeds a stream to one smoother, step by step."""

    stream: Stream
    smoother: SlidingWindowSmoother
    anchor_sigma: float | None = None
    window: int = 20
    front_end: LandmarkFrontEnd = field(init=False)
    results: list[UpdateResult] = field(default_factory=list)
    k: int = 0

    def __post_init__(self) -> None:
        self.front_end = LandmarkFrontEnd(window=self.window)

    def pose_estimates(self) -> dict[int, np.ndarray]:
        """The smoother's current pose estimates by step index."""
        est = self.smoother.calculateEstimate()
        out = {}
        for key in est.keys():
            sym = gtsam.Symbol(key)
            if chr(sym.chr()) == "x":
                p = est.atPose2(key)
                out[int(sym.index())] = np.array([p.x(), p.y(), p.theta()])
        return out

    def inputs(self, step: Any) -> tuple[list[Any], dict[int, Any], dict[int, float]]:
        """Factors, values, timestamps of one step (consumes the front end)."""
        fe = self.front_end.process(step)
        k = step.index
        factors: list[Any] = []
        values: dict[int, Any] = {}
        poses = self.pose_estimates()
        if step.odometry is None or (k - 1) not in poses:
            pose = np.asarray(self.stream.initial_pose, dtype=float)
            sigma = (
                np.asarray(self.stream.initial_pose_sigma, dtype=float)
                if self.anchor_sigma is None
                else np.full(3, self.anchor_sigma)
            )
            factors.append(PriorFactor(X(k), pose, sigma))
        else:
            pose = compose(poses[k - 1], step.odometry.u)
            factors.append(OdometryFactor(X(k - 1), X(k), step.odometry.u, step.odometry.Q))
        values[X(k)] = gtsam.Pose2(*pose)
        poses[k] = pose
        for entering in fe.entering:
            values[L(entering.landmark_id)] = entering.initial_value(poses[entering.anchor])
            factors.extend(measurement(i, obs) for i, obs in entering.earlier)
        factors.extend(measurement(k, obs) for obs in fe.observations)
        return factors, values, {X(k): float(step.time)}

    def step(self, step: Any) -> UpdateResult:
        """Feed one step."""
        factors, values, stamps = self.inputs(step)
        result = self.smoother.update(factors, values, stamps)
        for key in result.marginalized_keys + result.dropped_keys:
            if (
                is_landmark(key)
                and int(gtsam.Symbol(key).index()) in self.front_end.active_landmarks
            ):
                self.front_end.landmark_marginalized(int(gtsam.Symbol(key).index()))
        self.results.append(result)
        return result

    def run(
        self, n: int | None = None, callback: Callable[[int, UpdateResult], None] | None = None
    ) -> None:
        """Feed the next n steps (all by default)."""
        steps = self.stream.steps[self.k :] if n is None else self.stream.steps[self.k : self.k + n]
        for step in steps:
            result = self.step(step)
            self.k += 1
            if callback is not None:
                callback(step.index, result)


def make_smoother(policy: str, **kw: Any) -> SlidingWindowSmoother:
    """The paper's window: 20 poses, 10 landmarks, 1 m step limit."""
    kw.setdefault("max_poses", 20)
    kw.setdefault("max_landmarks", 10)
    kw.setdefault("max_step", 1.0)  # design page section 8: a step limit keeps the filters stable
    return SlidingWindowSmoother(linearization=policy, **kw)


def snapshot(smoother: SlidingWindowSmoother) -> dict[str, Any]:
    """A deep, comparable picture of the smoother's state."""
    est = smoother.calculateEstimate()
    values = {}
    for key in est.keys():
        try:
            p = est.atPose2(key)
            values[int(key)] = np.array([p.x(), p.y(), p.theta()])
        except RuntimeError:
            values[int(key)] = np.asarray(est.atPoint2(key), dtype=float)
    prior = smoother.marginal_prior()
    return {
        "values": values,
        "timestamps": dict(smoother.timestamps()),
        "n_factors": smoother.getFactors().size(),
        "indices": list(smoother.factor_indices()),
        "held_out": list(smoother.held_out_keys()),
        "prior": None
        if prior is None
        else (tuple(prior.keys), prior.information.copy(), prior.gradient.copy()),
        "state": copy.deepcopy(smoother).state,
    }


def assert_same_snapshot(a: dict[str, Any], b: dict[str, Any]) -> None:
    """Two snapshots are identical."""
    assert a["values"].keys() == b["values"].keys()
    for key in a["values"]:
        np.testing.assert_array_equal(a["values"][key], b["values"][key])
    assert a["timestamps"] == b["timestamps"]
    assert a["n_factors"] == b["n_factors"]
    assert a["indices"] == b["indices"]
    assert a["held_out"] == b["held_out"]
    if a["prior"] is None:
        assert b["prior"] is None
    else:
        assert a["prior"][0] == b["prior"][0]
        np.testing.assert_array_equal(a["prior"][1], b["prior"][1])
        np.testing.assert_array_equal(a["prior"][2], b["prior"][2])
    sa, sb = a["state"], b["state"]
    assert sa.kinds == sb.kinds and sa.marginalized == sb.marginalized and sa.tracks == sb.tracks
    assert sa.next_slot == sb.next_slot and sa.sequence == sb.sequence


__all__ = [
    "X",
    "L",
    "Driver",
    "make_smoother",
    "small_stream",
    "snapshot",
    "assert_same_snapshot",
    "StateKind",
    "gps_error",
]


def hash_window_step(h: Any, smoother: Any, result: Any) -> None:
    """Feed ``h`` (a ``hashlib`` hash) every estimate, the prior and the error after one update.

    The bytes of a bitwise fingerprint of a run: keys in sorted order with their estimates, the
    prior's information and gradient, the solve's error.
    """
    st = smoother.state
    for key in sorted(st.estimate):
        h.update(np.int64(key).tobytes())
        h.update(st.estimate[key].tobytes())
    if st.prior is not None:
        h.update(st.prior.information.tobytes())
        h.update(st.prior.gradient.tobytes())
    h.update(np.float64(result.error).tobytes())


def gps_error(measured: np.ndarray) -> Any:
    """A user's GPS-like position ``CustomFactor`` error on a Pose2 (``e = p - z``), GTSAM's chart.

    With ``x Exp([du; dw])``: ``dp = C(phi) du``, so ``e_D_local = [C(phi), 0]``.
    """

    def error(this: gtsam.CustomFactor, values: gtsam.Values, H: Any) -> np.ndarray:
        pose = values.atPose2(this.keys()[0])
        if H is not None:
            c, s = np.cos(pose.theta()), np.sin(pose.theta())
            H[0] = np.array([[c, -s, 0.0], [s, c, 0.0]])
        return np.array([pose.x(), pose.y()]) - measured

    return error
