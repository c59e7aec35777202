"""Checkpoint / restore: bit-identical continuation, named errors for bad files."""

from __future__ import annotations

import copy
import io
import json
import zipfile
from pathlib import Path

import gtsam
import numpy as np
import pytest
from _streams import Driver, L, X, make_smoother, small_stream

from swf_gtsam.errors import CheckpointError
from swf_gtsam.factors import BearingRangeFactor, OdometryFactor, PriorFactor
from swf_gtsam.window import SlidingWindowSmoother
from swf_gtsam.window.checkpoint import FORMAT_VERSION


def _picture(sm: SlidingWindowSmoother) -> dict:
    st = sm.state
    out: dict = {"estimate": {k: v.tolist() for k, v in st.estimate.items()}}
    out["cov"] = {k: sm.marginalCovariance(k).tolist() for k in st.kinds if k not in st.held_out}
    out["timestamps"] = dict(st.timestamps)
    out["slots"] = list(st.factors)
    p = st.prior
    out["prior"] = (
        None
        if p is None
        else (
            p.keys,
            p.information.tolist(),
            p.gradient.tolist(),
            p.constant,
            {k: v.tolist() for k, v in p.expansion_point.items()},
            {k: v.tolist() for k, v in p.prior_estimates.items()},
        )
    )
    out["map"] = sorted(st.map_keys)
    out["book"] = (
        dict(st.kinds),
        dict(st.marginalized),
        dict(st.tracks),
        sorted(st.held_out),
        dict(st.last_seen),
        dict(st.entry_order),
        dict(st.pose_order),
        st.sequence,
        st.next_slot,
        {k: v.tolist() for k, v in st.delta.items()},
    )
    return out


@pytest.mark.parametrize("policy", ["oc", "pl", "std"])
def test_restored_smoother_continues_bit_identically(policy: str, tmp_path: Path) -> None:
    stream = small_stream(60, seed=3)
    a = Driver(stream, make_smoother(policy))
    a.run(30)
    path = a.smoother.save(tmp_path / "ckpt.npz")
    b = copy.copy(a)
    b.front_end = copy.deepcopy(a.front_end)
    b.results = []
    b.smoother = SlidingWindowSmoother.load(path)
    assert _picture(b.smoother) == _picture(a.smoother)
    for _ in range(30):
        a.run(1)
        b.run(1)
        assert _picture(b.smoother) == _picture(a.smoother)  # exact ==, not allclose
    assert a.smoother.marginal_prior() is not None
    assert b.smoother.summary() == a.smoother.summary()


@pytest.mark.parametrize("policy", ["oc", "std"])
def test_restored_smoother_with_a_map_continues_bitwise(policy: str, tmp_path: Path) -> None:
    stream = small_stream(260, seed=1)
    a = Driver(stream, make_smoother(policy, map_size=None))
    a.run(160)
    assert len(a.smoother.map_keys()) > 10
    path = a.smoother.save(tmp_path / "map.npz")
    b = copy.copy(a)
    b.front_end = copy.deepcopy(a.front_end)
    b.results = []
    b.smoother = SlidingWindowSmoother.load(path)
    assert b.smoother.map_size is None
    assert _picture(b.smoother) == _picture(a.smoother)
    reactivated = 0
    for _ in range(100):
        a.run(1)
        b.run(1)
        assert b.results[-1].reactivated_keys == a.results[-1].reactivated_keys
        reactivated += len(a.results[-1].reactivated_keys)
        assert _picture(b.smoother) == _picture(a.smoother)  # exact ==, map covariances too
    assert reactivated > 0


def test_version_2_checkpoint_loads_without_a_map(tmp_path: Path) -> None:
    sm = Driver(small_stream(40, seed=3), make_smoother("oc"))
    sm.run()
    path = sm.smoother.save(tmp_path / "v3.npz")
    with np.load(path, allow_pickle=False) as npz:
        arrays = {name: npz[name] for name in npz.files}
    header = json.loads(arrays["header"].tobytes().decode())
    del header["config"]["map_size"]
    header["version"] = 2
    arrays["header"] = np.frombuffer(json.dumps(header).encode(), dtype=np.uint8)
    arrays.pop("map_keys.keys")
    np.savez(tmp_path / "v2.npz", **arrays)
    old = SlidingWindowSmoother.load(tmp_path / "v2.npz")
    assert old.map_size == 0 and old.map_keys() == []
    assert _picture(old) == _picture(sm.smoother)


def test_inv_checkpoint_without_the_departed_sum_loads_with_zeros(tmp_path: Path) -> None:
    """Files written before ``InvariantPrior.departed`` existed read it as zeros; a bad shape
    is refused."""
    driver = Driver(small_stream(60, seed=3), make_smoother("inv"))
    driver.run()
    prior = driver.smoother.state.prior
    assert prior.departed[2] > 0  # type: ignore[union-attr]
    path = driver.smoother.save(tmp_path / "inv.npz")
    old = _rewrite(path, tmp_path / "old.npz", lambda a: a.pop("prior.departed"))
    loaded = SlidingWindowSmoother.load(old).state.prior
    assert loaded.departed == (0.0, 0.0, 0.0)  # type: ignore[union-attr]
    assert loaded.centre == prior.centre  # type: ignore[union-attr]

    def bad(arrays: dict) -> None:
        arrays["prior.departed"] = np.zeros(2)

    with pytest.raises(CheckpointError, match="departed"):
        SlidingWindowSmoother.load(_rewrite(path, tmp_path / "bad.npz", bad))


def test_inconsistent_map_in_a_checkpoint_is_refused(tmp_path: Path) -> None:
    driver = Driver(small_stream(140, seed=1), make_smoother("std", map_size=None))
    driver.run()
    path = driver.smoother.save(tmp_path / "map.npz")
    window_pose = X(139)

    def bad_key(arrays: dict) -> None:
        arrays["map_keys.keys"] = np.append(arrays["map_keys.keys"], np.uint64(window_pose))

    with pytest.raises(CheckpointError, match="map landmarks"):
        SlidingWindowSmoother.load(_rewrite(path, tmp_path / "bad.npz", bad_key))

    def no_map(arrays: dict) -> None:
        h = json.loads(arrays["header"].tobytes().decode())
        h["config"]["map_size"] = 0
        arrays["header"] = np.frombuffer(json.dumps(h).encode(), dtype=np.uint8)

    with pytest.raises(CheckpointError, match="map_size is 0"):
        SlidingWindowSmoother.load(_rewrite(path, tmp_path / "zero.npz", no_map))


def test_a_pose_without_its_order_in_a_checkpoint_is_refused(tmp_path: Path) -> None:
    """The solve reads the poses from ``pose_order``: a file that drops one is garbled."""
    driver = Driver(small_stream(40, seed=3), make_smoother("oc", map_size=None))
    driver.run()
    path = driver.smoother.save(tmp_path / "poses.npz")
    SlidingWindowSmoother.load(path)  # as written: loads

    def drop_first(arrays: dict) -> None:
        for name in ("pose_order.keys", "pose_order.time", "pose_order.seq"):
            arrays[name] = arrays[name][1:]

    with pytest.raises(CheckpointError, match="pose_order"):
        SlidingWindowSmoother.load(_rewrite(path, tmp_path / "bad.npz", drop_first))


def _lm_huber_smoother() -> SlidingWindowSmoother:
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(7)
    params.setlambdaInitial(1e-3)
    params.setlambdaFactor(3.0)
    sm = SlidingWindowSmoother(3.0, params, max_poses=4, linearization="pl", max_step=0.5)
    huber = gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Huber.Create(1.345),
        gtsam.noiseModel.Diagonal.Sigmas([0.1, 0.2]),
    )
    cauchy = gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Cauchy.Create(
            0.8, gtsam.noiseModel.mEstimator.Cauchy.ReweightScheme.Scalar
        ),
        gtsam.noiseModel.Gaussian.Covariance(np.array([[0.01, 0.002], [0.002, 0.04]])),
    )
    sm.update(
        [PriorFactor(X(0), [0, 0, 0], gtsam.noiseModel.Isotropic.Sigma(3, 1e-3))],
        {X(0): gtsam.Pose2()},
        {X(0): 0.0},
    )
    for k in range(1, 8):
        odo = OdometryFactor(X(k - 1), X(k), [1.0, 0, 0.1], gtsam.noiseModel.Unit.Create(3))
        lm = L(k % 3)
        fs = [odo, BearingRangeFactor(X(k), lm, [0.3, 4.0], huber if k % 2 else cauchy)]
        values: dict = {X(k): gtsam.Pose2(k, 0.1 * k, 0.1 * k)}
        stamps = {X(k): float(k), lm: float(k)}
        if k <= 3:
            values[lm] = np.array([k + 3.0, 2.0])
        sm.update(fs, values, stamps)
    return sm


def test_lm_params_robust_models_and_time_window_round_trip(tmp_path: Path) -> None:
    sm = _lm_huber_smoother()
    path = sm.save(tmp_path / "lm.npz")
    back = SlidingWindowSmoother.load(path)
    p, q = sm.params(), back.params()
    assert isinstance(q, gtsam.LevenbergMarquardtParams)
    assert q.getMaxIterations() == 7 and q.getlambdaFactor() == p.getlambdaFactor()
    assert back.smootherLag() == 3.0 and back.max_step == 0.5 and back.max_poses == 4
    assert _picture(back) == _picture(sm)
    for f, g in zip(sm.state.factors.values(), back.state.factors.values(), strict=True):
        assert type(f) is type(g) and f.keys == g.keys
        assert type(f.noise.model) is type(g.noise.model)
        np.testing.assert_array_equal(f.noise.sqrt_information, g.noise.sqrt_information)
        if f.noise.robust is not None:
            assert f.noise.robust.serialize() == g.noise.robust.serialize()
    for k in range(8, 12):
        for s in (sm, back):
            s.update(
                [
                    OdometryFactor(X(k - 1), X(k), [1.0, 0, 0.1], [0.1] * 3),
                    BearingRangeFactor(X(k), L(k % 3), [0.2, 3.0], [0.1, 0.2]),
                ],
                {X(k): gtsam.Pose2(k, 0.1 * k, 0.1 * k)},
                {X(k): float(k), L(k % 3): float(k)},
            )
        assert _picture(back) == _picture(sm)


def test_robust_model_whose_parameter_cannot_be_read_is_refused(tmp_path: Path) -> None:
    sm = SlidingWindowSmoother(max_poses=5)
    mest = gtsam.noiseModel.mEstimator.GemanMcClure
    grad = list(mest.GradScheme.__members__.values())[-1]
    assert int(grad) != 0  # not the default scheme: a second parameter serialize() shows
    weird = gtsam.noiseModel.Robust.Create(
        mest.Create(2.0, grad), gtsam.noiseModel.Isotropic.Sigma(3, 1e-3)
    )
    sm.update([PriorFactor(X(0), [0, 0, 0], weird)], {X(0): gtsam.Pose2()}, {X(0): 0.0})
    with pytest.raises(CheckpointError, match="robust estimator"):
        sm.save(tmp_path / "w.npz")
    assert not (tmp_path / "w.npz").exists()


@pytest.fixture(scope="module")
def good_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = Driver(small_stream(30, seed=1), make_smoother("oc"))
    d.run()
    return d.smoother.save(tmp_path_factory.mktemp("ck") / "good.npz")


def _rewrite(src: Path, dst: Path, edit) -> Path:  # type: ignore[no-untyped-def]
    with np.load(src, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    edit(arrays)
    np.savez(dst, **arrays)
    return dst


def _with_header(arrays: dict, **changes: object) -> None:
    h = json.loads(arrays["header"].tobytes().decode())
    h.update(changes)
    arrays["header"] = np.frombuffer(json.dumps(h).encode(), dtype=np.uint8)


def test_bad_files_raise_checkpoint_error(good_file: Path, tmp_path: Path) -> None:
    raw = good_file.read_bytes()
    rng = np.random.default_rng(0)
    cases: dict[str, Path] = {}
    for n in (0, 10, len(raw) // 2, len(raw) - 5):
        p = tmp_path / f"trunc{n}.npz"
        p.write_bytes(raw[:n])
        cases[f"truncated at {n}"] = p
    garbled = bytearray(raw)
    for i in rng.integers(100, len(raw) - 100, size=50):
        garbled[int(i)] ^= 0xFF
    (tmp_path / "garbled.npz").write_bytes(bytes(garbled))
    cases["garbled"] = tmp_path / "garbled.npz"
    (tmp_path / "random.bin").write_bytes(rng.bytes(4096))
    cases["random file"] = tmp_path / "random.bin"
    np.savez(tmp_path / "foreign.npz", a=np.arange(3))
    cases["foreign npz"] = tmp_path / "foreign.npz"
    cases["newer version"] = _rewrite(
        good_file, tmp_path / "newer.npz", lambda a: _with_header(a, version=FORMAT_VERSION + 1)
    )
    cases["other format"] = _rewrite(
        good_file, tmp_path / "other.npz", lambda a: _with_header(a, format="something")
    )
    cases["missing array"] = _rewrite(
        good_file, tmp_path / "missing.npz", lambda a: a.pop("estimate.data")
    )
    cases["short array"] = _rewrite(
        good_file,
        tmp_path / "short.npz",
        lambda a: a.__setitem__("prior.information", a["prior.information"][:-1]),
    )
    cases["pickled object array"] = tmp_path / "pickled.npz"
    buf = io.BytesIO()
    np.save(buf, np.array([{"x": 1}], dtype=object), allow_pickle=True)
    with zipfile.ZipFile(cases["pickled object array"], "w") as z:
        z.writestr("header.npy", buf.getvalue())
    (tmp_path / "dir.npz").mkdir()
    cases["a directory"] = tmp_path / "dir.npz"
    cases["no such file"] = tmp_path / "nope.npz"
    for name, path in cases.items():
        with pytest.raises(CheckpointError):
            SlidingWindowSmoother.load(path)
        # (name kept for the failure message)
        assert name


def test_newer_version_message(good_file: Path, tmp_path: Path) -> None:
    p = _rewrite(good_file, tmp_path / "n.npz", lambda a: _with_header(a, version=99))
    with pytest.raises(CheckpointError, match="version 99 is newer"):
        SlidingWindowSmoother.load(p)
