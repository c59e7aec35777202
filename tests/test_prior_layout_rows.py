"""``MarginalPrior._in_layout`` and ``estimates_in`` equal the code they replace.

``_in_layout`` reads the prior's entries off a C-ordered stacked estimate by flat positions
(``x_hat.take(nodes * width + within)``), kept with the layout's rows; the replaced code built
the rows through a closure and gathered ``x_hat[nodes, within]``. ``estimates_in`` returns the
rows kept for the layout before building its closures. Both are compared (columns, values,
dtype, byte for byte) with the replaced code, kept here, on random priors and layouts and on
arrays of other orders, strides, widths and dtypes, and on every prior of whole runs; planted
bugs (a flat position off by one width, a stale layout) are caught.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from _streams import Driver, make_smoother, small_stream

from swf_gtsam.factors.base import StateKind
from swf_gtsam.window.layout import StateLayout
from swf_gtsam.window.marginal_prior import MarginalPrior

POSE, POINT = StateKind.POSE, StateKind.POINT


def _reference_in_layout(
    prior: MarginalPrior, layout: StateLayout, x_hat: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The replaced ``_in_layout`` (without its cache: the rows built every call)."""
    state, within = prior._flat[2]
    nodes = layout.nodes(np.array(prior.keys, dtype=np.int64))[state]
    return layout.offsets[nodes] + within, x_hat[nodes, within]


def _reference_estimates_in(prior: MarginalPrior, layout: StateLayout) -> tuple:
    """The replaced ``estimates_in``'s rows (without its cache)."""

    def held(keys: np.ndarray, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        here = np.fromiter((k in layout.index for k in keys.tolist()), bool, keys.size)
        return layout.nodes(keys[here]), x[here]

    pose_keys, pose_x, point_keys, point_x = prior._estimate_arrays
    try:
        return layout.nodes(pose_keys), pose_x, layout.nodes(point_keys), point_x
    except KeyError:
        return (*held(pose_keys, pose_x), *held(point_keys, point_x))


def _random_prior(rng: np.random.Generator, pool: list[int], kind_of: dict) -> MarginalPrior:
    keys = tuple(int(k) for k in rng.choice(pool, size=int(rng.integers(0, 9)), replace=False))
    kinds = tuple(kind_of[k] for k in keys)
    n = sum(k.dim for k in kinds)
    M = rng.normal(size=(n, n))
    return MarginalPrior(
        keys=keys,
        kinds=kinds,
        information=M @ M.T,
        gradient=rng.normal(size=n),
        expansion_point={k: rng.normal(size=kind_of[k].dim) for k in keys},
        prior_estimates={k: rng.normal(size=kind_of[k].dim) for k in keys},
    )


def _arrays(rng: np.random.Generator, layout: StateLayout) -> list[np.ndarray]:
    """The layout's stacked estimate and arrays of other orders, strides, widths, dtypes."""
    n, w = len(layout.keys), layout.width
    x = rng.normal(size=(n, w))
    wide = rng.normal(size=(n, w + 2))
    taller = rng.normal(size=(2 * n, w))
    return [
        x,
        np.asfortranarray(x),
        wide,  # another width
        wide[:, :w],  # strided rows
        taller[::2],  # strided columns
        x.astype(np.float32),
        rng.integers(-5, 5, size=(n, w)),
        np.vstack([x, rng.normal(size=(3, w))]),  # more rows than the layout
    ]


def _same(a: tuple, b: tuple) -> bool:
    return all(
        x.dtype == y.dtype and x.shape == y.shape and x.tobytes() == y.tobytes()
        for x, y in zip(a, b, strict=True)
    )


def _random_cases(seed: int, count: int) -> list[tuple[MarginalPrior, StateLayout]]:
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        pool = [int(k) for k in rng.choice(1000, size=14, replace=False)]
        kind_of = {k: POSE if rng.random() < 0.5 else POINT for k in pool}
        prior = _random_prior(rng, pool, kind_of)
        layout_keys = (
            list(prior.keys) + [k for k in pool if k not in prior.keys][: int(rng.integers(0, 6))]
        )
        layout_keys = [int(k) for k in rng.permutation(layout_keys)]
        layout = StateLayout(tuple(layout_keys), tuple(kind_of[k] for k in layout_keys))
        out.append((prior, layout))
    return out


def test_in_layout_equals_the_replaced_gather() -> None:
    """Random priors (none to 8 states) and layouts holding them (in any order, with others):
    the same columns and entries for every kind of array, byte for byte, on repeated calls
    and after another layout was asked."""
    rng = np.random.default_rng(0)
    cases = _random_cases(1, 300)
    for i, (prior, layout) in enumerate(cases):
        for x in _arrays(rng, layout):
            for _ in range(2):  # the rows built, then kept
                assert _same(prior._in_layout(layout, x), _reference_in_layout(prior, layout, x))
        other, _ = cases[i - 1]
        if set(other.keys) <= set(layout.keys):  # another prior's layout: a new cache entry
            other._in_layout(layout, np.zeros((len(layout.keys), layout.width)))
        relaid = StateLayout(layout.keys, layout.kinds)  # an equal layout, not the same object
        x = _arrays(rng, relaid)[0]
        assert _same(prior._in_layout(relaid, x), _reference_in_layout(prior, relaid, x))


def test_in_layout_missing_state_raises() -> None:
    """A layout without one of the prior's states: the replaced code's ``KeyError``."""
    layout = StateLayout((1, 2), (POSE, POINT))
    prior = MarginalPrior(
        keys=(1, 3),
        kinds=(POSE, POINT),
        information=np.eye(5),
        gradient=np.zeros(5),
        expansion_point={1: np.zeros(3), 3: np.zeros(2)},
        prior_estimates={1: np.zeros(3), 3: np.zeros(2)},
    )
    with pytest.raises(KeyError):
        prior._in_layout(layout, np.zeros((2, 3)))


def test_estimates_in_equals_the_replaced_rows() -> None:
    """``estimates_in`` on random priors and layouts (all states held, or some missing), first
    and repeated calls, and after switching layouts."""
    rng = np.random.default_rng(2)
    for prior, layout in _random_cases(3, 200):
        partial_keys = tuple(k for k in layout.keys if rng.random() < 0.7)
        partial = StateLayout(
            partial_keys, tuple(layout.kinds[layout.keys.index(k)] for k in partial_keys)
        )
        for lay in (layout, layout, partial, layout):
            assert _same(prior.estimates_in(lay), _reference_estimates_in(prior, lay))


def test_in_layout_on_every_call_of_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    """Every call of OC / std runs, with and without the map: the same columns and entries as
    the replaced gather."""
    plain = MarginalPrior._in_layout
    calls = [0]

    def checked(self: MarginalPrior, layout: StateLayout, x_hat: np.ndarray) -> Any:
        out = plain(self, layout, x_hat)
        assert _same(out, _reference_in_layout(self, layout, x_hat))
        calls[0] += 1
        return out

    monkeypatch.setattr(MarginalPrior, "_in_layout", checked)
    for policy, map_size in (("oc", 0), ("std", None), ("oc", None)):
        Driver(small_stream(50, seed=4), make_smoother(policy, map_size=map_size)).run()
    assert calls[0] > 500


@pytest.mark.parametrize("plant", ["width", "stale"])
def test_planted_bugs_are_caught(plant: str, monkeypatch: pytest.MonkeyPatch) -> None:
    """A flat position off by one row width, or rows kept for a layout that is not the one
    asked, make the comparison fail."""
    plain = MarginalPrior._layout_rows_of

    def off_by_width(self: MarginalPrior, layout: StateLayout) -> Any:
        cols, nodes, within, flat = plain(self, layout)
        if flat is not None and nodes.size:
            flat = (flat[0], flat[1] + flat[0] * (nodes < len(layout.keys) - 1))
        return cols, nodes, within, flat

    if plant == "width":
        monkeypatch.setattr(MarginalPrior, "_layout_rows_of", off_by_width)
    else:
        keep = MarginalPrior._in_layout

        def stale(self: MarginalPrior, layout: StateLayout, x_hat: np.ndarray) -> Any:
            cached = self.__dict__.get("_layout_rows")
            if cached is not None and cached[0] is not layout:  # the old rows kept
                self.__dict__["_layout_rows"] = (layout, *cached[1:])
            return keep(self, layout, x_hat)

        monkeypatch.setattr(MarginalPrior, "_in_layout", stale)
    rng = np.random.default_rng(5)
    differs = False
    cases = _random_cases(6, 100)
    for prior, layout in cases:
        x = _arrays(rng, layout)[0]
        prior._in_layout(layout, x)
        shuffled = [int(k) for k in rng.permutation(layout.keys)]
        kind_of = dict(zip(layout.keys, layout.kinds, strict=True))
        other = StateLayout(tuple(shuffled), tuple(kind_of[k] for k in shuffled))
        for lay in (layout, other):
            x = _arrays(rng, lay)[0]
            try:
                differs = differs or not _same(
                    prior._in_layout(lay, x), _reference_in_layout(prior, lay, x)
                )
            except IndexError:
                differs = True
    assert differs


def test_estimates_in_planted_stale_rows_are_caught(monkeypatch: pytest.MonkeyPatch) -> None:
    """Rows returned for whatever layout was asked last (the identity test dropped): the
    comparison with the replaced rows fails on a second layout."""
    plain = MarginalPrior.estimates_in

    def stale(self: MarginalPrior, layout: StateLayout) -> Any:
        cached = self.__dict__.get("_estimate_rows")
        if cached is not None:
            return cached[1]
        return plain(self, layout)

    monkeypatch.setattr(MarginalPrior, "estimates_in", stale)
    differs = False
    for prior, layout in _random_cases(7, 100):
        prior.estimates_in(layout)
        kind_of = dict(zip(layout.keys, layout.kinds, strict=True))
        other_keys = (-1, *layout.keys)  # every row one further down
        other = StateLayout(other_keys, (POINT, *(kind_of[k] for k in layout.keys)))
        got, want = prior.estimates_in(other), _reference_estimates_in(prior, other)
        differs = differs or not _same(got, want)
    assert differs


def _reference_other_estimates_in(prior: MarginalPrior, layout: StateLayout) -> tuple:
    """The replaced ``other_estimates_in`` (a new empty row array for a planar prior)."""
    if prior.planar:
        return np.zeros(0, dtype=np.int64), []
    pairs = [
        (k, kind)
        for k, kind in zip(prior.keys, prior.kinds, strict=True)
        if not kind.planar and k in layout.index
    ]
    rows = np.array([layout.index[k] for k, _ in pairs], dtype=np.int64)
    return rows, [np.asarray(prior.prior_estimates[k], dtype=float) for k, _ in pairs]


def test_other_estimates_in_equals_the_replaced_code() -> None:
    """Planar priors: the same empty int64 rows (now one shared read-only array, which no
    caller writes) and no estimates; a prior with a ``Pose3``: the same rows and estimates."""
    for prior, layout in _random_cases(8, 50):
        (rows, others), (want_rows, want_others) = (
            prior.other_estimates_in(layout),
            _reference_other_estimates_in(prior, layout),
        )
        assert rows.dtype == want_rows.dtype and rows.shape == want_rows.shape == (0,)
        assert not rows.flags.writeable and others == want_others == []
    pose3 = StateKind.POSE3
    prior = MarginalPrior(
        keys=(4, 2),
        kinds=(pose3, POINT),
        information=np.eye(8),
        gradient=np.zeros(8),
        expansion_point={4: np.arange(12.0), 2: np.zeros(2)},
        prior_estimates={4: np.arange(12.0) + 1.0, 2: np.ones(2)},
    )
    layout = StateLayout((2, 4), (POINT, pose3))
    rows, others = prior.other_estimates_in(layout)
    want_rows, want_others = _reference_other_estimates_in(prior, layout)
    assert rows.tobytes() == want_rows.tobytes() and rows.dtype == want_rows.dtype
    assert len(others) == len(want_others) == 1 and others[0].tobytes() == want_others[0].tobytes()
