"""Marginalization: what leaves the window and the new marginal prior it leaves behind.

After the solve the states that leave (:mod:`swf_gtsam.window.selection`) are folded into a
new prior: the factors on them and the old prior, linearized with residuals at the estimate
and Jacobians at the policy's points, and the leaving states eliminated by the Schur
complement (paper eq. 21-23, design page section 4). The kept states' prior estimates
``x_breve`` are those of the old prior, or the current estimate for states new to it.

With a map (``map_size``, design page section 9) a leaving landmark may go to the map
(:func:`~swf_gtsam.window.map.split_leaving`): it is folded like a leaving one but kept in
``x_R``; a map landmark beyond the budget is one more state of ``x_M`` (only the old prior has
it), so leaving for good needs no step of its own. The map is carried through the fold as
the conditional of :class:`~swf_gtsam.window.map_conditional.MappedPrior` (the fold eliminates
only the window's leaving states; the map's gain and covariance follow by low-rank terms,
:func:`~swf_gtsam.window.map_conditional.fold_map`) unless ``map_conditional.FACTORED_MAP`` is
off (the full prior, map block included, folded and eliminated every step).
"""

from __future__ import annotations

import enum
import itertools
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from swf_gtsam.factors.base import PlanarFactor, StateKind
from swf_gtsam.factors.gtsam_factor import is_anchoring
from swf_gtsam.factors.prior import PriorFactor
from swf_gtsam.window import map_conditional
from swf_gtsam.window.config import SmootherConfig
from swf_gtsam.window.fold_kernels import rows_touching
from swf_gtsam.window.groups import FactorGroup, GroupCache, group_factors
from swf_gtsam.window.gtsam_backend import is_absolute, pin_points_by_key
from swf_gtsam.window.invariant import InvariantFrame, InvariantPrior, fold_system, with_anchor
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.linear_system import (
    accumulate_row_subsets,
    accumulate_row_subsets_on,
    accumulate_subsets,
)
from swf_gtsam.window.map import WindowPrior, split_leaving
from swf_gtsam.window.marginal_prior import (
    MarginalPrior,
    schur_complement,
    schur_complement_leading,
)
from swf_gtsam.window.policies import LinearizationPolicy, policy_for
from swf_gtsam.window.selection import (
    expired_by_lag,
    landmarks_over_count,
    poses_over_count,
)
from swf_gtsam.window.solver import KeptRows, Solved
from swf_gtsam.window.state import WindowState

__all__ = ["leaving_states", "marginalize", "fold_priors", "fold", "fold_keys", "SolvedStates"]


@dataclass(frozen=True)
class SolvedStates:
    """States stacked on the solve's layout, and the mapping of all of them built on demand.

    ``x`` is ``layout``'s stacked array (:meth:`StateLayout.stack`); ``states()`` returns the
    mapping of every state the fold may ask for, equal to ``layout.unstack(x)`` on the keys
    of ``layout``. :meth:`on` stacks them onto a fold's layout by copying rows of ``x``
    (bitwise the stack of the mapping) and builds the mapping only for a layout with a key
    that ``layout`` lacks (a held-out or map landmark).
    """

    layout: StateLayout
    x: np.ndarray
    states: Callable[[], Mapping[int, np.ndarray]]

    def on(self, layout: StateLayout, rows: np.ndarray | None = None) -> np.ndarray:
        """``layout.stack(self.states())``; ``rows``: ``layout.rows_in(self.layout)`` if known."""
        if rows is None:
            rows = layout.rows_in(self.layout)
        return layout.stack(self.states()) if rows is None else layout.gather_rows(rows, self.x)


class _Unset(enum.Enum):
    """The type of :data:`_UNSET` (an argument not given, where None is a value)."""

    UNSET = enum.auto()


_UNSET = _Unset.UNSET


class _OnSolve(NamedTuple):
    """The solve's layout, its stacked estimate and, per column, the fold's column (-1: none)."""

    layout: StateLayout
    x_hat: np.ndarray
    column_map: np.ndarray


def _stack_pair(
    layout: StateLayout,
    first: Mapping[int, np.ndarray] | SolvedStates,
    second: Mapping[int, np.ndarray] | SolvedStates,
) -> tuple[np.ndarray, np.ndarray]:
    """``layout.stack`` of both (the rows looked up once when they share a layout)."""
    rows = None
    if (
        isinstance(first, SolvedStates)
        and isinstance(second, SolvedStates)
        and first.layout is second.layout
    ):
        rows = layout.rows_in(first.layout)
    return tuple(  # type: ignore[return-value]
        s.on(layout, rows) if isinstance(s, SolvedStates) else layout.stack(s)
        for s in (first, second)
    )


def _once(build: Callable[[], Mapping[int, np.ndarray]]) -> Callable[[], Mapping[int, np.ndarray]]:
    """``build`` called on the first call only; later calls return that result."""
    held: list[Mapping[int, np.ndarray]] = []

    def get() -> Mapping[int, np.ndarray]:
        if not held:
            held.append(build())
        return held[0]

    return get


def leaving_states(
    config: SmootherConfig, st: WindowState, layout: StateLayout | None = None
) -> tuple[list[int], list[int]]:
    """The states that leave the window now, and the landmarks that leave.

    The first list: the poses (oldest first), then the other timed states (rotations, vectors,
    biases: by their timestamps only, sorted by key). A held-out landmark whose observing pose
    leaves leaves with it.

    ``layout``: ``st.solve_layout()`` if known (the solve's: every active pose oldest first,
    then the other states of the solve), read instead of scanning every state (map included).
    """
    if layout is None:
        poses = st.poses_oldest_first()
        map_keys = st.map_keys
        landmarks = [k for k, kind in st.kinds.items() if k not in map_keys and kind.is_landmark]
    else:
        poses, landmarks = _poses_and_landmarks(st, layout)
    leave: set[int] = set()
    if config.lag is not None:
        leave.update(expired_by_lag(st.timestamps, config.lag))
    if config.max_poses is not None:
        leave.update(poses_over_count(poses, config.max_poses))
    if config.max_landmarks is not None:
        held_out = st.held_out
        candidates = [k for k in landmarks if k not in held_out] if held_out else landmarks
        # none leaves unless more than max_landmarks stay (landmarks_over_count's first test)
        if len(candidates) - len(leave.intersection(candidates)) > config.max_landmarks:
            with_prior = set(st.prior.keys) if st.prior is not None else set()
            leave.update(
                landmarks_over_count(
                    candidates,
                    st.last_seen,
                    st.entry_order,
                    with_prior,
                    leave,
                    config.max_landmarks,
                    config.min_old_landmarks,
                    config.old_landmark_rule,
                )
            )
    leaving_poses = [k for k in poses if k in leave]
    leaving_points: list[int] = []
    if len(leaving_poses) < len(leave):  # else every state that leaves is one of those poses
        leaving_poses += sorted(
            k
            for k in leave
            if k in st.kinds and not (st.kinds[k].is_pose or st.kinds[k].is_landmark)
        )
        leaving_points = sorted(k for k in landmarks if k in leave)
    for f in st.factors.values() if st.held_out else ():
        if any(k in leave for k in f.keys):
            for k in f.keys:
                if k in st.held_out and k not in leave:
                    leave.add(k)
                    leaving_points.append(k)
    return leaving_poses, leaving_points


def _poses_and_landmarks(st: WindowState, layout: StateLayout) -> tuple[list[int], list[int]]:
    """The active poses oldest first and the landmarks outside the map, from the solve's layout.

    The layout's keys are the poses oldest first, then its other states
    (:meth:`~swf_gtsam.window.state.WindowState.solve_layout`); the landmarks outside it and
    outside the map are the held-out ones. The landmarks come in another order than
    :attr:`WindowState.kinds`'s (every use of them sorts or counts).
    """
    keys = layout.keys
    n_poses, landmark_rows = layout.leading_poses_and_landmarks
    poses = list(keys[:n_poses])
    landmarks = [keys[i] for i in landmark_rows]
    if st.held_out:
        map_keys, all_kinds = st.map_keys, st.kinds
        landmarks += [
            k
            for k in st.held_out
            if k not in map_keys and (kind := all_kinds.get(k)) is not None and kind.is_landmark
        ]
    return poses, landmarks


def marginalize(
    config: SmootherConfig,
    policy: LinearizationPolicy,
    st: WindowState,
    solved: Solved | None = None,
    group_cache: GroupCache | None = None,
) -> tuple[list[int], KeptRows | None]:
    """Fold the leaving states into the prior, in place; the keys that left and the kept rows.

    ``solved``: :func:`~swf_gtsam.window.solver.optimize`'s window (None: grouped anew).
    The kept rows (:class:`KeptRows`) are the active factors as rows of the solve's groups,
    or None when they cannot be read off them. The keys that left are those marginalized for
    good; landmarks that went to the map are added to ``st.map_keys``.
    """
    leaving_poses, leaving_points = leaving_states(
        config, st, None if solved is None else solved.layout
    )
    to_map: list[int] = []
    evicted: list[int] = []
    if config.map_size != 0:
        to_map, leaving_points, evicted = split_leaving(
            leaving_points,
            {k for k in leaving_points if k not in st.held_out},
            st.map_keys,
            st.last_seen,
            config.map_size,
        )
        leaving_points = leaving_points + evicted
    x_m = leaving_poses + leaving_points
    if not x_m and not to_map:
        if solved is None:
            return [], None
        all_rows = [(g, np.ones(len(g.factors), dtype=bool)) for g in solved.groups]
        return [], KeptRows(all_rows, solved.layout, solved.x_hat)
    drop = set(x_m).union(to_map)
    if len(drop) == 1:  # the usual step (one pose leaves): a tuple's ``in`` is the cheaper test
        (gone,) = drop
        dropped_slots = [s for s, f in st.factors.items() if gone in f.keys]
    else:
        dropped_slots = [s for s, f in st.factors.items() if not drop.isdisjoint(f.keys)]
    dropped = [st.factors[s] for s in dropped_slots]
    # Jacobian points of the policy over the whole active window at the final estimate
    if solved is None:
        layout_all = st.solve_layout()
        groups = group_factors(st.solve_factors(), layout_all, group_cache)
        labels = policy.components(len(layout_all.keys), [g.node for g in groups])
        x_hat_all = layout_all.stack(st.estimate)
    else:
        layout_all, labels, x_hat_all, groups = solved
    # the dropped factors as rows of the solve's groups, if they are all there (a factor
    # on a held-out landmark is not)
    leaving = _leaving_rows(layout_all, drop)
    dropped_rows = [rows_touching(g.node, leaving) for g in groups]
    from_groups = list(zip(groups, dropped_rows, strict=True))
    counts = [np.count_nonzero(m) for m in dropped_rows]
    if sum(counts) != len(dropped):
        from_groups = []
    x_star_all = policy.jacobian_points(x_hat_all, st.solve_prior(), layout_all, labels)

    def all_points() -> dict[int, np.ndarray]:
        points = layout_all.unstack(x_star_all)
        for k in itertools.chain(st.held_out, st.map_keys):
            points[k] = st.estimate[k]
        return points

    points = SolvedStates(layout_all, x_star_all, _once(all_points))
    frame = policy.fold_frame(st, [*x_m, *to_map])  # inv: map-bound landmarks leave its centroid
    # absolute generic factors at PL's points under OC / inv (policy.at_absolute_points)
    absolute = _pl_points(policy, st, layout_all, x_hat_all, dropped)
    new_prior, free_prior = fold_priors(
        config,
        st,
        dropped,
        x_m,
        points,
        from_groups,
        frame,
        absolute_points=absolute,
        to_map=to_map,
        evicted=evicted,
        estimate=SolvedStates(layout_all, x_hat_all, lambda: st.estimate),
    )
    kept = None
    if from_groups:
        kept = KeptRows(  # the groups that keep a row (fewer rows dropped than it has)
            [(g, ~m) for (g, m), c in zip(from_groups, counts, strict=True) if c != m.size],
            layout_all,
            x_hat_all,
        )
    for s in dropped_slots:
        del st.factors[s]
    for k in x_m:
        st.leave(k)
    for k in to_map:
        st.map_keys.add(k)
        st.timestamps.pop(k, None)
        st.delta.pop(k, None)
    st.prior = new_prior
    st.prior_free = free_prior
    return x_m, kept


def _leaving_rows(layout: StateLayout, drop: set[int]) -> np.ndarray:
    """Per row of ``layout``, whether its state is in ``drop`` (states it lacks ignored)."""
    leaving = np.zeros(len(layout.keys), dtype=bool)
    try:  # the usual case: every leaving state is in the solve
        if len(drop) == 1:  # the usual step: the oldest pose, the solve's first state
            (gone,) = drop
            keys = layout.keys
            leaving[0 if keys and keys[0] == gone else layout.index[gone]] = True
        else:
            leaving[layout.nodes(np.fromiter(drop, dtype=np.int64, count=len(drop)))] = True
    except KeyError:
        leaving[[layout.index[k] for k in drop if k in layout.index]] = True
    return leaving


def _pl_points(
    policy: LinearizationPolicy,
    st: WindowState,
    layout_all: StateLayout,
    x_hat_all: np.ndarray,
    dropped: Sequence[PlanarFactor],
) -> dict[int, np.ndarray] | None:
    """PL's points by key for the absolute generic factors of a fold; None if none needed."""
    if not policy.relative_only or not any(getattr(f, "relative", None) is False for f in dropped):
        return None
    x_pl = policy_for("pl").jacobian_points(x_hat_all, st.solve_prior(), layout_all, None)
    points = layout_all.unstack(x_pl)
    for k in itertools.chain(st.held_out, st.map_keys):
        points[k] = st.estimate[k]
    return points


def fold_priors(
    config: SmootherConfig,
    st: WindowState,
    dropped: Sequence[PlanarFactor],
    x_m: Sequence[int],
    points: Mapping[int, np.ndarray] | SolvedStates,
    from_groups: Sequence[tuple[FactorGroup, np.ndarray]] = (),
    frame: InvariantFrame | None = None,
    *,
    absolute_points: Mapping[int, np.ndarray] | None = None,
    to_map: Sequence[int] = (),
    evicted: Sequence[int] = (),
    estimate: SolvedStates | None = None,
) -> tuple[MarginalPrior | None, MarginalPrior | None]:
    """The new prior and its anchor-free copy (no ``PriorFactor`` terms, design page 3).

    Both are Schur complements of ``x_m`` over the same dropped factors. When both priors
    have the same states (the usual case) every dropped factor is linearized once and each
    prior sums its own subset of them. Without ``anchor_free_prior`` only the anchored prior
    is built. ``from_groups``: the dropped factors as rows of the solve's groups (optional).
    ``frame``: the invariant coordinates of the new priors (policy ``inv``; None: additive).
    ``absolute_points``: the Jacobian points of absolute generic factors (OC / ``inv``: PL's).
    ``to_map``, ``evicted``: landmarks that join the map and map landmarks that leave for good
    (with :func:`carries_map`, the map is carried as a conditional, not folded).
    ``points`` and ``estimate`` (``st.estimate`` stacked on the solve's layout; None: stacked
    from ``st.estimate``) may be :class:`SolvedStates` (the same values, stacked by rows).
    """
    pin: dict[str, Any] = {"absolute_points": absolute_points, "estimate": estimate}
    old_with, old_free = st.prior, st.prior_free
    maps: tuple[WindowPrior | None, WindowPrior | None] | None = None
    if carries_map(config, st, to_map, frame):
        maps = (st.window_elimination(), st.window_elimination(anchor=False))
        old_with, old_free = (
            old if wp is None else wp.prior
            for old, wp in zip((old_with, old_free), maps, strict=True)
        )
    map_args: dict[str, Any] = {"to_map": frozenset(to_map), "evicted": frozenset(evicted)}
    if maps is not None:  # st.solve_prior(), read off the elimination just made
        map_args["chain"] = st.prior if maps[0] is None else maps[0].prior
    keys_with = fold_keys(dropped, old_with, x_m)
    chart = policy_for(config.linearization).prior_chart_at_estimate
    if frame is not None:
        keys_with = with_anchor(keys_with, frame)
    if not config.anchor_free_prior:
        folded = fold(
            st, keys_with, dropped, points, [(None, old_with)], from_groups, frame,
            chart_at_estimate=chart, maps=None if maps is None else maps[:1], **map_args,
            **pin,
        )  # fmt: skip
        return folded[0], None
    others = [f for f in dropped if not is_anchoring(f)]
    keys_free = fold_keys(others, old_free, x_m)
    if frame is not None:
        keys_free = with_anchor(keys_free, frame)
    if keys_with == keys_free:
        anchored, free = fold(
            st,
            keys_with,
            dropped,
            points,
            [(None, old_with), (PriorFactor, old_free)],
            from_groups,
            frame,
            chart_at_estimate=chart,
            maps=maps,
            **map_args,
            **pin,
        )
        return anchored, free
    return (
        fold(
            st,
            keys_with,
            dropped,
            points,
            [(None, old_with)],
            frame=frame,
            chart_at_estimate=chart,
            maps=None if maps is None else maps[:1],
            **map_args,
            **pin,
        )[0],
        fold(
            st,
            keys_free,
            others,
            points,
            [(None, old_free)],
            frame=frame,
            chart_at_estimate=chart,
            maps=None if maps is None else maps[1:],
            **map_args,
            **pin,
        )[0],
    )


def carries_map(
    config: SmootherConfig, st: WindowState, to_map: Sequence[int], frame: InvariantFrame | None
) -> bool:
    """Whether the fold carries the map as a conditional (``map_conditional.fold_map``).

    With a map (or landmarks joining it), planar priors in the additive chart (not ``inv``)
    and ``map_conditional.FACTORED_MAP`` on; otherwise the full prior is folded.
    """
    if not map_conditional.FACTORED_MAP or frame is not None or config.map_size == 0:
        return False
    if not st.map_keys and not to_map:
        return False
    priors = [p for p in (st.prior, st.prior_free) if p is not None]
    if any(isinstance(p, InvariantPrior) or not p.planar for p in priors):
        return False
    # every map landmark's kind looked up (a KeyError for one without a state, as before)
    kinds = set(map(st.kinds.__getitem__, itertools.chain(st.map_keys, to_map)))
    return kinds <= {StateKind.POINT}


def fold(
    st: WindowState,
    keys: tuple[tuple[int, ...], tuple[int, ...]],
    dropped: Sequence[PlanarFactor],
    points: Mapping[int, np.ndarray] | SolvedStates,
    outputs: Sequence[tuple[type[PlanarFactor] | None, MarginalPrior | None]],
    from_groups: Sequence[tuple[FactorGroup, np.ndarray]] = (),
    frame: InvariantFrame | None = None,
    *,
    chart_at_estimate: bool = True,
    absolute_points: Mapping[int, np.ndarray] | None = None,
    maps: Sequence[WindowPrior | None] | None = None,
    to_map: frozenset[int] = frozenset(),
    evicted: frozenset[int] = frozenset(),
    estimate: SolvedStates | None = None,
    chain: MarginalPrior | None | _Unset = _UNSET,
) -> list[MarginalPrior]:
    """Schur complements of the states ``keys[0]`` onto ``keys[1]`` (paper eq. 21-23).

    ``chart_at_estimate``: the policy's point for the old prior's chart derivative (states
    that are not planar, :meth:`MarginalPrior.add_to`).

    One prior per ``(excluded factor type, old prior)`` of ``outputs``: the dropped factors
    (less those of the excluded type) and the old prior, linearized with residuals at the
    estimate and Jacobians at ``points``. Prior estimates of kept states come from the
    anchored chain (``st.prior``) if it has them, else from the current estimate.
    With a ``frame`` (policy ``inv``) the system is moved into the invariant coordinates of
    that frame, the old prior re-anchored (:func:`~swf_gtsam.window.invariant.fold_system`),
    and the priors are :class:`~swf_gtsam.window.invariant.InvariantPrior` s.
    ``absolute_points``: the Jacobian points of absolute generic groups (OC / ``inv``: PL's,
    :meth:`~swf_gtsam.window.policies.LinearizationPolicy.at_absolute_points`).
    An excluded type ``PriorFactor`` stands for every anchoring prior (:func:`is_anchoring`).
    With ``maps`` (one per output: the old prior's map eliminated, or None) the old priors are
    the window's priors and the map is carried as a conditional
    (:func:`~swf_gtsam.window.map_conditional.fold_map`, landmarks ``to_map`` join it, map
    landmarks ``evicted`` leave it).
    ``points`` and ``estimate`` (``st.estimate``; None: read from it) may be
    :class:`SolvedStates` (stacked on the fold's layout by rows, the same values).
    ``chain``: the prior whose ``x_breve`` the kept states take (default: ``st.prior``, with
    ``maps`` ``st.solve_prior()``), when the caller has it.
    """
    x_m_here, x_r = keys
    kinds = st.kinds
    layout = StateLayout(x_m_here + x_r, tuple(kinds[k] for k in x_m_here + x_r))
    picks = [(g, rows) for g, rows in from_groups if np.count_nonzero(rows)]
    groups = [g for g, _ in picks] if picks else group_factors(list(dropped), layout)
    if absolute_points is not None:
        groups = [pin_points_by_key(g, absolute_points) if is_absolute(g) else g for g in groups]
        picks = [(g, rows) for g, (_, rows) in zip(groups, picks, strict=False)]
    masks = [
        [excluded is None or not _excluded(g, excluded) for g in groups] for excluded, _ in outputs
    ]
    systems, on_solve = None, None
    if (
        picks
        and absolute_points is None
        and isinstance(estimate, SolvedStates)
        and isinstance(points, SolvedStates)
        and estimate.layout is points.layout
    ):
        # the rows linearized on the solve's layout and summed into the fold's columns: the
        # points are not restacked on the fold's layout (bitwise the same sums)
        on_solve = _OnSolve(points.layout, estimate.x, layout.columns_in(points.layout))
        systems = accumulate_row_subsets_on(
            picks, on_solve.layout, on_solve.column_map, layout.size, estimate.x, points.x,
            masks, local=False,
        )  # fmt: skip
        if systems is None:
            on_solve = None
    x_hat: np.ndarray | None = None
    if systems is None:
        x_hat, x_star = _stack_pair(layout, st.estimate if estimate is None else estimate, points)
        systems = (
            accumulate_row_subsets(picks, layout, x_hat, x_star, masks, local=False)
            if picks
            else accumulate_subsets(groups, layout, x_hat, x_star, masks, local=False)
        )

    def stacked() -> np.ndarray:
        """The estimate on the fold's layout (stacked once, when a step needs it)."""
        nonlocal x_hat
        if x_hat is None:
            if isinstance(estimate, SolvedStates):
                x_hat = estimate.on(layout)
            else:
                x_hat = layout.stack(st.estimate if estimate is None else estimate)
        return x_hat

    n_m = layout.start(len(x_m_here))
    prior_estimates = {}
    if chain is _UNSET:  # the anchored chain's x_breve
        chain = st.prior if maps is None else st.solve_prior()
    held = {} if chain is None else chain.prior_estimates
    for k in x_r:
        prior_estimates[k] = held[k] if k in held else st.estimate[k].copy()
    out = []
    for i, ((H, g, error), (_, old)) in enumerate(zip(systems, outputs, strict=True)):
        prior_type: type[MarginalPrior] = MarginalPrior
        extra: dict[str, object] = {}
        old_terms = None  # the old prior's columns here and its difference (fold_map)
        if frame is not None:
            H, g, old_cost = fold_system(H, g, old, layout, stacked(), frame)
            error += old_cost
            prior_type, extra = (
                InvariantPrior,
                {
                    "anchor": frame.anchor,
                    "centre": frame.centre,
                    "departed": frame.departed,
                },
            )
        elif old is not None:
            cost = None
            if on_solve is not None and maps is None:
                cost = old.add_to_mapped(H, g, *on_solve, local=False)
            elif on_solve is not None:  # and its columns here and difference for fold_map
                added = old.add_to_mapped_delta(H, g, *on_solve, local=False)
                if added is not None:
                    cost, cols, delta = added
                    old_terms = (cols, delta)
            if cost is None:
                cost = old.add_to(
                    H, g, layout, stacked(), local=False, chart_at_estimate=chart_at_estimate
                )
            error += cost
        if maps is not None:
            out.append(
                map_conditional.fold_map(
                    H,
                    g,
                    layout,
                    len(x_m_here),
                    maps[i],
                    to_map,
                    evicted,
                    st.estimate,
                    prior_estimates,
                    error,
                    old_terms=old_terms,
                    x_hat=x_hat,
                )  # fmt: skip
            )
            continue
        if n_m:
            A_p, b_p, dc, _, _ = schur_complement_leading(H, g, n_m, with_covariance=False)
        else:
            A_p, b_p, dc = schur_complement(H, g, slice(n_m, layout.size), slice(0, n_m))
        out.append(
            prior_type(
                keys=x_r,
                kinds=layout.kinds[len(x_m_here) :],
                information=A_p,
                gradient=b_p,
                expansion_point={k: st.estimate[k].copy() for k in x_r},
                prior_estimates=dict(prior_estimates),
                constant=error + dc,
                **extra,  # type: ignore[arg-type]
            )
        )
    return out


def _excluded(group: FactorGroup, excluded: type[PlanarFactor]) -> bool:
    """Whether ``group`` is of the ``excluded`` type (``PriorFactor``: any anchoring prior)."""
    if issubclass(group.cls, excluded):
        return True
    return excluded is PriorFactor and is_anchoring(group.factors[0])


def fold_keys(
    dropped: Sequence[PlanarFactor], old: MarginalPrior | None, x_m: Sequence[int]
) -> tuple[tuple[int, ...], tuple[int, ...]]:
    """The leaving states a fold eliminates and the states it keeps, in first-seen order."""
    involved = [k for f in dropped for k in f.keys]
    if old is not None:
        involved += old.keys
    first_seen = dict.fromkeys(involved)
    x_m_here = tuple(k for k in x_m if k in first_seen)
    for k in x_m_here:
        first_seen.pop(k, None)  # the others stay in first-seen order
    return x_m_here, tuple(first_seen)
