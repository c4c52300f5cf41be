"""Per-step time of the MPC on recorded steps of a real run, and a whole run with MPC followers.

``replay`` times the vector update plus the solve plus reading the first input for every
recorded solve of both followers of the wet paper braking (constraints active in part of the
steps); divide the time by the number of solves for the per-step figure.
"""

from __future__ import annotations

import numpy as np
import pytest

import cacc_mpc
from cacc_mpc import scenarios
from cacc_mpc.controllers import MPCConfig
from cacc_mpc.controllers.mpc.replay import record_steps, replay


@pytest.fixture(scope="module")
def wet_braking_records():
    records = record_steps(scenarios.paper_braking(mu=0.5, controller="mpc", duration_s=170.0))
    return [r for r in records if r.time_s >= 140.0]


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_bench_mpc_steps_on_recorded_braking(benchmark, wet_braking_records, solver):
    config = MPCConfig(solver=solver)
    out = benchmark.pedantic(replay, args=(wet_braking_records, config), rounds=3, iterations=1)
    benchmark.extra_info["solves"] = len(wet_braking_records)
    benchmark.extra_info["median_solve_us"] = float(np.median(out.solve_time_s) * 1e6)
    benchmark.extra_info["median_update_us"] = float(np.median(out.update_time_s) * 1e6)
    assert np.isfinite(out.first_input_mps2).mean() > 0.95


def test_bench_paper_oscillation_mpc(benchmark):
    sc = scenarios.paper_oscillation(period_s=20.0, controller="mpc")
    result = benchmark.pedantic(cacc_mpc.simulate, args=(sc,), rounds=1, iterations=1)
    assert not result.collided
