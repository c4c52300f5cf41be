"""CPU time and peak RSS of ``import cacc_mpc`` and ``cacc-mpc --help``, each in a fresh
interpreter (:func:`cacc_mpc.bench.import_cost`: a child process, its own ``os.wait4``
resource usage and ``VmHWM``), beside a bare interpreter. ``extra_info`` keeps the CPU time,
the peak RSS and the machine's load; ``docs/solve_time_bench.md`` has the same row
(:func:`cacc_mpc.bench.import_costs`)."""

from __future__ import annotations

import pytest

from cacc_mpc import bench


@pytest.mark.parametrize("name", list(bench.IMPORT_COMMANDS))
def test_bench_import_cost(benchmark, name):
    code = bench.IMPORT_COMMANDS[name]
    rounds = 1 if benchmark.disabled else 5
    cost = benchmark.pedantic(bench.import_cost, args=(code,), rounds=rounds, iterations=1)
    benchmark.extra_info.update(cost)
    benchmark.extra_info["load"] = bench.load_text()
    assert cost["cpu_s"] > 0.0 and cost["peak_rss_mb"] > 0.0
