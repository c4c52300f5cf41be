"""Scenario files (cacc_mpc.scenario_files): every field of the scenario tree round-trips
through TOML to an equal Scenario, runs of a re-loaded scenario are bit-identical, and a bad
file gets the API's errors plus its own (size, kind of file, format, keys, types)."""

from __future__ import annotations

import dataclasses
import math
import os
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest
import tomllib

import cacc_mpc
from cacc_mpc import ConfigError, ConfigTypeError, Scenario, scenario_files, scenarios
from cacc_mpc.channel import ChannelConfig, LinkChannel
from cacc_mpc.controllers import CTGConfig, IDMConfig, MPCConfig, PloegConfig
from cacc_mpc.controllers.base import CONTROLLERS
from cacc_mpc.controllers.cruise import CruiseConfig
from cacc_mpc.faults import RadarDropout, RadarReadingNaN, SolverFault, V2VOutage, WrongGripEstimate
from cacc_mpc.leader import ConstantSpeed, PiecewiseSpeed, SineSpeed, SpeedChange
from cacc_mpc.plants import DetailedPlantConfig, LagPlantConfig
from cacc_mpc.road import FrictionPatch, RoadFriction
from cacc_mpc.scenario import LeaderSpec, VehicleSpec
from cacc_mpc.scenario_files import MAX_FILE_BYTES
from cacc_mpc.sensors import GripEstimatorConfig, RadarConfig


def round_trip(sc: Scenario) -> Scenario:
    return Scenario.from_toml(sc.to_toml())


def busy_scenario() -> Scenario:
    """Every kind of table and a non-default value in most fields: faults of all five types
    (None and set receivers/vehicles, inf and finite windows), link overrides (one switched
    off), a time change and two patches of μ, noisy radar, the estimated-grip mode, the
    predecessor-leader topology, Gilbert–Elliott loss with a set loss delay, a 2⁷⁰ seed, a
    description with quotes, a line break and non-ASCII text, and followers with the MPC
    (non-default fields, Nones set), Ploeg's law, the IDM (desired speed set) and the
    detailed plant (one engine-map point changed), one entering the lane late, one leaving
    it and one without V2V."""
    mpc = MPCConfig(horizon=30, solver="osqp", degraded_time_gap_s=1.4, model_lag_s=0.42, terminal_cost="diagonal")
    detailed = DetailedPlantConfig(gear_ratios=(4.0, 2.37, 1.556, 1.155, 0.859, 0.686), road_grade=0.01)
    followers = (
        VehicleSpec(mpc, 30.0, 25.0, 27.0, plant=detailed, initial_accel_mps2=-0.25),
        VehicleSpec(PloegConfig(time_gap_s=0.8, cap_at_set_speed=False), 25.0, 25.0, 27.0, length_m=4.5),
        VehicleSpec(IDMConfig(desired_speed_mps=26.5), 40.0, 25.0, 27.0, connected=False),
        VehicleSpec(CTGConfig(), 35.0, 25.0, 27.0, in_lane_until_s=15.0, plant=LagPlantConfig(lag_s=0.3)),
        VehicleSpec(CruiseConfig(), 50.0, 25.0, 25.0, in_lane_from_s=5.0),
    )
    channel = ChannelConfig(
        loss_model="gilbert_elliott",
        loss_probability=0.05,
        burst_mean_length=3.0,
        loss_delay_s=0.05,
        topology="predecessor_leader",
        random_phase=False,
    )
    return Scenario(
        name="busy",
        leader=LeaderSpec(
            SineSpeed(25.0, 1.0, 20.0, start_time_s=2.0), initial_position_m=-0.0, length_m=4.6, connected=True
        ),
        followers=followers,
        duration_s=20.0,
        step_s=0.01,
        road=RoadFriction(0.8, (FrictionPatch(-50.0, 10.0, 0.5), FrictionPatch(200.0, 260.0, 0.3)), ((5.0, 0.7),)),
        channel=channel,
        link_channels=(
            LinkChannel(0, 2, ChannelConfig(enabled=False)),
            LinkChannel(0, 1, dataclasses.replace(channel, latency_mean_s=0.04)),
        ),
        radar=RadarConfig(
            range_m=120.0, range_noise_std_m=0.1, range_rate_noise_std_mps=0.05, dropout_probability=0.02
        ),
        grip=GripEstimatorConfig(mode="reference_until_braking", reference_mu=0.7, decel_threshold_mps2=1.5),
        seed=2**70 + 3,
        description='a "busy" run:\nμ patches, ∞ windows',
        faults=(
            V2VOutage(sender=1, start_s=3.0, end_s=4.0),
            V2VOutage(sender=0, start_s=3.0, end_s=math.inf, receiver=1),
            RadarDropout(vehicle=2, start_s=6.0, end_s=6.5),
            RadarReadingNaN(vehicle=3, start_s=7.0, end_s=7.2, signal="range_rate_mps"),
            WrongGripEstimate(mu_estimate=0.9),
            WrongGripEstimate(mu_estimate=0.4, start_s=1.0, end_s=2.0, vehicle=1),
            SolverFault(vehicle=1, start_s=8.0, end_s=8.3),
        ),
    )


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("name", sorted(scenarios.SCENARIOS))
def test_every_factory_at_its_defaults_round_trips(name):
    sc = scenarios.SCENARIOS[name]()
    back = round_trip(sc)
    assert back == sc
    assert back.to_toml() == sc.to_toml()  # and writes the same text again


NON_DEFAULT = {
    "paper_braking wet, mpc with non-default fields": lambda: scenarios.paper_braking(
        mu=0.5, controller=MPCConfig(time_gap_s=0.9, horizon=40, solver="osqp", keep_safe_gap=False, model_lag_s=0.45)
    ),
    "paper_braking, detailed plant and faults": lambda: scenarios.paper_braking(
        controller="mpc",
        plant="detailed",
        faults=(V2VOutage(sender=1, start_s=148.0, end_s=160.0), SolverFault(vehicle=2, start_s=150.0, end_s=151.0)),
    ),
    "paper_oscillation, link channels": lambda: scenarios.paper_oscillation(
        20.0,
        "cacc",
        n_vehicles=4,
        link_channels=(
            LinkChannel(1, 3, ChannelConfig(enabled=False)),
            LinkChannel(0, 1, ChannelConfig(latency_mean_s=0.05, latency_max_s=0.1, loss_probability=0.2)),
        ),
    ),
    "wet_patch, ploeg": lambda: scenarios.wet_patch("ploeg", patch_mu=0.2, patch_start_m=900.0, patch_length_m=50.0),
    "mixed_platoon, per-car laws, plants and V2V": lambda: scenarios.mixed_platoon(
        "cacc",
        controllers=("cacc", "idm", "mpc", "ploeg", "acc_spacing_to_parabolic"),
        plants=("lag", "lag", "detailed", LagPlantConfig(lag_s=0.2), "lag"),
        connected=(True, False, True, True, False),
    ),
    "mixed_platoon, lags": lambda: scenarios.mixed_platoon("ploeg", lags_s=(0.3, 0.5, 0.7, 0.4)),
    "cut_out, slow car revealed": lambda: scenarios.cut_out("ctg", revealed_speed_mps=10.0, revealed_gap_m=60.0),
    "merge with an IDM merger": lambda: scenarios.merge("cacc", merger="idm", merge_ahead_of=3),
    "stop_and_go, predecessor topology": lambda: scenarios.stop_and_go(
        "cacc_h_mod_gains", cycles=2, channel=ChannelConfig(topology="predecessor", loss_model="bernoulli")
    ),
    "busy": busy_scenario,
}


@pytest.mark.parametrize("label", sorted(NON_DEFAULT))
def test_scenarios_with_non_default_settings_round_trip(label):
    sc = NON_DEFAULT[label]()
    assert round_trip(sc) == sc


def _assert_every_field_written(obj, table, where="top"):
    """Every field of every dataclass is a key of its table or listed in its none array."""
    names = {f.name for f in dataclasses.fields(obj)}
    tags = {"format", "name", "type"} - names  # the version and the class tags are no fields
    written = set(table) - tags - {"none"}
    assert written | set(table.get("none", [])) == names, where
    assert not written & set(table.get("none", [])), where
    for f in dataclasses.fields(obj):
        value = getattr(obj, f.name)
        items = value if isinstance(value, tuple) else (value,)
        subtables = table.get(f.name)
        subtables = subtables if isinstance(subtables, list) else [subtables]
        for k, (item, sub) in enumerate(zip(items, subtables, strict=True)):
            if dataclasses.is_dataclass(item):
                _assert_every_field_written(item, sub, f"{where}.{f.name}[{k}]")


def test_every_field_of_every_table_is_written():
    sc = busy_scenario()
    _assert_every_field_written(sc, tomllib.loads(sc.to_toml()))


def test_busy_scenario_values_survive_exactly():
    back = round_trip(busy_scenario())
    assert back.seed == 2**70 + 3
    assert back.description == 'a "busy" run:\nμ patches, ∞ windows'
    assert math.copysign(1.0, back.leader.initial_position_m) == -1.0  # -0.0 stays -0.0
    assert back.faults[1].end_s == math.inf and back.faults[0].receiver is None
    assert back.followers[0].controller.model_lag_s == 0.42
    assert back.followers[2].controller.desired_speed_mps == 26.5
    assert back.channel.loss_delay_s == 0.05 and back.link_channels[0].channel.loss_delay_s is None
    assert type(back.followers[4].controller) is CruiseConfig
    assert back.road.time_changes == ((5.0, 0.7),)


def test_inf_is_written_as_toml_inf_and_none_as_the_none_array():
    text = scenarios.paper_braking().to_toml()
    table = tomllib.loads(text)
    assert "in_lane_until_s = inf" in text
    assert table["leader"]["in_lane_until_s"] == math.inf
    assert table["channel"]["none"] == ["loss_delay_s"]
    assert "loss_delay_s" not in table["channel"]
    assert text.splitlines()[1] == "format = 1"


def test_a_float_is_written_as_its_shortest_repr_and_read_back_to_the_same_bits():
    speed = 100.0 / 3.6  # 27.77777777777778, not a short decimal
    sc = scenarios.paper_braking(seed=1).replace(duration_s=math.nextafter(200.0, 300.0))
    back = round_trip(sc)
    assert back.duration_s.hex() == sc.duration_s.hex()
    assert back.followers[0].set_speed_mps.hex() == speed.hex()


def test_an_integer_given_for_a_float_field_is_read_as_that_float():
    text = scenarios.paper_braking().to_toml().replace("duration_s = 200.0", "duration_s = 200")
    back = Scenario.from_toml(text)
    assert type(back.duration_s) is float and back.duration_s == 200.0


# --------------------------------------------------------------------------- None and defaults


@dataclass(frozen=True, kw_only=True)
class OptionalGapCTG(CTGConfig):
    """A user's law (a CTG with a field whose default is a number but may be None)."""

    name: ClassVar[str] = "ctg_optional_gap_test"
    extra_gap_m: float | None = 1.5


@pytest.fixture
def registered_user_law(monkeypatch):
    monkeypatch.setitem(CONTROLLERS._classes, OptionalGapCTG.name, OptionalGapCTG)
    return OptionalGapCTG


def test_a_field_with_a_number_default_set_to_none_reads_back_as_none(registered_user_law):
    sc = scenarios.paper_braking(controller=registered_user_law(extra_gap_m=None))
    table = tomllib.loads(sc.to_toml())
    # every None field is listed: the user's, and the CTG's emergency brake (off by default)
    assert table["followers"][0]["controller"]["none"] == ["emergency_accel_min_mps2", "extra_gap_m"]
    back = round_trip(sc)
    assert back.followers[0].controller.extra_gap_m is None  # not the default 1.5
    assert back == sc
    set_back = round_trip(scenarios.paper_braking(controller=registered_user_law(extra_gap_m=0.25)))
    assert set_back.followers[0].controller.extra_gap_m == 0.25


def test_an_unregistered_controller_config_is_an_error_naming_it():
    sc = scenarios.paper_braking(controller=OptionalGapCTG())
    with pytest.raises(
        ConfigError, match=r"followers\[0\]\.controller: .*OptionalGapCTG is not a registered controller"
    ):
        sc.to_toml()


def test_a_registered_user_law_is_unknown_where_it_is_not_registered(registered_user_law, monkeypatch):
    text = scenarios.paper_braking(controller=registered_user_law()).to_toml()
    monkeypatch.delitem(CONTROLLERS._classes, registered_user_law.name)
    with pytest.raises(
        ConfigError,
        match=r"\[followers\[0\]\.controller\] needs name = a registered controller .*"
        r"got name = 'ctg_optional_gap_test'",
    ):
        Scenario.from_toml(text)


def test_a_short_hand_written_file_takes_the_defaults():
    text = """
format = 1
name = "short"
duration_s = 10.0

[leader.profile]
type = "ConstantSpeed"
speed_mps = 20.0

[[followers]]
initial_gap_m = 30.0
initial_speed_mps = 20.0
set_speed_mps = 25.0
controller = { name = "cacc", time_gap_s = 0.8 }
"""
    expected = Scenario(
        "short",
        LeaderSpec(ConstantSpeed(20.0)),
        (VehicleSpec(cacc_mpc.controllers.CACCAddOnsConfig(time_gap_s=0.8), 30.0, 20.0, 25.0),),
        10.0,
    )
    assert Scenario.from_toml(text) == expected


# --------------------------------------------------------------------------- bit-identical runs


def _assert_same_run(a, b):
    timings = {"solve_time_s", "qp_update_time_s", "wall_time_s"}  # wall-clock measurements
    for f in dataclasses.fields(a):
        if f.name in timings:
            continue
        x, y = getattr(a, f.name), getattr(b, f.name)
        if isinstance(x, np.ndarray):
            assert x.dtype == y.dtype and x.tobytes() == y.tobytes(), f.name
        elif f.name == "metadata":
            assert repr(x) == repr(y)  # NaN entries compare by their text
        elif isinstance(x, dict):
            assert x.keys() == y.keys(), f.name
            for key in x.keys() - timings:
                assert x[key].tobytes() == y[key].tobytes(), f"{f.name}[{key}]"
        else:
            assert x == y, f.name


SHORT_RUNS = {
    "cacc, Gilbert–Elliott loss, noisy radar": lambda: scenarios.paper_oscillation(
        20.0,
        "cacc",
        n_vehicles=4,
        duration_s=30.0,
        seed=7,
        channel=ChannelConfig(loss_model="gilbert_elliott", loss_probability=0.1),
        radar=RadarConfig(range_noise_std_m=0.2, dropout_probability=0.05),
    ),
    "mixed platoon with the mpc on the detailed plant": lambda: scenarios.mixed_platoon(
        "cacc", controllers=("mpc", "idm", "cacc"), plants=("detailed", "lag", "lag"), duration_s=25.0
    ),
    "cut_out": lambda: scenarios.cut_out("acc", duration_s=15.0),
    "busy": busy_scenario,
}


@pytest.mark.parametrize("label", sorted(SHORT_RUNS))
def test_a_reloaded_scenario_runs_bit_identically(label, tmp_path):
    sc = SHORT_RUNS[label]()
    path = tmp_path / "run.toml"
    path.write_text(sc.to_toml(), encoding="utf-8")
    back = Scenario.from_toml(path)
    assert back == sc
    _assert_same_run(cacc_mpc.simulate(sc), cacc_mpc.simulate(back))


@pytest.mark.parametrize("name", sorted(scenarios.SCENARIOS))
def test_every_built_in_scenario_reloaded_gives_the_same_run(name):
    # each factory at its defaults (its first 12 s: every car, channel and sensor is drawn)
    sc = dataclasses.replace(scenarios.SCENARIOS[name](), duration_s=12.0)
    back = Scenario.from_toml(sc.to_toml())
    _assert_same_run(cacc_mpc.simulate(sc), cacc_mpc.simulate(back))


# --------------------------------------------------------------------------- sources and files


def test_path_str_and_text_are_all_accepted(tmp_path):
    sc = scenarios.cut_in()
    path = tmp_path / "cut in.toml"
    path.write_text(sc.to_toml(), encoding="utf-8")
    assert Scenario.from_toml(path) == Scenario.from_toml(str(path)) == Scenario.from_toml(sc.to_toml()) == sc


def test_a_byte_order_mark_is_accepted(tmp_path):
    sc = scenarios.cut_in()
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + sc.to_toml().encode())
    assert Scenario.from_toml(path) == sc


def test_a_missing_file_a_directory_a_fifo_and_a_device_are_refused(tmp_path):
    with pytest.raises(ConfigError, match=r"scenario file '.*nothing\.toml' does not exist"):
        Scenario.from_toml(tmp_path / "nothing.toml")
    with pytest.raises(ConfigError, match="is not a regular file"):
        Scenario.from_toml(tmp_path)
    fifo = tmp_path / "pipe.toml"
    os.mkfifo(fifo)
    with pytest.raises(ConfigError, match="is not a regular file"):  # refused at once, no writer waited for
        Scenario.from_toml(fifo)
    with pytest.raises(ConfigError, match="is not a regular file"):
        Scenario.from_toml("/dev/zero")


def test_the_size_cap_is_one_mebibyte_to_the_byte(tmp_path):
    text = scenarios.cut_in().to_toml()
    pad = MAX_FILE_BYTES - len(text.encode()) - 2  # "#" + padding + "\n" fill the file to exactly the cap
    exact = text + "#" + "x" * pad + "\n"
    assert len(exact.encode()) == MAX_FILE_BYTES == 1_048_576
    path = tmp_path / "exact.toml"
    path.write_text(exact, encoding="utf-8")
    assert Scenario.from_toml(path) == scenarios.cut_in()
    path.write_text(exact + "\n", encoding="utf-8")
    with pytest.raises(ConfigError, match="larger than 1048576 bytes"):
        Scenario.from_toml(path)
    with pytest.raises(ConfigError, match="scenario text is larger than 1048576 bytes"):
        Scenario.from_toml(exact + "\n")


def test_the_size_cap_holds_a_platoon_of_330_detailed_mpc_cars():
    def size(n):
        return len(scenarios.mixed_platoon("mpc", controllers=("mpc",) * n, plant="detailed").to_toml().encode())

    per_car = size(3) - size(2)
    assert 2500 < per_car < 3200  # the docstring of MAX_FILE_BYTES says 3.1 kB (the MPC's connected fields)
    assert MAX_FILE_BYTES // per_car >= 330


def test_not_utf8_not_toml_and_too_deep_are_refused(tmp_path):
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'format = 1\nname = "caf\xe9"\n')  # é in Latin-1 at byte 11 + 11 = 22
    with pytest.raises(ConfigError, match=r"is not UTF-8 text \(byte 22\)"):
        Scenario.from_toml(path)
    with pytest.raises(ConfigError, match=r"scenario text is not valid TOML: .*line 2"):
        Scenario.from_toml("format = 1\nname = \n")
    with pytest.raises(ConfigError, match="nests arrays or tables too deeply"):
        Scenario.from_toml("format = 1\nx = " + "[" * 100_000 + "]" * 100_000 + "\n")


def test_one_line_of_toml_is_taken_for_a_path_and_the_error_says_so():
    with pytest.raises(
        ConfigError, match=r"'format = 1' does not exist \(TOML text is read as text only when it holds"
    ):
        Scenario.from_toml("format = 1")


def test_a_source_that_is_neither_text_nor_a_path_is_a_type_error():
    with pytest.raises(ConfigTypeError, match=r"needs TOML text or the path of a \.toml file, got b'format = 1"):
        Scenario.from_toml(b"format = 1\n")  # type: ignore[arg-type]


# --------------------------------------------------------------------------- the format key


@pytest.mark.parametrize(
    ("line", "error", "message"),
    [
        ("", ConfigError, "scenario text: no 'format' key: a cacc_mpc scenario file starts with format = 1"),
        (
            "format = 2",
            ConfigError,
            r"format = 2 is not a scenario-file format this cacc_mpc .* reads \(it reads format = 1\)",
        ),
        ('format = "1"', ConfigTypeError, r"format must be an integer, got '1' \(string\)"),
    ],
)
def test_the_format_key_is_required_and_must_be_1(line, error, message):
    text = scenarios.cut_in().to_toml().replace("format = 1", line)
    with pytest.raises(error, match=message):
        Scenario.from_toml(text)


# --------------------------------------------------------------------------- keys and types


def _edit(text: str, old: str, new: str) -> str:
    assert old in text, old
    return text.replace(old, new, 1)


def test_unknown_keys_are_refused_naming_the_key_and_the_table():
    text = scenarios.paper_braking().to_toml()
    with pytest.raises(ConfigError, match=r"the top-level table \(Scenario\) has no field\(s\) 'durations'"):
        Scenario.from_toml(_edit(text, "duration_s = 200.0", "durations = 200.0"))
    with pytest.raises(
        ConfigError,
        match=r"\[followers\[0\]\.controller\] \(CommercialACCConfig\) has no field\(s\) "
        r"'time_gap'",
    ):
        Scenario.from_toml(_edit(text, "time_gap_s = 1.1", "time_gap = 1.1"))
    with pytest.raises(ConfigError, match=r"\[channel\] \(ChannelConfig\) none = \[\.\.\.\] has no field\(s\) 'loss'"):
        Scenario.from_toml(_edit(text, '"loss_delay_s"', '"loss"'))
    with pytest.raises(ConfigError, match=r"\[leader\.profile\] \(PiecewiseSpeed\) has no field\(s\) 'name'"):
        Scenario.from_toml(_edit(text, 'type = "PiecewiseSpeed"', 'type = "PiecewiseSpeed"\nname = "x"'))


def test_an_unknown_class_name_lists_the_known_ones():
    text = scenarios.paper_braking().to_toml()
    with pytest.raises(
        ConfigError,
        match=r"\[leader\.profile\] needs type = one of 'ConstantSpeed', 'PiecewiseSpeed', "
        r"'SineSpeed', got type = 'Piecewise'",
    ):
        Scenario.from_toml(_edit(text, 'type = "PiecewiseSpeed"', 'type = "Piecewise"'))
    with pytest.raises(
        ConfigError,
        match=r"\[followers\[0\]\.plant\] needs name = a registered plant 'detailed', "
        r"'lag', got name = 'lagg'",
    ):
        Scenario.from_toml(_edit(text, 'name = "lag"', 'name = "lagg"'))


@pytest.mark.parametrize(
    ("old", "new", "error", "message"),
    [
        (
            "duration_s = 200.0",
            'duration_s = "200"',
            ConfigTypeError,
            r"duration_s must be a number, got '200' \(string\)",
        ),
        ("seed = 0", "seed = 1.5", ConfigTypeError, r"seed must be an integer, got 1\.5 \(float\)"),
        (
            "connected = true",
            "connected = 1",
            ConfigTypeError,
            r"leader\.connected must be true or false, got 1 \(integer\)",
        ),
        ('mode = "known"', "mode = 3", ConfigTypeError, r"grip\.mode must be a string, got 3 \(integer\)"),
        (
            "link_channels = []",
            "link_channels = 0",
            ConfigTypeError,
            r"link_channels must be an array, got 0 \(integer\)",
        ),
        ("faults = []", "faults = [3]", ConfigTypeError, r"faults\[0\] must be a table, got 3 \(integer\)"),
        (
            "time_changes = []",
            "time_changes = [[1.0]]",
            ConfigError,
            r"road\.time_changes\[0\] must hold 2 values, got 1",
        ),
        (
            "time_changes = []",
            'time_changes = [[1.0, "wet"]]',
            ConfigTypeError,
            r"road\.time_changes\[0\]\[1\] must be a number, got 'wet' \(string\)",
        ),
        (
            "lag_s = 0.5",
            "lag_s = 1e999999",
            ConfigError,
            r"\[followers\[0\]\.plant\]: LagPlantConfig\.lag_s must be finite, got inf",
        ),
        ("seed = 0", "seed = 2024-01-01", ConfigTypeError, r"seed must be an integer, got datetime\.date"),
    ],
)
def test_wrong_types_are_named(old, new, error, message):
    text = scenarios.paper_braking().to_toml()
    with pytest.raises(error, match=message):
        Scenario.from_toml(_edit(text, old, new))


def test_a_missing_required_key_and_a_value_given_twice_are_refused():
    text = scenarios.paper_braking().to_toml()
    with pytest.raises(
        ConfigError,
        match=r"\[followers\[0\]\] \(VehicleSpec\) needs the key 'initial_gap_m' "
        r"\(VehicleSpec\.initial_gap_m has no default\)",
    ):
        Scenario.from_toml(_edit(text, "initial_gap_m = 140.0\n", ""))
    with pytest.raises(ConfigError, match=r"\[channel\] \(ChannelConfig\) gives 'loss_delay_s' a value and lists it"):
        Scenario.from_toml(_edit(text, "topology =", "loss_delay_s = 0.1\ntopology ="))


def test_the_api_checks_run_on_load_with_the_same_error_and_message():
    text = scenarios.paper_braking().to_toml()
    cases = [
        (
            "initial_gap_m = 140.0",
            "initial_gap_m = -1.0",
            lambda: VehicleSpec(cacc_mpc.controllers.CommercialACCConfig(), -1.0, 25.0, 25.0),
            "[followers[0]]",
        ),
        (
            "time_gap_s = 1.1",
            "time_gap_s = -1.1",
            lambda: cacc_mpc.controllers.CommercialACCConfig(time_gap_s=-1.1),
            "[followers[0].controller]",
        ),
        ("mu = 0.8", "mu = 2.0", lambda: RoadFriction(mu=2.0), "[road]"),
        ('topology = "two_predecessors"', 'topology = "ring"', lambda: ChannelConfig(topology="ring"), "[channel]"),
        ("accel_mps2 = 4.5", "accel_mps2 = 0.0", lambda: SpeedChange(150.0, 8.0, 0.0), "[leader.profile.changes[0]]"),
        ("step_s = 0.01", "step_s = 0.03", lambda: scenarios.paper_braking(step_s=0.03), "the top-level table"),
    ]
    for old, new, api, where in cases:
        with pytest.raises((ConfigError, ConfigTypeError)) as api_error:
            api()
        with pytest.raises(type(api_error.value)) as file_error:
            Scenario.from_toml(_edit(text, old, new))
        assert str(file_error.value) == f"scenario text: {where}: {api_error.value}"


def test_a_scenario_level_check_still_runs_on_load():
    sc = scenarios.paper_braking()
    text = _edit(sc.to_toml(), "link_channels = []", "link_channels = [{ sender = 0, receiver = 5, channel = {} }]")
    with pytest.raises(
        ConfigError,
        match=r"scenario text: the top-level table: Scenario\.link_channels\[0\]\.receiver=5 "
        "is beyond the last vehicle 2",
    ):
        Scenario.from_toml(text)


def test_a_reserved_key_as_a_field_name_is_an_error_on_write(monkeypatch):
    @dataclass(frozen=True, kw_only=True)
    class NoneFieldCTG(CTGConfig):
        name: ClassVar[str] = "ctg_none_field_test"
        none: float = 1.0

    monkeypatch.setitem(CONTROLLERS._classes, NoneFieldCTG.name, NoneFieldCTG)
    with pytest.raises(ConfigError, match=r"NoneFieldCTG\.none at \[followers\[0\]\.controller\] cannot be written"):
        scenarios.paper_braking(controller=NoneFieldCTG()).to_toml()


def test_the_module_knows_every_config_class_of_the_tree():
    """Every registered controller and plant, the cruise control and every union member can
    be written and read (one instance each at its defaults, where it has defaults)."""
    for name in CONTROLLERS.names():
        sc = scenarios.paper_braking(controller=name)
        assert round_trip(sc) == sc, name
    for plant in ("lag", "detailed"):
        sc = scenarios.paper_braking(plant=plant)
        assert round_trip(sc) == sc, plant
    for profile in (ConstantSpeed(20.0), PiecewiseSpeed(20.0), SineSpeed(20.0, 1.0, 30.0)):
        sc = Scenario("p", LeaderSpec(profile), (VehicleSpec(CruiseConfig(), 30.0, 20.0, 20.0),), 5.0)
        assert round_trip(sc) == sc, profile
    assert scenario_files.FORMAT_VERSION == 1
