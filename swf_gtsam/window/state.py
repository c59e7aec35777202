"""The window's state: what an update may change, and its transaction (commit / roll back).

:class:`WindowState` holds the active states (estimates, kinds, timestamps), the active factors
by index, the marginal priors and the bookkeeping the selection rules read. An update works
on :meth:`WindowState.begin`'s copy and ends with :meth:`~WindowState.commit` or
:meth:`~WindowState.rollback`, so a failed update leaves the smoother exactly as it was.
The checkpoint module stores and restores a :class:`WindowState` field by field.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from swf_gtsam.errors import SolverError
from swf_gtsam.factors.base import PlanarFactor, StateKind, key_name
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.map import WindowPrior, eliminate_map
from swf_gtsam.window.marginal_prior import MarginalPrior
from swf_gtsam.window.staged import StagedMap

__all__ = ["WindowState", "check_finite_state"]


@dataclass
class WindowState:
    """Everything an update may change.

    The window's maps are copied for the transaction, the run-long ones staged (:meth:`begin`).

    Attributes:
        estimate, kinds, timestamps: the active states (held-out landmarks included).
        factors: the active factors by index (``factorsToRemove``), in insertion order.
        next_slot: the index of the next factor.
        prior, prior_free: the marginal prior and its anchor-free copy (or None).
        marginalized: kind of every state that left (and was not re-admitted).
        tracks: per landmark key, how many times it was re-admitted.
        held_out: landmarks whose measurements do not fix them yet (not in the solve).
        last_seen, entry_order: update number of a landmark's last factor / its value.
        pose_order: ``(timestamp or update number, update number)`` of each pose.
        sequence: the number of the last update.
        delta: the last solver step per active key (local increments).
        map_keys: map landmarks (design page section 9): states of the prior (in ``estimate``
            and ``kinds``) that no active factor touches, outside the solve.
        window_prior, window_prior_free: derived: the priors with the map block eliminated
            (:meth:`window_elimination`), kept while the prior and the map stay the same.
    """

    estimate: dict[int, np.ndarray] = field(default_factory=dict)
    kinds: dict[int, StateKind] = field(default_factory=dict)
    timestamps: dict[int, float] = field(default_factory=dict)
    factors: dict[int, PlanarFactor] = field(default_factory=dict)
    next_slot: int = 0
    prior: MarginalPrior | None = None
    prior_free: MarginalPrior | None = None
    # these two grow with the run: shared by an update's working state, writes staged
    marginalized: StagedMap[int, StateKind] = field(default_factory=StagedMap)
    tracks: StagedMap[int, int] = field(default_factory=StagedMap)
    held_out: set[int] = field(default_factory=set)
    last_seen: dict[int, int] = field(default_factory=dict)
    entry_order: dict[int, int] = field(default_factory=dict)
    pose_order: dict[int, tuple[float, int]] = field(default_factory=dict)
    sequence: int = 0
    delta: dict[int, np.ndarray] = field(default_factory=dict)
    map_keys: set[int] = field(default_factory=set)
    window_prior: WindowPrior | None = None
    window_prior_free: WindowPrior | None = None

    def copy(self) -> WindowState:
        """An independent copy."""
        return self._with(self.marginalized.copy(), self.tracks.copy())

    def begin(self) -> WindowState:
        """The working state of an update; end it with :meth:`commit` or :meth:`rollback`.

        The window's maps are copied, the run-long maps (:class:`StagedMap`) shared, so that
        an update costs O(window), not O(history).
        """
        assert not self.marginalized.pending and not self.tracks.pending
        return self._with(self.marginalized, self.tracks)

    def commit(self) -> None:
        """Apply the update's staged writes (the update succeeded)."""
        self.marginalized.commit()
        self.tracks.commit()

    def rollback(self) -> None:
        """Drop the update's staged writes (the update failed)."""
        self.marginalized.rollback()
        self.tracks.rollback()

    def _with(
        self, marginalized: StagedMap[int, StateKind], tracks: StagedMap[int, int]
    ) -> WindowState:
        return WindowState(
            estimate=dict(self.estimate),
            kinds=dict(self.kinds),
            timestamps=dict(self.timestamps),
            factors=dict(self.factors),
            next_slot=self.next_slot,
            prior=self.prior,
            prior_free=self.prior_free,
            marginalized=marginalized,
            tracks=tracks,
            held_out=set(self.held_out),
            last_seen=dict(self.last_seen),
            entry_order=dict(self.entry_order),
            pose_order=dict(self.pose_order),
            sequence=self.sequence,
            delta=dict(self.delta),
            map_keys=set(self.map_keys),
            window_prior=self.window_prior,
            window_prior_free=self.window_prior_free,
        )

    def leave(self, key: int) -> None:
        """The state ``key`` leaves the window for good, in place.

        It is recorded in :attr:`marginalized` (a landmark may come back with a new value as a
        new track) and removed from every other map.
        """
        self.marginalized[key] = self.kinds.pop(key)
        self.estimate.pop(key)
        self.timestamps.pop(key, None)
        self.pose_order.pop(key, None)
        self.last_seen.pop(key, None)
        self.entry_order.pop(key, None)
        self.held_out.discard(key)
        self.delta.pop(key, None)
        self.map_keys.discard(key)

    # -- what the solve sees ---------------------------------------------------------------

    def poses_oldest_first(self) -> list[int]:
        """The active poses by ``pose_order`` (then key).

        Read from ``pose_order``, which holds every active pose (admission writes it with the
        pose's kind, :meth:`leave` removes it), so that the map's landmarks are not scanned.
        """
        kinds = self.kinds
        # sorted as ``(order[k], k)`` pairs: the same comparisons as a key function, no calls
        ranked = [
            (at, k) for k, at in self.pose_order.items() if (kind := kinds.get(k)) is not None
            and kind.is_pose
        ]  # fmt: skip
        ranked.sort()
        return [k for _, k in ranked]

    def solve_layout(self) -> StateLayout:
        """The states of the solve: poses oldest first, then the others (landmarks) by key.

        Held-out landmarks and map landmarks are not in the solve (taken out as sets first:
        the map may hold many more landmarks than the window).
        """
        kinds = self.kinds
        points = sorted(
            k for k in kinds.keys() - self.map_keys - self.held_out if not kinds[k].is_pose
        )
        keys = (*self.poses_oldest_first(), *points)
        return StateLayout(keys, tuple(map(kinds.__getitem__, keys)))

    def solve_layout_after(
        self, previous: StateLayout, added: int
    ) -> tuple[StateLayout, list[int]] | None:
        """:meth:`solve_layout` read off an earlier solve's layout, and the rows it kept.

        For a window whose solve states are those of ``previous`` still in the solve plus the
        pose ``added`` (an odometry-only step after a solve: the fold since removed states or
        moved them to the map, nothing else entered). The kept states keep their order (poses
        oldest first, then the others by key) and ``added`` follows the poses. The rows: per
        state of the result its row in ``previous`` (-1 for ``added``). None when the layout
        cannot be read off: ``added`` is not a pose newer (``pose_order``, then key) than
        every kept pose, or the solve holds a state neither in ``previous`` nor ``added``
        (counted: ``|kinds| - |map| - |held out|``).
        """
        kinds, map_keys, held = self.kinds, self.map_keys, self.held_out
        kind_added = kinds.get(added)
        if kind_added is None or not kind_added.is_pose:
            return None
        poses: list[int] = []
        others: list[int] = []
        pose_rows: list[int] = []
        other_rows: list[int] = []
        for i, (k, kind) in enumerate(zip(previous.keys, previous.kinds, strict=True)):
            if k in kinds and k not in map_keys and k not in held:
                if kind.is_pose:
                    poses.append(k)
                    pose_rows.append(i)
                else:
                    others.append(k)
                    other_rows.append(i)
        if len(poses) + len(others) + 1 != len(kinds) - len(map_keys) - len(held):
            return None
        order = self.pose_order
        if poses and (order[added], added) <= (order[poses[-1]], poses[-1]):
            return None
        keys = (*poses, added, *others)
        return StateLayout(keys, tuple(kinds[k] for k in keys)), [*pose_rows, -1, *other_rows]

    def window_elimination(self, *, anchor: bool = True) -> WindowPrior | None:
        """The prior (``anchor=False``: its anchor-free copy) with the map block eliminated.

        None without map landmarks or without that prior. Computed once per prior and map
        (:func:`~swf_gtsam.window.map.eliminate_map`) and kept in the state.
        """
        prior = self.prior if anchor else self.prior_free
        if prior is None or not self.map_keys:
            return None
        cached = self.window_prior if anchor else self.window_prior_free
        if cached is None or cached.source is not prior or cached.requested != self.map_keys:
            cached = eliminate_map(prior, self.map_keys)
            if anchor:
                self.window_prior = cached
            else:
                self.window_prior_free = cached
        return cached

    def solve_prior(self, *, anchor: bool = True) -> MarginalPrior | None:
        """The prior the window is solved with: the marginal prior, map block eliminated.

        Without map landmarks it is the marginal prior itself.
        """
        eliminated = self.window_elimination(anchor=anchor)
        if eliminated is not None:
            return eliminated.prior
        return self.prior if anchor else self.prior_free

    def solve_factors(self) -> list[PlanarFactor]:
        """The active factors on no held-out landmark, in index order."""
        if not self.held_out:
            return list(self.factors.values())
        held = self.held_out
        return [f for f in self.factors.values() if held.isdisjoint(f.keys)]


def check_finite_state(
    st: WindowState,
    when: str,
    *,
    estimates: bool = True,
    keys: Sequence[int] | None = None,
    priors: bool = True,
) -> None:
    """Divergence guard: every estimate and the marginal prior are finite.

    ``estimates=False``: the priors only (the caller checked the estimates and nothing has
    written them since: the fold only removes states). ``keys``: the estimates of these keys
    only (the caller checked the others and nothing else has written them since: a skipped
    solve writes the new pose alone). ``priors=False``: not the priors (unchanged since the
    caller checked them).
    """
    if estimates:
        values = st.estimate if keys is None else {k: st.estimate[k] for k in keys}
        if values and not np.isfinite(np.concatenate(list(values.values()))).all():
            for key, x in values.items():
                if not np.isfinite(x).all():
                    raise SolverError(
                        f"estimate of key {key_name(key)} is not finite {when} (diverged)"
                    )
    for prior in (st.prior, st.prior_free) if priors else ():
        if prior is not None and not prior.is_finite():
            bad = next(
                (k for k in prior.keys if not np.isfinite(prior.expansion_point[k]).all()),
                prior.keys[0] if prior.keys else 0,
            )
            raise SolverError(f"marginal prior is not finite {when} (near key {key_name(bad)})")
