"""The paper's commercial ACC: each law at hand-worked numbers, each transition, closed loops.

Closed loops run inside the tests on an exact zero-order-hold discretisation of the
first-order lag ȧ = (a_des − a)/τ, τ = 0.5 s (the paper's typical lower-level lag),
dt = 0.01 s, with the predecessor at constant speed (or braking, where said).
"""

from __future__ import annotations

import itertools
import math

import pytest

from cacc_mpc.constants import GRAVITY_MPS2, kmh_to_mps
from cacc_mpc.controllers import CommercialACC, CommercialACCConfig, Mode, Observation, controller_config
from cacc_mpc.controllers.acc import (
    desired_range_m,
    parabola_range_m,
    parabola_vertex_m,
    switching_line_range_m,
    switching_line_slope_s,
    winner_accel_mps2,
)
from cacc_mpc.errors import ConfigError, ConfigTypeError

TAU_S = 0.5
DT_S = 0.01
CAR_LENGTH_M = 4.1
D_MPS2 = 0.04 * GRAVITY_MPS2  # 0.3924


def lag_step(x: float, v: float, a: float, u: float) -> tuple[float, float, float]:
    """Exact ZOH step of x' = v, v' = a, a' = (u − a)/τ over DT_S."""
    dec = math.exp(-DT_S / TAU_S)
    x_new = x + v * DT_S + 0.5 * u * DT_S**2 + (a - u) * TAU_S * (DT_S - TAU_S * (1.0 - dec))
    v_new = v + u * DT_S + (a - u) * TAU_S * (1.0 - dec)
    return x_new, v_new, u + (a - u) * dec


def follow(controller, ego_speed_mps, prec_speed_mps, gap_m, set_speed_mps, duration_s, target_id=1):
    """Closed loop behind a predecessor at constant speed; rows (t, R, Ṙ, v, a_des, mode)."""
    obs = Observation(set_speed_mps=set_speed_mps)
    x, v, a = 0.0, ego_speed_mps, 0.0
    x_prec = gap_m + CAR_LENGTH_M
    rows = []
    for k in range(round(duration_s / DT_S)):
        r = x_prec - CAR_LENGTH_M - x
        obs.time_s, obs.position_m, obs.speed_mps, obs.accel_mps2 = k * DT_S, x, v, a
        obs.range_m, obs.range_rate_mps = r, prec_speed_mps - v
        obs.target_id = target_id
        cmd = controller.step(obs)
        rows.append((k * DT_S, r, prec_speed_mps - v, v, cmd.accel_mps2, int(cmd.mode)))
        x, v, a = lag_step(x, v, a, cmd.accel_mps2)
        x_prec += prec_speed_mps * DT_S
    return rows


def mode_sequence(rows):
    """The modes visited by a closed loop, consecutive repeats removed."""
    modes = [row[-1] for row in rows]
    return [modes[0]] + [b for a, b in itertools.pairwise(modes) if a != b]


def observe(range_m, range_rate_mps, speed_mps=25.0, set_speed_mps=30.0, target_id=1, time_s=0.0):
    return Observation(
        time_s=time_s,
        speed_mps=speed_mps,
        range_m=range_m,
        range_rate_mps=range_rate_mps,
        target_id=target_id,
        set_speed_mps=set_speed_mps,
    )


BARE = CommercialACCConfig(radar_hold_s=0.0, target_lost_coast_s=0.0)
"""The ACC without radar hold and target-loss ceiling: the paper's mode switching as printed
(tests of what a lost target does to the modes and the PI; the degraded modes are tested in
tests/test_degraded_modes.py)."""

# v = 25 m/s, h = 1.1 s: RH = 2 + 27.5 = 29.5 m; T = sqrt((150 − 29.5)/(2·0.3924)) = sqrt(153.54) = 12.391 s
RH_25 = 29.5
T_25 = math.sqrt(120.5 / (2 * D_MPS2))


def line_25(range_rate_mps):
    return RH_25 - T_25 * range_rate_mps


def to_spacing(ctl, speed_mps=25.0, set_speed_mps=30.0, target_id=1):
    """R = RH at Ṙ = 0 with a new target: SPEED → LINEAR (R − R_line = 0 < 0.5), then SPACING."""
    rh = 2.0 + ctl.config.time_gap_s * speed_mps
    assert ctl.step(observe(rh, 0.0, speed_mps, set_speed_mps, target_id)).mode == Mode.LINEAR
    assert ctl.step(observe(rh, 0.0, speed_mps, set_speed_mps, target_id)).mode == Mode.SPACING


# --------------------------------------------------------------------------- config


def test_registered_and_defaults():
    cfg = controller_config("acc")
    assert isinstance(cfg, CommercialACCConfig)
    assert cfg.time_gap_s == 1.1
    assert cfg.coasting_decel_mps2 == pytest.approx(0.3924, abs=1e-12)
    assert isinstance(cfg.build(None), CommercialACC)
    assert cfg.spacing_to_parabolic is False
    variant = controller_config("acc_spacing_to_parabolic", time_gap_s=0.6)
    assert isinstance(variant, CommercialACCConfig)
    assert (variant.spacing_to_parabolic, variant.time_gap_s) == (True, 0.6)


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("time_gap_s", -1.0),
        ("standstill_gap_m", 0.0),
        ("radar_range_m", -150.0),
        ("coasting_decel_mps2", 0.0),
        ("tol_speed_linear_m", 0.0),
        ("tol_linear_parabolic_m", 0.0),
        ("tol_linear_parabolic_m", 5.0),
        ("tol_spacing_m", -0.5),
        ("line_gain_1ps2", 0.0),
        ("parabola_gain_1ps2", -0.4),
        ("spacing_tau_product_s2", 0.0),
        ("speed_kp_1ps", 0.0),
        ("speed_ki_1ps2", -0.01),
        ("speed_entry_integral_max_mps2", -0.1),
        ("accel_min_mps2", 0.0),
        ("accel_max_mps2", -1.0),
        ("speed_kp_1ps", math.nan),
    ],
)
def test_config_rejects_bad_values(field, value):
    with pytest.raises(ConfigError, match=rf"CommercialACCConfig\.{field}.*{value!r}"):
        CommercialACCConfig(**{field: value})


def test_config_rejects_non_bool_flags():
    with pytest.raises(ConfigTypeError, match="parabola_feedforward"):
        CommercialACCConfig(parabola_feedforward=1)
    with pytest.raises(ConfigTypeError, match=r"spacing_to_parabolic.*'yes'"):
        CommercialACCConfig(spacing_to_parabolic="yes")


# --------------------------------------------------------------------------- pure laws


def test_switching_line_hand_values():
    rh = desired_range_m(25.0, 1.1, 2.0)
    assert rh == pytest.approx(29.5, abs=1e-12)
    slope = switching_line_slope_s(rh, 150.0, D_MPS2)
    assert slope == pytest.approx(12.391, abs=1e-3)  # sqrt(120.5 / 0.7848)
    # Ṙ = −2 m/s: R_line = 29.5 + 2·12.391 = 54.282 m; Ṙ = +1: 29.5 − 12.391 = 17.109 m
    assert switching_line_range_m(-2.0, slope, rh) == pytest.approx(54.282, abs=1e-3)
    assert switching_line_range_m(1.0, slope, rh) == pytest.approx(17.109, abs=1e-3)
    assert switching_line_range_m(0.0, slope, rh) == rh
    # RH beyond the radar range: R_s − RH clamped at 0, the line degenerates to R = RH
    assert switching_line_slope_s(160.0, 150.0, D_MPS2) == 0.0


def test_parabola_hand_values():
    # entry (R, Ṙ) = (20 m, −3 m/s), |a_min| = 5: R_amn = 20 − 9/10 = 19.1 m
    vertex = parabola_vertex_m(20.0, -3.0, -5.0)
    assert vertex == pytest.approx(19.1, abs=1e-12)
    assert parabola_range_m(vertex, -3.0, -5.0) == pytest.approx(20.0, abs=1e-12)  # through the entry
    assert parabola_range_m(vertex, 0.0, -5.0) == pytest.approx(19.1, abs=1e-12)  # minimum at Ṙ = 0
    assert parabola_range_m(vertex, 2.0, 5.0) == pytest.approx(19.5, abs=1e-12)  # 19.1 + 4/10


@pytest.mark.parametrize("h", [0.6, 1.1, 2.0])
def test_winner_cut_in_deficit_gives_minus_one(h):
    # 20 m inside d_set at Ṙ = 0: a = −20/(τ_v τ_d) = −20/γ = −1 m/s² whatever h
    d_set = 2.0 + h * 25.0
    assert winner_accel_mps2(d_set - 20.0, 0.0, 25.0, h, 2.0, 20.0) == pytest.approx(-1.0, abs=1e-12)


def test_winner_tau_v_override():
    # τ_v = 2 s (τ_d = 10 s), d_set with h = 1.1: Ṙ = −1, 5 m deficit: −0.5 − 5/20 = −0.75
    assert winner_accel_mps2(24.5, -1.0, 25.0, 1.1, 2.0, 20.0, tau_v_s=2.0) == pytest.approx(-0.75, abs=1e-12)


def test_winner_range_rate_term():
    # at d_set, Ṙ = −1.1 m/s, τ_v = 1.1 s: a = −1 m/s²; plus 5 m surplus: +5/20 = +0.25
    assert winner_accel_mps2(29.5, -1.1, 25.0, 1.1, 2.0, 20.0) == pytest.approx(-1.0, abs=1e-12)
    assert winner_accel_mps2(34.5, -1.1, 25.0, 1.1, 2.0, 20.0) == pytest.approx(-0.75, abs=1e-12)


# --------------------------------------------------------------------------- mode laws in the controller


def test_linear_law_sign_and_value():
    ctl = CommercialACC(CommercialACCConfig())
    # Ṙ = −2: R_line = 54.282 m; R = 54 m → LINEAR, a = 0.03·(54 − 54.282) = −0.00846 m/s² (brakes)
    cmd = ctl.step(observe(54.0, -2.0))
    assert cmd.mode == Mode.LINEAR
    assert cmd.accel_mps2 == pytest.approx(0.03 * (54.0 - line_25(-2.0)), abs=1e-12)
    assert cmd.accel_mps2 < 0.0
    # 10 m inside the line: a = −0.3 m/s²
    cmd = ctl.step(observe(line_25(-2.0) - 10.0, -2.0))
    assert cmd.accel_mps2 == pytest.approx(-0.3, abs=1e-9)


def test_parabolic_entry_commands_a_min_and_fixes_vertex():
    ctl = CommercialACC(CommercialACCConfig())
    # R = 10 m, Ṙ = −3: R − R_line = 10 − 66.67 < −30 → PARABOLIC; on the parabola: a = a_min
    cmd = ctl.step(observe(10.0, -3.0))
    assert cmd.mode == Mode.PARABOLIC
    assert cmd.accel_mps2 == pytest.approx(-5.0, abs=1e-12)
    assert ctl.parabola_vertex_m == pytest.approx(10.0 - 0.9, abs=1e-12)
    # vertex kept: next sample (Ṙ = −2.5, R = 9.8): R_par = 9.1 + 6.25/10 = 9.725 m;
    # a = −5 + 0.4·(9.8 − 9.725) = −4.97 m/s²
    cmd = ctl.step(observe(9.8, -2.5))
    assert cmd.mode == Mode.PARABOLIC
    assert ctl.parabola_vertex_m == pytest.approx(9.1, abs=1e-12)
    assert cmd.accel_mps2 == pytest.approx(-4.97, abs=1e-9)


def test_parabolic_without_feedforward_is_bare_p_law():
    ctl = CommercialACC(CommercialACCConfig(parabola_feedforward=False))
    assert ctl.step(observe(10.0, -3.0)).accel_mps2 == pytest.approx(0.0, abs=1e-12)
    # 0.4·(9.6 − 9.725) = −0.05 m/s²
    assert ctl.step(observe(9.6, -2.5)).accel_mps2 == pytest.approx(-0.05, abs=1e-9)


def test_spacing_law_value_and_clip():
    ctl = CommercialACC(CommercialACCConfig())
    to_spacing(ctl)
    # 20 m deficit at Ṙ = 0 → −1 m/s² (same target, SPACING has no exit)
    cmd = ctl.step(observe(RH_25 - 20.0, 0.0))
    assert (cmd.mode, cmd.accel_mps2) == (Mode.SPACING, pytest.approx(-1.0, abs=1e-12))
    # Ṙ = −10, 10 m deficit: −10/1.1 − 0.5 = −9.59 → clipped to −5; surplus 100 m → +2
    assert ctl.step(observe(RH_25 - 10.0, -10.0)).accel_mps2 == -5.0
    assert ctl.step(observe(RH_25 + 100.0, 0.0)).accel_mps2 == 2.0


def test_printed_line_sign_diverges_implemented_converges():
    """Eq. FCA_line read as ego acceleration, a = k(R_line − R), is positive feedback."""

    def gap_error_after(sign, duration_s=60.0):
        # predecessor at 25 m/s, ego starts 5 m inside the line at Ṙ = −1 (on the line + offset)
        v_prec = 25.0
        x, v, a = 0.0, 26.0, 0.0
        x_prec = line_25(-1.0) - 5.0 + CAR_LENGTH_M
        worst = 0.0
        for _ in range(round(duration_s / DT_S)):
            r = x_prec - CAR_LENGTH_M - x
            rh = 2.0 + 1.1 * v
            r_line = switching_line_range_m(v_prec - v, switching_line_slope_s(rh, 150.0, D_MPS2), rh)
            u = max(-5.0, min(2.0, sign * 0.03 * (r - r_line)))
            x, v, a = lag_step(x, v, a, u)
            x_prec += v_prec * DT_S
            worst = max(worst, abs(r - rh))
        return abs(x_prec - CAR_LENGTH_M - x - (2.0 + 1.1 * v)), worst

    implemented_final, _ = gap_error_after(+1.0)
    _, printed_worst = gap_error_after(-1.0)
    # measured: |R − RH| from 6.29 m to 0.017 m after 60 s as implemented; printed: the ego
    # accelerates into the predecessor (R < 0 after a few seconds, |R − RH| > 3000 m at 60 s)
    assert implemented_final < 0.5
    assert printed_worst > 100.0


# --------------------------------------------------------------------------- transitions


def test_speed_without_target_or_beyond_radar_range():
    ctl = CommercialACC(BARE)
    assert ctl.step(observe(math.nan, math.nan, target_id=-1)).mode == Mode.SPEED
    to_spacing(ctl)
    assert ctl.step(observe(math.nan, math.nan, target_id=-1)).mode == Mode.SPEED  # SPACING → SPEED
    ctl.step(observe(54.0, -2.0))  # LINEAR
    assert ctl.mode == Mode.LINEAR
    assert ctl.step(observe(150.5, -2.0)).mode == Mode.SPEED  # R > R_s


def test_target_pulling_away_returns_to_speed_from_spacing():
    ctl = CommercialACC(CommercialACCConfig())
    to_spacing(ctl, set_speed_mps=25.5)
    # target at 25 + 1 = 26 m/s > v_user 25.5; R − R_line = 29.5 − 17.109 = 12.4 > 0.5 → SPEED
    assert ctl.step(observe(RH_25, 1.0, set_speed_mps=25.5)).mode == Mode.SPEED
    # faster than the ego but slower than v_user: SPACING keeps the target
    ctl2 = CommercialACC(CommercialACCConfig())
    to_spacing(ctl2, set_speed_mps=30.0)
    assert ctl2.step(observe(RH_25, 1.0, set_speed_mps=30.0)).mode == Mode.SPACING
    # fast target but inside the line (R − R_line = 0.4 m < 0.5): kept
    ctl3 = CommercialACC(CommercialACCConfig())
    to_spacing(ctl3, set_speed_mps=25.5)
    assert ctl3.step(observe(line_25(1.0) + 0.4, 1.0, set_speed_mps=25.5)).mode == Mode.SPACING


def test_speed_to_linear_and_speed_stays():
    ctl = CommercialACC(CommercialACCConfig())
    assert ctl.step(observe(line_25(-2.0) + 1.0, -2.0)).mode == Mode.SPEED  # 1 m outside
    assert ctl.step(observe(line_25(-2.0) + 0.6, -2.0)).mode == Mode.SPEED
    assert ctl.step(observe(line_25(-2.0) + 0.4, -2.0)).mode == Mode.LINEAR  # < 0.5 m


def test_speed_to_parabolic_slower_vehicle_30m_inside_desired_distance():
    # v = 30 m/s: RH = 2 + 33 = 35 m, T = sqrt(115/0.7848) = 12.105 s
    ctl = CommercialACC(CommercialACCConfig())
    ctl.step(observe(math.nan, math.nan, speed_mps=30.0, target_id=-1))
    # a slower vehicle (Ṙ = −1) appears 30 m inside RH (R = 5 m): R − R_line = −30 − 12.1 < −30
    assert ctl.step(observe(5.0, -1.0, speed_mps=30.0, target_id=7)).mode == Mode.PARABOLIC
    # at equal speed 29.9 m inside: R − R_line = −29.9 > −30 → LINEAR (no hard braking needed)
    ctl2 = CommercialACC(CommercialACCConfig())
    assert ctl2.step(observe(5.1, 0.0, speed_mps=30.0, target_id=7)).mode == Mode.LINEAR


def test_linear_to_parabolic_and_to_spacing():
    ctl = CommercialACC(CommercialACCConfig())
    ctl.step(observe(line_25(-2.0), -2.0))
    assert ctl.mode == Mode.LINEAR
    assert ctl.step(observe(line_25(-2.0) - 29.0, -2.0)).mode == Mode.LINEAR
    assert ctl.step(observe(line_25(-2.0) - 31.0, -2.0)).mode == Mode.PARABOLIC
    ctl2 = CommercialACC(CommercialACCConfig())
    ctl2.step(observe(line_25(-2.0), -2.0))
    assert ctl2.step(observe(RH_25 + 0.6, 0.0)).mode == Mode.LINEAR
    assert ctl2.step(observe(RH_25 + 0.4, 0.0)).mode == Mode.SPACING
    ctl3 = CommercialACC(CommercialACCConfig())
    ctl3.step(observe(line_25(-2.0), -2.0))
    assert ctl3.step(observe(RH_25 - 0.4, -0.05)).mode == Mode.SPACING  # from either side


def test_parabolic_exits():
    # to LINEAR when crossing the switching line (point C): Ṙ = +1, R_line = 17.109 m
    ctl = CommercialACC(CommercialACCConfig())
    ctl.step(observe(10.0, -3.0))
    assert ctl.step(observe(9.2, 0.0)).mode == Mode.PARABOLIC  # at the vertex, below R_line
    assert ctl.step(observe(17.0, 1.0)).mode == Mode.PARABOLIC
    assert ctl.step(observe(17.2, 1.0)).mode == Mode.LINEAR
    # to SPACING near RH (checked before the line crossing)
    ctl2 = CommercialACC(CommercialACCConfig())
    ctl2.step(observe(10.0, -3.0))
    assert ctl2.step(observe(RH_25 - 0.3, 1.0)).mode == Mode.SPACING


def test_spacing_has_no_other_exit():
    ctl = CommercialACC(CommercialACCConfig())
    to_spacing(ctl)
    for r, rdot in [(RH_25 - 40.0, -3.0), (RH_25 + 40.0, 0.0), (RH_25 + 3.0, 0.5), (5.0, -8.0)]:
        assert ctl.step(observe(r, rdot)).mode == Mode.SPACING


def test_spacing_to_parabolic_handover_option():
    # In SPACING at R = RH − 0.3 = 29.2 m the target brakes: Ṙ = −3 m/s gives
    # R_line = 29.5 + 3·12.391 = 66.673 m, R − R_line = −37.47 m < −30 m.
    default = CommercialACC(CommercialACCConfig())
    handover = CommercialACC(CommercialACCConfig(spacing_to_parabolic=True))
    for ctl in (default, handover):
        to_spacing(ctl)
    assert default.step(observe(29.2, -3.0)).mode == Mode.SPACING
    cmd = handover.step(observe(29.2, -3.0))
    # entry on the parabola through (−3, 29.2): a = a_min; vertex 29.2 − 9/10 = 28.3 m
    assert (cmd.mode, cmd.accel_mps2) == (Mode.PARABOLIC, -5.0)
    assert handover.parabola_vertex_m == pytest.approx(28.3, abs=1e-12)
    # still near RH but 37 m inside the line: the manoeuvre goes on (no return to SPACING)
    assert handover.step(observe(29.2, -3.0)).mode == Mode.PARABOLIC
    # Ṙ = −2.3: R − R_line = −0.3 − 2.3·12.391 = −28.80 m ≥ −30 m and |R − RH| < 0.5: SPACING
    assert handover.step(observe(29.2, -2.3)).mode == Mode.SPACING
    # the exit at point C is unchanged: Ṙ = +1, R = 17.2 m ≥ R_line = 17.109 m → LINEAR
    ctl = CommercialACC(CommercialACCConfig(spacing_to_parabolic=True))
    ctl.step(observe(10.0, -3.0))
    assert ctl.step(observe(17.2, 1.0)).mode == Mode.LINEAR


def test_target_change_is_evaluated_from_speed():
    for r, rdot, expected in [
        (10.0, -3.0, Mode.PARABOLIC),  # 56.7 m inside the line
        (RH_25 - 10.0, 0.0, Mode.LINEAR),  # −10 m
        (RH_25 + 10.0, 0.0, Mode.SPEED),  # beyond the line: back to speed control
    ]:
        ctl = CommercialACC(CommercialACCConfig())
        to_spacing(ctl, target_id=1)
        assert ctl.step(observe(r, rdot, target_id=2)).mode == expected


def test_parabola_refixed_on_new_target():
    ctl = CommercialACC(CommercialACCConfig())
    ctl.step(observe(10.0, -3.0, target_id=1))
    assert ctl.parabola_vertex_m == pytest.approx(9.1, abs=1e-12)
    ctl.step(observe(6.0, -2.0, target_id=2))  # another cut-in: new parabola through (−2, 6)
    assert ctl.mode == Mode.PARABOLIC
    assert ctl.parabola_vertex_m == pytest.approx(5.6, abs=1e-12)


def test_reset_forgets_everything():
    ctl = CommercialACC(CommercialACCConfig())
    to_spacing(ctl)
    ctl.step(observe(RH_25 - 20.0, 0.0))
    ctl.reset()
    assert ctl.mode == Mode.SPEED
    # same target id as before reset counts as new; plain speed control without bump memory
    cmd = ctl.step(observe(math.nan, math.nan, speed_mps=25.0, set_speed_mps=25.0, target_id=-1))
    assert cmd.accel_mps2 == 0.0


# --------------------------------------------------------------------------- speed PI


def speed_step(cfg, v0_kmh, v_user_kmh, duration_s=40.0):
    ctl = CommercialACC(cfg)
    obs = Observation(set_speed_mps=kmh_to_mps(v_user_kmh), range_m=math.nan, range_rate_mps=math.nan)
    x, v, a = 0.0, kmh_to_mps(v0_kmh), 0.0
    speeds, cmds = [], []
    for k in range(round(duration_s / DT_S)):
        obs.time_s, obs.speed_mps, obs.accel_mps2 = k * DT_S, v, a
        cmd = ctl.step(obs)
        assert cmd.mode == Mode.SPEED
        cmds.append(cmd.accel_mps2)
        x, v, a = lag_step(x, v, a, cmd.accel_mps2)
        speeds.append(v)
    return speeds, cmds, ctl


def test_speed_pi_step_response_meets_spec():
    """90 → 100 km/h on τ = 0.5 s: settles in ±0.5 km/h in < 20 s with < 1 km/h overshoot."""
    speeds, cmds, _ = speed_step(CommercialACCConfig(), 90.0, 100.0)
    target = kmh_to_mps(100.0)
    overshoot_kmh = (max(speeds) - target) * 3.6
    outside = [k for k, v in enumerate(speeds) if abs(v - target) > kmh_to_mps(0.5)]
    settling_s = (outside[-1] + 1) * DT_S if outside else 0.0
    # measured with k_p = 0.8, k_i = 0.03: overshoot 0.49 km/h, settling 2.52 s
    assert overshoot_kmh < 1.0
    assert settling_s < 20.0
    assert overshoot_kmh == pytest.approx(0.49, abs=0.02)
    assert settling_s == pytest.approx(2.52, abs=0.05)
    assert max(cmds) == 2.0  # saturated at a_max at the start


def test_speed_pi_anti_windup_freezes_integral_while_saturated():
    # 50 → 100 km/h: k_p e = 0.8·13.9 = 11 m/s² ≫ 2, command saturated for ~6 s
    speeds, _, ctl = speed_step(CommercialACCConfig(), 50.0, 100.0, duration_s=5.0)
    assert ctl._integral_mps2 == 0.0
    speeds, _, _ = speed_step(CommercialACCConfig(), 50.0, 100.0, duration_s=60.0)
    # without anti-windup the integral would reach ~k_i·∫e ≈ 0.03·45 m ≈ 1.4 m/s², overshoot ≫ 1 km/h
    assert (max(speeds) - kmh_to_mps(100.0)) * 3.6 < 1.0


def test_speed_pi_entry_is_bumpless_within_the_integral_bound():
    # SPACING at a 5 m surplus, Ṙ = 0: a = +5/20 = +0.25 m/s²; the target pulls away
    # (v + Ṙ = 25 + 1 > v_user = 25.5, R − R_line = 34.5 − 17.109 > 0.5) → SPEED, e = 0.5 m/s:
    # k_p e = 0.4, bumpless integral 0.25 − 0.4 = −0.15 (inside ±0.2): a = 0.25, as before
    ctl = CommercialACC(CommercialACCConfig())
    to_spacing(ctl, set_speed_mps=25.5)
    assert ctl.step(observe(RH_25 + 5.0, 0.0, set_speed_mps=25.5)).accel_mps2 == pytest.approx(0.25, abs=1e-12)
    cmd = ctl.step(observe(RH_25 + 5.0, 1.0, set_speed_mps=25.5))
    assert (cmd.mode, cmd.accel_mps2) == (Mode.SPEED, pytest.approx(0.25, abs=1e-12))
    assert ctl._integral_mps2 == pytest.approx(-0.15, abs=1e-12)
    # next sample: integral −0.15 + 0.03·0.5·0.01 = −0.14985, a = 0.4 − 0.14985
    assert ctl.step(observe(RH_25 + 5.0, 1.0, set_speed_mps=25.5)).accel_mps2 == pytest.approx(0.25015, abs=1e-12)


def test_speed_pi_entry_from_braking_bounds_the_integral():
    ctl = CommercialACC(BARE)
    to_spacing(ctl)
    assert ctl.step(observe(RH_25 - 24.0, 0.0)).accel_mps2 == pytest.approx(-1.2, abs=1e-12)
    # the target disappears at e = 30 − 25 = 5 m/s: bumpless would be −1.2 − 4 = −5.2,
    # bounded to −0.2: a = 4 − 0.2 = 3.8 → a_max = 2 (the car stops braking at once)
    cmd = ctl.step(observe(math.nan, math.nan, target_id=-1, set_speed_mps=30.0))
    assert (cmd.mode, cmd.accel_mps2) == (Mode.SPEED, 2.0)
    assert ctl._integral_mps2 == -0.2
    # small error, e = 0.5 m/s, after the same braking: −1.2 − 0.4 → −0.2: a = 0.4 − 0.2 = 0.2
    ctl2 = CommercialACC(BARE)
    to_spacing(ctl2)
    ctl2.step(observe(RH_25 - 24.0, 0.0))
    assert ctl2.step(observe(math.nan, math.nan, target_id=-1, set_speed_mps=25.5)).accel_mps2 == pytest.approx(
        0.2, abs=1e-12
    )


def test_target_lost_while_braking_resumes_the_set_speed():
    """Follow a target braking at −3.7 m/s², lose it (lane change) at 0.6 s, v_user 100 km/h.

    Ego at 20 m/s in SPACING at RH = 2 + 1.1·20 = 24 m. At the drop the command is ≈ −1.85
    m/s² and the speed 19.824 m/s; the first SPEED command is k_p e − 0.2 = 0.8·7.954 − 0.2
    → a_max = 2 m/s². With u = 2 held, the lag gives a(t) = 2 + (a₀ − 2)e^{−t/τ}: the speed
    bottoms when a = 0, t* = τ ln((2 − a₀)/2), at v₀ + 2t* + τa₀.
    Before the fix (integral loaded with −1.85 − k_p e): first positive command 1.78 s after
    the drop, bottom at 17.99 m/s, still 1.05 m/s below v_user at 60 s.
    Without the radar hold and the target-loss ceiling (``BARE``): the PI entry alone.
    """
    ctl = CommercialACC(BARE)
    v_user = kmh_to_mps(100.0)
    obs = Observation(set_speed_mps=v_user)
    x, v, a = 0.0, 20.0, 0.0
    x_prec, v_prec = 24.0 + CAR_LENGTH_M, 20.0
    k_drop = round(0.6 / DT_S)
    rows = []
    for k in range(round(60.0 / DT_S) + 1):
        obs.time_s, obs.position_m, obs.speed_mps, obs.accel_mps2 = k * DT_S, x, v, a
        if k < k_drop:
            obs.range_m, obs.range_rate_mps, obs.target_id = x_prec - CAR_LENGTH_M - x, v_prec - v, 1
        else:
            obs.range_m, obs.range_rate_mps, obs.target_id = math.nan, math.nan, -1
        cmd = ctl.step(obs)
        rows.append((k * DT_S, v, a, cmd.accel_mps2, cmd.mode))
        x, v, a = lag_step(x, v, a, cmd.accel_mps2)
        x_prec += v_prec * DT_S
        v_prec -= 3.7 * DT_S
    _, _, _, before, mode_before = rows[k_drop - 1]
    _, v0, a0, *_ = rows[k_drop]
    assert mode_before == Mode.SPACING
    assert before == pytest.approx(-1.85, abs=0.01)
    assert rows[k_drop][3:] == (2.0, Mode.SPEED)
    t_star = TAU_S * math.log((2.0 - a0) / 2.0)
    assert min(r[1] for r in rows) == pytest.approx(v0 + 2.0 * t_star + TAU_S * a0, abs=0.01)  # 19.76 m/s
    # within 1 km/h of v_user for good 5.3 s after the drop (≥ (7.95 − 0.28)/2 = 3.8 s at a_max)
    outside = [t for t, v, *_ in rows if abs(v - v_user) > kmh_to_mps(1.0)]
    assert outside[-1] - 0.6 == pytest.approx(5.33, abs=0.05)
    assert abs(rows[-1][1] - v_user) < 0.03  # measured 0.020 m/s at 60 s (0.28 m/s decaying over ≈ 25 s)


# --------------------------------------------------------------------------- closed loops


def test_closed_loop_approach_ends_in_spacing():
    """140 m gap, ego 100 km/h, preceding 90 km/h, v_user 100 km/h, h = 1.1 s, τ = 0.5 s."""
    rows = follow(CommercialACC(CommercialACCConfig()), kmh_to_mps(100), kmh_to_mps(90), 140.0, kmh_to_mps(100), 120.0)
    order = mode_sequence(rows)
    assert order == [Mode.SPEED, Mode.LINEAR, Mode.SPACING]
    _, r, _, v, _, _ = rows[-1]
    final_error_m = r - (2.0 + 1.1 * v)
    min_margin_m = min(row[1] - (2.0 + 1.1 * row[3]) for row in rows)
    # measured: LINEAR at 26.3 s (R = 67.0 m), SPACING at 70.7 s (R = 30.06 m); final error
    # +0.034 m at 120 s (+0.007 m at 150 s); R − RH never negative (min +0.034 m, the approach is
    # from above), min gap 29.54 m, min a_des −0.17 m/s²
    assert abs(final_error_m) < 0.5
    assert min_margin_m > -2.0
    assert min(row[4] for row in rows) > -0.5


def test_closed_loop_cut_in_parabolic_then_linear_then_spacing():
    """Following at 100 km/h in SPACING; a 90 km/h car cuts in 20 m ahead (12.6 m inside RH)."""
    ctl = CommercialACC(CommercialACCConfig())
    steady = follow(ctl, kmh_to_mps(100), kmh_to_mps(100), 2 + 1.1 * kmh_to_mps(100), kmh_to_mps(100), 1.0)
    assert steady[-1][-1] == Mode.SPACING
    rows = follow(ctl, kmh_to_mps(100), kmh_to_mps(90), 20.0, kmh_to_mps(100), 60.0, target_id=2)
    order = mode_sequence(rows)
    assert order == [Mode.PARABOLIC, Mode.LINEAR, Mode.SPACING]
    # measured: a_des = −5 m/s² until point C at 1.18 s (Ṙ = +0.86 m/s), min gap 18.30 m,
    # SPACING from 14.7 s, final error −0.01 m at 60 s
    assert rows[0][4] == -5.0
    assert min(r for _, r, *_ in rows) == pytest.approx(18.30, abs=0.05)
    assert abs(rows[-1][1] - (2.0 + 1.1 * rows[-1][3])) < 0.5


def test_closed_loop_cut_in_30m_inside_desired_distance():
    """A 95 km/h car appears at R = RH − 30 m = 2.56 m in front of the ego at 100 km/h."""
    ctl = CommercialACC(CommercialACCConfig())
    rh = 2 + 1.1 * kmh_to_mps(100)
    rows = follow(ctl, kmh_to_mps(100), kmh_to_mps(95), rh - 30.0, kmh_to_mps(100), 60.0)
    assert rows[0][-1] == Mode.PARABOLIC
    # measured: min gap 1.99 m (no collision), ends in SPACING, final error −0.05 m
    assert min(r for _, r, *_ in rows) > 1.5
    assert rows[-1][-1] == Mode.SPACING
    assert abs(rows[-1][1] - (2.0 + 1.1 * rows[-1][3])) < 0.5
