"""Cost of one linearization of 200 bearing factors, three ways.

1. native ``gtsam.BearingFactor2D`` in a ``NonlinearFactorGraph``: ``graph.linearize(values)``;
2. our ``BearingFactor.as_gtsam()`` CustomFactors in a graph: ``graph.linearize(values)``;
3. our vectorized ``BearingFactor.evaluate`` on stacked parameters, then global -> local
   Jacobians and whitening with ``sqrt_information`` (what the window's inner loop does).

Run: ``python benchmarks/bench_factors.py [n_factors] [repetitions]``.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable

import gtsam
import numpy as np
from gtsam import symbol

from swf_gtsam.factors import BearingFactor
from swf_gtsam.factors.base import stack_parameters
from swf_gtsam.geometry import global_D_local


def median_seconds(fn: Callable[[], object], reps: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(reps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def main(n: int = 200, reps: int = 200) -> dict[str, float]:
    rng = np.random.default_rng(0)
    n_poses, n_landmarks = 20, 40
    values = gtsam.Values()
    poses = np.column_stack(
        [rng.uniform(-10, 10, (n_poses, 2)), rng.uniform(-np.pi, np.pi, n_poses)]
    )
    landmarks = rng.uniform(-15, 15, (n_landmarks, 2))
    for i, p in enumerate(poses):
        values.insert(symbol("x", i), gtsam.Pose2(*p))
    for j, lm in enumerate(landmarks):
        values.insert(symbol("l", j), lm)
    noise = gtsam.noiseModel.Isotropic.Sigma(1, 0.05)
    native, custom = gtsam.NonlinearFactorGraph(), gtsam.NonlinearFactorGraph()
    ours = []
    pi = rng.integers(0, n_poses, n)
    li = rng.integers(0, n_landmarks, n)
    for i, j in zip(pi, li, strict=True):
        z = rng.uniform(-np.pi, np.pi)
        native.add(gtsam.BearingFactor2D(symbol("x", i), symbol("l", j), gtsam.Rot2(z), noise))
        f = BearingFactor(symbol("x", i), symbol("l", j), z, noise)
        ours.append(f)
        custom.add(f.as_gtsam())

    params = stack_parameters(ours)
    keys = np.array([f.keys for f in ours])
    sqrt_info = np.stack([f.noise.sqrt_information for f in ours])

    def vectorized() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        states = [poses[pi], landmarks[li]]
        r, jac = BearingFactor.evaluate(params, states, states, keys)
        assert jac is not None
        a_pose = np.einsum("nij,njk,nkl->nil", sqrt_info, jac[0], global_D_local(states[0][:, 2]))
        a_lm = np.einsum("nij,njk->nik", sqrt_info, jac[1])
        return np.einsum("nij,nj->ni", sqrt_info, r), a_pose, a_lm

    # same numbers three ways (sanity)
    lin_n, lin_c = native.linearize(values), custom.linearize(values)
    e, a_pose, _ = vectorized()
    for k in (0, n - 1):
        a_n, b_n = lin_n.at(k).jacobian()
        a_c, b_c = lin_c.at(k).jacobian()
        assert np.allclose(a_n, a_c) and np.allclose(b_n, b_c)
        assert np.allclose(a_n[:, :3], a_pose[k]) and np.allclose(b_n, -e[k])

    t = {
        "native BearingFactor2D graph.linearize": median_seconds(
            lambda: native.linearize(values), reps
        ),
        "CustomFactor graph.linearize": median_seconds(lambda: custom.linearize(values), reps),
        "vectorized evaluate + whiten": median_seconds(vectorized, reps),
    }
    base = t["native BearingFactor2D graph.linearize"]
    print(f"linearize {n} bearing factors, median of {reps} repetitions")
    for name, sec in t.items():
        print(f"  {name:42s} {sec * 1e6:10.1f} us   {sec / base:7.2f} x native")
    print(
        "  CustomFactor / vectorized: "
        f"{t['CustomFactor graph.linearize'] / t['vectorized evaluate + whiten']:.1f} x"
    )
    return t


if __name__ == "__main__":
    args = [int(a) for a in sys.argv[1:]]
    main(*args)
