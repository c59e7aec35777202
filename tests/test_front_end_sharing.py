"""The front end's shared per-step work is bitwise what each front end computes alone."""

from __future__ import annotations

import numpy as np
import pytest

import swf_gtsam.front_end as front_end_module
from swf_gtsam.front_end import FrontEndStep, LandmarkFrontEnd
from swf_gtsam.simulation import SimulationConfig, simulate


def _same_steps(a: list[FrontEndStep], b: list[FrontEndStep]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        assert (x.index, x.observations, x.held_out) == (y.index, y.observations, y.held_out)
        assert x.waiting_for_room == y.waiting_for_room
        assert len(x.entering) == len(y.entering)
        for e, f in zip(x.entering, y.entering, strict=True):
            assert (e.landmark_id, e.track, e.index) == (f.landmark_id, f.track, f.index)
            assert (e.earlier, e.current) == (f.earlier, f.current)
            assert e.position_in_anchor.tobytes() == f.position_in_anchor.tobytes()
            if e.covariance_in_anchor is None:
                assert f.covariance_in_anchor is None
            else:
                assert e.covariance_in_anchor.tobytes() == f.covariance_in_anchor.tobytes()


@pytest.mark.parametrize("seed", [0, 4])
def test_geometry_from_a_step_is_the_windows_geometry_bitwise(seed: int) -> None:
    """The recursion cut at the oldest observing step gives the whole window's values."""
    stream = simulate(SimulationConfig(n_steps=40, seed=seed))
    fe = LandmarkFrontEnd(window=12)
    checked = 0
    for step in stream.steps:
        fe.process(step)
        whole = fe.relative_geometry()
        indices = sorted(whole)
        for oldest in (indices[0], indices[len(indices) // 2], indices[-1]):
            fe._work[0] = front_end_module._StepWork()  # nothing shared: computed anew
            part = fe._geometry_from(oldest)
            assert set(part) == {i for i in indices if i >= oldest}
            for i, (pose, cov) in part.items():
                assert pose.tobytes() == whole[i][0].tobytes()
                assert cov.tobytes() == whole[i][1].tobytes()
                checked += 1
    assert checked > 100


def test_forks_share_the_steps_work_and_decide_as_front_ends_alone(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Forked front ends that process each step in turn compute each admission once, and
    decide exactly as two front ends that share nothing (given the same reports)."""
    calls: list[int] = []
    real = front_end_module.admit_landmark

    def counted(*args, **kw):  # type: ignore[no-untyped-def]
        calls.append(1)
        return real(*args, **kw)

    monkeypatch.setattr(front_end_module, "admit_landmark", counted)
    stream = simulate(SimulationConfig(n_steps=120, seed=2))
    split = 30
    a, alone = LandmarkFrontEnd(), LandmarkFrontEnd()
    out_a = [a.process(s) for s in stream.steps[:split]]
    out_alone = [alone.process(s) for s in stream.steps[:split]]
    _same_steps(out_a, out_alone)
    b = a.fork()
    b_alone = LandmarkFrontEnd()
    for s in stream.steps[:split]:
        b_alone.process(s)
    # a marginalizes its landmarks when they are seen for the last time in a while; b never
    entered = [e.landmark_id for fe in out_a for e in fe.entering]
    for lid in entered[::2]:
        a.landmark_marginalized(lid)
        alone.landmark_marginalized(lid)
    rest = {"a": [], "b": [], "alone": [], "b_alone": []}
    shared_calls = alone_calls = 0
    for s in stream.steps[split:]:
        n0 = len(calls)
        rest["a"].append(a.process(s))
        rest["b"].append(b.process(s))
        n1 = len(calls)
        rest["alone"].append(alone.process(s))
        rest["b_alone"].append(b_alone.process(s))
        shared_calls += n1 - n0
        alone_calls += len(calls) - n1
    _same_steps(rest["a"], rest["alone"])
    _same_steps(rest["b"], rest["b_alone"])
    assert shared_calls < alone_calls  # the forks shared some admission tests
    assert b._work is a._work and alone._work is not b_alone._work
    assert np.isfinite([e.position_in_anchor for fe in rest["b"] for e in fe.entering]).all()
