"""SUMO co-simulation (cacc_mpc.cosim): exactness against the harness, SUMO's gap offset,
insertion, and the one-line errors of a missing/wrong SUMO, a bad network and a SUMO failing
mid-run."""

from __future__ import annotations

import dataclasses
import math
import sys

import numpy as np
import pytest

from cacc_mpc import scenarios, simulation
from cacc_mpc.controllers import available_controllers
from cacc_mpc.cosim import (
    CosimError,
    HumanTraffic,
    OnRamp,
    RingRoad,
    StraightRoad,
    backend,
    build_network,
    cosimulate,
    loop,
    network,
)
from cacc_mpc.cosim.crosscheck import exactness_scenario
from cacc_mpc.errors import ConfigError, SimulationError
from cacc_mpc.leader import PiecewiseSpeed
from cacc_mpc.scenario import LeaderSpec
from cacc_mpc.simulation import simulate

pytest.importorskip("libsumo", reason="SUMO is not installed (pip install 'cacc-mpc[sumo]')")


def _braking(controller: str, duration_s: float = 4.0, n_vehicles: int = 4):
    """The exactness run (stop_and_go's platoon, the leader braking at 3 m/s² to 5 m/s from
    t = 0.5 s: every gap changes by metres within the run)."""
    return exactness_scenario(controller, duration_s, n_vehicles)


@pytest.mark.parametrize("controller", available_controllers())
def test_one_lane_cosim_reproduces_the_harness(controller):
    scenario = _braking(controller)
    ours = simulate(scenario)
    co = cosimulate(scenario, fcd=False)
    # SUMO's gaps (getLeader + minGap) are the harness's at every step, to 1e-6 m
    assert co.sumo_gap_m.shape == ours.gap_m.shape
    assert np.nanmax(np.abs(co.sumo_gap_m[1:] - ours.gap_m[1:])) < 1e-6
    assert np.nanmax(np.abs(co.result.position_m - ours.position_m)) < 1e-6
    # the run is not trivial: the first gap moves by more than 1 m
    g = ours.gap_m[1]
    assert np.nanmax(g) - np.nanmin(g) > 1.0
    assert co.foreign_targets == {}


def test_getleader_min_gap_is_added_back():
    # a two-car platoon at a 15.5 m bumper gap: getLeader says 15.5 − minGap (2.5) = 13.0 m;
    # the loop reports 15.5 m at t = 0 (SUMO would also not insert it without insertionChecks="none")
    base = scenarios.stop_and_go(controller="ctg", n_vehicles=2)
    follower = dataclasses.replace(base.followers[0], initial_gap_m=15.5)
    scenario = dataclasses.replace(base, followers=(follower,), duration_s=0.05)
    co = cosimulate(scenario, fcd=False)
    assert co.sumo_gap_m[1, 0] == pytest.approx(15.5, abs=1e-9)
    assert loop.OUR_MIN_GAP_M == 2.5


def test_a_platoon_sumo_does_not_insert_is_detected(monkeypatch):
    # without insertionChecks="none" SUMO silently skips a follower at 15.5 m and 50 km/h
    original = loop._routes_xml
    monkeypatch.setattr(loop, "_routes_xml", lambda *a: original(*a).replace(' insertionChecks="none"', ""))
    base = scenarios.stop_and_go(controller="ctg", n_vehicles=3)
    followers = tuple(dataclasses.replace(f, initial_gap_m=15.5) for f in base.followers)
    with pytest.raises(SimulationError, match=r"SUMO did not insert vehicle\(s\) \[1, 2\]"):
        cosimulate(dataclasses.replace(base, followers=followers, duration_s=1.0), fcd=False)


def test_sumo_losing_a_vehicle_mid_run_keeps_the_partial_result():
    scenario = _braking("ctg", duration_s=3.0)

    def remove_at_2s(ls):
        if abs(ls.simulation.getTime() - 2.0) < 1e-9:
            ls.vehicle.remove("p2")

    with pytest.raises(CosimError, match=r"stopped: SUMO failed: Vehicle 'p2' is not known\. at t = 2\.00 s") as info:
        cosimulate(scenario, fcd=False, step_hook=remove_at_2s)
    partial = info.value.partial
    assert partial is not None and "SUMO failed" in partial.metadata["incomplete"]
    # SUMO's clock is one step ahead: at its t = 2.00 s it holds our t = 1.99 s and fails to
    # take our t = 2.00 s; the state our plants reached at 2.00 s is the last one kept
    k = round(2.00 / 0.01)
    assert np.isfinite(partial.position_m[:, k]).all() and np.isnan(partial.position_m[:, k + 1]).all()
    assert "\n" not in str(info.value)


def test_sumo_closing_mid_run_is_one_line():
    scenario = _braking("ctg", duration_s=2.0)

    def close_at_1s(ls):
        if abs(ls.simulation.getTime() - 1.0) < 1e-9:
            ls.close()

    with pytest.raises(CosimError) as info:
        cosimulate(scenario, fcd=False, step_hook=close_at_1s)
    assert "\n" not in str(info.value) and info.value.partial is not None


def test_no_sumo_installed(monkeypatch):
    monkeypatch.setitem(sys.modules, "libsumo", None)  # import libsumo raises ImportError
    with pytest.raises(SimulationError, match=r"SUMO is not installed .*pip install \"cacc-mpc\[sumo\]\""):
        backend.load_libsumo()


def test_other_sumo_version():
    with pytest.raises(SimulationError, match=r"SUMO 1\.27\.0 is installed; the co-simulation needs SUMO 1\.28\.0"):
        backend.check_version("1.27.0")
    backend.check_version("1.28.0")


def test_network_that_does_not_parse(tmp_path):
    bad = tmp_path / "bad.net.xml"
    bad.write_text("<net><edge id=")
    with pytest.raises(SimulationError, match="does not parse"):
        network.check_net_file(bad)
    other = tmp_path / "routes.xml"
    other.write_text("<routes/>")
    with pytest.raises(SimulationError, match="is no SUMO network"):
        network.check_net_file(other)


def test_netconvert_refusing_the_plain_files(tmp_path, monkeypatch):
    # an edge to a node that does not exist: netconvert's own error line comes back
    original = network.write_plain

    def broken(net, directory):
        nod, edg = original(net, directory)
        edg.write_text('<edges><edge id="main" from="start" to="nowhere"/></edges>')
        return nod, edg

    monkeypatch.setattr(network, "write_plain", broken)
    with pytest.raises(SimulationError, match=r"netconvert could not build the StraightRoad network: .*nowhere"):
        build_network(StraightRoad(), tmp_path)


def test_generated_networks(tmp_path):
    # straight road: one edge of the asked length and lanes; on-ramp: the acceleration lane
    import xml.etree.ElementTree as ET

    def lanes(path):
        root = ET.parse(path).getroot()
        return {
            e.get("id"): [float(lane.get("length")) for lane in e.findall("lane")]
            for e in root.findall("edge")
            if e.get("function") != "internal"
        }

    (tmp_path / "s").mkdir()
    straight = lanes(build_network(StraightRoad(n_lanes=3, length_m=1000.0), tmp_path / "s"))
    assert list(straight) == ["main"] and straight["main"] == pytest.approx([1000.0] * 3, abs=0.01)
    (tmp_path / "r").mkdir()
    ramp = lanes(build_network(OnRamp(n_lanes=2, length_m=3000.0, merge_at_m=1000.0), tmp_path / "r"))
    assert [len(ramp[e]) for e in ("up", "accel", "down", "ramp")] == [2, 3, 2, 1]
    # the platoon's path is one straight line y = −(n − 1 − j + ½)·3.2 m through the main road
    assert OnRamp(n_lanes=2).platoon_path().start_xy_m == pytest.approx((0.0, -4.8))
    root = ET.parse(tmp_path / "r" / "net.net.xml").getroot()
    shapes = {lane.get("id"): lane.get("shape") for lane in root.iter("lane")}
    for lane_id in ("up_0", "accel_1", "down_0"):  # netconvert puts that lane's centre line there
        ys = [float(point.split(",")[1]) for point in shapes[lane_id].split()]
        assert ys == pytest.approx([-4.8] * len(ys), abs=1e-6)
    # ring: four quarter edges; lane 0 runs 1.6 m inside the node circle of circumference C,
    # so the lanes add up to 2π(C/2π − 1.6) = C − 10.05 m (less the junctions' internal lanes)
    (tmp_path / "o").mkdir()
    ring = lanes(build_network(RingRoad(circumference_m=230.0), tmp_path / "o"))
    assert sorted(ring) == ["q0", "q1", "q2", "q3"]
    total = sum(length[0] for length in ring.values())
    assert 230.0 - 2 * math.pi * 1.6 - 12.0 < total < 230.0 - 2 * math.pi * 1.6


def test_bad_input_before_the_run():
    scenario = _braking("ctg")
    with pytest.raises(ConfigError, match=r"OnRamp.length_m = 600.0 is too short"):
        cosimulate(scenario, OnRamp(length_m=600.0, merge_at_m=100.0, merge_length_m=100.0))
    with pytest.raises(ConfigError, match=r"StraightRoad.platoon_lane must be < n_lanes = 2, got 2"):
        StraightRoad(n_lanes=2, platoon_lane=2)
    with pytest.raises(ConfigError, match=r"entries \['ramp'\] that StraightRoad does not have"):
        cosimulate(scenario, traffic=HumanTraffic({"ramp": 100.0}))
    cut_in = scenarios.cut_in(controller="acc")
    with pytest.raises(ConfigError, match="cars entering or leaving the lane"):
        cosimulate(cut_in)


def _cut_in_scenario(controller: str, n_vehicles: int):
    base = scenarios.stop_and_go(controller=controller, n_vehicles=n_vehicles)
    followers = tuple(dataclasses.replace(f, initial_gap_m=40.0) for f in base.followers)
    return dataclasses.replace(base, followers=followers, duration_s=6.0, leader=LeaderSpec(PiecewiseSpeed(50 / 3.6)))


def _cut_in(ls):
    # a SUMO car in lane 1, 18 m behind p1's rear, told to change into lane 0 between p1 and p2
    t = ls.simulation.getTime()
    if abs(t - 0.5) < 1e-9:
        pos = ls.vehicle.getLanePosition("p1") - 4.0 - 18.0
        ls.vehicle.add("intruder", "platoon", departLane="1", departPos=repr(pos), departSpeed=repr(50 / 3.6))
    if abs(t - 0.6) < 1e-9:
        ls.vehicle.setLaneChangeMode("intruder", 0)
        ls.vehicle.changeLane("intruder", 0, 5.0)


def test_a_sumo_car_ahead_of_a_batch_is_measured_as_car_by_car(monkeypatch):
    # 8 CTG followers are stepped as one batch, which reads the radar as arrays: the SUMO car
    # cutting in ahead of p2 must reach it there too (the same run car by car, to the bit)
    scenario = _cut_in_scenario("ctg", 9)
    batched = cosimulate(scenario, StraightRoad(n_lanes=2), fcd=False, step_hook=_cut_in).result
    monkeypatch.setattr(simulation, "BATCH_MIN_FOLLOWERS", 10**9)
    each = cosimulate(scenario, StraightRoad(n_lanes=2), fcd=False, step_hook=_cut_in).result
    for name in ("position_m", "speed_mps", "accel_cmd_mps2", "gap_m"):
        np.testing.assert_array_equal(getattr(batched, name), getattr(each, name), err_msg=name)


def test_sumo_car_cutting_in_is_a_radar_target_without_v2v():
    # the platoon on lane 0 of a two-lane road; a SUMO car cuts in between p1 and p2
    scenario = _cut_in_scenario("cacc", 3)
    co = cosimulate(scenario, StraightRoad(n_lanes=2), fcd=False, step_hook=_cut_in)
    assert "intruder" in co.foreign_targets
    # before the cut-in p2 follows p1 at 40 m; after it, the intruder's rear: ~40 − 18 − 5 = 17 m
    assert co.sumo_gap_m[2, 10] == pytest.approx(40.0, abs=0.5)
    assert math.isfinite(co.sumo_gap_m[2, -1]) and co.sumo_gap_m[2, -1] < 30.0
    # the intruder sends nothing: p2 has p1's message before the cut-in (t = 0.4 s), none after
    assert math.isfinite(co.result.msg_age_s[2, 40]) and math.isnan(co.result.msg_age_s[2, -1])
    assert co.result.gap_m[2, -1] == co.sumo_gap_m[2, -1]  # the result's gap is SUMO's
