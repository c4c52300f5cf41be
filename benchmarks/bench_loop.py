"""The harness against the loops of the same cars, side by side in one run.

All integrate the CTG ``paper_oscillation`` (h = 1.2 s, 300 s at 100 Hz when timed) on the
exact lag discretisation: the harness through :func:`cacc_mpc.simulate` (sensors, V2V
channel, one controller object per car or a batch of them, recording of every signal), the
references as the vectorised loop :func:`benchmarks.numpy_floor.bare_ctg_loop` and the plain
Python loop :func:`benchmarks.numpy_floor.plain_ctg_loop` (the law and the plant, no channel:
the CTG law needs none), at 4 to 64 cars. pytest-benchmark times wall clock; the ratios of
CPU time that ``cacc-mpc docs loop_speed`` writes into ``docs/loop_speed.md`` come from the
same three functions (:mod:`cacc_mpc.reports.loop_speed`).

    pytest benchmarks/bench_loop.py -n 0 --benchmark-enable
"""

from __future__ import annotations

import numpy as np
import pytest

import cacc_mpc
from cacc_mpc.reports.loop_speed import FLEET_SIZES, N_VEHICLES, oscillation  # the run the loops integrate

from .numpy_floor import bare_ctg_loop, plain_ctg_loop


@pytest.fixture(scope="module")
def scenario(request):
    # the whole 300 s when timed; 20 s when the bodies only have to run (default suite)
    return oscillation(20.0 if request.config.getoption("benchmark_disable") else 300.0)


@pytest.mark.benchmark(group="loop")
def test_loop_harness(benchmark, scenario):
    result = benchmark.pedantic(cacc_mpc.simulate, args=(scenario,), rounds=5, iterations=1, warmup_rounds=1)
    assert result.speed_mps.shape == (N_VEHICLES, scenario.n_steps)


@pytest.mark.benchmark(group="loop")
def test_loop_bare_numpy(benchmark, scenario):
    speeds = benchmark.pedantic(bare_ctg_loop, args=(scenario,), rounds=5, iterations=1, warmup_rounds=1)
    # the same physics: the reference must agree with the harness
    np.testing.assert_allclose(speeds, cacc_mpc.simulate(scenario).speed_mps, atol=1e-9)


@pytest.fixture(scope="module", params=FLEET_SIZES, ids=lambda n: f"{n}cars")
def sized(request):
    # 60 s when timed; 2 s when the bodies only have to run (default suite)
    return oscillation(2.0 if request.config.getoption("benchmark_disable") else 60.0, request.param)


@pytest.mark.parametrize("loop", ["harness", "bare_numpy", "plain_python"])
def test_loop_by_size(benchmark, sized, loop):
    benchmark.group = f"loop, {sized.n_vehicles} cars"
    run = {"harness": cacc_mpc.simulate, "bare_numpy": bare_ctg_loop, "plain_python": plain_ctg_loop}[loop]
    out = benchmark.pedantic(run, args=(sized,), rounds=3, iterations=1, warmup_rounds=1)
    speeds = out.speed_mps if loop == "harness" else out
    assert speeds.shape == (sized.n_vehicles, sized.n_steps)
    if loop != "harness":
        np.testing.assert_allclose(speeds, cacc_mpc.simulate(sized).speed_mps, atol=1e-9)
