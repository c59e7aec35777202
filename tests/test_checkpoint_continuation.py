"""A smoother restored from a checkpoint continues exactly as the uninterrupted one.

Per policy (std, PL, OC, inv), without and with the map, with and without the odometry
shortcut (``skip_solve_for_odometry``, which depends on whether the last solve converged): a
simulated stream runs through one smoother; at step ``k`` it is saved and loaded into a fresh
smoother, and both run on. At the restore and at every later step the two must agree bit for
bit: estimates, every ``marginalCovariance`` (map landmarks included), the window Hessian, the
Jacobian points and every field of the update's result (iterations, error, ``converged``,
``solve_skipped``, ...). The restored smoother's first question is a covariance (before any
update) for one restored smoother and an update for another, since a query builds derived data
that the next update may start from.
"""

from __future__ import annotations

import copy
import dataclasses
import json
from pathlib import Path
from typing import Any

import gtsam
import numpy as np
import pytest
from _streams import Driver, make_smoother, small_stream

from swf_gtsam.errors import CheckpointError, UnknownKeyError
from swf_gtsam.factors import OdometryFactor
from swf_gtsam.stream import Stream
from swf_gtsam.window import SlidingWindowSmoother

POLICIES = ("std", "pl", "oc", "inv")
N_STEPS, CHECKPOINT_AT = 200, 120


def _stream(sparse: bool) -> Stream:
    """The paper's circle; ``sparse``: a forward-looking sensor (180 degrees), so that many
    updates carry odometry only (the shortcut's steps) and the map still closes loops."""
    if sparse:
        return small_stream(N_STEPS, seed=1, field_of_view_deg=180.0)
    return small_stream(N_STEPS, seed=1)


def _bits(x: Any) -> bytes:
    """The exact bytes of a float array (so -0.0 differs from 0.0, NaN payloads count)."""
    return np.ascontiguousarray(np.asarray(x, dtype=np.float64)).tobytes()


def _picture(sm: SlidingWindowSmoother) -> dict[str, Any]:
    """Everything a user can read off the smoother, as bytes."""
    st = sm.state
    solved = [k for k in st.kinds if k not in st.held_out]
    # one at a time: every window state, and the oldest, middle and newest map landmark (each
    # map landmark asked alone costs a solve with the whole window)
    in_map = sorted(st.map_keys)
    one_by_one = [k for k in solved if k not in st.map_keys] + sorted(
        {in_map[0], in_map[len(in_map) // 2], in_map[-1]} if in_map else set()
    )
    H, order = sm.window_hessian()
    return {
        "estimate": {k: _bits(v) for k, v in st.estimate.items()},
        # the columns-only solve first: marginalCovariance then keeps the whole inverse
        "covs": {k: _bits(v) for k, v in sm.marginal_covariances(solved).items()},
        "cov": {k: _bits(sm.marginalCovariance(k)) for k in one_by_one},
        "hessian": (order, _bits(H)),
        "jacobian_points": {k: _bits(v) for k, v in sm.jacobian_points().items()},
        "delta": {k: _bits(v) for k, v in st.delta.items()},
        "map": sorted(st.map_keys),
        "summary": sm.summary(),
        "has_kept_rows": sm.kept_rows is not None,
    }


def _result(result: Any) -> dict[str, Any]:
    """Every field of an ``UpdateResult``, floats as bytes."""
    out = dataclasses.asdict(result)
    out["error"] = _bits(out["error"])
    out["reactivated_prior_offsets"] = {
        k: _bits(v) for k, v in out["reactivated_prior_offsets"].items()
    }
    return out


@pytest.mark.parametrize("skip", [False, True], ids=["solve", "shortcut"])
@pytest.mark.parametrize("map_size", [0, None], ids=["no-map", "map"])
@pytest.mark.parametrize("policy", POLICIES)
def test_restored_smoother_continues_bitwise(
    policy: str, map_size: int | None, skip: bool, tmp_path: Path
) -> None:
    a = Driver(
        _stream(skip), make_smoother(policy, map_size=map_size, skip_solve_for_odometry=skip)
    )
    a.run(CHECKPOINT_AT)
    path = a.smoother.save(tmp_path / "k.npz")
    restored = []
    names = ("query-first", "update-first", "copied")
    for name in names:
        b = copy.copy(a)
        b.front_end = copy.deepcopy(a.front_end)
        b.results = []
        copied = name == "copied"
        b.smoother = copy.deepcopy(a.smoother) if copied else SlidingWindowSmoother.load(path)
        restored.append(b)
    # the first restored smoother is asked before any update (so is the uninterrupted one),
    # the second one updates first; the third is a deep copy (kept rows rebuilt as by load)
    assert _picture(restored[0].smoother) == _picture(a.smoother)
    skipped = reactivated = 0
    for _ in range(N_STEPS - CHECKPOINT_AT):
        a.run(1)
        want = (_result(a.results[-1]), _picture(a.smoother))
        for b, name in zip(restored, names, strict=True):
            b.run(1)
            assert _result(b.results[-1]) == want[0], f"{name}, step {a.k}"
            assert _picture(b.smoother) == want[1], f"{name}, step {a.k}"
        skipped += a.results[-1].solve_skipped
        reactivated += len(a.results[-1].reactivated_keys)
    # the stream exercises what the variant is about
    assert (skipped > 0) == skip
    if map_size is None:
        assert reactivated > 0


# ----------------------------------------------------------------------------- the solve record


def _arrays(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


def _header(arrays: dict[str, np.ndarray]) -> dict[str, Any]:
    return json.loads(arrays["header"].tobytes().decode())  # type: ignore[no-any-return]


def _write(arrays: dict[str, np.ndarray], header: dict[str, Any], path: Path) -> Path:
    arrays = dict(arrays, header=np.frombuffer(json.dumps(header).encode(), dtype=np.uint8))
    np.savez(path, **arrays)  # type: ignore[arg-type]
    return path


@pytest.fixture(scope="module")
def shortcut_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Driver, Path]:
    """A shortcut smoother just before an odometry-only update it skips, and its checkpoint."""
    a = Driver(_stream(True), make_smoother("oc", skip_solve_for_odometry=True))
    probe = copy.deepcopy(a)
    probe.smoother = make_smoother("oc", skip_solve_for_odometry=True)
    probe.run(CHECKPOINT_AT)
    while True:  # the first step after the checkpoint that the shortcut takes
        probe.run(1)
        if probe.results[-1].solve_skipped:
            break
    a.run(probe.k - 1)
    return a, a.smoother.save(tmp_path_factory.mktemp("solve") / "k.npz")


def _restored(a: Driver, path: Path) -> Driver:
    b = copy.copy(a)
    b.front_end = copy.deepcopy(a.front_end)
    b.results = []
    b.smoother = SlidingWindowSmoother.load(path)
    return b


def test_the_checkpoint_records_the_last_solve(shortcut_run: tuple[Driver, Path]) -> None:
    a, path = shortcut_run
    assert a.results[-1].converged and a.smoother.kept_rows is not None
    solve = _header(_arrays(path))["solve"]
    assert solve == {
        "converged": True,
        "kept_rows": True,
        "lambda_final": a.results[-1].lambda_final,
    }
    assert solve["lambda_final"] > 0
    b = _restored(a, path)
    assert b.smoother.kept_rows is not None
    b.run(1)
    assert b.results[-1].solve_skipped


def test_a_version_4_checkpoint_loads_as_not_converged(
    shortcut_run: tuple[Driver, Path], tmp_path: Path
) -> None:
    """The documented fallback: a file without ``solve`` does not know whether the last solve
    converged, so the first odometry step after the restore is solved in full; without the
    shortcut everything continues bit for bit (the kept rows rebuilt from the state)."""
    a, path = shortcut_run
    arrays = _arrays(path)
    header = _header(arrays)
    del header["solve"]
    header["version"] = 4
    old = _write(arrays, header, tmp_path / "v4.npz")
    b = _restored(a, old)
    assert b.smoother.kept_rows is not None
    b.run(1)
    assert not b.results[-1].solve_skipped and b.results[-1].iterations > 0
    # the same file for a smoother without the shortcut: bitwise the uninterrupted run
    header["config"]["skip_solve_for_odometry"] = False
    plain = _write(arrays, header, tmp_path / "v4plain.npz")
    c = _restored(a, plain)
    reference = copy.copy(a)
    reference.front_end = copy.deepcopy(a.front_end)
    reference.results = []
    reference.smoother = SlidingWindowSmoother.load(
        _write(arrays, dict(_header(arrays), config=header["config"]), tmp_path / "v5plain.npz")
    )
    assert _picture(c.smoother) == _picture(reference.smoother)
    for _ in range(10):
        c.run(1)
        reference.run(1)
        assert _result(c.results[-1]) == _result(reference.results[-1])
        assert _picture(c.smoother) == _picture(reference.smoother)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("converged", 1),
        ("converged", "true"),
        ("converged", None),
        ("kept_rows", 0),
        ("kept_rows", [True]),
    ],
)
def test_a_bad_solve_field_is_refused_naming_it(
    shortcut_run: tuple[Driver, Path], tmp_path: Path, field: str, value: Any
) -> None:
    arrays = _arrays(shortcut_run[1])
    header = _header(arrays)
    header["solve"][field] = value
    with pytest.raises(CheckpointError, match=rf"'solve\.{field}' must be true or false"):
        SlidingWindowSmoother.load(_write(arrays, header, tmp_path / "bad.npz"))


@pytest.mark.parametrize("value", ["1e-5", -1.0, True, float("nan"), float("inf"), [1e-5]])
def test_a_bad_lambda_final_is_refused_naming_it(
    shortcut_run: tuple[Driver, Path], tmp_path: Path, value: Any
) -> None:
    arrays = _arrays(shortcut_run[1])
    header = _header(arrays)
    header["solve"]["lambda_final"] = value
    with pytest.raises(CheckpointError, match=r"'solve\.lambda_final' must be null or a finite"):
        SlidingWindowSmoother.load(_write(arrays, header, tmp_path / "bad.npz"))


@pytest.mark.parametrize(
    ("policy", "map_size"), [("pl", 0), ("oc", 0), ("oc", None), ("inv", None)]
)
def test_a_restored_smoother_carries_its_lambda(
    policy: str, map_size: int | None, tmp_path: Path
) -> None:
    """With ``carry_lambda`` the next solve starts at the lambda the last one ended with; the
    checkpoint keeps it (format version 6), so the restored smoother continues bit for bit.
    A version 5 file has no lambda: its first solve starts at ``lambda_initial``.

    (std is left out: its solves end on an accepted step, below ``lambda_initial``, on this
    stream, where a carried lambda does not act.)"""
    a = Driver(_stream(False), make_smoother(policy, map_size=map_size, carry_lambda=True))
    a.run(20)
    lambda_initial = a.smoother.config.lambda_initial
    # a carried lambda acts only above lambda_initial, after a converged solve: save there
    while not (a.results[-1].converged and a.results[-1].lambda_final > lambda_initial):
        assert a.k < N_STEPS - 30, "no solve of the stream ends above lambda_initial"
        a.run(1)
    path = a.smoother.save(tmp_path / "k.npz")
    assert _header(_arrays(path))["solve"]["lambda_final"] == a.results[-1].lambda_final
    b = _restored(a, path)
    arrays = _arrays(path)
    header = _header(arrays)
    del header["solve"]["lambda_final"]
    header["version"] = 5
    old = _restored(a, _write(arrays, header, tmp_path / "v5.npz"))
    assert _picture(b.smoother) == _picture(a.smoother) == _picture(old.smoother)
    for step in range(30):
        a.run(1)
        b.run(1)
        old.run(1)
        assert _result(b.results[-1]) == _result(a.results[-1]), f"step {a.k}"
        assert _picture(b.smoother) == _picture(a.smoother), f"step {a.k}"
        if step == 0:  # the version 5 file's first solve started at lambda_initial
            assert _result(old.results[-1]) != _result(a.results[-1])


@pytest.mark.parametrize(
    "solve",
    [
        None,
        "missing",
        {"converged": True},
        {"converged": True, "kept_rows": True},
        [True, True],
        {"converged": True, "kept_rows": True, "lambda_final": 1e-5, "extra": 1},
    ],
)
def test_a_malformed_solve_record_is_refused(
    shortcut_run: tuple[Driver, Path], tmp_path: Path, solve: Any
) -> None:
    arrays = _arrays(shortcut_run[1])
    header = _header(arrays)
    if solve == "missing":
        del header["solve"]
    else:
        header["solve"] = solve
    with pytest.raises(CheckpointError, match="field 'solve' must be an object"):
        SlidingWindowSmoother.load(_write(arrays, header, tmp_path / "bad.npz"))


def test_kept_rows_on_an_empty_window_are_refused(tmp_path: Path) -> None:
    path = SlidingWindowSmoother(max_poses=5).save(tmp_path / "empty.npz")
    arrays = _arrays(path)
    header = _header(arrays)
    assert header["solve"] == {"converged": False, "kept_rows": False, "lambda_final": None}
    assert SlidingWindowSmoother.load(path).kept_rows is None
    header["solve"]["kept_rows"] = True
    with pytest.raises(CheckpointError, match=r"'solve\.kept_rows' is true"):
        SlidingWindowSmoother.load(_write(arrays, header, tmp_path / "bad.npz"))


def test_after_a_failed_update_the_restored_smoother_continues_as_before_it(
    shortcut_run: tuple[Driver, Path], tmp_path: Path
) -> None:
    """A failed update leaves the last solve's record (kept rows, convergence, lambda) as it
    was: a checkpoint then holds the same record as one saved before the failure, and the
    restored smoother skips its next odometry step as the saved one does."""
    a, _ = shortcut_run
    a = _restored(a, shortcut_run[1])  # a copy to spoil
    a.smoother.update(newFactors=[])  # an update with nothing to do: still converged
    before = a.smoother.save(tmp_path / "before.npz")
    kept = a.smoother.kept_rows
    assert kept is not None
    unknown = gtsam.symbol("x", 10_000)
    with pytest.raises(UnknownKeyError):
        a.smoother.update([OdometryFactor(unknown, unknown + 1, [1.0, 0, 0], [0.1] * 3)])
    assert a.smoother.kept_rows is kept
    path = a.smoother.save(tmp_path / "failed.npz")
    assert _header(_arrays(path))["solve"] == _header(_arrays(before))["solve"]
    assert _header(_arrays(path))["solve"]["converged"] is True
    assert _header(_arrays(path))["solve"]["kept_rows"] is True
    b = _restored(a, path)
    assert b.smoother.kept_rows is not None
    assert _picture(b.smoother) == _picture(a.smoother)
    for _ in range(5):
        a.run(1)
        b.run(1)
        assert _result(b.results[-1]) == _result(a.results[-1])
        assert _picture(b.smoother) == _picture(a.smoother)
    assert any(r.solve_skipped for r in a.results)


def test_a_refused_checkpoint_leaves_the_smoother_unchanged(
    shortcut_run: tuple[Driver, Path], tmp_path: Path
) -> None:
    """Loading a bad file raises before anything is built: the smoother the caller holds (and
    one loaded from a good file afterwards) is exactly as it was and continues as before."""
    a, path = shortcut_run
    held = _restored(a, path)
    twin = _restored(a, path)
    before = _picture(held.smoother)
    arrays = _arrays(path)
    bad = []
    header = _header(arrays)
    header["solve"]["converged"] = "yes"
    bad.append(_write(arrays, header, tmp_path / "converged.npz"))
    bad.append(
        _write(
            dict(arrays, **{"estimate.data": arrays["estimate.data"][:-1]}),
            _header(arrays),
            tmp_path / "short.npz",
        )
    )
    (tmp_path / "truncated.npz").write_bytes(path.read_bytes()[:1000])
    bad.append(tmp_path / "truncated.npz")
    for p in bad:
        with pytest.raises(CheckpointError):
            held.smoother = SlidingWindowSmoother.load(p)
    assert _picture(held.smoother) == before
    assert _picture(SlidingWindowSmoother.load(path)) == before
    for _ in range(5):
        held.run(1)
        twin.run(1)
        assert _result(held.results[-1]) == _result(twin.results[-1])
        assert _picture(held.smoother) == _picture(twin.smoother)
    assert held.results[0].solve_skipped


def test_a_file_written_before_the_solve_record_continues_bitwise() -> None:
    """``tests/data/checkpoint_v4_oc_map.npz`` was written by format version 4 (main at
    4e628be): ``Driver(small_stream(200, seed=1, field_of_view_deg=180.0), make_smoother("oc",
    map_size=None))`` after 120 steps, then ``save``. It loads (no ``solve`` field: not
    converged, the kept rows rebuilt) and continues bit for bit as the uninterrupted run."""
    a = Driver(_stream(True), make_smoother("oc", map_size=None))
    a.run(CHECKPOINT_AT)
    path = Path(__file__).parent / "data" / "checkpoint_v4_oc_map.npz"
    assert _header(_arrays(path))["version"] == 4
    b = _restored(a, path)
    assert b.smoother.kept_rows is not None
    assert _picture(b.smoother) == _picture(a.smoother)
    reactivated = 0
    for _ in range(N_STEPS - CHECKPOINT_AT):
        a.run(1)
        b.run(1)
        assert _result(b.results[-1]) == _result(a.results[-1]), f"step {a.k}"
        assert _picture(b.smoother) == _picture(a.smoother), f"step {a.k}"
        reactivated += len(a.results[-1].reactivated_keys)
    assert reactivated > 0
