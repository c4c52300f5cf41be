"""The paper's CACC with Add-Ons: the commercial ACC, unchanged, with V2V- and grip-modified inputs.

The ACC of :mod:`cacc_mpc.controllers.acc` is kept as a fixed component ("the original ACC
function block is considered as a fixed component and consequently is not modified"); the
Add-Ons only change what it is fed, through :meth:`CommercialACC.command`: the time gap
(h → h_mod), the command limits (grip) and the range rate of the spacing law (Ṙ → Ṙ_mod).
Symbols: v the ego speed, Ṙ the radar range rate, h ``time_gap_s`` (0.6 s in the paper).

**Inverse time to collision with the Leading vehicle** (eq. ``TTCEL``), from the newest
fresh V2V message of the vehicle two ahead:

.. math::
    TTC^{-1}_{E,L} = \\frac{\\Delta v_{E,L}}{\\Delta x_{E,L}}, \\qquad
    \\Delta v_{E,L} = v - v_{lead}, \\qquad
    \\Delta x_{E,L} = (x_{lead} - L_{lead}) - x

Positions are front bumpers, so Δx is the bumper-to-bumper distance from the ego's front to
the Leading vehicle's rear; it spans the Preceding car and both gaps (the reason the paper
raises TTC_lim to 6 s). Δx is floored at 0.1 m so that TTC⁻¹ stays finite on inconsistent
data. The message state is dead-reckoned over its age with its own acceleration,
x + v·age + a·age²/2 and v + a·age (stopping at v = 0 if it is braking), so that a 5G
latency does not bias Δx and Δv.

**Modified range rate** (eqs. ``FCA_R_mod``, ``FCA_R_mod_ttc``), n₁ ``road_speed_limit_mps``
(the paper: "the imposed speed limit of the road"; 130 km/h, the Italian motorway limit),
n₂ = TTC⁻¹_lim = 1/``ttc_lim_s``:

.. math::
    \\dot R_{mod} = \\begin{cases}
      \\left(1 - \\operatorname{sgn}(\\dot R)\\frac{\\Delta v_{E,L}}{n_1}\\right)\\dot R
        & TTC^{-1}_{E,L} < TTC^{-1}_{lim} \\\\
      \\left(1 - \\operatorname{sgn}(\\dot R)\\frac{\\Delta v_{E,L}}{n_1}
        + \\frac{TTC^{-1}_{E,L} - TTC^{-1}_{lim}}{n_2}\\right)\\dot R
        & TTC^{-1}_{E,L} \\ge TTC^{-1}_{lim}
    \\end{cases}

With only one vehicle ahead (no fresh Leading message but a fresh Preceding one) the range
rate used is the one of larger magnitude between the radar Ṙ and the V2V
v_prec − v (dead-reckoned), "so that the worst case scenario is considered"; there is no
TTC term. Ṙ_mod is used only by the spacing law ("when the cars are in Spacing Control")
and by d_brak below; the mode switching, the switching line and the parabola see the radar
Ṙ, as the ACC does.

**Grip** μ̂ = ``Observation.mu_estimate`` (Cyber Tyre), when ``use_grip``: the limits of
every mode (clip, parabola, feed-forward) become

.. math::
    a_{min} = \\max(-5, -\\hat\\mu g), \\qquad a_{max} = \\min(2, \\hat\\mu g)

**Braking critical distance** (eq. ``dbrak_FCA``, after Moon 2009) and modified time gap
(eq. ``h_mod``), τ_s,delay ``braking_delay_s``, f(μ) the friction scaling with
f(μ_min) = μ_norm/μ_min = 4.5, f(μ_norm) = 1, μ_min = 0.2, μ_norm = 0.9:

.. math::
    d_{brak} = f(\\hat\\mu)\\,\\frac{v^2 - (v + \\dot R_{mod})^2}{2\\,|a_{min}|}
               - \\tau_{s,delay}\\,\\dot R_{mod}, \\qquad
    h_{mod} = \\begin{cases} h & d_{brak} < RH \\\\
              \\dfrac{d_{brak} - d_{min}}{v} & d_{brak} \\ge RH \\end{cases}

with RH = d_min + h v. The speed the ego brakes down to, v + Ṙ_mod, is floored at 0 (a
scaled Ṙ_mod must not make a stopped predecessor "reverse"), and below 0.1 m/s h_mod = h
(the quotient is undefined at standstill). With ``use_grip=False`` μ̂ is ignored
altogether: limits [−5, 2] m/s² and f = 1.

**Where h_mod acts: two readings.** The paper calls h_mod "the time gap that the controlled
vehicle uses to regulate its distance from the preceding one" and says no more; the ACC
takes h as an input in the desired distance (RH, the switching line, d_set of the Winner
law) and, through τ_v = h and τ_d = γ/h (eq. ``taudgamma``), in the Winner gains.

- *h_mod in the desired distance* (the default, ``"cacc"``,
  ``h_mod_in_spacing_gains=False``): RH, the switching line and d_set use h_mod; the gains
  keep τ_v = h, τ_d = γ/h. h_mod regulates the distance, as the sentence says.
- *h_mod also in the gains* (``"cacc_h_mod_gains"``, ``h_mod_in_spacing_gains=True``):
  τ_v = h_mod, τ_d = γ/h_mod as well. When the leader brakes, Ṙ_mod < 0 raises d_brak and
  h_mod (Ṙ_mod = −5 m/s at 25 m/s, μ̂ = 0.5: h_mod = 2.71 s), which divides the damping term
  Ṙ/τ_v of the Winner law by h_mod/h. In the harness's wet ``paper_braking`` run the first
  follower then brakes too little and hits the leader (``docs/paper_reproduction.md``
  measures it), while the paper reports no collision; hence the default.

Both are readings of the same sentence, neither is "the printed one".

**Stale or missing messages.** A message older than ``max_message_age_s`` (or none) counts
as missing and its Add-On is off: no Leading message → no TTC / Δv term. With no fresh
message at all the V2V link is *lost* (:class:`~cacc_mpc.controllers.degraded.V2VLink`;
before the first message it is only *pending* for ``max_message_age_s``): Ṙ_mod = Ṙ, no
d_brak/h_mod, and the CACC degrades to the commercial ACC at the larger time gap
h_deg = ``degraded_time_gap_s`` = 1.1 s, the paper's ACC gap (its Winner law, τ_v = h,
τ_d = γ/h, is string stable iff h ≥ 2τ, 1 s at τ = 0.5 s; at the CACC's h = 0.6 s it is
not). The gap moves from h to h_deg and back at ``time_gap_rate_s_per_s`` (ours, 0.1 s/s:
at 25 m/s the desired distance grows at 2.5 m/s), never as a step, and the link counts as
connected again only after ``v2v_recovery_s`` of fresh messages. In that gap h(t) enters
where h did (RH, the switching line, d_set, the base of h_mod) except the Winner gains,
which keep the nominal τ_v = h: a growing τ_v would weaken the Ṙ/τ_v damping while the gap
is still the short one (a V2V outage as the leader braked to a stop in the stop-and-go run
ended in a collision that the same car avoided with V2V off). The grip
limits still apply (μ̂ comes from the tyre, not from V2V). The command mode is the ACC's,
except that spacing control without V2V is recorded as ``Mode.SPACING_DEGRADED``. A radar
dropout is bridged by the ACC's radar hold, with the predecessor's position from a fresh
message when there is one (:meth:`CommercialACC.sense`).

**Finding on eq. FCA_R_mod_ttc.** The TTC term multiplies Ṙ whatever its sign: with the
Leading vehicle closing in fast (TTC⁻¹ ≥ TTC⁻¹_lim) and the Preceding vehicle pulling away
(Ṙ > 0), it *amplifies* the positive Ṙ, i.e. commands more acceleration, while the text
argues that the term mitigates the risk of collision (true only for Ṙ < 0). Implemented as
printed.

**Emergency brake** (ours, off by default): with ``emergency_accel_min_mps2`` set, the
shared stage of :mod:`cacc_mpc.controllers.aeb` may command below ``accel_min_mps2`` once the
required deceleration says the CACC cannot avoid a collision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, ClassVar

from ..constants import grip_accel_limits_mps2  # importable from here as before
from ..errors import SimulationError
from ..validation import BOOLEAN, NONNEGATIVE, POSITIVE, Constraints, Interval
from .acc import CommercialACC, CommercialACCConfig, CommercialACCSettings, desired_range_m
from .aeb import EmergencyBrake, emergency_brake_of
from .base import Command, ControllerContext, Observation, register
from .degraded import LINK_CONNECTED, LINK_LOST, DegradedTimeGap, V2VLink, degraded_mode
from .prediction import dead_reckon, message_is_fresh
from .settings import DegradedGapSettings

if TYPE_CHECKING:
    from ..channel import V2VMessage

_MIN_GAP_FOR_TTC_M = 0.1
"""Floor of Δx_E,L [m] in TTC⁻¹ (keeps it finite on inconsistent data)."""
_MIN_SPEED_FOR_HMOD_MPS = 0.1
"""Below this ego speed [m/s] h_mod = h ((d_brak − d_min)/v is undefined at standstill)."""


@register
@dataclass(frozen=True, kw_only=True)
class CACCAddOnsConfig(DegradedGapSettings, CommercialACCSettings):
    """Settings of the paper's CACC with Add-Ons (registered as ``"cacc"``).

    All fields of the commercial ACC (:class:`~cacc_mpc.controllers.acc.CommercialACCSettings`,
    the ACC it runs unchanged) plus the Add-Ons' and the V2V fallback's
    (:class:`~cacc_mpc.controllers.settings.DegradedGapSettings`). Default time gap
    h = 0.6 s, the paper's CACC.
    """

    name = "cacc"
    diagnostic_signals: ClassVar[tuple[str, ...]] = (
        *CommercialACCConfig.diagnostic_signals,
        "ttc_inv_lead_1ps",
        "range_rate_mod_mps",
        "braking_distance_m",
        "time_gap_mod_s",
    )
    """Recorded each sample: the ACC's RH and R_line (with h_mod), then what the Add-Ons
    compute, TTC⁻¹_E,L [1/s] (NaN without a fresh Leading message), Ṙ_mod [m/s], d_brak [m]
    (NaN without any fresh message) and h_mod [s]."""
    time_gap_s: float = 0.6
    ttc_lim_s: float = 6.0
    """TTC_lim [s] Ego–Leading (paper; longer than 1.5–4 s as it spans a car)."""
    road_speed_limit_mps: float = 130.0 / 3.6
    """n₁ [m/s], the road speed limit (paper); 130 km/h, the Italian motorway limit."""
    braking_delay_s: float = 0.2
    """τ_s,delay [s], braking actuator delay in d_brak (ours: the paper gives no value)."""
    friction_mu_norm: float = 0.9
    """μ_norm of the friction scaling f(μ), where f = 1 (paper, after Moon 2009)."""
    friction_mu_min: float = 0.2
    """μ_min of the friction scaling f(μ), below ``friction_mu_norm`` (paper, after Moon 2009)."""
    friction_scale_at_min: float = 4.5
    """f(μ_min) = μ_norm/μ_min (paper, after Moon 2009); f(μ_norm) = 1."""
    use_grip: bool = True
    """Use μ̂ for the command limits and f(μ̂); False: limits [a_min, a_max] and f = 1."""
    h_mod_in_spacing_gains: bool = False
    """False: h_mod only in the desired distance (RH, switching line, d_set), the Winner gains
    stay τ_v = h, τ_d = γ/h; True: h_mod also in the gains, τ_v = h_mod, τ_d = γ/h_mod
    (module docstring: the two readings)."""

    constraints: ClassVar[Constraints] = {
        "ttc_lim_s": POSITIVE,
        "road_speed_limit_mps": POSITIVE,
        "braking_delay_s": NONNEGATIVE,
        "friction_mu_norm": Interval(0.0, 1.5, low_open=True),
        "friction_mu_min": Interval(0.0, "friction_mu_norm", low_open=True, high_open=True),
        "friction_scale_at_min": Interval(1),
        "use_grip": BOOLEAN,
        "h_mod_in_spacing_gains": BOOLEAN,
    }

    def build(self, context: ControllerContext) -> CACCAddOns:
        return CACCAddOns(self, emergency_brake_of(self, context))


@register
@dataclass(frozen=True, kw_only=True)
class CACCHModGainsConfig(CACCAddOnsConfig):
    """The CACC with h_mod also in the Winner gains (``"cacc_h_mod_gains"``; module docstring)."""

    name = "cacc_h_mod_gains"
    h_mod_in_spacing_gains: bool = True


@register
@dataclass(frozen=True, kw_only=True)
class CACCSpacingToParabolicConfig(CACCAddOnsConfig):
    """The CACC whose ACC hands spacing control over to the parabolic manoeuvre
    (``"cacc_spacing_to_parabolic"``; see :mod:`cacc_mpc.controllers.acc`)."""

    name = "cacc_spacing_to_parabolic"
    spacing_to_parabolic: bool = True


def friction_scale(
    mu: float,
    mu_min: float = 0.2,
    mu_norm: float = 0.9,
    scale_at_min: float = 4.5,
    scale_at_norm: float = 1.0,
) -> float:
    """Piecewise-linear friction scaling f(μ) of d_brak (paper, after Yi 1999 / Moon 2009)."""
    if mu <= mu_min:
        return scale_at_min
    if mu >= mu_norm:
        return scale_at_norm
    return scale_at_min + (scale_at_norm - scale_at_min) / (mu_norm - mu_min) * (mu - mu_min)


def inverse_ttc_1ps(speed_diff_mps: float, distance_m: float) -> float:
    """TTC⁻¹ = Δv/Δx [1/s] (eq. TTCEL), Δx floored at 0.1 m."""
    return speed_diff_mps / max(distance_m, _MIN_GAP_FOR_TTC_M)


def modified_range_rate_mps(
    range_rate_mps: float,
    lead_speed_diff_mps: float,
    inverse_ttc_1ps: float,
    road_speed_limit_mps: float,
    inverse_ttc_lim_1ps: float,
) -> float:
    """Ṙ_mod [m/s] (eq. FCA_R_mod below TTC⁻¹_lim, eq. FCA_R_mod_ttc at or above; n₂ = TTC⁻¹_lim).

    ``lead_speed_diff_mps`` is Δv_E,L = v_ego − v_lead.
    """
    sign = (range_rate_mps > 0.0) - (range_rate_mps < 0.0)
    factor = 1.0 - sign * lead_speed_diff_mps / road_speed_limit_mps
    if inverse_ttc_1ps >= inverse_ttc_lim_1ps:
        factor += (inverse_ttc_1ps - inverse_ttc_lim_1ps) / inverse_ttc_lim_1ps
    return factor * range_rate_mps


def larger_magnitude(first: float, second: float) -> float:
    """The argument of larger absolute value (``first`` on a tie)."""
    return second if abs(second) > abs(first) else first


def braking_distance_m(
    speed_mps: float,
    range_rate_mps: float,
    accel_min_mps2: float,
    friction_scale: float,
    braking_delay_s: float,
) -> float:
    """d_brak [m] (eq. dbrak_FCA); the target speed v + Ṙ_mod is floored at 0."""
    target_mps = max(speed_mps + range_rate_mps, 0.0)
    braking = (speed_mps * speed_mps - target_mps * target_mps) / (2.0 * abs(accel_min_mps2))
    return friction_scale * braking - braking_delay_s * range_rate_mps


def modified_time_gap_s(time_gap_s: float, brake_distance_m: float, standstill_gap_m: float, speed_mps: float) -> float:
    """h_mod [s] (eq. h_mod): h if d_brak < RH, else (d_brak − d_min)/v; h below 0.1 m/s."""
    if speed_mps < _MIN_SPEED_FOR_HMOD_MPS:
        return time_gap_s
    if brake_distance_m < desired_range_m(speed_mps, time_gap_s, standstill_gap_m):
        return time_gap_s
    return (brake_distance_m - standstill_gap_m) / speed_mps


class CACCAddOns:
    """The CACC with Add-Ons for one vehicle: an unchanged :class:`CommercialACC` plus input Add-Ons.

    Diagnostics of the last step as attributes: ``inverse_ttc_1ps`` (NaN without a fresh
    Leading message), ``range_rate_mod_mps`` (Ṙ_mod), ``brake_distance_m`` (d_brak, NaN when
    off), ``time_gap_mod_s`` (h_mod), ``accel_limits_mps2``; the ACC's own on ``acc``. The
    same values go into ``Command.diagnostics`` (``CACCAddOnsConfig.diagnostic_signals``).
    """

    def __init__(self, config: CACCAddOnsConfig, aeb: EmergencyBrake | None = None) -> None:
        self.config = config
        self.aeb = aeb
        """The optional emergency brake after the Add-Ons' command (:mod:`.aeb`)."""
        self.sample_period_s = config.sample_period_s
        self.acc = CommercialACC(config, v2v_max_age_s=config.max_message_age_s)
        self.link = V2VLink(config.max_message_age_s, config.v2v_recovery_s)
        self.time_gap = DegradedTimeGap(
            config.time_gap_s, config.degraded_time_gap_s, config.time_gap_rate_s_per_s, config.sample_period_s
        )
        self.reset()

    def reset(self) -> None:
        """Reset the ACC, the V2V link, the degraded gap and the diagnostics."""
        self.acc.reset()
        self.link.reset()
        self.time_gap.reset()
        if self.aeb is not None:
            self.aeb.reset()
        self.inverse_ttc_1ps = math.nan
        self.range_rate_mod_mps = math.nan
        self.brake_distance_m = math.nan
        self.time_gap_mod_s = self.config.time_gap_s
        self.accel_limits_mps2 = (self.config.accel_min_mps2, self.config.accel_max_mps2)

    def _fresh(self, observation: Observation, msg: V2VMessage | None) -> V2VMessage | None:
        return msg if message_is_fresh(msg, observation.time_s, self.config.max_message_age_s) else None

    def step(self, observation: Observation) -> Command:
        c = self.config
        if c.use_grip:
            mu = observation.mu_estimate
            if not (math.isfinite(mu) and mu > 0.0):
                raise SimulationError(f"Observation.mu_estimate must be finite and > 0, got {mu!r}")
            accel_min, accel_max = grip_accel_limits_mps2(mu, c.accel_min_mps2, c.accel_max_mps2)
            scale = friction_scale(mu, c.friction_mu_min, c.friction_mu_norm, c.friction_scale_at_min)
        else:
            accel_min, accel_max = c.accel_min_mps2, c.accel_max_mps2
            scale = 1.0
        raw = observation
        observation, ceiling_mps2, radar_held = self.acc.sense(observation)
        has_target = observation.range_m == observation.range_m
        if has_target:  # the V2V link and the gap only matter with a predecessor
            link = self.link.update(observation.time_s, observation.preceding_msg, observation.leading_msg)
            base_time_gap = self.time_gap.update(link == LINK_LOST)
        else:
            link, base_time_gap = self.link.state, self.time_gap.time_gap_s
        time_gap = base_time_gap
        range_rate = observation.range_rate_mps
        range_rate_mod = range_rate
        inverse_ttc = math.nan
        brake_distance = math.nan
        if has_target and link == LINK_CONNECTED:  # a radar target and V2V
            speed = observation.speed_mps
            lead = self._fresh(observation, observation.leading_msg)
            prec = self._fresh(observation, observation.preceding_msg)
            if lead is not None:
                x_lead, v_lead = dead_reckon(
                    lead.position_m, lead.speed_mps, lead.accel_mps2, observation.time_s - lead.send_time_s
                )
                speed_diff = speed - v_lead
                inverse_ttc = inverse_ttc_1ps(speed_diff, x_lead - lead.length_m - observation.position_m)
                range_rate_mod = modified_range_rate_mps(
                    range_rate, speed_diff, inverse_ttc, c.road_speed_limit_mps, 1.0 / c.ttc_lim_s
                )
            elif prec is not None:
                _, v_prec = dead_reckon(
                    prec.position_m, prec.speed_mps, prec.accel_mps2, observation.time_s - prec.send_time_s
                )
                range_rate_mod = larger_magnitude(range_rate, v_prec - speed)
            if lead is not None or prec is not None:
                brake_distance = braking_distance_m(speed, range_rate_mod, accel_min, scale, c.braking_delay_s)
                time_gap = modified_time_gap_s(base_time_gap, brake_distance, c.standstill_gap_m, speed)
        self.inverse_ttc_1ps = inverse_ttc
        self.range_rate_mod_mps = range_rate_mod
        self.brake_distance_m = brake_distance
        self.time_gap_mod_s = time_gap
        self.accel_limits_mps2 = (accel_min, accel_max)
        command = self.acc.command(
            observation,
            time_gap_s=time_gap,
            accel_min_mps2=accel_min,
            accel_max_mps2=min(accel_max, ceiling_mps2),
            spacing_range_rate_mps=range_rate_mod,
            spacing_tau_v_s=None if c.h_mod_in_spacing_gains else c.time_gap_s,
        )
        rh, r_line = command.diagnostic_values(CommercialACCConfig.diagnostic_signals)
        mode = command.mode
        if radar_held or link != LINK_CONNECTED:
            mode = degraded_mode(mode, radar_held, True)
        accel = command.accel_mps2 if self.aeb is None else self.aeb.apply(raw, command.accel_mps2)
        return Command(accel, mode, diagnostics=(rh, r_line, inverse_ttc, range_rate_mod, brake_distance, time_gap))
