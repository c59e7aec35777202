"""The sparse normal equations of a whole run (the batch reference): a reusable CSC pattern."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import scipy.sparse

from swf_gtsam.window.groups import FactorGroup
from swf_gtsam.window.layout import StateLayout

__all__ = ["SparsePattern"]


#: CSC keys of ``H`` entries are ``column * _KEY_BASE + row``, whatever the layout's size.
_KEY_BASE = 1 << 32


def _csc_keys(h_idx: np.ndarray, n: int) -> np.ndarray:
    """CSC keys of flat ``row * n + col`` positions (:meth:`FactorGroup.scatter`)."""
    return (h_idx % n) * _KEY_BASE + h_idx // n  # type: ignore[no-any-return]


class SparsePattern:
    """The CSC structure of ``H`` for fixed groups and layout, computed once and reused.

    The flat indices ``row * n + col`` of every block entry (:meth:`FactorGroup.scatter`) are
    mapped once to the sorted CSC positions; each iteration then sums its values into
    ``H.data`` with one ``np.bincount``, without building and sorting a COO matrix.
    :meth:`extended` gives the pattern after factors and states were appended, sorting only
    the new entries.
    """

    def __init__(self, groups: Sequence[FactorGroup], layout: StateLayout) -> None:
        n = layout.size
        keys = [_csc_keys(group.scatter(layout)[1], n) for group in groups]
        if keys:
            unique, inverse = np.unique(np.concatenate(keys), return_inverse=True)
        else:
            unique = inverse = np.zeros(0, dtype=np.int64)
        self._set(unique, inverse, groups, layout)

    def _set(
        self,
        unique: np.ndarray,
        inverse: np.ndarray,
        groups: Sequence[FactorGroup],
        layout: StateLayout,
    ) -> None:
        n = layout.size
        self._unique = unique
        self.inverse = inverse
        self.indices = (unique % _KEY_BASE).astype(np.int32)
        self.indptr = np.searchsorted(unique // _KEY_BASE, np.arange(n + 1)).astype(np.int32)
        self.shape = (n, n)
        self._keys = layout.keys
        self._rows = {g.signature: len(g.factors) for g in groups}
        sizes = [g.scatter(layout)[1].size for g in groups]
        bounds = np.cumsum([0] + sizes)
        self._segments = {
            g.signature: inverse[bounds[i] : bounds[i + 1]] for i, g in enumerate(groups)
        }

    def extended(self, groups: Sequence[FactorGroup], layout: StateLayout) -> SparsePattern:
        """The pattern of ``groups`` on ``layout``: this one's with factors and states appended.

        ``layout`` starts with this pattern's states in their order; every group holds this
        pattern's factors of its signature (if any) first, new factors after them. Bitwise the
        pattern that ``SparsePattern(groups, layout)`` builds; only the new entries are sorted
        and merged into the known ones.
        """
        if layout.keys[: len(self._keys)] != self._keys:
            raise ValueError("the layout does not extend the pattern's layout")
        rows = {g.signature: len(g.factors) for g in groups}
        for sig, n_known in self._rows.items():
            if rows.get(sig, 0) < n_known:
                name = sig[0].__name__
                raise ValueError(f"the groups do not extend the pattern's groups ({name})")
        n = layout.size
        tails = []
        for g in groups:
            h_idx = g.scatter(layout)[1]
            known_rows = self._rows.get(g.signature, 0)
            tails.append(_csc_keys(h_idx[known_rows * (h_idx.size // len(g.factors)) :], n))
        fresh = np.unique(np.concatenate(tails)) if tails else np.zeros(0, dtype=np.int64)
        pos = np.searchsorted(self._unique, fresh)
        known = pos < self._unique.size
        known[known] = self._unique[pos[known]] == fresh[known]
        at = pos[~known]
        unique = np.insert(self._unique, at, fresh[~known])
        # an old entry moves down by the number of new entries inserted before it
        old_bins = np.arange(self._unique.size)
        moved = old_bins + np.searchsorted(at, old_bins, side="right")
        parts = []
        for g, tail in zip(groups, tails, strict=True):
            old = self._segments.get(g.signature)
            if old is not None:
                parts.append(moved[old])
            parts.append(np.searchsorted(unique, tail))
        inverse = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
        out = SparsePattern.__new__(SparsePattern)
        out._set(unique, inverse, groups, layout)
        return out

    def matrix(self, h_val: Sequence[np.ndarray]) -> scipy.sparse.csc_matrix:
        """``H`` from block values in scatter order."""
        data = (
            np.bincount(self.inverse, np.concatenate(h_val), minlength=self.indices.size)
            if h_val
            else np.zeros(0)
        )
        return scipy.sparse.csc_matrix((data, self.indices, self.indptr), shape=self.shape)
