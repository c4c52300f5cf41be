"""The radar target's Kalman filter (cacc_mpc.controllers.lead_estimator), by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cacc_mpc.controllers.lead_estimator import (
    RANGE_NOISE_FLOOR_M,
    RANGE_RATE_NOISE_FLOOR_MPS,
    LeadEstimator,
)
from cacc_mpc.errors import ConfigError
from cacc_mpc.sensors import RadarConfig

T = 0.1


def test_a_constant_acceleration_lead_is_tracked_exactly_after_convergence():
    # lead at 25 m/s braking at −3 m/s², ego at a constant 20 m/s, gap 30 m at t = 0; exact
    # readings: R(t) = 30 + 5 t − 1.5 t², v + Ṙ = 25 − 3 t. The model is the lead's motion
    # (constant acceleration) and the ego's displacement is exact (constant speed), so after
    # the prior's influence has died out (4 s) the estimate is the truth to rounding
    kf = LeadEstimator(0.1, 0.2, jerk_psd_m2ps5=1.0)
    for k in range(41):
        t = k * T
        est = kf.step(t, 7, 30.0 + 5.0 * t - 1.5 * t * t, 25.0 - 3.0 * t, 20.0)
    t = 4.0
    assert est.accel_mps2 == pytest.approx(-3.0, abs=1e-3)
    assert est.speed_mps == pytest.approx(25.0 - 3.0 * t, abs=1e-4)
    assert est.gap_m == pytest.approx(30.0 + 5.0 * t - 1.5 * t * t, abs=1e-4)
    assert est.n_updates == 41


def test_the_speed_variance_of_a_static_lead_shrinks_as_one_over_n():
    # no jerk and an acceleration known to be 0 (σ_a0 = 0): the filter estimates a constant
    # speed from n readings of std σ, P_n = σ²/n (the mean of n readings; the first reading
    # starts the track with variance σ²)
    sigma = 0.2
    kf = LeadEstimator(0.1, sigma, jerk_psd_m2ps5=0.0, initial_accel_std_mps2=0.0)
    rng = np.random.default_rng(3)
    readings = 27.0 + rng.normal(0.0, sigma, 50)
    for n, z in enumerate(readings, 1):
        kf.step(n * T, 1, math.nan, float(z))
        assert kf.p[1][1] == pytest.approx(sigma**2 / n, rel=1e-12)
        assert kf.x[1] == pytest.approx(float(readings[:n].mean()), rel=1e-12)
    assert kf.estimate.accel_var_m2ps4 == 0.0


def test_the_acceleration_variance_of_a_static_lead_is_the_least_squares_slopes():
    # no jerk and a diffuse prior on the acceleration: the filter is the least-squares line
    # through the n speed readings, Var(slope) = σ²/Σ(t − t̄)² = 12 σ² / (T² n (n² − 1))
    sigma = 0.2
    kf = LeadEstimator(0.1, sigma, jerk_psd_m2ps5=0.0, initial_accel_std_mps2=1e5)
    for n in range(1, 31):
        est = kf.step(n * T, 1, math.nan, 27.0)
        if n >= 3:
            assert est.accel_var_m2ps4 == pytest.approx(12.0 * sigma**2 / (T * T * n * (n * n - 1)), rel=1e-6)


def test_a_target_change_starts_a_new_track():
    kf = LeadEstimator(0.1, 0.05)
    for k in range(30):  # braking at −4 m/s²: the track learns it
        est = kf.step(k * T, 1, math.nan, 30.0 - 4.0 * k * T)
    assert est.accel_mps2 == pytest.approx(-4.0, abs=0.05)
    # a car cuts in, 3 m/s slower: a jump of v + Ṙ, no braking; the new track starts at the
    # reading with the prior's acceleration 0 and variance σ_a0² = 25
    est = kf.step(3.0, 2, math.nan, 20.0)
    assert (est.speed_mps, est.accel_mps2, est.accel_var_m2ps4, est.n_updates) == (20.0, 0.0, 25.0, 1)
    assert kf.target_id == 2
    assert est.confident_braking_mps2(2.0) == 0.0


def test_a_dropout_predicts_only_and_a_long_one_starts_a_new_track():
    kf = LeadEstimator(0.1, 0.05, jerk_psd_m2ps5=3.0)
    for k in range(20):
        kf.step(k * T, 1, math.nan, 30.0 - 2.0 * k * T)
    before = kf.estimate
    blind = kf.step(2.0, 1, math.nan, math.nan)  # a dropout: x ← F x, P ← F P Fᵀ + Q
    assert blind.speed_mps == pytest.approx(before.speed_mps + T * before.accel_mps2, abs=1e-12)
    assert blind.accel_mps2 == before.accel_mps2
    assert blind.accel_var_m2ps4 == pytest.approx(before.accel_var_m2ps4 + 3.0 * T, abs=1e-12)
    assert blind.n_updates == before.n_updates
    # seen again after more than MAX_COAST_S = 1 s: a new track
    assert kf.step(3.5, 1, math.nan, 25.0).n_updates == 1


def test_two_readings_by_hand():
    # one step of the filter written out: start x = [v₀, 0], P = diag(σ², σ_a0²); predict
    # over T: P_vv = σ² + T² σ_a0² + q T³/3, P_va = T σ_a0² + q T²/2, P_aa = σ_a0² + q T;
    # update with z: â = P_va/(P_vv + σ²)·(z − v₀), P_aa ← P_aa − P_va²/(P_vv + σ²)
    sigma, q, s0 = 0.2, 3.0, 5.0
    kf = LeadEstimator(0.1, sigma, jerk_psd_m2ps5=q)
    kf.step(0.0, 1, math.nan, 23.5)
    est = kf.step(T, 1, math.nan, 23.2)
    p_vv = sigma**2 + T * T * s0**2 + q * T**3 / 3.0
    p_va, p_aa = T * s0**2 + q * T * T / 2.0, s0**2 + q * T
    s = p_vv + sigma**2
    assert est.accel_mps2 == pytest.approx(p_va / s * -0.3, rel=1e-12)
    assert est.accel_var_m2ps4 == pytest.approx(p_aa - p_va * p_va / s, rel=1e-12)
    # â = −2.279, σ_a = 2.488 (σ = 0.2): not sure at 2σ that it brakes, sure at 0.3σ
    assert est.accel_mps2 + 2.0 * math.sqrt(est.accel_var_m2ps4) > 0.0
    assert est.confident_braking_mps2(2.0) == 0.0
    assert est.confident_braking_mps2(0.3) == est.accel_mps2


def test_the_noise_comes_from_the_radar_with_a_floor():
    noisy = LeadEstimator.for_radar(RadarConfig(range_noise_std_m=0.5, range_rate_noise_std_mps=0.2))
    assert (noisy.range_var_m2, noisy.rate_var_m2ps2) == pytest.approx((0.25, 0.04))
    ideal = LeadEstimator.for_radar(None)
    assert (ideal.range_var_m2, ideal.rate_var_m2ps2) == (RANGE_NOISE_FLOOR_M**2, RANGE_RATE_NOISE_FLOOR_MPS**2)
    with pytest.raises(ConfigError, match="range_rate_noise_std_mps"):
        LeadEstimator(0.1, 0.0)
    with pytest.raises(ConfigError, match="jerk_psd_m2ps5"):
        LeadEstimator(0.1, 0.1, jerk_psd_m2ps5=-1.0)


def _radar_only(controller, radar, scenario=None, **fields):
    import cacc_mpc
    from cacc_mpc import scenarios
    from cacc_mpc.channel import ChannelConfig

    return cacc_mpc.simulate(
        (scenario or scenarios.braking_to_standstill)(
            controller, n_vehicles=4, radar=radar, channel=ChannelConfig(enabled=False), **fields
        )
    )


def test_radar_only_steady_following_with_an_ordinary_radar_raises_no_false_emergency():
    # σ_Ṙ = 0.2 m/s, V2V off, 150 s behind a leader at a constant 100 km/h, 3 MPC followers.
    # The unfiltered three-sample slope of v + Ṙ (σ√(1/0.02) = 1.4 m/s² of noise) read noise
    # as brakings: 11.3-17.5 s of emergency per car, −6.81 m/s², 12 m/s lost. The filter's
    # σ_a ≈ 0.8 m/s² keeps a braking beyond 2 m/s² from being read into noise
    import dataclasses

    from cacc_mpc import scenarios
    from cacc_mpc.leader import ConstantSpeed

    def steady(controller, *args, **fields):
        sc = scenarios.braking_to_standstill(controller, *args, initial_speed_kmh=100.0, **fields)
        leader = dataclasses.replace(sc.leader, profile=ConstantSpeed(sc.leader.profile.initial_speed_mps))
        return dataclasses.replace(sc, leader=leader, duration_s=150.0)

    radar = RadarConfig(range_rate_noise_std_mps=0.2)
    mpc, cacc = _radar_only("mpc", radar, steady), _radar_only("cacc", radar, steady)
    assert np.nansum(mpc.diagnostics["emergency"][1:]) == 0.0
    assert np.nanmin(mpc.accel_cmd_mps2[1:]) > -1.0
    # steady following from 30 s: the run starts at the connected gap, and without V2V the MPC
    # first opens it to its radar-only planning gap (≈ 1.07 s of gap/v here) at the comfort rate
    steady_s = mpc.time_s >= 30.0
    rms = {
        name: np.sqrt(np.nanmean(r.accel_mps2[1:, steady_s] ** 2, axis=1)) for name, r in (("mpc", mpc), ("cacc", cacc))
    }
    assert (rms["mpc"] <= 2.0 * rms["cacc"]).all()  # measured 0.067/0.071/0.074 against 0.035/0.038/0.049


def test_radar_only_stop_with_an_ordinary_radar_keeps_every_car_apart():
    # held out: from 150 km/h at 0.95 μg on μ = 0.7, radar only with σ_Ṙ = 0.2 m/s: the filter
    # raises the emergency from the braking it is sure of; every car stops beyond d_min = 2 m
    # (measured 3.47 m; 3.67 m with the slope, which over-braked on its noise)
    r = _radar_only(
        "mpc", RadarConfig(range_rate_noise_std_mps=0.2), mu=0.7, decel_fraction=0.95, initial_speed_kmh=150.0
    )
    assert not r.collided
    assert np.nanmin(r.gap_m[1:]) > 2.0


def _connected_steady(std_mps, seed):
    import dataclasses

    import cacc_mpc
    from cacc_mpc.reports.mpc import noisy_steady_following

    return cacc_mpc.simulate(dataclasses.replace(noisy_steady_following("mpc", std_mps, True), seed=seed))


def test_connected_steady_following_with_a_good_radar_raises_no_false_emergency():
    # V2V on, σ_Ṙ = 0.1 m/s, 150 s at 100 km/h behind the car leader, 3 MPC followers at the
    # credited gap (h = 0.6 s): no emergency, no command below −0.5 m/s² (measured −0.39)
    r = _connected_steady(0.1, seed=0)
    assert np.nansum(r.diagnostics["emergency"][1:]) == 0.0
    assert np.nanmin(r.accel_cmd_mps2[1:]) > -0.5


_NOISE_BRAKES = pytest.mark.xfail(
    strict=True,
    raises=AssertionError,
    reason="at the credited gap one raw range-rate reading 3σ low makes the stopping margin negative and the "
    "car brakes at its full authority; reading the lead filter instead (TRACK_NOISY_RANGE_RATE) fixes this "
    "but lets a hidden braking be seen later (controller.TRACK_NOISY_RANGE_RATE)",
)


def _no_brake_on_noise(r, seed):
    emergency_s = np.nansum(r.diagnostics["emergency"][1:], axis=1).max() * r.step_s
    assert emergency_s <= (0.0 if seed == 0 else 0.1 + 1e-9)
    assert np.nanmin(r.accel_cmd_mps2[1:]) > -1.0
    assert np.nanmin(r.speed_mps[1:]) > 27.0


@pytest.mark.parametrize("seed", [pytest.param(0, marks=_NOISE_BRAKES), pytest.param(1, marks=_NOISE_BRAKES)])
def test_connected_steady_following_with_an_ordinary_radar_does_not_brake_on_its_noise(seed):
    # V2V on, σ_Ṙ = 0.2 m/s. Measured with the raw reading, seed 0: car 1's credit withdrawn at
    # 115.4 s on a 0.90 m/s speed disagreement (tolerance 0.8 m/s = 4σ), an emergency at
    # −9.81 m/s² that cars 2 and 3 followed, 3.4 s of emergency, car 1 down to 21.8 from
    # 27.8 m/s; seed 1: a reading of Ṙ = −0.7 m/s (3.5σ) made the stopping margin −0.26 m,
    # 0.4 s of emergency
    _no_brake_on_noise(_connected_steady(0.2, seed=seed), seed)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_reading_the_lead_filter_removes_the_false_emergencies(seed, monkeypatch):
    # the same runs with Ṙ = v̂_p − v of the lead filter: no command below −1 m/s² (measured
    # −0.68 / −0.86 / −0.73), seed 0 no emergency at all, seed 1 one sample of it (0.1 s)
    from cacc_mpc.controllers.mpc import controller

    monkeypatch.setattr(controller, "TRACK_NOISY_RANGE_RATE", True)
    _no_brake_on_noise(_connected_steady(0.2, seed=seed), seed)
