"""The lane model: who is ahead is a query (cacc_mpc.lane), and the traffic scenarios built on it."""

from __future__ import annotations

import ast
import pathlib
from dataclasses import dataclass, replace

import numpy as np
import pytest
from scipy.linalg import expm

import cacc_mpc
from cacc_mpc import metrics, scenarios
from cacc_mpc.channel import ChannelConfig, LinkChannel
from cacc_mpc.controllers import Command, ControllerConfig, CTGConfig
from cacc_mpc.controllers.cruise import CruiseConfig
from cacc_mpc.errors import ConfigError
from cacc_mpc.lane import NONE, Lane
from cacc_mpc.leader import ConstantSpeed
from cacc_mpc.scenario import VEHICLE_LENGTH_M, LeaderSpec, Scenario, VehicleSpec

L = 4.1  # car length [m]
V = 25.0  # 90 km/h
CTG_GAP = 2.0 + 1.1 * V  # the CTG's d_min + h v = 29.5 m


# --- the lane on its own ------------------------------------------------------------------------


def test_ahead_follows_positions_and_changes_only_at_entries_and_exits():
    # rows 0..3; vehicle 3 is in another lane until step 5, vehicle 1 leaves at step 8; at step 5
    # vehicle 3 (x = 55 m) enters between 0 (x = 100 m) and 1 (x = 50 m): 0 -> 3 -> 1 -> 2
    lane = Lane([0, 0, 0, 5], [10, 8, 10, 10], 10, [100.0, 50.0, 0.0, 55.0])
    assert lane.events == [5, 8]
    assert lane.ahead == [NONE, 0, 1, NONE] and not lane.chain  # vehicle 3 has none ahead: no chain
    assert not lane.update(4, [0.0] * 4)  # no event at step 4: nothing recomputed
    assert lane.update(5, [100.0, 50.0, 0.0, 55.0])
    assert lane.ahead == [NONE, 3, 1, 0] and not lane.chain
    assert lane.update(8, [100.0, 50.0, 0.0, 55.0])  # vehicle 1 has left: 2 follows 3
    assert lane.ahead == [NONE, NONE, 3, 0]
    assert lane.members(8) == [0, 2, 3] and not lane.in_lane(1, 8) and lane.in_lane(1, 7)
    assert lane.segments(9) == [(0, 5, [NONE, 0, 1, NONE]), (5, 8, [NONE, 3, 1, 0]), (8, 10, [NONE, NONE, 3, 0])]
    assert lane.segments(6)[-1] == (5, 7, [NONE, 3, 1, 0])  # cut at the last recorded step


def test_rows_lane_is_a_static_chain():
    lane = Lane.of_rows(4, 100)
    assert lane.static and lane.chain and lane.ahead == [NONE, 0, 1, 2]


def test_only_the_lane_answers_who_is_ahead():
    # no module of the package but cacc_mpc.lane builds a map of who is ahead of whom: the radar,
    # the loop's gaps and collisions, the target id, the recorded gaps and the V2V routing all
    # read Lane.ahead; the modules that need it import the lane
    package = pathlib.Path(cacc_mpc.__file__).parent
    owners = []
    for path in package.rglob("*.py"):
        tree = ast.parse(path.read_text(encoding="utf-8"))
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.ClassDef) and "ahead" in node.name.lower():
                owners.append(f"{path.relative_to(package)}:{node.name}")
            if isinstance(node, ast.Attribute) and isinstance(node.ctx, ast.Store) and node.attr == "ahead":
                owners.append(f"{path.relative_to(package)}:self.ahead")
    assert {o.split(":")[0] for o in owners} == {"lane.py"}, owners
    for user in ("simulation.py", "sensors.py"):
        source = (package / user).read_text(encoding="utf-8")
        assert "from .lane import" in source


# --- the loop takes the general path exactly as the rows' fast path -------------------------


def test_the_general_path_gives_the_fast_paths_run_bit_for_bit():
    # the same platoon plus a car far behind that enters the lane only at the last step: every
    # step before it runs the general path (no chain: that car has none ahead; V2V on all links,
    # routed by the lane); the first four vehicles' records are identical to the run without it
    base = scenarios.paper_oscillation(period_s=20.0, controller="cacc", time_gap_s=0.6, n_vehicles=4, duration_s=30.0)
    extra = VehicleSpec(CTGConfig(), 500.0, V, V, in_lane_from_s=base.duration_s)
    with_extra = replace(base, followers=(*base.followers, extra))
    a, b = cacc_mpc.simulate(base), cacc_mpc.simulate(with_extra)
    for name in ("position_m", "speed_mps", "accel_cmd_mps2", "gap_m", "range_rate_mps", "msg_age_s"):
        assert np.array_equal(getattr(a, name), getattr(b, name)[:4], equal_nan=True), name
    assert np.isnan(b.gap_m[4, :-1]).all() and b.gap_m[4, -1] > 400.0


# --- observations: radar target and V2V partner change with the lane --------------------------


@dataclass(frozen=True, kw_only=True)
class _SpyCTG(CTGConfig):
    """A CTG law that logs what vehicle ``watch`` observes (target, V2V senders)."""

    name = "spy_ctg"
    watch: int = 0

    def build(self, context):
        inner = CTGConfig.build(self, context)
        log = SEEN.setdefault(context.vehicle_index, [])

        class Spy:
            sample_period_s = inner.sample_period_s

            def reset(self):
                inner.reset()

            def step(self, obs) -> Command:
                sender = [None if m is None else m.sender for m in (obs.preceding_msg, obs.leading_msg)]
                leader = None if obs.platoon_leader_msg is None else obs.platoon_leader_msg.sender
                log.append((round(obs.time_s, 2), obs.target_id, *sender, leader))
                return inner.step(obs)

        return Spy()


SEEN: dict[int, list] = {}


def _log(vehicle: int, t: float):
    return next(row for row in SEEN[vehicle] if row[0] == t)


def test_leave_middle_gap_jumps_to_two_gaps_and_a_car_and_the_v2v_partner_follows():
    SEEN.clear()
    sc = scenarios.leave_middle(controller=_SpyCTG(), n_vehicles=5, leaving_vehicle=2, leave_time_s=10.0)
    r = cacc_mpc.simulate(sc)
    k = 1000  # t = 10 s: vehicle 2 is out of the lane
    # steady following at 29.5 m; at the instant vehicle 2 leaves, vehicle 3's target is vehicle 1 at
    # 29.5 + 4.1 + 29.5 = 63.1 m (all drove at 25 m/s until then)
    assert r.gap_m[3, k - 1] == pytest.approx(CTG_GAP, abs=1e-9)
    assert r.gap_m[3, k] == pytest.approx(2 * CTG_GAP + L, abs=1e-9)
    assert np.isnan(r.gap_m[2, k:]).all() and r.gap_m[2, k - 1] == pytest.approx(CTG_GAP, abs=1e-9)
    assert _log(3, 9.99)[1:4] == (2, 2, 1) and _log(3, 10.0)[1:4] == (1, 1, 0)  # target, preceding, two ahead
    assert _log(4, 10.0)[1:4] == (3, 3, 1)  # vehicle 4 now has 1 two ahead
    # ... and keeps hearing vehicle 1 as its car ahead (vehicle 2 still broadcasts from the next lane)
    assert all(_log(3, t)[1:3] == (1, 1) for t in (10.5, 15.0, 30.0, 60.0))
    # fresh: at most a period (0.1 s), the longest latency (60 ms) and one loss's extra period (the
    # paper's loss model) old
    assert np.nanmax(r.msg_age_s[3, k + 50 :]) <= 0.1 + 0.06 + 0.1 + 1e-9
    # it closes up to its policy and never below it by more than 10 %
    tail = r.gap_m[3, -100:]
    assert tail.mean() == pytest.approx(CTG_GAP, rel=0.1) and np.nanmin(r.gap_m[3]) > 0.9 * CTG_GAP
    assert not r.collisions


def test_cut_out_reveals_the_stopped_car_at_the_chosen_gap():
    SEEN.clear()
    sc = scenarios.cut_out(controller=_SpyCTG(), revealed_gap_m=90.0, cut_out_time_s=10.0, n_vehicles=3)
    r = cacc_mpc.simulate(sc)
    k = 1000
    # the car that leaves drives exactly 25 m/s (cruise control at its set speed commands 0)
    assert np.array_equal(r.speed_mps[1], np.full(r.time_s.size, V))
    assert r.gap_m[2, k - 1] == pytest.approx(CTG_GAP, abs=1e-9)  # to the car that leaves
    assert r.gap_m[2, k] == pytest.approx(90.0, abs=1e-9)  # to the stopped car, as placed
    assert _log(2, 9.99)[1] == 1 and _log(2, 10.0)[1] == 0
    # neither the car that leaves nor the stopped car (a parked car, by default) has V2V
    assert _log(2, 9.99)[2] is None and _log(2, 10.1)[2] is None
    # it brakes to a stop behind it: 25 m/s over 90 - 2 m needs 25**2 / (2 * 88) = 3.55 m/s² at least
    assert not r.collisions and r.speed_mps[2, -1] < 0.2 and 2.0 < r.gap_m[2, -1] < 4.0
    assert r.accel_mps2[2].min() < -(25.0**2) / (2 * 88.0)


def test_merge_gaps_at_the_merge_and_the_ctg_opening_its_gap_as_its_gains_say():
    sc = scenarios.merge(controller="ctg", n_vehicles=5, merge_ahead_of=2, merge_time_s=10.0, merge_gap_m=10.0)
    r = cacc_mpc.simulate(sc)
    k = 1000
    # five cars: the leader, members 1-3, the merger (the last row); it enters 10 m behind member 1,
    # and member 2 (now behind it) has 29.5 - 4.1 - 10 = 15.4 m
    assert sc.n_vehicles == 5 and r.metadata["lane_segments"][1][2] == [NONE, 0, 4, 2, 1]
    assert np.isnan(r.gap_m[4, :k]).all() and r.gap_m[4, k] == pytest.approx(10.0, abs=1e-9)
    assert r.gap_m[2, k - 1] == pytest.approx(CTG_GAP, abs=1e-9) and r.gap_m[2, k] == pytest.approx(15.4, abs=1e-9)
    # CTG behind a car at constant speed, lag tau: with e = d0 + h v - R, u = v - v_p, a the
    # acceleration: de/dt = h a + u, du/dt = a, tau da/dt = -a + (-u - lambda e)/h (eq.
    # controller_CTH); e(0) = 29.5 - 15.4 = 14.1 m. The law's solution 10 s after the merge:
    h, lam, tau = 1.1, 0.1, 0.5
    a_mat = np.array([[0.0, 1.0, h], [0.0, 0.0, 1.0], [-lam / (h * tau), -1.0 / (h * tau), -1.0 / tau]])
    e_10 = (expm(a_mat * 10.0) @ np.array([14.1, 0.0, 0.0]))[0]
    e_sim = 2.0 + h * r.speed_mps[2, k + 1000] - r.gap_m[2, k + 1000]
    assert e_10 == pytest.approx(14.1 * np.exp(-1.0), rel=0.1)  # dominated by the pole -lambda
    assert e_sim == pytest.approx(e_10, abs=0.02)  # the 100 Hz sampled law against the continuous one
    assert not r.collisions


@pytest.mark.parametrize(("merger", "ramp_mps"), [("acc", 27.78), ("ctg", 20.0), ("mpc", 25.0)])
def test_a_merger_of_any_law_and_ramp_speed_enters_where_it_was_sent(merger, ramp_mps):
    # the merger starts wherever its ramp speed brings it to its place: 12.7 m behind member 1
    sc = scenarios.merge(controller="ctg", merger=merger, merge_speed_mps=ramp_mps)
    r = cacc_mpc.simulate(sc)
    assert r.gap_m[4, 1000] == pytest.approx(12.7, abs=1e-6) and r.gap_m[2, 1000] == pytest.approx(12.7, abs=1e-6)
    assert sc.followers[-1].set_speed_mps == ramp_mps and sc.followers[-1].connected


def test_join_tail_enters_at_its_gap_and_closes_to_its_policy():
    sc = scenarios.join_tail(controller="ctg", n_vehicles=4, join_time_s=10.0, join_gap_m=60.0)
    r = cacc_mpc.simulate(sc)
    k = 1000
    assert np.isnan(r.gap_m[3, :k]).all() and r.gap_m[3, k] == pytest.approx(60.0, abs=1e-9)
    # it closes from 27.78 m/s to the platoon's 25 m/s and settles at d_min + h v = 29.5 m
    assert r.gap_m[3, -1] == pytest.approx(CTG_GAP, rel=0.1)
    assert np.nanmin(r.gap_m[3]) > 2.0 and not r.collisions


def test_a_connected_revealed_car_is_heard_once_it_is_the_car_ahead():
    SEEN.clear()
    sc = scenarios.cut_out(controller=_SpyCTG(), revealed_gap_m=90.0, n_vehicles=3, revealed_connected=True)
    cacc_mpc.simulate(sc)
    assert _log(2, 9.99)[2:4] == (None, 0) and _log(2, 10.1)[2] == 0  # two ahead before, the car ahead after


def test_a_car_without_v2v_cuts_the_message_chain():
    SEEN.clear()
    spy = _SpyCTG()
    sc = scenarios.mixed_platoon(controllers=(spy, CTGConfig(), spy), connected=(True, False, True))
    r = cacc_mpc.simulate(sc)
    assert np.isnan(r.msg_age_s[3]).all()  # vehicle 3 follows the unconnected vehicle 2
    assert np.isfinite(r.msg_age_s[1, 100:]).all()  # vehicle 1 hears the leader
    assert _log(3, 5.0)[1:4] == (2, None, 1)  # target 2, nothing from it, vehicle 1's message two ahead
    assert not r.collisions


def test_mixed_platoon_places_the_human_driver_at_its_equilibrium_and_without_v2v():
    sc = scenarios.mixed_platoon()  # cacc, idm (a human driver), cacc, cacc
    assert [f.controller.name for f in sc.followers] == ["cacc", "idm", "cacc", "cacc"]
    assert [f.connected for f in sc.followers] == [True, False, True, True]
    # the IDM's homogeneous-flow gap at 25 m/s with v0 = 100 km/h (0.9 v0), T = 1.6 s, s0 = 2 m:
    # (2 + 1.6 * 25) / sqrt(1 - 0.9**4) = 42 / 0.58643 = 71.62 m (Treiber & Kesting 2013, eq. 11.9)
    assert sc.followers[1].initial_gap_m == pytest.approx(42.0 / np.sqrt(1.0 - 0.9**4), rel=1e-9)
    assert sc.followers[1].initial_gap_m == pytest.approx(71.62, abs=0.01)


def test_mixed_platoon_per_car_lags_and_controllers():
    sc = scenarios.mixed_platoon(controllers=("ctg", "acc", "ploeg"), lags_s=(0.3, 0.5, 0.8))
    assert [f.plant.lag_s for f in sc.followers] == [0.3, 0.5, 0.8]
    assert [f.controller.name for f in sc.followers] == ["ctg", "acc", "ploeg"]
    r = cacc_mpc.simulate(sc)
    assert not r.collisions and r.controller_names == ("imposed", "ctg", "acc", "ploeg")


# --- topologies --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("topology", "expected"),
    [("two_predecessors", (1, 0, None)), ("predecessor", (1, None, None)), ("predecessor_leader", (1, None, 0))],
)
def test_topologies_fill_the_inboxes_they_name(topology, expected):
    SEEN.clear()
    sc = scenarios.paper_oscillation(
        period_s=20.0, controller=_SpyCTG(), n_vehicles=4, duration_s=2.0, channel=ChannelConfig(topology=topology)
    )
    cacc_mpc.simulate(sc)
    assert _log(2, 1.0)[2:] == expected
    if topology == "predecessor_leader":
        assert _log(3, 1.0)[2:] == (2, None, 0) and _log(1, 1.0)[2:] == (0, None, 0)


def test_topology_and_link_errors():
    with pytest.raises(ConfigError, match=r"ChannelConfig.topology must be one of .* got 'ring'"):
        ChannelConfig(topology="ring")
    with pytest.raises(ConfigError, match="link 1 → 3, which this scenario does not have"):
        scenarios.paper_oscillation(
            controller="ctg", n_vehicles=4, channel=ChannelConfig(topology="predecessor"),
            link_channels=(LinkChannel(1, 3, ChannelConfig()),),
        )  # fmt: skip
    # under predecessor-leader following 0 → 3 is a link
    scenarios.paper_oscillation(
        controller="ctg", n_vehicles=4, channel=ChannelConfig(topology="predecessor_leader"),
        link_channels=(LinkChannel(0, 3, ChannelConfig()),),
    )  # fmt: skip


# --- bad input -------------------------------------------------------------------------------


def _one(**lane) -> Scenario:
    return Scenario("x", LeaderSpec(ConstantSpeed(V)), (VehicleSpec(CTGConfig(), 30.0, V, V, **lane),), 20.0)


def test_lane_events_outside_the_run_or_backwards_are_named():
    with pytest.raises(ConfigError, match=r"followers\[0\].in_lane_from_s=25.0 is after the run ends"):
        _one(in_lane_from_s=25.0)
    with pytest.raises(ConfigError, match=r"followers\[0\].in_lane_until_s=30.0 is after the run ends"):
        _one(in_lane_until_s=30.0)
    with pytest.raises(ConfigError, match=r"in_lane_until_s=5.0 must be later than VehicleSpec.in_lane_from_s=5.0"):
        _one(in_lane_from_s=5.0, in_lane_until_s=5.0)
    with pytest.raises(ConfigError, match=r"VehicleSpec.in_lane_from_s must be >= 0, got -1.0"):
        _one(in_lane_from_s=-1.0)
    with pytest.raises(ConfigError, match=r"LeaderSpec.in_lane_until_s=0.0 must be later"):
        LeaderSpec(ConstantSpeed(V), in_lane_until_s=0.0)
    # two vehicles at the same position: a follower's gap to the row ahead must be > 0
    with pytest.raises(ConfigError, match=r"VehicleSpec.initial_gap_m must be in \(0.0"):
        VehicleSpec(CTGConfig(), 0.0, V, V)
    assert _one(in_lane_until_s=20.0).in_lane_until_s == (np.inf, 20.0)
    with pytest.raises(ConfigError, match=r"in_lane_from_s=1.001 to in_lane_until_s=1.005 holds no plant step"):
        _one(in_lane_from_s=1.001, in_lane_until_s=1.005)
    # a car in another lane at t = 0 may be beside the one before it; two cars in the lane may not overlap
    beside = VehicleSpec(CTGConfig(), -4.1, V, V, in_lane_from_s=5.0)
    Scenario("x", LeaderSpec(ConstantSpeed(V)), (VehicleSpec(CTGConfig(), 30.0, V, V), beside), 20.0)
    overlap = VehicleSpec(CTGConfig(), -10.0, V, V, in_lane_from_s=5.0)
    third = VehicleSpec(CTGConfig(), 1.0, V, V)  # 1 m behind the car in the other lane: 3.3 m into vehicle 1
    with pytest.raises(ConfigError, match=r"vehicles 3 and 1 overlap in the lane at t = 0 \(bumper gap -3.3 m\)"):
        Scenario("x", LeaderSpec(ConstantSpeed(V)), (VehicleSpec(CTGConfig(), 30.0, V, V), overlap, third), 20.0)


def test_traffic_factories_name_impossible_requests():
    with pytest.raises(ConfigError, match=r"merge_gap_m=30.0 leaves no room behind the merging car"):
        scenarios.merge(controller="ctg", merge_gap_m=30.0)
    with pytest.raises(ConfigError, match="shorter than a car"):
        scenarios.merge(controller="ctg", time_gap_s=0.05, speed_mps=10.0)  # 2 + 0.5 = 2.5 m < 4.1 m
    with pytest.raises(ConfigError, match=r"merge_speed_mps=26.0 above the platoon's 25 m/s with a merger on cruise"):
        scenarios.merge(controller="ctg", merge_speed_mps=26.0)
    with pytest.raises(ConfigError, match=r"merge_ahead_of must be a member with a member behind it, 1 … 3 of 5"):
        scenarios.merge(controller="ctg", n_vehicles=5, merge_ahead_of=4)
    with pytest.raises(ConfigError, match=r"revealed_gap_m=30.0 must exceed the gap"):
        scenarios.cut_out(controller="ctg", revealed_gap_m=30.0)
    with pytest.raises(ConfigError, match="leaving_vehicle must be a follower with a car behind it"):
        scenarios.leave_middle(controller="ctg", n_vehicles=3, leaving_vehicle=2)
    with pytest.raises(ConfigError, match=r"connected must give one value per follower \(3\)"):
        scenarios.mixed_platoon(controllers=("ctg",) * 3, connected=(True,))


def test_every_traffic_factory_is_named_and_pickles():
    import pickle

    for name, extra in (
        ("cut_out", {}), ("merge", {}), ("join_tail", {}), ("leave_middle", {}),
        ("mixed_platoon", {}),
    ):  # fmt: skip
        sc = scenarios.make_scenario(name, controller="ctg", **extra)
        assert pickle.loads(pickle.dumps(sc)) == sc


def test_cruise_control_holds_its_set_speed_and_ignores_the_car_ahead():
    cruise = CruiseConfig()
    assert cruise.follows_target is False and not isinstance(cruise, type(None))
    controller = cruise.build(None)  # needs nothing of the vehicle
    from cacc_mpc.controllers import Observation

    obs = Observation(speed_mps=20.0, set_speed_mps=25.0, range_m=1.0, range_rate_mps=-10.0)
    assert controller.step(obs).accel_mps2 == pytest.approx(min(0.3 * 5.0, 2.0))  # k (v_set - v), k = 0.3 1/s
    obs.speed_mps = 35.0
    assert controller.step(obs).accel_mps2 == -2.0  # clipped at its braking limit
    assert isinstance(cruise, ControllerConfig)


def test_string_gain_takes_the_recorded_predecessor_and_no_ratio_across_a_change():
    r = cacc_mpc.simulate(scenarios.cut_out(controller="ctg", revealed_speed_mps=10.0, n_vehicles=4))
    assert r.metadata["lane_segments"] == [[0, 1000, [NONE, 0, 1, 2]], [1000, r.time_s.size, [NONE, NONE, 0, 2]]]
    assert r.lane_predecessors((0.0, 9.0)) == [NONE, 0, 1, 2]
    assert r.lane_predecessors((5.0, 20.0)) == [NONE, NONE, NONE, 2]  # vehicle 2's target changed at 10 s
    assert r.lane_predecessors((12.0, 40.0)) == [NONE, NONE, 0, 2]
    whole, after = metrics.string_gain(r), metrics.string_gain(r, window_s=(12.0, 40.0))
    assert np.isnan(whole[:2]).all() and np.isfinite(whole[2])
    # after the cut-out vehicle 2 follows the leader (a constant 10 m/s: zero acceleration norm)
    assert np.isnan(after[0]) and after[1] == np.inf and np.isfinite(after[2])
    # a platoon nobody enters or leaves records no segments and keeps i - 1
    plain = cacc_mpc.simulate(scenarios.paper_oscillation(controller="ctg", n_vehicles=3, duration_s=5.0))
    assert "lane_segments" not in plain.metadata and plain.lane_predecessors() == [NONE, 0, 1]


def test_the_traffic_report_measures_the_events_by_hand():
    from cacc_mpc.reports import traffic

    cases = {c.name: c for c in traffic.CASES}
    cut = traffic.measure(cases["cut_out"], cacc_mpc.simulate(cases["cut_out"].build("ctg")))
    # the CTG follows the car that leaves at d0 + h v = 29.5 m (1.18 s at 25 m/s) and is 80 m from
    # the stopped car at the cut-out; it commands its -5 m/s² floor, which the 0.5 s lag approaches
    assert cut["gap_before_m"] == pytest.approx(CTG_GAP, abs=1e-9) and cut["gap_at_event_m"] == pytest.approx(80.0)
    assert cut["time_gap_before_s"] == pytest.approx(CTG_GAP / V) and 4.99 < cut["peak_decel_mps2"] <= 5.0
    assert not cut["collided"] and cut["min_gap"][0] in (2, 3)
    merge = traffic.measure(cases["merge"], cacc_mpc.simulate(cases["merge"].build("ctg")))
    assert merge["gap_at_event_m"] == pytest.approx((CTG_GAP - L) / 2.0)  # the merger in the middle: 12.7 m
    assert traffic.braking_floor_mps2("mpc") == -9.81 and traffic.braking_floor_mps2("acc") == -5.0


# the recorded signals of four runs of closed-form laws, hashed by the release before the lane
# model (0.2.0, where the car ahead was hard-wired as row i - 1): the lane must leave them
# bit-identical. A change of physics that moves them on purpose updates these with its reason.
BEFORE_THE_LANE = {
    "paper_braking_cacc_wet": "2be8ce58d3609d342a6d6b2e7789ef9699d39e33e64ba1e527b96d96122769f8",
    "cut_in_acc": "a5ef3e17adbd2f68a5e1403356d8fd99dd43ff484920d800b0105ebba6e80e7b",
    "oscillation_ploeg_bursts": "c02a50d9f1d8d209945b1f4fc031c03644a533f50453f50a945530ecd466700e",
    "braking_noisy_faults_ctg": "d9624e59c76c1f16960c7f21ae3537a354c4e06bfa9740827ebf29513415383e",
}


def _reference_run(name: str):
    from cacc_mpc.faults import RadarDropout, V2VOutage
    from cacc_mpc.sensors import RadarConfig

    if name == "paper_braking_cacc_wet":
        return scenarios.paper_braking(mu=0.5, controller="cacc", time_gap_s=0.6)
    if name == "cut_in_acc":  # the leader enters the lane at 10 s: a lane event
        return scenarios.cut_in(controller="acc", duration_s=30.0)
    if name == "oscillation_ploeg_bursts":
        bursts = ChannelConfig(loss_model="gilbert_elliott", loss_probability=0.1)
        return scenarios.paper_oscillation(
            period_s=20.0, controller="ploeg", time_gap_s=0.6, n_vehicles=4, duration_s=60.0, channel=bursts
        )
    noisy = RadarConfig(range_noise_std_m=0.1, range_rate_noise_std_mps=0.1, dropout_probability=0.05)
    faults = (V2VOutage(sender=1, start_s=148.0, end_s=160.0), RadarDropout(vehicle=2, start_s=150, end_s=150.5))
    return scenarios.paper_braking(mu=0.5, controller="ctg", duration_s=170.0, radar=noisy, faults=faults)


@pytest.mark.parametrize("name", sorted(BEFORE_THE_LANE))
def test_reference_runs_are_bit_identical_to_the_release_before_the_lane(name):
    import hashlib

    r = cacc_mpc.simulate(_reference_run(name))
    digest = hashlib.sha256()
    for signal in ("position_m", "speed_mps", "accel_mps2", "accel_cmd_mps2", "gap_m", "range_rate_mps", "msg_age_s"):
        digest.update(np.ascontiguousarray(getattr(r, signal)).tobytes())
    digest.update(np.ascontiguousarray(r.mode).tobytes())
    assert digest.hexdigest() == BEFORE_THE_LANE[name]


def test_a_run_with_a_lane_collision_saves_and_loads(tmp_path):
    # the IDM (0.75 s reaction) hits the stopped car the cut-out reveals: vehicle 2 into vehicle 0
    r = cacc_mpc.simulate(scenarios.cut_out(controller="idm"))
    assert [(c.follower, c.leader_index) for c in r.collisions] == [(2, 0)]
    path = tmp_path / "r.npz"
    r.save(path)
    back = cacc_mpc.result.Result.load(path)
    assert back.collisions == r.collisions and back.metadata["lane_segments"] == r.metadata["lane_segments"]


def test_v2v_outages_name_links_of_the_scenarios_topology():
    from cacc_mpc.faults import V2VOutage

    def osc(topology, outage):
        return scenarios.paper_oscillation(
            controller="ctg", n_vehicles=4, channel=ChannelConfig(topology=topology), faults=(outage,)
        )

    osc("predecessor_leader", V2VOutage(sender=0, start_s=1.0, end_s=2.0, receiver=3))  # 0 -> 3 is a link there
    with pytest.raises(ConfigError, match=r"Scenario.faults\[0\]: 0 → 2 is not a link of this scenario"):
        osc("predecessor", V2VOutage(sender=0, start_s=1.0, end_s=2.0, receiver=2))
    with pytest.raises(ConfigError, match=r"sender=3: nobody listens to it"):
        osc("two_predecessors", V2VOutage(sender=3, start_s=1.0, end_s=2.0))


def test_a_result_prints_as_one_line():
    r = cacc_mpc.simulate(scenarios.cut_out(controller="idm"))
    text = repr(r)
    assert "\n" not in text and len(text) < 300
    assert text.startswith("Result('cut_out': 4 vehicles × ") and "(40 s at 10 ms)" in text
    assert "controllers imposed, cruise, idm, idm; collisions: 2 into 0 at" in text


def test_the_mpc_cut_out_and_merge_are_laid_out_from_the_gaps_the_cars_really_keep():
    # found by review: the MPC's gap depends on whether its predecessor declares a lag; the
    # factories laid the geometry out from the credited gap (17.0 m at 25 m/s) and then moved
    # car 1, which follows a car without V2V or a lag-free leader, to its uncredited 27.5 m: the
    # revealed car was met at 89 m instead of 80, and the merger was not in mid-gap
    from cacc_mpc.controllers import MPCConfig

    config = MPCConfig()
    credited, honest = config.equilibrium_gap_m(V), config.equilibrium_gap_m(V, predecessor_declares_lag=False)
    assert honest - credited > 10.0
    sc = scenarios.cut_out("mpc", revealed_gap_m=80.0)
    assert [f.initial_gap_m for f in sc.followers[1:]] == [honest, credited]
    r = cacc_mpc.simulate(sc)
    assert r.gap_m[2, 1001] == pytest.approx(80.0, abs=1.0)  # the MPC drifts < 1 m from its placement in 10 s
    lag_free = scenarios.merge("mpc", n_vehicles=5, merge_ahead_of=2, leader_lag_s=None)
    assert [f.initial_gap_m for f in lag_free.followers[:3]] == [honest, credited, credited]
    sc = scenarios.merge("mpc", n_vehicles=5, merge_ahead_of=2)  # the leader a car declaring its lag
    assert [f.initial_gap_m for f in sc.followers[:3]] == [credited, credited, credited]
    r = cacc_mpc.simulate(sc)
    mid = (credited - VEHICLE_LENGTH_M) / 2.0
    assert r.gap_m[4, 1000] == pytest.approx(mid, abs=0.5) and r.gap_m[2, 1000] == pytest.approx(mid, abs=0.5)
