"""The window state's scans that skip the map: equal to the full scans after every update.

``WindowState.poses_oldest_first`` reads ``pose_order``, ``solve_layout`` takes the map and the
held-out landmarks out as sets, admission's newest pose time reads ``timestamps``, and
``split_leaving`` without a budget does not rank the map, and the map's conditional reuses its
map estimates and reads ``planar`` off the window's prior: each must give exactly what a scan
of every state (``kinds``, the map's landmarks included) gives, after accepted and after
rejected updates, on runs whose map grows.
"""

from __future__ import annotations

from typing import Any

import gtsam
import numpy as np
import pytest
from _streams import Driver, L, X, assert_same_snapshot, make_smoother, small_stream, snapshot

from swf_gtsam.errors import DuplicateKeyError, SolverError, TimestampError
from swf_gtsam.factors import BearingFactor, OdometryFactor
from swf_gtsam.window.map import split_leaving
from swf_gtsam.window.map_conditional import MappedPrior
from swf_gtsam.window.state import WindowState, check_finite_state


def _poses_by_scan(st: WindowState) -> list[int]:
    return sorted(
        (k for k, kind in st.kinds.items() if kind.is_pose), key=lambda k: (st.pose_order[k], k)
    )


def _points_by_scan(st: WindowState) -> list[int]:
    return sorted(
        k
        for k, kind in st.kinds.items()
        if not kind.is_pose and k not in st.held_out and k not in st.map_keys
    )


def _ranked_split(
    leaving: list[int], eligible: set[int], map_keys: set[int], last_seen: dict[int, int]
) -> tuple[list[int], list[int], list[int]]:
    """``split_leaving``'s ranking with a budget that pushes nothing out."""
    budget = len(leaving) + len(map_keys)
    return split_leaving(leaving, eligible, map_keys, last_seen, budget)


def _assert_scans(st: WindowState) -> None:
    poses = _poses_by_scan(st)
    assert st.poses_oldest_first() == poses
    layout = st.solve_layout()
    assert list(layout.keys) == poses + _points_by_scan(st)
    assert layout.kinds == tuple(st.kinds[k] for k in layout.keys)
    window_points = _points_by_scan(st)
    eligible = set(window_points[::2])
    got = split_leaving(window_points, eligible, st.map_keys, st.last_seen, None)
    assert got == _ranked_split(window_points, eligible, st.map_keys, st.last_seen)
    for prior in (st.prior, st.prior_free):
        if isinstance(prior, MappedPrior):
            assert prior.planar == all(k.planar for k in prior.kinds)
    for anchor in (True, False):
        wp = st.window_elimination(anchor=anchor)
        if wp is not None:
            by_scan = {k: wp.source.prior_estimates[k] for k in wp.map_keys}
            assert list(wp.map_estimates) == list(by_scan)
            assert all(wp.map_estimates[k] is by_scan[k] for k in by_scan)


@pytest.mark.parametrize("policy", ["std", "oc"])
def test_scans_equal_full_scans_as_the_map_grows(policy: str) -> None:
    sm = make_smoother(policy, map_size=None)
    driver = Driver(small_stream(90, seed=3), sm)
    sizes = []

    def check(_k: int, _result: Any) -> None:
        _assert_scans(sm.state)
        sizes.append(len(sm.state.map_keys))

    driver.run(callback=check)
    assert max(sizes) >= 4
    assert isinstance(sm.state.prior, MappedPrior)  # the map grew: the scans skipped something


def test_scans_after_rejected_updates() -> None:
    sm = make_smoother("oc", map_size=None)
    driver = Driver(small_stream(90, seed=3), sm)
    driver.run(70)
    assert sm.state.map_keys
    before = snapshot(sm)
    state_before = sm.state.copy()
    newest = max(sm.state.pose_order, key=lambda k: sm.state.pose_order[k])
    t_newest = sm.state.timestamps[newest]
    k = driver.k
    odo = OdometryFactor(X(k - 1), X(k), np.array([1.0, 0.0, 0.0]), np.eye(3) * 1e-2)
    # a duplicate key (a map landmark), then a timestamp that goes backwards
    map_key = min(sm.state.map_keys)
    with pytest.raises(DuplicateKeyError, match="as a map landmark"):
        sm.update([odo], {X(k): gtsam.Pose2(), map_key: gtsam.Point2(0.0, 0.0)}, {X(k): t_newest})
    with pytest.raises(TimestampError, match="goes backwards"):
        sm.update([odo], {X(k): gtsam.Pose2()}, {X(k): t_newest - 1.0})
    assert_same_snapshot(before, snapshot(sm))
    for name in ("pose_order", "map_keys", "kinds", "timestamps", "held_out", "last_seen"):
        assert getattr(sm.state, name) == getattr(state_before, name), name
    _assert_scans(sm.state)
    # an accepted update with a landmark that one bearing does not fix: held out
    newest_x = sm.state.estimate[newest]
    held = L(900)
    sm.update(
        [BearingFactor(newest, held, [0.2], [0.05])],
        {held: gtsam.Point2(newest_x[0] + 5.0, newest_x[1] + 1.0)},
    )
    assert held in sm.state.held_out and sm.state.map_keys
    _assert_scans(sm.state)
    assert held not in sm.state.solve_layout().keys
    driver.run()  # and it goes on as before
    _assert_scans(sm.state)


def test_check_finite_state_priors_only() -> None:
    sm = make_smoother("oc", map_size=None)
    Driver(small_stream(40, seed=2), sm).run()
    st = sm.state.copy()
    key = next(iter(st.estimate))
    st.estimate[key] = np.full_like(st.estimate[key], np.nan)
    with pytest.raises(SolverError, match="not finite"):
        check_finite_state(st, "here")
    check_finite_state(st, "here", estimates=False)  # the priors are finite
    assert st.prior is not None
    st2 = sm.state.copy()
    st2.prior = _non_finite(st2.prior)
    with pytest.raises(SolverError, match="marginal prior is not finite"):
        check_finite_state(st2, "here", estimates=False)


def _non_finite(prior: Any) -> Any:
    """A copy of a plain marginal prior with a NaN in its information."""
    from swf_gtsam.window.marginal_prior import MarginalPrior

    plain = MarginalPrior(
        keys=prior.keys,
        kinds=prior.kinds,
        information=prior.information.copy(),
        gradient=prior.gradient.copy(),
        expansion_point=dict(prior.expansion_point),
        prior_estimates=dict(prior.prior_estimates),
        constant=prior.constant,
    )
    plain.information[0, 0] = np.nan
    return plain
