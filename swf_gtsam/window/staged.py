"""A dict whose changes are staged until an update commits them.

The smoother's update is a transaction: it works on a copy of the state and restores the old
state if anything fails. Two maps of that state grow with the run, not the window: the kinds of
all marginalized states and the track counts of all landmarks ever seen; copying them would make
every update cost O(history). A :class:`StagedMap` is shared by the old and the working state
instead: an update's writes are staged beside the committed entries, :meth:`~StagedMap.commit`
applies them and :meth:`~StagedMap.rollback` drops them, both O(number of changes).

Reads, iteration order and the order after a commit are those of a plain ``dict`` that took the
same writes: a key written while live keeps its place, a new key or one deleted and written again
goes to the end in the order of its last write.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, MutableMapping
from typing import Generic, TypeVar

K = TypeVar("K")
V = TypeVar("V")

_GONE = object()  # a staged deletion


class StagedMap(MutableMapping[K, V], Generic[K, V]):
    """``dict`` semantics, with the writes since the last commit held apart (see the module)."""

    __slots__ = ("_committed", "_staged", "_moved")

    def __init__(self, items: Iterable[tuple[K, V]] = ()) -> None:
        self._committed: dict[K, V] = dict(items)
        self._staged: dict[K, object] = {}  # key -> value or _GONE, in order of the last write
        self._moved: set[K] = set()  # staged keys that do not keep a committed place

    # -- reads
    def __getitem__(self, key: K) -> V:
        if key in self._staged:
            value = self._staged[key]
            if value is _GONE:
                raise KeyError(key)
            return value  # type: ignore[return-value]
        return self._committed[key]

    def __contains__(self, key: object) -> bool:
        if key in self._staged:
            return self._staged[key] is not _GONE
        return key in self._committed

    def __iter__(self) -> Iterator[K]:
        staged, moved = self._staged, self._moved
        for key in self._committed:
            if key not in moved:  # a deleted key is moved
                yield key
        for key, value in staged.items():
            if key in moved and value is not _GONE:
                yield key

    def __len__(self) -> int:
        committed, staged = self._committed, self._staged
        gone = sum(1 for key in self._moved if key in committed)
        added = sum(1 for key in self._moved if staged[key] is not _GONE)
        return len(committed) - gone + added

    # -- writes (staged)
    def __setitem__(self, key: K, value: V) -> None:
        if key not in self:
            # a new key, or one deleted in this transaction: it goes to the end
            self._moved.add(key)
            self._staged.pop(key, None)
        self._staged[key] = value

    def __delitem__(self, key: K) -> None:
        if key not in self:
            raise KeyError(key)
        self._staged.pop(key, None)
        self._staged[key] = _GONE
        self._moved.add(key)

    # -- transaction
    @property
    def pending(self) -> bool:
        """Whether writes are staged."""
        return bool(self._staged)

    def commit(self) -> None:
        """Apply the staged writes, in their order; O(number of staged keys)."""
        committed, moved = self._committed, self._moved
        for key, value in self._staged.items():
            if key in moved:
                committed.pop(key, None)
                if value is not _GONE:
                    committed[key] = value  # type: ignore[assignment]
            else:
                committed[key] = value  # type: ignore[assignment]
        self._staged.clear()
        moved.clear()

    def rollback(self) -> None:
        """Drop the staged writes: the map is as at the last commit."""
        self._staged.clear()
        self._moved.clear()

    def copy(self) -> StagedMap[K, V]:
        """An independent map with the same entries (committed, nothing staged)."""
        return StagedMap(self.items())

    def __repr__(self) -> str:
        return f"StagedMap({dict(self.items())!r})"
