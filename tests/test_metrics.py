"""Metrics on signals whose figures are known by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cacc_mpc import metrics
from cacc_mpc.errors import ConfigError
from cacc_mpc.result import Collision, Result


def _result(accel: np.ndarray, speed: np.ndarray | None = None, gap: np.ndarray | None = None, dt: float = 0.01):
    n, m = accel.shape
    nan = np.full((n, m), math.nan)
    return Result(
        scenario_name="synthetic",
        time_s=np.arange(m) * dt,
        position_m=nan.copy(),
        speed_mps=np.zeros((n, m)) if speed is None else speed,
        accel_mps2=accel,
        accel_cmd_mps2=accel,
        gap_m=nan.copy() if gap is None else gap,
        range_rate_mps=nan.copy(),
        ttc_inv_1ps=nan.copy(),
        mode=np.zeros((n, m), dtype=np.int8),
        msg_age_s=nan.copy(),
        solve_time_s=nan.copy(),
        solver_status=np.zeros((n, m), dtype=np.int8),
        mu=nan.copy(),
        mu_estimate=nan.copy(),
        vehicle_length_m=np.full(n, 4.1),
        controller_names=("imposed",) + ("x",) * (n - 1),
        metadata={"time_gap_s": [math.nan] + [1.0] * (n - 1), "standstill_gap_m": [math.nan] + [2.0] * (n - 1)},
    )


def test_rms_of_sine_and_jerk():
    # a = A sin(2πt/T) over whole periods: RMS = A/√2; jerk = A(2π/T)cos: RMS = A(2π/T)/√2
    t = np.arange(0, 4000) * 0.01  # 40 s = 2 periods of 20 s
    accel = np.vstack([0.5 * np.sin(2 * np.pi * t / 20), 0.25 * np.sin(2 * np.pi * t / 20)])
    table = metrics.summarize(_result(accel))
    assert table["rms_accel_mps2"].tolist() == pytest.approx([0.5 / math.sqrt(2), 0.25 / math.sqrt(2)], rel=1e-6)
    assert table.loc[0, "rms_jerk_mps3"] == pytest.approx(0.5 * 2 * np.pi / 20 / math.sqrt(2), rel=1e-3)
    assert table["max_decel_mps2"].tolist() == pytest.approx([0.5, 0.25], rel=1e-4)


def test_string_gain_l2_and_linf():
    t = np.arange(0, 2000) * 0.01
    base = np.sin(2 * np.pi * t / 10)
    accel = np.vstack([base, 1.1 * base, 0.5 * 1.1 * base])
    res = _result(accel)
    assert metrics.string_gain(res) == pytest.approx([1.1, 0.5])
    assert metrics.string_gain(res, norm="linf") == pytest.approx([1.1, 0.5], rel=1e-6)
    speed = 20.0 + np.vstack([base, 2 * base, 2 * base])
    assert metrics.string_gain(_result(accel, speed), signal="speed") == pytest.approx([2.0, 1.0])


def test_min_gap_spacing_error_and_window():
    t = np.arange(0, 1001) * 0.01
    gap = np.vstack([np.full_like(t, np.nan), 30.0 - t])  # 30 m shrinking to 20 m
    speed = np.vstack([np.full_like(t, 20.0), np.full_like(t, 20.0)])
    table = metrics.summarize(_result(np.zeros((2, t.size)), speed, gap), window_s=(0.0, 5.0))
    assert table.loc[1, "min_gap_m"] == pytest.approx(25.0)
    # desired gap 2 + 1·20 = 22 m: spacing error at 5 s = 25 − 22 = 3 m
    assert table.loc[1, "min_spacing_error_m"] == pytest.approx(3.0)
    assert math.isnan(table.loc[0, "min_gap_m"])


@pytest.mark.parametrize("window", [(-1.0, 5.0), (5.0, 20.0), (3.0, 3.0)])
def test_window_outside_run_is_rejected(window):
    res = _result(np.zeros((2, 1001)))
    with pytest.raises(ConfigError, match="window_s"):
        metrics.summarize(res, window_s=window)
    with pytest.raises(ConfigError, match="window_s"):
        metrics.string_gain(res, window_s=window)


def test_traffic_flow_capacity_hand_numbers():
    # v = 25 m/s, h = 1.1 s: L_v = 2 + 27.5 = 29.5 m, L_c = 4.1 m: TFC = 90000/33.6 = 2678.6
    assert metrics.traffic_flow_capacity(25.0, 1.1) == pytest.approx(2678.571, rel=1e-6)
    # h = 0.6 s: L_v = 17 m: 90000/21.1 = 4265.4 veh/lane/h
    assert metrics.traffic_flow_capacity(25.0, 0.6) == pytest.approx(4265.403, rel=1e-6)
    assert metrics.traffic_flow_capacity(np.array([0.0, 25.0]), 1.1)[0] == 0.0
    with pytest.raises(ConfigError, match="speed_mps"):
        metrics.traffic_flow_capacity(-1.0, 1.1)


def test_bad_signal_and_norm():
    res = _result(np.zeros((2, 10)))
    with pytest.raises(ConfigError, match="signal"):
        metrics.string_gain(res, signal="jerk")
    with pytest.raises(ConfigError, match="norm"):
        metrics.string_gain(res, norm="l1")


def test_collision_impact_speed_and_complete_flag():
    # follower 2 at 20 m/s hits car 1 at 16.5 m/s at t = 0.05 s: impact speed 3.5 m/s
    accel = np.zeros((3, 11))
    speed = np.vstack([np.full(11, 25.0), np.full(11, 16.5), np.full(11, 20.0)])
    res = _result(accel, speed)
    res.collisions = (Collision(0.05, 2, 1),)
    table = metrics.collision_table(res)
    assert table.to_dict("records") == [
        {"time_s": 0.05, "follower": 2, "leader_index": 1, "impact_speed_mps": pytest.approx(3.5)}
    ]
    summary = metrics.summarize(res)
    assert summary["collided"].tolist() == [False, False, True]
    assert not summary["complete"].any()
    assert metrics.summarize(_result(accel, speed))["complete"].all()
    assert metrics.collision_table(_result(accel, speed)).empty


def test_worst_follower_names_the_car():
    t = np.arange(0, 1001) * 0.01
    gap = np.vstack([np.full_like(t, np.nan), 30.0 - t, 25.0 + 0 * t, 40.0 - 2 * t])
    speed = np.full((4, t.size), 20.0)
    accel = np.vstack([0 * t, -1.0 + 0 * t, -3.0 * (t > 5), -2.0 + 0 * t])
    table = metrics.summarize(_result(accel, speed, gap), window_s=(0.0, 4.0))
    # in [0, 4] s: gaps 26, 25, 32 m → car 2; decelerations 1, 0, 2 m/s² → car 3
    assert metrics.worst_follower(table, "min_gap_m") == (2, pytest.approx(25.0))
    assert metrics.worst_follower(table, "max_decel_mps2", largest=True) == (3, pytest.approx(2.0))
    with pytest.raises(ConfigError, match="column"):
        metrics.worst_follower(table, "min_gap")


def test_harmonic_amplitude_of_a_sine():
    # 0.3·sin(ωt + 0.5) over 3 whole periods of 10 s: |c| = 0.3, arg c = 0.5 − π/2
    t = np.arange(0, 3000) * 0.01
    omega = 2 * np.pi / 10.0
    c = metrics.harmonic_amplitude(0.3 * np.sin(omega * t + 0.5), t, omega)
    assert abs(c) == pytest.approx(0.3, rel=1e-9)
    assert np.angle(c) == pytest.approx(0.5 - np.pi / 2, abs=1e-9)
    with pytest.raises(ConfigError, match="shape"):
        metrics.harmonic_amplitude(t[:-1], t, omega)
