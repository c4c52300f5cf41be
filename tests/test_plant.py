"""The lag plant against the closed-form step response and the tyre limit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from cacc_mpc.constants import GRAVITY_MPS2
from cacc_mpc.errors import ConfigError
from cacc_mpc.plants.lag import LagPlantBank, LagPlantConfig


def _run(plant: LagPlantConfig, cmd: float, mu: float, steps: int, v0: float = 20.0, dt: float = 0.01):
    bank = LagPlantBank([plant], dt)
    x, v, a = np.zeros(1), np.array([v0]), np.zeros(1)
    hist = []
    for _ in range(steps):
        bank.step(x, v, a, np.array([cmd]), np.array([mu]))
        hist.append((x[0], v[0], a[0]))
    return np.array(hist)


def test_step_response_matches_closed_form():
    # u = 1 m/s² from rest acceleration, τ = 0.5 s: after t = τ = 0.5 s (50 steps)
    # a = 1 − e^{-1} = 0.632121, v = 20 + (0.5 − 0.5(1 − e^{-1})) = 20.183940,
    # x = 20·0.5 + 0.5²/2 − 0.5·(0.5 − 0.5(1 − e^{-1})) = 10.033030 m.
    hist = _run(LagPlantConfig(lag_s=0.5), 1.0, 0.8, 50)
    x, v, a = hist[-1]
    assert a == pytest.approx(1.0 - math.exp(-1.0), abs=1e-12)
    assert v == pytest.approx(20.0 + 0.5 * math.exp(-1.0), abs=1e-12)
    assert x == pytest.approx(10.0 + 0.125 - 0.5 * 0.5 * math.exp(-1.0), abs=1e-12)


def test_tyre_limit_saturates_braking():
    # μ = 0.3: the tyre gives at most 0.3·9.81 = 2.943 m/s² whatever is commanded.
    # The lag then tracks the saturated input: a(4 s) = −2.943·(1 − e^{−8}).
    hist = _run(LagPlantConfig(), -8.0, 0.3, 400)
    assert hist[-1, 2] == pytest.approx(-0.3 * GRAVITY_MPS2 * (1 - math.exp(-8.0)), abs=1e-9)
    assert hist[:, 2].min() >= -0.3 * GRAVITY_MPS2 - 1e-12


def test_actuator_limit_below_tyre_limit():
    hist = _run(LagPlantConfig(accel_max_mps2=1.5), 5.0, 0.8, 500)
    assert hist[-1, 2] == pytest.approx(1.5 * (1 - math.exp(-10.0)), abs=1e-9)


def test_vehicle_stops_and_does_not_reverse():
    # From 10 m/s at the full tyre limit of μ = 0.5 (4.905 m/s²) the stopping distance is
    # v²/(2a) = 10.194 m plus the lag's build-up ≈ v·τ − a·τ²/2... bounded by v·τ = 5 m.
    hist = _run(LagPlantConfig(), -9.0, 0.5, 1000, v0=10.0)
    assert hist[:, 1].min() == 0.0
    assert (np.diff(hist[:, 0]) >= 0).all()
    stop = 100.0 / (2 * 0.5 * GRAVITY_MPS2)
    assert stop < hist[-1, 0] < stop + 5.0
    assert hist[-1, 2] == 0.0


@pytest.mark.parametrize(
    ("field", "value"), [("lag_s", 0.0), ("lag_s", -0.5), ("accel_max_mps2", 0.0), ("accel_min_mps2", 1.0)]
)
def test_bad_plant_settings_name_the_field(field, value):
    with pytest.raises(ConfigError, match=field):
        LagPlantConfig(**{field: value})


def test_single_vehicle_lag_plant_matches_bank():
    from cacc_mpc.plants.lag import LagPlant

    plant = LagPlant(LagPlantConfig(lag_s=0.5), 0.01, speed_mps=20.0)
    for _ in range(50):
        _, v, a = plant.step(1.0, mu=0.8)
    assert a == pytest.approx(1.0 - math.exp(-1.0), abs=1e-12)
    assert v == pytest.approx(20.0 + 0.5 * math.exp(-1.0), abs=1e-12)
    with pytest.raises(ConfigError, match="mu"):
        plant.step(1.0, mu=0.0)


from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402


@settings(max_examples=60, deadline=None)
@given(
    commands=st.lists(st.floats(-20.0, 20.0), min_size=1, max_size=300),
    mu=st.floats(0.05, 1.5),
    v0=st.floats(0.0, 40.0),
)
def test_plant_never_reverses_and_respects_the_tyre(commands, mu, v0):
    bank = LagPlantBank([LagPlantConfig()], 0.01)
    x, v, a = np.zeros(1), np.array([v0]), np.zeros(1)
    for u in commands:
        x_before = x[0]
        bank.step(x, v, a, np.array([u]), np.array([mu]))
        assert v[0] >= 0.0
        assert x[0] >= x_before - 1e-12
        assert abs(a[0]) <= mu * GRAVITY_MPS2 + 1e-12


def _two_banks(n: int, seed: int) -> tuple[list[LagPlantBank], np.random.Generator]:
    rng = np.random.default_rng(seed)
    configs = [
        LagPlantConfig(lag_s=float(rng.uniform(0.1, 1.0)), accel_max_mps2=float(rng.uniform(1.0, 4.0)))
        for _ in range(n)
    ]
    return [LagPlantBank(configs, 0.01) for _ in range(2)], rng


@pytest.mark.parametrize("read_only", [True, False])
def test_float_path_matches_the_arrays_to_the_bit(read_only):
    """A small bank steps in Python floats (a stop within the step falls back to the arrays):
    the same states, bit for bit, as the same bank in arrays, on a road whose μ changes and
    commands that saturate, stop cars and set them off again."""
    n = 5
    (floats, arrays), rng = _two_banks(n, 7)
    arrays._float_path = False
    states = [[np.zeros(n), rng.uniform(0.0, 3.0, n), np.zeros(n)] for _ in range(2)]
    states[1] = [s.copy() for s in states[0]]
    mu = np.full(n, 0.8)
    for k in range(3000):
        if k % 500 == 0:
            mu = np.full(n, float(rng.uniform(0.2, 1.2)))
            mu.flags.writeable = not read_only
        cmd = rng.uniform(-12.0, 5.0, n)
        for bank, (x, v, a) in zip((floats, arrays), states, strict=True):
            bank.step(x, v, a, cmd, mu)
        for mine, theirs in zip(*states, strict=True):
            assert mine.tobytes() == theirs.tobytes()
    assert floats._float_limits is not None and arrays._float_limits is None


def test_tyre_limits_follow_a_writable_mu_changed_in_place():
    (bank, _), _ = _two_banks(2, 1)
    x, v, a = np.zeros(2), np.full(2, 20.0), np.zeros(2)
    mu = np.full(2, 0.8)
    bank.step(x, v, a, np.full(2, -20.0), mu)
    mu[:] = 0.2  # the same array, changed in place: the limits are worked out again
    for _ in range(100):
        bank.step(x, v, a, np.full(2, -20.0), mu)
    assert a.min() >= -0.2 * GRAVITY_MPS2


def test_tyre_limits_follow_a_read_only_view_of_a_writable_road():
    (bank, _), _ = _two_banks(2, 2)
    x, v, a = np.zeros(2), np.full(2, 20.0), np.zeros(2)
    road = np.full(3, 0.8)
    mu = road[1:]
    mu.flags.writeable = False  # read-only, but its base is not: it may change under the bank
    bank.step(x, v, a, np.full(2, -20.0), mu)
    road[:] = 0.2
    for _ in range(100):
        bank.step(x, v, a, np.full(2, -20.0), mu)
    assert a.min() >= -0.2 * GRAVITY_MPS2
