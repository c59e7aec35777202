"""The marginal prior's stacked index by :func:`prior_kernels.flat_index`: the numpy build's arrays.

``MarginalPrior._flat`` is ``(x_lin, pose offsets, element -> (state, offset in state))``; its
index arrays come from one compiled loop over the states' codes instead of numpy's
``accumulate`` / ``repeat`` / ``stack``. The reference below is the numpy build it replaces:
the same values, dtypes and shapes for every kind (``Pose3``, vectors, ... too), in random
orders, for no state at all, and on every prior of runs with the map. Likewise
``_estimate_arrays`` (the pose and point keys by one pass instead of two scans): the replaced
build's arrays.
"""

from __future__ import annotations

import itertools
from typing import Any

import numpy as np
import pytest
from _streams import Driver, make_smoother, small_stream

from swf_gtsam.factors.base import StateKind
from swf_gtsam.window import marginal_prior
from swf_gtsam.window.marginal_prior import MarginalPrior
from swf_gtsam.window.prior_kernels import flat_index


def _numpy_index(kinds: tuple[StateKind, ...]) -> tuple[np.ndarray, np.ndarray]:
    """The numpy build of the pose offsets and the element index (the replaced code)."""
    dims = [k.dim for k in kinds]
    offsets = list(itertools.accumulate(dims, initial=0))[: len(dims)]
    poses = [o for o, k in zip(offsets, kinds, strict=True) if k is StateKind.POSE]
    sizes = np.array(dims, dtype=np.int64)
    state = np.repeat(np.arange(len(dims), dtype=np.int64), sizes)
    starts = np.repeat(np.array(offsets, dtype=np.int64), sizes)
    within = np.arange(state.size, dtype=np.int64) - starts
    return np.array(poses, dtype=np.int64), np.stack([state, within])


def _kernel_index(kinds: tuple[StateKind, ...]) -> tuple[np.ndarray, np.ndarray]:
    codes = np.array([2 * k.dim + (k is StateKind.POSE) for k in kinds], dtype=np.int64)
    return flat_index(codes)  # type: ignore[no-any-return]


def _assert_same(a: np.ndarray, b: np.ndarray) -> None:
    assert a.dtype == b.dtype and a.shape == b.shape
    assert np.array_equal(a, b)


def _prior(kinds: tuple[StateKind, ...], seed: int) -> MarginalPrior:
    rng = np.random.default_rng(seed)
    keys = tuple(range(100, 100 + len(kinds)))
    n = sum(k.dim for k in kinds)
    pairs = zip(keys, kinds, strict=True)
    return MarginalPrior(
        keys=keys,
        kinds=kinds,
        information=np.eye(n),
        gradient=np.zeros(n),
        expansion_point={k: rng.normal(size=kind.width) for k, kind in pairs},
        prior_estimates={},
    )


@pytest.mark.parametrize("seed", range(40))
def test_flat_index_equals_the_numpy_build(seed: int) -> None:
    rng = np.random.default_rng(seed)
    members = list(StateKind)
    kinds = tuple(members[i] for i in rng.integers(0, len(members), size=int(rng.integers(0, 30))))
    for got, want in zip(_kernel_index(kinds), _numpy_index(kinds), strict=True):
        _assert_same(got, want)
    prior = _prior(kinds, seed)
    x_lin, pose_offsets, index = prior._flat
    want_poses, want_index = _numpy_index(kinds)
    _assert_same(pose_offsets, want_poses)
    _assert_same(index, want_index)
    expected = (
        np.concatenate([prior.expansion_point[k] for k in prior.keys]) if kinds else np.zeros(0)
    )
    _assert_same(x_lin, expected)


def test_every_kind_alone_and_no_state() -> None:
    for kind in StateKind:
        for kinds in ((kind,), (kind, StateKind.POSE, kind), (StateKind.POINT, kind)):
            for got, want in zip(_kernel_index(kinds), _numpy_index(kinds), strict=True):
                _assert_same(got, want)
    for got, want in zip(_kernel_index(()), _numpy_index(()), strict=True):
        _assert_same(got, want)


@pytest.mark.parametrize("policy", ["std", "oc"])
def test_every_prior_of_a_run_with_the_map(policy: str) -> None:
    sm = make_smoother(policy, map_size=None)
    seen: list[int] = []

    def check(_k: int, _result: Any) -> None:
        st = sm.state
        for prior in (st.prior, st.solve_prior()):
            if prior is None or not prior.keys:
                continue
            _, pose_offsets, index = prior._flat
            want_poses, want_index = _numpy_index(prior.kinds)
            _assert_same(pose_offsets, want_poses)
            _assert_same(index, want_index)
            for a, b in zip(prior._estimate_arrays, _numpy_estimate_arrays(prior), strict=True):
                _assert_same(a, b)
            seen.append(len(prior.keys))

    Driver(small_stream(60, seed=2), sm).run(callback=check)
    assert len(seen) >= 60 and max(seen) >= 10


def test_a_planted_bug_is_caught(monkeypatch: pytest.MonkeyPatch) -> None:
    """An index whose offsets start one entry late: the comparison above fails."""
    plain = marginal_prior.flat_index

    def late(codes: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        poses, index = plain(codes)
        return poses + 1, index

    monkeypatch.setattr(marginal_prior, "flat_index", late)
    # an empty cache of index arrays (the kinds' arrays are kept per kind sequence), left
    # behind with the planted function when the test ends
    monkeypatch.setattr(marginal_prior, "_FLAT_CACHE", {})
    kinds = (StateKind.POINT, StateKind.POSE, StateKind.POINT)
    _, pose_offsets, _ = _prior(kinds, 0)._flat
    with pytest.raises(AssertionError):
        _assert_same(pose_offsets, _numpy_index(kinds)[0])


def _numpy_estimate_arrays(prior: MarginalPrior) -> tuple[np.ndarray, ...]:
    """The replaced build of ``_estimate_arrays`` (pose and point keys by two scans)."""
    pairs = list(zip(prior.keys, prior.kinds, strict=True))
    poses = [k for k, kind in pairs if kind is StateKind.POSE]
    points = [k for k, kind in pairs if kind is StateKind.POINT]
    return (
        np.array(poses, dtype=np.int64),
        prior._stacked_estimates(poses).reshape(-1, 3),
        np.array(points, dtype=np.int64),
        prior._stacked_estimates(points).reshape(-1, 2),
    )


@pytest.mark.parametrize("seed", range(20))
def test_estimate_arrays_equal_the_two_scans(seed: int) -> None:
    rng = np.random.default_rng(50 + seed)
    members = list(StateKind)
    kinds = tuple(members[i] for i in rng.integers(0, len(members), size=int(rng.integers(0, 20))))
    prior = _prior(kinds, seed)
    prior = MarginalPrior(
        keys=prior.keys,
        kinds=prior.kinds,
        information=prior.information,
        gradient=prior.gradient,
        expansion_point=prior.expansion_point,
        prior_estimates={k: x + 1.0 for k, x in prior.expansion_point.items()},
    )
    got = prior._estimate_arrays
    for a, b in zip(got, _numpy_estimate_arrays(prior), strict=True):
        _assert_same(a, b)
        assert not a.flags.writeable
