"""The plant interface: registry, a user-defined plant, mixed plants, recorded plant signals,
and runs stopped on a non-finite command or state."""

from __future__ import annotations

import math
import pickle
from dataclasses import dataclass
from typing import ClassVar

import numpy as np
import pytest

import cacc_mpc
from cacc_mpc import scenarios
from cacc_mpc.controllers import Command, ControllerConfig, Mode, Observation
from cacc_mpc.errors import ConfigError, ConfigTypeError, SimulationError
from cacc_mpc.leader import ConstantSpeed
from cacc_mpc.plants import LagPlantConfig, PlantConfig, available_plants, plant_config
from cacc_mpc.result import Result
from cacc_mpc.scenario import LeaderSpec, Scenario, VehicleSpec


@dataclass(frozen=True)
class PointMass(PlantConfig):
    """Test plant: a = a_des exactly (no lag), recording the force m·a it applies."""

    name: ClassVar[str] = "point_mass_test"
    recorded_signals: ClassVar[tuple[str, ...]] = ("force_n",)
    mass_kg: float = 1000.0

    @property
    def lag_s(self) -> float:
        return 0.0

    @classmethod
    def build_bank(cls, configs, step_s, speed_mps, accel_mps2):
        return _PointMassBank([c.mass_kg for c in configs], step_s)


class _PointMassBank:
    def __init__(self, mass_kg, step_s):
        self.mass_kg = np.array(mass_kg)
        self.step_s = step_s

    def step(self, position_m, speed_mps, accel_mps2, accel_cmd_mps2, mu):
        dt = self.step_s
        position_m += speed_mps * dt + 0.5 * accel_cmd_mps2 * dt * dt
        speed_mps += accel_cmd_mps2 * dt
        accel_mps2[:] = accel_cmd_mps2
        return (self.mass_kg * accel_cmd_mps2,)


@dataclass(frozen=True)
class FixedCommand(ControllerConfig):
    """Test controller: a fixed command from t = 0."""

    name = "fixed_test"
    accel_mps2: float = 0.0

    def build(self, context):
        return _Fixed(self)


class _Fixed:
    def __init__(self, config):
        self.sample_period_s = config.sample_period_s
        self.accel_mps2 = config.accel_mps2

    def reset(self):
        pass

    def step(self, observation: Observation) -> Command:
        return Command(self.accel_mps2, Mode.SPACING)


def _two_cars(plants, accels=(0.5, 0.5), duration_s=2.0):
    followers = tuple(
        VehicleSpec(FixedCommand(accel_mps2=acc), 50.0, 20.0, 20.0, plant=p)
        for p, acc in zip(plants, accels, strict=True)
    )
    return Scenario("plants", LeaderSpec(ConstantSpeed(20.0)), followers, duration_s=duration_s)


def test_registry_names_and_errors():
    assert {"lag", "detailed"} <= set(available_plants())
    assert plant_config("lag") == LagPlantConfig()
    assert plant_config("lag", lag_s=0.3).lag_s == 0.3
    with pytest.raises(ConfigError, match=r"plant must be one of .*'lag'.* got 'tesla'"):
        plant_config("tesla")
    with pytest.raises(ConfigTypeError, match="plant must be one of"):
        plant_config(3)
    with pytest.raises(ConfigError, match=r"no field.*'tau'"):
        plant_config("lag", tau=0.3)
    with pytest.raises(ConfigError, match="plant must be one of"):
        scenarios.paper_braking(plant="beetle")
    with pytest.raises(ConfigTypeError, match=r"VehicleSpec.plant must be a PlantConfig.*got 'lag'"):
        VehicleSpec(FixedCommand(), 50.0, 20.0, 20.0, plant="lag")  # type: ignore[arg-type]


def test_user_plant_runs_and_records_its_signal():
    # a = 0.5 m/s² from t = 0 exactly: after 2 s, v = 20 + 0.5·2 = 21 m/s and x advanced by
    # 20·2 + 0.25·4 = 41 m; the recorded force is m·a = 1200·0.5 = 600 N at every step.
    sc = _two_cars([PointMass(mass_kg=1200.0), PointMass(mass_kg=800.0)])
    result = cacc_mpc.simulate(sc)
    assert result.speed_mps[1, -1] == pytest.approx(21.0, abs=1e-9)
    assert result.position_m[1, -1] - result.position_m[1, 0] == pytest.approx(41.0, abs=1e-9)
    np.testing.assert_allclose(result["force_n"][1], 600.0)
    np.testing.assert_allclose(result["force_n"][2], 400.0)
    assert np.isnan(result["force_n"][0]).all()  # the imposed leader has no plant
    assert result.metadata["plants"] == ["imposed", "point_mass_test", "point_mass_test"]
    assert "force_n" in result.to_dataframe().columns


def test_mixed_plants_each_keep_their_dynamics(tmp_path):
    # Car 1 on the lag plant (τ = 0.5 s), car 2 on the point mass, same 0.5 m/s² step:
    # car 1's acceleration rises as 0.5·(1 − e^{−t/τ}), car 2's is 0.5 at once.
    sc = _two_cars([LagPlantConfig(lag_s=0.5), PointMass()])
    result = cacc_mpc.simulate(sc)
    t = result.time_s
    np.testing.assert_allclose(result.accel_mps2[1], 0.5 * (1.0 - np.exp(-t / 0.5)), atol=1e-12)
    np.testing.assert_allclose(result.accel_mps2[2, 1:], 0.5)
    assert np.isnan(result["force_n"][1]).all()  # the lag plant does not report it
    np.testing.assert_allclose(result["force_n"][2], 500.0)
    # plant signals survive save/load and pickling
    loaded = Result.load(result.save(tmp_path / "mixed.npz"))
    np.testing.assert_array_equal(loaded["force_n"], result["force_n"])
    np.testing.assert_array_equal(pickle.loads(pickle.dumps(result))["force_n"], result["force_n"])


def test_controllers_are_told_the_plants_lag():
    seen = []

    @dataclass(frozen=True)
    class Spy(FixedCommand):
        name = "spy_test"

        def build(self, context):
            seen.append(context.lag_s)
            return super().build(context)

    followers = (
        VehicleSpec(Spy(), 50.0, 20.0, 20.0, plant=LagPlantConfig(lag_s=0.3)),
        VehicleSpec(Spy(), 50.0, 20.0, 20.0, plant=PointMass()),
    )
    cacc_mpc.simulate(Scenario("spy", LeaderSpec(ConstantSpeed(20.0)), followers, duration_s=0.1))
    assert seen == [0.3, 0.0]


def test_non_finite_command_stops_the_run_naming_vehicle_time_and_controller():
    sc = _two_cars([LagPlantConfig(), LagPlantConfig()], accels=(0.0, math.nan))
    with pytest.raises(
        SimulationError, match=r"vehicle 2 \(fixed_test\) commanded a non-finite acceleration nan at t = 0.00 s"
    ):
        cacc_mpc.simulate(sc)
    sc = _two_cars([LagPlantConfig(), LagPlantConfig()], accels=(math.inf, 0.0))
    with pytest.raises(SimulationError, match=r"vehicle 1 \(fixed_test\) commanded a non-finite acceleration inf"):
        cacc_mpc.simulate(sc)


@dataclass(frozen=True)
class NanAfter(PointMass):
    """Test plant whose state turns NaN after ``steps`` steps."""

    name: ClassVar[str] = "nan_after_test"
    steps: int = 100

    @classmethod
    def build_bank(cls, configs, step_s, speed_mps, accel_mps2):
        bank = _PointMassBank([c.mass_kg for c in configs], step_s)
        count = [0]
        inner = bank.step

        def step(position_m, speed_mps, accel_mps2, accel_cmd_mps2, mu):
            count[0] += 1
            out = inner(position_m, speed_mps, accel_mps2, accel_cmd_mps2, mu)
            if count[0] >= configs[0].steps:
                speed_mps[-1] = math.nan
            return out

        bank.step = step  # type: ignore[method-assign]
        return bank


def test_non_finite_state_stops_the_run_instead_of_hiding_in_the_metrics():
    # The last car's speed turns NaN after step 100 (t = 1.00 s); its position follows one
    # step later: the run stops there with an error naming the vehicle, never completes.
    sc = _two_cars([NanAfter(), NanAfter()], accels=(0.0, 0.0))
    with pytest.raises(SimulationError, match=r"vehicle 2 has a non-finite state .* at t = 1.0[01] s"):
        cacc_mpc.simulate(sc)


def test_simulate_rejects_bad_rng_and_progress():
    sc = _two_cars([LagPlantConfig(), LagPlantConfig()])
    with pytest.raises(ConfigTypeError, match=r"rng=.* must be a numpy.random.Generator.* got 42"):
        cacc_mpc.simulate(sc, rng=42)  # type: ignore[arg-type]
    with pytest.raises(ConfigTypeError, match="progress"):
        cacc_mpc.simulate(sc, progress="yes")  # type: ignore[arg-type]


@pytest.mark.parametrize("factory", sorted(scenarios.SCENARIOS))
def test_every_factory_runs_every_controller_on_the_detailed_plant(factory):
    # 15 s of each (the braking and the cut-in start later: the approach and the following)
    for controller in ("acc", "cacc", "ploeg", "ctg", "mpc"):
        r = cacc_mpc.simulate(
            scenarios.make_scenario(factory, controller=controller, plant="detailed", duration_s=15.0)
        )
        assert not r.collided
        assert np.isfinite(r.speed_mps).all() and np.isfinite(r["gear"][1:]).all()
        assert set(np.unique(r["gear"][1:])) <= {1.0, 2.0, 3.0, 4.0, 5.0, 6.0}
        assert not ((r["gas_pedal"][1:] > 0) & (r["brake_pedal"][1:] > 0)).any()


@pytest.mark.slow
def test_no_controller_collides_on_the_detailed_plant_where_it_is_safe_on_the_lag():
    from cacc_mpc.reports.plant_comparison import comparison_table

    table = comparison_table()
    assert len(table) == 35
    assert not table["only_detailed_collides"].any(), table[table["only_detailed_collides"]]
