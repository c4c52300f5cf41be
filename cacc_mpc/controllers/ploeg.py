"""Ploeg et al. (2011) CACC: spacing-error PD with feed-forward of the predecessor's input.

J. Ploeg, B. Scheepers, E. van Nunen, N. van de Wouw, H. Nijmeijer, "Design and
experimental evaluation of cooperative adaptive cruise control", IEEE ITSC 2011, eq. (8):

.. math::
    e = R - (r + h v), \\qquad
    \\dot u = -\\frac{1}{h} u + \\frac{1}{h}\\left(k_p e + k_d \\dot e\\right)
              + \\frac{1}{h} u_{i-1}

u is the desired acceleration sent to the lower level (a first-order lag τ in the paper's
vehicle model ȧ = (u − a)/τ), u_{i−1} the predecessor's desired acceleration received over
V2V (``V2VMessage.accel_cmd_mps2``), ė = Ṙ − h a. Symbols: h ``time_gap_s``, r
``standstill_gap_m``, k_p ``gain_kp_1ps2``, k_d ``gain_kd_1ps``. Defaults are Ploeg's
experimental values k_p = 0.2 s⁻², k_d = 0.7 s⁻¹, h = 0.7 s.

The filter is integrated with the exact zero-order-hold solution over one sample period
(``u`` relaxes to kp·e + kd·ė + u_{i−1} with time constant h).

Fallback: with no message from the predecessor, or one older than
``max_message_age_s``, the feed-forward term is dropped (u_{i−1} := 0) and the mode is
recorded as ``Mode.SPACING_DEGRADED``: the law degrades to a PD-on-spacing ACC with the same
gains. Without a radar target it runs a proportional speed controller to the set speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from ..errors import check_positive
from .base import Command, ControllerConfig, ControllerContext, Mode, Observation, clip, register
from .prediction import message_is_fresh


@register
@dataclass(frozen=True)
class PloegConfig(ControllerConfig):
    """Settings of the Ploeg 2011 CACC (registered as ``"ploeg"``)."""

    name = "ploeg"
    time_gap_s: float = 0.7
    """h [s]; Ploeg et al. 2011 experiments."""
    gain_kp_1ps2: float = 0.2
    """k_p [1/s²]; Ploeg et al. 2011."""
    gain_kd_1ps: float = 0.7
    """k_d [1/s]; Ploeg et al. 2011."""
    standstill_gap_m: float = 2.0
    """r [m]; the paper's d_min, so that all laws share one standstill gap."""
    max_message_age_s: float = 0.5
    """Older messages count as missing (five missed 10 Hz broadcasts)."""
    speed_gain_1ps: float = 0.3
    """Gain [1/s] of the speed controller used when there is no radar target."""
    accel_min_mps2: float = -5.0
    accel_max_mps2: float = 2.0
    """Command limits [m/s²], as the paper's a_min^des, a_max^des."""

    def __post_init__(self) -> None:
        super().__post_init__()
        check_positive("PloegConfig.gain_kp_1ps2", self.gain_kp_1ps2)
        check_positive("PloegConfig.gain_kd_1ps", self.gain_kd_1ps)
        check_positive("PloegConfig.standstill_gap_m", self.standstill_gap_m)
        check_positive("PloegConfig.max_message_age_s", self.max_message_age_s)
        check_positive("PloegConfig.speed_gain_1ps", self.speed_gain_1ps)

    def string_transfer_function(self, lag_s: float, delay_s: float) -> Any:
        """Γ of the Ploeg law with the predecessor's command delayed by θ = ``delay_s``."""
        from ..stability import ploeg_string_transfer_function

        return ploeg_string_transfer_function(self, lag_s, delay_s)

    def build(self, context: ControllerContext) -> PloegCACC:
        return PloegCACC(self)


class PloegCACC:
    """The Ploeg controller for one vehicle (state: its own desired acceleration u)."""

    def __init__(self, config: PloegConfig) -> None:
        self.config = config
        self.sample_period_s = config.sample_period_s
        self._decay = math.exp(-config.sample_period_s / config.time_gap_s)
        self.reset()

    def reset(self) -> None:
        self.accel_cmd_mps2 = 0.0

    def step(self, observation: Observation) -> Command:
        c = self.config
        r = observation.range_m
        if r != r:  # no radar target: speed control; keep the filter state bumpless
            u = c.speed_gain_1ps * (observation.set_speed_mps - observation.speed_mps)
            self.accel_cmd_mps2 = clip(u, c.accel_min_mps2, c.accel_max_mps2)
            return Command(self.accel_cmd_mps2, Mode.SPEED)
        h = c.time_gap_s
        error_m = r - (c.standstill_gap_m + h * observation.speed_mps)
        error_rate_mps = observation.range_rate_mps - h * observation.accel_mps2
        msg = observation.preceding_msg
        if msg is not None and message_is_fresh(msg, observation.time_s, c.max_message_age_s):
            feedforward = msg.accel_cmd_mps2
            mode = Mode.SPACING
        else:
            feedforward = 0.0
            mode = Mode.SPACING_DEGRADED
        target = c.gain_kp_1ps2 * error_m + c.gain_kd_1ps * error_rate_mps + feedforward
        u = target + (self.accel_cmd_mps2 - target) * self._decay
        self.accel_cmd_mps2 = u
        return Command(clip(u, c.accel_min_mps2, c.accel_max_mps2), mode)
