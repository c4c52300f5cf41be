"""Behaviour of every controller in the harness: physical outcomes with stated tolerances."""

from __future__ import annotations

import functools

import numpy as np
import pytest

import cacc_mpc
from cacc_mpc import metrics, scenarios
from cacc_mpc.controllers import CACCAddOnsConfig, Mode

CONTROLLERS = ["ctg", "acc", "cacc", "ploeg"]
BRAKING_CONTROLLERS = [*CONTROLLERS, "cacc_h_mod_gains"]


@functools.cache
def scenario_run(name, controller):
    """One run of a scenario factory with its defaults, shared by the tests of this module."""
    return cacc_mpc.simulate(scenarios.make_scenario(name, controller=controller))


@pytest.fixture(scope="module")
def braking_runs():
    return {c: cacc_mpc.simulate(scenarios.paper_braking(0.8, c)) for c in BRAKING_CONTROLLERS}


@pytest.mark.parametrize("controller", BRAKING_CONTROLLERS)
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
    # never falls below RH − 2 m on the way (the linear manoeuvre is overdamped, ζ ≈ 1.06).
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
    # entry on the parabola through the entry point: a_des = a_min + k_par·0 = −5 m/s²
    assert result.accel_cmd_mps2[1, k_cut] == -5.0
    assert not result.collided
    assert modes[-1] == Mode.SPACING


def test_spacing_to_parabolic_handover_in_the_hard_braking():
    # Default ACC (h = 1.1 s): spacing control all through the braking although R − R_line
    # falls far below −30 m; with the handover both followers enter the parabola and brake
    # at a_min = −5 m/s² from there.
    default = cacc_mpc.simulate(scenarios.paper_braking(0.8, "acc"))
    handover = cacc_mpc.simulate(scenarios.paper_braking(0.8, "acc_spacing_to_parabolic"))
    after = default.time_s >= scenarios.BRAKING_START_S
    deviation = default.gap_m - default["switching_line_range_m"]
    assert (default.mode[1:, after] == Mode.SPACING).all()
    assert (np.nanmin(deviation[1:, after], axis=1) < -60.0).all()  # measured −67.6 / −68.3 m
    for i in (1, 2):
        k = np.flatnonzero(after & (handover.mode[i] == Mode.PARABOLIC))[0]
        # the entry is the first sample past the tolerance
        deviation_i = handover.gap_m[i] - handover["switching_line_range_m"][i]
        assert deviation_i[k] < -30.0 <= deviation_i[k - 1]
        assert handover.accel_cmd_mps2[i, k] == -5.0
    assert not handover.collided


def test_cacc_records_its_add_on_signals(braking_runs):
    # TTC⁻¹ to the Leading car: only the Ego (car 2) has one; it is computed from 5G messages
    # dead-reckoned over their age, so it follows the true (v₂ − v₀)/(x₀ − L₀ − x₂) within
    # 0.03 1/s (measured 0.022 1/s during the braking).
    res = braking_runs["cacc"]
    ttc = res["ttc_inv_lead_1ps"]
    assert np.isnan(ttc[:2]).all()
    true = (res.speed_mps[2] - res.speed_mps[0]) / (res.position_m[0] - res.vehicle_length_m[0] - res.position_m[2])
    late = res.time_s > 1.0  # the first messages take a broadcast period to arrive
    np.testing.assert_allclose(ttc[2, late], true[late], atol=0.03)
    # d_brak from the recorded Ṙ_mod and speed, μ = 0.8: f = 4.5 − 3.5·0.6/0.7 = 1.5, a_min = −5
    v, rdot = res.speed_mps[1:], res["range_rate_mod_mps"][1:]
    d_brak = 1.5 * (v**2 - np.maximum(v + rdot, 0.0) ** 2) / 10.0 - 0.2 * rdot
    np.testing.assert_allclose(res["braking_distance_m"][1:, late], d_brak[:, late], rtol=1e-12, atol=1e-9)
    # h_mod ≥ h, and h_mod = (d_brak − d_min)/v where d_brak ≥ RH
    h_mod = res["time_gap_mod_s"][1:, late]
    assert (h_mod >= 0.6).all() and h_mod.max() > 0.8
    stretched = h_mod > 0.6
    np.testing.assert_allclose(h_mod[stretched], ((d_brak[:, late] - 2.0) / v[:, late])[stretched], rtol=1e-12)


@pytest.mark.parametrize("controller", CONTROLLERS)
@pytest.mark.parametrize("name", ["stop_and_go", "wet_patch", "cut_in"])
def test_no_collision_and_steady_at_the_end(name, controller):
    # Every scenario ends with the leader at constant speed for ≥ 30 s: each follower keeps
    # more than 0.5 m, and ends at the leader's speed (±0.02 m/s) at d_min + h·v (±0.2 m;
    # measured at most 0.06 m). The exception: in the wet patch the CACC's car 1 ends 0.37 m
    # long behind the car leader (0.09 m behind the lag-free one, which stops 6.9 m sooner),
    # closing at about 1 cm/s, its Winner law's slow gap mode at 40 km/h
    result = scenario_run(name, controller)
    assert not result.collided
    table = metrics.summarize(result)
    assert (table["min_gap_m"].iloc[1:] > 0.5).all()
    np.testing.assert_allclose(result.speed_mps[1:, -1], result.speed_mps[0, -1], atol=0.02)
    error = table["final_spacing_error_m"].iloc[1:]
    if (name, controller) == ("wet_patch", "cacc"):
        gap = result.gap_m[1:, -1001:]
        assert (error.abs() < 0.5).all() and (np.diff(gap, axis=1) <= 1e-9).all()  # still closing
    else:
        np.testing.assert_allclose(error, 0.0, atol=0.2)


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_stop_and_go_stands_at_the_standstill_gap(controller):
    # The leader stands still from 26.9 s (13.9 m/s at 2 m/s²) to 50 s; at 49 s every
    # follower stands (< 0.05 m/s) at the constant-time-gap policy's gap at v = 0, d_min = 2 m
    # (±0.4 m; measured 1.82–2.34 m, the CACC's first follower closest).
    result = scenario_run("stop_and_go", controller)
    k = round(49.0 / result.step_s)
    assert (result.speed_mps[1:, k] < 0.05).all()
    np.testing.assert_allclose(result.gap_m[1:, k], 2.0, atol=0.4)


def test_cacc_without_v2v_equals_acc_at_the_same_gap():
    # No messages at all and grip limits inactive (μ̂ = 0.8: [−5, 2] m/s² unchanged): with
    # its degraded time gap set to its own 0.6 s the CACC is the ACC at 0.6 s, sample for
    # sample, and says it is degraded; by default it widens the gap to the ACC's 1.1 s.
    off = cacc_mpc.ChannelConfig(enabled=False)
    short = {"n_vehicles": 4, "channel": off, "duration_s": 200.0}  # 3.5 periods of the oscillation
    same_gap = CACCAddOnsConfig(time_gap_s=0.6, degraded_time_gap_s=0.6)
    cacc = cacc_mpc.simulate(scenarios.paper_oscillation(20.0, same_gap, **short))
    acc = cacc_mpc.simulate(scenarios.paper_oscillation(20.0, "acc", 0.6, **short))
    np.testing.assert_array_equal(cacc.accel_cmd_mps2, acc.accel_cmd_mps2)
    assert (cacc.mode[1:, 1:] == Mode.SPACING_DEGRADED).all()
