"""Per-step time of the MPC on recorded steps of a real run, against the alternatives.

Every body replays the recorded MPC solves of ``cacc-mpc bench`` (both paper brakings from
140 s on and the T = 20 s oscillation; input, jerk and soft rows active in part of the steps)
through one row of :mod:`cacc_mpc.bench`, for N ∈ {10, 20, 50, 100}; ``extra_info`` holds the
per-step median, p99 and active share, so ``pytest benchmarks -n 0 --benchmark-enable
--benchmark-json FILE`` keeps them. The rows without a workspace (naive qpsolvers, CasADi,
do-mpc) solve an evenly spread subset; CasADi and do-mpc only at N = 50 (building their NLPs
takes seconds). ``test_bench_speed_ratios`` times, side by side in one body on the same steps,
the four rows of the two speed ratios (bare DAQP call, our vector update + DAQP, the default
path with the unconstrained check, the floor) and keeps the ratios in ``extra_info``. In the
default test run each body runs once, untimed, on a few steps of a 20 s emergency stop.

``test_bench_mpc_cold_cache`` times what a run does: every step of the 8-car oscillation (7
MPC followers, their workspaces interleaved as in the run) with the controller's re-solve,
DAQP at every step and the floor given the same data, on the thread's CPU clock and the wall
clock, at N = 10 … 200; ``test_bench_mpc_in_run`` the same per-step time inside the main
job's MPC runs beside their steps replayed cold (:func:`cacc_mpc.bench.in_run_table`).
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

import cacc_mpc
from cacc_mpc import bench, scenarios
from cacc_mpc.bench import record_steps
from cacc_mpc.controllers import MPCConfig
from cacc_mpc.leader import ConstantSpeed
from cacc_mpc.road import RoadFriction
from cacc_mpc.scenario import LeaderSpec, Scenario, VehicleSpec

HORIZONS = (10, 20, 50, 100)
ROW_NAMES = [row.name for row in bench.rows_for(50)]


def _stopped_target(horizon: int) -> Scenario:
    """20 s towards a stopped car from 30 m/s at 130 m: an emergency stop in a few steps."""
    return Scenario(
        name="stopped_target",
        leader=LeaderSpec(ConstantSpeed(0.0), initial_position_m=200.0),
        followers=(VehicleSpec(MPCConfig(horizon=horizon), 130.0, 30.0, 30.0),),
        duration_s=20.0,
        road=RoadFriction(mu=0.5),
    )


@pytest.fixture(scope="session")
def wet_braking_records():
    """Recorded solves per horizon, made on first use: those of ``cacc-mpc bench`` (paper
    braking at μ = 0.8 and 0.5 from 140 s, T = 20 s oscillation from 130 s) when timed; a 20 s
    emergency stop (a short run with the same active rows) when not."""
    cache: dict[tuple[int, bool], list] = {}

    def get(horizon: int, quick: bool) -> list:
        if (horizon, quick) not in cache:
            if quick:
                cache[horizon, quick] = record_steps(_stopped_target(horizon))[::10]
            else:  # the table's steps: both paper brakings and the T = 20 s oscillation
                cache[horizon, quick] = bench.recorded_steps(horizon)
        return cache[horizon, quick]

    return get


@pytest.mark.parametrize("horizon", HORIZONS)
@pytest.mark.parametrize("name", ROW_NAMES)
def test_bench_mpc_row(benchmark, wet_braking_records, name, horizon):
    if name in ("do-mpc", "casadi ipopt") and horizon != 50:
        pytest.skip(f"{name} is timed at N = 50 only (building its NLP takes seconds)")
    rows = {row.name: row for row in bench.rows_for(horizon, slow_steps=2 if benchmark.disabled else 40)}
    row = rows[name]
    records = wet_braking_records(horizon, benchmark.disabled)
    rounds, warmup = (1, 0) if benchmark.disabled else (3, 1)
    times = benchmark.pedantic(row.run, args=(records,), rounds=rounds, warmup_rounds=warmup, iterations=1)
    stats = bench.summarize(name, horizon, times)
    benchmark.extra_info.update({k: stats[k] for k in ("steps", "median_us", "p99_us", "active_share", "failed")})
    assert stats["steps"] > 0
    if name in ("mpc daqp", "checked daqp", "bare daqp", "mpc osqp", "bare osqp", "naive qpsolvers"):
        # our paths agree with the run's exact solution; a failed OSQP solve is the
        # controller's fallback. The other rows' failures and errors are the table's to report
        # (measured on the emergency-stop steps: ProxQP fails some at N = 100, do-mpc's
        # per-row slacks differ from our shared one by 2e-4 m/s² on one step).
        assert stats["failed"] <= 0.1 * stats["steps"]
        assert stats["max_first_input_error_mps2"] < 1e-4
    if name in ("do-mpc", "casadi ipopt"):
        # the same problem written in another tool: the same first input (do-mpc's own
        # per-row slacks allow a small difference where a soft row is active)
        assert stats["failed"] == 0 and stats["max_first_input_error_mps2"] < 1e-3


def test_bench_paper_oscillation_mpc(benchmark):
    # the whole 300 s run when timed; 20 s when the body only has to run
    sc = scenarios.paper_oscillation(period_s=20.0, controller="mpc", duration_s=20.0 if benchmark.disabled else 300.0)
    result = benchmark.pedantic(cacc_mpc.simulate, args=(sc,), rounds=1, iterations=1)
    assert not result.collided
    solves = result.solve_time_s[1:]
    benchmark.extra_info["median_solve_us"] = float(np.nanmedian(solves) * 1e6)


SPEED_ROWS = ("bare daqp", "mpc daqp", "checked daqp", "floor")


def test_bench_speed_ratios(benchmark, wet_braking_records):
    # at N = 50: the bare DAQP call, our vector update + DAQP at every step, the default path
    # (unconstrained check, DAQP where a row is violated) and the floor, on the same steps
    rows = {row.name: row for row in bench.rows_for(50, ("daqp",))}
    records = wet_braking_records(50, benchmark.disabled)

    def side_by_side():
        return {name: rows[name].run(records) for name in SPEED_ROWS}

    rounds = 1 if benchmark.disabled else 3
    times = benchmark.pedantic(side_by_side, rounds=rounds, warmup_rounds=0 if benchmark.disabled else 1)
    table = pd.DataFrame([bench.summarize(name, 50, t) for name, t in times.items()])
    ratios = bench.speed_ratios(table).iloc[0]
    benchmark.extra_info.update({f"{r['row']} median_us": r["median_us"] for _, r in table.iterrows()})
    benchmark.extra_info.update({k: float(ratios[k]) for k in bench.SPEED_RATIOS})
    # against the run's DAQP solutions (a subset of the steps when untimed: other warm starts)
    error = table.set_index("row")["max_first_input_error_mps2"]
    assert error["checked daqp"] < 1e-4 and error["mpc daqp"] < 1e-4
    assert np.isfinite(ratios["update_over_bare_daqp"]) and np.isfinite(ratios["step_over_floor"])


COLD_HORIZONS = (10, 20, 50, 100, 200)


@pytest.mark.parametrize("horizon", COLD_HORIZONS)
def test_bench_mpc_cold_cache(benchmark, horizon):
    # every step of the 8-car T = 20 s oscillation (7 MPC followers: 7 workspaces interleaved),
    # re-solves as the controller makes them, every row of bench.COLD_ROWS side by side;
    # extra_info: per row the CPU-clock and wall medians and the re-solves, the in-run CPU
    # median of the same steps, the machine's load. Untimed: 1 s of the run, N <= 50 only
    # (building seven workspaces at N = 200 takes most of a minute on a loaded machine).
    if benchmark.disabled and horizon > 50:
        pytest.skip("N > 50 is run with --benchmark-enable only")
    steps = bench.cold_records(horizon, 1.0 if benchmark.disabled else None)
    rounds, warmup = (1, 0) if benchmark.disabled else (3, 1)
    rows = benchmark.pedantic(bench.cold_rows, args=(steps, horizon), rounds=rounds, warmup_rounds=warmup)
    for row in rows:
        for key in ("median_us", "wall_median_us", "resolves"):
            benchmark.extra_info[f"{row['row']} {key}"] = row[key]
    benchmark.extra_info["clock"] = "thread CPU (median_us), wall (wall_median_us)"
    benchmark.extra_info["in_run_cpu_median_us"] = float(np.median([s.cpu_ns for s in steps])) * 1e-3
    benchmark.extra_info["load"] = bench.load_text()
    assert {row["row"] for row in rows} == set(bench.COLD_ROWS)
    for row in rows:
        assert row["workspaces"] == bench.COLD_WORKSPACES
        if row["row"] != "cold loaded floor":
            assert row["max_first_input_error_mps2"] < 1e-9  # the run's own solutions, replayed


@pytest.mark.parametrize("run", list(bench.paper_mpc_runs(duration_s=1.0)))
def test_bench_mpc_in_run(benchmark, run):
    # the main job's MPC runs (and the emergency stop) with the per-step QP time on both clocks,
    # beside the same steps replayed cold; 2 s of each when the body only has to run
    scenario = bench.paper_mpc_runs(duration_s=2.0 if benchmark.disabled else None)[run]
    row = benchmark.pedantic(lambda: bench.in_run_table({run: scenario}).iloc[0], rounds=1, iterations=1)
    benchmark.extra_info.update({k: (v if isinstance(v, str) else float(v)) for k, v in row.items()})
    benchmark.extra_info["load"] = bench.load_text()
    assert row["max_first_input_error_mps2"] < 1e-9
