"""The result cache of the main job: keyed by the scenario and the package's code, reused
by a second ``reproduce`` with unchanged code, the same outputs cold and warm."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from cacc_mpc import paper, scenarios
from cacc_mpc.cli import main
from cacc_mpc.errors import ConfigError
from cacc_mpc.result import Result
from cacc_mpc.signals import SIGNALS
from cacc_mpc.studies import cache, paper_runs, runner
from cacc_mpc.studies.paper_runs import Run, StoredRun

SHORT_JOBS = [
    ("braking_mu0.5", "acc", "acc", 1.1, {}, {"duration_s": 4.0}),
    ("oscillation_T20", "ctg", "ctg", 1.1, {}, {"duration_s": 4.0}),
]
"""Two of the paper's runs cut to 4 s (400 steps each)."""


def _tree(root: Path, files: dict[str, bytes]) -> Path:
    for rel, data in files.items():
        path = root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(data)
    return root


def test_the_code_hash_changes_with_any_source_file_and_not_with_bytecode(tmp_path):
    tree = _tree(tmp_path / "pkg", {"a.py": b"x = 1\n", "sub/b.py": b"y = 2\n", "templates/t.md": b"# t\n"})
    first = cache.code_hash(tree)
    assert len(first) == 64 and cache.code_hash(tree) == first  # hex SHA-256, the same files the same hash
    (tree / "__pycache__").mkdir()
    (tree / "__pycache__" / "a.cpython-311.pyc").write_bytes(b"\x00compiled")
    (tree / "c.pyc").write_bytes(b"\x00")
    assert cache.code_hash(tree) == first  # compiled bytecode is not source
    (tree / "sub" / "b.py").write_bytes(b"y = 3\n")  # one character of one module
    edited = cache.code_hash(tree)
    assert edited != first
    (tree / "sub" / "b.py").write_bytes(b"y = 2\n")
    assert cache.code_hash(tree) == first
    (tree / "templates" / "t.md").rename(tree / "templates" / "u.md")  # the same bytes under another name
    assert cache.code_hash(tree) not in (first, edited)
    # the package's own hash is that of its folder, whatever its version says
    assert cache.code_hash() == cache.code_hash(cache.PACKAGE_DIR)


def test_the_key_of_a_result_is_the_scenario_and_the_code(monkeypatch):
    base = scenarios.paper_braking(0.5, "acc")
    key = cache.result_key(base)
    assert key == cache.result_key(scenarios.paper_braking(0.5, "acc"))  # equal scenarios, one key
    others = {
        cache.result_key(scenarios.paper_braking(0.5, "acc", seed=1)),
        cache.result_key(scenarios.paper_braking(0.5, "acc", 1.2)),  # the controller's time gap
        cache.result_key(scenarios.paper_braking(0.8, "acc")),
        cache.result_key(scenarios.paper_braking(0.5, "cacc")),
    }
    assert len(others) == 4 and key not in others
    monkeypatch.setattr(cache, "code_hash", lambda: "0" * 64)  # other code, the same scenario
    assert cache.result_key(base) != key


def _same_result(a: Result, b: Result) -> None:
    assert np.array_equal(a.time_s, b.time_s)
    for name in SIGNALS:  # every recorded signal, bit for bit
        assert np.array_equal(getattr(a, name), getattr(b, name), equal_nan=True), name
    assert sorted(a.diagnostics) == sorted(b.diagnostics)
    for name, values in a.diagnostics.items():
        assert np.array_equal(values, b.diagnostics[name], equal_nan=True), name


def test_a_second_call_with_unchanged_code_computes_nothing(tmp_path, monkeypatch):
    lines: list[str] = []
    first = paper_runs.run_jobs(SHORT_JOBS, lines.append, cache_dir=tmp_path)
    assert all(isinstance(r, StoredRun) and r.path.is_file() for r in first)
    assert [r.path.parent for r in first] == [tmp_path, tmp_path]
    assert lines == ["[1/2] done braking_mu0.5 acc h=1.1 s", "[2/2] done oscillation_T20 ctg h=1.1 s"]

    def no_run(*args, **kwargs):
        raise AssertionError("a cached run was simulated again")

    monkeypatch.setattr(runner, "simulate", no_run)
    lines.clear()
    second = paper_runs.run_jobs(SHORT_JOBS, lines.append, cache_dir=tmp_path)
    assert second == first and lines == [f"[2/2] cached in {tmp_path} (same scenario, same code)"]
    monkeypatch.undo()
    in_memory = paper_runs.run_jobs(SHORT_JOBS)  # no cache: the results as ever
    assert all(type(r) is Run for r in in_memory)
    for stored, kept in zip(second, in_memory, strict=True):
        assert (stored.run, stored.controller, stored.time_gap_s) == (kept.run, kept.controller, kept.time_gap_s)
        _same_result(stored.result, kept.result)


def test_other_code_computes_the_runs_again(tmp_path, monkeypatch):
    first = paper_runs.run_jobs(SHORT_JOBS[:1], cache_dir=tmp_path)
    monkeypatch.setattr(cache, "code_hash", lambda: "f" * 64)
    lines: list[str] = []
    again = paper_runs.run_jobs(SHORT_JOBS[:1], lines.append, cache_dir=tmp_path)
    assert lines == ["[1/1] done braking_mu0.5 acc h=1.1 s"]
    assert again[0].path != first[0].path and len(list(tmp_path.glob("result-*.npz"))) == 2


def test_a_result_whose_file_cannot_be_written_is_kept_in_memory(tmp_path):
    sc = scenarios.paper_braking(0.5, "acc", duration_s=2.0)
    blocked = tmp_path / "not_a_folder"
    blocked.write_text("a file where the cache's folder should be")
    done = runner.simulate_to_files([sc, sc], [tmp_path / "ok.npz", blocked / "x.npz"], executor="serial")
    assert done[0] == tmp_path / "ok.npz" and isinstance(done[1], Result)
    _same_result(Result.load(done[0]), done[1])
    with pytest.raises(Exception, match="one path per scenario"):
        runner.simulate_to_files([sc], [], executor="serial")


def test_a_damaged_cache_file_counts_as_missing(tmp_path):
    results = cache.ResultCache(tmp_path)
    key = cache.result_key(scenarios.paper_braking(0.5, "acc"))
    assert results.load(key) is None and not results.has(key)
    results.file(key).write_bytes(b"PK\x03\x04 not a result")
    assert results.has(key) and results.load(key) is None


def _one_braking(monkeypatch):
    monkeypatch.setattr(paper_runs, "RUNS", {"braking_mu0.5": paper_runs.RUNS["braking_mu0.5"]})
    monkeypatch.setattr(paper, "CONTROLLERS", (("acc", "acc", 1.1, {}),))
    monkeypatch.setattr(paper, "BRAKING_VARIANTS", ())
    monkeypatch.setattr(paper, "COMPARED", ())


def test_reproduce_warm_writes_the_same_files_as_cold_and_simulates_nothing(tmp_path, capsys, monkeypatch):
    _one_braking(monkeypatch)
    store = tmp_path / "cache"
    assert main(["reproduce", "--out", str(tmp_path / "cold"), "--workers", "1", "--cache-dir", str(store)]) == 0
    assert "[1/1] done braking_mu0.5 acc h=1.1 s" in capsys.readouterr().err
    monkeypatch.setattr(runner, "simulate", lambda *a, **k: pytest.fail("simulated again"))
    assert main(["reproduce", "--out", str(tmp_path / "warm"), "--workers", "1", "--cache-dir", str(store)]) == 0
    assert "cached in" in capsys.readouterr().err
    cold = {p.name: p.read_bytes() for p in (tmp_path / "cold").iterdir()}
    warm = {p.name: p.read_bytes() for p in (tmp_path / "warm").iterdir()}
    assert sorted(cold) == ["acc_range_plane.png", "braking_mu0.5.png", "followers.csv", "metrics.csv",
                            "metrics.md", "reproduction.csv", "tfc.png"]  # fmt: skip
    assert warm == cold  # byte for byte, figures included


def test_no_cache_leaves_nothing_behind_and_contradicting_options_are_refused(tmp_path, capsys):
    default = Path(os.environ[cache.CACHE_DIR_ENV])  # the tests' own (conftest)
    assert cache.default_cache_dir() == default
    with paper_runs.cache_folder(False) as folder:  # what --no-cache runs in
        runs = paper_runs.run_jobs(SHORT_JOBS[:1], cache_dir=folder)
        assert folder != default and runs[0].path.parent == folder
        assert runs[0].result.n_vehicles == 3  # the paper braking: the leader and two followers
    assert not folder.exists() and not any(default.iterdir())  # nothing went to the default cache
    with paper_runs.cache_folder(None) as folder:
        assert folder == default
    argv = ["reproduce", "--out", str(tmp_path / "p"), "--no-cache", "--cache-dir", str(tmp_path)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "--no-cache and --cache-dir" in err and err.count("\n") == 1, err


def test_the_default_cache_folder_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.delenv(cache.CACHE_DIR_ENV)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cache.default_cache_dir() == tmp_path / "cacc_mpc" / "results"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache.default_cache_dir() == tmp_path / "home" / ".cache" / "cacc_mpc" / "results"


def test_a_result_saved_at_the_fastest_level_reads_back_bit_for_bit(tmp_path):
    from cacc_mpc import simulate

    res = simulate(scenarios.paper_braking(0.5, "cacc", duration_s=3.0))
    fast = Result.load(res.save(tmp_path / "fast.npz", compresslevel=cache.CACHE_COMPRESSLEVEL))
    default = Result.load(res.save(tmp_path / "default.npz"))
    _same_result(fast, res)
    _same_result(default, res)
    assert repr(fast.metadata) == repr(default.metadata) and fast.collisions == res.collisions  # NaN != NaN: by repr
    for bad in (0, 10, True, 1.0):
        with pytest.raises(ConfigError, match="compresslevel"):
            res.save(tmp_path / "bad.npz", compresslevel=bad)
    assert not (tmp_path / "bad.npz").exists()
