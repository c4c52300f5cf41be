"""Degraded modes: radar dropouts, target loss, V2V loss and latency, for every controller.

Pieces at hand-worked numbers first (:mod:`cacc_mpc.controllers.degraded`), then the config
checks, then closed loops in the harness: no collision without V2V or with 500 ms latency
in the paper's braking (μ 0.8 and 0.5), stop-and-go and the wet patch (none of these
controllers collides there with V2V on: tests/test_behaviour.py, docs/degraded_modes.md);
stop-and-go with radar dropouts; the CACC records SPACING_DEGRADED without V2V; commands
always finite and within the config's limits; every change of law bumpless.

Run lengths (measured): the paper braking's smallest gaps fall before 157 s (the leader
brakes at 150 s), so 170 s of it are run; stop-and-go to 70 s (the leader stops at 20 s
and is back at 50 km/h at 59 s); the wet patch to 80 s (the leader brakes at 60–65 s).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np
import pytest

import cacc_mpc
from cacc_mpc import scenarios
from cacc_mpc.channel import ChannelConfig, V2VMessage
from cacc_mpc.controllers import (
    CACCAddOnsConfig,
    CommercialACC,
    CommercialACCConfig,
    CTGConfig,
    Mode,
    Observation,
    PloegConfig,
    controller_config,
)
from cacc_mpc.controllers.degraded import (
    LINK_CONNECTED,
    LINK_LOST,
    LINK_PENDING,
    RADAR_HELD,
    RADAR_LOST,
    RADAR_MEASURED,
    RADAR_NONE,
    DegradedTimeGap,
    RadarHold,
    V2VLink,
)
from cacc_mpc.errors import ConfigError, ConfigTypeError
from cacc_mpc.faults import RadarDropout, V2VOutage
from cacc_mpc.reports.degraded_modes import command_floor_mps2
from cacc_mpc.sensors import RadarConfig

DT_S = 0.01
TAU_S = 0.5
LENGTH_M = 4.1


def obs(time_s, range_m=math.nan, range_rate_mps=math.nan, speed_mps=20.0, msg=None, target_id=0, position_m=0.0):
    return Observation(
        time_s=time_s,
        position_m=position_m,
        speed_mps=speed_mps,
        range_m=range_m,
        range_rate_mps=range_rate_mps,
        target_id=target_id if range_m == range_m else -1,
        preceding_msg=msg,
        set_speed_mps=30.0,
        mu_estimate=0.8,
    )


# --------------------------------------------------------------------------- radar hold


def test_held_range_by_hand():
    # last valid sample at t = 10 s: R₀ = 20 m, Ṙ₀ = −1 m/s, target 3; 0.2 s later the held
    # range is 20 − 0.2 = 19.8 m, Ṙ −1 m/s, target 3
    hold = RadarHold(0.5, 2.0, None)
    assert hold.update(obs(10.0, 20.0, -1.0, target_id=3)) == RADAR_MEASURED
    assert hold.update(obs(10.2)) == RADAR_HELD
    assert (hold.range_m, hold.range_rate_mps, hold.target_id) == (pytest.approx(19.8, abs=1e-12), -1.0, 3)
    assert hold.accel_ceiling_mps2 == math.inf
    held = hold.held_observation(obs(10.2))
    assert (held.range_m, held.range_rate_mps, held.target_id) == (hold.range_m, -1.0, 3)
    assert hold.update(obs(10.5)) == RADAR_HELD and hold.range_m == pytest.approx(19.5, abs=1e-12)
    assert hold.update(obs(10.51)) == RADAR_LOST  # the hold is over
    # a hold never goes below 0 m: R₀ = 0.1 m closing at 1 m/s, 0.3 s later
    hold.update(obs(20.0, 0.1, -1.0))
    hold.update(obs(20.3))
    assert hold.range_m == 0.0


def test_held_range_from_a_fresh_v2v_message_by_hand():
    # message sent at 9.9 s: x = 50 m, v = 20 m/s, a = −1 m/s²; at 10 s dead-reckoned
    # x = 50 + 2 − 0.005 = 51.995 m, v = 19.9 m/s; ego at x = 20 m, v = 18 m/s:
    # R = 51.995 − 4.1 − 20 = 27.895 m, Ṙ = 1.9 m/s (the radar's last Ṙ₀ = 5 would give R₀ + 0.5)
    msg = V2VMessage(0, 9.9, 50.0, 20.0, -1.0, -1.0, LENGTH_M)
    hold = RadarHold(0.5, 2.0, 0.5)
    hold.update(obs(9.9, 30.0, 5.0, speed_mps=18.0))
    assert hold.update(obs(10.0, speed_mps=18.0, position_m=20.0, msg=msg)) == RADAR_HELD
    assert hold.range_m == pytest.approx(27.895, abs=1e-9)
    assert hold.range_rate_mps == pytest.approx(1.9, abs=1e-12)
    # a radar-only hold (max_message_age_s None) ignores the message
    radar_only = RadarHold(0.5, 2.0, None)
    radar_only.update(obs(9.9, 30.0, 5.0))
    radar_only.update(obs(10.0, msg=msg))
    assert radar_only.range_m == pytest.approx(30.5, abs=1e-12)


def test_target_loss_ceiling_schedule_by_hand():
    # hold 0.5 s, coast 2 s, then the ceiling rises at 2.5 m/s³: 0.4 s into the rise it is
    # 1 m/s²; once above 10 m/s² (4 s into the rise) the target is forgotten
    hold = RadarHold(0.5, 2.0, None)
    hold.update(obs(0.0, 30.0, 0.0))
    for t, ceiling in [(0.6, 0.0), (2.0, 0.0), (2.5, 0.0), (2.9, 1.0), (4.5, 5.0)]:
        assert hold.update(obs(t)) == RADAR_LOST
        assert hold.accel_ceiling_mps2 == pytest.approx(ceiling, abs=1e-9), t
    assert hold.update(obs(6.6)) == RADAR_NONE and hold.accel_ceiling_mps2 == math.inf
    assert hold.update(obs(7.0)) == RADAR_NONE
    # at standstill the ceiling stays 0 however long the target is gone
    hold.update(obs(10.0, 2.0, 0.0, speed_mps=0.0))
    assert hold.update(obs(100.0, speed_mps=0.0)) == RADAR_LOST and hold.accel_ceiling_mps2 == 0.0
    # a measurement ends it
    assert hold.update(obs(100.01, 2.0, 0.0, speed_mps=0.0)) == RADAR_MEASURED
    assert hold.accel_ceiling_mps2 == math.inf


def test_zero_hold_and_zero_coast_switch_the_pieces_off():
    hold = RadarHold(0.0, 0.0, None)
    hold.update(obs(0.0, 30.0, 0.0))
    assert hold.update(obs(0.01)) == RADAR_NONE and hold.accel_ceiling_mps2 == math.inf
    assert RadarHold(0.5, 2.0, None).update(obs(0.0)) == RADAR_NONE  # never a target: nothing to hold


# --------------------------------------------------------------------------- V2V link and gap


def test_degraded_time_gap_by_hand():
    # ρ = 0.2 s/s at Δt = 0.01 s: 0.002 s per sample; after 1 s (100 samples) h + 0.2 s
    gap = DegradedTimeGap(0.6, 1.1, 0.2, DT_S)
    for _ in range(100):
        h = gap.update(True)
    assert h == pytest.approx(0.8, abs=1e-12)
    for _ in range(200):  # capped at h_deg
        h = gap.update(True)
    assert h == 1.1
    for _ in range(50):  # back at the same rate
        h = gap.update(False)
    assert h == pytest.approx(1.0, abs=1e-12)
    for _ in range(300):
        h = gap.update(False)
    assert h == 0.6  # exactly the nominal gap again
    assert DegradedTimeGap(1.5, 1.1, 0.2, DT_S).update(True) == 1.5  # h_deg = max(h, degraded)


def test_v2v_link_grace_loss_and_recovery():
    link = V2VLink(0.5, 0.5)
    assert link.update(0.0, None) == LINK_PENDING
    assert link.update(0.5, None) == LINK_PENDING  # no message yet, none overdue
    assert link.update(0.51, None) == LINK_LOST
    msg = V2VMessage(0, 1.0, 0.0, 20.0, 0.0, 0.0, LENGTH_M)
    assert link.update(1.0, msg) == LINK_LOST  # fresh, but a loss ends only after 0.5 s of fresh messages
    for t in np.arange(1.0, 1.5, 0.1):
        assert link.update(float(t), msg._replace(send_time_s=float(t))) == LINK_LOST
    assert link.update(1.5, msg._replace(send_time_s=1.5)) == LINK_CONNECTED
    assert link.update(2.01, msg._replace(send_time_s=1.5)) == LINK_LOST  # 0.51 s old
    # a 500 ms latency: fresh only at the instant of arrival, never for 0.5 s: stays lost
    for k in range(100):
        t = 3.0 + 0.01 * k
        sent = 0.1 * math.floor(round(t / 0.1, 9)) - 0.5
        assert link.update(t, msg._replace(send_time_s=sent)) == LINK_LOST
    # either of two messages is enough (the CACC's Preceding and Leading)
    other = V2VLink(0.5, 0.5)
    assert other.update(0.0, None, msg._replace(send_time_s=0.0)) == LINK_CONNECTED


# --------------------------------------------------------------------------- configs


CONFIGS = [PloegConfig, CTGConfig, CommercialACCConfig, CACCAddOnsConfig]


def _number_fields(cls):
    return [f.name for f in dataclasses.fields(cls) if isinstance(getattr(cls(), f.name), float)]


def _bool_fields(cls):
    return [f.name for f in dataclasses.fields(cls) if isinstance(getattr(cls(), f.name), bool)]


@pytest.mark.parametrize(
    ("cls", "field"), [(cls, name) for cls in CONFIGS for name in _number_fields(cls)], ids=lambda x: str(x)
)
@pytest.mark.parametrize("value", [math.nan, math.inf, -math.inf])
def test_every_number_field_rejects_non_finite_values(cls, field, value):
    with pytest.raises(ConfigError, match=rf"{cls.__name__}\.{field}.*{value!r}"):
        cls(**{field: value})


@pytest.mark.parametrize(
    ("cls", "field"), [(cls, name) for cls in CONFIGS for name in _number_fields(cls)], ids=lambda x: str(x)
)
def test_every_number_field_rejects_a_string(cls, field):
    with pytest.raises(ConfigTypeError, match=rf"{cls.__name__}\.{field}.*'fast'"):
        cls(**{field: "fast"})


@pytest.mark.parametrize(
    ("cls", "field"), [(cls, name) for cls in CONFIGS for name in _bool_fields(cls)], ids=lambda x: str(x)
)
def test_every_flag_rejects_a_string(cls, field):
    with pytest.raises(ConfigTypeError, match=rf"{cls.__name__}\.{field}.*'yes'"):
        cls(**{field: "yes"})


@pytest.mark.parametrize("cls", CONFIGS)
def test_acceleration_limits_must_bracket_zero(cls):
    name = cls.__name__
    with pytest.raises(ConfigError, match=rf"{name}\.accel_min_mps2.*inf"):
        cls(accel_min_mps2=math.inf)
    with pytest.raises(ConfigError, match=rf"{name}\.accel_min_mps2.*2\.0"):
        cls(accel_min_mps2=2.0, accel_max_mps2=-5.0)  # swapped
    with pytest.raises(ConfigError, match=rf"{name}\.accel_max_mps2.*0\.0"):
        cls(accel_max_mps2=0.0)


@pytest.mark.parametrize(
    ("cls", "field", "value"),
    [
        (PloegConfig, "gain_kp_1ps2", 0.0),
        (PloegConfig, "standstill_gap_m", -2.0),
        (PloegConfig, "speed_gain_1ps", 0.0),
        (PloegConfig, "degraded_time_gap_s", 0.0),
        (PloegConfig, "degraded_gain_lambda_1ps", -0.1),
        (PloegConfig, "time_gap_rate_s_per_s", 0.0),
        (PloegConfig, "v2v_recovery_s", -0.5),
        (PloegConfig, "radar_hold_s", -0.5),
        (PloegConfig, "target_lost_coast_s", -1.0),
        (CTGConfig, "gain_lambda_1ps", 0.0),
        (CTGConfig, "radar_hold_s", -0.1),
        (CommercialACCConfig, "target_lost_coast_s", -1.0),
        (CACCAddOnsConfig, "degraded_time_gap_s", -1.1),
        (CACCAddOnsConfig, "time_gap_rate_s_per_s", 0.0),
    ],
)
def test_physical_ranges(cls, field, value):
    with pytest.raises(ConfigError, match=rf"{cls.__name__}\.{field}.*{value!r}"):
        cls(**{field: value})


# --------------------------------------------------------------------------- laws, step by step


def test_ploeg_does_not_accelerate_into_a_stopped_car_on_a_dropout():
    # stopped 2 m behind a stopped car (e = 0), then one sample without target: the held
    # range keeps e = 0, so u stays 0 instead of the speed controller's 0.3·30 → 2 m/s²
    ctl = PloegConfig().build(None)  # type: ignore[arg-type]
    msg = V2VMessage(0, 9.95, 2.0 + LENGTH_M, 0.0, 0.0, 0.0, LENGTH_M)  # its rear bumper 2 m ahead
    assert ctl.step(obs(10.0, 2.0, 0.0, speed_mps=0.0, msg=msg)).accel_mps2 == 0.0
    cmd = ctl.step(obs(10.01, speed_mps=0.0, msg=msg))
    assert (cmd.accel_mps2, cmd.mode) == (0.0, Mode.SPACING_DEGRADED)
    radar_only = ctl.step(obs(10.02, speed_mps=0.0))  # and without the message: R₀ + Ṙ₀·0.02 = 2 m
    assert (radar_only.accel_mps2, radar_only.mode) == (0.0, Mode.SPACING_DEGRADED)


def test_ploeg_fallback_is_bumpless_and_relaxes_to_the_ctg_law():
    # u = 0.5 m/s² from the connected law, then the message is stale: the first fallback
    # command is still 0.5; the offset 0.5 − a_ctg then decays with e^{−Δt/h} per sample
    ctl = PloegConfig().build(None)  # type: ignore[arg-type]
    ctl.accel_cmd_mps2 = 0.5
    stale = V2VMessage(0, 0.0, 100.0, 20.0, 0.0, 0.0, LENGTH_M)
    # v = 20, R = 16 = 2 + 0.7·20, Ṙ = 0; the gap grows by ρΔt = 0.001 s per sample:
    # a_ctg = −0.1·(2 + h·20 − 16)/0.7 (braking: over the nominal h) = −0.002/0.7 at h = 0.701,
    # −0.004/0.7 at h = 0.702
    first = ctl.step(obs(1.0, 16.0, 0.0, msg=stale))
    assert first.accel_mps2 == pytest.approx(0.5, abs=1e-15) and first.mode == Mode.SPACING_DEGRADED
    second = ctl.step(obs(1.01, 16.0, 0.0, msg=stale))
    a1, a2 = -0.002 / 0.7, -0.004 / 0.7
    assert second.accel_mps2 == pytest.approx(a2 + (0.5 - a1) * math.exp(-0.01 / 0.7), abs=1e-12)


def test_acc_target_lost_while_moving_coasts_then_resumes_gently():
    """Follow at 20 m/s (v_user 30 m/s), the target leaves the lane at 1 s (last seen at
    0.99 s): held to 1.49 s, coast (command ≤ 0) to 3.49 s, then the command rises at most at
    2.5 m/s³ to the PI's a_max."""
    ctl = CommercialACC(CommercialACCConfig())
    o = Observation(set_speed_mps=30.0)
    x, v, a, x_prec = 0.0, 20.0, 0.0, 24.0 + LENGTH_M
    rows = []
    for k in range(round(6.0 / DT_S)):
        t = k * DT_S
        o.time_s, o.position_m, o.speed_mps, o.accel_mps2 = t, x, v, a
        if t < 1.0:
            o.range_m, o.range_rate_mps, o.target_id = x_prec - LENGTH_M - x, 20.0 - v, 1
        else:
            o.range_m, o.range_rate_mps, o.target_id = math.nan, math.nan, -1
        cmd = ctl.step(o)
        rows.append((t, cmd.accel_mps2, cmd.mode))
        dec = math.exp(-DT_S / TAU_S)
        x += v * DT_S + 0.5 * cmd.accel_mps2 * DT_S**2 + (a - cmd.accel_mps2) * TAU_S * (DT_S - TAU_S * (1 - dec))
        v += cmd.accel_mps2 * DT_S + (a - cmd.accel_mps2) * TAU_S * (1 - dec)
        a = cmd.accel_mps2 + (a - cmd.accel_mps2) * dec
        x_prec += 20.0 * DT_S
    t, u, mode = (np.array(c) for c in zip(*rows, strict=True))
    assert (mode[(t >= 1.0) & (t < 1.495)] == Mode.SPACING_DEGRADED).all()  # held: spacing on the estimate
    assert (mode[t > 1.495] == Mode.SPEED).all()
    assert (u[(t > 1.495) & (t < 3.495)] <= 0.0).all()
    rise = np.diff(u[t > 3.485])
    assert rise.max() <= 2.5 * DT_S + 1e-9
    assert u[-1] == 2.0  # back to the PI's full acceleration towards 30 m/s


# --------------------------------------------------------------------------- closed loops

OFF = ChannelConfig(enabled=False)
LATENCY_500MS = ChannelConfig(latency_mean_s=0.5, latency_min_s=0.5, latency_max_s=0.5, latency_std_s=0.0)
FAULTS = {"v2v_off": {"channel": OFF}, "latency_500ms": {"channel": LATENCY_500MS}}
SCENARIOS = {
    "braking_mu0.8": lambda c, **kw: scenarios.paper_braking(0.8, c, duration_s=170.0, **kw),
    "braking_mu0.5": lambda c, **kw: scenarios.paper_braking(0.5, c, duration_s=170.0, **kw),
    "stop_and_go": lambda c, **kw: scenarios.stop_and_go(c, duration_s=70.0, **kw),
    "wet_patch": lambda c, **kw: scenarios.wet_patch(c, duration_s=80.0, **kw),
}
CONTROLLERS = ["ploeg", "cacc", "acc", "ctg", "mpc"]
DROPOUTS = {"dropout_0.1%": 0.001, "dropout_1%": 0.01}


@functools.cache
def run(controller, scenario, fault):
    kwargs = FAULTS[fault] if fault in FAULTS else {"radar": RadarConfig(dropout_probability=DROPOUTS[fault])}
    return cacc_mpc.simulate(SCENARIOS[scenario](controller, **kwargs))


def commands_within_limits(result, controller):
    config = controller_config(controller)
    ran = np.isfinite(result.speed_mps[1])
    cmd = result.accel_cmd_mps2[1:, ran]
    assert np.isfinite(cmd).all()
    # the MPC may brake beyond accel_min_mps2 in an emergency, to emergency_accel_min_mps2
    lowest = command_floor_mps2(config, result.mu_estimate[1:, ran], float(result.time_s[1] - result.time_s[0]))
    assert (cmd >= lowest - 1e-12).all() and (cmd <= config.accel_max_mps2 + 1e-12).all()  # type: ignore[attr-defined]
    assert np.isin(result.mode[1:, ran], [int(m) for m in Mode if m != Mode.IMPOSED]).all()


def positive_commands_into_a_stopped_car(result):
    """Samples where the car ahead stands (< 0.01 m/s, not starting: acceleration ≤ 0.01 m/s²),
    the gap is < 10 m and the command > 0.1 m/s². A car ahead that is pulling away is no
    stopped car: the MPC, previewing its plan, starts within the same 0.1 s (measured)."""
    stopped_ahead = (result.speed_mps[:-1] < 0.01) & (result.accel_mps2[:-1] <= 0.01)
    close = result.gap_m[1:] < 10.0
    return int(np.sum(stopped_ahead & close & (result.accel_cmd_mps2[1:] > 0.1)))


@pytest.mark.parametrize("fault", list(FAULTS))
@pytest.mark.parametrize("scenario", list(SCENARIOS))
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_no_collision_without_v2v_or_with_500ms_latency(controller, scenario, fault):
    result = run(controller, scenario, fault)
    assert not result.collided, result.collisions
    commands_within_limits(result, controller)
    # the connected laws say they run without V2V (after the first second: a first message
    # may arrive within the start grace). The MPC samples at 10 Hz: in phase with the
    # broadcasts a 500 ms old message is at its age limit (≤ 0.5 s) and counts as fresh.
    if controller in ("ploeg", "cacc") or (controller, fault) == ("mpc", "v2v_off"):
        late = result.time_s > 1.0
        assert (result.mode[1:, late] != Mode.SPACING).all() and (result.mode[1:, late] != Mode.MPC).all()


@pytest.mark.parametrize("fault", list(DROPOUTS))
@pytest.mark.parametrize("controller", CONTROLLERS)
def test_stop_and_go_with_radar_dropouts(controller, fault):
    result = run(controller, "stop_and_go", fault)
    assert not result.collided, result.collisions
    commands_within_limits(result, controller)
    assert (result.mode[1:] == Mode.SPACING_DEGRADED).any()  # the hold says so
    assert positive_commands_into_a_stopped_car(result) == 0


def test_the_probe_cases_before_the_fix():
    """The reported cases, one by one: Ploeg's +2 m/s² into the stopped car after a single
    10 ms dropout, and the CACC's collision with 1 % dropouts."""
    ploeg = run("ploeg", "stop_and_go", "dropout_0.1%")
    assert (np.isnan(ploeg.gap_m[1:]) | (ploeg.gap_m[1:] > 1.5)).all()
    assert positive_commands_into_a_stopped_car(ploeg) == 0
    cacc = run("cacc", "stop_and_go", "dropout_1%")
    assert np.nanmin(cacc.gap_m[1:]) > 1.5


def test_cacc_without_v2v_is_the_acc_at_the_degraded_gap_and_says_so():
    result = run("cacc", "braking_mu0.8", "v2v_off")
    assert Mode.SPACING not in result.mode[1:]
    assert (result.mode[1:] == Mode.SPACING_DEGRADED).any()
    k = round(149.0 / result.step_s)  # steady following at the ACC's h = 1.1 s before the braking
    np.testing.assert_allclose(result.gap_m[1:, k], 2.0 + 1.1 * result.speed_mps[1:, k], atol=0.5)
    np.testing.assert_allclose(result["time_gap_mod_s"][1:, k], 1.1)


@pytest.mark.parametrize("controller", ["cacc", "ploeg"])
def test_v2v_outage_changes_the_gap_at_the_rate_limit_and_back_bumplessly(controller):
    # car 1 hears nothing from 5 s to 15 s in steady following at 80 km/h: degraded once the
    # last message sent before 5 s (at the leader's last broadcast instant, 4.9–5.0 s with its
    # random phase) is older than 0.5 s, connected again 0.5 s after the first fresh one
    sc = scenarios.paper_oscillation(
        controller=controller, n_vehicles=3, duration_s=30.0, faults=(V2VOutage(0, 5.0, 15.0, receiver=1),)
    )
    result = cacc_mpc.simulate(sc)
    t, mode, u = result.time_s, result.mode[1], result.accel_cmd_mps2[1]
    last_send_s = np.nanmax((t - result.msg_age_s[1])[t < 5.3])
    assert 4.9 - 1e-9 <= last_send_s < 5.0
    degraded_from_s = last_send_s + 0.5
    assert (mode[(t > degraded_from_s + 0.015) & (t < 15.0)] == Mode.SPACING_DEGRADED).all()
    assert (mode[(t > 5.0) & (t < degraded_from_s - 1e-6)] == Mode.SPACING).all()
    assert (mode[t > 15.7] == Mode.SPACING).all()
    jerk = np.abs(np.diff(u)) / result.step_s
    assert jerk.max() < 0.6  # measured 0.14 (CACC) and 0.49 m/s³ (Ploeg): no step anywhere
    assert u.min() > -0.35  # measured −0.12 and −0.31 m/s²: the gap opens without hard braking
    assert not result.collided
    if controller == "cacc":
        h = result["time_gap_mod_s"][1]
        assert np.abs(np.diff(h)).max() <= 0.1 * result.step_s + 1e-12  # ρ = 0.1 s/s
        assert h[round(10.0 / result.step_s)] == pytest.approx(0.6 + 0.1 * (10.0 - degraded_from_s), abs=0.02)


@pytest.mark.parametrize("controller", ["ploeg", "cacc", "acc", "ctg"])
def test_long_radar_dropout_at_standstill_does_not_drive_off(controller):
    # car 1's radar is blind from 35 s to 55 s while it stands behind the stopped leader
    # (the lag-free leader: stopped from 26.9 s, drives off at 50 s): no drive-off without a target
    sc = scenarios.stop_and_go(controller, duration_s=70.0, faults=(RadarDropout(1, 35.0, 55.0),), leader_lag_s=None)
    result = cacc_mpc.simulate(sc)
    blind = (result.time_s >= 35.0) & (result.time_s < 55.0)
    assert (result.accel_cmd_mps2[1, blind] <= 0.0).all()
    speed = result.speed_mps[1, blind]
    assert speed.max() < 0.05 and (np.diff(speed) <= 1e-12).all()  # creeping to a stop at most
    assert not result.collided


@pytest.mark.parametrize("controller", ["ploeg", "cacc"])
def test_long_radar_dropout_while_braking_is_carried_by_v2v(controller):
    # car 1's radar is blind from 25 s on, mid-way through the leader's braking to a stop
    # (20 s to 26.9 s): V2V carries the track, braking only; car 1 stops behind the leader
    sc = scenarios.stop_and_go(controller, duration_s=45.0, faults=(RadarDropout(1, 25.0, 46.0),))
    result = cacc_mpc.simulate(sc)
    assert not result.collided
    blind = result.time_s >= 25.5  # to the end of the run (the window is [25 s, 45 s))
    assert (result.accel_cmd_mps2[1, blind] <= 0.0).all()
    assert (result.mode[1, blind & (result.speed_mps[1] > 0.1)] == Mode.SPACING_DEGRADED).all()
    assert result.gap_m[1, -1] > 1.0


@pytest.mark.parametrize("controller", ["cacc", "ploeg"])
@pytest.mark.parametrize("outage_start_s", [15.0, 18.0, 20.0, 21.0])
def test_v2v_outage_while_braking_to_a_stop_is_no_worse_than_no_v2v(controller, outage_start_s):
    # the leader brakes to a stop at 20 s; losing V2V around then must not collide when the
    # same car with V2V off from the start stands behind it (both keep about d_min = 2 m)
    from cacc_mpc.faults import V2VOutage

    lost = cacc_mpc.simulate(
        scenarios.stop_and_go(controller=controller, faults=(V2VOutage(0, outage_start_s, outage_start_s + 12.0),))
    )
    off = cacc_mpc.simulate(scenarios.stop_and_go(controller=controller, channel=ChannelConfig(enabled=False)))
    assert not off.collided and not lost.collided
    assert np.nanmin(lost.gap_m[1:]) > 1.5


def test_the_command_floor_is_the_authority_whatever_the_grip_estimate():
    # the MPC's full braking commands its emergency authority −9.81 m/s² and lets the tyres
    # limit it (an AEB's 1 g): μ̂ falling from 0.8 to 0.3 does not raise its floor; a law
    # without an emergency stage keeps its accel_min_mps2
    mpc, cacc = controller_config("mpc"), controller_config("cacc")
    mu_hat = np.array([[0.8] * 3 + [0.3] * 12])
    assert command_floor_mps2(mpc, mu_hat, 0.01) == -9.81
    assert command_floor_mps2(cacc, mu_hat, 0.01) == cacc.accel_min_mps2
