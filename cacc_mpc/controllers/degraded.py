"""Degraded modes shared by the laws: radar hold, target loss, V2V loss, gap ramp.

One module for the ACC, the CACC with Add-Ons, Ploeg's CACC, the CTG law and (its radar hold
and target loss) the MPC. Each
piece is a small stateful object a controller owns, with ``reset`` and one update per
sample; none of them changes anything while the radar measures and V2V is fresh, so that
the normal behaviour of every law stays exactly what its module documents.

**Radar hold** (:class:`RadarHold`). A dropout reads as "no target" (R = NaN). For up to
``hold_s`` after the last valid sample (t₀, R₀, Ṙ₀) the controller runs on an estimate,
"coasting" the radar track as tracking radars do:

.. math::
    \\hat R(t) = R_0 + \\dot R_0\\,(t - t_0), \\qquad \\hat{\\dot R}(t) = \\dot R_0

(after 0.2 s at Ṙ₀ = −1 m/s the held range is R₀ − 0.2 m), floored at 0 m. With a fresh
V2V message from the predecessor (age ≤ ``max_message_age_s``) its dead-reckoned position
and speed give the estimate instead, R̂ = x_p − L_p − x and Ṙ̂ = v_p − v
(:func:`~cacc_mpc.controllers.prediction.dead_reckon`). After ``hold_s`` a fresh message
keeps the track, as long as it places the predecessor no farther than the radar last saw
it (R̂ ≤ R₀ + :data:`V2V_TRACK_MARGIN_M`), but with an acceleration ceiling of 0 m/s²: V2V
locates the predecessor but cannot confirm that it is still in the lane, so on V2V alone
the car may brake for it, never accelerate.

**Target lost** (hold and V2V track over, radar still without target). Speed control
towards the set speed would accelerate into a car that was there a moment ago (a stopped
one at standstill). Instead the command gets a ceiling: 0 m/s² (coast or hold the speed;
braking stays allowed) for ``coast_s``, then the ceiling rises at :data:`RESUME_JERK_MPS3`
until it no longer limits anything and the target is forgotten. At standstill the ceiling stays 0: a
stopped car does not drive off without a target (ours, in the spirit of full-speed-range
ACC, ISO 22179, which leaves the drive-off from a stop to the driver).

``hold_s = 0`` switches the hold off and ``coast_s = 0`` the ceiling (the laws as printed).

**Held predecessor speed** (``hold_predecessor_speed=True``, the MPC's hold). A constant Ṙ₀
assumes that both cars keep their speeds; a controller that brakes or accelerates during the
hold (the MPC plans on Δv) sees its own speed v at every sample, so this variant holds the
predecessor's speed v_p = v₀ + Ṙ₀ instead (v₀ the ego speed at t₀), or takes the
dead-reckoned v_p of a fresh message, and integrates the range sample to sample by the
trapezoid rule:

.. math::
    \\hat{\\dot R}_k = v_p - v_k, \\qquad
    \\hat R_k = \\hat R_{k-1} + \\tfrac12 (\\hat{\\dot R}_{k-1} + \\hat{\\dot R}_k)(t_k - t_{k-1})

(at constant ego speed this is the constant-Ṙ₀ estimate). Beyond the hold, the V2V track
and the target loss are those above.

**V2V link** (:class:`V2VLink`). A connected law uses its predecessor's messages only while
they are fresh. The link is watched only while there is a (measured or held) radar target:
without a predecessor there is nothing to hear. It is *lost* when the newest message is
older than ``max_message_age_s`` or, with no message at all, once a target has been
followed that long without one (a message is missing only when it is overdue); before that
it is *pending*: the law runs without V2V terms at its nominal gap, as it always did before
the first message. After a loss the link is *connected* again only once messages have been fresh
for ``recovery_s`` without a gap, so that a channel at the edge of the age limit (e.g. a
500 ms latency, fresh at most at the instant of arrival) does not toggle the law sample by
sample.

**Degraded time gap** (:class:`DegradedTimeGap`). With the link lost a connected law falls
back to a radar-only law, which needs a larger time gap to be string stable (the CTG and
Winner laws iff h ≥ 2τ with a lower-level lag τ; Rajamani 2012 §7.5). The gap moves
between the nominal h and h_deg = max(h, ``degraded_s``) at a bounded rate ρ
(``rate_s_per_s``), never as a step:

.. math::
    h_{k+1} = h_k + \\operatorname{clip}(h^* - h_k,\\; -\\rho\\,\\Delta t_k,\\; \\rho\\,\\Delta t_k),
    \\qquad h^* = \\begin{cases} h_{deg} & \\text{link lost} \\\\ h & \\text{otherwise} \\end{cases}

(after 1 s at ρ = 0.2 s/s the gap is h + 0.2 s). It is updated with the link, i.e. only
while there is a target, by ρΔt per sample. The desired distance d_min + h v then
moves at ρ v, a set point the laws follow without hard braking, and back at the same rate
when V2V returns (bumpless recovery).
"""

from __future__ import annotations

import math
from dataclasses import replace
from enum import IntEnum
from typing import TYPE_CHECKING

from .base import Mode, Observation
from .prediction import dead_reckon, message_is_fresh

if TYPE_CHECKING:
    from ..channel import V2VMessage

RADAR_HOLD_S = 0.5
"""Default radar hold [s] (as the MPC's ``radar_hold_s``). Long enough to bridge the
dropouts of a tracking radar (a few missed cycles), short enough that the held Ṙ stays a
good estimate: a predecessor braking unseen at 5 m/s² moves the true range away from the
held one by 5·0.5²/2 ≈ 0.6 m within the hold (ours)."""
TARGET_LOST_COAST_S = 2.0
"""Default coast after the hold [s]: the acceleration ceiling stays 0 m/s² for this long
once a target is lost, so that the car does not accelerate towards a target hidden for up
to 2.5 s in all (hold included); the price is 2 s without acceleration, the speed held,
after a real loss such as a lane change of the predecessor (ours)."""
V2V_RECOVERY_S = 0.5
"""Default recovery time of a lost V2V link [s]: five 10 Hz broadcasts fresh in a row (as
the age limit ``max_message_age_s``) before the connected law takes over again (ours)."""
TIME_GAP_RATE_S_PER_S = 0.1
"""Default rate limit ρ of the degraded time gap [s/s] (ours): at 25 m/s the desired
distance moves at ρ v = 2.5 m/s; from the CACC's 0.6 s to 1.1 s takes 5 s."""
RESUME_JERK_MPS3 = 2.5
"""Rate [m/s³] at which the acceleration ceiling rises after the coast: the comfort jerk of
ISO 15622 (ACC), as the MPC's ``jerk_comfort_mps3``."""
STANDSTILL_SPEED_MPS = 0.1
"""Below this ego speed [m/s] the car counts as stopped: no drive-off without a target."""
V2V_TRACK_MARGIN_M = 1.0
"""Beyond the hold, V2V keeps the track while it places the predecessor no farther than
R₀ + this [m] (ours): farther, it has moved away and there is nothing to brake for."""
_CEILING_RELEASED_MPS2 = 10.0
"""A ceiling above every acceleration limit [m/s²]: the lost target is forgotten."""
_TIME_TOL_S = 1e-9
"""Tolerance [s] of time comparisons (sample instants are k·Δt in floating point)."""
_FOLLOWING_MODES = (Mode.LINEAR, Mode.PARABOLIC, Mode.SPACING)


class RadarState(IntEnum):
    """What :meth:`RadarHold.update` found."""

    MEASURED = 0
    """The radar measures a target: use the observation as it is."""
    HELD = 1
    """Dropout bridged: use :attr:`RadarHold.range_m` etc. (estimated)."""
    LOST = 2
    """No target, but one was there recently: no target, accelerations ≤ the ceiling."""
    NONE = 3
    """No target and none recently: the law's own no-target behaviour."""


RADAR_MEASURED, RADAR_HELD, RADAR_LOST, RADAR_NONE = RadarState
"""The members as module constants (a class attribute lookup of an enum costs ≈ 0.15 µs per
comparison in the controllers' hot loop)."""


class RadarHold:
    """Radar hold and target-loss ceiling of one vehicle (module docstring).

    After :meth:`update`: ``state`` (:class:`RadarState`), and when HELD the estimate
    ``range_m`` [m], ``range_rate_mps`` [m/s] and the held ``target_id``; ``accel_ceiling_mps2``
    [m/s²] is the acceleration ceiling: inf while measured or within the hold, 0 while V2V
    alone carries the track, the target-loss schedule when LOST.
    """

    def __init__(
        self, hold_s: float, coast_s: float, max_message_age_s: float | None, *, hold_predecessor_speed: bool = False
    ) -> None:
        """``max_message_age_s``: V2V messages up to this old replace the extrapolation;
        None for a radar-only law. ``hold_predecessor_speed``: within the hold, hold the
        predecessor's speed, not the range rate (module docstring)."""
        self.hold_s = hold_s
        self.coast_s = coast_s
        self.max_message_age_s = max_message_age_s
        self.hold_predecessor_speed = hold_predecessor_speed
        self.reset()

    def reset(self) -> None:
        """Forget the last measurement."""
        self._time0_s = math.nan
        """t₀ of the last valid radar sample (NaN: none to hold); R₀, Ṙ₀ and its target below."""
        self._range0_m = self._range_rate0_mps = math.nan
        self._target0 = -1
        self._v2v_tracking = False
        """V2V may carry the track beyond the hold (until it places the predecessor farther away)."""
        self._held_until_s = -math.inf
        """Time of the last held sample (the target-loss schedule starts there)."""
        self._track = (math.nan, math.nan, math.nan)
        """(t, R̂, Ṙ̂) of the previous sample, the start of the trapezoid (``hold_predecessor_speed``)."""
        self._speed0_mps = math.nan
        """Ego speed at t₀ (``hold_predecessor_speed``: v_p = v₀ + Ṙ₀)."""
        self.state = RadarState.NONE
        self.range_m = math.nan
        self.range_rate_mps = math.nan
        self.target_id = -1
        self.accel_ceiling_mps2 = math.inf

    def update(self, observation: Observation) -> RadarState:
        """Classify this sample and, when HELD or LOST, compute the estimate or the ceiling."""
        r = observation.range_m
        if r == r:  # measured: remember it, nothing else to do
            return self.measured(
                observation.time_s, r, observation.range_rate_mps, observation.target_id, observation.speed_mps
            )
        t0 = self._time0_s
        if t0 != t0:
            self.state = RADAR_NONE
            return RADAR_NONE
        t = observation.time_s
        since_s = t - t0
        v2v = self._v2v_estimate(observation) if self._v2v_tracking else None
        if self.hold_s > 0.0 and since_s <= self.hold_s + _TIME_TOL_S:  # the hold
            if self.hold_predecessor_speed:
                return self._held(t, self._integrated(observation, v2v), math.inf)
            if v2v is None:
                v2v = (self._range0_m + self._range_rate0_mps * since_s, self._range_rate0_mps)
            return self._held(t, v2v, math.inf)
        if v2v is not None and v2v[0] <= self._range0_m + V2V_TRACK_MARGIN_M:  # V2V only: brake, never accelerate
            return self._held(t, v2v, 0.0)
        self._v2v_tracking = False
        return self._lose(t - max(t0 + self.hold_s, self._held_until_s), observation.speed_mps)

    def measured(
        self, time_s: float, range_m: float, range_rate_mps: float, target_id: int, speed_mps: float
    ) -> RadarState:
        """Remember a valid radar sample (t₀, R₀, Ṙ₀, its target, the ego speed): what
        :meth:`update` does with one, and what a batch of laws (:class:`~cacc_mpc.controllers.base.BatchLaw`)
        replays for its members' last sample before they step on their own again."""
        self._time0_s, self._range0_m = time_s, range_m
        self._range_rate0_mps, self._target0 = range_rate_mps, target_id
        if self.hold_predecessor_speed:
            self._speed0_mps = speed_mps
            self._track = (time_s, range_m, range_rate_mps)
        if self.state is not RADAR_MEASURED:
            self.state, self.accel_ceiling_mps2 = RADAR_MEASURED, math.inf
            self._v2v_tracking = self.max_message_age_s is not None and self.hold_s > 0.0
        return RADAR_MEASURED

    def _v2v_estimate(self, observation: Observation) -> tuple[float, float] | None:
        """(R̂, Ṙ̂) from a fresh message of the predecessor (dead-reckoned), else None."""
        msg = observation.preceding_msg
        max_age = self.max_message_age_s
        t = observation.time_s
        if msg is None or max_age is None or not message_is_fresh(msg, t, max_age):
            return None
        x_p, v_p = dead_reckon(msg.position_m, msg.speed_mps, msg.accel_mps2, t - msg.send_time_s)
        return x_p - msg.length_m - observation.position_m, v_p - observation.speed_mps

    def _integrated(self, observation: Observation, v2v: tuple[float, float] | None) -> tuple[float, float]:
        """(R̂, Ṙ̂) with the predecessor's speed held, or from V2V (module docstring)."""
        t_prev, r_prev, rdot_prev = self._track
        if v2v is not None:
            rdot = v2v[1]
        else:
            rdot = self._range_rate0_mps + self._speed0_mps - observation.speed_mps
        r = r_prev + 0.5 * (rdot_prev + rdot) * (observation.time_s - t_prev)
        self._track = (observation.time_s, r, rdot)
        return r, rdot

    def _held(self, time_s: float, estimate: tuple[float, float], ceiling_mps2: float) -> RadarState:
        self.state = RADAR_HELD
        self.range_m = max(estimate[0], 0.0)
        self.range_rate_mps = estimate[1]
        self.target_id = self._target0
        self.accel_ceiling_mps2 = ceiling_mps2
        self._held_until_s = time_s
        return RADAR_HELD

    def _lose(self, lost_for_s: float, speed_mps: float) -> RadarState:
        if self.coast_s == 0.0:
            ceiling = math.inf
        elif speed_mps < STANDSTILL_SPEED_MPS:
            ceiling = 0.0
        else:
            ceiling = RESUME_JERK_MPS3 * max(lost_for_s - self.coast_s, 0.0)
        if ceiling > _CEILING_RELEASED_MPS2:
            self._time0_s = math.nan
            self.state, self.accel_ceiling_mps2 = RADAR_NONE, math.inf
        else:
            self.state, self.accel_ceiling_mps2 = RADAR_LOST, ceiling
        return self.state

    def held_observation(self, observation: Observation) -> Observation:
        """A copy of ``observation`` with the held range, range rate and target (state HELD)."""
        return replace(observation, range_m=self.range_m, range_rate_mps=self.range_rate_mps, target_id=self.target_id)


def degraded_mode(mode: int, radar_held: bool, v2v_missing: bool) -> int:
    """The mode to record: a following mode (LINEAR, PARABOLIC, SPACING) computed on held
    radar data, or SPACING without V2V, becomes ``Mode.SPACING_DEGRADED``; others unchanged."""
    if (radar_held and mode in _FOLLOWING_MODES) or (v2v_missing and mode == Mode.SPACING):
        return Mode.SPACING_DEGRADED
    return mode


class LinkState(IntEnum):
    """What :meth:`V2VLink.update` found."""

    CONNECTED = 0
    """Fresh messages (and, after a loss, fresh for the recovery time): use V2V."""
    PENDING = 1
    """No message yet, but none overdue: no V2V terms, nominal gap."""
    LOST = 2
    """Messages overdue (or not yet recovered): the degraded law."""


LINK_CONNECTED, LINK_PENDING, LINK_LOST = LinkState
"""The members as module constants (see :data:`RADAR_MEASURED`)."""


class V2VLink:
    """Freshness of one vehicle's V2V input with a start grace and a recovery hysteresis."""

    def __init__(self, max_message_age_s: float, recovery_s: float) -> None:
        self.max_message_age_s = max_message_age_s
        self.recovery_s = recovery_s
        self.reset()

    def reset(self) -> None:
        self._start_s = math.nan
        """Time of the first update without any message (start of the grace)."""
        self._was_lost = False
        self._fresh_since_s = math.nan
        """Since when messages are fresh again after a loss."""
        self.state = LinkState.PENDING

    def update(self, time_s: float, msg: V2VMessage | None, other: V2VMessage | None = None) -> LinkState:
        """The link state at ``time_s``; ``msg`` is the predecessor's newest message, ``other``
        a second one the law uses (the CACC's Leading vehicle's): fresh if either is."""
        max_age = self.max_message_age_s
        fresh = (msg is not None and time_s - msg.send_time_s <= max_age) or (
            other is not None and time_s - other.send_time_s <= max_age
        )
        if fresh and not self._was_lost:
            self.state = LINK_CONNECTED
            return LINK_CONNECTED
        if fresh:  # after a loss: connected again once fresh for the recovery time
            if self._fresh_since_s != self._fresh_since_s:
                self._fresh_since_s = time_s
            if time_s - self._fresh_since_s >= self.recovery_s - _TIME_TOL_S:
                self._was_lost = False
                self.state = LINK_CONNECTED
                return LINK_CONNECTED
            self.state = LINK_LOST
            return LINK_LOST
        self._fresh_since_s = math.nan
        if msg is None and other is None and not self._was_lost:
            if self._start_s != self._start_s:
                self._start_s = time_s
            if time_s - self._start_s <= max_age + _TIME_TOL_S:
                self.state = LINK_PENDING
                return LINK_PENDING
        self._was_lost = True
        self.state = LINK_LOST
        return LINK_LOST


class DegradedTimeGap:
    """The rate-limited time gap between the nominal h and h_deg (module docstring).

    One :meth:`update` per controller sample of ``sample_period_s`` (Δt): the gap moves by at
    most ρ·Δt per call, also after a pause without calls (no target), so that it never
    steps.
    """

    def __init__(self, nominal_s: float, degraded_s: float, rate_s_per_s: float, sample_period_s: float) -> None:
        self.nominal_s = nominal_s
        self.degraded_s = max(nominal_s, degraded_s)
        self.max_step_s = rate_s_per_s * sample_period_s
        self.reset()

    def reset(self) -> None:
        self.time_gap_s = self.nominal_s

    def update(self, degraded: bool) -> float:
        """h [s] of this sample, moved towards h_deg (``degraded``) or h by at most ρ·Δt."""
        target = self.degraded_s if degraded else self.nominal_s
        h = self.time_gap_s
        if h == target:
            return h
        step = self.max_step_s
        h = target if abs(target - h) <= step else h + math.copysign(step, target - h)
        self.time_gap_s = h
        return h
