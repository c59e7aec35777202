"""The priors' finiteness checks by compiled scans: numpy's ``np.isfinite(a).all()``.

``prior_kernels.all_finite`` and ``finite_terms`` (``MarginalPrior.is_finite``,
``MappedPrior.is_finite``, the divergence guard's test of the priors) give what numpy gives:
for a NaN, an infinity of either sign at every position of a matrix and of a vector, for
strided views, empty arrays, other dtypes and shapes (numpy's own path), and on the priors of
a run with the map, with the guard's error when one entry is not finite.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from _streams import Driver, make_smoother, small_stream

from swf_gtsam.errors import SolverError
from swf_gtsam.window import prior_kernels
from swf_gtsam.window.map_conditional import MappedPrior
from swf_gtsam.window.prior_kernels import all_finite, finite_terms
from swf_gtsam.window.state import check_finite_state


def _numpy(*arrays: Any) -> bool:
    return all(bool(np.isfinite(a).all()) for a in arrays)


def _every_bad_entry(shape: tuple[int, ...]) -> list[np.ndarray]:
    rng = np.random.default_rng(len(shape))
    base = rng.normal(size=shape)
    out = [base]
    for index in np.ndindex(*shape):
        for bad in (np.nan, np.inf, -np.inf):
            a = base.copy()
            a[index] = bad
            out.append(a)
    return out


@pytest.mark.parametrize("shape", [(5, 4), (1, 1), (7,), (1,)])
def test_every_position_of_a_bad_entry(shape: tuple[int, ...]) -> None:
    for a in _every_bad_entry(shape):
        assert all_finite(a) is _numpy(a)
        assert all_finite(a.T) is _numpy(a.T)


def test_terms_every_position_in_either_array() -> None:
    good_A, good_b = np.eye(4), np.ones(4)
    for A in _every_bad_entry((4, 4)):
        assert finite_terms(A, good_b) is _numpy(A, good_b)
    for b in _every_bad_entry((4,)):
        assert finite_terms(good_A, b) is _numpy(good_A, b)
    assert finite_terms(good_A, good_b) is True


def test_views_empty_and_other_types() -> None:
    rng = np.random.default_rng(1)
    M = rng.normal(size=(9, 8))
    M[7, 1] = np.nan
    cases: list[Any] = [
        M[::2, ::3],  # strided view: the NaN skipped
        M[1::2, 1::3],  # and kept
        M[:, 1],
        np.zeros((0, 3)),
        np.zeros(0),
        np.arange(6).reshape(2, 3),  # integers
        np.ones((2, 2, 2)),  # three dimensions
        np.full((2, 2, 2), np.inf),
        np.float32([1.0, np.nan]),
        [1.0, 2.0],  # a list
        [np.nan],
    ]
    for a in cases:
        assert all_finite(a) is _numpy(a)
    assert finite_terms(np.arange(4).reshape(2, 2), [1.0, np.nan]) is False
    assert finite_terms(np.zeros((0, 0)), np.zeros(0)) is True


def test_the_priors_of_a_run_and_the_guard() -> None:
    sm = make_smoother("oc", map_size=None)
    mapped: list[int] = []

    def check(_k: int, _result: Any) -> None:
        st = sm.state
        for prior in (st.prior, st.solve_prior()):
            if prior is None:
                continue
            assert prior.is_finite()
            if isinstance(prior, MappedPrior):
                w = prior.window
                assert _numpy(w.information, w.gradient, prior.gain)
                mapped.append(prior.gain.shape[0])

    Driver(small_stream(60, seed=2), sm).run(callback=check)
    assert mapped and max(mapped) >= 6
    st = sm.state.copy()
    assert isinstance(st.prior, MappedPrior)
    gain = st.prior.gain.copy()
    gain[-1, 0] = np.nan
    st.prior = MappedPrior(
        st.prior.window, st.prior.map_keys, st.prior.map_point, gain, st.prior.covariance,
        st.prior.map_estimates,
    )  # fmt: skip
    assert not st.prior.is_finite()
    with pytest.raises(SolverError, match="marginal prior is not finite here"):
        check_finite_state(st, "here", estimates=False)


def test_a_planted_bug_is_caught(monkeypatch: pytest.MonkeyPatch) -> None:
    """A scan that stops before the last row: the comparison above fails."""

    def short(M: np.ndarray) -> bool:
        return bool(np.isfinite(M[:-1]).all())

    monkeypatch.setattr(prior_kernels, "_finite_matrix", short)
    assert any(all_finite(a) is not _numpy(a) for a in _every_bad_entry((3, 3)))
