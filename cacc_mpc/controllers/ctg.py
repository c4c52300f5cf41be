"""Linear constant-time-gap (CTG) law of Ioannou & Chien, as quoted by the paper.

Spacing error (eq. ``spacing_err_CTH`` with the spacing policy of eq. ``interv_spac_CTH``):

.. math::
    e = \\varepsilon + d_{min} + h\\,v, \\qquad \\varepsilon = x_i - x_{i-1} + l_{i-1} = -R

Control law (eq. ``controller_CTH``):

.. math::
    a_{des} = -\\frac{1}{h}\\left(\\dot\\varepsilon + \\lambda\\, e\\right)
            = \\frac{\\dot R - \\lambda\\,(d_{min} + h v - R)}{h}

with R the bumper gap (``range_m``), Ṙ its rate (``range_rate_mps``), h ``time_gap_s``,
λ ``gain_lambda_1ps`` and d_min ``standstill_gap_m``. With a first-order lower level of lag
τ it is string stable iff h ≥ 2τ (eq. ``condition_CTH``; Rajamani 2012, §7.5).

Without a radar target the law falls back to a proportional speed controller towards the
set speed v_set (the cruise law :func:`cruise_accel_mps2`, gain k ``speed_gain_1ps``), so that
the harness can run approach phases.

**Set-speed cap** (ours, a deviation from the printed law; ``cap_at_set_speed``, default
True). The printed law has no set speed: behind a distant target its gap term
λ (R − d_min − h v)/h asks for more speed as long as the gap exceeds the policy, so an
approaching car drives well above the driver's set speed. With the cap the command is the
lower of the gap law and the cruise law,

.. math::
    a_{des} = \\min\\left(\\frac{\\dot R - \\lambda\\,(d_{min} + h v - R)}{h},\\; k\\,(v_{set} - v)\\right),

the selection of an ACC between its speed and its gap control (the paper's ACC switches to
speed control when the target is faster than the set speed; Plexe's ACC takes the lower of
its cruise and gap commands, Segata et al. 2014). It is recorded as ``Mode.SPEED`` when the
cruise law is the lower. In steady following below the set speed k (v_set − v) is positive
and large against the gap law's small corrections, so the cap does not act and the law is
eq. controller_CTH exactly; it can act in a transient that asks for more than
k (v_set − v), e.g. at the end of a drive-off close to the set speed.
``cap_at_set_speed=False`` gives the printed law everywhere.

**Radar dropouts** (ours; :mod:`cacc_mpc.controllers.degraded`): for ``radar_hold_s`` after
the last valid sample the law runs on the held range R₀ + Ṙ₀ (t − t₀) and Ṙ₀, recorded as
``Mode.SPACING_DEGRADED``; once the hold has expired with the target still lost the speed
controller's command is capped at 0 m/s² for ``target_lost_coast_s`` (for good at
standstill), so that a car that was just there is not driven into. While the radar
measures and the set-speed cap does not act, the law is eq. controller_CTH exactly.

**Emergency brake** (ours, off by default): with ``emergency_accel_min_mps2`` set, the
shared stage of :mod:`cacc_mpc.controllers.aeb` may command below ``accel_min_mps2`` once the
required deceleration says the law cannot avoid a collision.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..validation import POSITIVE, Constraints
from .aeb import EmergencyBrake, emergency_brake_of
from .base import BatchInputs, Command, ControllerContext, Mode, Observation, clip, register
from .degraded import RADAR_HELD, RADAR_MEASURED, RadarHold
from .settings import EmergencyBrakeSettings, SetSpeedCapSettings, SpacingSettings, TargetLossSettings


@register
@dataclass(frozen=True, kw_only=True)
class CTGConfig(EmergencyBrakeSettings, SetSpeedCapSettings, TargetLossSettings, SpacingSettings):
    """Settings of the linear CTG law (registered as ``"ctg"``).

    Default time gap h = 1.1 s, as the paper's commercial ACC (string stable for τ = 0.5 s).
    Shared fields: :mod:`cacc_mpc.controllers.settings`.
    """

    name = "ctg"
    time_gap_s: float = 1.1
    gain_lambda_1ps: float = 0.1
    """λ [1/s] of eq. controller_CTH (ours: a gentle gap correction, 1/λ = 10 s)."""

    constraints: ClassVar[Constraints] = {"gain_lambda_1ps": POSITIVE}

    def string_transfer_function(self, lag_s: float, delay_s: float) -> Any:
        """Γ of the CTG law (radar only: the V2V delay does not enter)."""
        from ..freqresp import ctg_string_transfer_function

        return ctg_string_transfer_function(self, lag_s)

    def build(self, context: ControllerContext) -> CTGController:
        return CTGController(self, emergency_brake_of(self, context))


def ctg_accel_mps2(
    range_m: float,
    range_rate_mps: float,
    speed_mps: float,
    time_gap_s: float,
    gain_lambda_1ps: float,
    standstill_gap_m: float,
) -> float:
    """Unclipped a_des of eq. controller_CTH [m/s²]."""
    spacing_error_m = standstill_gap_m + time_gap_s * speed_mps - range_m
    return (range_rate_mps - gain_lambda_1ps * spacing_error_m) / time_gap_s


def cruise_accel_mps2(set_speed_mps: float, speed_mps: float, gain_1ps: float) -> float:
    """k (v_set − v) [m/s²], unclipped: the proportional cruise law towards the set speed
    (Plexe's cruise control, Segata et al. 2014), shared by the CTG and Ploeg laws."""
    return gain_1ps * (set_speed_mps - speed_mps)


class CTGController:
    """CTG controller: a static law; its only state is the radar hold (module docstring)."""

    def __init__(self, config: CTGConfig, aeb: EmergencyBrake | None = None) -> None:
        self.config = config
        self.sample_period_s = config.sample_period_s
        self.radar = RadarHold(config.radar_hold_s, config.target_lost_coast_s, None)
        self.aeb = aeb
        """The optional emergency brake after the law (:mod:`.aeb`)."""

    def reset(self) -> None:
        """Forget the last radar measurement."""
        self.radar.reset()
        if self.aeb is not None:
            self.aeb.reset()

    @classmethod
    def batch(cls, controllers: Sequence[CTGController], observations: Sequence[Observation]) -> CTGBatch | None:
        """The law of all ``controllers`` at once (:class:`~cacc_mpc.controllers.base.BatchLaw`);
        None if one of them steps by another law than this module's (a subclass with a law
        of its own, a ``step`` replaced on the class or on the object, a radar hold whose
        ``update`` is not :class:`~cacc_mpc.controllers.degraded.RadarHold`'s, an emergency
        brake after the law)."""
        if any(
            type(c).step is not _CTG_STEP
            or "step" in vars(c)
            or type(c.radar).update is not _HOLD_UPDATE
            or c.aeb is not None
            for c in controllers
        ):
            return None
        return CTGBatch(controllers, observations)

    def step(self, observation: Observation) -> Command:
        command = self._law(observation)
        if self.aeb is None:
            return command
        return command._replace(accel_mps2=self.aeb.apply(observation, command.accel_mps2))

    def _law(self, observation: Observation) -> Command:
        c = self.config
        radar = self.radar.update(observation)
        if radar == RADAR_MEASURED:
            r, rdot, mode = observation.range_m, observation.range_rate_mps, Mode.SPACING
        elif radar == RADAR_HELD:
            r, rdot, mode = self.radar.range_m, self.radar.range_rate_mps, Mode.SPACING_DEGRADED
        else:
            a = cruise_accel_mps2(observation.set_speed_mps, observation.speed_mps, c.speed_gain_1ps)
            a = min(a, self.radar.accel_ceiling_mps2)
            return Command(clip(a, c.accel_min_mps2, c.accel_max_mps2), Mode.SPEED)
        a = ctg_accel_mps2(r, rdot, observation.speed_mps, c.time_gap_s, c.gain_lambda_1ps, c.standstill_gap_m)
        if c.cap_at_set_speed:
            cruise = cruise_accel_mps2(observation.set_speed_mps, observation.speed_mps, c.speed_gain_1ps)
            if cruise < a:
                a, mode = cruise, Mode.SPEED
        return Command(clip(a, c.accel_min_mps2, c.accel_max_mps2), mode)


_CTG_STEP = CTGController.step
_HOLD_UPDATE = RadarHold.update
"""The radar hold's own update: a batch replays it (CTGBatch), a hold with another is stepped car by car."""
"""The per-car law :class:`CTGBatch` reproduces (a ``step`` replaced later is not batched)."""


class CTGBatch:
    """Eq. controller_CTH with the set-speed cap for a group of :class:`CTGController` at once
    (:class:`~cacc_mpc.controllers.base.BatchLaw`): while every member's radar measures, the
    command of member m is

    .. math::
        a_m = \\mathrm{clip}\\left(\\min\\left(\\frac{\\dot R_m - \\lambda_m (d_{min,m} + h_m v_m - R_m)}{h_m},\\;
              k_m (v_{set,m} - v_m)\\right), a_{min,m}, a_{max,m}\\right)

    (the minimum only where ``cap_at_set_speed``), by the same floating-point operations in
    the same order as :meth:`CTGController.step`, so the same values to the last bit. An
    instant at which a member has no radar target (a dropout, nobody ahead, out of range)
    goes to the members' own ``step`` (the radar hold and the target-loss schedule), after
    each member's hold has been told of its last sample measured here."""

    def __init__(self, controllers: Sequence[CTGController], observations: Sequence[Observation]) -> None:
        configs = [c.config for c in controllers]
        self._holds = [c.radar for c in controllers]
        self._time_gap_s = np.array([c.time_gap_s for c in configs])
        self._gain_lambda_1ps = np.array([c.gain_lambda_1ps for c in configs])
        self._standstill_gap_m = np.array([c.standstill_gap_m for c in configs])
        self._speed_gain_1ps = np.array([c.speed_gain_1ps for c in configs])
        self._set_speed_mps = np.array([o.set_speed_mps for o in observations])
        self._capped = np.array([c.cap_at_set_speed for c in configs])
        self._all_capped = bool(self._capped.all())
        self._accel_min_mps2 = np.array([c.accel_min_mps2 for c in configs])
        self._accel_max_mps2 = np.array([c.accel_max_mps2 for c in configs])
        self._last: tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        """(t, R, Ṙ, target, v) of the last instant stepped here, not yet told to the holds."""

    def step(self, inputs: BatchInputs) -> tuple[np.ndarray, np.ndarray] | None:
        """(a_des, mode codes) of every member, or None (some radar without a target)."""
        range_m, speed = inputs.range_m, inputs.speed_mps
        h = self._time_gap_s
        accel = (inputs.range_rate_mps - self._gain_lambda_1ps * (self._standstill_gap_m + h * speed - range_m)) / h
        cruise = self._speed_gain_1ps * (self._set_speed_mps - speed)
        speed_control = cruise < accel
        if not self._all_capped:
            speed_control &= self._capped
        accel = np.where(speed_control, cruise, accel)
        np.minimum(np.maximum(accel, self._accel_min_mps2, out=accel), self._accel_max_mps2, out=accel)
        total = np.add.reduce(accel)
        if total != total:  # a NaN: some radar without a target (the law of finite inputs is finite, and clipped)
            self._tell_holds()
            return None
        self._last = (inputs.time_s, range_m, inputs.range_rate_mps, inputs.target_id, speed.copy())
        return accel, np.where(speed_control, int(Mode.SPEED), int(Mode.SPACING))

    def _tell_holds(self) -> None:
        """Give every member's radar hold the last sample measured here (what its own
        ``update`` would have remembered)."""
        if self._last is None:
            return
        time_s, *columns = self._last
        for hold, r, rdot, target, v in zip(self._holds, *(c.tolist() for c in columns), strict=True):
            hold.measured(time_s, r, rdot, target, v)
        self._last = None
