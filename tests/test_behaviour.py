"""Behaviour of every controller in the harness: physical outcomes with stated tolerances."""

from __future__ import annotations

import numpy as np
import pytest

import cacc_mpc
from cacc_mpc import metrics, scenarios
from cacc_mpc.controllers import Mode

CONTROLLERS = ["ctg", "acc", "cacc", "ploeg"]


@pytest.fixture(scope="module")
def braking_runs():
    return {c: cacc_mpc.simulate(scenarios.paper_braking(0.8, c)) for c in CONTROLLERS}


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_steady_following_before_the_braking(braking_runs, controller):
    # Just before t = 150 s every follower follows at d_min + h·v within 0.5 m (ACC modes:
    # spacing control), at the leader's 90 km/h.
    result = braking_runs[controller]
    k = round(149.0 / result.step_s)
    h = result.metadata["time_gap_s"][1]
    desired = 2.0 + h * result.speed_mps[1:, k]
    np.testing.assert_allclose(result.gap_m[1:, k], desired, atol=0.5)
    np.testing.assert_allclose(result.speed_mps[1:, k], 25.0, atol=0.05)
    assert (result.mode[1:, k] == Mode.SPACING).all()


@pytest.mark.parametrize("controller", ["acc", "cacc"])
def test_approach_ends_in_spacing_without_undershoot(braking_runs, controller):
    # From 140 m closing at 10 km/h the ACC logic goes speed → linear → spacing and the gap
    # never falls below RH − 2 m on the way (issue #3).
    result = braking_runs[controller]
    before = result.time_s < 150.0
    h = result.metadata["time_gap_s"][1]
    rh = 2.0 + h * result.speed_mps[1:, before]
    assert (result.gap_m[1:, before] >= rh - 2.0).all()
    modes = result.mode[1, before]
    first = {m: int(np.argmax(modes == m)) for m in (Mode.LINEAR, Mode.SPACING)}
    assert modes[0] == Mode.SPEED and 0 < first[Mode.LINEAR] < first[Mode.SPACING]


def test_slow_close_cut_in_enters_parabolic_mode_and_recovers():
    # A car at 80 km/h cuts in 10 m ahead of an ACC at 100 km/h (Ṙ = −5.56 m/s):
    # RH = 2 + 1.1·27.78 = 32.6 m, T = sqrt((150 − 32.6)/(2·0.3924)) = 12.2 s,
    # R − R_line = 10 − (32.6 + 12.2·5.56) = −90 m < −30 m: the parabola. Stopping the
    # closing needs 5.56²/(2·5) = 3.1 m plus the lag's ≈ 5.56·0.5 m: avoidable.
    result = cacc_mpc.simulate(scenarios.cut_in("acc", cut_in_gap_m=10.0))
    modes = result.mode[1]
    k_cut = round(10.0 / result.step_s)
    assert modes[k_cut] == Mode.PARABOLIC
    assert not result.collided
    assert modes[-1] == Mode.SPACING
    assert result.accel_mps2[1].min() >= -5.0 - 1e-9


@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("name", ["stop_and_go", "wet_patch", "cut_in"])
def test_no_collision_and_physical_limits(name, controller):
    result = cacc_mpc.simulate(scenarios.make_scenario(name, controller=controller))
    assert not result.collided
    assert (result.speed_mps >= 0.0).all()
    assert (np.abs(result.accel_mps2) <= result.mu * 9.81 + 1e-9).all()
    table = metrics.summarize(result)
    assert (table["min_gap_m"].iloc[1:] > 0.5).all()


def test_cacc_without_v2v_equals_acc_at_the_same_gap():
    # No messages at all and grip limits inactive (μ̂ = 0.8: [−5, 2] m/s² unchanged):
    # the CACC is the ACC with its time gap, sample for sample.
    off = cacc_mpc.ChannelConfig(enabled=False)
    cacc = cacc_mpc.simulate(scenarios.paper_oscillation(20.0, "cacc", 0.6, n_vehicles=4, channel=off))
    acc = cacc_mpc.simulate(scenarios.paper_oscillation(20.0, "acc", 0.6, n_vehicles=4, channel=off))
    np.testing.assert_array_equal(cacc.accel_cmd_mps2, acc.accel_cmd_mps2)
