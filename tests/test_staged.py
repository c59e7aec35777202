"""StagedMap: a dict whose writes are staged until commit (the smoother's run-long maps)."""

from __future__ import annotations

import copy
import pickle

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swf_gtsam.window.staged import StagedMap

# an operation: ("set", key, value), ("del", key), ("setdefault", key, value), ("pop", key),
# ("commit",) or ("rollback",); few keys, so that writes hit live, deleted and new keys
_KEYS = st.integers(0, 6)
_OPS = st.lists(
    st.one_of(
        st.tuples(st.just("set"), _KEYS, st.integers(0, 99)),
        st.tuples(st.just("del"), _KEYS),
        st.tuples(st.just("setdefault"), _KEYS, st.integers(0, 99)),
        st.tuples(st.just("pop"), _KEYS),
        st.tuples(st.just("commit")),
        st.tuples(st.just("rollback")),
    ),
    max_size=40,
)


@settings(derandomize=True, max_examples=300, deadline=None)
@given(start=st.dictionaries(_KEYS, st.integers(0, 99)), ops=_OPS)
def test_staged_map_is_a_dict_with_commit_and_rollback(start: dict[int, int], ops: list) -> None:
    """Against a plain dict (the model) and its copy at the last commit: the same entries in
    the same order after every operation, the same KeyErrors."""
    m: StagedMap[int, int] = StagedMap(start.items())
    model = dict(start)
    at_commit = dict(start)
    for op in ops:
        if op[0] == "commit":
            m.commit()
            at_commit = dict(model)
            assert not m.pending
        elif op[0] == "rollback":
            m.rollback()
            model = dict(at_commit)
        elif op[0] == "set":
            m[op[1]] = op[2]
            model[op[1]] = op[2]
        elif op[0] == "setdefault":
            assert m.setdefault(op[1], op[2]) == model.setdefault(op[1], op[2])
        else:
            outcomes: list[object] = []
            for target in (m, model):
                try:
                    if op[0] == "pop":
                        outcomes.append(target.pop(op[1]))
                    else:
                        del target[op[1]]
                        outcomes.append(None)
                except KeyError:
                    outcomes.append(KeyError)
            assert outcomes[0] == outcomes[1]
        assert list(m.items()) == list(model.items())
        assert len(m) == len(model)
        assert all((k in m) == (k in model) for k in range(7))
        assert all(m.get(k, -1) == model.get(k, -1) for k in range(7))
    m.commit()
    assert list(m._committed.items()) == list(model.items())


def test_rollback_leaves_the_committed_entries_and_order() -> None:
    m: StagedMap[str, int] = StagedMap([("a", 1), ("b", 2), ("c", 3)])
    del m["a"]
    m["a"] = 4
    m["d"] = 5
    m["b"] = 6
    assert list(m.items()) == [("b", 6), ("c", 3), ("a", 4), ("d", 5)]
    assert m.pending
    m.rollback()
    assert list(m.items()) == [("a", 1), ("b", 2), ("c", 3)]
    with pytest.raises(KeyError):
        del m["z"]
    assert not m.pending


def test_copies_are_independent_and_pickle() -> None:
    m: StagedMap[int, int] = StagedMap([(1, 1)])
    c = m.copy()
    c[2] = 2
    c.commit()
    assert dict(m) == {1: 1} and dict(c) == {1: 1, 2: 2}
    d = copy.deepcopy(c)
    d[3] = 3
    assert 3 not in c
    assert dict(pickle.loads(pickle.dumps(c))) == {1: 1, 2: 2}
    assert m == {1: 1} and m != c
