"""``benchmarks/step_floor.py``: the floor replay counts and files the update's numerical calls."""

from __future__ import annotations

import dataclasses

import numpy as np
import scipy.linalg.lapack
from _benchmarks import load_benchmark

from swf_gtsam.factors import kernels
from swf_gtsam.window import marginalization, solver


def test_copies_keep_the_memory_layout_and_write_flag() -> None:
    floor = load_benchmark("step_floor")
    base = np.arange(24.0).reshape(4, 6)
    strided = floor._copy(base[:, ::2])
    assert not (strided.flags.c_contiguous or strided.flags.f_contiguous)
    assert np.array_equal(strided, base[:, ::2])
    fortran = floor._copy(np.asfortranarray(base))
    assert fortran.flags.f_contiguous and not fortran.flags.c_contiguous
    frozen = base.copy()
    frozen.setflags(write=False)
    copy = floor._copy(frozen)
    assert not copy.flags.writeable and copy is not frozen and np.array_equal(copy, frozen)


def test_floor_replay_files_every_trial_and_restores_the_package() -> None:
    floor = load_benchmark("step_floor")
    stream = floor.bench.load_stream("sim", 60)
    config = floor.bench.bench_config(0)
    plain = (
        scipy.linalg.lapack.dpotrf, kernels._ACCUMULATE, kernels._LOOPS, solver.window_system,
        solver.solve_damped, solver.optimize, marginalization.marginalize,
    )  # fmt: skip
    # the replay checks that it reproduces the recorded run (else RuntimeError)
    out = floor.floor_replay(floor.lock.record_ours(stream, "oc", config), 1)
    after = (
        scipy.linalg.lapack.dpotrf, kernels._ACCUMULATE, kernels._LOOPS, solver.window_system,
        solver.solve_damped, solver.optimize, marginalization.marginalize,
    )  # fmt: skip
    assert all(a is b for a, b in zip(plain, after, strict=True))
    # one damped dpotrf per LM trial; the fold's Cholesky is inside its Schur unit
    assert np.array_equal(out["counts"]["factor"], out["trials"])
    assert (out["builds"] >= 1).all() and (out["trials"] >= out["builds"]).all()
    assert out["rejected_trials"].sum() > 0 and (out["rejected_trials"] <= out["trials"]).all()
    # work is filed as rejected exactly where a trial was rejected, as accepted where one was
    # accepted (an update that starts at its optimum rejects every trial)
    rejected = sum(out["times"][c, "rejected"] for c in floor.FLOOR)
    assert np.array_equal(rejected > 0, out["rejected_trials"] > 0)
    accepted = sum(out["times"][c, "accepted"] for c in floor.FLOOR)
    assert np.array_equal(accepted > 0, out["rejected_trials"] < out["trials"])
    assert (out["rejected_trials"] < out["trials"]).any()
    assert (out["size"] > 0).all()
    # at one iteration per update: one system build each
    capped = dataclasses.replace(config, iterations=1)
    one = floor.floor_replay(floor.lock.record_ours(stream, "oc", capped), 1)
    assert (one["builds"] == 1).all()
