"""The window covariance's Hessian-only path: bitwise the ``H`` of the full accumulation.

``WindowDiagnostics.kept_system`` sums only ``H = sum J^T J`` and the prior's ``A``
(:func:`accumulate_rows_hessian`, :meth:`MarginalPrior.add_hessian_to`); these tests check,
per policy and with and without map landmarks, that every entry equals the ``H`` of the full
path (:func:`accumulate_rows`, :meth:`MarginalPrior.add_to`, the window grouped anew).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from _streams import Driver, make_smoother, small_stream

from swf_gtsam.window.diagnostics import WindowDiagnostics
from swf_gtsam.window.linear_system import accumulate_rows, accumulate_rows_hessian
from swf_gtsam.window.policies import policy_for

POLICIES = ["std", "pl", "oc", "inv"]
MAPS: list[dict[str, Any]] = [{}, {"map_size": None}]


def _steps(policy: str, kw: dict[str, Any], n_steps: int = 60):  # type: ignore[no-untyped-def]
    """The smoother after each update that left kept rows."""
    stream = small_stream(n_steps, seed=3)
    d = Driver(stream, make_smoother(policy, **kw))
    for step in stream.steps:
        d.step(step)
        if d.smoother.kept_rows is not None:
            yield d.smoother


@pytest.mark.parametrize("kw", MAPS, ids=["window", "map"])
@pytest.mark.parametrize("policy", POLICIES)
def test_row_hessian_is_bitwise_the_full_accumulations_h(policy: str, kw: dict[str, Any]) -> None:
    """On each update's kept rows, at ``x*`` equal to and apart from ``x_hat``, all columns
    and the window's columns only."""
    rng = np.random.default_rng(0)
    checked = 0
    for sm in _steps(policy, kw):
        kept = sm.kept_rows
        x_hat = kept.x_hat
        assert x_hat is not None
        x_star = x_hat + 1e-3 * rng.standard_normal(x_hat.shape)
        window = WindowDiagnostics(policy_for(policy), sm.state, None, kept).layout
        in_solve = kept.layout.nodes(np.array(window.keys, dtype=np.int64))
        for star in (x_hat, x_star):
            for local in (True, False):
                full = accumulate_rows(kept.rows, kept.layout, x_hat, star, local=local)
                H = accumulate_rows_hessian(kept.rows, kept.layout, x_hat, star, local=local)
                assert full is not None and H is not None
                assert np.array_equal(H, full[0])
                assert np.abs(H).max() > 0
        cols = kept.layout.row_columns(in_solve)
        full = accumulate_rows(kept.rows, kept.layout, x_hat, x_star, local=True, columns=cols)
        H = accumulate_rows_hessian(kept.rows, kept.layout, x_hat, x_star, local=True, columns=cols)
        assert (H is None) == (full is None)
        if full is not None:
            assert np.array_equal(H, full[0])
        checked += 1
    assert checked >= 20


@pytest.mark.parametrize("kw", MAPS, ids=["window", "map"])
@pytest.mark.parametrize("policy", POLICIES)
def test_prior_hessian_is_bitwise_add_tos_h(policy: str, kw: dict[str, Any]) -> None:
    """The solve prior's ``add_hessian_to`` writes the ``H`` of ``add_to`` into a filled ``H``."""
    rng = np.random.default_rng(1)
    unit = policy_for(policy)
    checked = 0
    for sm in _steps(policy, kw):
        st = sm.state
        prior = st.solve_prior()
        if prior is None or not prior.keys:
            continue
        layout = WindowDiagnostics(unit, st, None, sm.kept_rows).layout
        x_hat = layout.stack(st.estimate)
        start = rng.standard_normal((layout.size, layout.size))
        for local in (True, False):
            H_full, g = start.copy(), np.zeros(layout.size)
            prior.add_to(
                H_full, g, layout, x_hat, local=local,
                chart_at_estimate=unit.prior_chart_at_estimate,
            )  # fmt: skip
            H = start.copy()
            prior.add_hessian_to(
                H, layout, x_hat, local=local, chart_at_estimate=unit.prior_chart_at_estimate
            )
            assert np.array_equal(H, H_full)
            assert not np.array_equal(H, start)
        checked += 1
    assert checked >= 20


@pytest.mark.parametrize("kw", MAPS, ids=["window", "map"])
@pytest.mark.parametrize("policy", POLICIES)
def test_covariance_system_is_bitwise_the_window_grouped_anew(
    policy: str, kw: dict[str, Any]
) -> None:
    """The anchored system the covariances use (from the kept rows where the policy allows)
    has bitwise the ``H`` and ``x*`` of the window grouped anew (with its gradient), and so
    the same covariances (map landmarks included)."""
    unit = policy_for(policy)
    checked = 0
    for sm in _steps(policy, kw):
        st = sm.state
        from_kept = WindowDiagnostics(unit, st, None, sm.kept_rows)
        anew = WindowDiagnostics(unit, st, None, None)
        reused = from_kept.system(anchor=True)
        fresh = anew.system(anchor=True)
        if policy == "inv":  # its own increments: the system is built by its chart
            assert from_kept.kept_system() is None
        else:
            assert from_kept.kept_system() is not None and reused.g is None
        assert fresh.g is not None
        assert reused.layout.keys == fresh.layout.keys
        assert np.array_equal(reused.H, fresh.H)
        assert np.array_equal(reused.x_star, fresh.x_star)
        keys = [k for k in sm.active_keys() if k not in sm.held_out_keys()]
        keys += sorted(st.map_keys)
        a, b = from_kept.covariances(keys), anew.covariances(keys)
        assert all(np.array_equal(a[k], b[k]) for k in keys)
        checked += 1
    assert checked >= 20
    if kw:
        assert st.map_keys  # the map case did put landmarks in the map
