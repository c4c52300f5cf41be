"""Robustness: bad input rejected at every entry point with the field and the value named,
deterministic faults with their effect, lossless and checked result files."""

from __future__ import annotations

import math
import zipfile
from dataclasses import dataclass

import numpy as np
import pytest

import cacc_mpc
from cacc_mpc import metrics, scenarios
from cacc_mpc.channel import ChannelConfig, LinkChannel
from cacc_mpc.cli import main
from cacc_mpc.controllers import Command, ControllerConfig, CTGConfig, Mode, SolverStatus
from cacc_mpc.errors import ConfigError, ConfigTypeError, ResultFileError
from cacc_mpc.faults import RadarDropout, RadarReadingNaN, SolverFault, V2VOutage, WrongGripEstimate
from cacc_mpc.leader import ConstantSpeed, PiecewiseSpeed, SpeedChange
from cacc_mpc.plants import LagPlantConfig
from cacc_mpc.result import FILE_FORMAT_VERSION, Result
from cacc_mpc.road import FrictionPatch, RoadFriction
from cacc_mpc.scenario import LeaderSpec, Scenario, VehicleSpec
from cacc_mpc.sensors import GripEstimatorConfig, RadarConfig

BRAKING = scenarios.paper_braking
_SHORT = {"duration_s": 5.0}

# (what is called, the words the message must contain: the field and the value)
BAD_INPUTS = [
    (lambda: ChannelConfig(enabled="no"), ("ChannelConfig.enabled", "'no'")),
    (lambda: ChannelConfig(random_phase=1), ("ChannelConfig.random_phase", "1")),
    (lambda: ChannelConfig(latency_mean_s=math.nan), ("ChannelConfig.latency_mean_s", "nan")),
    (lambda: ChannelConfig(latency_mean_s="fast"), ("ChannelConfig.latency_mean_s", "'fast'")),
    (lambda: ChannelConfig(loss_probability=1.0), ("ChannelConfig.loss_probability", "1.0")),
    (lambda: ChannelConfig(loss_model="burst"), ("ChannelConfig.loss_model", "'burst'")),
    (lambda: ChannelConfig(loss_model=None), ("ChannelConfig.loss_model", "None")),
    (
        lambda: ChannelConfig(loss_model="gilbert_elliott", loss_probability=0.9, burst_mean_length=1.0),
        ("loss_probability=0.9", "burst_mean_length=1.0"),
    ),
    (lambda: ChannelConfig(broadcast_period_s=0.0), ("ChannelConfig.broadcast_period_s", "0.0")),
    (lambda: LinkChannel(np.int64(3), 3, ChannelConfig()), ("LinkChannel(3 → 3)", "does not send to itself")),
    (
        lambda: BRAKING(link_channels=(LinkChannel(np.int64(1), 0, ChannelConfig()),)),
        ("link 1 → 0, which this scenario does not have",),
    ),
    (lambda: LinkChannel(0, 1.5, ChannelConfig()), ("LinkChannel.receiver", "1.5")),
    (lambda: LinkChannel(0, 1, None), ("LinkChannel.channel", "None")),
    (lambda: RadarConfig(range_m=-1.0), ("RadarConfig.range_m", "-1.0")),
    (lambda: RadarConfig(dropout_probability=math.inf), ("RadarConfig.dropout_probability", "inf")),
    (lambda: GripEstimatorConfig(mode=3), ("GripEstimatorConfig.mode", "3")),
    (lambda: GripEstimatorConfig(reference_mu=2.0), ("GripEstimatorConfig.reference_mu", "2.0")),
    (lambda: RoadFriction(mu=0.0), ("RoadFriction.mu", "0.0")),
    (lambda: FrictionPatch(10.0, 5.0, 0.5), ("FrictionPatch.end_m", "5.0")),
    (lambda: LagPlantConfig(lag_s=math.nan), ("LagPlantConfig.lag_s", "nan")),
    (lambda: LagPlantConfig(accel_min_mps2=1.0), ("LagPlantConfig.accel_min_mps2", "1.0")),
    (lambda: BRAKING(radar=None), ("Scenario.radar", "None")),
    (lambda: BRAKING(road=None), ("Scenario.road", "None")),
    (lambda: BRAKING(grip=None), ("Scenario.grip", "None")),
    (lambda: BRAKING(channel="5g"), ("Scenario.channel", "'5g'")),
    (lambda: BRAKING(seed=-1), ("Scenario.seed", "-1")),
    (lambda: BRAKING(seed=1.5), ("Scenario.seed", "1.5")),
    (lambda: BRAKING(duration_s=0.001), ("Scenario.duration_s=0.001", "step_s=0.01")),
    (lambda: BRAKING(step_s=0.03), ("sample_period_s", "0.03")),
    (lambda: BRAKING(duration_s=1e9), ("Scenario.duration_s=1000000000.0", "GiB")),
    (lambda: BRAKING(mu=0.3), ("Scenario.leader", "4.5 m/s²", "mu = 0.3")),
    (lambda: BRAKING(mu=-0.5), ("mu", "-0.5")),
    (lambda: BRAKING(controller="pid"), ("controller", "'pid'")),
    (lambda: BRAKING(time_gap_s=0.0), ("time_gap_s", "0.0")),
    (lambda: BRAKING(plant="beetle"), ("plant", "'beetle'")),
    (lambda: BRAKING(leader_decel_mps2=math.inf), ("leader_decel_mps2", "inf")),
    (lambda: BRAKING(faults=(None,)), ("Scenario.faults[0]", "None")),
    (lambda: BRAKING(faults=(RadarDropout(5, 1.0, 2.0),)), ("Scenario.faults[0].vehicle=5",)),
    (lambda: BRAKING(colour="red"), ("'colour'",)),
    (lambda: BRAKING(faults=(V2VOutage(2, 0.0, 200.0),)), ("sender=2", "nobody listens")),
    (lambda: BRAKING(faults=(V2VOutage(1, 0.0, 200.0, receiver=1),)), ("1 → 1", "not a link")),
    (lambda: BRAKING(link_channels=None), ("Scenario.link_channels", "None")),
    (lambda: scenarios.wet_patch(mu=0.5), ("patch_mu", "mu=0.5")),
    (lambda: RadarDropout(1, 0.0, "later"), ("RadarDropout.end_s", "'later'")),
    (lambda: scenarios.cut_in(n_vehicles=0), ("n_vehicles", "0")),
    (lambda: scenarios.stop_and_go(n_vehicles="5"), ("n_vehicles", "'5'")),
    (lambda: scenarios.paper_oscillation(period_s=-20.0), ("period_s", "-20.0")),
    (lambda: scenarios.wet_patch(patch_length_m=0.0), ("patch_length_m", "0.0")),
    (lambda: scenarios.make_scenario("highway"), ("scenario", "'highway'")),
    (lambda: RadarDropout(0, 1.0, 2.0), ("RadarDropout.vehicle", "0")),
    (lambda: RadarDropout(1, 2.0, 1.0), ("RadarDropout.end_s", "1.0")),
    (lambda: V2VOutage(-1, 0.0, 1.0), ("V2VOutage.sender", "-1")),
    (lambda: RadarReadingNaN(1, 0.0, 1.0, signal="speed"), ("RadarReadingNaN.signal", "'speed'")),
    (lambda: WrongGripEstimate(mu_estimate=0.0), ("WrongGripEstimate.mu_estimate", "0.0")),
    (lambda: SolverFault(1, math.nan, 1.0), ("SolverFault.start_s", "nan")),
    (lambda: LeaderSpec(ConstantSpeed(20.0), length_m=0.0), ("LeaderSpec.length_m", "0.0")),
    (lambda: ConstantSpeed(-3.0), ("ConstantSpeed.speed_mps", "-3.0")),
    (lambda: VehicleSpec("acc", 10.0, 20.0, 20.0), ("VehicleSpec.controller", "'acc'")),
    (lambda: Scenario("x", LeaderSpec(ConstantSpeed(1.0)), (), 1.0), ("Scenario.followers",)),
    (lambda: Scenario(3, BRAKING().leader, BRAKING().followers, 1.0), ("Scenario.name", "3")),
    (lambda: cacc_mpc.simulate("paper_braking"), ("Scenario", "str")),
    (lambda: cacc_mpc.simulate(BRAKING(**_SHORT), rng=42), ("rng", "42")),
    (lambda: metrics.traffic_flow_capacity(-1.0, 1.0), ("speed_mps", "-1.0")),
]


@pytest.mark.parametrize(("call", "words"), BAD_INPUTS, ids=[f"bad{k}" for k in range(len(BAD_INPUTS))])
def test_bad_input_is_rejected_naming_field_and_value(call, words):
    with pytest.raises((ConfigError, ConfigTypeError)) as caught:
        call()
    for word in words:
        assert word in str(caught.value), str(caught.value)


@pytest.fixture(scope="module")
def short_result():
    return cacc_mpc.simulate(BRAKING(**_SHORT))


@pytest.mark.parametrize(
    ("window", "words"),
    [
        (("a", 3.0), ("window_s[0]", "'a'")),
        ((1.0, math.nan), ("window_s[1]", "nan")),
        ((4.0, 2.0), ("(4.0, 2.0)",)),
        ((0.0, 9.0), ("end <= 5.0", "9.0")),
        (5.0, ("window_s", "5.0")),
    ],
)
def test_bad_metric_windows(short_result, window, words):
    for call in (metrics.summarize, metrics.string_gain):
        with pytest.raises((ConfigError, ConfigTypeError)) as caught:
            call(short_result, window_s=window)
        for word in words:
            assert word in str(caught.value)


@pytest.mark.parametrize(
    ("argv", "words"),
    [
        (["run", "paper_braking", "--mu", "0.3"], ("4.5 m/s²", "mu = 0.3")),
        (["run", "paper_braking", "--time-gap-s", "-1"], ("time_gap_s", "-1")),
        (["run", "paper_braking", "--seed", "-2"], ("Scenario.seed", "-2")),
        (["run", "cut_in", "--period-s", "10"], ("--period-s", "cut_in")),
    ],
)
def test_bad_cli_options(tmp_path, capsys, argv, words):
    assert main([*argv, "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    for word in words:
        assert word in err


def test_numpy_integers_are_accepted_as_seeds_and_counts():
    sc = scenarios.paper_oscillation(n_vehicles=np.int64(3), seed=np.int32(4), duration_s=1.0)
    assert sc.n_vehicles == 3 and sc.seed == 4 and type(sc.seed) is int


# --- deterministic faults: each has exactly its effect ------------------------------------


def _following(controller="cacc", **fields):
    """Two cars in steady following at 80 km/h behind a constant-speed leader."""
    return scenarios.paper_oscillation(controller=controller, n_vehicles=3, **{"duration_s": 20.0, **fields})


def test_v2v_outage_ages_the_messages_of_that_link_only():
    # car 1 hears nothing from the leader between 5 s and 8 s: at 8 s the newest message it
    # holds was sent before 5 s, so its age is between 3.0 s and 3.0 s + one period (0.1 s)
    # plus the latency; car 2's messages from car 1 are untouched: at most one period, the
    # 60 ms maximum latency and one 0.1 s loss delay old.
    r = cacc_mpc.simulate(_following(faults=(V2VOutage(0, 5.0, 8.0, receiver=1),)))
    k8 = round(7.99 / r.step_s)
    assert 2.99 <= r.msg_age_s[1, k8] <= 3.0 + 0.1 + 0.06
    assert np.nanmax(r.msg_age_s[2, 100:]) <= 0.1 + 0.06 + 0.1 + 1e-9
    in_outage = (r.time_s > 5.6) & (r.time_s < 8.0)
    assert (r.mode[1, in_outage] == Mode.SPACING_DEGRADED).all()  # the CACC says it is degraded
    assert (r.mode[1, r.time_s > 9.0] == Mode.SPACING).all()  # and recovers


@dataclass(frozen=True)
class RangeSpy(ControllerConfig):
    """Test controller: holds speed and logs the radar range it is given."""

    name = "range_spy_test"
    diagnostic_signals = ("seen_range_m",)

    def build(self, context):
        return _RangeSpy(self.sample_period_s)


class _RangeSpy:
    def __init__(self, sample_period_s):
        self.sample_period_s = sample_period_s

    def reset(self):
        pass

    def step(self, observation):
        return Command(0.0, Mode.SPACING, diagnostics=(observation.range_m,))


def test_radar_dropout_and_nan_reading_reach_the_controller_as_no_target():
    # a 0.5 s dropout and a 0.5 s NaN range-rate reading of car 2's radar: its controller is
    # given no target (R = NaN) exactly then, the true 30 m gap otherwise
    faults = (RadarDropout(2, 5.0, 5.5), RadarReadingNaN(2, 10.0, 10.5, signal="range_rate_mps"))
    follower = VehicleSpec(RangeSpy(), 30.0, 20.0, 20.0)
    sc = Scenario("spy", LeaderSpec(ConstantSpeed(20.0)), (follower, follower), duration_s=12.0, faults=faults)
    r = cacc_mpc.simulate(sc)
    seen = r["seen_range_m"][2]
    faulty = ((r.time_s >= 5.0) & (r.time_s < 5.5)) | ((r.time_s >= 10.0) & (r.time_s < 10.5))
    assert np.isnan(seen[faulty]).all()
    np.testing.assert_allclose(seen[~faulty], 30.0)
    np.testing.assert_allclose(r["seen_range_m"][1], 30.0)  # car 1 untouched


def test_wrong_grip_estimate_is_what_the_controller_sees():
    # the estimate says 0.8 on a 0.5 road for car 1 from 2 s on
    r = cacc_mpc.simulate(_following(mu=0.5, faults=(WrongGripEstimate(0.8, start_s=2.0, vehicle=1),)))
    assert (r.mu_estimate[1, r.time_s < 2.0] == 0.5).all()
    assert (r.mu_estimate[1, r.time_s >= 2.0] == 0.8).all()
    assert (r.mu_estimate[2] == 0.5).all() and (r.mu[1] == 0.5).all()


def test_wrong_grip_estimate_ends_with_its_window_and_leaves_the_estimator_alone():
    # the estimator keeps its reference 0.8 until a braking; a 0.3 reading for 10 s must not
    # be what it remembers afterwards
    grip = GripEstimatorConfig(mode="reference_until_braking")
    r = cacc_mpc.simulate(_following(duration_s=30.0, grip=grip, faults=(WrongGripEstimate(0.3, 0.0, 10.0),)))
    assert (r.mu_estimate[1:, r.time_s < 10.0] == 0.3).all()
    assert (r.mu_estimate[1:, r.time_s >= 10.0] == 0.8).all()


def test_forced_solver_failure_falls_back_and_stays_safe():
    # the MPC of car 2 is told its solve failed for 2 s of the hard braking: the fallback is
    # recorded, commands stay finite and within the tyre limit, and nobody collides
    sc = BRAKING(mu=0.8, controller="mpc", duration_s=170.0, faults=(SolverFault(2, 150.0, 152.0),))
    r = cacc_mpc.simulate(sc)
    window = (r.time_s >= 150.0) & (r.time_s < 152.0)
    assert (r.solver_status[2, window] == SolverStatus.FALLBACK).all()
    assert (r.solver_status[2, (r.time_s > 100.0) & (r.time_s < 150.0)] == SolverStatus.OPTIMAL).all()
    assert not r.collided
    assert np.isfinite(r.accel_cmd_mps2).all() and (r.accel_cmd_mps2[1:] >= -9.81 - 1e-9).all()


# --- result files ----------------------------------------------------------------------------


def test_save_returns_the_path_it_wrote_and_load_reads_it(tmp_path, short_result):
    path = short_result.save(tmp_path / "run")
    assert path == tmp_path / "run.npz" and path.is_file()
    loaded = Result.load(path)
    for name in ("position_m", "mode", "gap_m"):
        np.testing.assert_array_equal(loaded[name], short_result[name])
    assert short_result.save(tmp_path / "again.npz") == tmp_path / "again.npz"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["again.npz", "run.npz"]  # no partial files left


def test_numpy_scalars_in_configs_are_saved_and_no_partial_file_is_left(tmp_path):
    r = cacc_mpc.simulate(BRAKING(time_gap_s=np.float32(1.25), **_SHORT))
    loaded = Result.load(r.save(tmp_path / "f32"))
    assert loaded.metadata["time_gap_s"][1] == 1.25
    assert [p.name for p in tmp_path.iterdir()] == ["f32.npz"]


def test_bad_result_files_give_one_clear_error(tmp_path, short_result):
    good = short_result.save(tmp_path / "good.npz")
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, x=np.arange(3))
    single = tmp_path / "single.npy"
    np.save(single, np.arange(3))
    text = tmp_path / "text.npz"
    text.write_text("not a result")
    wrong_shape = tmp_path / "shape.npz"
    with np.load(good) as data:
        arrays = {k: data[k] for k in data.files}
    arrays["speed_mps"] = arrays["speed_mps"][:, :10]
    np.savez(wrong_shape, **arrays)
    float_mode = tmp_path / "float_mode.npz"
    np.savez(float_mode, **{**arrays, "speed_mps": short_result.speed_mps, "mode": short_result.mode.astype(float)})
    newer = tmp_path / "newer.npz"
    arrays = {k: v for k, v in arrays.items()}
    arrays["speed_mps"] = short_result.speed_mps
    arrays["meta"] = np.array(
        str(arrays["meta"]).replace(f'"format_version": {FILE_FORMAT_VERSION}', '"format_version": 99')
    )
    np.savez(newer, **arrays)
    cases = {
        tmp_path / "missing.npz": "no result file",
        truncated: "not a readable cacc_mpc result file",
        foreign: "no 'meta' entry",
        single: "not a .npz (zip) archive",
        text: "not a .npz (zip) archive",
        float_mode: "mode has shape",
        wrong_shape: "speed_mps has shape (3, 10)",
        newer: "format version 99 is newer",
    }
    for path, words in cases.items():
        with pytest.raises(ResultFileError) as caught:
            Result.load(path)
        message = str(caught.value)
        assert words in message and str(path) in message and "allow_pickle" not in message, message
    assert zipfile.is_zipfile(good)


# --- magnitudes, initial states, tuple fields, NumPy scalars ---------------------------------

MORE_BAD_INPUTS = [
    (lambda: RoadFriction(time_changes=(5.0,)), ("RoadFriction.time_changes[0]", "5.0", "((time_s, mu),)")),
    (lambda: RoadFriction(time_changes=5.0), ("RoadFriction.time_changes", "5.0")),
    (lambda: RoadFriction(patches=FrictionPatch(0.0, 10.0, 0.5)), ("RoadFriction.patches", "FrictionPatch(")),
    (lambda: RoadFriction(patches=(None,)), ("RoadFriction.patches[0]", "None")),
    (lambda: PiecewiseSpeed(20.0, SpeedChange(1.0, 10.0, 1.0)), ("PiecewiseSpeed.changes", "SpeedChange(")),
    (lambda: LeaderSpec(ConstantSpeed(20.0), initial_position_m=1e17), ("LeaderSpec.initial_position_m", "1e+17")),
    (lambda: VehicleSpec(CTGConfig(), 1e17, 20.0, 20.0), ("VehicleSpec.initial_gap_m", "1e+17")),
    # the gaps add up: the fifth follower 2e6 m behind each car ahead (4.1 m long) is at
    # -5·(2e6 + 4.1) = -10000020.5 m
    (
        lambda: Scenario("far", LeaderSpec(ConstantSpeed(20.0)), (VehicleSpec(CTGConfig(), 2e6, 20.0, 20.0),) * 9, 1.0),
        ("Scenario.followers[4]", "-10000020.5", "1e+07"),
    ),
    # beyond the lag plant's drivetrain limit +3 m/s² (and its brake limit -10 m/s²)
    (
        lambda: VehicleSpec(CTGConfig(), 30.0, 20.0, 20.0, initial_accel_mps2=50.0),
        ("initial_accel_mps2", "50.0", "3.0"),
    ),
    (lambda: VehicleSpec(CTGConfig(), 30.0, 20.0, 20.0, initial_accel_mps2=-11.0), ("initial_accel_mps2", "-11.0")),
    # within the brakes but beyond the tyres: mu·g = 0.5·9.81 = 4.905 m/s² on a wet road
    (
        lambda: Scenario(
            "wet",
            LeaderSpec(ConstantSpeed(20.0)),
            (VehicleSpec(CTGConfig(), 30.0, 20.0, 20.0, initial_accel_mps2=-6.0),),
            1.0,
            road=RoadFriction(mu=0.5),
        ),
        ("Scenario.followers[0].initial_accel_mps2=-6.0", "4.91 m/s²", "mu = 0.5"),
    ),
    (lambda: ChannelConfig(latency_mean_s=np.bool_(True)), ("ChannelConfig.latency_mean_s", "True", "bool")),
    (lambda: BRAKING(step_s=np.float32(0.003)), ("sample_period_s", "3.33333", "whole number")),
]


@pytest.mark.parametrize(("call", "words"), MORE_BAD_INPUTS, ids=[f"more{k}" for k in range(len(MORE_BAD_INPUTS))])
def test_more_bad_input_is_rejected_naming_field_and_value(call, words):
    test_bad_input_is_rejected_naming_field_and_value(call, words)


def test_initial_states_at_the_limits_are_accepted():
    # |a(0)| = mu·g exactly on a dry road is a state a car can be in, and 1e7 m is allowed
    follower = VehicleSpec(CTGConfig(), 30.0, 20.0, 20.0, initial_accel_mps2=-0.8 * 9.81)
    sc = Scenario("edge", LeaderSpec(ConstantSpeed(20.0), initial_position_m=1e7), (follower,), 1.0)
    r = cacc_mpc.simulate(sc)
    assert r.position_m[0, 0] == 1e7 and r.gap_m[1, 0] == 30.0  # the gap survives the rounding exactly


def test_numpy_scalars_are_stored_as_python_numbers():
    # every config normalises NumPy scalars, so equal configs hash the same and print alike
    sc = BRAKING(step_s=np.float32(0.01), time_gap_s=np.float64(1.25), duration_s=np.int64(2))
    assert type(sc.step_s) is float and type(sc.duration_s) is int and sc.n_steps == 201
    assert type(sc.followers[0].controller.time_gap_s) is float
    channel = ChannelConfig(latency_mean_s=np.float32(0.5), latency_max_s=np.float64(0.5), random_phase=np.bool_(False))
    assert channel == ChannelConfig(latency_mean_s=0.5, latency_max_s=0.5, random_phase=False)
    assert type(channel.latency_mean_s) is float and type(channel.random_phase) is bool
    road = RoadFriction(np.float32(0.5), time_changes=((np.int64(3), np.float64(0.8)),))
    assert road == RoadFriction(0.5, time_changes=((3, 0.8),)) and type(road.time_changes[0][0]) is int
    assert type(V2VOutage(np.int64(1), np.float32(2.0), 3.0).sender) is int
    assert type(ConstantSpeed(np.float32(20.0)).speed_mps) is float
    # float32 0.01 is 0.00999999977648…: the 0.1 s controller period is 10.0000002 steps, a
    # whole number within the stated tolerance, and the run works
    r = cacc_mpc.simulate(sc)
    assert r.time_s[-1] == pytest.approx(2.0, rel=1e-6) and not r.collided


def test_bool_is_not_a_number_even_from_numpy():
    for call in (lambda: ChannelConfig(latency_mean_s=True), lambda: RadarConfig(range_m=np.bool_(True))):
        with pytest.raises(ConfigTypeError, match="must be a number"):
            call()
