"""The optional batch protocol (cacc_mpc.controllers.base.BatchLaw): a law stepped for many
followers at once gives, to the last bit, the commands of each follower's own ``step``; a
run with batches records the same arrays as the same run stepped car by car."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from cacc_mpc import scenarios, simulate, simulation
from cacc_mpc.controllers import controller_config
from cacc_mpc.controllers.base import BatchInputs, ControllerContext, Mode, Observation
from cacc_mpc.controllers.ctg import CTGBatch, CTGConfig, CTGController
from cacc_mpc.controllers.degraded import RadarHold
from cacc_mpc.faults import RadarDropout
from cacc_mpc.sensors import RadarConfig
from cacc_mpc.streams import RandomStreams


def _controllers(configs):
    out = [c.build(ControllerContext(i, 4.5, 0.5, 0.01)) for i, c in enumerate(configs, 1)]
    for c in out:
        c.reset()
    return out


def test_ctg_batch_is_eq_controller_cth_with_the_cap_and_the_clip():
    # h = 1.2 s, λ = 0.1 1/s, d0 = 2 m, k = 0.3 1/s; v = 20 m/s, R = 30 m, Ṙ = 0.5 m/s:
    # e = d0 + h v − R = 2 + 24 − 30 = −4 m, a = (Ṙ − λ e)/h = (0.5 + 0.4)/1.2 = 0.75 m/s²
    base = CTGConfig(time_gap_s=1.2, gain_lambda_1ps=0.1, standstill_gap_m=2.0, speed_gain_1ps=0.3)
    configs = [base, base, base.replace(cap_at_set_speed=False), base.replace(cap_at_set_speed=False)]
    set_speeds = [25.0, 20.2, 20.2, 25.0]  # cruise k (v_set − v) = 1.5, 0.06 (caps), 0.06 (no cap), 1.5
    observations = [Observation(set_speed_mps=s) for s in set_speeds]
    batch = CTGController.batch(_controllers(configs), observations)
    assert isinstance(batch, CTGBatch)
    ranges = np.array([30.0, 30.0, 30.0, 80.0])  # the last, uncapped: a = (0.5 + 5.4)/1.2 = 4.92, clipped to 2
    out = batch.step(BatchInputs(0.0, np.full(4, 20.0), ranges, np.full(4, 0.5), np.arange(4)))
    assert out is not None
    accel, modes = out
    assert accel == pytest.approx([0.75, 0.06, 0.75, 2.0], abs=1e-12)
    assert modes.tolist() == [Mode.SPACING, Mode.SPEED, Mode.SPACING, Mode.SPACING]


def test_ctg_batch_gives_each_controllers_own_command_to_the_last_bit():
    rng = np.random.default_rng(7)
    n = 12
    configs = [
        CTGConfig(time_gap_s=float(h), gain_lambda_1ps=float(lam), cap_at_set_speed=bool(cap))
        for h, lam, cap in zip(rng.uniform(0.8, 2.0, n), rng.uniform(0.05, 0.5, n), rng.random(n) < 0.7, strict=True)
    ]
    observations = [Observation(set_speed_mps=float(s)) for s in rng.uniform(15.0, 30.0, n)]
    batch = CTGController.batch(_controllers(configs), observations)
    own = _controllers(configs)
    for k in range(50):
        speed, ranges, rates = rng.uniform(0.0, 30.0, n), rng.uniform(0.5, 120.0, n), rng.normal(0.0, 2.0, n)
        out = batch.step(BatchInputs(k * 0.01, speed, ranges, rates, np.arange(n)))
        assert out is not None
        for j, controller in enumerate(own):
            obs = observations[j]
            obs.time_s, obs.speed_mps, obs.range_m, obs.range_rate_mps = k * 0.01, speed[j], ranges[j], rates[j]
            command = controller.step(obs)
            assert out[0][j] == command.accel_mps2 and out[1][j] == command.mode  # exact, not approximate


def test_ctg_batch_declines_an_instant_without_a_target_and_hands_over_its_last_sample():
    config = CTGConfig()
    controllers = _controllers([config] * 3)
    batch = CTGController.batch(controllers, [Observation(set_speed_mps=25.0)] * 3)
    speed, rates, targets = np.full(3, 20.0), np.zeros(3), np.arange(3)
    assert batch.step(BatchInputs(1.0, speed, np.array([30.0, 31.0, 32.0]), rates, targets)) is not None
    assert batch.step(BatchInputs(1.01, speed, np.array([30.0, math.nan, 32.0]), rates, targets)) is None
    # each hold now holds its last measured sample, t0 = 1.0 s, R0 = 30, 31, 32 m (what it
    # extrapolates during a dropout: R0 + Ṙ0 (t − t0))
    assert [c.radar._range0_m for c in controllers] == [30.0, 31.0, 32.0]
    assert [c.radar._time0_s for c in controllers] == [1.0, 1.0, 1.0]


def test_a_subclass_with_its_own_law_is_not_batched():
    class Other(CTGController):
        def step(self, observation):
            return super().step(observation)

    assert Other.batch([Other(CTGConfig())] * 2, [Observation()] * 2) is None


def test_a_step_replaced_on_the_class_or_the_object_is_not_batched(monkeypatch):
    controllers = [CTGController(CTGConfig()) for _ in range(2)]
    controllers[1].step = lambda observation: None
    assert CTGController.batch(controllers, [Observation()] * 2) is None
    monkeypatch.setattr(CTGController, "step", lambda self, observation: None)
    assert CTGController.batch([CTGController(CTGConfig())] * 2, [Observation()] * 2) is None


def test_a_radar_hold_with_its_own_update_is_not_batched():
    # a hold that filters its readings: the batch, which replays RadarHold's own rules, would bypass it
    class FilteringHold(RadarHold):
        def update(self, observation):
            return super().update(observation)

    controllers = [CTGController(CTGConfig()) for _ in range(2)]
    assert CTGController.batch(controllers, [Observation()] * 2) is not None
    controllers[1].radar = FilteringHold(1.0, 2.0, None)
    assert CTGController.batch(controllers, [Observation()] * 2) is None


def _arrays(result):
    out = {k: v for k, v in vars(result).items() if isinstance(v, np.ndarray) and k != "solve_time_s"}
    out.update({f"d.{k}": v for k, v in result.diagnostics.items()})
    out.update({f"p.{k}": v for k, v in result.plant_signals.items()})
    return out


def _mixed_oscillation():
    scenario = scenarios.paper_oscillation(n_vehicles=18, controller="ctg", time_gap_s=1.2, duration_s=15.0)
    followers = list(scenario.followers)
    followers[8] = dataclasses.replace(followers[8], controller=controller_config("acc"))
    return dataclasses.replace(scenario, followers=tuple(followers))


RUNS = {
    "oscillation": lambda: scenarios.paper_oscillation(n_vehicles=12, controller="ctg", duration_s=20.0),
    "noisy_radar": lambda: scenarios.paper_oscillation(
        n_vehicles=10,
        controller="ctg",
        duration_s=20.0,
        radar=RadarConfig(range_noise_std_m=0.1, range_rate_noise_std_mps=0.1, dropout_probability=0.002),
        faults=(RadarDropout(vehicle=3, start_s=11.0, end_s=12.0),),
    ),
    "cut_in": lambda: scenarios.cut_in(controller="ctg", n_vehicles=10, duration_s=40.0),
    "stop_and_go": lambda: scenarios.stop_and_go(controller="ctg", n_vehicles=10, duration_s=70.0),
    "mixed": _mixed_oscillation,
}


@pytest.mark.parametrize("name", sorted(RUNS))
def test_a_run_with_batches_records_what_the_car_by_car_run_records(name, monkeypatch):
    scenario = RUNS[name]()
    run = simulation._Run(scenario, RandomStreams(scenario.seed))
    assert run.batches, "the run must have a batch"
    calls = {"batched": 0, "declined": 0}
    step = CTGBatch.step

    def counted(self, inputs):
        out = step(self, inputs)
        calls["declined" if out is None else "batched"] += 1
        return out

    monkeypatch.setattr(CTGBatch, "step", counted)
    batched = simulate(scenario)
    monkeypatch.setattr(simulation, "BATCH_MIN_FOLLOWERS", 10**9)
    each = simulate(scenario)
    assert calls["batched"] > 0
    if name in ("noisy_radar", "cut_in"):
        assert calls["declined"] > 0  # dropouts, a car without a target: the per-car path
    a, b = _arrays(batched), _arrays(each)
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)  # NaN == NaN here, nothing else
    assert batched.collisions == each.collisions


def test_a_law_with_its_emergency_brake_is_stepped_car_by_car(monkeypatch):
    # the CTG law with the AEB stage on: the batch has no emergency brake, so it must decline;
    # a stop at the full grip from 100 km/h where the brake engages, batched and car by car
    config = CTGConfig(time_gap_s=0.6, emergency_accel_min_mps2=-9.81)
    scenario = scenarios.braking_to_standstill(controller=config, n_vehicles=10)
    context = ControllerContext(vehicle_index=1, length_m=4.1, lag_s=0.5, plant_step_s=0.01)
    assert CTGController.batch([config.build(context)] * 2, [Observation()] * 2) is None
    default = simulate(scenario)
    monkeypatch.setattr(simulation, "BATCH_MIN_FOLLOWERS", 10**9)
    each = simulate(scenario)
    for name, values in _arrays(default).items():
        np.testing.assert_array_equal(values, _arrays(each)[name], err_msg=name)
    assert (default.accel_cmd_mps2[1:] < config.accel_min_mps2 - 1e-9).any()  # the brake did engage
