"""``MappedPrior.estimates_in_order`` is true only when it holds, and ``WindowPrior.map_estimates``
with it is the mapping the replaced tuple comparison gave.

``fold_map`` marks its prior's map estimates as following ``map_keys`` (the old map's in its
order, less evicted ones, then the joining landmarks'); the window's elimination then returns
that mapping without building the tuple of its keys. On every fold of map runs (growing maps,
a budget that evicts, re-activated landmarks): the flag implies the order, and the mapping
is the one (object and content) of the replaced code; a planted wrong flag is caught.
"""

from __future__ import annotations

from typing import Any

import pytest
from _streams import make_smoother
from test_fold_scans import _run_with_held_out

from swf_gtsam.window import map_conditional
from swf_gtsam.window.map_conditional import MappedPrior, WindowPrior


def _reference(wp: WindowPrior) -> Any:
    """The replaced ``WindowPrior.map_estimates``."""
    source = wp.source
    if isinstance(source, MappedPrior):
        held = source.map_estimates
        if source.map_keys == wp.map_keys and tuple(held) == wp.map_keys:
            return held
        if all(k in held for k in wp.map_keys):
            return {k: held[k] for k in wp.map_keys}
    return {k: source.prior_estimates[k] for k in wp.map_keys}


def _checked_run(policy: str, kw: dict, flag_of: Any = None) -> dict[str, int]:
    counts = {"flagged": 0, "read": 0, "held": 0}
    plain_fold_map = map_conditional.fold_map
    plain_prop = WindowPrior.__dict__["map_estimates"]

    def fold_map(*args: Any, **kwargs: Any) -> Any:
        out = plain_fold_map(*args, **kwargs)
        if isinstance(out, MappedPrior):
            if flag_of is not None:
                object.__setattr__(out, "estimates_in_order", flag_of(out))
            if out.estimates_in_order:
                counts["flagged"] += 1
                assert tuple(out.map_estimates) == out.map_keys
        return out

    def map_estimates(self: WindowPrior) -> Any:
        got = plain_prop.func(self)
        want = _reference(self)
        counts["read"] += 1
        if want is getattr(self.source, "map_estimates", None):
            counts["held"] += 1
            assert got is want
        else:
            assert list(got) == list(want) and all(got[k] is want[k] for k in want)
        return got

    mp = pytest.MonkeyPatch()
    mp.setattr(map_conditional, "fold_map", fold_map)
    mp.setattr(WindowPrior, "map_estimates", property(map_estimates))
    try:
        _run_with_held_out(make_smoother(policy, max_landmarks=4, **kw))
    finally:
        mp.undo()
    return counts


@pytest.mark.parametrize(
    ("policy", "kw"),
    [("oc", {"map_size": None}), ("std", {"map_size": 3}), ("pl", {"map_size": None})],
)
def test_the_flag_holds_and_the_estimates_are_the_replaced_ones(policy: str, kw: dict) -> None:
    counts = _checked_run(policy, kw)
    assert counts["flagged"] >= 30 and counts["read"] >= 30 and counts["held"] >= 5


def test_a_planted_wrong_order_is_caught() -> None:
    """The flag set while the estimates are reversed: the first check fails."""

    def reversed_flag(out: MappedPrior) -> bool:
        object.__setattr__(out, "map_estimates", dict(reversed(list(out.map_estimates.items()))))
        return True

    with pytest.raises(AssertionError):
        _checked_run("oc", {"map_size": None}, flag_of=reversed_flag)
