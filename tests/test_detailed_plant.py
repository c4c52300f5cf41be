"""The detailed plant against hand-worked physics: coast-down, full braking, full throttle,
the traction limit, the a_des step response, the shift schedule, standstill, the identified
lag and the config checks. Expected values are computed here from the config's numbers and
the textbook formulas, not from the plant's code."""

from __future__ import annotations

import math
import pickle

import numpy as np
import pytest

import cacc_mpc
from cacc_mpc import scenarios
from cacc_mpc.constants import GRAVITY_MPS2, kmh_to_mps
from cacc_mpc.errors import ConfigError, ConfigTypeError
from cacc_mpc.plants import (
    DetailedPlantConfig,
    LagPlantConfig,
    PlantGroups,
    available_plants,
    identify_lag,
    plant_config,
    step_response,
)
from cacc_mpc.plants.detailed import desired_gears
from cacc_mpc.plants.identification import simulate_lag

DT = 0.01
CFG = DetailedPlantConfig()


def _bank(speeds, accel=0.0, config=CFG):
    v = np.array(speeds, dtype=float)
    a = np.full(v.size, float(accel))
    bank = DetailedPlantConfig.build_bank([config] * v.size, DT, v, a)
    return bank, np.zeros(v.size), v, a


def _rpm(config, gear, speed_mps):
    """n = v i_g i_f / r · 60/2π [rpm], locked converter."""
    return speed_mps * config.gear_ratios[gear - 1] * config.final_drive_ratio / config.wheel_radius_m * 30 / math.pi


def _equivalent_mass(config, gear):
    """m + 4 J_w/r² + J_e (i_g i_f)²/r² (Gillespie 1992, eq. 2-9)."""
    r = config.wheel_radius_m
    overall = config.gear_ratios[gear - 1] * config.final_drive_ratio
    return config.mass_kg + 4 * config.wheel_inertia_kgm2 / r**2 + config.engine_inertia_kgm2 * overall**2 / r**2


# ----------------------------------------------------------------------------- physics
def test_coast_down_deceleration_matches_resistances():
    # Both pedals 0 from 105 km/h; read the state when it passes 100 km/h (6th gear).
    # Hand-worked at 27.78 m/s: drag ½·1.225·0.37·2.2·27.78² = 384.6 N, rolling
    # 0.012·1550·9.81 = 182.5 N, engine at 2 092 rpm drags 41.7 Nm → 41.7·0.686·3.68/(0.9·0.32)
    # = 365.5 N at the wheels; m_eq = 1550 + 35.2 + 12.4 = 1597.6 kg → a = −0.584 m/s².
    bank, x, v, a = _bank([kmh_to_mps(105.0)])
    zero, mu = np.zeros(1), np.full(1, 0.8)
    while v[0] > kmh_to_mps(100.0):
        _, _, gear = bank.step_pedals(x, v, a, zero, zero, mu)
    g = int(gear[0])
    assert g == 6
    c = CFG
    n = _rpm(c, g, v[0])
    drag_nm = np.interp(n, c.engine_speed_table_rpm, c.drag_torque_nm)
    overall = c.gear_ratios[g - 1] * c.final_drive_ratio
    force = (
        0.5 * c.air_density_kgpm3 * c.drag_coefficient * c.frontal_area_m2 * v[0] ** 2
        + c.rolling_resistance * c.mass_kg * GRAVITY_MPS2
        + drag_nm * overall / (c.driveline_efficiency * c.wheel_radius_m)  # power flows back: ÷η
    )
    expected = -force / _equivalent_mass(c, g)
    assert expected == pytest.approx(-0.584, abs=0.005)
    assert a[0] == pytest.approx(expected, rel=0.05)


@pytest.mark.parametrize("mu", [0.8, 0.5])
def test_full_braking_mean_deceleration_is_mu_g(mu):
    # a_des = −10 from 100 km/h: ABS holds both axles at their peak, |F_x| = μ m g in total;
    # with the brake's dead time and build-up the mean deceleration v0/t_stop is close to μg.
    bank, x, v, a = _bank([kmh_to_mps(100.0)])
    v0, t, peak = v[0], 0.0, 0.0
    while v[0] > 0.0:
        bank.step(x, v, a, np.full(1, -10.0), np.full(1, mu))
        t += DT
        peak = min(peak, a[0])
    assert v0 / t == pytest.approx(mu * GRAVITY_MPS2, rel=0.10)
    # never more than the tyres plus drag and rolling resistance at v0 can give
    c = CFG
    resist = 0.5 * c.air_density_kgpm3 * c.drag_coefficient * c.frontal_area_m2 * v0**2
    resist += c.rolling_resistance * c.mass_kg * GRAVITY_MPS2
    assert -peak <= (mu * c.mass_kg * GRAVITY_MPS2 + resist) / c.mass_kg + 1e-9
    assert x[0] == pytest.approx(v0**2 / (2 * mu * GRAVITY_MPS2), rel=0.15)


def test_full_throttle_zero_to_100_kmh_within_published_range():
    # Published: Motor Trend's instrumented test of the 2012 Beetle 2.5 l six-speed automatic
    # (2011), 0–60 mph in 8.8 s, i.e. about 9.2 s to 100 km/h; with 160 kg of passengers
    # instead of a test driver the car is ≈5 % heavier. Accept 8.8–10.5 s.
    bank, x, v, a = _bank([0.0])
    t, shifts, last = 0.0, [], 1.0
    while v[0] < kmh_to_mps(100.0) and t < 20.0:
        _, _, gear = bank.step_pedals(x, v, a, np.ones(1), np.zeros(1), np.full(1, 0.8))
        t += DT
        if gear[0] != last:
            shifts.append((last, gear[0], v[0]))
            last = gear[0]
    assert 8.8 <= t <= 10.5
    # full-load upshifts near the rated-power speed, never past the red line
    for g_from, g_to, speed in shifts:
        assert g_to == g_from + 1
        assert 5000.0 <= _rpm(CFG, int(g_from), speed) <= CFG.redline_rpm
    # through the lower-level controller (a_des far above what the car can do) the same
    bank, x, v, a = _bank([0.0])
    t_ctrl = 0.0
    while v[0] < kmh_to_mps(100.0) and t_ctrl < 20.0:
        _, brake, _ = bank.step(x, v, a, np.full(1, 10.0), np.full(1, 0.8))
        t_ctrl += DT
        assert brake[0] == 0.0
    assert t_ctrl == pytest.approx(t, abs=0.3)


def test_front_wheel_drive_launch_is_traction_limited_on_a_slippery_road():
    # μ = 0.3, full throttle from rest: the driven front axle slides at its peak μ F_zf with
    # F_zf = m g l_r/L − m a h/L; the rear wheels still roll (their inertia J_r = 2J_w/r²):
    # (m + J_r) a = μ (m g f − m a h/L) − c_r m g  →  a = (μ f − c_r) m g / (m + J_r + μ m h/L).
    c = CFG
    bank, x, v, a = _bank([0.0])
    for _ in range(150):
        bank.step_pedals(x, v, a, np.ones(1), np.zeros(1), np.full(1, 0.3))
    m, g = c.mass_kg, GRAVITY_MPS2
    j_rear = 2 * c.wheel_inertia_kgm2 / c.wheel_radius_m**2
    expected = (0.3 * c.front_axle_load_fraction - c.rolling_resistance) * m * g
    expected /= m + j_rear + 0.3 * m * c.cg_height_m / c.wheelbase_m
    drag = 0.5 * c.air_density_kgpm3 * c.drag_coefficient * c.frontal_area_m2 * v[0] ** 2
    assert a[0] == pytest.approx(expected - drag / (m + j_rear), rel=0.02)


# ----------------------------------------------------------------------------- lower level
def test_step_response_rise_time_and_no_pedal_overlap():
    # +1 m/s² at 80 km/h: 63 % of the step between 0.2 s and 1.0 s, settles at the command
    r = step_response(CFG, speed_mps=kmh_to_mps(80.0), step_mps2=1.0, duration_s=5.0)
    after = r.time_s >= 0.0
    t63 = r.time_s[after][np.argmax(r.accel_mps2[after] >= 0.632)]
    assert 0.2 <= t63 <= 1.0
    assert r.accel_mps2[r.time_s > 3.0] == pytest.approx(1.0, abs=0.02)
    gas, brake = r.signals["gas_pedal"][:-1], r.signals["brake_pedal"][:-1]
    assert not ((gas > 0.0) & (brake > 0.0)).any()
    assert ((gas >= 0.0) & (gas <= 1.0) & (brake >= 0.0) & (brake <= 1.0)).all()


def test_pedals_never_overlap_on_a_rich_command():
    # random a_des steps in [−6, 2.5] m/s² held 0.3–3 s, on dry and wet roads, 80 s
    rng = np.random.default_rng(7)
    bank, x, v, a = _bank([kmh_to_mps(90.0), kmh_to_mps(50.0)])
    mu = np.array([0.8, 0.5])
    cmd, hold = np.zeros(2), 0
    for _ in range(8000):
        if hold <= 0:
            cmd = rng.uniform(-6.0, 2.5, 2)
            cmd[v < 5.0] = np.abs(cmd[v < 5.0])  # drive away again once slow
            hold = int(rng.integers(30, 300))
        hold -= 1
        gas, brake, gear = bank.step(x, v, a, cmd, mu)
        assert not ((gas > 0.0) & (brake > 0.0)).any()
        assert ((gear >= 1) & (gear <= 6)).all() and (v >= 0.0).all()


def test_steady_cruise_starts_without_a_lurch():
    # 27.8 m/s in steady cruise, and a car already accelerating at 0.5 m/s², held commands
    bank, x, v, a = _bank([27.8, 27.8, 15.0])
    a[:] = 0.0, 0.0, 0.5
    bank = DetailedPlantConfig.build_bank([CFG] * 3, DT, v, a)
    gear0 = bank.gear.copy()
    for _ in range(1000):
        bank.step(x, v, a, np.array([0.0, 0.0, 0.5]), np.full(3, 0.8))
        assert abs(a[0]) < 1e-6 and abs(a[2] - 0.5) < 0.02
    assert v[0] == pytest.approx(27.8, abs=1e-6)
    assert bank.gear[0] == gear0[0] == 6


@pytest.mark.parametrize("a_des", [0.0, -1.0, -5.0])
def test_a_stopped_car_stays_stopped(a_des):
    # a_des ≤ 0 at standstill, also 5 % uphill: the brakes hold, no creep and no roll-back
    config = CFG.replace(road_grade=0.05)
    bank, x, v, a = _bank([0.0, 0.0], config=config)
    bank = DetailedPlantConfig.build_bank([CFG, config], DT, v, a)
    for _ in range(1000):
        gas, brake, _ = bank.step(x, v, a, np.full(2, a_des), np.full(2, 0.8))
        assert (v == 0.0).all() and (x == 0.0).all() and (a == 0.0).all() and (gas == 0.0).all()
        assert (brake > 0.0).all()
    for _ in range(300):  # then it drives away forward
        bank.step(x, v, a, np.full(2, 1.0), np.full(2, 0.8))
    assert (v > 1.0).all() and (x > 0.0).all()


def test_braking_to_a_stop_never_goes_back():
    bank, x, v, a = _bank([10.0])
    last = 0.0
    for _ in range(600):
        bank.step(x, v, a, np.full(1, -3.0), np.full(1, 0.8))
        assert v[0] >= 0.0 and x[0] >= last
        last = x[0]
    assert v[0] == 0.0 and a[0] == 0.0
    # stopping distance of a ≈ −3 m/s² stop from 10 m/s, v²/2a = 16.7 m plus the brake's delay
    assert 16.0 < x[0] < 19.5


# ----------------------------------------------------------------------------- gearbox
def _ramp_shifts(a_des, v_from, v_to, seconds=120.0):
    """Shifts on a dynamometer: the speed imposed as a slow ramp, the controller running."""
    n = round(seconds / DT)
    bank, x, v, a = _bank([v_from])
    speeds = np.linspace(v_from, v_to, n)
    gears = np.empty(n)
    for k in range(n):
        v[0] = speeds[k]
        gears[k] = bank.step(x, v, a, np.full(1, a_des), np.full(1, 0.8))[2][0]
    change = np.flatnonzero(np.diff(gears)) + 1
    return [(gears[k - 1], gears[k], speeds[k]) for k in change]


@pytest.fixture(scope="module")
def shift_speeds():
    """{a_des: (upshifts, downshifts)} on slow speed ramps 0.5 → 45 m/s and back."""
    out = {}
    for a_des in (0.0, 0.8):
        out[a_des] = (_ramp_shifts(a_des, 0.5, 45.0), _ramp_shifts(a_des, 45.0, 0.5))
    return out


def test_shift_speeds_are_sensible(shift_speeds):
    c = CFG
    for a_des, (ups, downs) in shift_speeds.items():
        # one gear at a time from 1st; at a_des = 0.8 m/s² the top gears cannot carry the
        # demand below 45 m/s (e.g. 5th at 45 m/s: 240 Nm·0.859·3.68·0.9/0.32 = 2 133 N
        # against 1 550·0.8 + 1 190 = 2 430 N), so the ramp ends in 4th
        assert [(u[0], u[1]) for u in ups] == [(g, g + 1) for g in range(1, len(ups) + 1)]
        assert len(ups) == (5 if a_des == 0.0 else 3)
        assert [d[0] for d in downs] == sorted((d[0] for d in downs), reverse=True)
        assert downs[-1][1] == 1
        for g_from, g_to, speed in ups + downs:
            for g in (int(g_from), int(g_to)):  # engine speed before and after the shift
                assert c.idle_speed_rpm <= _rpm(c, g, speed) <= c.redline_rpm
        up_speed = {int(u[0]): u[2] for u in ups}
        down_speed = {int(d[1]): d[2] for d in downs if d[0] == d[1] + 1}
        for g, s in down_speed.items():  # hysteresis: back down well below the upshift
            assert s < up_speed[g] - 1.0
        # light load: the economy schedule upshifts below 2 600 rpm; more load, later upshifts
        if a_des == 0.0:
            assert all(_rpm(c, int(u[0]), u[2]) < 2600.0 for u in ups)
    light = {int(u[0]): u[2] for u in shift_speeds[0.0][0]}
    loaded = {int(u[0]): u[2] for u in shift_speeds[0.8][0]}
    assert all(loaded[g] > light[g] for g in loaded)


def test_no_gear_hunting_at_constant_speed(shift_speeds):
    # 10 to 40 m/s every 1 m/s approached from below, and the a_des = 0 shift speeds (the
    # first ramp speed that shifted and 0.01 m/s short of it) approached from below and from
    # above; each speed then held for 60 s (dynamometer) with a_des = 0 and the controller on.
    ups, downs = shift_speeds[0.0]
    thresholds = np.array([s for *_, s in ups + downs])
    at = np.concatenate([thresholds, thresholds - 0.01])
    targets = np.concatenate([np.arange(10.0, 40.01, 1.0), at, at])
    start = np.concatenate([np.arange(10.0, 40.01, 1.0) - 1.0, at - 1.0, at + 1.0])
    bank, x, v, a = _bank(start)
    cmd, mu = np.zeros(targets.size), np.full(targets.size, 0.8)
    for k in range(200):  # approach over 2 s
        v[:] = start + (targets - start) * (k + 1) / 200
        bank.step(x, v, a, cmd, mu)
    held = bank.gear.copy()
    for _ in range(6000):
        v[:] = targets
        gear = bank.step(x, v, a, cmd, mu)[2]
        assert (gear == held).all(), targets[gear != held]


@pytest.mark.parametrize("changes", [{}, {"downshift_max_rpm": 4000.0}, {"upshift_reserve": 0.5}])
def test_shift_schedule_never_calls_for_the_shift_back(changes):
    # on a dense (speed, demanded force) grid, from every gear: after the shift the rule
    # applied again at the same point asks for no shift in the opposite direction
    config = CFG.replace(**changes)
    speed = np.repeat(np.linspace(0.0, 70.0, 351), 61)
    demand = np.tile(np.linspace(0.0, 12000.0, 61), 351)
    up, down = desired_gears(config, speed, demand)

    def target(g):
        return np.where(g < up, g + 1, np.where(g > down, down, g))

    for g in range(1, 7):
        first = target(np.full(speed.size, g))
        second = target(first)
        assert not ((first > g) & (second < first)).any() and not ((first < g) & (second > first)).any()
    assert ((up >= 1) & (up <= 6) & (down >= up)).all()


def test_a_car_without_brakes_on_an_uphill_does_not_roll_back():
    # 8 % uphill, both pedals released: coasting up it stops and then stays (no reversing)
    config = CFG.replace(road_grade=0.08)
    bank = DetailedPlantConfig.build_bank([config, config], DT, np.array([3.0, 0.0]), np.zeros(2))
    x, v, a = np.zeros(2), np.array([3.0, 0.0]), np.zeros(2)
    last = x.copy()
    for _ in range(500):
        bank.step_pedals(x, v, a, np.zeros(2), np.zeros(2), np.full(2, 0.8))
        assert (v >= 0.0).all() and (x >= last).all() and (a >= -GRAVITY_MPS2).all()
        last = x.copy()
    assert (v == 0.0).all() and x[1] == 0.0 and 0.0 < x[0] < 3.0**2 / (2 * GRAVITY_MPS2 * 0.07)


# ----------------------------------------------------------------------------- identification
def test_identify_lag_recovers_known_lags():
    # the lag plant's own step response: exactly τ = 0.5 s
    r = step_response(LagPlantConfig(lag_s=0.5))
    assert identify_lag(r.time_s, r.accel_cmd_mps2, r.accel_mps2).lag_s == pytest.approx(0.5, abs=1e-6)
    # closed form a = 1 − exp(−(t − θ)/τ) for t ≥ θ, τ = 0.3 s, θ = 0.12 s
    t = np.arange(-100, 500) * DT
    u = (t >= 0.0).astype(float)
    meas = np.where(t >= 0.12, 1.0 - np.exp(-(t - 0.12) / 0.3), 0.0)
    fit = identify_lag(t, u, meas, fit_dead_time=True)
    assert fit.lag_s == pytest.approx(0.3, abs=0.005) and fit.dead_time_s == pytest.approx(0.12, abs=0.005)
    assert fit.rms_error_mps2 < 1e-3
    np.testing.assert_allclose(simulate_lag(t, u, 0.3, 0.12), meas, atol=1e-9)
    with pytest.raises(ConfigError, match="increasing"):
        identify_lag(t[::-1], u, meas)
    with pytest.raises(ConfigError, match="one length"):
        identify_lag(t, u[:-1], meas)


def test_default_lag_is_the_identified_lag():
    r = step_response(CFG, speed_mps=kmh_to_mps(80.0), step_mps2=1.0)
    fit = identify_lag(r.time_s, r.accel_cmd_mps2, r.accel_mps2)
    assert fit.lag_s == pytest.approx(CFG.lag_s, rel=0.10)


# ----------------------------------------------------------------------------- interface, config
def test_registered_and_usable_through_the_plant_interface():
    assert "detailed" in available_plants()
    config = plant_config("detailed", passenger_mass_kg=80.0)
    assert isinstance(config, DetailedPlantConfig) and config.mass_kg == pytest.approx(1470.0)
    assert DetailedPlantConfig.recorded_signals == ("gas_pedal", "brake_pedal", "gear")
    assert pickle.loads(pickle.dumps(config)) == config
    # mixed with the lag plant, the signals are NaN for the lag followers
    groups = PlantGroups([CFG, LagPlantConfig(), CFG], DT, np.full(3, 20.0), np.zeros(3))
    x, v, a = np.zeros(3), np.full(3, 20.0), np.zeros(3)
    signals = groups.step(x, v, a, np.full(3, 0.5), np.full(3, 0.8))
    assert np.isnan(signals["gear"][1]) and signals["gear"][0] == signals["gear"][2] >= 1
    assert signals["gas_pedal"][0] > 0.0 and v[0] > 20.0


def test_paper_braking_runs_on_the_detailed_plant():
    # the whole run: approach, then the leader's 4.5 m/s² braking at t = 150 s on a wet road
    result = cacc_mpc.simulate(scenarios.paper_braking(mu=0.5, controller="cacc", plant="detailed"))
    assert not result.collided
    gas, brake = result["gas_pedal"][1:], result["brake_pedal"][1:]
    ok = ~np.isnan(gas)
    assert ok.any() and not ((gas[ok] > 0) & (brake[ok] > 0)).any()
    assert np.nanmax(brake) > 0.3 and set(np.unique(result["gear"][1:][ok])) <= {1.0, 2.0, 3.0, 4.0, 5.0, 6.0}


@pytest.mark.parametrize(
    ("field", "value", "error"),
    [
        ("curb_mass_kg", -1.0, ConfigError),
        ("drag_coefficient", 0.0, ConfigError),
        ("frontal_area_m2", "2.2", ConfigTypeError),
        ("driveline_efficiency", 1.2, ConfigError),
        ("road_grade", 0.5, ConfigError),
        ("brake_dead_time_s", math.nan, ConfigError),
        ("gear_ratios", (4.1, 2.4, 2.4), ConfigError),
        ("gear_ratios", 4.1, ConfigTypeError),
        ("full_load_torque_nm", (100.0, 200.0), ConfigError),
        ("engine_speed_table_rpm", tuple(reversed(CFG.engine_speed_table_rpm)), ConfigError),
        ("stall_speed_rpm", 7000.0, ConfigError),
        ("upshift_rpm_light", 1000.0, ConfigError),
        ("upshift_reserve", 0.99, ConfigError),
        ("tyre_shape_factor", 2.5, ConfigError),
        ("hold_brake_pedal", 1.5, ConfigError),
        ("lag_s", 0.0, ConfigError),
    ],
)
def test_bad_config_values_are_rejected_naming_the_field(field, value, error):
    with pytest.raises(error, match=field):
        DetailedPlantConfig(**{field: value})


def test_unknown_field_and_bad_bank_input_are_rejected():
    with pytest.raises(ConfigError, match="no_such_field"):
        plant_config("detailed", no_such_field=1.0)
    with pytest.raises(ConfigError, match="speed_mps"):
        DetailedPlantConfig.build_bank([CFG], DT, np.array([-1.0]), np.zeros(1))
    with pytest.raises(ConfigTypeError):
        DetailedPlantConfig.build_bank([LagPlantConfig()], DT, np.zeros(1), np.zeros(1))
