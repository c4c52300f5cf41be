"""The harness against a bare NumPy loop of the same cars, side by side in one run.

Both integrate the 8-car ``paper_oscillation`` (300 s at 100 Hz) with the CTG law (h = 1.2 s)
on the exact lag discretisation: the harness through :func:`cacc_mpc.simulate` (sensors,
V2V channel, one controller object per car, recording of every signal), the reference as
the vectorised loop of :func:`benchmarks.numpy_floor.bare_ctg_loop` (the law and the plant
for all cars in a few array operations, no channel: the CTG law needs none). The ratio of
their medians is what ``scripts/loop_speed.py`` writes into ``docs/loop_speed.md``.

    pytest benchmarks/bench_loop.py --benchmark-enable
"""

from __future__ import annotations

import numpy as np
import pytest

import cacc_mpc
from cacc_mpc import scenarios

from .numpy_floor import bare_ctg_loop

N_VEHICLES = 8
TIME_GAP_S = 1.2


def oscillation(duration_s: float = 300.0) -> cacc_mpc.Scenario:
    """The run both loops integrate."""
    return scenarios.paper_oscillation(
        n_vehicles=N_VEHICLES, controller="ctg", time_gap_s=TIME_GAP_S, duration_s=duration_s
    )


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
