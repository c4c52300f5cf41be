"""Cost of the detailed plant against the lag plant: one bank step of seven followers, and the
8-vehicle, 300 s paper oscillation with the ACC on each plant (``cost_ratio`` in extra_info
of the detailed run: its wall time over the lag run's, the two measured alternately)."""

from __future__ import annotations

import pytest

import cacc_mpc
from cacc_mpc import scenarios
from cacc_mpc.reports.detailed_plant import cost_ratio
from cacc_mpc.reports.detailed_plant import plant_stepper as _stepper


@pytest.mark.parametrize("plant", ["lag", "detailed"])
def test_bench_plant_step(benchmark, plant):
    step = _stepper(plant)
    benchmark.pedantic(step, rounds=200 if benchmark.disabled else 20000, iterations=1, warmup_rounds=10)


def _oscillation(plant: str, duration_s: float):
    return scenarios.paper_oscillation(controller="acc", plant=plant, duration_s=duration_s)


@pytest.mark.parametrize("plant", ["lag", "detailed"])
def test_bench_paper_oscillation_acc(benchmark, plant):
    # the whole 300 s run when timed; 10 s when the body only has to run (default suite)
    duration = 10.0 if benchmark.disabled else 300.0
    sc = _oscillation(plant, duration)
    result = benchmark.pedantic(cacc_mpc.simulate, args=(sc,), rounds=1 if benchmark.disabled else 3, iterations=1)
    assert not result.collided and result.speed_mps.shape == (8, sc.n_steps)
    if plant == "detailed" and not benchmark.disabled:
        benchmark.extra_info["cost_ratio"] = cost_ratio(duration, rounds=3)
