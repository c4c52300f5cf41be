"""Wall time of the harness against the bare NumPy floor that integrates the same law."""

from __future__ import annotations

import numpy as np
import pytest

import cacc_mpc
from cacc_mpc import bench, scenarios

from .numpy_floor import bare_ctg_loop


@pytest.fixture(scope="module")
def oscillation_ctg(request):
    # the whole 300 s run when timed; 30 s when the bodies only have to run (default suite)
    untimed = request.config.getoption("benchmark_disable")
    return scenarios.paper_oscillation(controller="ctg", time_gap_s=1.2, duration_s=30.0 if untimed else 300.0)


def test_bench_paper_oscillation_ctg(benchmark, oscillation_ctg):
    result = benchmark.pedantic(cacc_mpc.simulate, args=(oscillation_ctg,), rounds=3, iterations=1)
    assert result.speed_mps.shape == (8, oscillation_ctg.n_steps)


def test_bench_numpy_floor(benchmark, oscillation_ctg):
    speeds = benchmark.pedantic(bare_ctg_loop, args=(oscillation_ctg,), rounds=3, iterations=1)
    # the floor integrates the same physics: it must agree with the harness
    result = cacc_mpc.simulate(oscillation_ctg)
    np.testing.assert_allclose(speeds, result.speed_mps, atol=1e-9)


@pytest.mark.parametrize("controller", ["acc", "cacc", "ploeg"])
def test_bench_paper_oscillation_reference(benchmark, controller):
    # the whole 300 s run when timed; 20 s when the body only has to run (default suite)
    sc = scenarios.paper_oscillation(controller=controller, duration_s=20.0 if benchmark.disabled else 300.0)
    result = benchmark.pedantic(cacc_mpc.simulate, args=(sc,), rounds=1, iterations=1)
    assert not result.collided
    steps, wall = bench.controller_step_times(sc)
    benchmark.extra_info.update(
        {"step_median_us": float(np.median(steps) * 1e6), "step_p99_us": float(np.percentile(steps, 99) * 1e6)}
    )
    assert steps.size == 7 * sc.n_steps and wall > 0.0  # seven followers at 100 Hz, every plant step
