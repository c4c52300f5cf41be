"""Throughput of parameter sweeps: runs per second on each executor, and a cache-only rerun.

Timed (``pytest benchmarks/bench_studies.py -n 0 --benchmark-enable``): 20 full 200 s runs of the
3-vehicle paper braking with the ACC per executor (serial, 2 processes, a Dask LocalCluster
of 2 worker processes started outside the timing); ``extra_info["runs_per_s"]`` holds the
throughput. In the default test run each body runs once, untimed, on 5 s runs (and Dask on
an in-process cluster). ``scripts/sweep_throughput.py`` measures the 200-run sweep of
``docs/studies.md``.

``test_bench_dask_own_cluster_vs_processes`` puts a 16-run sweep on Dask's own
``LocalCluster`` (started inside the sweep, as ``sweep(executor="dask")`` does) beside the
same sweep on 2 processes, in interleaved repeats, and records the wall and CPU times of each
(CPU: this process and every process it started, from /proc), the 1-minute load and the
ratios in ``extra_info``; nothing is asserted of them.
"""

from __future__ import annotations

import functools
import multiprocessing
import os
import time

import pytest

from cacc_mpc import scenarios
from cacc_mpc.reports.studies_throughput import cpu_seconds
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


SIXTEEN = {"time_gap_s": [0.6, 0.7, 0.8, 0.9, 1.0, 1.1, 1.2, 1.3], "mu": [0.5, 0.8]}


def _settle(limit_s: float = 30.0) -> None:
    """Wait until every child process of the previous sweep has ended and been reaped: a
    process pool shut down without waiting ends its workers later, and their CPU time would
    move from the live processes to this process's reaped children inside the next sweep's
    measurement, counted twice (seen: 20 s of CPU too many on the first Dask sweep)."""
    deadline = time.perf_counter() + limit_s
    while multiprocessing.active_children() and time.perf_counter() < deadline:
        time.sleep(0.1)


def _interleaved(braking, repeats: int) -> dict[str, list[dict[str, float]]]:
    """The 16-run sweep on 2 processes and on a Dask cluster of its own, ``repeats`` times each,
    the order alternating: per sweep its wall time [s], the CPU time [s] of this process and
    its descendants, the CPU time [s] other processes took meanwhile and the 1-minute load."""
    measured: dict[str, list[dict[str, float]]] = {"processes": [], "dask": []}
    for k in range(repeats):
        for executor in ("processes", "dask") if k % 2 == 0 else ("dask", "processes"):
            _settle()
            load = os.getloadavg()[0]
            busy0, own0 = cpu_seconds()
            start = time.perf_counter()
            table = sweep(braking, SIXTEEN, executor=executor, workers=2, progress=False)
            wall = time.perf_counter() - start
            busy1, own1 = cpu_seconds()
            assert len(table) == 16 and (table["status"] == "ok").all()
            measured[executor].append(
                {
                    "wall_s": wall,
                    "cpu_s": own1 - own0,
                    "others_cpu_s": (busy1 - busy0) - (own1 - own0),
                    "load_1min": load,
                }
            )
    return measured


def test_bench_dask_own_cluster_vs_processes(benchmark, braking, untimed):
    repeats = 1 if untimed else 3
    measured = benchmark.pedantic(_interleaved, args=(braking, repeats), rounds=1, iterations=1)
    for executor, sweeps in measured.items():
        benchmark.extra_info[executor] = sweeps
    pairs = list(zip(measured["processes"], measured["dask"], strict=True))
    # speed of Dask relative to the processes: >1 means Dask is faster
    benchmark.extra_info["dask_speed_ratio_wall"] = [p["wall_s"] / d["wall_s"] for p, d in pairs]
    benchmark.extra_info["dask_extra_cpu_s"] = [d["cpu_s"] - p["cpu_s"] for p, d in pairs]
