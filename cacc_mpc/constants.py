"""Physical constants and unit conversions used across cacc_mpc (SI units)."""

from __future__ import annotations

GRAVITY_MPS2 = 9.81
"""Standard gravity g [m/s²], as used in the paper (D = 0.04 g, a_min = −μ g)."""

KMH_PER_MPS = 3.6
"""1 m/s = 3.6 km/h."""


def kmh_to_mps(speed_kmh: float) -> float:
    """Convert a speed from km/h to m/s."""
    return speed_kmh / KMH_PER_MPS


def mps_to_kmh(speed_mps: float) -> float:
    """Convert a speed from m/s to km/h."""
    return speed_mps * KMH_PER_MPS


def grip_accel_limits_mps2(mu: float, accel_min_mps2: float = -5.0, accel_max_mps2: float = 2.0) -> tuple[float, float]:
    """(max(a_min, −μ g), min(a_max, μ g)) [m/s²]: the command range ``[accel_min_mps2,
    accel_max_mps2]`` narrowed to what a road of friction μ can carry (the friction circle
    with no lateral force: the tyres transmit at most μ m g)."""
    return max(accel_min_mps2, -mu * GRAVITY_MPS2), min(accel_max_mps2, mu * GRAVITY_MPS2)
