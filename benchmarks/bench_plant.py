"""Cost of the detailed plant against the lag plant: one bank step of seven followers, and the
8-vehicle, 300 s paper oscillation with the ACC on each plant (``cost_ratio`` in extra_info
of the detailed run: its wall time over the lag run's, the two measured alternately)."""

from __future__ import annotations

import time

import numpy as np
import pytest

import cacc_mpc
from cacc_mpc import scenarios
from cacc_mpc.plants import DetailedPlantConfig, LagPlantConfig

CONFIGS = {"lag": LagPlantConfig(), "detailed": DetailedPlantConfig()}


def _stepper(plant: str, n_vehicles: int = 7):
    """A bank of ``n_vehicles`` at 100 km/h and a step function under an oscillating command."""
    v = np.full(n_vehicles, 27.8)
    a = np.zeros(n_vehicles)
    bank = type(CONFIGS[plant]).build_bank([CONFIGS[plant]] * n_vehicles, 0.01, v, a)
    x, mu = np.zeros(n_vehicles), np.full(n_vehicles, 0.8)
    phase = np.linspace(0.0, 1.0, n_vehicles)
    state = {"k": 0}

    def step():
        k = state["k"] = state["k"] + 1
        bank.step(x, v, a, np.sin(2 * np.pi * (k * 0.01 / 20.0 + phase)), mu)

    return step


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


def cost_ratio(duration_s: float = 300.0, rounds: int = 3) -> float:
    """Best wall time of the ACC oscillation on the detailed plant over the best on the lag
    plant, the runs alternated so that load on the machine hits both alike."""
    best = {"lag": np.inf, "detailed": np.inf}
    for _ in range(rounds):
        for plant in best:
            sc = _oscillation(plant, duration_s)
            t0 = time.perf_counter()
            cacc_mpc.simulate(sc)
            best[plant] = min(best[plant], time.perf_counter() - t0)
    return best["detailed"] / best["lag"]
