"""The CTG law of Ioannou & Chien: the law by hand, the set-speed cap and the approach."""

from __future__ import annotations

import math

import numpy as np
import pytest

import cacc_mpc
from cacc_mpc import scenarios
from cacc_mpc.controllers import CTGConfig, Mode, Observation
from cacc_mpc.controllers.ctg import cruise_accel_mps2, ctg_accel_mps2
from cacc_mpc.errors import ConfigTypeError


def _step(config: CTGConfig, **fields: float) -> tuple[float, int]:
    cmd = config.build(None).step(Observation(**fields))  # type: ignore[arg-type]
    return cmd.accel_mps2, cmd.mode


def test_gap_law_below_the_set_speed_is_the_printed_law():
    # gap 30 m, Ṙ = −1 m/s, v = 20 m/s, h = 1.2 s, λ = 0.1, d_min = 2: e = 2 + 24 − 30 = −4 m,
    # a = (Ṙ − λe)/h = (−1 + 0.4)/1.2 = −0.5 m/s²; the cap 0.3·(30 − 20) = 3 m/s² does not act
    obs = dict(speed_mps=20.0, range_m=30.0, range_rate_mps=-1.0, set_speed_mps=30.0)
    assert _step(CTGConfig(time_gap_s=1.2), **obs) == (pytest.approx(-0.5), Mode.SPACING)


def test_set_speed_cap_by_hand():
    # v = 25, v_set = 30, R = 100, Ṙ = 0, h = 1.1: the gap law (0 − 0.1·(2 + 27.5 − 100))/1.1
    # = 6.41 m/s² (clipped to 2 as printed), the cruise law 0.3·(30 − 25) = 1.5 m/s²: capped
    far = dict(speed_mps=25.0, range_m=100.0, range_rate_mps=0.0, set_speed_mps=30.0)
    assert ctg_accel_mps2(100.0, 0.0, 25.0, 1.1, 0.1, 2.0) == pytest.approx(7.05 / 1.1)
    assert cruise_accel_mps2(30.0, 25.0, 0.3) == pytest.approx(1.5)
    assert _step(CTGConfig(), **far) == (pytest.approx(1.5), Mode.SPEED)
    assert _step(CTGConfig(cap_at_set_speed=False), **far) == (2.0, Mode.SPACING)
    # above the set speed (v = 30, v_set = 25) the cruise law brakes: 0.3·(25 − 30) = −1.5
    fast = dict(far, speed_mps=30.0, set_speed_mps=25.0)
    assert _step(CTGConfig(), **fast) == (pytest.approx(-1.5), Mode.SPEED)
    # a short gap below the set speed: the gap law asks for less than the cruise law and
    # keeps its command (v = 25, R = 20: (0 − 0.1·(2 + 27.5 − 20))/1.1 = −0.95/1.1)
    near = dict(far, range_m=20.0)
    assert _step(CTGConfig(), **near) == (pytest.approx(-0.95 / 1.1), Mode.SPACING)


def test_set_speed_cap_during_a_radar_hold():
    # a measured far target, then one sample without: the held range keeps the gap law,
    # still capped by the cruise law (the cap does not depend on the radar)
    ctrl = CTGConfig().build(None)  # type: ignore[arg-type]
    obs = Observation(time_s=1.0, speed_mps=25.0, range_m=100.0, range_rate_mps=0.0, set_speed_mps=30.0)
    assert ctrl.step(obs).mode == Mode.SPEED
    obs.time_s, obs.range_m, obs.range_rate_mps = 1.01, math.nan, math.nan
    cmd = ctrl.step(obs)
    assert (cmd.accel_mps2, cmd.mode) == (pytest.approx(1.5), Mode.SPEED)


def test_cap_at_set_speed_must_be_a_bool():
    with pytest.raises(ConfigTypeError, match=r"CTGConfig\.cap_at_set_speed.*'yes'"):
        CTGConfig(cap_at_set_speed="yes")  # type: ignore[arg-type]


@pytest.mark.parametrize("cap", [True, False])
def test_approach_stays_at_the_set_speed(cap):
    # the paper's approach (v_set = 100 km/h, the leader at 90 km/h 140 m ahead): the printed
    # law drives the followers to 120.7 and 144.4 km/h (measured on the law without cap);
    # under the cap no overshoot (the overdamped cruise loop; tests/test_ploeg.py), stated
    # bound 0.01 km/h
    result = cacc_mpc.simulate(scenarios.paper_braking(controller=CTGConfig(cap_at_set_speed=cap), duration_s=60.0))
    top_kmh = np.nanmax(result.speed_mps[1:], axis=1) * 3.6
    if cap:
        assert (top_kmh <= 100.0 + 0.01).all()
    else:  # the option off is the old law: the old run, to the measured numbers
        np.testing.assert_allclose(top_kmh, [120.7106, 144.3996], atol=1e-3)
    assert not result.collided
