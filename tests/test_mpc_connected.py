"""The MPC's connected safety: declared braking limits and lags, the credit the braking rows
give them, its trust against the radar, and the gap that follows h."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cacc_mpc import scenarios
from cacc_mpc.channel import V2VMessage
from cacc_mpc.controllers.mpc.config import (
    MPCConfig,
    connected_rows_gap_m,
    connected_time_gap_s,
    model_lag_max_of,
    planning_time_gap_s,
)
from cacc_mpc.controllers.mpc.connected import (
    credit_rate_mps2,
    lag_credit_m,
    lag_credit_rows_m,
    lag_credit_scalar_m,
    message_disagrees,
    worst_case_min_gap_m,
)
from cacc_mpc.errors import ConfigError
from cacc_mpc.leader import ConstantSpeed, PiecewiseSpeed, SpeedChange, lagged_profile, leader_trajectory
from cacc_mpc.plants import DetailedPlantConfig
from cacc_mpc.scenario import LeaderSpec, declarations
from cacc_mpc.simulation import simulate

G = 9.81
V80 = 80 / 3.6
T_D = 0.22  # the rows' dead time at the defaults: 0.1 + ½·0.2·(1 + 2/9.81) = 0.2204 s


# --- the worst cases, by hand -------------------------------------------------------------------


@pytest.mark.parametrize("gap_m", [15.33, 10.0, 6.9, 6.0])
def test_equal_lags_lose_exactly_the_dead_time(gap_m):
    # Equal lags and limits: the ego's worst case is the predecessor's delayed by t_d, so the
    # final (and smallest) gap is R − v·t_d (80 km/h, t_d = 0.22 s: 4.89 m lost)
    got = worst_case_min_gap_m(
        gap_m, V80, 0.0, V80, 0.0, dead_time_s=T_D, lag_s=0.5, decel_mps2=7.85, pred_lag_s=0.5, pred_decel_mps2=7.85
    )
    assert got == pytest.approx(gap_m - V80 * T_D, abs=0.01)


def test_no_credit_is_the_lag_free_step():
    # τ_p = 0 from 15.33 m (d_min + 0.6 s·v): the ego also loses its own lag's delay,
    # v·τ − b τ²·(1 − ...) ≈ 11.1 − 1.0 m more: 0.32 m left, below d_min (a 1 ms integration)
    got = worst_case_min_gap_m(
        15.33, V80, 0.0, V80, 0.0, dead_time_s=T_D, lag_s=0.5, decel_mps2=7.85, pred_lag_s=0.0, pred_decel_mps2=7.85
    )
    assert got == pytest.approx(0.32, abs=0.02)
    slower = worst_case_min_gap_m(
        15.33, V80, 0.0, V80, 0.0, dead_time_s=T_D, lag_s=1.0, decel_mps2=7.85, pred_lag_s=0.5, pred_decel_mps2=7.85
    )
    assert slower == pytest.approx(2.1, abs=0.02)


def test_an_ego_braking_harder_meets_the_predecessor_before_the_stops():
    # Closing at 3 m/s and already braking at −6 m/s² behind a cruising predecessor that may
    # brake at 6 m/s² only: the speeds meet early and the gap's minimum is there, not at the
    # stopping points (whose gap is larger)
    v, vp = 25.0, 22.0
    kw = dict(dead_time_s=0.1, lag_s=0.5, decel_mps2=9.81, pred_lag_s=0.5, pred_decel_mps2=6.0)
    smallest = worst_case_min_gap_m(10.0, v, -6.0, vp, 0.0, **kw)
    stop_e = v * v / (2 * 9.81)  # a lower bound of the ego's stop; the predecessor's ≥ vp²/(2·6)
    assert 10.0 + vp * vp / 12.0 - stop_e > 10.0  # the stopping points say: the gap grows
    # but the gap first shrinks: while a_p ≤ 0 the closing speed falls at most at |a_e| = 6 m/s²,
    # so the speeds meet only after the gap has lost at least 3²/(2·6) = 0.75 m (0.93 m exactly)
    assert smallest < 10.0 - 0.75


@pytest.mark.parametrize("speed", [5.0, 15.0, 25.0, 36.0])
@pytest.mark.parametrize("accel", [0.0, -3.0, 1.5])
@pytest.mark.parametrize("lag", [0.3, 0.5, 1.0])
def test_lag_credit_is_a_lower_bound_of_the_fastest_stop(speed, accel, lag):
    b = 8.0
    c = credit_rate_mps2(accel, 0.0, lag, b)
    assert c == pytest.approx(accel + b)
    credit = float(lag_credit_m(speed, c, lag, b))
    # D_p ≥ v²/(2b) + C, D_p the predecessor's fastest stop from (v, a) through its lag
    # (the Euler integration below understates D_p by millimetres)
    assert speed * speed / (2 * b) + credit <= _stopping_distance(speed, accel, lag, b) + 0.01


def _stopping_distance(v, a, tau, b, dt=1e-4):
    x = 0.0
    while v > 0.0:
        a += (-b - a) * (1 - math.exp(-dt / tau))
        v_next = max(v + a * dt, 0.0)
        x += 0.5 * (v + v_next) * dt
        v = v_next
    return x


def test_lag_credit_at_full_rate_is_the_lags_delay():
    # c = b_p (a cruising predecessor, a fresh message): C = v τ − ½ b τ² = 25·0.5 − ½·9.81·0.25
    assert lag_credit_m(25.0, 9.81, 0.5, 9.81) == pytest.approx(12.5 - 1.22625)
    assert lag_credit_m(0.5, 9.81, 0.5, 9.81) == 0.0  # never below the lag-free stop


def test_fast_lag_credits_are_bit_identical_to_lag_credit_m():
    # the controller's float and in-place forms compute the same operations in the same order
    rng = np.random.default_rng(3)
    speeds = rng.uniform(-5.0, 40.0, 2000)
    rates = rng.uniform(0.0, 10.0, 2000) * (rng.random(2000) < 0.9)
    for lag, brake in ((0.5, 9.81), (0.23, 3.7), (1.1, 5.0)):
        expected = lag_credit_m(speeds, rates, lag, brake)
        kept = rates.copy()
        assert np.array_equal(lag_credit_rows_m(np.maximum(speeds, 0.0), rates, lag, brake), expected)
        assert np.array_equal(rates, kept)  # the rates are left as they were
        scalar = [lag_credit_scalar_m(float(v), float(c), lag, brake) for v, c in zip(speeds, rates, strict=True)]
        floats = [float(lag_credit_m(float(v), float(c), lag, brake)) for v, c in zip(speeds, rates, strict=True)]
        assert scalar == floats
    assert math.isnan(lag_credit_scalar_m(math.nan, 1.0, 0.5, 9.81))


def test_credit_shrinks_continuously_with_the_messages_age():
    # a(t) + b ≥ (a_msg + b) e^{−δ/τ}: 9.81·e^{−0.1/0.5} = 8.032 m/s² after 0.1 s
    assert credit_rate_mps2(0.0, 0.1, 0.5, 9.81) == pytest.approx(9.81 * math.exp(-0.2))
    ages = np.linspace(0.0, 2.0, 41)
    rates = [credit_rate_mps2(0.0, a, 0.5, 9.81) for a in ages]
    assert np.all(np.diff(rates) < 0.0)
    assert rates[-1] == pytest.approx(9.81 * math.exp(-4.0))
    assert credit_rate_mps2(-9.81, 0.0, 0.5, 9.81) == 0.0  # already at the limit: nothing left
    assert credit_rate_mps2(0.0, 0.0, 0.0, 9.81) == 0.0  # no declared lag: no credit


def test_connected_rows_hold_d_min_in_the_worst_case():
    # Steady following at the gap the connected rows need (their margin 0.5 m taken off),
    # behind a predecessor declaring the ego's lag whose message is δ_a = 0.1 s old: the
    # predecessor may have begun its fastest stop when it sent, so from the send time its
    # worst case runs against the ego's dead time t_d + δ_a, through the ego's largest lag
    config = MPCConfig()
    for v in (10.0, 25.0, 36.0):
        gap = connected_rows_gap_m(config, v, 0.5) - 0.5
        smallest = worst_case_min_gap_m(
            gap, v, 0.0, v, 0.0, dead_time_s=0.2204 + 0.1, lag_s=0.6, decel_mps2=G, pred_lag_s=0.5, pred_decel_mps2=G
        )
        assert smallest >= config.standstill_gap_m - 1e-3


def test_connected_time_gap_at_the_defaults():
    config = MPCConfig()
    # t_d + δ_a + (τ_e − τ̂) + 0.1 s = 0.2204 + 0.1 + 0.1 + 0.1 = 0.52 s < h = 0.6 s
    assert connected_time_gap_s(config.replace(time_gap_s=0.3), 0.5) == pytest.approx(0.5204, abs=1e-3)
    assert connected_time_gap_s(config, 0.5) == 0.6
    # the radar-only planning gap takes the lag interval's upper end: 0.6 + 0.2204 + 0.1
    assert planning_time_gap_s(config, 0.5) == pytest.approx(0.9204, abs=1e-3)
    assert connected_time_gap_s(config.replace(v2v_credit=False), 0.5) == planning_time_gap_s(config, 0.5)


def test_lag_interval_default_and_checks():
    assert model_lag_max_of(MPCConfig(), 0.5) == pytest.approx(0.6)
    assert model_lag_max_of(MPCConfig(model_lag_max_s=1.0), 0.5) == 1.0
    with pytest.raises(ConfigError, match=r"model_lag_max_s=0\.3"):
        model_lag_max_of(MPCConfig(model_lag_max_s=0.3), 0.5)


# --- trust --------------------------------------------------------------------------------------


def _msg(speed=25.0, accel=0.0, limit=-9.81, lag=0.5, sent=10.0):
    return V2VMessage(1, sent, 100.0, speed, accel, accel, 4.1, None, limit, lag)


_TRUST = dict(pred_brake_mps2=9.81, lag_s=0.5, accel_max_mps2=2.0, speed_tolerance_mps=0.6, accel_tolerance_mps2=3.0)


def test_a_message_the_radar_confirms_keeps_its_credit():
    # 50 ms old, speed carried to now within (b + a_max)·(δ − τ(1 − e^{−δ/τ})) = 11.81·0.00246
    assert message_disagrees(_msg(), 10.05, 25.3, -0.5, **_TRUST) == ""


def test_the_radar_withdraws_the_credit():
    assert message_disagrees(_msg(), 10.05, 24.0, 0.0, **_TRUST) == "speed"  # 1 m/s off
    # the radar sees −5 m/s²; since the message the lag allows −9.81 + 9.81 e^{−0.1} = −0.93
    assert message_disagrees(_msg(), 10.05, 25.0, -5.0, **_TRUST) == "braking"
    assert message_disagrees(_msg(), 10.05, 25.0, -3.5, **_TRUST) == ""  # within 3 m/s² of it
    assert message_disagrees(_msg(accel=-6.0, limit=-5.0), 10.0, 25.0, math.nan, **_TRUST) == "limit"


# --- declarations and the lagged leader ----------------------------------------------------------


def test_every_vehicle_declares_what_it_may_do():
    sc = scenarios.braking_to_standstill("mpc", 0.6, n_vehicles=3, leader_lag_s=None)
    lead, first, _ = declarations(sc)
    assert math.isnan(lead[0]) and math.isnan(lead[1])  # a lag-free leader: nothing
    # by default the leader is a car on the followers' plant: it declares the plant's lag
    assert declarations(scenarios.braking_to_standstill("mpc", 0.6, n_vehicles=3))[0][1] == 0.5
    assert declarations(scenarios.cut_in("mpc", plant="detailed"))[0][1] == DetailedPlantConfig().lag_s
    assert math.isnan(declarations(scenarios.paper_oscillation(40.0, "mpc"))[0][1])  # the paper's imposed motion
    assert first == (-9.81, 0.5, True)  # the MPC's emergency floor, within the plant's −10
    acc = declarations(scenarios.braking_to_standstill("acc", 1.0, n_vehicles=2))[1]
    assert acc == (-5.0, 0.5, False)  # the paper's ACC: its −5 m/s² floor
    lagged = dataclasses.replace(sc, leader=dataclasses.replace(sc.leader, lag_s=0.5))
    assert declarations(lagged)[0][1] == 0.5


def test_the_lagged_leader_builds_its_deceleration_up_through_its_lag():
    t = np.arange(0.0, 10.0, 0.01)
    ref_v = np.where(t < 1.0, 25.0, np.maximum(25.0 - 5.0 * (t - 1.0), 0.0))
    ref_a = np.where((t >= 1.0) & (ref_v > 0.0), -5.0, 0.0)
    v, a = lagged_profile(ref_v, ref_a, t, 0.5)
    k = round(1.5 / 0.01)  # 0.5 s into the braking: −5·(1 − e^{−1}) = −3.16 m/s²
    assert a[k] == pytest.approx(-5.0 * (1 - math.exp(-1.0)), abs=0.01)
    # it stops later than the profile and creeps to a standstill (∫a_lag = ∫a_ref): ≥ 0 always
    assert v.min() >= 0.0 and v[-1] < 0.01 and abs(a[-1]) < 0.01
    x, _, _ = leader_trajectory(ConstantSpeed(20.0), 0.0, t, 0.5)
    assert x[-1] == pytest.approx(20.0 * t[-1])
    with pytest.raises(ConfigError, match="lag_s"):
        LeaderSpec(ConstantSpeed(20.0), lag_s=0.0)


def test_the_lagged_leader_ends_at_the_profiles_speed():
    # the wet patch's ramp, 25 → 11.11 m/s at 0.9·0.3·9.81 = 2.649 m/s², lasts 5.2437 s and
    # ends inside a 10 ms step. Integrated exactly over each step, the lag keeps
    # v_k − v_0 = (v_ref,k − v_ref,0) + τ (a_0 − a_k) at every k (summing
    # v_{k+1} − v_k = a_ref,k Δt + τ (a_k − a_{k+1})), so the car ends at the profile's speed
    # (an earlier version held the sampled a_ref over the whole last step and ended 0.017 m/s low)
    t = np.arange(0.0, 20.0, 0.01)
    v_ref, a_ref = PiecewiseSpeed(25.0, (SpeedChange(1.0, 100.0 / 9.0, 0.9 * 0.3 * 9.81),)).speed_accel(t)
    v, a = lagged_profile(v_ref, a_ref, t, 0.5)
    np.testing.assert_allclose(v - v[0], (v_ref - v_ref[0]) + 0.5 * (a[0] - a), atol=1e-9)
    assert v[-1] == pytest.approx(100.0 / 9.0, abs=1e-9) and abs(a[-1]) < 1e-9


# --- the gap follows h --------------------------------------------------------------------------


def _steady(lag_s, h=0.6, speed_kmh=90.0, n=4):
    sc = scenarios.braking_to_standstill("mpc", h, n_vehicles=n, initial_speed_kmh=speed_kmh, leader_lag_s=lag_s)
    leader = dataclasses.replace(sc.leader, profile=ConstantSpeed(speed_kmh / 3.6), lag_s=lag_s)
    return simulate(dataclasses.replace(sc, leader=leader, duration_s=30.0))


def _effective_gaps(result):
    mask = result.time_s >= 20.0
    return np.mean((result.gap_m[1:, mask] - 2.0) / result.speed_mps[1:, mask], axis=1)


def test_the_gap_follows_h_behind_a_leader_declaring_its_lag():
    # default 5G channel, h = 0.6 s: every follower holds 0.6 s (the second iteration: 0.86–0.96)
    gaps = _effective_gaps(_steady(0.5))
    assert np.all(gaps <= 0.65) and np.all(gaps >= 0.59)


def test_a_lag_free_leader_gives_car_1_no_credit():
    gaps = _effective_gaps(_steady(None))
    # car 1: the radar-only planning gap h_q = 0.92 s plus its offset over 25 m/s
    assert gaps[0] > 0.9
    assert np.all(gaps[1:] <= 0.65)  # behind an MPC on a lag plant: credited


# --- braking that ends when the danger ends ------------------------------------------------------


def _pulse(decel_mps2):
    """The leader (declaring its 0.5 s lag) brakes at ``decel_mps2`` for 1 s from 90 km/h and
    drives on; car 1's lowest speed and how long after the pulse it stays > 0.5 m/s off."""
    v0 = 25.0
    sc = scenarios.braking_to_standstill("mpc", 0.6, n_vehicles=2, initial_speed_kmh=90.0)
    profile = PiecewiseSpeed(v0, (SpeedChange(60.0, v0 - decel_mps2, decel_mps2),))
    r = simulate(
        dataclasses.replace(sc, leader=dataclasses.replace(sc.leader, profile=profile, lag_s=0.5), duration_s=75.0)
    )
    assert not r.collided
    lead, car = r.speed_mps[0], r.speed_mps[1]
    during = r.time_s >= 60.0
    off = np.flatnonzero((r.time_s >= 61.0) & (np.abs(car - lead) > 0.5))
    return float(lead[during].min() - car[during].min()), float(r.time_s[off[-1]] - 61.0) if len(off) else 0.0


@pytest.mark.parametrize(("decel", "within"), [(7.0, 1.5), (5.0, 1.0)])
def test_a_brief_braking_ahead_is_followed_and_released(decel, within):
    # the second iteration held the predecessor's braking until it stopped and released at
    # +2.5 m/s³: car 1 fell to 5.9 m/s behind the leader's 18 (−7 m/s²), 15.0 behind 20 (−5)
    # and needed 11 s to recover; measured now 0.34 and 0.04 m/s below the leader, back
    # within 0.5 m/s 0.8 s after the pulse
    shortfall, recovery_s = _pulse(decel)
    assert shortfall <= within
    assert recovery_s <= 5.0


def test_a_start_that_closes_in_assumes_no_credit():
    # found by the property test: a follower arriving at 23 m/s, 88 m behind a lag-free leader
    # that brakes at μ g = 2.45 m/s² from 16 m/s on μ = 0.25, over a 250 ms link. The leader
    # declares no lag, so no message earns a credit; a start taken for steady following
    # assumed ~11 m of credit and released it at 1 m/s, and car 1 hit the leader at 10.3 s.
    # Closing in at 7 m/s is no steady start: no assumed credit, and it stops behind d_min
    import cacc_mpc
    from cacc_mpc.channel import ChannelConfig
    from cacc_mpc.controllers import MPCConfig
    from cacc_mpc.leader import PiecewiseSpeed, SpeedChange
    from cacc_mpc.road import RoadFriction
    from cacc_mpc.scenario import LeaderSpec, Scenario, VehicleSpec

    config = MPCConfig(time_gap_s=1.0)
    leader = LeaderSpec(PiecewiseSpeed(16.0, (SpeedChange(0.0, 0.0, 0.25 * 9.80665),)), initial_position_m=300.0)
    channel = ChannelConfig(latency_mean_s=0.25, latency_std_s=0.05, latency_min_s=0.125, latency_max_s=0.375)
    followers = (VehicleSpec(config, 87.98, 23.0, 30.0), VehicleSpec(config, 1.0, 0.0, 30.0))
    sc = Scenario("closing start", leader, followers, duration_s=30.0, road=RoadFriction(mu=0.25), channel=channel)
    r = cacc_mpc.simulate(sc)
    assert not r.collided
    assert np.nanmin(r.gap_m[1]) > 2.0
    assert r.diagnostics["lag_credit_m"][1, 0] == 0.0


def test_the_predecessors_braking_spends_its_credit_at_once():
    # found by the property test: car 2 arrives at 24 m/s, 54 m behind car 1 (21 m/s), which
    # must brake at μ g = 2.45 m/s² (μ = 0.25) to stop behind a leader at 1 m/s. Car 1's first
    # message (a = 0, lag 0.5 s) credits car 2 with c τ v_p / b_p ≈ 2.45·0.5·21/2.45 ≈ 10 m;
    # as car 1 brakes its messages' credit falls to ≈ 0.2·0.5·18.3/2.45 ≈ 0.75 m by t = 2 s.
    # Released at 1 m/s the rows kept ~7 m of spent credit and car 2 hit car 1 at 11.3 s (the
    # same car without the credit stopped 3.8 m behind)
    import cacc_mpc
    from cacc_mpc.channel import ChannelConfig
    from cacc_mpc.controllers import MPCConfig
    from cacc_mpc.road import RoadFriction
    from cacc_mpc.scenario import Scenario, VehicleSpec

    config = MPCConfig(time_gap_s=0.5)
    leader = LeaderSpec(PiecewiseSpeed(1.0, (SpeedChange(0.0, 0.0, 0.25 * 9.81),)), initial_position_m=300.0)
    channel = ChannelConfig(latency_mean_s=0.0625, latency_std_s=0.0125, latency_min_s=0.03125, latency_max_s=0.09375)
    followers = (VehicleSpec(config, 113.573, 21.0, 30.0), VehicleSpec(config, 54.373, 24.0, 30.0))
    sc = Scenario("arriving behind a braking car", leader, followers, duration_s=30.0, road=RoadFriction(mu=0.25),
                  channel=channel)  # fmt: skip
    r = cacc_mpc.simulate(sc)
    assert not r.collided
    assert np.nanmin(r.gap_m[2]) > 2.0
    k = round(2.0 / sc.step_s)
    assert r.diagnostics["lag_credit_m"][2, k] < 1.0


def test_a_message_that_declares_no_lag_ends_the_assumed_start_credit():
    # found by the property test: car 1 starts at 16 m/s, 23.4 m behind a lag-free leader that
    # brakes at μ g = 2.45 m/s² (μ = 0.25) from t = 0, over a 250 ms link. Taken for connected
    # steady following the start assumed ≈ v τ = 8 m of credit, released at 1 m/s, and car 1 hit
    # the leader at 7.5 s. That gap is beyond the radar-only one less 1 m: no credit assumed
    import cacc_mpc
    from cacc_mpc.channel import ChannelConfig
    from cacc_mpc.controllers import MPCConfig
    from cacc_mpc.leader import ConstantSpeed
    from cacc_mpc.road import RoadFriction
    from cacc_mpc.scenario import Scenario, VehicleSpec

    config = MPCConfig(time_gap_s=0.5)
    braking = LeaderSpec(PiecewiseSpeed(16.0, (SpeedChange(0.0, 0.0, 0.25 * 9.81),)), initial_position_m=300.0)
    channel = ChannelConfig(latency_mean_s=0.25, latency_std_s=0.05, latency_min_s=0.125, latency_max_s=0.375)
    followers = (VehicleSpec(config, 23.4, 16.0, 30.0), VehicleSpec(config, 1.0, 0.0, 30.0))
    sc = Scenario("steady start behind a lag-free leader", braking, followers, duration_s=30.0,
                  road=RoadFriction(mu=0.25), channel=channel)  # fmt: skip
    r = cacc_mpc.simulate(sc)
    assert not r.collided and np.nanmin(r.gap_m[1]) > 2.0
    assert 23.4 > config.equilibrium_gap_m(16.0, predecessor_declares_lag=False) - 1.0
    assert r.diagnostics["lag_credit_m"][1, 0] == 0.0
    # placed at the connected gap behind a cruising lag-free leader, it assumes the credit, and
    # the leader's first message (latency ≤ 0.375 s plus a broadcast period) ends it at once
    gap = config.equilibrium_gap_m(16.0)
    cruising = LeaderSpec(ConstantSpeed(16.0), initial_position_m=300.0)
    close = Scenario("connected start behind a lag-free leader", cruising, (VehicleSpec(config, gap, 16.0, 16.0),),
                     duration_s=5.0, road=RoadFriction(mu=0.25), channel=channel)  # fmt: skip
    credit = cacc_mpc.simulate(close).diagnostics["lag_credit_m"][1]
    assert credit[0] > 5.0
    assert np.all(credit[np.flatnonzero(close.step_s * np.arange(credit.size) >= 0.5)[0] :] == 0.0)


def test_a_new_predecessor_gets_no_credit_its_messages_did_not_earn():
    # a car without V2V cuts in at 10 s, 15 m ahead of the ego at the same 35 m/s, and brakes
    # at 0.95 μ g from 10.5 s. Found by review: the ego's first target appeared at 10 s and its
    # "start" assumed ≈ 16 m of credit that no message would earn, and it hit the car; without
    # the credit it stops 0.88 m short of it. A target found after the first step assumes none
    import cacc_mpc
    from cacc_mpc.controllers import MPCConfig
    from cacc_mpc.road import RoadFriction
    from cacc_mpc.scenario import Scenario, VehicleSpec

    def cut_in(credit):
        braking = PiecewiseSpeed(35.0, (SpeedChange(10.5, 0.0, 0.95 * 0.8 * 9.80665),))
        lead = LeaderSpec(braking, initial_position_m=19.1, visible_from_s=10.0, connected=False)
        sc = Scenario("cut-in without V2V", lead, (VehicleSpec(MPCConfig(v2v_credit=credit), 15.0, 35.0, 35.0),),
                      duration_s=25.0, road=RoadFriction(mu=0.8))  # fmt: skip
        return cacc_mpc.simulate(sc)

    with_credit, without = cut_in(True), cut_in(False)
    assert not with_credit.collided
    k = round(10.0 / 0.01)
    assert np.nanmax(with_credit.diagnostics["lag_credit_m"][1, k:]) == 0.0
    assert np.nanmin(with_credit.gap_m[1, k:]) == pytest.approx(np.nanmin(without.gap_m[1, k:]), abs=1e-9)


def test_a_car_merging_in_ends_the_old_predecessors_credit():
    # car 1 follows a declaring leader at its connected gap; an unconnected car merges in
    # between at 10 s. The credit car 1's old predecessor earned is not the new one's: it is 0
    # from the first radar sample of the new target (it kept 13 m before, released at 1 m/s)
    import cacc_mpc
    from cacc_mpc.controllers import MPCConfig
    from cacc_mpc.leader import ConstantSpeed
    from cacc_mpc.road import RoadFriction
    from cacc_mpc.scenario import Scenario, VehicleSpec

    config = MPCConfig()
    v = 25.0
    gap = config.equilibrium_gap_m(v)
    lead = LeaderSpec(ConstantSpeed(v), lag_s=0.5)
    merger = VehicleSpec(config, 0.5 * (gap - 4.1), v, v, in_lane_from_s=10.0, connected=False)
    ego = VehicleSpec(config, 0.5 * (gap - 4.1), v, v)
    sc = Scenario("merge in", lead, (merger, ego), duration_s=14.0, road=RoadFriction(mu=0.8))
    r = cacc_mpc.simulate(sc)
    credit = r.diagnostics["lag_credit_m"][2]
    assert credit[round(9.9 / 0.01)] > 5.0
    assert np.nanmax(credit[round(10.2 / 0.01) :]) == 0.0


def _steady_behind_declaring_leader(**fields):
    """Two MPC cars at the connected gap behind a cruising leader declaring its 0.5 s lag."""
    from cacc_mpc.controllers import MPCConfig
    from cacc_mpc.road import RoadFriction
    from cacc_mpc.scenario import Scenario, VehicleSpec

    config, v = MPCConfig(), 25.0
    gap = config.equilibrium_gap_m(v)
    lead = LeaderSpec(ConstantSpeed(v), lag_s=0.5)
    cars = (VehicleSpec(config, gap, v, v), VehicleSpec(config, gap, v, v))
    return Scenario("steady, connected gap", lead, cars, duration_s=3.0, road=RoadFriction(mu=0.8), **fields)


@pytest.mark.parametrize("cut", ["channel", "link"])
def test_a_car_without_a_link_to_its_predecessor_assumes_no_start_credit(cut):
    # found by review: V2V switched off after the factory placed the cars (a sweep's
    # channel.enabled=False, a link_channels override) left them at the connected gap, where
    # each took its start for connected following and assumed ≈ v τ of credit that no message
    # could earn (released at 1 m/s). A car that no link reaches assumes none
    from cacc_mpc.channel import ChannelConfig, LinkChannel

    connected = simulate(_steady_behind_declaring_leader()).diagnostics["lag_credit_m"]
    assert connected[1, 0] > 5.0 and connected[2, 0] > 5.0  # with the links: the start credit (then earned)
    if cut == "channel":
        sc = _steady_behind_declaring_leader(channel=ChannelConfig(enabled=False))
        cut_off = [1, 2]
    else:
        sc = _steady_behind_declaring_leader(link_channels=(LinkChannel(1, 2, ChannelConfig(enabled=False)),))
        cut_off = [2]
    credit = simulate(sc).diagnostics["lag_credit_m"]
    for car in cut_off:
        assert credit[car, 0] == 0.0
        assert np.nanmax(credit[car]) == 0.0
    if cut == "link":
        assert credit[1, 0] > 5.0  # car 1 still hears the leader


# --- authority and grip ----------------------------------------------------------------------


@pytest.mark.parametrize("kmh", [90.0, 130.0])
@pytest.mark.parametrize("mu", [0.6, 0.8, 1.0])
def test_a_grip_estimate_0_2_low_does_not_cap_the_emergency_brake(kmh, mu):
    # μ̂ = μ − 0.2 for every follower, the leader stops at 0.95 μ g. The second iteration
    # bounded the predecessor's braking by μ̂ g and its own command by −μ̂ g although the tyres
    # give μ g: car 1 collided in 5 of these 6 (and in all 6 with n = 8 behind a declaring
    # leader but 90 km/h on μ = 1). Full braking now commands the authority −9.81 m/s², the
    # tyres limit it, and the predecessor is assumed to brake at least as hard as it is seen to
    from cacc_mpc.faults import WrongGripEstimate

    sc = scenarios.braking_to_standstill(
        "mpc", 0.6, 3, mu=mu, decel_fraction=0.95, initial_speed_kmh=kmh, faults=(WrongGripEstimate(mu - 0.2),)
    )
    r = simulate(sc)
    assert not r.collided
    assert np.nanmin(r.gap_m[1:]) > 2.0  # d_min kept
    assert np.nanmin(r.accel_cmd_mps2[1:]) == -9.81  # the authority commanded ...
    assert np.nanmin(r.accel_mps2[1:]) >= -mu * G - 1e-9  # ... and the tyres' μ g delivered
    assert np.nanmin(r.accel_mps2[1]) < -(mu - 0.2) * G - 0.5  # beyond what μ̂ g allowed


# --- a message that lies -------------------------------------------------------------------------


def test_a_lying_message_is_what_the_fault_says():
    from cacc_mpc.channel import Plan, lying_message
    from cacc_mpc.faults import LyingMessages

    msg = V2VMessage(0, 1.0, 100.0, 20.0, -4.0, -5.0, 4.1, Plan(1.0, 0.1, (-4.0, -5.0, 0.5)), -7.8, 0.5)
    hidden = lying_message(msg, LyingMessages(0, 0.0, braking_shown=0.0))
    assert (hidden.accel_mps2, hidden.accel_cmd_mps2, hidden.plan.accel_mps2) == (0.0, 0.0, (0.0, 0.0, 0.5))
    truth = (hidden.speed_mps, hidden.position_m, hidden.brake_limit_mps2, hidden.decel_lag_s)
    assert truth == (20.0, 100.0, -7.8, 0.5)
    half = lying_message(
        msg, LyingMessages(0, 0.0, braking_shown=0.5, declared_lag_s=1.5, declared_brake_limit_mps2=-3.0)
    )
    lies = (half.accel_mps2, half.plan.accel_mps2[1], half.decel_lag_s, half.brake_limit_mps2)
    assert lies == (-2.0, -2.5, 1.5, -3.0)
    with pytest.raises(ConfigError, match=r"braking_shown.*1\.5"):
        LyingMessages(0, 0.0, braking_shown=1.5)
    with pytest.raises(ConfigError, match=r"declared_brake_limit_mps2.*2\.0"):
        LyingMessages(0, 0.0, declared_brake_limit_mps2=2.0)


def _lying_leader_stop(mu, leader_lag_s=0.5, radar=None, **lie):
    from cacc_mpc.faults import LyingMessages

    sc = scenarios.braking_to_standstill("mpc", 0.6, 3, mu=mu, decel_fraction=0.95, initial_speed_kmh=90.0)
    sc = dataclasses.replace(sc, leader=dataclasses.replace(sc.leader, lag_s=leader_lag_s))
    faults = (LyingMessages(0, 0.0, **lie),) if lie else ()
    return simulate(dataclasses.replace(sc, faults=faults, **({"radar": radar} if radar else {})))


@pytest.mark.parametrize(
    ("leader_lag_s", "lie"),
    [
        (0.5, {"braking_shown": 0.0}),  # it hides its stop
        (0.5, {"declared_lag_s": 1.0}),  # it claims a slower build-up than its 0.5 s
        (0.5, {"declared_brake_limit_mps2": -3.0}),  # it then brakes at 3.7 m/s²
        (None, {"braking_shown": 0.0, "declared_lag_s": 0.5}),  # a lag-free stop, hidden, a lag claimed
    ],
    ids=["hidden", "lag", "limit", "lag_free_hidden"],
)
def test_the_radar_reveals_a_lying_leader_in_time(leader_lag_s, lie):
    # the leader stops at 0.95 μ g on μ = 0.4 (3.73 m/s², the followers' tyres give 3.92). A
    # message hiding the stop kept car 1's credit for 2 s (the radar test's 3 m/s² tolerance on
    # a three-sample slope) and still said "cruising" to the emergency test: car 1 hit the
    # leader at 66.4 s. The radar filter's bound â + 2σ now withdraws the credit and the
    # radar decides; its confident braking spends the credit at once
    r = _lying_leader_stop(0.4, leader_lag_s, **lie)
    assert not r.collided
    assert np.nanmin(r.gap_m[1:]) > 2.0
    if lie.get("braking_shown") == 0.0:
        k = round(60.0 / r.step_s)
        withdrawn = np.flatnonzero(r.diagnostics["credit_withdrawn"][1, k:] == 1.0)
        assert withdrawn.size and withdrawn[0] * r.step_s < 1.0


def test_an_ordinary_radar_does_not_withdraw_an_honest_credit():
    # σ_Ṙ = 0.2 m/s, σ_R = 0.1 m, the honest leader's stop: its message is never contradicted
    from cacc_mpc.sensors import RadarConfig

    r = _lying_leader_stop(0.8, radar=RadarConfig(range_rate_noise_std_mps=0.2, range_noise_std_m=0.1))
    assert not r.collided and np.nansum(r.diagnostics["credit_withdrawn"][1:]) == 0.0


def test_the_step_records_its_diagnostics_by_name():
    # the step's diagnostics are a named record whose fields are the config's signals, in order
    from cacc_mpc.controllers.base import ControllerContext
    from cacc_mpc.controllers.base import Observation as Obs
    from cacc_mpc.controllers.mpc.controller import MPCDiagnostics

    assert MPCDiagnostics._fields == MPCConfig.diagnostic_signals
    ctrl = MPCConfig().build(ControllerContext(1, 4.1, 0.5, 0.01))
    command = ctrl.step(Obs(time_s=0.0, speed_mps=20.0, range_m=30.0, range_rate_mps=0.0, target_id=0))
    assert isinstance(command.diagnostics, MPCDiagnostics)
    assert command.diagnostics.lag_credit_m == 0.0 and command.diagnostics.emergency == 0.0


@pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="false emergencies at the credited gap's thin margin: a message older than the connected gap's age "
    "allowance makes the stopping margin slightly negative, the command is cut at the emergency jerk "
    "(docs/mpc_connected.md, the random leader)",
)
def test_behind_a_random_leader_no_follower_amplifies_the_acceleration_peak():
    # every 15 s a speed in 80 ± 10 km/h at 1 m/s², seed 15. Measured: car 3's L∞ gain 1.061,
    # 0.7 s of emergency in car 3 (at margins of −0.02 m with messages 0.11 s old) while no car
    # brakes; with a 0.5 m tolerance on that margin no emergency and L∞ ≤ 0.987 (not adopted:
    # it moves the paper's brakings)
    from cacc_mpc import metrics
    from cacc_mpc.reports.mpc_connected import _random_steps

    r = simulate(_random_steps(15))
    assert np.nanmax(metrics.string_gain(r, norm="linf", window_s=(20.0, 300.0))) <= 1.0
    assert np.nansum(r.diagnostics["emergency"][1:]) == 0.0
