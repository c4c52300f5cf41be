"""The paper's commercial ACC: speed, linear, parabolic and spacing control on the R–Ṙ plane.

Upper level of a hierarchical ACC (section "Developed Systems Description"): four laws, one
per mode, selected by a state machine on the range / range-rate plane (Fancher 1994). R is
the radar bumper gap (``Observation.range_m``), Ṙ = v_prec − v_ego
(``Observation.range_rate_mps``), v the ego speed, h ``time_gap_s``, d_min
``standstill_gap_m``. Every command is clipped to [a_min, a_max] = [−5, 2] m/s²
(``accel_min_mps2``, ``accel_max_mps2``).

Desired range (eq. ``rtkrtk``), switching-line slope (eq. ``FCA_Tslope``) and switching line
(eq. ``switchingline_formula``), with R_s ``radar_range_m`` and D = 0.04 g
``coasting_decel_mps2``:

.. math::
    RH = d_{min} + h\\,v, \\qquad
    T = \\sqrt{\\frac{\\max(R_s - RH,\\,0)}{2D}}, \\qquad
    R_{line} = -T\\,\\dot R + RH

(the clamp at 0 is ours: when RH > R_s, i.e. v > (R_s − d_min)/h ≈ 134 m/s at the defaults,
the printed root is imaginary; the line then degenerates to R_line = RH).

**Speed control** (eq. ``FCA_CClaw``), a PI on the speed error e = v_user − v:

.. math::
    a_{des} = k_p\\,e + k_i \\int e\\,dt

Anti-windup by conditional integration: the integral is not updated in a step where the
unclipped command lies beyond a limit and the error would drive it further out.

*Entry into speed control* (ours, the paper is silent), I_max
``speed_entry_integral_max_mps2`` = 0.2 m/s²: when SPEED is entered from another mode the
integral starts at

.. math::
    I_0 = \\operatorname{clip}\\big(\\operatorname{clip}(a_{prev}) - k_p e,\\; -I_{max},\\; I_{max}\\big)

so the first command equals the previous one (bumpless) when that differs from k_p e by at
most I_max, and is k_p e ± I_max otherwise. An integral loaded with the previous mode's
effort (e.g. the braking behind a target that changes lane) has to be unwound at the rate
k_i e; neglecting the lag (ė = −a) the PI loop ë + k_p ė + k_i e = 0 has the roots
−0.761 and −0.039 s⁻¹, so I_0 leaves a speed error ≈ I_0/√(k_p² − 4k_i) = 1.39 s·I_0 that
decays with the slow mode's time constant ≈ 25 s. I_max = 0.2 m/s² bounds that error to
0.28 m/s = 1 km/h. After the entry the integral is unbounded (it may have to cancel a
constant disturbance of a detailed plant).

Gains (ours, the paper gives none): k_p = 0.8 s⁻¹, k_i = 0.03 s⁻². On a first-order lag
τ = 0.5 s (the paper's typical lower-level lag) a set-speed step 90 → 100 km/h (initially
saturated at a_max = 2 m/s²) overshoots by 0.49 km/h and enters ±0.5 km/h for good after
2.5 s (``tests/test_acc.py`` checks both). A PI on a pure-integrator plant must overshoot
(the integral returns to zero, so ∫e dt = 0 over the unsaturated phase); a small k_i keeps
that overshoot inside the band, at the price of a slow removal of a constant disturbance
(time constant ≈ 25 s, the slow root above).

**Linear transitional manoeuvre** (eq. ``FCA_line``), k_line ``line_gain_1ps2`` = 0.03:

.. math::
    a_{des} = k_{line}\\,(R - R_{line})

**Parabolic transitional manoeuvre** (eqs. ``FCA_Rparab``, ``FCA_ctrl_parab``),
k_par ``parabola_gain_1ps2`` = 0.4, parabola fixed at mode entry (R_e, Ṙ_e):

.. math::
    R_{parabola} = R_{amn} + \\frac{\\dot R^2}{2\\,|a_{min}|}, \\qquad
    R_{amn} = R_e - \\frac{\\dot R_e^2}{2\\,|a_{min}|}, \\qquad
    a_{des} = a_{min} + k_{par}\\,(R - R_{parabola})

With ``parabola_feedforward=False`` the feed-forward a_min is dropped (a_des =
k_par (R − R_parabola), the bare printed P-law). The paper describes the manoeuvre as the
constant maximum deceleration a_min whose R–Ṙ trajectory is the parabola (with the
predecessor at constant speed R̈ = −a_ego = |a_min|, hence dR/dṘ = Ṙ/|a_min|); a bare
P-law on the distance to the parabola commands zero at the entry point and only brakes
once the gap has fallen below the parabola, so it cannot track it. The feed-forward makes
the parabola the nominal trajectory and uses the P-term as its correction (less braking
when the gap is above the parabola). R_amn is fixed at entry so that the parabola passes
through the entry point (the paper: the trajectory follows the parabola, reaches its
minimum R_amn at Ṙ = 0, continues in the right half-plane and leaves at point C where it
crosses the switching line). The deceleration |a_min| of the geometry is frozen at entry
too; the feed-forward and the clip use the current a_min.

**Spacing control** (Winner, eqs. ``eq_winner``, ``eq_CTH_FCA``, ``taudgamma``), γ
``spacing_tau_product_s2`` = 20 s²:

.. math::
    a_{des} = \\frac{\\dot R}{\\tau_v} - \\frac{d_{set} - R}{\\tau_v\\,\\tau_d}, \\qquad
    d_{set} = d_{min} + h\\,v, \\qquad \\tau_v = h, \\qquad \\tau_d = \\frac{\\gamma}{\\tau_v}

so a cut-in 20 m inside d_set at Ṙ = 0 gives −20/γ = −1 m/s² for any h.

**Mode switching** (one method, :meth:`CommercialACC._next_mode`), tolerances
``tol_speed_linear_m`` = 0.5 m (eq. ``FCA_toll_sp_tr``), ``tol_linear_parabolic_m`` =
−30 m (eq. ``FCA_tol_para``), ``tol_spacing_m`` = 0.5 m:

- from any mode to SPEED when there is no radar target (R is NaN), when R > R_s, or when
  the target pulls away: v + Ṙ > v_user and R − R_line > tol_speed_linear (a target faster
  than the set speed and beyond the switching line is "not considered as a target");
- a change of ``Observation.target_id`` (cut-in, lane change) is evaluated as if coming
  from SPEED;
- SPEED → PARABOLIC if R − R_line < −30 m, else SPEED → LINEAR if R − R_line < 0.5 m;
- LINEAR → PARABOLIC if R − R_line < −30 m; LINEAR → SPACING if |R − RH| < 0.5 m;
- PARABOLIC → SPACING if |R − RH| < 0.5 m; else PARABOLIC → LINEAR once R ≥ R_line
  (point C);
- SPACING has no exit but the three of the first item, unless ``spacing_to_parabolic``.

At most one transition is taken per sample (the law of the new mode runs in that sample).

*Spacing → parabolic handover* (``spacing_to_parabolic``, default False). The paper enters
the parabolic manoeuvre from speed control and the linear manoeuvre and is silent about
spacing control. When the target brakes hard during spacing control R − R_line can fall
far below −30 m (in the harness's ``paper_braking`` run; ``docs/paper_reproduction.md``
measures it) while the Winner law stays in charge; that is the default (our reading:
spacing control has no exit to a transitional manoeuvre). With
``spacing_to_parabolic=True`` (registered as ``"acc_spacing_to_parabolic"``) SPACING →
PARABOLIC when R − R_line < −30 m, and the parabolic manoeuvre returns to SPACING near RH
only once R − R_line ≥ −30 m (otherwise the two modes would alternate sample by sample,
since the handover happens near RH).

**Findings on the printed equations** (the implementation uses the consistent readings):

1. Sign of eqs. ``FCA_line`` and ``FCA_ctrl_parab``. Printed: a_des = k_p (R_line − R) and
   a_des = k_p (R_parabola − R). Read as the ego acceleration this is positive feedback: a
   gap smaller than the line (too close) commands acceleration. With the predecessor at
   constant speed, R̈ = −a_ego, and the printed law gives R̈ = k (R − RH) + k T Ṙ, an
   unstable system; the paper's P-law is consistent only as a command of the *relative*
   acceleration R̈ in the R–Ṙ plane. The ego command is therefore a_ego = k (R − R_line),
   which gives R̈ = −k (R − RH) − k T Ṙ: ω = √0.03 = 0.17 rad/s and ζ = T√k/2 ≈ 1.06
   at T = 12.2 s, the "straight line from B to RH" of the paper.
   ``tests/test_acc.py::test_printed_line_sign_diverges_implemented_converges`` shows both.
2. Eq. ``FCA_Rparab`` prints R_parabola = R_amn + Ṙ²/(2 a_min) with a_min = −5 m/s²: that
   parabola has a *maximum* R_amn at Ṙ = 0, while the text calls R_amn its minimum and the
   trajectory a constant-deceleration manoeuvre. The constant-deceleration parabola is
   R_amn + Ṙ²/(2 |a_min|).

**Radar dropouts and target loss** (ours; the paper is silent, shared with the other laws in
:mod:`cacc_mpc.controllers.degraded`): for ``radar_hold_s`` after the last valid radar
sample the ACC runs on the held estimate R̂ = R₀ + Ṙ₀ (t − t₀), Ṙ̂ = Ṙ₀ and the held
target (recorded as ``Mode.SPACING_DEGRADED`` in the following modes); once the hold has
expired with no target the speed control runs with an acceleration ceiling of 0 m/s² for
``target_lost_coast_s`` (rising at 2.5 m/s³ afterwards; 0 for good at standstill), fed to the
PI as its a_max so that its anti-windup sees it. While the radar measures, nothing of this
acts.

**Emergency brake** (ours, off by default): with ``emergency_accel_min_mps2`` set, the
shared stage of :mod:`cacc_mpc.controllers.aeb` may command below ``accel_min_mps2`` once the
required deceleration says the law cannot avoid a collision.

The core law is :meth:`CommercialACC.command`, which takes the time gap, the limits and
the range rate of the spacing law as inputs: the CACC with Add-Ons
(:mod:`cacc_mpc.controllers.cacc`) reuses it unchanged and only modifies these inputs
(the paper's Add-On architecture).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

from ..constants import GRAVITY_MPS2
from ..validation import BOOLEAN, NONNEGATIVE, POSITIVE, Constraints, Interval
from .aeb import EmergencyBrake, emergency_brake_of
from .base import Command, ControllerContext, Mode, Observation, clip, register
from .degraded import RADAR_HELD, RadarHold, degraded_mode
from .settings import EmergencyBrakeSettings, SpacingSettings, TargetLossSettings

NAN = math.nan


@dataclass(frozen=True, kw_only=True)
class CommercialACCSettings(EmergencyBrakeSettings, TargetLossSettings, SpacingSettings):
    """The fields of the paper's commercial ACC, shared by its config and the CACC's (which
    runs this ACC unchanged, the paper's Add-On architecture).

    Default time gap h = 1.1 s, the paper's commercial ACC (string stable with τ = 0.5 s).
    """

    time_gap_s: float = 1.1
    radar_range_m: float = 150.0
    """R_s [m], maximum radar range used in the switching-line slope T (ours: the paper
    leaves R_s open; 150 m, the 140 m start gap of its braking run is then in range)."""
    coasting_decel_mps2: float = 0.04 * GRAVITY_MPS2
    """D [m/s²], coasting deceleration 0.04 g (paper, after Fancher 1994)."""
    tol_speed_linear_m: float = 0.5
    """tol_speed-linear [m] (paper, eq. FCA_toll_sp_tr)."""
    tol_linear_parabolic_m: float = -30.0
    """tol_linear-parabolic [m], negative (paper, eq. FCA_tol_para, after Fancher 1994)."""
    tol_spacing_m: float = 0.5
    """tol_transitional-spacing [m] (paper)."""
    line_gain_1ps2: float = 0.03
    """k_p of the linear manoeuvre [1/s²] (the paper's commented value)."""
    parabola_gain_1ps2: float = 0.4
    """k_p of the parabolic manoeuvre [1/s²] (the paper's commented value)."""
    spacing_tau_product_s2: float = 20.0
    """γ = τ_v·τ_d [s²] (paper, eq. taudgamma: a 20 m deficit gives −1 m/s²)."""
    speed_kp_1ps: float = 0.8
    """k_p of the speed PI [1/s] (ours: < 1 km/h overshoot on a 10 km/h step; module docstring)."""
    speed_ki_1ps2: float = 0.03
    """k_i of the speed PI [1/s²] (ours, as k_p; 0 gives a P controller)."""
    speed_entry_integral_max_mps2: float = 0.2
    """I_max [m/s²]: bound of the PI integral when speed control is entered (ours; module
    docstring: it bounds the speed error left to the slow PI mode to ≈ 1 km/h)."""
    parabola_feedforward: bool = True
    """True: a_des = a_min + k_par (R − R_parabola); False: the bare printed P-law."""
    spacing_to_parabolic: bool = False
    """True: SPACING → PARABOLIC when R − R_line < ``tol_linear_parabolic_m`` (module
    docstring); False: spacing control keeps the target whatever R − R_line."""

    constraints: ClassVar[Constraints] = {
        "radar_range_m": POSITIVE,
        "coasting_decel_mps2": POSITIVE,
        "tol_speed_linear_m": POSITIVE,
        "tol_linear_parabolic_m": Interval(high=0, high_open=True),
        "tol_spacing_m": POSITIVE,
        "line_gain_1ps2": POSITIVE,
        "parabola_gain_1ps2": POSITIVE,
        "spacing_tau_product_s2": POSITIVE,
        "speed_kp_1ps": POSITIVE,
        "speed_ki_1ps2": NONNEGATIVE,
        "speed_entry_integral_max_mps2": NONNEGATIVE,
        "parabola_feedforward": BOOLEAN,
        "spacing_to_parabolic": BOOLEAN,
    }

    def string_transfer_function(self, lag_s: float, delay_s: float) -> Any:
        """Γ of the Winner spacing law (radar only; the CACC's nonlinear Add-Ons are ignored)."""
        from ..freqresp import winner_law_string_transfer_function

        return winner_law_string_transfer_function(self, lag_s)


@register
@dataclass(frozen=True, kw_only=True)
class CommercialACCConfig(CommercialACCSettings):
    """Settings of the paper's commercial ACC (registered as ``"acc"``; fields:
    :class:`CommercialACCSettings`)."""

    name = "acc"
    diagnostic_signals: ClassVar[tuple[str, ...]] = ("desired_range_m", "switching_line_range_m")
    """Recorded each sample (``Result.diagnostics``): RH and R_line [m] of the time gap in use
    (R_line NaN without a radar target); R − R_line is what the mode switching compares."""

    def build(self, context: ControllerContext) -> CommercialACC:
        return CommercialACC(self, aeb=emergency_brake_of(self, context))


@register
@dataclass(frozen=True, kw_only=True)
class ACCSpacingToParabolicConfig(CommercialACCConfig):
    """The commercial ACC with the spacing → parabolic handover (``"acc_spacing_to_parabolic"``)."""

    name = "acc_spacing_to_parabolic"
    spacing_to_parabolic: bool = True


def desired_range_m(speed_mps: float, time_gap_s: float, standstill_gap_m: float) -> float:
    """RH = d_min + h·v [m] (eq. rtkrtk; also d_set of eq. eq_CTH_FCA)."""
    return standstill_gap_m + time_gap_s * speed_mps


def switching_line_slope_s(desired_range_m: float, radar_range_m: float, coasting_decel_mps2: float) -> float:
    """T = sqrt((R_s − RH)/(2D)) [s] (eq. FCA_Tslope), R_s − RH clamped at 0 when RH > R_s."""
    return math.sqrt(max(radar_range_m - desired_range_m, 0.0) / (2.0 * coasting_decel_mps2))


def switching_line_range_m(range_rate_mps: float, slope_s: float, desired_range_m: float) -> float:
    """R_line = −T·Ṙ + RH [m] (eq. switchingline_formula)."""
    return desired_range_m - slope_s * range_rate_mps


def parabola_vertex_m(range_m: float, range_rate_mps: float, decel_mps2: float) -> float:
    """R_amn [m] of the constant-deceleration parabola through (Ṙ, R); ``decel_mps2`` = |a_min|."""
    return range_m - range_rate_mps * range_rate_mps / (2.0 * abs(decel_mps2))


def parabola_range_m(vertex_range_m: float, range_rate_mps: float, decel_mps2: float) -> float:
    """R_parabola = R_amn + Ṙ²/(2|a_min|) [m] (eq. FCA_Rparab, physical sign; see module doc)."""
    return vertex_range_m + range_rate_mps * range_rate_mps / (2.0 * abs(decel_mps2))


def winner_accel_mps2(
    range_m: float,
    range_rate_mps: float,
    speed_mps: float,
    time_gap_s: float,
    standstill_gap_m: float,
    tau_product_s2: float,
    tau_v_s: float | None = None,
) -> float:
    """Unclipped Winner spacing law [m/s²] (eq. eq_winner with τ_v = h, τ_d = γ/τ_v).

    ``tau_v_s`` overrides τ_v (then τ_d = γ/``tau_v_s``); ``time_gap_s`` is always the h of d_set.
    """
    tau_v = time_gap_s if tau_v_s is None else tau_v_s
    tau_d = tau_product_s2 / tau_v
    d_set = desired_range_m(speed_mps, time_gap_s, standstill_gap_m)
    return range_rate_mps / tau_v - (d_set - range_m) / (tau_v * tau_d)


class CommercialACC:
    """The commercial ACC for one vehicle (state: mode, PI integral, parabola, last target).

    Diagnostics of the last step as attributes: ``mode``, ``desired_range_m`` (RH),
    ``line_range_m`` (R_line), ``parabola_vertex_m`` (R_amn, NaN outside PARABOLIC); RH and
    R_line also in ``Command.diagnostics`` (``CommercialACCConfig.diagnostic_signals``).
    """

    def __init__(
        self, config: CommercialACCSettings, v2v_max_age_s: float | None = None, aeb: EmergencyBrake | None = None
    ) -> None:
        """``v2v_max_age_s``: a connected user (the CACC) lets the radar hold take the
        predecessor's position from V2V messages up to this old; None (the ACC): radar only.
        ``aeb``: the emergency brake after :meth:`step`'s command (:mod:`.aeb`; the CACC
        applies its own after its Add-Ons)."""
        self.config = config
        self.aeb = aeb
        self.sample_period_s = config.sample_period_s
        self.radar = RadarHold(config.radar_hold_s, config.target_lost_coast_s, v2v_max_age_s)
        self.reset()

    def reset(self) -> None:
        """Back to SPEED with an empty integral, no target and a zero previous command."""
        self.radar.reset()
        if self.aeb is not None:
            self.aeb.reset()
        self.mode = Mode.SPEED
        self._integral_mps2 = 0.0
        self._last_accel_mps2 = 0.0
        self._last_target_id: int | None = None
        self.parabola_vertex_m = NAN
        self._parabola_decel_mps2 = -self.config.accel_min_mps2
        self.desired_range_m = NAN
        self.line_range_m = NAN

    def step(self, observation: Observation) -> Command:
        """The ACC command with the configured time gap and limits and the radar Ṙ (or the
        radar hold's estimate, module docstring)."""
        c = self.config
        raw = observation
        observation, ceiling_mps2, held = self.sense(observation)
        command = self.command(
            observation,
            time_gap_s=c.time_gap_s,
            accel_min_mps2=c.accel_min_mps2,
            accel_max_mps2=min(c.accel_max_mps2, ceiling_mps2),
            spacing_range_rate_mps=observation.range_rate_mps,
        )
        if self.aeb is not None:
            command = command._replace(accel_mps2=self.aeb.apply(raw, command.accel_mps2))
        return command._replace(mode=degraded_mode(command.mode, True, False)) if held else command

    def sense(self, observation: Observation) -> tuple[Observation, float, bool]:
        """(observation the law runs on, acceleration ceiling [m/s²], held?): ``observation``
        itself while the radar measures (ceiling inf), a copy with the held estimate during
        a dropout (ceiling 0 once only V2V carries the track), or the observation without
        target and the target-loss ceiling (:class:`~cacc_mpc.controllers.degraded.RadarHold`)."""
        radar = self.radar
        if radar.update(observation) == RADAR_HELD:
            return radar.held_observation(observation), radar.accel_ceiling_mps2, True
        return observation, radar.accel_ceiling_mps2, False

    def command(
        self,
        observation: Observation,
        *,
        time_gap_s: float,
        accel_min_mps2: float,
        accel_max_mps2: float,
        spacing_range_rate_mps: float,
        spacing_tau_v_s: float | None = None,
    ) -> Command:
        """The ACC law with its inputs given explicitly (the Add-On interface).

        ``time_gap_s`` is h in RH, d_set, τ_v and τ_d; ``accel_min_mps2``/``accel_max_mps2``
        the clip limits (a_min also the parabola's deceleration and feed-forward);
        ``spacing_range_rate_mps`` the Ṙ of the Winner law only; ``spacing_tau_v_s``, if
        given, the τ_v of the Winner law (τ_d = γ/τ_v) instead of ``time_gap_s``. Mode
        switching, the switching line and the parabola always use the radar
        ``observation.range_rate_mps``.
        """
        c = self.config
        r = observation.range_m
        rdot = observation.range_rate_mps
        v = observation.speed_mps
        rh = desired_range_m(v, time_gap_s, c.standstill_gap_m)
        has_target = r == r and r <= c.radar_range_m
        if has_target:
            slope = switching_line_slope_s(rh, c.radar_range_m, c.coasting_decel_mps2)
            r_line = switching_line_range_m(rdot, slope, rh)
        else:
            r_line = NAN
        target_changed = observation.target_id != self._last_target_id
        self._last_target_id = observation.target_id
        previous = self.mode
        mode = self._next_mode(previous, target_changed, r, rdot, v, observation.set_speed_mps, r_line, rh)

        if mode == Mode.SPEED:
            a = self._speed_pi(observation, previous != Mode.SPEED, accel_min_mps2, accel_max_mps2)
        elif mode == Mode.LINEAR:
            a = c.line_gain_1ps2 * (r - r_line)
        elif mode == Mode.PARABOLIC:
            if previous != Mode.PARABOLIC or target_changed:
                self._parabola_decel_mps2 = -accel_min_mps2
                self.parabola_vertex_m = parabola_vertex_m(r, rdot, self._parabola_decel_mps2)
            r_par = parabola_range_m(self.parabola_vertex_m, rdot, self._parabola_decel_mps2)
            feedforward = accel_min_mps2 if c.parabola_feedforward else 0.0
            a = feedforward + c.parabola_gain_1ps2 * (r - r_par)
        else:
            a = winner_accel_mps2(
                r,
                spacing_range_rate_mps,
                v,
                time_gap_s,
                c.standstill_gap_m,
                c.spacing_tau_product_s2,
                spacing_tau_v_s,
            )
        if mode != Mode.PARABOLIC:
            self.parabola_vertex_m = NAN
        a = clip(a, accel_min_mps2, accel_max_mps2)
        self.mode = mode
        self._last_accel_mps2 = a
        self.desired_range_m = rh
        self.line_range_m = r_line
        return Command(a, mode, diagnostics=(rh, r_line))

    def _next_mode(
        self,
        mode: int,
        target_changed: bool,
        range_m: float,
        range_rate_mps: float,
        speed_mps: float,
        set_speed_mps: float,
        line_range_m: float,
        desired_range_m: float,
    ) -> Mode:
        """The mode of this sample from the previous one (all transitions; module docstring)."""
        c = self.config
        if range_m != range_m or range_m > c.radar_range_m:
            return Mode.SPEED
        deviation_m = range_m - line_range_m
        if speed_mps + range_rate_mps > set_speed_mps and deviation_m > c.tol_speed_linear_m:
            return Mode.SPEED
        if target_changed:
            mode = Mode.SPEED
        if mode == Mode.SPEED:
            if deviation_m < c.tol_linear_parabolic_m:
                return Mode.PARABOLIC
            if deviation_m < c.tol_speed_linear_m:
                return Mode.LINEAR
            return Mode.SPEED
        near_rh = abs(range_m - desired_range_m) < c.tol_spacing_m
        if mode == Mode.LINEAR:
            if deviation_m < c.tol_linear_parabolic_m:
                return Mode.PARABOLIC
            return Mode.SPACING if near_rh else Mode.LINEAR
        deep_inside = deviation_m < c.tol_linear_parabolic_m
        if mode == Mode.PARABOLIC:
            if near_rh and not (c.spacing_to_parabolic and deep_inside):
                return Mode.SPACING
            return Mode.LINEAR if range_m >= line_range_m else Mode.PARABOLIC
        return Mode.PARABOLIC if c.spacing_to_parabolic and deep_inside else Mode.SPACING

    def _speed_pi(self, observation: Observation, entering: bool, accel_min: float, accel_max: float) -> float:
        """Eq. FCA_CClaw with conditional-integration anti-windup and a bounded bumpless entry."""
        c = self.config
        error_mps = observation.set_speed_mps - observation.speed_mps
        proportional = c.speed_kp_1ps * error_mps
        if entering:
            bound = c.speed_entry_integral_max_mps2
            bumpless = clip(self._last_accel_mps2, accel_min, accel_max) - proportional
            self._integral_mps2 = clip(bumpless, -bound, bound)
            return proportional + self._integral_mps2
        candidate = self._integral_mps2 + c.speed_ki_1ps2 * error_mps * self.sample_period_s
        unclipped = proportional + candidate
        winding_up = (unclipped > accel_max and error_mps > 0.0) or (unclipped < accel_min and error_mps < 0.0)
        if not winding_up:
            self._integral_mps2 = candidate
        return proportional + self._integral_mps2
