"""The solve-time table: its rows, its arithmetic and the command line."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest

from cacc_mpc import bench, scenarios
from cacc_mpc.bench import record_steps
from cacc_mpc.cli import main
from cacc_mpc.controllers import MPCConfig
from cacc_mpc.controllers.mpc.linear import linear_law


@pytest.fixture(scope="module")
def short_records():
    sc = scenarios.paper_braking(mu=0.5, controller=MPCConfig(horizon=10), duration_s=156.0)
    return [r for r in record_steps(sc) if r.time_s >= 148.0]


def test_rows_agree_with_the_run_and_the_arithmetic_holds(short_records):
    stats = {}
    for row in bench.rows_for(10, ("daqp",)):
        stats[row.name] = bench.summarize(row.name, 10, row.run(short_records))
    assert set(stats) == {"mpc daqp", "checked daqp", "bare daqp", "floor"}
    ours, bare, floor = stats["mpc daqp"], stats["bare daqp"], stats["floor"]
    checked = stats["checked daqp"]
    # replayed through the same solver the run used: the same first inputs
    assert ours["max_first_input_error_mps2"] < 1e-9 and bare["max_first_input_error_mps2"] < 1e-9
    # the unconstrained check answers the inactive steps exactly
    assert checked["max_first_input_error_mps2"] < 1e-9 and checked["failed"] == 0
    assert ours["within_1e-4"] and ours["failed"] == 0
    # the budget columns are the p99 over 0.1 s and over 1 ms
    assert ours["p99_share_of_period"] == pytest.approx(ours["p99_us"] * 1e-6 / 0.1)
    assert ours["p99_per_1ms_slice"] == pytest.approx(ours["p99_us"] * 1e-6 / 1e-3)
    assert ours["median_us"] <= ours["p90_us"] <= ours["p99_us"] <= ours["max_us"]
    # the emergency braking has active steps, and the unconstrained floor is wrong on them
    assert 0.0 < ours["active_share"] < 1.0
    assert floor["max_first_input_error_mps2"] >= 0.0
    active = [r for r in short_records if r.active()]
    law = linear_law(MPCConfig(horizon=10), 0.5)
    errors = [
        abs(
            law.state_gain @ r.state
            + law.previous_cmd_gain * r.previous_cmd_mps2
            + law.preview_gain @ r.preview_mps2
            - r.first_input_mps2
        )
        for r in active
    ]
    assert max(errors) > 0.1


def test_speed_ratios_are_ratios_of_medians():
    table = pd.DataFrame(
        {"horizon": [50] * 4, "row": ["mpc daqp", "checked daqp", "bare daqp", "floor"], "median_us": [15, 6, 12, 4]}
    )
    ratios = bench.speed_ratios(table).iloc[0]
    assert ratios["update_over_bare_daqp"] == 1.25 and ratios["step_over_floor"] == 1.5
    assert "= 1.25;" in bench.ratio_text(table) and "= 1.50" in bench.ratio_text(table)


def test_naive_loop_solves_the_same_problem(short_records):
    picked = bench._spread([r for r in short_records if r.active()], 3) + bench._spread(short_records, 3)
    naive = bench.time_naive_qpsolvers(picked, MPCConfig(horizon=10))
    np.testing.assert_allclose(naive.first_input_mps2, [r.first_input_mps2 for r in picked], atol=1e-6)


@pytest.mark.parametrize("controller", ["ploeg", "ctg", "mpc"])
def test_timed_config_counts_every_step(controller):
    # every controller, with diagnostic signals of its own or none (the run records none)
    sc = scenarios.paper_braking(mu=0.8, controller=controller, duration_s=2.0)
    steps, wall = bench.controller_step_times(sc)
    calls = 2 * (sc.n_steps if controller != "mpc" else 21)  # two followers at 100 Hz (the MPC at 10 Hz)
    assert steps.size == calls
    assert (steps > 0).all() and wall > steps.sum()


def test_bench_command(tmp_path, capsys, monkeypatch, short_records):
    monkeypatch.setattr(bench, "recorded_steps", lambda horizon: short_records)  # the runs are slow
    path = tmp_path / "bench.json"
    assert main(["bench", "--horizon", "10", "--solver", "daqp", "--json", str(path), "--quiet"]) == 0
    out = capsys.readouterr().out
    assert "| mpc daqp |" in out and "| bare daqp |" in out and "| floor |" in out and "| checked daqp |" in out
    rows = json.loads(path.read_text())
    assert {r["row"] for r in rows} == {"mpc daqp", "checked daqp", "bare daqp", "floor"}
    # the two speed ratios, printed from the same medians
    median = {r["row"]: r["median_us"] for r in rows}
    update_ratio = median["mpc daqp"] / median["bare daqp"]
    step_ratio = median["checked daqp"] / median["floor"]
    assert f"vector update + DAQP / bare DAQP call (median) = {update_ratio:.2f}" in out
    assert f"median step (unconstrained check, DAQP where needed) / floor = {step_ratio:.2f}" in out
    fastest = min(r["median_us"] for r in rows if r["row"] != "floor")
    for r in rows:
        assert r["ratio_to_fastest"] == pytest.approx(r["median_us"] / fastest)


def test_bench_command_rejects_a_bad_horizon(capsys):
    assert main(["bench", "--horizon", "1"]) == 2
    assert "--horizon" in capsys.readouterr().err


# --- what runs do: in-run timing, cold-cache replay, re-solves, the loaded floor, the shortcut share


@pytest.fixture(scope="module")
def oscillation_steps():
    """3 s of the paper's 8-car oscillation with the MPC (7 MPC followers), timed."""
    sc = scenarios.paper_oscillation(period_s=20.0, controller="mpc", duration_s=3.0)
    return bench.timed_run(sc)


@pytest.fixture(scope="module")
def stop_steps():
    """The 20 s emergency stop, timed: brakes hard, needs a re-solve (measured: one)."""
    return bench.timed_run(bench.emergency_stop())


def test_timing_leaves_the_run_unchanged(oscillation_steps):
    from cacc_mpc import simulate

    timed, _ = oscillation_steps
    plain = simulate(scenarios.paper_oscillation(period_s=20.0, controller="mpc", duration_s=3.0))
    for name in (
        "position_m",
        "speed_mps",
        "accel_mps2",
        "accel_cmd_mps2",
        "gap_m",
        "mode",
        "solver_status",
        "iterations",
    ):
        np.testing.assert_array_equal(getattr(timed, name), getattr(plain, name), err_msg=name)


def test_cold_replay_interleaves_seven_workspaces(oscillation_steps):
    _, steps = oscillation_steps
    # 3 s at 10 Hz: 31 sample instants, each of the 7 followers once per instant, in car order
    assert len(steps) == 31 * 7
    assert [s.vehicle for s in steps[:14]] == [1, 2, 3, 4, 5, 6, 7] * 2
    times = bench.replay_run_steps(steps)
    # one workspace per follower: car 1 starts at its radar-only gap behind the paper's
    # lag-free leader (it declares no lag) and stays on that workspace
    assert len({vehicle for vehicle, _ in times.workspaces_visited}) == bench.COLD_WORKSPACES == 7
    assert len(set(times.workspaces_visited)) == 7
    # every window of 7 consecutive steps visits 7 different workspaces: none is reused warm
    for k in range(0, len(steps) - 7):
        assert len(set(times.workspaces_visited[k : k + 7])) == 7
    # the replay solves the run's problem: the same first inputs, to the last bit
    np.testing.assert_array_equal(times.first_input_mps2, [s.first_input_mps2 for s in steps])
    assert (times.cpu_s > 0).all() and (times.wall_s > 0).all()


def test_resolves_are_counted_as_the_run_made_them(stop_steps):
    _, steps = stop_steps
    run_solves = np.array([s.solves for s in steps])
    assert (run_solves > 1).sum() >= 1  # the emergency stop leaves the ±β band once (measured)
    times = bench.replay_run_steps(steps)
    np.testing.assert_array_equal(times.solves, run_solves)
    np.testing.assert_allclose(times.first_input_mps2, [s.first_input_mps2 for s in steps], rtol=0, atol=1e-12)
    # a re-solved step updates twice: the second time on the plan's own points
    assert len(times.update_data) == run_solves.sum()
    no_resolve = bench.replay_run_steps(steps, resolve=False)
    assert (no_resolve.solves == 1).all()


def test_the_floor_loads_the_same_data_as_the_checked_path(oscillation_steps):
    _, steps = oscillation_steps
    checked = bench.replay_run_steps(steps)
    floor = bench.replay_run_steps(steps, bench.LoadedFloor, resolve=False)
    assert (checked.solves == 1).all()  # no re-solve in these steps: one update each on both paths
    assert len(floor.update_data) == len(checked.update_data) == len(steps)
    for a, b in zip(floor.update_data, checked.update_data, strict=True):
        np.testing.assert_array_equal(a.state, b.state)
        np.testing.assert_array_equal(a.preview_mps2, b.preview_mps2)
        assert a.previous_cmd_mps2 == b.previous_cmd_mps2 and a.accel_bounds_mps2 == b.accel_bounds_mps2
    # the floor is u0 = K_x x + K_u u_-1 + K_d.p with the QP's gains: by hand, from the law of
    # each step's own QP (lag and time gap as the run's)
    from cacc_mpc.controllers.mpc.config import build_qp
    from cacc_mpc.controllers.mpc.linear import law_of

    s = steps[-1]
    law = law_of(build_qp(s.config, s.lag_s))
    by_hand = law.state_gain @ s.data.state + law.previous_cmd_gain * s.data.previous_cmd_mps2
    by_hand += law.preview_gain @ s.data.preview_mps2
    assert floor.first_input_mps2[-1] == pytest.approx(by_hand, abs=1e-12)
    # where the unconstrained minimiser answered, its first input is the floor's
    shortcut = checked.unconstrained
    assert shortcut.all()
    np.testing.assert_allclose(floor.first_input_mps2, checked.first_input_mps2, rtol=0, atol=1e-9)


def test_shortcut_share_from_recorded_statuses_is_a_hand_count(stop_steps):
    from types import SimpleNamespace

    from cacc_mpc.controllers.base import SolverStatus

    ok, fb, none = int(SolverStatus.OPTIMAL), int(SolverStatus.FALLBACK), int(SolverStatus.NONE)
    nan = np.nan
    # row 0 is the leader; per follower: QP steps have a finite solve time
    tiny = SimpleNamespace(
        solve_time_s=np.array([[nan] * 4, [1e-5, 1e-5, nan, 1e-5], [1e-5, 1e-5, 1e-5, nan]]),
        solver_status=np.array([[none] * 4, [ok, ok, none, fb], [ok, ok, ok, none]]),
        iterations=np.array([[0] * 4, [0, 3, 0, 0], [0, 0, 2, 0]]),
    )
    # QP steps: 3 + 3 = 6; shortcut (OPTIMAL, 0 iterations): (1,0), (2,0), (2,1) = 3
    assert bench.shortcut_share(tiny) == 3 / 6
    # on a real run the recorded statuses count what the solver itself says it did
    result, steps = stop_steps
    assert bench.shortcut_share(result) == pytest.approx(np.mean([s.unconstrained for s in steps]), abs=1e-15)
    assert 0.0 < bench.shortcut_share(result) < 1.0


def test_growth_exponent_of_a_power_law():
    horizons = np.array([10, 20, 50, 100, 200])
    assert bench.growth_exponent(horizons, 3.0 * horizons**1.9) == pytest.approx(1.9, abs=1e-12)
    table = pd.DataFrame({"row": ["a"] * 5, "horizon": horizons, "median_us": 2.0 * horizons**0.5})
    growth = bench.growth_table(table, min_horizon=50)
    assert growth.iloc[0]["horizons"] == "50, 100, 200"
    assert growth.iloc[0]["growth_exponent"] == pytest.approx(0.5, abs=1e-12)


def test_import_cost_measures_the_child_alone():
    # a child that holds 64 MiB more peaks about 64 MiB above one that holds nothing (within
    # 1 MiB: the bare interpreter's peak holds start-up pages the other may have freed)
    base = bench.import_cost("pass")
    held = bench.import_cost("x = bytearray(64 * 2**20)")
    assert 63.0 <= held["peak_rss_mb"] - base["peak_rss_mb"] <= 66.0
    assert base["peak_rss_mb"] < 64.0  # not the parent's pages (ru_maxrss of a child would be)
    with pytest.raises(RuntimeError, match="exited with 1"):
        bench.import_cost("raise ValueError('no')")


def test_solve_time_findings_are_computed_from_the_tables():
    from cacc_mpc.reports import solve_time

    rows = {
        "cold checked daqp": 20.0,
        "cold checked daqp, evicted": 25.0,
        "cold mpc daqp": 40.0,
        "cold loaded floor": 16.0,
    }
    cold = pd.DataFrame(
        [{"horizon": n, "row": r, "median_us": m * (n / 50) ** 1.5, "in_run_cpu_median_us": 27.0 * (n / 50) ** 1.5,
          "evicted_bytes": 4 << 20 if "evicted" in r else 0} for n in (10, 50, 200) for r, m in rows.items()]
    )  # fmt: skip
    in_run = pd.DataFrame(
        [{"run": "braking_mu0.5", "horizon": 50, "workspaces": 2, "steps": 2002, "resolves": 7,
          "in_run_over_cold_cpu": 1.25, "shortcut_share": 0.6875}]
    )  # fmt: skip
    imports = pd.DataFrame(
        [{"command": "import cacc_mpc", "cpu_s_median": 0.4, "peak_rss_mb_median": 120.0},
         {"command": "cacc-mpc --help", "cpu_s_median": 0.75, "peak_rss_mb_median": 130.0}]
    )  # fmt: skip
    text = "\n".join(solve_time.findings(cold, in_run, imports))
    # 27 / 20 = 1.35 > 1.3; 27 / 25 = 1.08; 20 / 16 = 1.25 <= 4
    assert "in-run median / cold-cache median (CPU) = 1.35 (target ≤ 1.3: not met)" in text
    assert "with 4 MiB written between steps = 1.08" in text
    assert "floor given the same data (cold, CPU medians) = 1.25 (target ≤ 4: met)" in text
    assert "7 re-solves in 2002 steps; unconstrained shortcut on 68.8 %" in text
    assert "cold checked daqp: median (CPU) grows as N^1.50 over N = 10, 50, 200" in text
    assert "`import cacc_mpc`: CPU 0.40 (target ≤ 0.5: met) s, peak RSS 120 MB (target ≤ 100 MB)" in text
    assert "`cacc-mpc --help`: CPU 0.75 (target ≤ 0.5: not met) s, peak RSS 130 MB" in text
