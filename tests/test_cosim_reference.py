"""Plexe's and SUMO's models inside SUMO as references (cacc_mpc.cosim.reference) and the
cross-check on Plexe's scenarios (cacc_mpc.cosim.crosscheck); the cosim command line."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from cacc_mpc.cli import main
from cacc_mpc.cosim.crosscheck import PLEXE_SPEED_MPS, compare, plexe_scenario
from cacc_mpc.cosim.reference import ReferenceModel, run_reference
from cacc_mpc.errors import ConfigError
from cacc_mpc.leader import ConstantSpeed
from cacc_mpc.scenario import LeaderSpec

pytest.importorskip("libsumo", reason="SUMO is not installed (pip install 'cacc-mpc[sumo]')")


def _constant(model: str, gap_m: float, duration_s: float, n_cars: int = 3):
    base = plexe_scenario("braking6", model, n_cars=n_cars)
    followers = tuple(dataclasses.replace(f, initial_gap_m=gap_m) for f in base.followers)
    leader = LeaderSpec(ConstantSpeed(PLEXE_SPEED_MPS), length_m=base.leader.length_m)
    return dataclasses.replace(base, leader=leader, followers=followers, duration_s=duration_s)


def test_plexe_ploeg_settles_at_its_time_gap():
    # Ploeg's policy in Plexe: d = 2 m + h·v. With h = 1.0 s set through carFollowModel.ccph, a
    # platoon started at the h = 0.5 s gap (15.89 m) falls back to 2 + 1.0·27.78 = 29.78 m
    model = ReferenceModel("ploeg_h1", "CC", 4, (("ccph", "1.0"), ("ccpkp", "0.2"), ("ccpkd", "0.7")))
    result = run_reference(_constant("plexe_ploeg", 2.0 + 0.5 * PLEXE_SPEED_MPS, 60.0), model)
    assert result.gap_m[1:, -1] == pytest.approx([2.0 + 1.0 * PLEXE_SPEED_MPS] * 2, abs=0.3)
    assert result.speed_mps[1:, -1] == pytest.approx([PLEXE_SPEED_MPS] * 2, abs=0.01)


def test_plexe_path_cacc_closes_to_its_constant_spacing():
    # PATH CACC (Rajamani eq. 7.39): the spacing error ε = d − 5 m decays (ξ = 1, ωn = 0.2 rad/s:
    # e^(−0.2·40) ≈ 3e-4 of the 3 m start error after 40 s); at 100 km/h the gap ends at 5 m
    result = run_reference(_constant("plexe_path", 8.0, 40.0), "plexe_path")
    assert result.gap_m[1:, -1] == pytest.approx([5.0, 5.0], abs=0.05)


def test_plexe_ploeg_stops_at_its_standstill_gap():
    # −6 m/s² stop from 100 km/h: at standstill Ploeg's policy gives 2 m + h·0 = 2 m behind each car
    # (the first follower, which meets the imposed step of the leader, comes closest)
    scenario = plexe_scenario("braking6", "plexe_ploeg", n_cars=4)
    result = run_reference(scenario, "plexe_ploeg")
    assert result.speed_mps[:, -1] == pytest.approx([0.0] * 4, abs=0.2)
    assert result.gap_m[2:, -1] == pytest.approx([2.0, 2.0], abs=0.15)
    assert np.nanmin(result.gap_m[1]) < np.nanmin(result.gap_m[2:])


def test_sinusoidal_peak_string_gain_agrees_with_plexe():
    # our Ploeg (h 0.5, kp 0.2, kd 0.7, lag 0.5 s, ideal 10 Hz beacons) against Plexe's in SUMO
    c = compare("sinusoidal", "plexe_ploeg", n_cars=4)
    assert abs(c.gain_difference) < 0.02
    assert c.reference_collisions == () and c.ours_collisions == ()


def test_reference_bad_input():
    scenario = plexe_scenario("braking6", "sumo_cacc", n_cars=2)
    with pytest.raises(ConfigError, match="needs a Plexe model, got 'sumo_cacc'"):
        run_reference(scenario, "sumo_cacc", leader_through_engine=True)
    with pytest.raises(ConfigError, match="reference model must be one of"):
        run_reference(scenario, "plexe")
    with pytest.raises(ConfigError, match="whole number of steps"):
        run_reference(scenario, "plexe_ploeg", beacon_period_s=0.015)


def test_cosim_command_writes_result_metrics_and_fcd(tmp_path, capsys):
    from cacc_mpc import scenarios

    setup = tmp_path / "short.toml"
    short = dataclasses.replace(scenarios.stop_and_go(controller="ctg", n_vehicles=3), duration_s=5.0)
    setup.write_text(short.to_toml(), encoding="utf-8")
    out = tmp_path / "run"
    status = main(["cosim", "--scenario", str(setup), "--out", str(out)])
    assert status == 0
    for name in ("result.npz", "result.parquet", "metrics.csv", "scenario.toml", "fcd.xml"):
        assert (out / name).stat().st_size > 0
    assert not (out / "incomplete.txt").exists()
    assert "<fcd-export" in (out / "fcd.xml").read_text()[:2000]
    assert main(["cosim", "stop_and_go", "--reference", "plexe", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--reference must be one of" in err[0]
