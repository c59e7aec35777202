"""The states of a linear system: their order, kinds and column offsets."""

from __future__ import annotations

import functools
import itertools
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from swf_gtsam.compiled import compiled
from swf_gtsam.derived import derived
from swf_gtsam.factors.base import StateKind

__all__ = ["StateLayout"]


@dataclass(frozen=True)
class StateLayout:
    """Order, kinds and column offsets of the states of a linear system."""

    keys: tuple[int, ...]
    kinds: tuple[StateKind, ...]

    # Derived data is built on first use: a layout is made for every solve, fold and
    # covariance, and most of them use only a part of it. What depends on the kinds alone
    # (offsets, dimensions, pose and point rows) is shared by the layouts of one kind
    # sequence (:class:`_KindData`): a sliding window repeats a few of them.

    @derived
    def _kind_data(self) -> _KindData:
        return _kind_data(self.kinds)

    @derived
    def _bounds(self) -> tuple[int, ...]:
        """Column offsets of the states and the total size, as plain ints."""
        return self._kind_data.bounds

    @derived
    def index(self) -> Mapping[int, int]:
        """Row of each key."""
        return {k: i for i, k in enumerate(self.keys)}

    @derived
    def dims(self) -> np.ndarray:
        """Tangent dimension of each state (read-only: shared by layouts of the same kinds)."""
        return self._kind_data.dims

    @derived
    def offsets(self) -> np.ndarray:
        """First column of each state (read-only: shared by layouts of the same kinds)."""
        return self._kind_data.offsets

    @derived
    def is_pose(self) -> np.ndarray:
        """Whether each state is a ``Pose2`` (read-only)."""
        return self._kind_data.is_pose

    @property
    def leading_poses_and_landmarks(self) -> tuple[int, tuple[int, ...]]:
        """``(p, rows)``: the leading poses' count and the landmarks' rows.

        ``p``: how many states come before the first one that is not a pose (``is_pose``);
        ``rows``: the rows of the landmarks (``is_landmark``), ascending. Shared by the layouts
        of the same kinds.
        """
        return self._kind_data.leading_poses_and_landmarks

    @derived
    def planar(self) -> bool:
        """Whether every state is planar (``Pose2`` / ``Point2``): the compiled paths apply."""
        return self._kind_data.planar

    @derived
    def width(self) -> int:
        """Columns of :meth:`stack`: 3, or the widest stored state (a ``Pose3``: 12)."""
        return self._kind_data.width

    @derived
    def generic_rows(self) -> np.ndarray:
        """Rows of the states that are not planar (retracted through GTSAM; read-only)."""
        return self._kind_data.generic_rows

    @property
    def zero_blocks(self) -> tuple[np.ndarray, ...]:
        """Per state a read-only zero vector of its tangent dimension (:func:`zero_vector`).

        Shared by the layouts of the same kinds (and per dimension).
        """
        return self._kind_data.zero_blocks()

    @derived
    def _sorted(self) -> tuple[np.ndarray, np.ndarray]:
        """The keys in ascending order and their rows (for :meth:`nodes`)."""
        key_array = np.array(self.keys, dtype=np.int64)
        order = key_array.argsort(kind="stable")
        return key_array[order], order

    @property
    def size(self) -> int:
        """Total tangent dimension."""
        return self._bounds[-1]

    def start(self, i: int) -> int:
        """First column of the state in row ``i`` (the size for ``i = len(keys)``)."""
        return self._bounds[i]

    def nodes(self, keys: np.ndarray) -> np.ndarray:
        """Layout indices of an integer array of keys; ``KeyError`` names a key not here."""
        if keys.ndim == 1 and keys.dtype == np.int64:  # the usual call: rows of the keys as given
            rows, missing = _find_keys(*self._sorted, keys)
            if missing >= 0:
                raise KeyError(int(keys[missing]))
            return rows
        flat = keys.astype(np.int64, copy=False).reshape(-1)
        rows, missing = _find_keys(*self._sorted, flat)
        if missing >= 0:
            raise KeyError(int(flat[missing]))
        return rows.reshape(keys.shape)

    @property
    def pose_point_columns(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(pose rows, their (N, 3) columns, point rows, their (M, 2) columns)`` (planar).

        Read-only arrays, shared by the layouts of the same kinds.
        """
        return self._kind_data.pose_point_columns

    def column_indices(self, keys: Sequence[int]) -> np.ndarray:
        """The columns of the states ``keys``, one after the other."""
        index = self.index
        return self.row_columns(np.fromiter((index[k] for k in keys), dtype=np.int64))

    def row_columns(self, rows: np.ndarray) -> np.ndarray:
        """The columns of the states in the rows ``rows`` (int64), one after the other."""
        dims = self.dims[rows]
        # column j of the result belongs to state rows[s]: offsets[rows[s]] + (j - start_s)
        shift = self.offsets[rows] - (np.cumsum(dims) - dims)
        return np.repeat(shift, dims) + np.arange(int(dims.sum()), dtype=np.int64)

    def columns(self, key: int) -> slice:
        """Columns of one state."""
        i = self.index[key]
        return slice(self._bounds[i], self._bounds[i + 1])

    @derived
    def _by_width(self) -> tuple[tuple[int, np.ndarray, list[int]], ...]:
        """Per stored width: ``(width, rows, keys)`` of the states stored with that many numbers.

        A planar state's width is its tangent dimension; a ``Pose3`` is stored as 12.
        """
        keys = self.keys
        return tuple(
            (width, rows, [keys[i] for i in row_list])
            for width, rows, row_list in self._kind_data.by_width
        )

    def stack(self, states: Mapping[int, np.ndarray]) -> np.ndarray:
        """``(n, width)`` array of the states (each padded with zeros to :attr:`width`).

        ``(n, 3)`` for a planar window (points with a zero third column).
        """
        out = np.zeros((len(self.keys), self.width))
        runs = self._kind_data.width_runs
        for (width, rows, keys), run in zip(self._by_width, runs, strict=True):
            # one copy per stored width instead of one per state; rows in one run by a slice
            block = np.concatenate([states[k] for k in keys]).reshape(-1, width)
            out[rows if run is None else run, :width] = block
        return out

    def rows_in(self, source: StateLayout) -> np.ndarray | None:
        """The rows of this layout's states in ``source`` (for :meth:`gather_rows`).

        None if ``source`` lacks one of them.
        """
        try:
            return source.nodes(np.array(self.keys, dtype=np.int64))
        except KeyError:
            return None

    def gather_rows(self, rows: np.ndarray, x: np.ndarray) -> np.ndarray:
        """:meth:`stack` of the states in the rows ``rows`` of another layout's stacked ``x``.

        Bitwise ``self.stack(source.unstack(x))`` with ``rows = self.rows_in(source)`` (each
        state's stored entries copied, zeros beyond its width), without unstacking them.
        """
        width = self.width
        by_width = self._kind_data.by_width  # the rows per width (the keys are not needed)
        if x.shape[1] < width:
            out = np.zeros((len(self.keys), width))
            for w, mine, _ in by_width:
                out[mine, :w] = x[rows[mine], :w]
            return out
        out = x[rows, :width]  # a new array; entries beyond a state's width are set to zero
        for w, mine, _ in by_width:
            if w < width:
                out[mine, w:] = 0.0
        return out

    def columns_in(self, source: StateLayout) -> np.ndarray:
        """Per column of ``source``, the column of the same state's entry here; -1 elsewhere.

        For summing terms linearized on ``source`` into a system of this layout (a state of
        this layout that ``source`` lacks has no column of ``source``).
        """
        out, missing = _columns_of_keys(
            *source._sorted, source.offsets, np.array(self.keys, dtype=np.int64), self.dims,
            source.size,
        )  # fmt: skip
        if missing < 0:  # the usual case: ``source`` holds every state here
            return out
        index = source.index
        here = [i for i, k in enumerate(self.keys) if k in index]
        mine = np.array(here, dtype=np.int64)
        rows = np.array([index[self.keys[i]] for i in here], dtype=np.int64)
        return _column_map(source.offsets, rows, self.offsets, self.dims, mine, source.size)

    def unstack(self, x: np.ndarray) -> dict[int, np.ndarray]:
        """The states of an ``(n, width)`` array (:meth:`stack`'s inverse).

        Each is a row of a new array (none shares memory with ``x``).
        """
        out: dict[int, np.ndarray] = {}
        runs = self._kind_data.width_runs
        for (width, rows, keys), run in zip(self._by_width, runs, strict=True):
            # a run of rows is sliced and copied: the same new array as the indexed rows
            block = x[rows, :width] if run is None else x[run, :width].copy()
            out.update(zip(keys, list(block), strict=True))
        return out

    def split(self, dx: np.ndarray) -> dict[int, np.ndarray]:
        """The states' blocks of a tangent vector ``dx`` (``size``), none sharing memory with it.

        The blocks are the rows of one copy of ``dx`` (per run of states of one dimension,
        reshaped), so no block shares memory with ``dx`` or with another block.
        """
        flat = dx.copy()
        out: dict[int, np.ndarray] = {}
        keys = self.keys
        for dim, first, end, row, row_end in self._kind_data.dim_runs:
            if dim:
                out.update(zip(keys[row:row_end], flat[first:end].reshape(-1, dim), strict=True))
            else:
                out.update((k, flat[first:first].copy()) for k in keys[row:row_end])
        return out


def _read_only(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


@functools.cache
def zero_vector(dim: int) -> np.ndarray:
    """A read-only zero vector of ``dim`` entries (one per dimension)."""
    out = np.zeros(dim)
    out.setflags(write=False)
    return out


class _KindData:
    """What a layout derives from its kinds alone (see :class:`StateLayout`'s properties).

    Its arrays are read-only: every layout of the same kind sequence hands out the same ones.
    """

    __slots__ = (
        "bounds", "dims", "offsets", "is_pose", "planar", "width", "generic_rows",
        "pose_point_columns", "by_width", "width_runs", "dim_runs", "leading_poses_and_landmarks",
        "_zeros",
    )  # fmt: skip

    def __init__(self, kinds: tuple[StateKind, ...]) -> None:
        bounds = tuple(itertools.accumulate((k.dim for k in kinds), initial=0))
        self.bounds = bounds
        self.dims = _read_only(np.array([k.dim for k in kinds], dtype=int))
        self.offsets = offsets = _read_only(np.array(bounds[:-1], dtype=int))
        self.is_pose = _read_only(np.array([k is StateKind.POSE for k in kinds]))
        self.planar = all(k.planar for k in kinds)
        self.width = max([3, *(k.width for k in kinds)])
        self.generic_rows = _read_only(
            np.array([i for i, k in enumerate(kinds) if not k.planar], dtype=np.int64)
        )
        poses = np.flatnonzero(self.is_pose)
        points = np.flatnonzero([k is StateKind.POINT for k in kinds])
        self.pose_point_columns = (
            _read_only(poses),
            _read_only(offsets[poses][:, None] + np.arange(3)),
            _read_only(points),
            _read_only(offsets[points][:, None] + np.arange(2)),
        )
        by_width: dict[int, list[int]] = {}
        for i, k in enumerate(kinds):
            by_width.setdefault(k.width, []).append(i)
        self.by_width = tuple(
            (width, _read_only(np.array(rows, dtype=np.int64)), tuple(rows))
            for width, rows in sorted(by_width.items())
        )
        # per entry of ``by_width``: its rows as a slice when they are consecutive, else None
        self.width_runs = tuple(
            slice(rows[0], rows[-1] + 1) if rows[-1] - rows[0] + 1 == len(rows) else None
            for _, _, rows in self.by_width
        )
        # (dim, first column, end column, first row, end row) of each run of equal dims
        runs: list[tuple[int, int, int, int, int]] = []
        start = 0
        for i in range(1, len(kinds) + 1):
            if i == len(kinds) or kinds[i].dim != kinds[start].dim:
                runs.append((kinds[start].dim, bounds[start], bounds[i], start, i))
                start = i
        self.dim_runs = tuple(runs)
        leading = 0
        for k in kinds:
            if not k.is_pose:
                break
            leading += 1
        landmarks = tuple(i for i, k in enumerate(kinds) if k.is_landmark)
        self.leading_poses_and_landmarks = (leading, landmarks)
        self._zeros: tuple[np.ndarray, ...] | None = None

    def zero_blocks(self) -> tuple[np.ndarray, ...]:
        """Per state :func:`zero_vector` of its dimension (made on first use)."""
        if self._zeros is None:
            self._zeros = tuple(zero_vector(int(d)) for d in self.dims)
        return self._zeros


#: :class:`_KindData` per kind sequence (cleared when it holds :data:`_KIND_CACHE_SIZE`).
_KIND_CACHE: dict[tuple[StateKind, ...], _KindData] = {}
_KIND_CACHE_SIZE = 512


def _kind_data(kinds: tuple[StateKind, ...]) -> _KindData:
    """The shared :class:`_KindData` of ``kinds``."""
    if type(kinds) is not tuple:  # a list (not a key): derived for this layout alone
        return _KindData(tuple(kinds))
    data = _KIND_CACHE.get(kinds)
    if data is None:
        if len(_KIND_CACHE) >= _KIND_CACHE_SIZE:
            _KIND_CACHE.clear()
        data = _KIND_CACHE[kinds] = _KindData(kinds)
    return data


@compiled
def _find_keys(
    sorted_keys: np.ndarray, order: np.ndarray, keys: np.ndarray
) -> tuple[np.ndarray, int]:
    """``(rows, missing)``: ``order`` at each key's place in ``sorted_keys`` (binary search).

    ``missing`` is the position of the first key not there, -1 when all are.
    """
    rows = np.zeros(keys.size, dtype=np.int64)
    n = sorted_keys.size
    for i in range(keys.size):
        j = np.searchsorted(sorted_keys, keys[i])
        if j >= n or sorted_keys[j] != keys[i]:
            return rows, i
        rows[i] = order[j]
    return rows, -1


@compiled
def _column_map(
    source_offsets: np.ndarray,
    source_rows: np.ndarray,
    offsets: np.ndarray,
    dims: np.ndarray,
    mine: np.ndarray,
    size: int,
) -> np.ndarray:
    """``out[source_offsets[source_rows[i]] + j] = offsets[mine[i]] + j``, -1 elsewhere."""
    out = np.full(size, -1, dtype=np.int64)
    for i in range(mine.size):
        r = mine[i]
        for j in range(dims[r]):
            out[source_offsets[source_rows[i]] + j] = offsets[r] + j
    return out


@compiled
def _columns_of_keys(
    sorted_keys: np.ndarray,
    order: np.ndarray,
    source_offsets: np.ndarray,
    keys: np.ndarray,
    dims: np.ndarray,
    size: int,
) -> tuple[np.ndarray, int]:
    """``(out, missing)``: :func:`_column_map` of ``keys`` found by :func:`_find_keys`, at once.

    ``out[source_offsets[row of keys[i]] + j] = offsets[i] + j`` (``offsets`` the running sum of
    ``dims``), -1 elsewhere; ``missing`` is the position of the first key ``source`` lacks (the
    map then incomplete), -1 when all are there.
    """
    out = np.full(size, -1, dtype=np.int64)
    n = sorted_keys.size
    at = 0
    for i in range(keys.size):
        j = np.searchsorted(sorted_keys, keys[i])
        if j >= n or sorted_keys[j] != keys[i]:
            return out, i
        start = source_offsets[order[j]]
        for d in range(dims[i]):
            out[start + d] = at + d
        at += dims[i]
    return out, -1
