"""Settings that several control laws share, declared, documented and constrained once.

Each class below is a small frozen mixin of :class:`~cacc_mpc.controllers.base.ControllerConfig`
holding one concern; a law's config inherits the ones it uses and adds its own fields, as
do-mpc's ``MPCSettings`` inherits its ``ControllerSettings``. A law that wants another
default for a shared field re-declares only the default (``time_gap_s: float = 0.6``); the
field's meaning and constraint stay here.

===============================  ======================================================  ===============================
mixin                            fields                                                  used by
===============================  ======================================================  ===============================
:class:`SpacingSettings`         ``standstill_gap_m``, ``accel_min_mps2``,               acc, cacc, ploeg, ctg, mpc, idm
                                 ``accel_max_mps2``, ``radar_hold_s``
:class:`TargetLossSettings`      ``target_lost_coast_s``                                 acc, cacc, ploeg, ctg, idm
:class:`V2VSettings`             ``max_message_age_s``                                   cacc, ploeg, mpc
:class:`DegradedGapSettings`     ``degraded_time_gap_s``, ``time_gap_rate_s_per_s``,     cacc, ploeg
                                 ``v2v_recovery_s``
:class:`CruiseSettings`          ``speed_gain_1ps``                                      ploeg, ctg, mpc
:class:`SetSpeedCapSettings`     ``cap_at_set_speed``                                    ploeg, ctg
:class:`EmergencyBrakeSettings`  ``emergency_accel_min_mps2``                            acc, cacc, ploeg, ctg
===============================  ======================================================  ===============================

The defaults and the reasoning behind the degraded-mode ones are those of
:mod:`cacc_mpc.controllers.degraded` (``RADAR_HOLD_S``, ``TARGET_LOST_COAST_S``,
``V2V_RECOVERY_S``, ``TIME_GAP_RATE_S_PER_S``), where the pieces that use them live.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from ..validation import BOOLEAN, NONNEGATIVE, POSITIVE, Constraints, Interval, OrNone
from .base import ControllerConfig
from .degraded import RADAR_HOLD_S, TARGET_LOST_COAST_S, TIME_GAP_RATE_S_PER_S, V2V_RECOVERY_S


@dataclass(frozen=True, kw_only=True)
class SpacingSettings(ControllerConfig):
    """The spacing policy and command limits of a law that follows a radar target."""

    standstill_gap_m: float = 2.0
    """d_min [m], the gap kept at standstill in the spacing policy d_min + h·v (paper, after
    Rajamani 2006); one value for all laws, so that their gaps compare."""
    accel_min_mps2: float = -5.0
    """a_min^des [m/s²], the lowest command, a deceleration (paper); the grip limit −μ̂ g
    narrows it where a law uses μ̂."""
    accel_max_mps2: float = 2.0
    """a_max^des [m/s²], the highest command (paper); narrowed by μ̂ g as a_min^des."""
    radar_hold_s: float = RADAR_HOLD_S
    """Radar hold [s]: a dropout is bridged with the last valid R, Ṙ (or the predecessor's
    dead-reckoned V2V data where the law is connected) for this long, recorded as
    ``Mode.SPACING_DEGRADED``; then the target counts as lost (ours; reasoning at
    :data:`cacc_mpc.controllers.degraded.RADAR_HOLD_S`)."""

    constraints: ClassVar[Constraints] = {
        "standstill_gap_m": POSITIVE,
        "accel_min_mps2": Interval(high=0, high_open=True, reason="a deceleration"),
        "accel_max_mps2": POSITIVE,
        "radar_hold_s": NONNEGATIVE,
    }


@dataclass(frozen=True, kw_only=True)
class TargetLossSettings(ControllerConfig):
    """What a law does once the radar hold has expired with the target still lost."""

    target_lost_coast_s: float = TARGET_LOST_COAST_S
    """Coast [s] after the hold: no acceleration for this long (and for good at standstill),
    so that a car that was just there is not driven into (ours;
    :data:`cacc_mpc.controllers.degraded.TARGET_LOST_COAST_S`)."""

    constraints: ClassVar[Constraints] = {"target_lost_coast_s": NONNEGATIVE}


@dataclass(frozen=True, kw_only=True)
class V2VSettings(ControllerConfig):
    """The age limit of the V2V messages a connected law uses."""

    max_message_age_s: float = 0.5
    """Older V2V messages count as missing (five missed 10 Hz broadcasts)."""

    constraints: ClassVar[Constraints] = {"max_message_age_s": POSITIVE}


@dataclass(frozen=True, kw_only=True)
class DegradedGapSettings(V2VSettings):
    """The radar-only fallback of a connected law when its V2V link is lost, and the way back.

    The gap moves between h and h_deg = max(h, ``degraded_time_gap_s``) at
    ``time_gap_rate_s_per_s``, never as a step; the link counts as connected again after
    ``v2v_recovery_s`` of fresh messages (:class:`~cacc_mpc.controllers.degraded.V2VLink`,
    :class:`~cacc_mpc.controllers.degraded.DegradedTimeGap`).
    """

    degraded_time_gap_s: float = 1.1
    """h_deg [s], the time gap without V2V (max(h, h_deg) is used): the radar-only fallback
    (the Winner law for the CACC, the CTG law for Ploeg's) is string stable iff h ≥ 2τ, 1 s at
    the paper's τ = 0.5 s; 1.1 s is the gap of the paper's commercial ACC."""
    time_gap_rate_s_per_s: float = TIME_GAP_RATE_S_PER_S
    """Rate limit ρ of the change between h and h_deg [s/s] (ours;
    :data:`cacc_mpc.controllers.degraded.TIME_GAP_RATE_S_PER_S`)."""
    v2v_recovery_s: float = V2V_RECOVERY_S
    """Fresh messages for this long [s] end a V2V loss (ours;
    :data:`cacc_mpc.controllers.degraded.V2V_RECOVERY_S`)."""

    constraints: ClassVar[Constraints] = {
        "degraded_time_gap_s": POSITIVE,
        "time_gap_rate_s_per_s": POSITIVE,
        "v2v_recovery_s": NONNEGATIVE,
    }


@dataclass(frozen=True, kw_only=True)
class CruiseSettings(ControllerConfig):
    """The proportional cruise law k (v_set − v) towards the driver's set speed."""

    speed_gain_1ps: float = 0.3
    """Gain k [1/s] of the cruise law k (v_set − v) (Plexe's cruise control, Segata et al.
    2014): used without a radar target, and as the set-speed cap on the gap law."""

    constraints: ClassVar[Constraints] = {"speed_gain_1ps": POSITIVE}


@dataclass(frozen=True, kw_only=True)
class SetSpeedCapSettings(CruiseSettings):
    """The set-speed cap of a gap law that has none in print (ours)."""

    cap_at_set_speed: bool = True
    """True: the command is min(gap law, k (v_set − v)), never driving above the set speed
    behind a distant target (ours; the law's module docstring); False: the law as printed."""

    constraints: ClassVar[Constraints] = {"cap_at_set_speed": BOOLEAN}


@dataclass(frozen=True, kw_only=True)
class EmergencyBrakeSettings(ControllerConfig):
    """The optional automatic emergency brake beneath a reference law (:mod:`cacc_mpc.controllers.aeb`)."""

    emergency_accel_min_mps2: float | None = None
    """a_AEB [m/s²], the authority of the law's emergency brake, which may command below
    ``accel_min_mps2`` once the required deceleration says the law cannot avoid a collision
    (an AEB's 1 g: −9.81; the tyres limit what the plant gets); None: no emergency brake, the
    law as printed."""

    constraints: ClassVar[Constraints] = {
        "emergency_accel_min_mps2": OrNone(Interval(high="accel_min_mps2", reason="at most accel_min_mps2"))
    }
