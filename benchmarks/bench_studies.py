"""Throughput of parameter sweeps: runs per second on each executor, and a cache-only rerun.

Timed (``pytest benchmarks/bench_studies.py -n 0 --benchmark-enable``): 20 full 200 s runs of the
3-vehicle paper braking with the ACC per executor (serial, 2 processes, a Dask LocalCluster
of 2 worker processes started outside the timing); ``extra_info["runs_per_s"]`` holds the
throughput. In the default test run each body runs once, untimed, on 5 s runs (and Dask on
an in-process cluster). ``scripts/sweep_throughput.py`` measures the 200-run sweep of
``docs/studies.md``.
"""

from __future__ import annotations

import functools

import pytest

from cacc_mpc import scenarios
from cacc_mpc.studies import sweep

GRID = {"time_gap_s": [0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3, 1.4, 1.5], "mu": [0.5, 0.8]}


@pytest.fixture(scope="module")
def untimed(request):
    # addopts disables timing; --benchmark-enable turns it back on
    config = request.config
    return bool(config.getoption("benchmark_disable") and not config.getoption("benchmark_enable"))


@pytest.fixture(scope="module")
def braking(untimed):
    # the full 200 s runs when timed; 5 s when the bodies only have to run (default suite)
    return functools.partial(scenarios.paper_braking, controller="acc", duration_s=5.0 if untimed else 200.0)


@pytest.fixture(scope="module")
def dask_client(untimed):
    distributed = pytest.importorskip("distributed")
    with (
        distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=not untimed, dashboard_address=None
        ) as cluster,
        distributed.Client(cluster) as client,
    ):
        yield client


def _runs_per_s(benchmark, runs: int) -> None:
    if benchmark.stats is not None:
        benchmark.extra_info["runs_per_s"] = runs / benchmark.stats.stats.mean


@pytest.mark.parametrize("executor", ["serial", "processes"])
def test_bench_sweep_local(benchmark, braking, executor):
    table = benchmark.pedantic(
        sweep,
        args=(braking, GRID),
        kwargs={"executor": executor, "workers": 2, "progress": False},
        rounds=1,
        iterations=1,
    )
    assert len(table) == 20 and (table["status"] == "ok").all()
    _runs_per_s(benchmark, len(table))


def test_bench_sweep_dask(benchmark, braking, dask_client):
    table = benchmark.pedantic(
        sweep,
        args=(braking, GRID),
        kwargs={"executor": "dask", "address": dask_client, "progress": False},
        rounds=1,
        iterations=1,
    )
    assert len(table) == 20 and (table["status"] == "ok").all()
    _runs_per_s(benchmark, len(table))


def test_bench_sweep_from_cache(benchmark, braking, tmp_path):
    # a rerun that finds every run in the cache: resolving, hashing and reading 20 files
    first = sweep(braking, GRID, executor="serial", cache_dir=tmp_path, progress=False)
    table = benchmark.pedantic(
        sweep,
        args=(braking, GRID),
        kwargs={"executor": "serial", "cache_dir": tmp_path, "progress": False},
        rounds=3,
        iterations=1,
    )
    assert table.attrs["computed"] == 0 and table.equals(first)
    _runs_per_s(benchmark, len(table))
