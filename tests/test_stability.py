"""Frequency-domain string stability (cacc_mpc.stability): numbers worked by hand."""

from __future__ import annotations

import cmath
import math

import control
import numpy as np
import pytest

from cacc_mpc.controllers import controller_config
from cacc_mpc.controllers.ctg import CTGConfig
from cacc_mpc.controllers.ploeg import PloegConfig
from cacc_mpc.errors import ConfigError
from cacc_mpc.stability import (
    PEAK_TOLERANCE,
    StringTransferFunction,
    frequency_response,
    min_stable_time_gap,
    peak_string_gain,
    string_transfer_function,
    winner_string_transfer_function,
)

GAMMA_S2 = 20.0  # paper eq. taudgamma: tau_v * tau_d = gamma = 20 s^2


# --- CTG (Ioannou & Chien, paper eq. controller_CTH) -------------------------------------


@pytest.mark.parametrize(("lag_s", "expected_s"), [(0.5, 1.0), (0.3, 0.6)])
def test_ctg_min_time_gap_is_twice_the_lag(lag_s: float, expected_s: float) -> None:
    # Paper eq. condition_CTH: string stable iff h >= 2 tau.
    assert min_stable_time_gap("ctg", lag_s, 0.0) == pytest.approx(expected_s, abs=1e-3)


def test_ctg_peak_is_one_above_and_exceeds_one_below_2tau() -> None:
    assert peak_string_gain(CTGConfig(time_gap_s=1.2), 0.5, 0.0) == pytest.approx(1.0, abs=1e-6)
    assert peak_string_gain(CTGConfig(time_gap_s=1.0), 0.5, 0.0) == pytest.approx(1.0, abs=1e-6)
    assert peak_string_gain(CTGConfig(time_gap_s=0.8), 0.5, 0.0) > 1.0 + 1e-3


def test_ctg_frequency_response_by_hand() -> None:
    # h = 0.8 s, tau = 0.5 s, lambda = 0.1 1/s, omega = 1 rad/s:
    # num = lambda + j omega = 0.1 + 1.0j
    # den = h tau (j omega)^3 + h (j omega)^2 + (1 + lambda h) j omega + lambda
    #     = 0.4 (-j) + 0.8 (-1) + 1.08 j + 0.1 = -0.7 + 0.68j
    expected = math.sqrt((0.1**2 + 1.0**2) / ((0.1 - 0.8) ** 2 + (1.08 - 0.4) ** 2))  # 1.02979
    config = CTGConfig(time_gap_s=0.8, gain_lambda_1ps=0.1)
    got = frequency_response(config, 0.5, 0.0, np.array([1.0]))
    assert got.shape == (1,)
    assert abs(got[0]) == pytest.approx(expected, rel=1e-12)
    assert got[0] == pytest.approx((0.1 + 1.0j) / (-0.7 + 0.68j), rel=1e-12)


def test_ctg_ignores_the_v2v_delay_and_has_unit_dc_gain() -> None:
    omega = np.logspace(-2, 1, 7)
    no_delay = frequency_response("ctg", 0.5, 0.0, omega)
    delayed = frequency_response("ctg", 0.5, 0.3, omega)
    np.testing.assert_array_equal(no_delay, delayed)
    assert string_transfer_function("ctg", 0.5, 0.3).dc_gain() == pytest.approx(1.0, abs=1e-12)


# --- Winner spacing law of the commercial ACC (paper eq. eq_winner) ------------------------


@pytest.mark.parametrize("time_gap_s", [0.6, 1.1])
def test_acc_winner_law_equals_ctg_with_lambda_h_over_gamma(time_gap_s: float) -> None:
    acc = controller_config("acc", time_gap_s=time_gap_s)
    ctg = CTGConfig(time_gap_s=time_gap_s, gain_lambda_1ps=time_gap_s / GAMMA_S2)
    omega = np.logspace(-3, 2, 50)
    np.testing.assert_allclose(
        frequency_response(acc, 0.5, 0.1, omega), frequency_response(ctg, 0.5, 0.0, omega), rtol=1e-10
    )
    assert peak_string_gain(acc, 0.5, 0.0) == pytest.approx(peak_string_gain(ctg, 0.5, 0.0), abs=1e-9)


def test_acc_paper_time_gaps() -> None:
    # Paper: h = 1.1 s string stable, 0.6 s unstable (tau = 0.5 s: the boundary is 2 tau = 1 s).
    assert peak_string_gain(controller_config("acc", time_gap_s=1.1), 0.5, 0.0) <= 1.0 + PEAK_TOLERANCE
    assert peak_string_gain(controller_config("acc", time_gap_s=0.6), 0.5, 0.0) > 1.01
    assert min_stable_time_gap("acc", 0.5, 0.0) == pytest.approx(1.0, abs=1e-3)


def test_winner_general_law_matches_handbook_condition_without_lag() -> None:
    # Winner handbook (paper eq. tau_string_stab): tau_v <= h (1 + h / (2 tau_d)); with a
    # negligible lag this is the exact condition (its low-frequency part stays necessary).
    h, tau_d = 1.0, 2.0
    boundary = h * (1 + h / (2 * tau_d))  # 1.25 s
    zero = control.tf([0.0], [1.0])

    def peak(tau_v: float, lag_s: float) -> float:
        tf = winner_string_transfer_function(h, tau_v, tau_d, lag_s)
        return StringTransferFunction(tf, zero, 0.0, "winner").peak_gain()

    assert peak(0.95 * boundary, 1e-4) <= 1.0 + PEAK_TOLERANCE
    assert peak(1.05 * boundary, 1e-4) > 1.0 + 1e-3
    assert peak(1.05 * boundary, 0.5) > 1.0 + 1e-3


# --- Ploeg et al. 2011 -------------------------------------------------------------------


def test_ploeg_delay_increases_min_time_gap() -> None:
    h0, h1, h2 = (min_stable_time_gap("ploeg", 0.5, theta) for theta in (0.0, 0.02, 0.1))
    assert h0 < h1 < h2 < math.inf
    assert h0 == pytest.approx(0.01)  # theta = 0: Gamma = 1/(hs+1), stable at the range's lower end


def test_ploeg_without_delay_by_hand() -> None:
    # k_p = 0.2, k_d = 0.7, h = 0.7, tau = 0.5, omega = 1:
    # num = 0.2 + 0.7j + (j)^2 (0.5 j + 1) = -0.8 + 0.2j, which equals the second denominator
    # factor, so Gamma = 1 / (1 + 0.7 j) and |Gamma| = 1 / sqrt(1.49).
    config = PloegConfig(time_gap_s=0.7, gain_kp_1ps2=0.2, gain_kd_1ps=0.7)
    got = frequency_response(config, 0.5, 0.0, 1.0)
    assert abs(got) == pytest.approx(1.0 / math.sqrt(1.49), rel=1e-12)
    assert abs(frequency_response(config, 0.5, 0.0, 1e-9)) == pytest.approx(1.0, abs=1e-12)
    assert peak_string_gain(config, 0.5, 0.0) == pytest.approx(1.0, abs=1e-9)


def test_ploeg_with_delay_by_hand() -> None:
    # theta = 0.1 s, omega = 1: exp(-0.1j) (-1 - 0.5j) = (-c - 0.5 s) + j (s - 0.5 c),
    # c = cos 0.1, s = sin 0.1; den = (1 + 0.7j)(-0.8 + 0.2j) = -0.94 - 0.36j.
    c, s = math.cos(0.1), math.sin(0.1)
    num = complex(0.2 - c - 0.5 * s, 0.7 + s - 0.5 * c)
    expected = num / complex(-0.94, -0.36)
    got = frequency_response(PloegConfig(time_gap_s=0.7), 0.5, 0.1, np.array([[1.0]]))
    assert got.shape == (1, 1)
    assert got[0, 0] == pytest.approx(expected, rel=1e-12)
    assert cmath.phase(got[0, 0]) != pytest.approx(cmath.phase(1 / (1 + 0.7j)))


# --- bad input ---------------------------------------------------------------------------


def test_unknown_controller_name() -> None:
    with pytest.raises(ConfigError, match="'nope'"):
        peak_string_gain("nope", 0.5, 0.0)


@pytest.mark.parametrize(
    ("lag_s", "delay_s", "pattern"),
    [
        (0.0, 0.0, r"lag_s.*0\.0"),
        (-0.5, 0.0, r"lag_s.*-0\.5"),
        (0.5, -0.1, r"delay_s.*-0\.1"),
        (math.nan, 0.0, "lag_s"),
    ],
)
def test_bad_lag_or_delay(lag_s: float, delay_s: float, pattern: str) -> None:
    for call in (peak_string_gain, min_stable_time_gap, string_transfer_function):
        with pytest.raises(ConfigError, match=pattern):
            call("ploeg", lag_s, delay_s)
    with pytest.raises(ConfigError, match=pattern):
        frequency_response("ctg", lag_s, delay_s, [1.0])


def test_bad_time_gap_bounds() -> None:
    with pytest.raises(ConfigError, match="time_gap_bounds_s"):
        min_stable_time_gap("ctg", 0.5, 0.0, time_gap_bounds_s=(2.0, 1.0))


def test_not_stable_on_range_returns_inf() -> None:
    assert min_stable_time_gap("ctg", 0.5, 0.0, time_gap_bounds_s=(0.1, 0.9)) == math.inf
