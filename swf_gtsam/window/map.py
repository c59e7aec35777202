"""Map landmarks: landmarks that leave the window but stay states, held only by the prior.

Design page section 9. A landmark that today's rules (cap, old-landmark rule, time lag) would
marginalize instead stays a state of the marginal prior (a *map landmark*, "dormant"): its
factors with the leaving poses are folded into the prior exactly as before, but it is kept in
``x_R`` instead of ``x_M``. No active factor touches a map landmark, so within a step the prior is
the only term on it and, the prior being quadratic, its block can be eliminated exactly before
the window is solved and its estimate recovered after (this module):

- :func:`split_leaving`: which leaving landmarks go to the map and which leave for good under a
  budget ``map_size`` (the least recently seen beyond the budget leave for good);
- :func:`eliminate_map`: the window's prior, the Schur complement of the map landmarks' columns
  of the full prior (same expansion point, reduced constant), and the gain to recover them;
- :func:`back_substitute`: ``dx_d = -A_dd^-1 (b_d + A_dw dx_w)`` in the prior's global additive
  coordinates (heading wrapped), the map landmarks' estimates at the window's estimate;
- :func:`map_covariances`: their marginal covariance, ``A_dd^-1 + G Sigma_w G^T`` with
  ``G = A_dd^-1 A_dw T`` (``T``: global from local increments of the window states, design
  page section 6) and ``Sigma_w`` the window's covariance: the block of the inverse of the
  full (window + prior) Hessian.

A map landmark leaves for good (is marginalized out of the prior) as one more state of ``x_M``
of the next fold: the fold is a Schur complement of the old prior too, so no separate step is
needed.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Callable, Collection, Mapping, Sequence

import numpy as np

from swf_gtsam.errors import ConfigurationError
from swf_gtsam.window.dense import cholesky_solve
from swf_gtsam.window.map_conditional import MappedPrior, WindowPrior
from swf_gtsam.window.marginal_prior import MarginalPrior, schur_complement_with_gain

__all__ = [
    "MapSize",
    "parse_map_size",
    "split_leaving",
    "WindowPrior",
    "eliminate_map",
    "back_substitute",
    "map_covariances",
]

#: ``0``: no map (the paper's window, today's behaviour); ``None``: no limit; ``n``: at most n.
MapSize = int | None


def parse_map_size(value: object) -> MapSize:
    """``map_size`` from an int >= 0, ``None`` or ``"all"``; ``ConfigurationError`` otherwise."""
    if value is None or (isinstance(value, str) and value.strip().lower() in ("all", "none")):
        return None
    if isinstance(value, str):
        try:
            value = int(value)
        except ValueError:
            pass
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 0:
        raise ConfigurationError(f"map_size must be an integer >= 0, None or 'all', got {value!r}")
    return int(value)


def split_leaving(
    leaving: Sequence[int],
    eligible: Collection[int],
    map_keys: Collection[int],
    last_seen: Mapping[int, int],
    map_size: MapSize,
) -> tuple[list[int], list[int], list[int]]:
    """Which leaving landmarks go to the map and which landmarks leave for good.

    Args:
        leaving: the landmarks today's rules marginalize, in their order.
        eligible: those of ``leaving`` that may go to the map (the smoother passes the ones in
            the solve: a held-out landmark is not fixed by its measurements and leaves for good).
        map_keys: the current map landmarks.
        last_seen: sequence number of every landmark's newest observation.
        map_size: the budget (``None``: no limit).

    Returns:
        ``(to_map, for_good, evicted)``: leaving landmarks that go to the map, leaving
        landmarks marginalized for good (both in the order of ``leaving``), and map landmarks
        marginalized for good (ascending). Beyond the budget the least recently seen of the map
        and the eligible leaving landmarks leave for good (ties: lowest key first).
    """
    if map_size == 0:
        return [], list(leaving), []
    if map_size is None:  # no budget: nothing is pushed out, no need to rank the map
        return [k for k in leaving if k in eligible], [k for k in leaving if k not in eligible], []
    candidates = sorted(
        [k for k in leaving if k in eligible] + list(map_keys), key=lambda k: (last_seen[k], k)
    )
    excess = 0 if map_size is None else max(len(candidates) - map_size, 0)
    out = set(candidates[:excess])
    to_map = [k for k in leaving if k in eligible and k not in out]
    for_good = [k for k in leaving if k not in eligible or k in out]
    evicted = sorted(k for k in map_keys if k in out)
    return to_map, for_good, evicted


def eliminate_map(prior: MarginalPrior, map_keys: Collection[int]) -> WindowPrior:
    """Eliminate the map landmarks' columns of ``prior`` (Schur complement, exact).

    ``c + b^T dx + 0.5 dx^T A dx`` minimised over the map block ``d`` (``dx = x - x_lin``,
    global additive error state) is ``c - 0.5 b_d^T A_dd^-1 b_d + b_w'^T dx_w + 0.5 dx_w^T A_w'
    dx_w`` with ``A_w' = A_ww - A_wd A_dd^-1 A_dw`` and ``b_w' = b_w - A_wd A_dd^-1 b_d``: a prior
    on the window states with the same expansion point and prior estimates. Map landmarks that
    are not states of ``prior`` are ignored.
    """
    in_map = frozenset(map_keys)
    if isinstance(prior, MappedPrior):
        return prior.eliminated(in_map)
    offsets = np.array(list(itertools.accumulate(prior.dims, initial=0)), dtype=np.int64)
    is_map = np.fromiter((k in in_map for k in prior.keys), bool, len(prior.keys))
    at = np.flatnonzero(is_map)
    # the map landmarks' columns by key, the other states' in prior order
    positions = at[np.argsort(np.array(prior.keys, dtype=np.uint64)[at], kind="stable")]
    dormant = tuple(prior.keys[i] for i in positions.tolist())
    lens = np.diff(offsets)[positions]
    drop = np.repeat(offsets[positions] - np.cumsum(lens) + lens, lens) + np.arange(lens.sum())
    kept = np.flatnonzero(~is_map).tolist()
    keep = np.flatnonzero(~np.repeat(is_map, np.diff(offsets)))
    A_w, b_w, dc, gain = schur_complement_with_gain(prior.information, prior.gradient, keep, drop)
    window_keys = tuple(prior.keys[i] for i in kept)
    reduced = dataclasses.replace(  # keeps the prior's type and chart (e.g. InvariantPrior)
        prior,
        keys=window_keys,
        kinds=tuple(prior.kinds[i] for i in kept),
        information=A_w,
        gradient=b_w,
        expansion_point={k: prior.expansion_point[k] for k in window_keys},
        prior_estimates={k: prior.prior_estimates[k] for k in window_keys},
        constant=prior.constant + dc,
    )
    point = (
        np.concatenate([np.asarray(prior.expansion_point[k], dtype=float) for k in dormant])
        if dormant
        else np.zeros(0)
    )
    return WindowPrior(
        prior,
        dormant,
        reduced,
        point,
        gain,
        prior.information[np.ix_(drop, drop)].copy(),
        in_map,
    )


def back_substitute(
    window_prior: WindowPrior,
    estimate: Mapping[int, np.ndarray],
    dx_w: np.ndarray | None = None,
) -> dict[int, np.ndarray]:
    """The map landmarks' estimates that minimise the prior given the window's ``estimate``.

    ``x_d = x_lin_d + dx_d``, ``dx_d = -A_dd^-1 (b_d + A_dw dx_w)`` with ``dx_w`` the window
    states' ``x_hat - x_lin`` in the global additive error state (heading wrapped).
    ``dx_w``: ``window_prior.prior.delta(estimate)``, if the caller has it.
    """
    wp = window_prior
    if not wp.map_keys:
        return {}
    if dx_w is None:
        dx_w = wp.prior.delta(estimate)
    dx_d = -(wp.gain[:, -1] + wp.gain[:, :-1] @ dx_w)
    x_d = wp.source.retract_points(wp.map_keys, dx_d, estimate)
    return dict(zip(wp.map_keys, x_d.reshape(-1, 2), strict=True))  # rows: one array each


def map_covariances(
    window_prior: WindowPrior,
    estimate: Mapping[int, np.ndarray],
    keys: Sequence[int],
    window_covariance_times: Callable[[np.ndarray], np.ndarray],
    lever: np.ndarray | None = None,
) -> dict[int, np.ndarray]:
    """Marginal covariances of map landmarks under the full (window + prior) Hessian.

    Eliminating ``d`` last: ``Sigma_d = A_dd^-1 + G Sigma_w G^T``, ``G = A_dd^-1 A_dw T`` with
    ``T`` the prior's window states' global-from-local Jacobian at ``estimate`` (a map landmark
    is a point: its local and global increments agree).

    Args:
        window_prior: from :func:`eliminate_map`.
        estimate: the current estimate (window states).
        keys: map landmarks wanted.
        window_covariance_times: ``R -> Sigma_w R`` with ``Sigma_w`` the window's covariance
            (inverse of its Hessian, reduced prior included, local increments) restricted to
            the window prior's states, in the prior's order.
        lever: ``(2m, n_w)``, for a prior whose landmark error is not the additive one: the
            additive error of the wanted map landmarks per window increment at fixed prior
            coordinates (policy ``inv``: ``J (p_L - c)`` on the anchor's heading), so that
            ``dp_d = -(G - lever) dx_w + noise``.
    """
    wp = window_prior
    if not keys:
        return {}
    index = {k: i for i, k in enumerate(wp.map_keys)}
    rows = np.array([2 * index[k] + j for k in keys for j in range(2)], dtype=np.int64)
    G = None
    if wp.prior.keys:
        G = wp.gain[rows, :-1] @ wp.prior.global_D_local(estimate)
        if lever is not None:
            G = G - lever
    if wp.map_information is None:  # the map's conditional: only the diagonal blocks
        blocks = wp.covariance.diagonal_blocks([index[k] for k in keys])
        if G is not None:
            S = window_covariance_times(G.T)  # (n_w, 2m)
            m = len(keys)
            blocks = blocks + np.einsum("lir,rlj->lij", G.reshape(m, 2, -1), S.reshape(-1, m, 2))
        return {k: 0.5 * (b + b.T) for k, b in zip(keys, blocks, strict=True)}
    unit = np.zeros((wp.map_information.shape[0], rows.size))
    unit[rows, np.arange(rows.size)] = 1.0
    cov = cholesky_solve(wp.map_information, unit)[rows]
    if G is not None:
        cov = cov + G @ window_covariance_times(G.T)
    out = {}
    for i, k in enumerate(keys):
        block = cov[2 * i : 2 * i + 2, 2 * i : 2 * i + 2]
        out[k] = 0.5 * (block + block.T)
    return out
