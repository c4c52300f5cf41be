"""The paper's CACC with Add-Ons: each Add-On at hand-worked numbers, and its ACC core unchanged.

Reference numbers: ego at v = 25 m/s with h = 0.6 s → RH = 2 + 15 = 17 m;
n₁ = 130/3.6 = 36.111 m/s; TTC⁻¹_lim = 1/6 = 0.16667 1/s.
"""

from __future__ import annotations

import math

import pytest

from cacc_mpc.channel import V2VMessage
from cacc_mpc.constants import GRAVITY_MPS2, kmh_to_mps
from cacc_mpc.controllers import (
    CACCAddOns,
    CACCAddOnsConfig,
    CommercialACC,
    CommercialACCConfig,
    Mode,
    Observation,
    controller_config,
)
from cacc_mpc.controllers.cacc import (
    CACCHModGainsConfig,
    braking_distance_m,
    dead_reckon,
    friction_scale,
    grip_accel_limits_mps2,
    inverse_ttc_1ps,
    larger_magnitude,
    modified_range_rate_mps,
    modified_time_gap_s,
)
from cacc_mpc.errors import ConfigError, ConfigTypeError, SimulationError

N1 = 130.0 / 3.6
TTC_INV_LIM = 1.0 / 6.0
RH = 17.0  # v = 25 m/s, h = 0.6 s
CAR_LENGTH_M = 4.1
TAU_S = 0.5
DT_S = 0.01


def msg(sender=1, send_time_s=10.0, position_m=50.0, speed_mps=25.0, accel_mps2=0.0, length_m=CAR_LENGTH_M):
    return V2VMessage(sender, send_time_s, position_m, speed_mps, accel_mps2, 0.0, length_m)


def observe(range_m, range_rate_mps, *, mu=1.0, prec=None, lead=None, target_id=1, speed_mps=25.0):
    """Ego at x = 0, v = 25 m/s, t = 10 s, set speed 30 m/s."""
    return Observation(
        time_s=10.0,
        position_m=0.0,
        speed_mps=speed_mps,
        range_m=range_m,
        range_rate_mps=range_rate_mps,
        target_id=target_id,
        preceding_msg=prec,
        leading_msg=lead,
        mu_estimate=mu,
        set_speed_mps=30.0,
    )


def same_command(cacc_cmd, acc_cmd):
    """Same acceleration, mode, RH and R_line (the ACC's part of the CACC's diagnostics); the
    ACC's SPACING is the CACC's SPACING_DEGRADED (spacing control without V2V)."""
    same_diag = all(
        a == b or (math.isnan(a) and math.isnan(b))
        for a, b in zip(cacc_cmd.diagnostics[:2], acc_cmd.diagnostics, strict=True)
    )
    acc_mode = Mode.SPACING_DEGRADED if acc_cmd.mode == Mode.SPACING else acc_cmd.mode
    return (cacc_cmd.accel_mps2, cacc_cmd.mode) == (acc_cmd.accel_mps2, acc_mode) and same_diag


def to_spacing(ctl, mu=1.0):
    """R = RH, Ṙ = 0, no messages: SPEED → LINEAR → spacing control (SPACING_DEGRADED: no V2V)."""
    assert ctl.step(observe(RH, 0.0, mu=mu)).mode == Mode.LINEAR
    assert ctl.step(observe(RH, 0.0, mu=mu)).mode == Mode.SPACING_DEGRADED


# --------------------------------------------------------------------------- config


def test_registered_defaults_and_validation():
    cfg = controller_config("cacc")
    assert isinstance(cfg, CACCAddOnsConfig)
    assert (cfg.time_gap_s, cfg.ttc_lim_s, cfg.braking_delay_s) == (0.6, 6.0, 0.2)
    assert cfg.road_speed_limit_mps == pytest.approx(36.111, abs=1e-3)
    assert isinstance(cfg.build(None), CACCAddOns)
    # the default reading: h_mod in the desired distance only; the other two are named variants
    assert (cfg.h_mod_in_spacing_gains, cfg.spacing_to_parabolic) == (False, False)
    gains = controller_config("cacc_h_mod_gains")
    assert isinstance(gains, CACCAddOnsConfig) and (gains.h_mod_in_spacing_gains, gains.time_gap_s) == (True, 0.6)
    handover = controller_config("cacc_spacing_to_parabolic")
    assert (handover.h_mod_in_spacing_gains, handover.spacing_to_parabolic) == (False, True)
    with pytest.raises(ConfigError, match=r"CACCAddOnsConfig\.ttc_lim_s.*0\.0"):
        CACCAddOnsConfig(ttc_lim_s=0.0)
    with pytest.raises(ConfigError, match=r"CACCAddOnsConfig\.friction_mu_min.*0\.95"):
        CACCAddOnsConfig(friction_mu_min=0.95)
    with pytest.raises(ConfigError, match=r"CACCAddOnsConfig\.friction_scale_at_min.*0\.5"):
        CACCAddOnsConfig(friction_scale_at_min=0.5)
    with pytest.raises(ConfigError, match=r"CACCAddOnsConfig\.max_message_age_s"):
        CACCAddOnsConfig(max_message_age_s=-0.1)
    with pytest.raises(ConfigError, match=r"CACCAddOnsConfig\.tol_linear_parabolic_m"):
        CACCAddOnsConfig(tol_linear_parabolic_m=1.0)  # inherited ACC checks
    with pytest.raises(ConfigTypeError, match="use_grip"):
        CACCAddOnsConfig(use_grip="yes")


def test_nan_grip_estimate_is_an_error():
    with pytest.raises(SimulationError, match="mu_estimate"):
        CACCAddOns(CACCAddOnsConfig()).step(observe(RH, 0.0, mu=math.nan))


# --------------------------------------------------------------------------- pure Add-On laws


def test_friction_scale_hand_values():
    assert friction_scale(0.2) == 4.5
    assert friction_scale(0.1) == 4.5
    assert friction_scale(0.5) == pytest.approx(3.0, abs=1e-12)  # 4.5 − 3.5·0.3/0.7
    assert friction_scale(0.9) == 1.0
    assert friction_scale(1.2) == 1.0


def test_grip_limits():
    assert grip_accel_limits_mps2(0.5) == (pytest.approx(-4.905, abs=1e-12), 2.0)
    assert grip_accel_limits_mps2(0.1) == (pytest.approx(-0.981, abs=1e-12), pytest.approx(0.981, abs=1e-12))
    assert grip_accel_limits_mps2(0.8) == (-5.0, 2.0)


def test_inverse_ttc_and_dead_reckoning():
    # lead front bumper at 60 m, length 4.1 m: Δx = 55.9 m; Δv = 25 − 20 = 5 → 0.089445 1/s
    assert inverse_ttc_1ps(5.0, 60.0 - 4.1) == pytest.approx(0.089445, abs=1e-6)
    assert inverse_ttc_1ps(5.0, -1.0) == pytest.approx(50.0)  # Δx floored at 0.1 m
    # 0.1 s old, v = 20, a = −2: x = 60 + 2 − 0.01 = 61.99 m, v = 19.8 m/s
    assert dead_reckon(60.0, 20.0, -2.0, 0.1) == (pytest.approx(61.99, abs=1e-12), pytest.approx(19.8))
    # braking to a stop within the age: v = 0.5, a = −5 stops after 0.1 s at x + 0.025
    assert dead_reckon(10.0, 0.5, -5.0, 0.4) == (pytest.approx(10.025, abs=1e-12), 0.0)


def test_modified_range_rate_below_threshold():
    # Δv = 13 km/h = 3.6111 m/s: Δv/n₁ = 0.1
    dv = 13.0 / 3.6
    # Ṙ < 0 (closing on the preceding, lead slower): factor 1 + 0.1 → −2.2 (situation 2)
    assert modified_range_rate_mps(-2.0, dv, 0.1, N1, TTC_INV_LIM) == pytest.approx(-2.2, abs=1e-12)
    # Ṙ > 0 with the lead slower: factor 0.9 → smoothed to 1.8 (situation 1)
    assert modified_range_rate_mps(2.0, dv, 0.1, N1, TTC_INV_LIM) == pytest.approx(1.8, abs=1e-12)
    # lead faster (Δv < 0, TTC⁻¹ < 0): Ṙ > 0 amplified to 2.2 (3), Ṙ < 0 reduced to −1.8 (4)
    assert modified_range_rate_mps(2.0, -dv, -0.1, N1, TTC_INV_LIM) == pytest.approx(2.2, abs=1e-12)
    assert modified_range_rate_mps(-2.0, -dv, -0.1, N1, TTC_INV_LIM) == pytest.approx(-1.8, abs=1e-12)
    assert modified_range_rate_mps(0.0, dv, 0.1, N1, TTC_INV_LIM) == 0.0


def test_modified_range_rate_at_or_above_threshold():
    dv = 13.0 / 3.6
    # TTC⁻¹ = 0.25: (0.25 − 1/6)/(1/6) = 0.5 → factor 1 + 0.1 + 0.5 = 1.6 → −3.2
    assert modified_range_rate_mps(-2.0, dv, 0.25, N1, TTC_INV_LIM) == pytest.approx(-3.2, abs=1e-12)
    # exactly at the threshold the extra term is 0: factor 1.1
    assert modified_range_rate_mps(-2.0, dv, TTC_INV_LIM, N1, TTC_INV_LIM) == pytest.approx(-2.2, abs=1e-12)
    # as printed, the TTC term also amplifies a positive Ṙ: factor 0.9 + 0.5 = 1.4 → 2.8
    assert modified_range_rate_mps(2.0, dv, 0.25, N1, TTC_INV_LIM) == pytest.approx(2.8, abs=1e-12)


def test_braking_distance_and_time_gap_hand_values():
    # μ̂ = 0.5: a_min = −4.905, f = 3; v = 25, Ṙ_mod = −5:
    # d_brak = 3·(625 − 400)/(2·4.905) + 0.2·5 = 3·22.936 + 1 = 69.807 m
    d = braking_distance_m(25.0, -5.0, -4.905, 3.0, 0.2)
    assert d == pytest.approx(69.807, abs=1e-3)
    # d_brak ≥ RH = 17: h_mod = (69.807 − 2)/25 = 2.7123 s
    assert modified_time_gap_s(0.6, d, 2.0, 25.0) == pytest.approx(2.7123, abs=1e-4)
    # d_brak < RH: h; at d_brak = RH the two branches agree; near standstill: h
    assert modified_time_gap_s(0.6, 16.9, 2.0, 25.0) == 0.6
    assert modified_time_gap_s(0.6, 17.0, 2.0, 25.0) == pytest.approx(0.6, abs=1e-12)
    assert modified_time_gap_s(0.6, 5.0, 2.0, 0.05) == 0.6
    # preceding faster (Ṙ_mod > 0): negative d_brak
    assert braking_distance_m(25.0, 1.0, -5.0, 1.0, 0.2) == pytest.approx(-(676 - 625) / 10 - 0.2, abs=1e-12)
    # target speed floored at 0: v = 5, Ṙ_mod = −8 → 1·25/10 + 1.6 = 4.1 m
    assert braking_distance_m(5.0, -8.0, -5.0, 1.0, 0.2) == pytest.approx(4.1, abs=1e-12)


def test_larger_magnitude():
    assert larger_magnitude(-1.0, -1.5) == -1.5
    assert larger_magnitude(-2.0, -1.5) == -2.0
    assert larger_magnitude(1.0, -1.5) == -1.5
    assert larger_magnitude(1.0, -1.0) == 1.0


# --------------------------------------------------------------------------- the controller


def test_without_messages_equals_acc_with_same_time_gap():
    """No (or only stale) messages and inactive grip limits: every command equals the ACC's
    (with the degraded gap set to the CACC's own, so that h stays 0.6 s; the default
    h_deg = 1.1 s is tested in tests/test_degraded_modes.py)."""
    stale = msg(send_time_s=-1.0)  # older than 0.5 s at every t ≥ 0
    for prec, lead in [(None, None), (stale, stale)]:
        cacc = CACCAddOns(CACCAddOnsConfig(degraded_time_gap_s=0.6))
        acc = CommercialACC(CommercialACCConfig(time_gap_s=0.6))
        obs = Observation(set_speed_mps=kmh_to_mps(100), mu_estimate=1.0, preceding_msg=prec, leading_msg=lead)
        x, v, a, x_prec, v_prec = 0.0, kmh_to_mps(100), 0.0, 140.0 + CAR_LENGTH_M, kmh_to_mps(90)
        dec = math.exp(-DT_S / TAU_S)
        modes = set()
        for k in range(9000):  # 90 s: SPACING from 76.6 s with h = 0.6 s
            obs.time_s, obs.position_m, obs.speed_mps, obs.accel_mps2 = k * DT_S, x, v, a
            obs.range_m, obs.range_rate_mps, obs.target_id = x_prec - CAR_LENGTH_M - x, v_prec - v, 1
            cmd = cacc.step(obs)
            assert same_command(cmd, acc.step(obs))
            modes.add(cmd.mode)
            u = cmd.accel_mps2
            x += v * DT_S + 0.5 * u * DT_S**2 + (a - u) * TAU_S * (DT_S - TAU_S * (1.0 - dec))
            v += u * DT_S + (a - u) * TAU_S * (1.0 - dec)
            a = u + (a - u) * dec
            x_prec += v_prec * DT_S
        assert modes == {Mode.SPEED, Mode.LINEAR, Mode.SPACING_DEGRADED}
        assert math.isnan(cacc.brake_distance_m) and cacc.time_gap_mod_s == 0.6


def test_without_messages_grip_limits_still_apply():
    # μ̂ = 0.5, no V2V: the ACC with h = 0.6 and a_min = −4.905 (a_max = min(2, 4.905) = 2)
    cacc = CACCAddOns(CACCAddOnsConfig())
    acc = CommercialACC(CommercialACCConfig(time_gap_s=0.6, accel_min_mps2=-0.5 * GRAVITY_MPS2))
    for r, rdot in [(RH, 0.0), (RH, 0.0), (RH - 10.0, -8.0), (10.0, -3.0), (8.0, -2.0), (RH + 50, 0.0)]:
        obs = observe(r, rdot, mu=0.5)
        assert same_command(cacc.step(obs), acc.step(obs))
    assert cacc.accel_limits_mps2 == (pytest.approx(-4.905, abs=1e-12), 2.0)


def test_grip_limits_clip_every_mode():
    ctl = CACCAddOns(CACCAddOnsConfig())
    to_spacing(ctl, mu=0.5)
    assert ctl.step(observe(RH - 10.0, -8.0, mu=0.5)).accel_mps2 == pytest.approx(-4.905, abs=1e-12)
    # parabola: its deceleration is the grip-limited a_min, vertex 10 − 9/(2·4.905) = 9.0826 m
    ctl2 = CACCAddOns(CACCAddOnsConfig())
    cmd = ctl2.step(observe(10.0, -3.0, mu=0.5))
    assert (cmd.mode, cmd.accel_mps2) == (Mode.PARABOLIC, pytest.approx(-4.905, abs=1e-12))
    assert ctl2.acc.parabola_vertex_m == pytest.approx(10.0 - 9.0 / 9.81, abs=1e-12)
    # μ̂ = 0.1 also lowers a_max to 0.981 m/s²
    ctl3 = CACCAddOns(CACCAddOnsConfig())
    to_spacing(ctl3, mu=0.1)
    assert ctl3.step(observe(RH + 60.0, 0.0, mu=0.1)).accel_mps2 == pytest.approx(0.981, abs=1e-12)
    # use_grip=False: the ACC's limits
    ctl4 = CACCAddOns(CACCAddOnsConfig(use_grip=False))
    to_spacing(ctl4, mu=0.1)
    assert ctl4.step(observe(RH - 10.0, -8.0, mu=0.1)).accel_mps2 == -5.0


@pytest.mark.parametrize(
    ("radar", "v2v", "used"),
    [(-1.0, -1.5, -1.5), (-2.0, -1.5, -2.0), (1.0, -1.5, -1.5)],
)
def test_one_vehicle_ahead_uses_larger_magnitude(radar, v2v, used):
    ctl = CACCAddOns(CACCAddOnsConfig())
    to_spacing(ctl)
    # preceding message 0.2 s old, v = 25 + v2v + 0.2, a = −1 → dead-reckoned v_prec = 25 + v2v
    prec = msg(send_time_s=9.8, speed_mps=25.0 + v2v + 0.2, accel_mps2=-1.0)
    cmd = ctl.step(observe(RH, radar, prec=prec))
    assert ctl.range_rate_mod_mps == pytest.approx(used, abs=1e-12)
    # d_brak < RH (e.g. Ṙ_mod = −2: 1·(625 − 529)/10 + 0.4 = 10 m < 17 m) → h = 0.6, at R = RH:
    # a = Ṙ_mod/0.6 (e.g. −1.5/0.6 = −2.5 m/s²); no TTC term
    assert ctl.time_gap_mod_s == 0.6 and math.isnan(ctl.inverse_ttc_1ps)
    assert (cmd.mode, cmd.accel_mps2) == (Mode.SPACING, pytest.approx(used / 0.6, abs=1e-12))


def test_leading_message_ttc_below_threshold_in_spacing():
    ctl = CACCAddOns(CACCAddOnsConfig())
    to_spacing(ctl)
    # lead at 60 m, 20 m/s: Δx = 55.9 m, Δv = 5, TTC⁻¹ = 0.089445 < 1/6; radar Ṙ = −1:
    # Ṙ_mod = (1 + 5/36.111)·(−1) = −1.138462; d_brak = (625 − 23.8615²)/10 + 0.2277 = 5.79 m < RH
    # a = −1.138462/0.6 = −1.897436 m/s²
    cmd = ctl.step(observe(RH, -1.0, lead=msg(position_m=60.0, speed_mps=20.0), prec=msg(speed_mps=24.0)))
    assert ctl.inverse_ttc_1ps == pytest.approx(0.089445, abs=1e-6)
    assert ctl.range_rate_mod_mps == pytest.approx(-1.138462, abs=1e-6)
    assert ctl.brake_distance_m == pytest.approx(5.79, abs=0.01)
    assert cmd.accel_mps2 == pytest.approx(-1.897436, abs=1e-6)


def test_add_on_signals_are_reported_as_diagnostics():
    # the case above: RH = 17 m, T = sqrt((150 − 17)/0.7848) = 13.018 s, R_line = 17 + 13.018 =
    # 30.018 m at Ṙ = −1; TTC⁻¹ = 0.089445, Ṙ_mod = −1.138462, d_brak = 5.79 m < RH → h_mod = h
    config = CACCAddOnsConfig()
    assert config.diagnostic_signals == (
        "desired_range_m",
        "switching_line_range_m",
        "ttc_inv_lead_1ps",
        "range_rate_mod_mps",
        "braking_distance_m",
        "time_gap_mod_s",
    )
    ctl = CACCAddOns(config)
    to_spacing(ctl)
    cmd = ctl.step(observe(RH, -1.0, lead=msg(position_m=60.0, speed_mps=20.0), prec=msg(speed_mps=24.0)))
    expected = (17.0, 17.0 + math.sqrt(133.0 / (0.08 * GRAVITY_MPS2)), 0.089445, -1.138462, 5.79, 0.6)
    assert cmd.diagnostics == pytest.approx(expected, abs=1e-2)
    assert cmd.diagnostics[1] == pytest.approx(30.018, abs=1e-3)
    assert cmd.diagnostics[2:4] == pytest.approx((0.089445, -1.138462), abs=1e-6)
    # wet, Ṙ = −5 with only a Preceding message: no TTC (NaN), d_brak = 69.807 m, h_mod = 2.7123 s;
    # RH with h_mod is d_brak itself
    ctl2 = CACCAddOns(config)
    to_spacing(ctl2, mu=0.5)
    rh, _, ttc, rdot_mod, d_brak, h_mod = ctl2.step(observe(40.0, -5.0, mu=0.5, prec=msg(speed_mps=20.0))).diagnostics
    assert math.isnan(ttc) and rdot_mod == -5.0
    assert (rh, d_brak, h_mod) == (
        pytest.approx(69.807, abs=1e-3),
        pytest.approx(69.807, abs=1e-3),
        pytest.approx(2.7123, abs=1e-4),
    )


def test_leading_message_ttc_above_threshold_in_spacing():
    ctl = CACCAddOns(CACCAddOnsConfig())
    to_spacing(ctl)
    # lead at 30 m: Δx = 25.9, TTC⁻¹ = 5/25.9 = 0.193050; extra (0.193050 − 0.166667)·6 = 0.158301;
    # Ṙ_mod = −(1.138462 + 0.158301) = −1.296763; a = −1.296763/0.6 = −2.161272 m/s²
    cmd = ctl.step(observe(RH, -1.0, lead=msg(position_m=30.0, speed_mps=20.0)))
    assert ctl.inverse_ttc_1ps == pytest.approx(0.193050, abs=1e-6)
    assert ctl.range_rate_mod_mps == pytest.approx(-1.296763, abs=1e-6)
    assert cmd.accel_mps2 == pytest.approx(-2.161272, abs=1e-6)


def test_leading_message_is_dead_reckoned_and_stale_ignored():
    ctl = CACCAddOns(CACCAddOnsConfig())
    to_spacing(ctl)
    # sent 0.1 s ago at x = 60, v = 20, a = −2: x = 61.99, v = 19.8 → Δx = 57.89, Δv = 5.2
    ctl.step(observe(RH, -1.0, lead=msg(send_time_s=9.9, position_m=60.0, speed_mps=20.0, accel_mps2=-2.0)))
    assert ctl.inverse_ttc_1ps == pytest.approx(5.2 / 57.89, abs=1e-9)
    # 0.6 s old (> 0.5 s): off; with no other message Ṙ_mod = Ṙ and the command is the ACC's
    # at the degraded gap, which has grown by ρΔt = 0.001 s in this first sample without V2V,
    # with the Winner gains at the nominal τ_v = 0.6 s: a = −1/0.6 − (2 + 0.601·25 − 17)/20
    # = −1.666667 − 0.00125
    cmd = ctl.step(observe(RH, -1.0, lead=msg(send_time_s=9.4, position_m=60.0, speed_mps=20.0)))
    assert math.isnan(ctl.inverse_ttc_1ps) and ctl.range_rate_mod_mps == -1.0
    assert cmd.accel_mps2 == pytest.approx(-1.0 / 0.6 - 0.025 / 20.0, abs=1e-12)
    assert (cmd.mode, ctl.time_gap_mod_s) == (Mode.SPACING_DEGRADED, pytest.approx(0.601, abs=1e-12))


def test_range_rate_mod_only_in_spacing():
    # LINEAR: a = 0.03·(R − R_line) with the radar Ṙ, whatever Ṙ_mod (here −1.138 vs −1)
    lead = msg(position_m=60.0, speed_mps=20.0)
    cacc = CACCAddOns(CACCAddOnsConfig())
    acc = CommercialACC(CommercialACCConfig(time_gap_s=0.6))
    obs = observe(RH + 5.0, -1.0, lead=lead)  # R_line = 17 + 13.018 = 30.02 m: R − R_line = −8 → LINEAR
    cmd = cacc.step(obs)
    assert cmd.mode == Mode.LINEAR
    assert cacc.range_rate_mod_mps != -1.0
    assert same_command(cmd, acc.step(obs))


def test_time_gap_modified_by_braking_distance_on_wet_road():
    # μ̂ = 0.5, radar and V2V Ṙ = −5: d_brak = 69.807 m > RH = 17 → h_mod = 2.7123 s; R = 40 m.
    # h_mod in the gains: a = −5/2.7123 − (2 + 2.7123·25 − 40)/20 = −1.84346 − 1.49035 = −3.3338;
    # default (τ_v = 0.6 s): a = −5/0.6 − 29.807/20 = −9.8237 → the grip limit −4.905 m/s²
    for config, expected in [(CACCAddOnsConfig(), -0.5 * GRAVITY_MPS2), (CACCHModGainsConfig(), -3.3338)]:
        ctl = CACCAddOns(config)
        to_spacing(ctl, mu=0.5)
        cmd = ctl.step(observe(40.0, -5.0, mu=0.5, prec=msg(speed_mps=20.0)))
        assert ctl.brake_distance_m == pytest.approx(69.807, abs=1e-3)
        assert ctl.time_gap_mod_s == pytest.approx(2.7123, abs=1e-4)
        assert ctl.acc.desired_range_m == pytest.approx(69.807, abs=1e-3)  # RH with h_mod = d_brak
        assert (cmd.mode, cmd.accel_mps2) == (Mode.SPACING, pytest.approx(expected, abs=1e-4))
    # dry road, same data: f(1.0) = 1, d_brak = (625 − 400)/10 + 1 = 23.5 m > 17 → h_mod = 0.86 s
    ctl2 = CACCAddOns(CACCAddOnsConfig())
    to_spacing(ctl2, mu=1.0)
    ctl2.step(observe(40.0, -5.0, mu=1.0, prec=msg(speed_mps=20.0)))
    assert ctl2.time_gap_mod_s == pytest.approx(0.86, abs=1e-12)


def test_reset():
    ctl = CACCAddOns(CACCAddOnsConfig())
    to_spacing(ctl)
    ctl.step(observe(40.0, -5.0, prec=msg(speed_mps=20.0)))
    ctl.reset()
    assert ctl.acc.mode == Mode.SPEED and ctl.time_gap_mod_s == 0.6 and math.isnan(ctl.brake_distance_m)


def test_h_mod_in_spacing_gains_option():
    # μ̂ = 0.5, Ṙ = −2 (radar and V2V): d_brak = 3·(625 − 529)/9.81 + 0.4 = 29.758 m > 17 m,
    # h_mod = 27.758/25 = 1.11031 s; R = 40 m: gap term −(29.758 − 40)/20 = +0.51211 m/s²
    d_brak = 3.0 * 96.0 / 9.81 + 0.4
    h_mod = (d_brak - 2.0) / 25.0
    gap_term = -(d_brak - 40.0) / 20.0
    for flag, tau_v in [(True, h_mod), (False, 0.6)]:
        ctl = CACCAddOns(CACCAddOnsConfig(h_mod_in_spacing_gains=flag))
        to_spacing(ctl, mu=0.5)
        cmd = ctl.step(observe(40.0, -2.0, mu=0.5, prec=msg(speed_mps=23.0)))
        assert ctl.time_gap_mod_s == pytest.approx(1.11031, abs=1e-5)
        # True: −2/1.11031 + 0.51211 = −1.2892; False: −2/0.6 + 0.51211 = −2.8212 m/s²
        assert cmd.accel_mps2 == pytest.approx(-2.0 / tau_v + gap_term, abs=1e-12)
    assert -2.0 / h_mod + gap_term == pytest.approx(-1.2892, abs=1e-4)
    assert -2.0 / 0.6 + gap_term == pytest.approx(-2.8212, abs=1e-4)
    with pytest.raises(ConfigTypeError, match="h_mod_in_spacing_gains"):
        CACCAddOnsConfig(h_mod_in_spacing_gains=0)
