"""An automatic emergency brake (AEB) stage for the reference laws (acc, cacc, ploeg, ctg).

The paper's laws command no less than a_min = −5 m/s², a comfort limit: behind a car that
brakes harder they collide at that cap although the tyres could stop them. A production car
adds a forward-collision-mitigation brake beneath its ACC (ISO 22839 forward vehicle collision
mitigation systems; the Euro NCAP AEB car-to-car tests) that brakes at full authority once a
collision cannot otherwise be avoided. This stage is that brake, shared by the four laws and
off by default (``emergency_accel_min_mps2 = None``: the laws as printed, bit-identical).

**Criterion** (the required deceleration of the CAMP forward-collision-warning model, Kiefer
et al. 1999, NHTSA DOT HS 808 964): the constant deceleration b_req of the ego that ends the
approach at the standstill gap d_min, with the radar's R and Ṙ = v_p − v, the ego's speed v,
the lead's speed v_p = v + Ṙ and its acceleration a_p (the radar's Kalman estimate,
:mod:`cacc_mpc.controllers.lead_estimator`: â_p where â_p + kσ_a < 0, else 0, so that
range-rate noise does not trigger a brake), D = R − d_min:

- *the closing ends while the lead still moves*: relative motion at the relative
  acceleration a_p − a, the smallest gap R − Ṙ²/(2(a_p − a)) ≥ d_min gives
  a_req = a_p − Ṙ²/(2D) (Ṙ < 0; a_req = a_p when the gap is not closing);
- *the lead stops first* (its stop t_p = v_p/|a_p| comes before the closing ends,
  t* = −Ṙ/(a_p − a_req)): the ego's stop v²/(2 b) must fit in D plus the lead's stopping
  distance v_p²/(2|a_p|), a_req = −v²/(2(D + v_p²/(2|a_p|))).

**Engage and release** (ours): the brake engages when a_req < a_min, the law's own lower
limit (the paper's −5 m/s²: the law cannot avoid the collision), or at D ≤ 0 while closing,
and commands the authority a_AEB = ``emergency_accel_min_mps2`` (an AEB's 1 g on dry
asphalt; the tyres, not a grip estimate μ̂, limit what the plant gets, as ABS does). It
releases when the need has fallen to a_req ≥ ``AEB_RELEASE_SHARE``·a_min (hysteresis, so that
the brake does not chatter at the engagement threshold), when the target changes, or when the
radar has lost it. The law's own command is used whenever it asks for more braking.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from .lead_estimator import LeadEstimator

if TYPE_CHECKING:
    from ..sensors import RadarConfig
    from .base import ControllerContext, Observation

AEB_RELEASE_SHARE = 0.5
"""The brake releases once the required deceleration is below this share of |a_min| (ours)."""
AEB_CONFIDENCE_SIGMAS = 2.0
"""k of the lead's confident braking (â_p where â_p + kσ_a < 0) in the criterion (one-sided 97.7 %)."""


def required_decel_mps2(
    range_m: float, range_rate_mps: float, speed_mps: float, lead_accel_mps2: float, standstill_gap_m: float
) -> float:
    """a_req [m/s²] (≤ 0 while closing; module docstring): the constant ego acceleration that
    ends the approach at ``standstill_gap_m``; −inf when the gap is already at or below it and
    closing."""
    d = range_m - standstill_gap_m
    rdot, a_p = range_rate_mps, min(lead_accel_mps2, 0.0)
    if rdot >= 0.0:
        return a_p
    if d <= 0.0:
        return -math.inf
    a_req = a_p - rdot * rdot / (2.0 * d)
    v_p = max(speed_mps + rdot, 0.0)
    if a_p < 0.0 and v_p / -a_p < -rdot / (a_p - a_req):  # the lead stops before the closing ends
        a_req = -speed_mps * speed_mps / (2.0 * (d + v_p * v_p / (-2.0 * a_p)))
    return a_req


class EmergencyBrake:
    """The AEB stage of one vehicle (module docstring): :meth:`apply` after the law's command."""

    def __init__(
        self, authority_mps2: float, accel_min_mps2: float, standstill_gap_m: float, radar: RadarConfig | None
    ):
        self.authority_mps2 = authority_mps2
        """a_AEB [m/s²], the command while engaged."""
        self.accel_min_mps2 = accel_min_mps2
        """a_min [m/s²], the law's own lower limit (the engagement threshold)."""
        self.standstill_gap_m = standstill_gap_m
        self.estimator = LeadEstimator.for_radar(radar)
        self.reset()

    def reset(self) -> None:
        self.estimator.reset()
        self.engaged = False
        """Whether the brake acts now."""
        self.required_decel_mps2 = math.nan
        """a_req of the last sample [m/s²] (NaN without a measured target)."""

    def apply(self, observation: Observation, accel_cmd_mps2: float) -> float:
        """The command after the stage: ``accel_cmd_mps2`` or, engaged, the authority when
        that brakes harder. Reads the raw radar reading (a dropout: prediction only)."""
        r, rdot, v = observation.range_m, observation.range_rate_mps, observation.speed_mps
        previous_target = self.estimator.target_id
        estimate = self.estimator.step(observation.time_s, observation.target_id, math.nan, v + rdot)
        if r != r:  # no reading: keep braking through a dropout the filter still tracks
            lost = observation.time_s - self.estimator.last_measured_s > self.estimator.max_coast_s
            self.required_decel_mps2 = math.nan
            if lost or self.estimator.n_updates == 0:
                self.engaged = False
        else:
            if observation.target_id != previous_target:
                self.engaged = False
            lead_accel = estimate.confident_braking_mps2(AEB_CONFIDENCE_SIGMAS) if estimate.n_updates > 1 else 0.0
            a_req = required_decel_mps2(r, rdot, v, lead_accel, self.standstill_gap_m)
            self.required_decel_mps2 = a_req
            if a_req < self.accel_min_mps2:
                self.engaged = True
            elif a_req >= AEB_RELEASE_SHARE * self.accel_min_mps2:
                self.engaged = False
        if self.engaged:
            return min(accel_cmd_mps2, self.authority_mps2)
        return accel_cmd_mps2


def emergency_brake_of(config: Any, context: ControllerContext | None) -> EmergencyBrake | None:
    """The stage a law's config asks for (its ``emergency_accel_min_mps2``, ``accel_min_mps2``
    and ``standstill_gap_m``; the radar's noise from ``context``), None when it has none (the
    default: the law as printed, ``context`` not read)."""
    authority = getattr(config, "emergency_accel_min_mps2", None)
    if authority is None:
        return None
    radar = None if context is None else context.radar
    return EmergencyBrake(float(authority), float(config.accel_min_mps2), float(config.standstill_gap_m), radar)
