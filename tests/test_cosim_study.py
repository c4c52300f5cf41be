"""The mixed-traffic study (cacc_mpc.cosim.study): the penetration split, the measures worked
out by hand on a scripted SUMO, SUMO's seed, the sweep over it and the bad inputs."""

from __future__ import annotations

import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest

from cacc_mpc.cli import main
from cacc_mpc.controllers import controller_config
from cacc_mpc.cosim import HumanTraffic, cosimulate
from cacc_mpc.cosim.loop import draw_sumo_seed, sumo_id
from cacc_mpc.cosim.study import (
    BRAKE_AT_S,
    MixedTrafficRun,
    _Monitor,
    _with_sumo_range_rate,
    is_human,
    mixed_stream,
    penetration_split,
    run_study,
    time_gap_measures,
)
from cacc_mpc.errors import ConfigError
from cacc_mpc.result import Result
from cacc_mpc.scenarios import stop_and_go

# --- no SUMO needed ------------------------------------------------------------------------


def test_penetration_split_is_exact_and_even():
    assert penetration_split(50.0, 8) == (False, True, False, True, False, True, False, True)
    assert sum(penetration_split(50.0, 8)) == 4
    assert sum(penetration_split(25.0, 8)) == 2
    assert sum(penetration_split(75.0, 8)) == 6
    assert penetration_split(0.0, 8) == (False,) * 8
    assert penetration_split(100.0, 8) == (True,) * 8
    assert sum(penetration_split(6.25, 8)) == 1  # 0.5 car: halves round up


def test_mixed_stream_marks_the_humans_and_keeps_the_trailer_ours():
    sc = mixed_stream(50.0, "ploeg")
    humans = [is_human(f) for f in sc.followers]
    assert humans == [True, False, True, False, True, False, True, False, False]  # 8 + the trailer
    assert all(not f.connected for f, h in zip(sc.followers, humans, strict=True) if h)
    assert sc.followers[-1].controller.name == "acc"
    # 0 %: one scenario whatever the law (a sweep runs it once)
    assert repr(mixed_stream(0.0, "mpc")) == repr(mixed_stream(0.0, "acc"))


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"rate_pct": 120.0}, ("rate_pct", "120")),
        ({"rate_pct": -1.0}, ("rate_pct", "-1")),
        ({"law": "idm"}, ("law", "'idm'")),
        ({"duration_s": 0.0}, ("duration_s", "0")),
    ],
)
def test_bad_stream_inputs_name_field_and_value(kwargs, words):
    with pytest.raises(ConfigError) as err:
        mixed_stream(**kwargs)
    assert all(w in str(err.value) for w in words)


def test_run_study_rejects_bad_rates_and_laws_before_any_run():
    with pytest.raises(ConfigError, match=r"rates_pct.*101"):
        run_study([0.0, 101.0], ["cacc"], 1, executor="serial")
    with pytest.raises(ConfigError, match=r"law.*'lqr'"):
        run_study([0.0], ["cacc", "lqr"], 1, executor="serial")


def test_cli_rejects_a_bad_rate(tmp_path, capsys):
    assert main(["cosim-study", "--rates", "0,150", "--out", str(tmp_path / "s")]) == 2
    assert "150" in capsys.readouterr().err
    assert not (tmp_path / "s").exists() or not any((tmp_path / "s").iterdir())


class _ScriptedSumo:
    """A libsumo stand-in for the monitor: a lead car p0 at 15 m/s and a follower s0 at
    20 m/s 10 m behind it all run; on the detector edge, vehicle k appears at t = 30 + 3k s
    (k = 0 … 9) and the stream's two cars at 10 s and 12 s, three cars in lane 0 between."""

    def __init__(self, step_s: float) -> None:
        self.t = 0.0
        self.step_s = step_s
        schedule = {f"h{k}": (30.0 + 3.0 * k, "down_1") for k in range(10)}
        schedule |= {"p0": (10.0, "down_0"), "x1": (11.0, "down_0"), "x2": (11.5, "down_0"), "s0": (12.0, "down_0")}
        self.schedule = schedule
        speeds = {"p0": 15.0, "s0": 20.0}
        self.lane_change_modes: dict[str, int] = {}
        self.vehicle = SimpleNamespace(
            setLaneChangeMode=self.lane_change_modes.__setitem__,
            getSpeed=lambda vid: speeds[vid],
            getLeader=lambda vid, dist: ("p0", 7.5) if vid == "s0" else None,
            getMinGap=lambda vid: 2.5,
            getLaneID=lambda vid: self.schedule[vid][1],
            getIDList=lambda: [],
        )
        self.edge = SimpleNamespace(
            getLastStepVehicleIDs=lambda edge: [v for v, (tc, _) in self.schedule.items() if tc <= self.t + 1e-9]
        )
        self.simulation = SimpleNamespace(getTime=lambda: self.t + self.step_s, getCollisions=lambda: [])


def test_monitor_measures_worked_out_by_hand():
    step_s = 0.5
    ls = _ScriptedSumo(step_s)
    monitor = _Monitor(
        stream=["p0", "s0"], humans=["s0"], ours={"p0"}, detector_edge="down", detector_lane="down_0",
        platoon_lanes={"down_0"}, step_s=step_s, traces=False,
    )  # fmt: skip
    for k in range(121):  # t = 0 … 60 s
        ls.t = k * step_s
        monitor(ls)
    m = monitor.summary(duration_s=60.0, throughput_from_s=30.0)
    assert ls.lane_change_modes == {"s0": 0}  # the stream's human keeps its lane
    # 10 vehicles cross in [30, 60] s: 10 / 30 s = 1200 veh/h
    assert m["road_throughput_veh_h"] == pytest.approx(1200.0)
    # after the lead car (10 s) up to s0 (12 s) three enter lane 0 (x1, x2, s0): 3 / 2 s
    assert m["stream_flow_veh_h"] == pytest.approx(5400.0)
    # gap 7.5 + minGap 2.5 = 10 m closing at 5 m/s: TTC 2 s
    assert m["min_ttc_s"] == pytest.approx(2.0)
    assert m["min_ttc_human_s"] == pytest.approx(2.0)
    assert math.isnan(m["min_ttc_equipped_s"])
    # RSS (ρ 0.5 s, a 2, b_min 4, b_max 8): 20·0.5 + 0.25 + 21²/8 − 15²/16 = 51.3125 m
    assert m["min_rss_margin_m"] == pytest.approx(10.0 - 51.3125)
    assert m["cut_ins"] == 0.0
    # nobody brakes: no speed drop, amplification undefined (0 / 0)
    assert m["speed_drop_0_mps"] == 0.0
    assert math.isnan(m["wave_amplification"])
    assert BRAKE_AT_S < 60.0


def _platoon(gap: np.ndarray, speed_mps: float = 20.0, dt: float = 1.0) -> Result:
    """Lead car, followers (rows 1 …, the last the trailer) at ``speed_mps`` with ``gap``,
    in spacing control at Ṙ = 0, d₀ = 2 m."""
    n, m = gap.shape
    nan = np.full((n, m), math.nan)
    mode = np.full((n, m), 4, dtype=np.int8)  # Mode.SPACING
    mode[0] = 0  # the lead car: imposed
    return Result(
        scenario_name="synthetic", time_s=np.arange(m) * dt, position_m=nan.copy(),
        speed_mps=np.full((n, m), speed_mps), accel_mps2=np.zeros((n, m)), accel_cmd_mps2=np.zeros((n, m)),
        gap_m=gap, range_rate_mps=np.where(np.isfinite(gap), 0.0, math.nan), ttc_inv_1ps=nan.copy(), mode=mode,
        msg_age_s=nan.copy(), solve_time_s=nan.copy(), solver_status=np.zeros((n, m), dtype=np.int8),
        mu=nan.copy(), mu_estimate=nan.copy(), vehicle_length_m=np.full(n, 4.5),
        controller_names=("imposed",) + ("x",) * (n - 1),
        metadata={"time_gap_s": [math.nan] + [0.6] * (n - 1), "standstill_gap_m": [math.nan] + [2.0] * (n - 1)},
    )  # fmt: skip


def test_time_gap_measures_worked_out_by_hand():
    # 0 … 40 s at 20 m/s; car 1 at d0 + 0.6·v = 14 m, car 2 at d0 + 1.0·v = 22 m, the trailer at
    # d0 + 0.2·v = 6 m; before 10 s and after the braking (32 s) every gap is 100 m
    t = np.arange(41.0)
    gap = np.vstack([np.full(41, math.nan), np.full(41, 14.0), np.full(41, 22.0), np.full(41, 6.0)])
    gap[1:, (t < 10.0) | (t > BRAKE_AT_S)] = 100.0
    m = time_gap_measures(_platoon(gap))
    # kept h: median of 0.6 and 1.0 (the trailer's 0.2 left out: with it, the median would be 0.6)
    assert m["kept_time_gap_s"] == pytest.approx(0.8)
    # gap/v: 14/20 = 0.7 and 22/20 = 1.1, median 0.9
    assert m["effective_time_gap_s"] == pytest.approx(0.9)
    # the lead car and the trailer only (0 %), or a run that ends before the window: NaN
    assert all(math.isnan(v) for v in time_gap_measures(_platoon(gap[[0, 3]])).values())
    assert all(math.isnan(v) for v in time_gap_measures(_platoon(gap[:, :6])).values())


def test_a_car_behind_a_sumo_driver_is_measured_to_that_driver():
    # car 1 (ours) behind SUMO's s0 (the stream p0, s0, p1; p2 the trailer): the result's range
    # rate is to the lead car and says 0, but car 1 closes on s0 at 1 m/s over 10 … 25 s
    gap = np.vstack([np.full(41, math.nan), np.full(41, 14.0), np.full(41, 30.0)])
    result = _platoon(gap)
    t = result.time_s[:-1]
    closing = (t >= 10.0) & (t < 25.0)
    monitor = SimpleNamespace(
        stream=["p0", "s0", sumo_id(1)], ours={"p0", "p1", "p2"}, time_s=list(t),
        speed=[[20.0, 20.0 - c, 20.0] for c in closing], front_speed=[[math.nan, 20.0, 20.0 - c] for c in closing],
    )  # fmt: skip
    fixed = _with_sumo_range_rate(result, monitor)
    assert fixed.range_rate_mps[1, :-1] == pytest.approx(np.where(closing, -1.0, 0.0))
    assert fixed.range_rate_mps[1, -1] == 0.0  # not sampled: the recorded one kept
    np.testing.assert_array_equal(fixed.range_rate_mps[2], result.range_rate_mps[2])  # not in the stream
    # car 1's gap to s0 while closing, 8 m: (8 − 2)/20 = 0.3 s, at most samples of 10 … 32 s;
    # measured to s0 those samples are no steady following and the kept h is the 0.6 s of the rest
    closer = gap.copy()
    closer[1, :-1][closing] = 8.0
    assert time_gap_measures(dataclasses.replace(fixed, gap_m=closer))["kept_time_gap_s"] == pytest.approx(0.6)
    assert time_gap_measures(dataclasses.replace(result, gap_m=closer))["kept_time_gap_s"] == pytest.approx(0.3)


# --- with SUMO -----------------------------------------------------------------------------


def test_sumo_seed_comes_from_our_seed():
    assert draw_sumo_seed(3) == draw_sumo_seed(3)
    assert len({draw_sumo_seed(s) for s in range(20)}) == 20
    assert all(0 <= draw_sumo_seed(s) < 2**31 - 1 for s in range(20))


libsumo = pytest.importorskip("libsumo", reason="SUMO is not installed (pip install 'cacc-mpc[sumo]')")

SHORT_S = 8.0
"""Runs long enough for the ramp's first cars and every SUMO draw to show (fast tests)."""


def _traced(seed: int):
    scenario = dataclasses.replace(mixed_stream(50.0, "acc", duration_s=SHORT_S), seed=seed)
    return MixedTrafficRun(traces=True)(scenario)


def test_same_seed_same_run_other_seed_other_traffic():
    a, b, c = _traced(1), _traced(1), _traced(2)
    ma, mb, mc = (r.metadata["mixed_traffic"] for r in (a, b, c))
    np.testing.assert_array_equal(ma["stream_speed_mps"], mb["stream_speed_mps"])
    np.testing.assert_array_equal(ma["space_time"], mb["space_time"])
    np.testing.assert_array_equal(a.position_m, b.position_m)
    # another seed: other SUMO drivers (dawdling, flows), so other speeds of the stream's humans
    assert not np.array_equal(ma["stream_speed_mps"], mc["stream_speed_mps"])
    assert ma["equipped_cars"] == 4.0


def test_study_through_sweep_runs_the_all_human_case_once():
    table = run_study([0.0, 50.0], ["cacc", "acc"], [0], duration_s=5.0, executor="serial", progress=False)
    assert len(table) == 4
    assert table.attrs["computed"] == 3  # 0 % is one scenario for both laws
    assert (table["status"] == "ok").all(), table["error"].tolist()
    human = table[table["rate_pct"] == 0.0]
    assert human["stream_flow_veh_h"].nunique(dropna=False) == 1
    assert set(table["equipped_cars"]) == {0.0, 4.0}


def test_placed_humans_need_traffic_and_sane_values():
    scenario = stop_and_go(controller="acc", n_vehicles=2)
    with pytest.raises(ConfigError, match="needs traffic"):
        cosimulate(scenario, placed_humans=[(-100.0, 20.0)], fcd=False)
    with pytest.raises(ConfigError, match=r"placed_humans\[0\].*-1"):
        cosimulate(scenario, traffic=HumanTraffic(), placed_humans=[(-100.0, -1.0)], fcd=False)


def test_cli_writes_the_tables_and_figures(tmp_path, capsys):
    out = tmp_path / "study"
    argv = ["cosim-study", "--rates", "0,100", "--laws", "acc", "--seeds", "1", "--duration-s", "5", "--quiet"]
    assert main([*argv, "--figure-rate", "100", "--figure-law", "acc", "--out", str(out)]) == 0
    assert sorted(p.name for p in out.iterdir() if not p.name.startswith(".")) == [
        "cosim_study.csv", "cosim_study.png", "cosim_study_summary.csv", "space_time.png",
    ]  # fmt: skip
    import pandas as pd

    rows = pd.read_csv(out / "cosim_study.csv")
    assert rows["rate_pct"].tolist() == [0.0, 100.0] and (rows["status"] == "ok").all()
    assert "wrote" in capsys.readouterr().out


def test_kept_time_gap_is_the_laws_h_at_100_pct_and_nan_at_0():
    # 20 s: the stream follows steadily from 10 s on (the braking comes at 32 s)
    runs = {
        rate: MixedTrafficRun()(dataclasses.replace(mixed_stream(rate, "cacc", duration_s=20.0), seed=0))
        for rate in (0.0, 100.0)
    }
    full = runs[100.0].metadata["mixed_traffic"]
    h, d0 = controller_config("cacc").time_gap_s, controller_config("cacc").standstill_gap_m
    # a constant-time-gap law at steady state keeps (gap − d0)/v = h and gap/v = h + d0/v
    assert abs(full["kept_time_gap_s"] - h) < 0.05
    assert abs(full["effective_time_gap_s"] - (h + d0 / runs[100.0].speed_mps[1, -1])) < 0.05
    none = runs[0.0].metadata["mixed_traffic"]
    assert math.isnan(none["kept_time_gap_s"]) and math.isnan(none["effective_time_gap_s"])


def test_the_stream_starts_in_steady_following_behind_a_lead_car_declaring_its_lag():
    # the harness alone (no SUMO): 100 % MPC at 90 km/h, every car at the CACC's 2 + 0.6·25 = 17 m.
    # Behind a lag-free lead car (declaring no lag) car 1 got no credit, needed its radar-only
    # 27.5 m and braked from 25 to 12.2 m/s within 4 s; behind the lead car declaring the plant's
    # 0.5 s lag every car keeps its 17 m and 25 m/s until the braking
    from cacc_mpc.simulation import simulate

    sc = mixed_stream(100.0, "mpc", duration_s=20.0)
    assert sc.leader.lag_s == pytest.approx(0.5)
    r = simulate(sc)
    assert np.nanmin(r.speed_mps[1:-1]) > 24.9
    assert np.nanmax(np.abs(r.gap_m[1:-1] - 17.0)) < 0.1
