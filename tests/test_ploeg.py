"""Ploeg et al. 2011 CACC: one filter step by hand, the fallback and closed-loop behaviour."""

from __future__ import annotations

import math

import numpy as np
import pytest

import cacc_mpc
from cacc_mpc import metrics, scenarios
from cacc_mpc.channel import ChannelConfig, V2VMessage
from cacc_mpc.controllers import Mode, Observation, PloegConfig
from cacc_mpc.errors import ConfigError, ConfigTypeError


def _msg(send_time_s: float, accel_cmd: float) -> V2VMessage:
    return V2VMessage(0, send_time_s, 100.0, 20.0, 0.0, accel_cmd, 4.1)


def test_one_step_by_hand():
    # h = 0.7, kp = 0.2, kd = 0.7, r = 2; v = 20, a = 0.1, R = 15, Ṙ = −0.5, u_prev = 0.3:
    # e = 15 − (2 + 14) = −1; ė = −0.5 − 0.07 = −0.57; target = −0.2 − 0.399 + 0.3 = −0.299
    # u⁺ = target + (0 − target)·e^{−0.01/0.7}; below the set speed 30 m/s the cap
    # 0.3·(30 − 20) = 3 m/s² does not act
    ctrl = PloegConfig().build(None)  # type: ignore[arg-type]
    obs = Observation(
        time_s=1.0,
        speed_mps=20.0,
        accel_mps2=0.1,
        range_m=15.0,
        range_rate_mps=-0.5,
        preceding_msg=_msg(0.95, 0.3),
        set_speed_mps=30.0,
    )
    cmd = ctrl.step(obs)
    target = -0.299
    assert cmd.accel_mps2 == pytest.approx(target * (1 - math.exp(-0.01 / 0.7)), rel=1e-12)
    assert cmd.mode == Mode.SPACING


def test_stale_message_switches_to_the_degraded_law_bumplessly():
    ctrl = PloegConfig().build(None)  # type: ignore[arg-type]
    obs = Observation(
        time_s=2.0, speed_mps=20.0, range_m=16.0, range_rate_mps=0.0, preceding_msg=_msg(1.0, 2.0), set_speed_mps=30.0
    )
    cmd = ctrl.step(obs)  # 1 s old > 0.5 s: the CTG fallback, entered from u = 0 with a bumpless offset
    assert cmd.accel_mps2 == 0.0 and cmd.mode == Mode.SPACING_DEGRADED


def test_bad_gain():
    with pytest.raises(ConfigError, match="gain_kd_1ps"):
        PloegConfig(gain_kd_1ps=-0.7)


def test_ploeg_string_stable_at_short_gap_with_5g():
    # With feed-forward over a 20 ms channel Ploeg is string stable at h = 0.6 s, where the
    # radar-only CTG (h < 2τ) is not: without V2V its CTG fallback is string stable only at
    # the larger degraded gap (1.1 s ≥ 2τ), not when held at h = 0.6 s. The first follower
    # is left out of the connected run: the imposed leader has no lag, so the acceleration it
    # broadcasts as its "command" is not filtered by τ as a real predecessor's is, and the
    # first follower's gain is ≈ 1.05 (measured) — a property of the imposed leader.
    run = lambda ch, **kw: cacc_mpc.simulate(  # noqa: E731
        scenarios.paper_oscillation(period_s=20.0, controller=PloegConfig(time_gap_s=0.6, **kw), channel=ch)
    )
    connected = metrics.string_gain(run(ChannelConfig()), window_s=(130.0, 300.0))
    off = ChannelConfig(enabled=False)
    fallback = metrics.string_gain(run(off), window_s=(130.0, 300.0))
    fallback_at_h = metrics.string_gain(run(off, degraded_time_gap_s=0.6), window_s=(130.0, 300.0))
    assert (connected[1:] < 1.0).all()
    assert (fallback < 1.0).all()
    assert (fallback_at_h > 1.0).all()
    assert np.isfinite(connected).all()


def test_behind_a_car_leader_the_first_follower_is_string_stable_as_the_analysis_says():
    # The leader a car (its profile through τ = 0.5 s, its command broadcast): car 1 then
    # sees what every later car sees, and its gain over the steady window is Ploeg's
    # |Γ(jω)| at ω = 2π/20 s with the feed-forward's mean age as the delay (0.990 at θ = 71 ms)
    from cacc_mpc.stability import frequency_response

    sc = scenarios.paper_oscillation(20.0, PloegConfig(time_gap_s=0.6), n_vehicles=3, leader_lag_s=0.5)
    r = cacc_mpc.simulate(sc)
    steady = r.time_s >= 210.0
    gains = metrics.string_gain(r, window_s=(210.0, 300.0))
    theta = float(np.nanmean(r.msg_age_s[1:, steady]))
    analytic = abs(frequency_response(PloegConfig(time_gap_s=0.6), 0.5, theta, np.array([2 * math.pi / 20.0]))[0])
    np.testing.assert_allclose(gains, analytic, atol=0.002)
    # the leader broadcasts its command, (v_ref,k+1 − v_ref,k)/Δt, which leads its acceleration
    k = np.arange(15000, 15100)
    v_ref, _ = sc.leader.profile.speed_accel(r.time_s)
    np.testing.assert_allclose(r.accel_cmd_mps2[0, k], (v_ref[k + 1] - v_ref[k]) / r.step_s, atol=1e-12)


# --------------------------------------------------------------------------- set-speed cap


def test_set_speed_cap_by_hand():
    # v = 25, v_set = 30: the cruise law gives 0.3·(30 − 25) = 1.5 m/s². R = 100, Ṙ = 0, a = 0,
    # feed-forward 0: e = 100 − (2 + 0.7·25) = 80.5, target = 0.2·80.5 = 16.1; from the filter
    # state 2.0 the filter gives 16.1 + (2 − 16.1)·d, d = e^{−0.01/0.7}, ≈ 2.2 > 1.5: capped
    d = math.exp(-0.01 / 0.7)
    far = dict(speed_mps=25.0, range_m=100.0, range_rate_mps=0.0, set_speed_mps=30.0)
    ctrl = PloegConfig().build(None)  # type: ignore[arg-type]
    ctrl.accel_cmd_mps2 = 2.0
    cmd = ctrl.step(Observation(time_s=1.0, preceding_msg=_msg(0.95, 0.0), **far))
    assert (cmd.accel_mps2, cmd.mode) == (1.5, Mode.SPEED)
    assert ctrl.accel_cmd_mps2 == 1.5  # anti-windup: the filter carries the applied command
    # the gap law asks for less once the gap is short: R = 18 gives e = −1.5, target = −0.3,
    # and the filter starts from the capped 1.5
    near = dict(far, range_m=18.0)
    cmd = ctrl.step(Observation(time_s=1.01, preceding_msg=_msg(0.95, 0.0), **near))
    assert cmd.accel_mps2 == pytest.approx(-0.3 + (1.5 + 0.3) * d, abs=1e-12) and cmd.mode == Mode.SPACING
    # switched off: eq. (8) as printed, 16.1 + (2 − 16.1)·d clipped to a_max = 2, state unclipped
    off = PloegConfig(cap_at_set_speed=False).build(None)  # type: ignore[arg-type]
    off.accel_cmd_mps2 = 2.0
    cmd = off.step(Observation(time_s=1.0, preceding_msg=_msg(0.95, 0.0), **far))
    assert (cmd.accel_mps2, cmd.mode) == (2.0, Mode.SPACING)
    assert off.accel_cmd_mps2 == pytest.approx(16.1 + (2.0 - 16.1) * d, abs=1e-12)


def test_set_speed_cap_above_the_set_speed_and_in_the_ctg_fallback():
    # v = 30 above v_set = 25 behind a far target: −1.5 m/s² towards the set speed
    ctrl = PloegConfig().build(None)  # type: ignore[arg-type]
    obs = Observation(
        time_s=1.0, speed_mps=30.0, range_m=120.0, range_rate_mps=0.0, preceding_msg=_msg(0.95, 0.0), set_speed_mps=25.0
    )
    cmd = ctrl.step(obs)
    assert (cmd.accel_mps2, cmd.mode) == (pytest.approx(-1.5, abs=1e-12), Mode.SPEED)
    # without V2V (the message is 1 s old) the CTG fallback at R = 120 m asks for far more
    # than the cruise law: capped the same way
    stale = PloegConfig().build(None)  # type: ignore[arg-type]
    obs.preceding_msg = _msg(0.0, 0.0)
    cmd = stale.step(obs)
    assert (cmd.accel_mps2, cmd.mode) == (pytest.approx(-1.5, abs=1e-12), Mode.SPEED)


def test_cap_at_set_speed_must_be_a_bool():
    with pytest.raises(ConfigTypeError, match=r"PloegConfig\.cap_at_set_speed.*'no'"):
        PloegConfig(cap_at_set_speed="no")  # type: ignore[arg-type]


@pytest.mark.parametrize("cap", [True, False])
def test_approach_stays_at_the_set_speed(cap):
    # the paper's approach (v_set = 100 km/h, the leader at 90 km/h 140 m ahead): eq. (8) as
    # printed drives the followers to 148.6 and 180.3 km/h (measured on the law without cap);
    # under the cap the cruise law k (v_set − v) with the lag τ = 0.5 s has the real roots
    # of τs² + s + k = 0, −0.37 and −1.63 s⁻¹: no overshoot from a start at the set speed
    # (measured: none; the followers start there). Stated bound 0.01 km/h.
    result = cacc_mpc.simulate(scenarios.paper_braking(controller=PloegConfig(cap_at_set_speed=cap), duration_s=60.0))
    top_kmh = np.nanmax(result.speed_mps[1:], axis=1) * 3.6
    if cap:
        assert (top_kmh <= 100.0 + 0.01).all()
        assert (result.mode[1:] == Mode.SPEED).any()
    else:  # the option off is the old law: the old run, to the measured numbers
        np.testing.assert_allclose(top_kmh, [148.5786, 180.2851], atol=1e-3)  # with the default seed's channel
        assert Mode.SPEED not in result.mode[1:]


def test_approach_on_a_slippery_road_does_not_collide():
    # μ = 0.2, the leader brakes at full grip: without the cap car 1 ran into the leader at
    # 13.9 s, still cruising at 90 km/h, after reaching 148 km/h (measured)
    run = lambda cap: cacc_mpc.simulate(  # noqa: E731
        scenarios.paper_braking(mu=0.2, controller=PloegConfig(cap_at_set_speed=cap), leader_decel_mps2=0.2 * 9.81)
    )
    result = run(True)
    assert not result.collided, result.collisions
    assert np.nanmin(result.gap_m[1:]) > 2.0  # measured 2.78 m (car 1, in the braking)
    off = run(False)
    assert off.collided and off.collisions[0].time_s == pytest.approx(13.88, abs=0.01)
