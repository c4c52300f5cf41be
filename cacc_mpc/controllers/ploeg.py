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

**Set-speed cap** (ours, a deviation from eq. (8); ``cap_at_set_speed``, default True).
Eq. (8) has no set speed: behind a distant target k_p e with e = R − (r + h v) > 0 asks for
acceleration until the gap is closed, so that an approaching car drives far above the
driver's set speed and then has to brake off a large closing speed (on a slippery road it
cannot). With the cap the command is the lower of the filter output and the cruise law
towards the set speed v_set (:func:`cacc_mpc.controllers.ctg.cruise_accel_mps2`, gain k
``speed_gain_1ps``, the speed controller the law already uses without a target):

.. math::
    u_k \\leftarrow \\min\\big(u_k,\\; k\\,(v_{set} - v)\\big)

as an ACC selects between its speed and gap control (the paper's ACC switches to speed
control when the target is faster than the set speed; Plexe's ACC takes the lower of its
cruise and gap commands, Segata et al. 2014). The capped value is the filter's state
(anti-windup: the filter restarts from the command that was applied and broadcast, so the
gap law takes over smoothly once it asks for less). Recorded as ``Mode.SPEED`` while the
cruise law is the lower; it caps the CTG fallback without V2V the same way. In steady
following below the set speed it does not act; it can in a transient that asks for more
than k (v_set − v), e.g. at the end of a drive-off close to the set speed.
``cap_at_set_speed=False`` gives eq. (8) everywhere.

**Degraded modes** (ours; shared pieces in :mod:`cacc_mpc.controllers.degraded`):

- *No message yet* (the first ``max_message_age_s`` of a run): the feed-forward is dropped
  (u_{i−1} := 0), recorded as ``Mode.SPACING_DEGRADED``.
- *V2V lost* (the newest message older than ``max_message_age_s``, or none after that
  time; connected again after ``v2v_recovery_s`` of fresh messages): the PD without
  feed-forward is no safe fallback, it is string unstable up to h ≈ 3 s at τ = 0.5 s
  (Γ = (k_p + k_d s)/((hs + 1)(s²(τs + 1) + k_d s + k_p)), peak 1.32 at h = 0.7 s) and
  collides in the stop-and-go and hard-braking runs. The law degrades to the radar-only CTG
  law (Ioannou & Chien; :func:`cacc_mpc.controllers.ctg.ctg_accel_mps2`), string stable iff
  h ≥ 2τ, at a gap h(t) that moves from h to h_deg = max(h, ``degraded_time_gap_s``) at
  ``time_gap_rate_s_per_s``, λ = ``degraded_gain_lambda_1ps``:

  .. math::
      u = \\frac{\\dot R - \\lambda\\,(r + h(t)\\,v - R)}{h(t)} + \\delta_k, \\qquad
      \\delta_{k+1} = \\delta_k\\,e^{-T_s/h}

  with δ₀ = u_prev − (the CTG command) at the switch, so that the command is continuous
  (bumpless transfer by a decaying offset, as in Åström & Hägglund 2006, "Advanced PID
  Control") and relaxes to the CTG law with Ploeg's own filter time constant h. A braking
  CTG command (negative numerator) is divided by the nominal h instead of h(t): as hard as
  the law at the gap it left, so that the larger gap never softens a braking while the gap
  is still the short one (without this, a V2V outage as the leader braked to a stop in the
  stop-and-go run ended in a collision that the same car avoided with V2V off; the T = 20 s
  oscillation without V2V keeps every string gain below 1).
  Recorded as ``Mode.SPACING_DEGRADED``. When V2V is back, Ploeg's law (``Mode.SPACING``)
  resumes from the last command (its filter state) at the gap h(t), filter time constant
  h(t) as in eq. (8), which returns to h at the same rate; with the feed-forward Ploeg's
  law is string stable for every h at θ = 0.
- *Radar dropout*: for ``radar_hold_s`` after its last valid sample the law runs on the
  held range (R₀ + Ṙ₀ (t − t₀), or the predecessor's dead-reckoned position from a fresh
  message), recorded as ``Mode.SPACING_DEGRADED``; after that on fresh messages alone,
  braking only (command ≤ 0), while they place the predecessor no farther than the radar
  last saw it.
- *No radar target*: a proportional speed controller to the set speed (``speed_gain_1ps``,
  ``Mode.SPEED``); when a target was lost a moment ago its command is capped at 0 m/s² for
  ``target_lost_coast_s`` (and for good at standstill) instead of accelerating into it.

With ideal radar, fresh messages and the cap not acting (following below the set speed)
none of this acts: the law is eq. (8) exactly.

**Emergency brake** (ours, off by default): with ``emergency_accel_min_mps2`` set, the
shared stage of :mod:`cacc_mpc.controllers.aeb` may command below ``accel_min_mps2`` once the
required deceleration says the law cannot avoid a collision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

from ..validation import POSITIVE, Constraints
from .aeb import EmergencyBrake, emergency_brake_of
from .base import Command, ControllerContext, Mode, Observation, clip, register
from .ctg import cruise_accel_mps2, ctg_accel_mps2
from .degraded import LINK_CONNECTED, LINK_LOST, RADAR_HELD, RADAR_MEASURED, DegradedTimeGap, RadarHold, V2VLink
from .settings import (
    DegradedGapSettings,
    EmergencyBrakeSettings,
    SetSpeedCapSettings,
    SpacingSettings,
    TargetLossSettings,
)


@register
@dataclass(frozen=True, kw_only=True)
class PloegConfig(
    EmergencyBrakeSettings, SetSpeedCapSettings, DegradedGapSettings, TargetLossSettings, SpacingSettings
):
    """Settings of the Ploeg 2011 CACC (registered as ``"ploeg"``).

    Default time gap h = 0.7 s, Ploeg et al. 2011 experiments; the standstill gap r is the
    paper's d_min, so that all laws share one standstill gap. Shared fields:
    :mod:`cacc_mpc.controllers.settings`.
    """

    name = "ploeg"
    time_gap_s: float = 0.7
    gain_kp_1ps2: float = 0.2
    """k_p [1/s²]; Ploeg et al. 2011."""
    gain_kd_1ps: float = 0.7
    """k_d [1/s]; Ploeg et al. 2011."""
    degraded_gain_lambda_1ps: float = 0.1
    """λ [1/s] of the CTG fallback, as :class:`~cacc_mpc.controllers.ctg.CTGConfig`."""

    constraints: ClassVar[Constraints] = {
        "gain_kp_1ps2": POSITIVE,
        "gain_kd_1ps": POSITIVE,
        "degraded_gain_lambda_1ps": POSITIVE,
    }

    def string_transfer_function(self, lag_s: float, delay_s: float) -> Any:
        """Γ of the Ploeg law with the predecessor's command delayed by θ = ``delay_s``."""
        from ..freqresp import ploeg_string_transfer_function

        return ploeg_string_transfer_function(self, lag_s, delay_s)

    def build(self, context: ControllerContext) -> PloegCACC:
        return PloegCACC(self, emergency_brake_of(self, context))


class PloegCACC:
    """The Ploeg controller for one vehicle (state: its own desired acceleration u, the
    radar hold, the V2V link, the degraded gap and the fallback's bumpless offset)."""

    def __init__(self, config: PloegConfig, aeb: EmergencyBrake | None = None) -> None:
        self.config = config
        self.aeb = aeb
        """The optional emergency brake after the law (:mod:`.aeb`)."""
        self.sample_period_s = config.sample_period_s
        self._decay = math.exp(-config.sample_period_s / config.time_gap_s)
        self.radar = RadarHold(config.radar_hold_s, config.target_lost_coast_s, config.max_message_age_s)
        self.link = V2VLink(config.max_message_age_s, config.v2v_recovery_s)
        self.time_gap = DegradedTimeGap(
            config.time_gap_s, config.degraded_time_gap_s, config.time_gap_rate_s_per_s, config.sample_period_s
        )
        self.reset()

    def reset(self) -> None:
        self.accel_cmd_mps2 = 0.0
        self._offset_mps2: float | None = None
        self.radar.reset()
        self.link.reset()
        self.time_gap.reset()
        if self.aeb is not None:
            self.aeb.reset()

    def step(self, observation: Observation) -> Command:
        command = self._law(observation)
        if self.aeb is None:
            return command
        return command._replace(accel_mps2=self.aeb.apply(observation, command.accel_mps2))

    def _law(self, observation: Observation) -> Command:
        c = self.config
        radar = self.radar.update(observation)
        if radar == RADAR_HELD:
            r, rdot = self.radar.range_m, self.radar.range_rate_mps
        else:
            r, rdot = observation.range_m, observation.range_rate_mps
        cruise = cruise_accel_mps2(observation.set_speed_mps, observation.speed_mps, c.speed_gain_1ps)
        if r != r:  # no radar target: speed control (capped after a loss); keep the filter state bumpless
            u = cruise
            self.accel_cmd_mps2 = clip(min(u, self.radar.accel_ceiling_mps2), c.accel_min_mps2, c.accel_max_mps2)
            self._offset_mps2 = None
            return Command(self.accel_cmd_mps2, Mode.SPEED)
        t = observation.time_s
        msg = observation.preceding_msg
        link = self.link.update(t, msg)
        h = self.time_gap.update(link == LINK_LOST)
        if link == LINK_LOST:
            return self._fallback(r, rdot, observation.speed_mps, h, cruise)
        self._offset_mps2 = None
        error_m = r - (c.standstill_gap_m + h * observation.speed_mps)
        error_rate_mps = rdot - h * observation.accel_mps2
        connected = link == LINK_CONNECTED
        feedforward = msg.accel_cmd_mps2 if connected and msg is not None else 0.0
        mode = Mode.SPACING if connected and radar == RADAR_MEASURED else Mode.SPACING_DEGRADED
        target = c.gain_kp_1ps2 * error_m + c.gain_kd_1ps * error_rate_mps + feedforward
        decay = self._decay if h == c.time_gap_s else math.exp(-c.sample_period_s / h)
        u = target + (self.accel_cmd_mps2 - target) * decay
        if radar == RADAR_HELD:  # a ceiling of 0 once only V2V carries the track
            u = min(u, self.radar.accel_ceiling_mps2)
        if c.cap_at_set_speed and cruise < u:  # the set-speed cap; the filter state follows it
            u, mode = cruise, Mode.SPEED
        self.accel_cmd_mps2 = u
        return Command(clip(u, c.accel_min_mps2, c.accel_max_mps2), mode)

    def _fallback(
        self, range_m: float, range_rate_mps: float, speed_mps: float, time_gap_s: float, cruise_mps2: float
    ) -> Command:
        """The CTG law at the degraded gap plus the decaying bumpless offset, under the
        set-speed cap ``cruise_mps2`` if configured (module docstring)."""
        c = self.config
        a = ctg_accel_mps2(
            range_m, range_rate_mps, speed_mps, time_gap_s, c.degraded_gain_lambda_1ps, c.standstill_gap_m
        )
        if a < 0.0 and time_gap_s > c.time_gap_s:
            # braking: with the nominal h in the denominator, as hard as the law at the gap it
            # left (the ramping h would soften the braking while the gap is still short)
            a *= time_gap_s / c.time_gap_s
        if self._offset_mps2 is None:
            self._offset_mps2 = clip(self.accel_cmd_mps2, c.accel_min_mps2, c.accel_max_mps2) - a
        else:
            self._offset_mps2 *= self._decay
        u = min(a + self._offset_mps2, self.radar.accel_ceiling_mps2)
        mode = Mode.SPACING_DEGRADED
        if c.cap_at_set_speed and cruise_mps2 < u:
            u, mode = cruise_mps2, Mode.SPEED
        self.accel_cmd_mps2 = clip(u, c.accel_min_mps2, c.accel_max_mps2)
        return Command(self.accel_cmd_mps2, mode)
