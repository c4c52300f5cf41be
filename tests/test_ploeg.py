"""Ploeg et al. 2011 CACC: one filter step by hand, the fallback and closed-loop behaviour."""

from __future__ import annotations

import math

import numpy as np
import pytest

import cacc_mpc
from cacc_mpc import metrics, scenarios
from cacc_mpc.channel import ChannelConfig, V2VMessage
from cacc_mpc.controllers import Mode, Observation, PloegConfig
from cacc_mpc.errors import ConfigError


def _msg(send_time_s: float, accel_cmd: float) -> V2VMessage:
    return V2VMessage(0, send_time_s, 100.0, 20.0, 0.0, accel_cmd, 4.1)


def test_one_step_by_hand():
    # h = 0.7, kp = 0.2, kd = 0.7, r = 2; v = 20, a = 0.1, R = 15, Ṙ = −0.5, u_prev = 0.3:
    # e = 15 − (2 + 14) = −1; ė = −0.5 − 0.07 = −0.57; target = −0.2 − 0.399 + 0.3 = −0.299
    # u⁺ = target + (0 − target)·e^{−0.01/0.7}
    ctrl = PloegConfig().build(None)  # type: ignore[arg-type]
    obs = Observation(
        time_s=1.0, speed_mps=20.0, accel_mps2=0.1, range_m=15.0, range_rate_mps=-0.5, preceding_msg=_msg(0.95, 0.3)
    )
    cmd = ctrl.step(obs)
    target = -0.299
    assert cmd.accel_mps2 == pytest.approx(target * (1 - math.exp(-0.01 / 0.7)), rel=1e-12)
    assert cmd.mode == Mode.SPACING


def test_stale_message_switches_to_the_degraded_law_bumplessly():
    ctrl = PloegConfig().build(None)  # type: ignore[arg-type]
    obs = Observation(time_s=2.0, speed_mps=20.0, range_m=16.0, range_rate_mps=0.0, preceding_msg=_msg(1.0, 2.0))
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
