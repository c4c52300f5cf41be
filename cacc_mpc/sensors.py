"""Sensors: the front radar, the ego INS/GPS and the tyre grip estimate μ̂.

- Radar: sees only the vehicle directly ahead, up to ``range_m`` (R_s = 150 m, a long-range
  77 GHz ACC radar; ours, the paper leaves it open); measures the bumper gap R and the range rate Ṙ, optionally
  with Gaussian noise and random dropouts (a dropout reads as "no target").
- Ego INS/GPS: exact position, speed and acceleration (the paper's sensors are ideal).
- Grip (Pirelli Cyber Tyre): ``"known"`` — μ̂ equals the road's μ under the vehicle, the
  paper's assumption ("already estimated in a preceding braking manoeuvre"); or
  ``"reference_until_braking"`` — μ̂ starts at ``reference_mu`` and is replaced by the
  road's μ whenever the vehicle brakes harder than ``decel_threshold_mps2`` (the paper's
  description of how a commercial system updates it).
"""

from __future__ import annotations

from dataclasses import dataclass

from .errors import ConfigError, check_mu, check_nonnegative, check_positive, check_range

GRIP_MODES = ("known", "reference_until_braking")


@dataclass(frozen=True)
class RadarConfig:
    """Front radar settings."""

    range_m: float = 150.0
    """Maximum detection range R_s [m]."""
    range_noise_std_m: float = 0.0
    range_rate_noise_std_mps: float = 0.0
    dropout_probability: float = 0.0
    """Probability that a sample has no detection."""

    def __post_init__(self) -> None:
        check_positive("RadarConfig.range_m", self.range_m)
        check_nonnegative("RadarConfig.range_noise_std_m", self.range_noise_std_m)
        check_nonnegative("RadarConfig.range_rate_noise_std_mps", self.range_rate_noise_std_mps)
        check_range("RadarConfig.dropout_probability", self.dropout_probability, 0.0, 1.0, high_open=True)

    @property
    def is_ideal(self) -> bool:
        return (
            self.range_noise_std_m == 0.0 and self.range_rate_noise_std_mps == 0.0 and self.dropout_probability == 0.0
        )


@dataclass(frozen=True)
class GripEstimatorConfig:
    """Tyre grip estimate μ̂ settings."""

    mode: str = "known"
    reference_mu: float = 0.8
    """μ̂ before the first estimate [-]: the paper's dry-asphalt value."""
    decel_threshold_mps2: float = 2.0
    """Braking deceleration [m/s²] above which the tyre sensor yields an estimate (assumed:
    slip-based estimators need a clearly excited tyre; the paper gives no number)."""

    def __post_init__(self) -> None:
        if self.mode not in GRIP_MODES:
            raise ConfigError(f"GripEstimatorConfig.mode must be one of {GRIP_MODES}, got {self.mode!r}")
        check_mu("GripEstimatorConfig.reference_mu", self.reference_mu)
        check_positive("GripEstimatorConfig.decel_threshold_mps2", self.decel_threshold_mps2)
