"""Result files: hostile files are refused before they cost memory, saves cannot be redirected."""

from __future__ import annotations

import dataclasses
import errno
import io
import json
import os
import threading
import tracemalloc
import zipfile

import numpy as np
import pytest

import cacc_mpc
from cacc_mpc import scenarios
from cacc_mpc.errors import ConfigError, ResultFileError
from cacc_mpc.result import MAX_META_DEPTH, Result

MB = 2**20


@pytest.fixture(scope="module")
def result():
    return cacc_mpc.simulate(scenarios.paper_braking(controller="ctg", duration_s=5.0))  # 3 cars, 501 steps


@pytest.fixture(scope="module")
def good(result, tmp_path_factory):
    return result.save(tmp_path_factory.mktemp("good") / "good.npz")


def npy(array) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, np.asanyarray(array), allow_pickle=False)
    return buffer.getvalue()


def npy_header(shape, dtype="<f8") -> bytes:
    """A version 1.0 .npy header declaring ``shape`` (no data)."""
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, {"descr": dtype, "fortran_order": False, "shape": shape})
    return buffer.getvalue()


def rewrite(good, path, members=None, zeros=None):
    """A copy of ``good`` with some members replaced by ``members`` (name -> .npy bytes) and,
    for ``zeros = {name: (header, n_bytes)}``, members of a header followed by ``n_bytes``
    zero bytes, streamed (deflate packs them about 1000:1)."""
    members, zeros = members or {}, zeros or {}
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            name = info.filename.removesuffix(".npy")
            if name in zeros:
                header, n_bytes = zeros[name]
                with dst.open(info.filename, "w", force_zip64=True) as stream:
                    stream.write(header)
                    chunk = bytes(MB)
                    for start in range(0, n_bytes, MB):
                        stream.write(chunk[: min(MB, n_bytes - start)])
            else:
                dst.writestr(info.filename, members.get(name, src.read(info)))
    return path


def meta_of(good) -> dict:
    with np.load(good) as data:
        return json.loads(str(data["meta"]))


def load_peak(path, **kwargs):
    """The error ``Result.load`` raises and the peak of the memory traced meanwhile."""
    tracemalloc.start()
    try:
        with pytest.raises(ResultFileError) as caught:
            Result.load(path, **kwargs)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    return str(caught.value), peak


# --- sizes: checked from the archive's directory and the .npy headers, before any data -----


def test_a_zip_bomb_member_is_refused_unread(good, tmp_path):
    # gap_m's header declares the right (3, 501) floats, but 200 MiB of zeros follow it
    # (the file is about 200 kB): refused from the stored size, with no inflating
    bomb = rewrite(good, tmp_path / "bomb.npz", zeros={"gap_m": (npy_header((3, 501)), 200 * MB)})
    assert bomb.stat().st_size < 1 * MB
    message, peak = load_peak(bomb)
    assert "gap_m declares shape (3, 501)" in message and str(bomb) in message
    assert peak < 50 * MB


def test_a_header_declaring_2_to_the_40_floats_is_refused(good, tmp_path):
    # the forged header holds 8 bytes of data; numpy would allocate 8 TiB for it
    for name, shape in (("gap_m", (2**20, 2**20)), ("time_s", (2**40,))):
        forged = rewrite(good, tmp_path / f"{name}.npz", members={name: npy_header(shape) + bytes(8)})
        message, peak = load_peak(forged)
        assert f"{name} declares shape {shape}" in message and "stores 8 bytes" in message
        assert peak < 50 * MB


def test_shapes_are_checked_against_the_time_axis_before_reading(good, tmp_path):
    # a consistent member of 3 × 5 million floats (120 MB of zeros) where the time axis has 501
    bomb = rewrite(good, tmp_path / "long.npz", zeros={"speed_mps": (npy_header((3, 5_000_000)), 120_000_000)})
    message, peak = load_peak(bomb)
    assert "speed_mps has shape (3, 5000000)" in message and "expected (3, 501)" in message
    assert peak < 50 * MB


def test_a_consistent_file_larger_than_max_bytes_is_refused(good, tmp_path):
    # every array of the declared shape and size, 80 MB of zeros in all: within the shapes,
    # beyond a stated maximum of 20 MiB, so refused before any array is read
    steps = 400_000
    zeros = {"time_s": (npy_header((steps,)), 8 * steps)}
    for name in cacc_mpc.result.SIGNALS:
        dtype = {"mode": "|i1", "solver_status": "|i1", "iterations": "<i4"}.get(name, "<f8")
        zeros[name] = (npy_header((3, steps), dtype), 3 * steps * np.dtype(dtype).itemsize)
    big = rewrite(good, tmp_path / "big.npz", zeros=zeros)
    message, peak = load_peak(big, max_bytes=20 * MB)
    assert f"more than max_bytes = {20 * MB} bytes" in message
    assert peak < 50 * MB
    with pytest.raises(ConfigError, match="max_bytes must be a positive integer"):
        Result.load(good, max_bytes=0)


def test_deeply_nested_metadata_is_refused(good, tmp_path):
    meta = meta_of(good)
    for depth in (100_000, MAX_META_DEPTH + 1):
        meta["metadata"] = {"config": "__nest__"}
        text = json.dumps(meta).replace('"__nest__"', "[" * depth + "]" * depth)
        nested = rewrite(good, tmp_path / f"nested{depth}.npz", members={"meta": npy(np.array(text))})
        message, peak = load_peak(nested)
        assert f"nests deeper than {MAX_META_DEPTH} levels" in message
        assert peak < 50 * MB


# --- values ----------------------------------------------------------------------------------


def test_codes_out_of_range_are_refused(result, good, tmp_path):
    mode = result.mode.copy()
    mode[1, 7] = 99
    status = result.solver_status.copy()
    status[2, 3] = 5
    iterations = result.iterations.copy()
    iterations[1, 0] = -1
    cases = {
        "mode": (mode, "mode code 99 of vehicle 1 at step 7 is not a Mode (codes 0.."),
        "solver_status": (status, "solver_status code 5 of vehicle 2 at step 3 is not a SolverStatus (codes 0..2)"),
        "iterations": (iterations, "iterations must be >= 0, got -1"),
    }
    for name, (values, words) in cases.items():
        path = rewrite(good, tmp_path / f"{name}.npz", members={name: npy(values)})
        with pytest.raises(ResultFileError, match=words.replace("(", r"\(").replace(")", r"\)").replace(".", r"\.")):
            Result.load(path)


def test_an_irregular_time_axis_is_refused(result, good, tmp_path):
    for k, change in ((10, 0.003), (400, np.nan)):
        time_s = result.time_s.copy()
        time_s[k] += change
        path = rewrite(good, tmp_path / f"time{k}.npz", members={"time_s": npy(time_s)})
        with pytest.raises(ResultFileError, match="time_s"):
            Result.load(path)
    # np.arange(n) * dt of an hour at 100 Hz is regular within the tolerance
    hour = np.arange(360_001) * 0.01
    cacc_mpc.result._check_time_axis(lambda why: AssertionError(why), hour)


@pytest.mark.parametrize(
    ("key", "value", "words"),
    [
        ("controller_names", "abc", "'controller_names' must be a list of names, got 'abc'"),
        ("scenario_name", 5, "'scenario_name' must be a string, got 5"),
        ("metadata", [1, 2], "'metadata' must be a JSON object"),
        ("collisions", [[1.0, 7, 0]], "collision [1.0, 7, 0] must be [time_s, follower 1..2, leader 0..2]"),
        ("wall_time_s", "fast", "'wall_time_s' must be a number"),
        ("diagnostics", ["gap_m"], "clash with other signals"),
    ],
)
def test_metadata_of_the_wrong_type_is_refused(good, tmp_path, key, value, words):
    meta = meta_of(good)
    meta[key] = value
    if key == "diagnostics":
        extra = {"diagnostic__gap_m": npy(np.zeros((3, 501)))}
    else:
        extra = {}
    path = rewrite(good, tmp_path / "meta.npz", members={"meta": npy(np.array(json.dumps(meta))), **extra})
    with zipfile.ZipFile(path, "a") as archive:
        for name, data in extra.items():
            archive.writestr(name + ".npy", data)
    with pytest.raises(ResultFileError) as caught:
        Result.load(path)
    assert words in str(caught.value)


def test_a_good_file_still_loads_whole(result, good):
    back = Result.load(good)
    for name in (*cacc_mpc.result.SIGNALS, "time_s", "vehicle_length_m"):
        np.testing.assert_array_equal(getattr(back, name), getattr(result, name))
    assert back.controller_names == result.controller_names and back.metadata == json.loads(json.dumps(result.metadata))
    assert len(back.to_dataframe()) == 3 * 501


# --- saving ----------------------------------------------------------------------------------


def test_save_needs_a_file_name(result, tmp_path):
    for bad in ("", tmp_path / "folder" / ""):
        with pytest.raises(ConfigError, match=r"Result\.save path must name a file"):
            result.save(str(bad) + ("/" if bad else ""))
    (tmp_path / "d.npz").mkdir()
    with pytest.raises(ConfigError, match="is a folder"):
        result.save(tmp_path / "d")
    with pytest.raises(ResultFileError, match="needs the path of a result file, got ''"):
        Result.load("")


def test_save_does_not_follow_a_planted_symlink(result, tmp_path):
    # another user plants links at the names a predictable scheme would use; the victim
    # file keeps its content and the result lands where it was asked to
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    out = tmp_path / "out"
    out.mkdir()
    for name in (f".run.npz.{os.getpid()}.partial", ".run.npz.partial", "run.npz.partial"):
        (out / name).symlink_to(victim)
    path = result.save(out / "run")
    assert victim.read_text() == "precious"
    assert Result.load(path).scenario_name == result.scenario_name
    assert sorted(p.name for p in out.iterdir() if not p.is_symlink()) == ["run.npz"]


def test_saved_file_has_the_mode_of_a_new_file(result, tmp_path):
    old = os.umask(0o027)
    try:
        path = result.save(tmp_path / "run")
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o640


def test_two_threads_saving_one_path_leave_one_complete_file(result, tmp_path):
    other = cacc_mpc.simulate(scenarios.paper_braking(controller="acc", duration_s=5.0))
    path = tmp_path / "shared.npz"
    barrier = threading.Barrier(2, timeout=20)
    errors = []

    def save(r):
        try:
            for _ in range(15):
                barrier.wait()
                r.save(path)
        except Exception as err:  # collected for the assertion
            errors.append(err)
            barrier.abort()  # the other thread stops waiting

    threads = [threading.Thread(target=save, args=(r,), daemon=True) for r in (result, other)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=60)
    assert not errors
    back = Result.load(path)
    assert back.controller_names[1] in ("ctg", "acc")
    source = result if back.controller_names[1] == "ctg" else other
    np.testing.assert_array_equal(back.accel_mps2, source.accel_mps2)
    assert [p.name for p in tmp_path.iterdir()] == ["shared.npz"]


def test_a_failed_save_keeps_the_old_file_and_leaves_no_temporary(result, tmp_path, monkeypatch):
    path = result.save(tmp_path / "run.npz")
    before = path.read_bytes()

    def disk_full(stream, **arrays):
        stream.write(b"PK\x03\x04 half a file")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(np, "savez_compressed", disk_full)
    with pytest.raises(OSError, match="No space left"):
        result.save(path)
    assert path.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["run.npz"]


# --- the per-vehicle settings (format version 2) and files of earlier versions ---------------


def test_time_gap_and_standstill_gap_round_trip(result, good):
    back = Result.load(good)
    assert back.time_gap_s.tolist()[1:] == [1.1, 1.1] and back.standstill_gap_m.tolist()[1:] == [2.0, 2.0]
    np.testing.assert_array_equal(back.time_gap_s, result.time_gap_s)
    np.testing.assert_array_equal(back.standstill_gap_m, result.standstill_gap_m)
    assert np.isnan(back.time_gap_s[0]) and meta_of(good)["format_version"] == 2


def _as_version_1(good, path, metadata=None):
    """``good`` as an earlier release wrote it: format version 1, the settings only as
    metadata lists (or as ``metadata`` says)."""
    meta = meta_of(good)
    meta["format_version"] = 1
    if metadata is not None:
        meta["metadata"] = metadata
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            name = info.filename.removesuffix(".npy")
            if name in ("time_gap_s", "standstill_gap_m"):
                continue
            dst.writestr(info.filename, npy(np.array(json.dumps(meta))) if name == "meta" else src.read(info))
    return path


def test_a_version_1_file_takes_the_settings_from_its_metadata(good, tmp_path):
    back = Result.load(_as_version_1(good, tmp_path / "v1.npz"))
    assert back.time_gap_s.tolist()[1:] == [1.1, 1.1] and back.standstill_gap_m.tolist()[1:] == [2.0, 2.0]
    assert back.metadata["time_gap_s"][1] == 1.1  # old readers keep working
    bare = Result.load(_as_version_1(good, tmp_path / "v1_bare.npz", metadata={"seed": 0}))
    assert np.isnan(bare.time_gap_s).all() and np.isnan(bare.standstill_gap_m).all()


def test_a_version_1_file_with_bad_settings_is_refused(good, tmp_path):
    path = _as_version_1(good, tmp_path / "v1_bad.npz", metadata={"time_gap_s": [1.0, "x", 2.0]})
    with pytest.raises(ResultFileError, match=r"'time_gap_s' must be 3 numbers \(one per vehicle\)"):
        Result.load(path)


def test_a_version_2_file_without_the_settings_is_refused(good, tmp_path):
    path = tmp_path / "v2_missing.npz"
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as dst:
        for info in src.infolist():
            if info.filename != "standstill_gap_m.npy":
                dst.writestr(info.filename, src.read(info))
    with pytest.raises(ResultFileError, match="arrays missing: standstill_gap_m"):
        Result.load(path)


def test_result_settings_must_be_one_per_vehicle(result):
    with pytest.raises(ConfigError, match=r"Result.time_gap_s must be 3 numbers \(one per vehicle\), got 2"):
        dataclasses.replace(result, time_gap_s=np.array([1.0, 2.0]))


def test_a_result_pickled_before_the_settings_were_fields_unpickles_with_them(result):
    import pickle

    state = {k: v for k, v in result.__dict__.items() if k not in ("time_gap_s", "standstill_gap_m")}
    old = Result.__new__(Result)
    old.__dict__.update(state)  # what an earlier release pickled: no such fields
    back = pickle.loads(pickle.dumps(old))
    assert back.time_gap_s.tolist()[1:] == [1.1, 1.1] and back.standstill_gap_m.tolist()[1:] == [2.0, 2.0]
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(result)).speed_mps, result.speed_mps)
