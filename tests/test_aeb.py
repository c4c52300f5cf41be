"""The reference laws' emergency brake (cacc_mpc.controllers.aeb), by hand and in closed loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

import cacc_mpc
from cacc_mpc import scenarios
from cacc_mpc.controllers import ControllerContext, Observation, controller_config
from cacc_mpc.controllers.aeb import EmergencyBrake, emergency_brake_of, required_decel_mps2
from cacc_mpc.errors import ConfigError

LAWS = ("acc", "cacc", "ploeg", "ctg")


def test_required_deceleration_by_hand():
    # a lead at constant speed, 10 m/s slower, 22 m ahead (d_min 2 m): Ṙ²/(2D) = 100/40
    assert required_decel_mps2(22.0, -10.0, 30.0, 0.0, 2.0) == pytest.approx(-2.5, abs=1e-12)
    # the lead brakes gently (−1 m/s² from 28 m/s, its stop after 28 s): the closing at
    # Ṙ = −2 m/s ends first, after 2D/|Ṙ| = 10 s: a_p − Ṙ²/(2D) = −1 − 4/20 = −1.2
    assert required_decel_mps2(12.0, -2.0, 30.0, -1.0, 2.0) == pytest.approx(-1.2, abs=1e-12)
    # the lead brakes at −4 m/s² from 23 m/s: it stops after 5.75 s, before the closing
    # would end (10 s); the ego's stop must fit in D + 23²/8: −25²/(2 (10 + 66.125)) = −4.1051
    assert required_decel_mps2(12.0, -2.0, 25.0, -4.0, 2.0) == pytest.approx(-625.0 / 152.25, rel=1e-12)
    # an accelerating lead counts as a cruising one; an opening gap needs the lead's braking
    assert required_decel_mps2(22.0, -10.0, 30.0, 1.5, 2.0) == pytest.approx(-2.5, abs=1e-12)
    assert required_decel_mps2(22.0, 1.0, 30.0, -3.0, 2.0) == -3.0
    assert required_decel_mps2(2.0, -1.0, 30.0, 0.0, 2.0) == -math.inf  # at d_min and closing


def _reading(time_s, range_m, range_rate_mps, speed_mps=20.0, target_id=0):
    return Observation(
        time_s=time_s, speed_mps=speed_mps, range_m=range_m, range_rate_mps=range_rate_mps, target_id=target_id
    )


def test_the_brake_engages_beyond_the_laws_limit_holds_with_hysteresis_and_releases():
    aeb = EmergencyBrake(-9.81, -5.0, 2.0, None)
    # a stopped car revealed 30 m ahead at 20 m/s: a new track (a_p = 0), a_req = −400/56 =
    # −7.14 m/s² < −5: the law's −5 becomes the authority −9.81
    assert aeb.apply(_reading(0.0, 30.0, -20.0), -5.0) == -9.81
    assert aeb.required_decel_mps2 == pytest.approx(-400.0 / 56.0, rel=1e-12)
    # the need falls to −196/56 = −3.5 m/s², between a_min and half of it: still engaged
    assert aeb.apply(_reading(0.1, 30.0, -14.0, 14.0), -3.0) == -9.81
    # a law that asks for more than the authority keeps its own command (none of ours does)
    assert aeb.apply(_reading(0.2, 30.0, -14.0, 14.0), -10.0) == -10.0
    # −25/56 = −0.45 m/s² ≥ −2.5: released, the law's command again
    assert aeb.apply(_reading(0.3, 30.0, -5.0, 5.0), -1.0) == -1.0
    assert not aeb.engaged
    # a dropout while engaged keeps braking; a new target re-evaluates from its own reading
    aeb.apply(_reading(0.4, 30.0, -20.0), -5.0)
    assert aeb.apply(_reading(0.5, math.nan, math.nan, 19.0), -5.0) == -9.81
    assert aeb.apply(_reading(0.6, 80.0, -1.0, 19.0, target_id=3), -0.5) == -0.5


def test_off_by_default_for_every_reference_law():
    ctx = ControllerContext(1, 4.1, 0.5, 0.01)
    for name in LAWS:
        config = controller_config(name)
        assert config.emergency_accel_min_mps2 is None
        assert emergency_brake_of(config, None) is None
        assert config.build(ctx).aeb is None
        on = controller_config(name, emergency_accel_min_mps2=-9.81)
        assert isinstance(emergency_brake_of(on, None), EmergencyBrake)
        assert isinstance(on.build(ctx).aeb, EmergencyBrake)
    with pytest.raises(ConfigError, match="emergency_accel_min_mps2"):
        controller_config("cacc", emergency_accel_min_mps2=-3.0)  # above the law's −5 m/s²


def test_the_paper_braking_on_a_wet_road_is_unchanged_with_the_brake_on():
    # the CACC at h = 0.6 s in the paper's braking on μ = 0.5: its command is capped at
    # −μ̂ g = −4.905 m/s² and no required deceleration goes below −5 m/s², so the brake never
    # engages and the run is bit-identical to the law as printed (min gap 6.55 m, no collision)
    runs = [
        cacc_mpc.simulate(
            scenarios.paper_braking(0.5, controller_config("cacc", time_gap_s=0.6, emergency_accel_min_mps2=aeb))
        )
        for aeb in (None, -9.81)
    ]
    np.testing.assert_array_equal(runs[0].accel_cmd_mps2, runs[1].accel_cmd_mps2)
    np.testing.assert_array_equal(runs[0].gap_m, runs[1].gap_m)
    assert not runs[1].collided


def test_the_paper_braking_on_a_dry_road_engages_the_brake_of_the_second_car_only():
    # μ = 0.8: car 1 behind the leader's −4.5 m/s² never needs more than −5 m/s² (a_req
    # −4.64 m/s² at 151 s: 15.2 m, Ṙ = −3.1 m/s, the lead taken to a standstill); car 2
    # behind car 1's −5 m/s² does, brakes at the authority (the tyres give 7.7 m/s²) and keeps
    # a larger gap than without (6.37 m): the law alone did not collide, the brake only adds
    # margin, at the cost of 0.2 m/s more speed lost
    def run(aeb):
        config = controller_config("cacc", time_gap_s=0.6, emergency_accel_min_mps2=aeb)
        return cacc_mpc.simulate(scenarios.paper_braking(0.8, config))

    off, on = run(None), run(-9.81)
    np.testing.assert_array_equal(off.accel_cmd_mps2[1], on.accel_cmd_mps2[1])
    assert np.nanmin(off.accel_cmd_mps2[2]) == pytest.approx(-5.0)
    assert np.nanmin(on.accel_cmd_mps2[2]) == pytest.approx(-9.81)
    assert np.nanmin(on.gap_m[2]) > np.nanmin(off.gap_m[2]) + 1.0
    assert not off.collided and not on.collided


def test_the_brake_turns_a_cacc_collision_into_a_stop():
    # the leader brakes at μg = 7.85 m/s² from 90 km/h to a standstill on μ = 0.8, four cars
    # at h = 0.6 s: capped at −5 m/s² the CACC collides; with the emergency brake (1 g, the
    # tyres give 7.8) every car stops, the closest 2.5 m behind its predecessor
    def run(aeb):
        config = controller_config("cacc", time_gap_s=0.6, emergency_accel_min_mps2=aeb)
        return cacc_mpc.simulate(scenarios.braking_to_standstill(config, mu=0.8, n_vehicles=4))

    off, on = run(None), run(-9.81)
    assert off.collided
    assert np.nanmin(off.accel_cmd_mps2[1:]) == pytest.approx(-5.0)
    assert not on.collided
    assert np.nanmin(on.gap_m[1:]) > 2.0
    assert np.nanmin(on.accel_cmd_mps2[1:]) == pytest.approx(-9.81)
    assert np.nanmin(on.accel_mps2[1:]) > -0.8 * 9.81 - 1e-9  # the tyres limit it
