"""Radar noise and dropout, and the two grip-estimate modes, as a controller sees them."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pytest

import cacc_mpc
from cacc_mpc import scenarios
from cacc_mpc.controllers import Command, ControllerConfig, Mode, Observation
from cacc_mpc.errors import ConfigError
from cacc_mpc.sensors import GripEstimatorConfig, RadarConfig

SEEN: list[tuple[float, float, float]] = []


@dataclass(frozen=True)
class Recorder(ControllerConfig):
    """Test controller: records (range, range rate, μ̂) and follows a fixed command plan."""

    name = "recorder"
    brake_from_s: float = math.inf

    def build(self, context):
        return _Recorder(self)


class _Recorder:
    def __init__(self, config):
        self.config = config
        self.sample_period_s = config.sample_period_s

    def reset(self):
        SEEN.clear()

    def step(self, obs: Observation) -> Command:
        SEEN.append((obs.range_m, obs.range_rate_mps, obs.mu_estimate))
        return Command(-3.0 if obs.time_s >= self.config.brake_from_s else 0.0, Mode.SPACING)


def _run(radar=None, grip=None, brake_from_s=math.inf, mu=0.8, duration_s=20.0):
    radar = RadarConfig() if radar is None else radar
    grip = GripEstimatorConfig() if grip is None else grip
    sc = scenarios.paper_oscillation(
        controller=Recorder(brake_from_s=brake_from_s),
        n_vehicles=2,
        duration_s=duration_s,
        radar=radar,
        grip=grip,
        mu=mu,
    )
    result = cacc_mpc.simulate(sc)
    return result, np.array(SEEN)


def test_ideal_radar_reads_the_true_gap():
    result, seen = _run()
    np.testing.assert_array_equal(seen[:, 0], result.gap_m[1])


def test_radar_noise_and_dropout_statistics():
    result, seen = _run(
        RadarConfig(range_noise_std_m=0.5, range_rate_noise_std_mps=0.1, dropout_probability=0.2), duration_s=100.0
    )
    dropped = np.isnan(seen[:, 0])
    n = len(seen)
    assert dropped.mean() == pytest.approx(0.2, abs=4 * math.sqrt(0.16 / n))
    noise = seen[~dropped, 0] - result.gap_m[1, ~dropped]
    assert noise.std() == pytest.approx(0.5, rel=0.03)
    assert abs(noise.mean()) < 4 * 0.5 / math.sqrt(noise.size)
    assert (seen[~dropped, 1] - result.range_rate_mps[1, ~dropped]).std() == pytest.approx(0.1, rel=0.03)


def test_target_beyond_radar_range_is_not_seen():
    _, seen = _run(RadarConfig(range_m=10.0))  # the equilibrium gap is 26.4 m
    assert np.isnan(seen[:, 0]).all()


def test_grip_known_reads_the_road():
    _, seen = _run(mu=0.5)
    assert (seen[:, 2] == 0.5).all()


def test_grip_reference_until_a_braking_updates_it():
    # μ̂ = 0.8 (reference) on a 0.5 road until the vehicle brakes harder than 2 m/s²:
    # from 10 s the command is −3 m/s²; through the 0.5 s lag a = −3(1 − e^{−t/0.5})
    # passes −2 m/s² after t = −0.5·ln(1/3) = 0.549 s, i.e. at ≈ 10.55 s.
    grip = GripEstimatorConfig(mode="reference_until_braking", reference_mu=0.8, decel_threshold_mps2=2.0)
    result, seen = _run(grip=grip, brake_from_s=10.0, mu=0.5)
    t = result.time_s
    assert (seen[t < 10.5, 2] == 0.8).all()
    switch = t[np.argmax(seen[:, 2] == 0.5)]
    assert switch == pytest.approx(10.0 + 0.5 * math.log(3.0), abs=0.011)
    assert (seen[t > 10.6, 2] == 0.5).all()


def test_bad_sensor_settings():
    with pytest.raises(ConfigError, match="mode"):
        GripEstimatorConfig(mode="guess")
    with pytest.raises(ConfigError, match="dropout_probability"):
        RadarConfig(dropout_probability=1.0)
    with pytest.raises(ConfigError, match="reference_mu"):
        GripEstimatorConfig(reference_mu=0.0)


# --- common random numbers: one stream per radar and quantity -------------------------------

_NOISY = RadarConfig(range_noise_std_m=0.5, range_rate_noise_std_mps=0.1, dropout_probability=0.2)


def _readings(n_vehicles: int, n_steps: int, seed: int = 4, radar: RadarConfig = _NOISY) -> np.ndarray:
    """What every follower's radar reads at every step of a true gap of 20 m closing at 0 m/s:
    (step, follower, (range, range rate)); NaN where a sample drops out."""
    from cacc_mpc.sensors import SensorSuite

    road = scenarios.paper_oscillation(n_vehicles=2).road
    sensors = SensorSuite(radar, GripEstimatorConfig(), road, n_vehicles, n_steps, 0.01, np.random.default_rng(seed))
    return np.array([[sensors.radar(k, j, 20.0, 0.0) for j in range(n_vehicles - 1)] for k in range(n_steps)])


def test_more_vehicles_or_more_time_change_no_radar_draw():
    # the same seed with 20 cars instead of 8 and 1500 steps instead of 1000: cars 1..7 read
    # the same noise and drop the same samples, bit for bit, over the first 1000 steps
    small, big = _readings(8, 1000), _readings(20, 1500)
    np.testing.assert_array_equal(big[:1000, :7], small)
    assert 0.1 < np.isnan(small[:, :, 0]).mean() < 0.3


def test_each_radar_and_quantity_has_its_own_draws():
    readings = _readings(4, 2000)
    seen = ~np.isnan(readings[:, :, 0])
    noise = readings[:, :, 0] - 20.0
    both = seen[:, 0] & seen[:, 1]
    # car 1 and car 2, and one car's range and range-rate noise, are uncorrelated
    limit = 4 / math.sqrt(both.sum())
    assert abs(np.corrcoef(noise[both, 0], noise[both, 1])[0, 1]) < limit
    assert abs(np.corrcoef(noise[seen[:, 0], 0], readings[seen[:, 0], 0, 1])[0, 1]) < limit
    # switching the range noise off leaves the range-rate noise and the dropouts where they were
    no_range_noise = _readings(4, 2000, radar=RadarConfig(range_rate_noise_std_mps=0.1, dropout_probability=0.2))
    np.testing.assert_array_equal(np.isnan(no_range_noise[:, :, 0]), ~seen)
    np.testing.assert_array_equal(no_range_noise[seen][:, 1], readings[seen][:, 1])
    # switching the dropouts off leaves the noise where it was
    no_dropout = _readings(4, 2000, radar=RadarConfig(range_noise_std_m=0.5, range_rate_noise_std_mps=0.1))
    np.testing.assert_array_equal(no_dropout[seen], readings[seen])
    assert not np.array_equal(np.nan_to_num(_readings(4, 2000, seed=5)), np.nan_to_num(readings))
