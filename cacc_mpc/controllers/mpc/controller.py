"""The MPC step: measure, preview, update the QP vectors, solve, fall back, plan.

At each sample instant t (every ``sample_period_s``), in stages that are methods of
:class:`MPCController` (sense ``_sense``; preview and credit ``_predecessor_stage`` and
``_credit_in_force``; emergency ``_emergency_stage``; rows ``_step_data``; solve ``_solve``;
fallback and command ``_command``; then the plan), each handing the next a named record, and
the step's diagnostics a :class:`MPCDiagnostics`:

1. **limits** from the grip estimate μ̂: a_min = max(−5, −μ̂ g), a_max = min(2, μ̂ g), in an
   emergency a_e = max(``emergency_accel_min_mps2``, −μ̂ g) below (full braking at a_e
   commands ``emergency_accel_min_mps2`` itself, step 5); jerk bounds from μ̂ and the
   emergency flag (:class:`~cacc_mpc.controllers.mpc.config.MPCConfig`). The jerk rows start
   from the command applied last; where no first move fits both the jerk and the input
   bounds, :func:`first_move_bounds` relaxes the least (recorded as ``jerk_relaxation_mps3``).
2. **state** x_0 = [e, Δv, v, a] from the radar (R, Ṙ; optionally the lead filter's
   v̂_p − v, :data:`TRACK_NOISY_RANGE_RATE`) and the INS (v, a), e measured from the
   policy of the QP in use (the connected gap, or the radar-only planning policy d_q + h_q v,
   :attr:`MPCConfig.keep_safe_gap`); without a radar
   target the MPC has nothing to follow and a speed controller u = k(v_set − v) runs
   (``Mode.SPEED``, jerk-limited). Dropouts go through the radar hold the other laws use
   (:class:`~cacc_mpc.controllers.degraded.RadarHold`, with ``hold_predecessor_speed``: the
   MPC brakes within the hold and plans on Δv, so the predecessor's speed is held, not Ṙ):
   bridged for ``radar_hold_s`` after the last valid sample by an estimate
   (``Mode.SPACING_DEGRADED``); after that a fresh V2V message keeps the track (its
   dead-reckoned position, while no farther than the radar last saw it), to brake for only:
   the command is capped at 0 m/s². Without one, a target that was there a moment ago is not
   accelerated into: the command has the hold's target-loss ceiling (0 m/s² for 2 s, then
   rising at 2.5 m/s³; 0 at standstill). Without a target the car does not outdrive its
   radar either: the speed law aims at no more than the **sight speed**
   (:func:`~.model.sight_speed_mps`, the speed from which a stop at b_e = |a_e| within the
   radar's range keeps d_min) and an acceleration keeps v + (t_d + τ_e) u at or below it, so a
   stopped car appearing at the edge of the range can still be stopped for (a property test
   found a car that lost a leader driving away on μ = 0.2, sped up to 22.8 m/s and hit it
   after it had stopped).
3. **preview** of the predecessor's acceleration over the horizon from its newest V2V
   message up to ``preview_max_age_s`` old (its plan, or its acceleration extrapolated;
   :mod:`..prediction`); with a fresh
   message from the vehicle two ahead and ``use_leading_vehicle``, the sample-wise minimum
   of the two (the leading car's shifted by the predecessor's lag), so that a braking two
   cars ahead is anticipated and never cancels one of the predecessor's. No message that young:
   a constant-speed predecessor (a_p = 0) and the larger time gap
   max(h, ``degraded_time_gap_s``) (a QP of its own), recorded as ``Mode.SPACING_DEGRADED``.
   An **emergency** is flagged in the same sample from the whole preview: its lowest sample
   below −``emergency_decel_mps2`` (or half the grip limit where that is lower), a closing
   that needs more, a negative :func:`stopping_margin_m` now (the radar's R and Ṙ, the
   braking rows' exact condition at x_0), or a previous plan that needed gap slack. In an
   emergency a braking predecessor is assumed to keep its current deceleration until it stops
   wherever the preview would relax it sooner (:func:`emergency_preview`): the decaying
   extrapolation suits string stability, not a full stop on a slippery road. A message
   older than ``max_message_age_s`` still feeds the preview but is not trusted: the step is
   recorded as ``Mode.SPACING_DEGRADED`` and uses the radar-only QP; as without any message,
   the braking ahead for the emergency test is the predecessor's acceleration the radar
   is sure of (the lead filter's estimate â_p where â_p + k σ_a < 0,
   :mod:`cacc_mpc.controllers.lead_estimator`), and in an emergency its hardest value since
   the emergency began is held until the predecessor stops (:func:`radar_emergency_preview`).
   **Connected credit** (:mod:`.connected`): from the predecessor's newest message young
   enough for the preview, its declared lag τ_p credits the braking rows with the distance
   its fastest stop covers beyond v_p²/(2 b_p), shrinking with the message's age; the radar
   checks the message (its speed, a braking it does not show, a braking beyond its declared
   limit) and a contradiction withdraws the credit at once (and for
   :data:`DISTRUST_HOLD_S`). The credit the predecessor's own braking spends (its newest
   message's credit at age 0 for its speed now) goes at once; what an ageing message or an
   outage takes falls at most at ``credit_release_rate_mps``: the car opens its gap at that
   rate and records its ``exposure_m``. While a lag is credited the QP plans on the
   connected gap (:func:`~.config.connected_time_gap_s`, h itself at the defaults), else on
   the radar-only one; a switch between the two moves the reference at the same rate. In an
   emergency behind a credited message the preview is the predecessor's broadcast braking
   held while it lasts, and a brake harder than it is released at the emergency jerk.
4. **QP**: the step's :class:`~.condensed.StepData` (state, preview, u_{−1}, input and jerk
   bounds, the braking rows' operating point: linearisation points w̄_k, b_e = |a_e|,
   b_p = max(μ̂ g, b_e, the declared limit, the braking a trusted message broadcasts or the
   radar measures with confidence, the latter no more than the ego's authority), dead time
   t_d, the connected credit, the reference shift; built by keyword) into the QP, then solve:
   with DAQP the unconstrained minimiser first, DAQP (warm started) only when that violates
   a row (:mod:`.solvers`; such a step reports 0 iterations and ``SolverStatus.OPTIMAL``, it
   is the QP's exact solution). The
   points w̄_k follow the previous plan shifted by one sample and are moved (a matrix
   rebuild) when it leaves their ±β band; a solution whose own w_k leave the band is solved
   once more on its own points, so the secant never overstates a margin
   (``n_resolves``).
5. **command** u_0, or the speed controller's if that asks for less (a far target: no
   faster than the set speed). **Fallback** when the solver fails (``SolverStatus.FALLBACK``),
   whatever the solver returned:

   - *brake* towards the emergency limit a_e(μ̂) at the emergency jerk bound,
     u = max(a_e, u_{−1} + j_min T_s), planning a_e over the horizon, while the
     braking-distance margin is negative, and in an emergency (the flag of step 3: a
     predecessor braking beyond the threshold, a closing that needs more than it, a
     negative margin, or a previous solve that needed gap slack) unless a plan made in an
     emergency is at hand. That is the braking the braking rows assume the ego can do
     (b_e = |a_e(μ̂)|): a predecessor braking at no more than μ̂ g cannot be hit from a
     margin ≥ 0, and the exact solution cannot brake harder. A plan made
     before the emergency is no fallback: planned while the predecessor still cruised, it
     holds the speed while the predecessor brakes (a solver failing through the paper's
     braking from its first sample drove 1 s on such a plan and collided at every μ,
     measured);
   - *otherwise* the previous plan shifted by one sample while it is at most
     ``MAX_FALLBACK_STEPS`` old (in an emergency only a plan made in one, which knew the
     braking ahead; an intermittently failing solver then brakes about as the exact solution
     does instead of ratcheting the command down to a_min at every failure), then the MPC's
     own unconstrained linear law u = K_x x + K_u u_{−1} + K_d·preview (:mod:`.linear`).
     Neither sees the braking row; the step at which the margin turns negative, or the
     predecessor or the closing asks for hard braking, brakes.

   Always clipped to the input and jerk bounds (a_e(μ̂) ≥ −μ̂ g). **Full braking**: in an
   emergency a command at a_e(μ̂) (within :data:`FULL_BRAKING_TOLERANCE_MPS2`) goes to the
   authority ``emergency_accel_min_mps2``, which the tyres limit (an automatic emergency brake
   commands its full authority and lets ABS hold the slip): with μ̂ = μ − 0.2 for every
   follower, the leader stopping at 0.95 μ g, the model's −μ̂ g made car 1 collide in 5 of 6
   stops (90/130 km/h, μ 0.6/0.8/1.0). The next step's jerk rows start from a_e(μ̂), the
   command as the model sees it.
6. **plan**: the predicted acceleration a_0 … a_N of the inputs with the command actually
   applied first (in every mode: a speed-law step broadcasts what it does), stamped with t,
   broadcast by the loop; without a radar target, that command held through the lag.

Diagnostics (:class:`MPCConfig`): ``qp_update_time_s`` (the step's data into the QP and
matrix rebuilds; f and the bounds are filled within the solve, when DAQP needs them),
``max_slack_m``, ``preview_accel_mps2`` (the previewed predecessor acceleration now), the
three slacks, the braking rows' dead time, the first move's jerk relaxation, the emergency
flag.
"""

from __future__ import annotations

import math
import time
from typing import NamedTuple

import numpy as np

from ...constants import GRAVITY_MPS2, grip_accel_limits_mps2
from ..base import Command, ControllerContext, Mode, Observation, SolverStatus, clip
from ..degraded import RADAR_HELD, RADAR_MEASURED, TARGET_LOST_COAST_S, RadarHold
from ..lead_estimator import LeadEstimate, LeadEstimator
from ..prediction import Plan, message_is_fresh, preview_accel_mps2, stop_at_standstill
from .condensed import FAILED_SLACKS, CondensedQP, QPOutcome, StepData, all_finite, max_abs_difference
from .config import MPCConfig, build_qp, connected_config, model_lag_max_of, model_lag_of, planning_config
from .config import weights_of as weights_of  # re-exported: it moved to the config with build_qp
from .connected import (
    declared_brake_mps2,
    declared_lag_s,
    lag_credit_rows_m,
    lag_credit_scalar_m,
    message_disagrees,
)
from .linear import LinearMPCLaw, law_of
from .model import sight_speed_mps, stopping_distance_m
from .solvers import QPSolver, make_solver

EMERGENCY_SLACK_M = 0.01
EMERGENCY_GRIP_SHARE = 0.5
"""On a slippery road an emergency starts at this share of the grip limit |a_min(μ̂)| when
that is below ``emergency_decel_mps2`` (at μ = 0.2 full braking is 1.96 m/s²: an absolute
2 m/s² would never see it)."""
"""A previous solve that needed more slack than this [m] marks an emergency (wider jerk)."""
STEADY_START_MPS = 0.5
"""The largest |Ṙ| [m/s] at a run's first step for which the MPC takes the start for steady
following at the connected gap and assumes the credit of a connected predecessor (released
at ``credit_release_rate_mps`` if no message earns it). A start that closes in faster (a
car arriving behind a braking one) gets no assumed credit: it had no margin to release
(found by the property test of a follower arriving at 23 m/s behind a leader braking at
μ g = 2.45 m/s² from 16 m/s, which the ramped credit let collide)."""
START_GAP_TOLERANCE_M = 1.0
"""A start within this of the radar-only equilibrium gap [m] (or beyond it) is taken for
radar-only following: no credit is assumed (the radar's range noise does not make a car placed
at that gap look connected)."""
TRUST_NOISE_SIGMAS = 4.0
"""The speed check of a message against the radar tolerates at least this many standard
deviations of the radar's range-rate noise: a Gaussian reading falls outside ±4σ with
probability 6·10⁻⁵, once in ~27 min of 10 Hz readings, so noise alone seldom withdraws the
credit (``MPCConfig.v2v_speed_tolerance_mps``)."""
DISTRUST_HOLD_S = 1.0
"""After the radar contradicted the predecessor's message, its messages get no credit for this
long [s] (ten messages at 10 Hz): a lying sender is not trusted again at its next message."""
TRACK_NOISY_RANGE_RATE = False
"""With a noisy radar, read the lead filter's v̂_p − v for Ṙ instead of the reading (:meth:`MPCController._sense`).

Off: a trade measured both ways. At the credited gap the stopping margin in steady following is
well under a metre, and a single range-rate reading 3σ low makes it negative: with V2V on and an
ordinary radar (σ_Ṙ = 0.2 m/s, 100 km/h) the car braked at its full authority for a braking
that was not there (seed 0: 3.4 s of emergency, car 1 from 27.8 down to 21.8 m/s; with the
filter, 0.1 s of emergency over five seeds and no command below −0.9 m/s²). But the filter lags
a real braking the messages hide: behind a leader whose messages lie, with the same radar, 5 of
40 stops collided with the filter against 1 of 40 with the reading (the lying-message runs of
:mod:`cacc_mpc.reports.mpc_connected`, whose page shows the reading's). Neither is safe in both;
a gap that covers the speed reading's noise is the fix, not built."""
RELEASE_MARGIN_MPS2 = 0.5
"""The ego's command must lie this far below the predecessor's broadcast acceleration for the
fast release of its brake [m/s²] (the oscillations' small differences keep the comfort jerk)."""
FULL_BRAKING_TOLERANCE_MPS2 = 1e-3
"""A command in an emergency within this of the lowest the model allows, a_e(μ̂) [m/s²], is
full braking: the command goes to ``emergency_accel_min_mps2`` (the QP's solution at its bound,
to the solver's precision)."""
MAX_FALLBACK_STEPS = 10
"""A previous plan older than this many samples is not reused as a fallback (1 s at 10 Hz)."""


def accel_limits_mps2(config: MPCConfig, mu: float) -> tuple[float, float]:
    """[max(a_min, −μ̂ g), min(a_max, μ̂ g)] [m/s²]: the limits of normal driving."""
    return grip_accel_limits_mps2(mu, config.accel_min_mps2, config.accel_max_mps2)


def emergency_accel_min_mps2(config: MPCConfig, mu: float) -> float:
    """a_e(μ̂) = max(``emergency_accel_min_mps2``, −μ̂ g) [m/s²], the lowest command in an emergency."""
    return grip_accel_limits_mps2(mu, config.emergency_accel_min_mps2, config.accel_max_mps2)[0]


def jerk_limits_mps3(
    config: MPCConfig, accel_min_mps2: float, emergency: bool, emergency_accel_mps2: float | None = None
) -> tuple[float, float]:
    """(j_min, j_max) [m/s³]: ±j_c(μ̂) = ±j_c·|a_min(μ̂)|/|a_min| (``accel_min_mps2`` is
    a_min(μ̂)), the lower one −max(j_c(μ̂), |a_e(μ̂)|/t_rise) in an emergency (a_e:
    ``emergency_accel_mps2``, None: ``accel_min_mps2``); see :class:`MPCConfig`."""
    j_c = config.jerk_comfort_mps3 * min(1.0, abs(accel_min_mps2) / abs(config.accel_min_mps2))
    if emergency:
        a_e = accel_min_mps2 if emergency_accel_mps2 is None else emergency_accel_mps2
        return -max(j_c, abs(a_e) / config.brake_rise_time_s), j_c
    return -j_c, j_c


def braking_margin_m(
    gap_m: float, speed_mps: float, pred_speed_mps: float, decel_mps2: float, config: MPCConfig
) -> float:
    """R − t_r v − (v² − v_p²)/(2b) − d_min [m]: the first iteration's margin (no lag, one
    deceleration for both cars); the controller uses :func:`stopping_margin_m`."""
    v, vp = speed_mps, max(pred_speed_mps, 0.0)
    return gap_m - config.reaction_time_s * v - (v * v - vp * vp) / (2.0 * decel_mps2) - config.standstill_gap_m


def stopping_margin_m(
    gap_m: float,
    speed_mps: float,
    accel_mps2: float,
    pred_speed_mps: float,
    *,
    dead_time_s: float,
    lag_s: float,
    decel_mps2: float,
    pred_decel_mps2: float,
    standstill_gap_m: float,
) -> float:
    """R − D_e(v, a) + v_p²/(2 b_p) − d_min [m] now: < 0 when a stop of the predecessor at b_p
    would bring the ego, braking at b_e after t_d through its lag, closer than d_min
    (:func:`~.model.stopping_distance_m`, the braking rows' exact condition)."""
    vp = max(pred_speed_mps, 0.0)
    stop = float(stopping_distance_m(speed_mps, accel_mps2, dead_time_s, lag_s, decel_mps2))
    return gap_m - stop + vp * vp / (2.0 * pred_decel_mps2) - standstill_gap_m


def first_move_bounds(
    previous_cmd_mps2: float,
    accel_bounds_mps2: tuple[float, float],
    jerk_bounds_mps3: tuple[float, float],
    step_s: float,
    grip_min_mps2: float,
) -> tuple[float, tuple[float, float], float]:
    """(u_{−1} for the jerk rows, input bounds, relaxation [m/s³]) with a first move inside both.

    The jerk rows start from the command applied last. If it lies below what the new input
    bounds allow within one jerk step (an emergency ended, the normal lower limit rose), the
    lower input bound is widened to the command's reach, no lower than the tyre's −μ̂ g
    (``grip_min_mps2``): braking a little longer beyond −5 m/s² is within the grip, a jump in
    the command is not. What still does not fit (a drop of μ̂ below the command) moves the
    start of the jerk rows by the least amount: the tyre's limit holds, the comfort jerk gives.
    """
    u, (lo, hi), (j_lo, j_hi) = previous_cmd_mps2, accel_bounds_mps2, jerk_bounds_mps3
    reach_hi = u + j_hi * step_s
    if reach_hi < lo:
        lo = max(reach_hi, grip_min_mps2)
    start = min(max(u, lo - j_hi * step_s), hi - j_lo * step_s)
    return start, (lo, hi), abs(start - u) / step_s


def emergency_preview(preview_mps2: np.ndarray, pred_speed_mps: float, step_s: float) -> np.ndarray:
    """The preview in an emergency: a braking predecessor keeps braking (its current
    deceleration held until it stops) wherever the preview would relax it sooner; a
    predecessor that is not braking keeps its preview."""
    now = float(preview_mps2[0])
    if now >= 0.0:
        return preview_mps2
    return stop_at_standstill(np.minimum(preview_mps2, now), max(pred_speed_mps, 0.0), step_s)


def radar_emergency_preview(horizon: int, pred_speed_mps: float, pred_accel_mps2: float, step_s: float) -> np.ndarray:
    """The preview in an emergency without a trusted message: the predecessor keeps braking
    at ``pred_accel_mps2`` until it stops (0 when it is not braking: a slower car cut in, a
    closing at constant speed). The controller passes the hardest braking the radar has
    measured since the emergency began (the lead filter's confident estimate,
    :meth:`MPCController._radar_pred_accel_mps2`; a dropout's prediction adds none), bounded by
    −μ̂ g: a noisy or missing reading never relaxes it within the emergency.

    Without it the constant-speed preview of radar-only following credits the predecessor at
    row k with the v_p·k·T_s it would cover at that speed, so a negative stopping margin now
    was met by a mild plan while the predecessor braked at μg (measured: −2.05 m/s² commanded
    behind a leader at −2.94 m/s² from 130 km/h at μ = 0.3, and a collision at the
    standstill). The worst case, −μ̂ g whatever the radar sees, is safe too, but it brakes a
    car to a third of its speed behind a predecessor that brakes at −3 m/s² for a second (a
    car behind it at a short gap then collides, measured). A reading of the last sample alone,
    not held, let radar dropouts (each a zero) and range-rate noise relax the stop until
    the car collided (measured: μ = 0.3 from 130 km/h, V2V lost, one dropout in ten)."""
    return stop_at_standstill(np.full(horizon, min(pred_accel_mps2, 0.0)), max(pred_speed_mps, 0.0), step_s)


class MPCDiagnostics(NamedTuple):
    """What one step records beside its command (``MPCConfig.diagnostic_signals``, in order)."""

    qp_update_time_s: float
    """The step's data into the QP and matrix rebuilds [s] (wall clock)."""
    max_slack_m: float
    preview_accel_mps2: float
    """The previewed predecessor acceleration now (NaN without a message young enough)."""
    gap_slack_m: float
    braking_slack_m: float
    standstill_slack_mps: float
    dead_time_s: float
    """The braking rows' dead time, the message's age included."""
    jerk_relaxation_mps3: float
    emergency: float
    lag_credit_m: float
    """The connected credit in force."""
    exposure_m: float
    """How far the stopping margin falls short of the honest one while a credit is released."""
    credit_withdrawn: float
    jerk_max_mps3: float


class _Limits(NamedTuple):
    accel_min_mps2: float
    accel_max_mps2: float
    emergency_mps2: float
    """a_e(μ̂) = max(``emergency_accel_min_mps2``, −μ̂ g)."""
    grip_min_mps2: float
    """−μ̂ g."""


class _Sensed(NamedTuple):
    range_m: float
    range_rate_mps: float
    """Ṙ [m/s]: the reading, or the lead filter's v̂_p − v (:data:`TRACK_NOISY_RANGE_RATE`)."""
    held: bool
    """The radar hold's estimate, not a reading."""
    lead: LeadEstimate
    """The lead filter's estimate after this sample."""


class _Predecessor(NamedTuple):
    """What the predecessor does and may do (stages *preview* and *credit*)."""

    preview: np.ndarray
    connected: bool
    trusted: bool
    message_age_s: float
    """The age the braking rows add to their dead time (0 without ``message_age_margin``)."""
    pred_accel_mps2: float
    """The radar's confident braking of the predecessor (NaN before two readings)."""
    brake_decel_mps2: float
    """b_e = |a_e(μ̂)|."""
    pred_brake_mps2: float
    """b_p."""
    credit_now_m: float
    credit_rows_m: np.ndarray | None
    withdrawn: bool


class _CreditInForce(NamedTuple):
    force_m: float
    bonus_m: float
    """The credit in force beyond the honest one (released at ``credit_release_rate_mps``)."""
    rows_credit_m: np.ndarray | None
    use_connected: bool


class _Emergency(NamedTuple):
    """Stage *emergency*: the flag and what it changes."""

    emergency: bool
    margin_m: float
    exposure_m: float
    preview: np.ndarray
    dead_time_s: float
    u_start_mps2: float
    accel_bounds_mps2: tuple[float, float]
    jerk_bounds_mps3: tuple[float, float]
    relaxation_mps3: float


class MPCController:
    """The MPC of one vehicle (see the module docstring for one step)."""

    _solver_fault = False
    """An injected solver failure is active (:meth:`inject_solver_fault`)."""

    def inject_solver_fault(self, active: bool) -> None:
        """Fault injection (:class:`cacc_mpc.faults.SolverFault`, called by the loop when one
        starts and ends): while ``active``, every solve counts as failed and the fallback runs."""
        self._solver_fault = active

    def __init__(self, config: MPCConfig, context: ControllerContext) -> None:
        self.config = config
        self.sample_period_s = config.sample_period_s
        self.lag_s = context.lag_s
        self.model_lag_s = model_lag_of(config, context.lag_s)
        """τ̂ of the prediction model."""
        self.brake_lag_s = model_lag_max_of(config, context.lag_s)
        """τ_e, the upper end of the lag interval: the ego's slowest stop in the braking rows."""
        planned = planning_config(config, context.lag_s)
        degraded_gap = max(planned.time_gap_s, config.degraded_time_gap_s or planned.time_gap_s)
        radar_only = planned.replace(time_gap_s=degraded_gap)
        if not isinstance(radar_only, MPCConfig):  # replace keeps the class; for the type checker
            raise TypeError(type(radar_only).__name__)
        self._credit_mode = config.v2v_credit and config.keep_safe_gap
        """The connected rows and their planning gap are in use (:mod:`.connected`)."""
        self._configs: dict[bool, MPCConfig] = {True: connected_config(config, context.lag_s), False: radar_only}
        """The MPC with a trusted message (True: the connected gap, or the planning gap without
        ``v2v_credit``) and without (False, radar only at the larger gap)."""
        self._hears_predecessor = context.hears_predecessor
        """A V2V link from the car ahead at the start exists (else no start credit is assumed)."""
        self._lead_shift = max(0, round(context.lag_s / config.sample_period_s))
        self._lead_estimator = LeadEstimator.for_radar(context.radar, config.lead_jerk_psd_m2ps5)
        """The Kalman filter of the radar target (the braking ahead without a trusted message)."""
        self._sight_m = math.inf if context.radar is None else float(context.radar.range_m)
        """How far the radar sees [m]: the speed without a target stays one it can stop from."""
        noise = 0.0 if context.radar is None else context.radar.range_rate_noise_std_mps
        self._speed_tolerance_mps = max(config.v2v_speed_tolerance_mps, TRUST_NOISE_SIGMAS * noise)
        """The speed tolerance of the trust check [m/s] for this vehicle's radar."""
        self._tracked_range_rate = TRACK_NOISY_RANGE_RATE and noise > 0.0
        """Read the lead filter's v̂_p − v for Ṙ (:meth:`_sense`, :data:`TRACK_NOISY_RANGE_RATE`)."""
        self.reset()

    def reset(self) -> None:
        """Forget the previous command, the plan, the solver workspace and the counters."""
        self._workspaces: dict[float, tuple[CondensedQP, QPSolver, LinearMPCLaw]] = {}
        self.qp: CondensedQP | None = None
        """The QP of the last solve (with or without V2V); built at the first."""
        self.previous_cmd_mps2 = 0.0
        self._plan_inputs: np.ndarray | None = None
        self._plan_points: np.ndarray | None = None
        """w_1 … w_N of the last solved plan (the braking rows' linearisation follows it)."""
        self._plan_age = 0
        self._plan_in_emergency = False
        """The plan was made in an emergency (knowing the braking ahead)."""
        self.n_solves = 0
        self.n_unconstrained = 0
        """Solves answered by the unconstrained minimiser, without a solver call."""
        self.n_fallbacks = 0
        self.n_matrix_builds = 0
        self.n_resolves = 0
        """Second solves of a step whose plan left its braking rows' linearisation band."""
        self._started = False
        self._lead_estimator.reset()
        self._credit_in_force_m: float | None = None
        """The credit the rows used at the last step [m] (it falls at most at
        ``credit_release_rate_mps``). None before the first step, which starts it at the
        credit of a fresh message from a predecessor with the ego's own lag, where a V2V link
        from the car ahead exists (``ControllerContext.hears_predecessor``): a run starts in
        steady following at the gap a connected car keeps, and its first message arrives
        within one broadcast period (a real car reaches that gap only while connected)."""
        self._credit_target_id: int | None = None
        """The radar target whose messages the credit in force came from."""
        self._start_assumes_credit = False
        """The first step took the start for connected steady following (see above)."""
        self._cap_accel_lag: tuple[float, float] | None = None
        """(a_msg [m/s²], τ_c [s]) of the newest message that earned a credit: the credit in
        force never exceeds that message's credit at age 0 for the predecessor's speed now (a
        credit its own braking consumed is gone at once; only the part an ageing message or an
        outage takes is released at ``credit_release_rate_mps``)."""
        self._radar_accel_bound_mps2 = math.nan
        """â_p + k σ_a of the radar's filter at this step [m/s²] (NaN: no estimate yet)."""
        self._distrust_until_s = -math.inf
        """Until when the radar's contradiction of the predecessor's messages withholds credit."""
        self._reference_shift_m = 0.0
        """Extra gap [m] added to the QP's reference, moved to 0 at ``credit_release_rate_mps``:
        a switch between the connected and the radar-only gap is a ramp, not a step."""
        self._last_connected: bool | None = None
        self._emergency_pred_accel_mps2 = 0.0
        """The hardest braking the radar measured in the current untrusted emergency [m/s²]."""
        self.last_inputs: np.ndarray | None = None
        """The solver's inputs of the last solve (None after a failure or an injected fault), for replays."""
        self.last_slack_m = math.nan
        """max(ε_gap, ε_brake) of the last solve [m]: a plan that could not keep d_min or the gap
        a stop needs marks an emergency (the wider jerk bound then lets the brake catch up)."""
        self._limits_of_mu: tuple[float, _Limits] | None = None
        """(μ̂, its limits) of the last step."""
        c = self.config
        self._radar_hold = RadarHold(
            c.radar_hold_s, TARGET_LOST_COAST_S, c.max_message_age_s, hold_predecessor_speed=True
        )
        """Radar hold, V2V track and target-loss ceiling (:mod:`cacc_mpc.controllers.degraded`)."""

    def _workspace(self, connected: bool) -> tuple[CondensedQP, QPSolver, LinearMPCLaw]:
        """QP, solver and linear law for the connected or the radar-only gap, built on first use."""
        c = self._configs[connected]
        if connected not in self._workspaces:
            offset = False if (connected and self._credit_mode) else None
            qp = build_qp(c, self.lag_s, reference_offset=offset)
            self._workspaces[connected] = (qp, make_solver(c.solver, c.backend, c.casadi_solver, qp), law_of(qp))
        return self._workspaces[connected]

    def _new_predecessor(self, target_id: int) -> None:
        """A radar target other than the last one (a cut-in, a cut-out): the credit the old
        predecessor's messages earned is not the new one's, so none is in force until the new
        one's messages earn it."""
        if target_id < 0:
            return
        if self._credit_target_id is not None and target_id != self._credit_target_id:
            if self._credit_in_force_m is not None:
                self._credit_in_force_m = 0.0
            self._cap_accel_lag = None
        self._credit_target_id = target_id

    def _credit(
        self,
        observation: Observation,
        preview: np.ndarray,
        pred_speed_mps: float,
        pred_accel_mps2: float,
        pred_brake_mps2: float,
        accel_max_mps2: float,
    ) -> tuple[float, np.ndarray | None, float, bool]:
        """(honest credit now [m], honest credit of braking rows 1 … N [m] or None, the lag
        credited τ_c [s], withdrawn) from the predecessor's newest message (:mod:`.connected`).

        No credit without ``v2v_credit``, without a message young enough for the preview, or
        without a declared lag; none while the radar contradicts the messages (and for
        :data:`DISTRUST_HOLD_S` after)."""
        c, t = self.config, observation.time_s
        msg = observation.preceding_msg
        if not self._credit_mode or msg is None or not message_is_fresh(msg, t, c.preview_max_age_s):
            return 0.0, None, 0.0, False
        tau = min(declared_lag_s(msg), self.brake_lag_s)
        if tau <= 0.0:  # a predecessor that declares no lag: nothing to credit, nor to release
            self._cap_accel_lag = None
            return 0.0, None, 0.0, False
        reason = message_disagrees(
            msg,
            t,
            pred_speed_mps,
            self._radar_accel_bound_mps2,  # a braking the radar is sure of, not its noise
            pred_brake_mps2=pred_brake_mps2,
            lag_s=declared_lag_s(msg),
            accel_max_mps2=accel_max_mps2,
            speed_tolerance_mps=self._speed_tolerance_mps,
            accel_tolerance_mps2=c.v2v_accel_tolerance_mps2,
        )
        if reason:
            self._distrust_until_s = t + DISTRUST_HOLD_S
        if t < self._distrust_until_s:
            return 0.0, None, tau, True
        # the worse of the message and the radar: a braking the radar sees with confidence
        # spends the credit even where the message does not show it (a message hiding a stop)
        accel = min(msg.accel_mps2, pred_accel_mps2) if math.isfinite(pred_accel_mps2) else msg.accel_mps2
        self._cap_accel_lag = (accel, tau)
        age = max(t - msg.send_time_s, 0.0)
        decay = math.exp(-age / tau)
        now = float(
            lag_credit_scalar_m(pred_speed_mps, max(accel + pred_brake_mps2, 0.0) * decay, tau, pred_brake_mps2)
        )
        rates = np.empty_like(preview)  # c_k from a_p at x_1 … x_N: max(a_p + b_p, 0) e^{−δ/τ}
        rates[:-1], rates[-1] = preview[1:], preview[-1]
        rates += pred_brake_mps2
        np.maximum(rates, 0.0, out=rates)
        rates *= decay
        speeds = np.add.accumulate(preview)  # v_p,k = max(v_p + T_s Σ_{j≤k} a_p,j, 0)
        speeds *= self.sample_period_s
        speeds += pred_speed_mps
        np.maximum(speeds, 0.0, out=speeds)
        return now, lag_credit_rows_m(speeds, rates, tau, pred_brake_mps2), tau, False

    def _preview(self, observation: Observation) -> tuple[np.ndarray, bool, float]:
        """(preview, V2V in use, age of the predecessor's message [s], 0 without one).

        A message is used up to ``preview_max_age_s`` (:class:`MPCConfig`)."""
        c = self.config
        n, ts, t = c.horizon, c.sample_period_s, observation.time_s
        msg = observation.preceding_msg
        if msg is None or not message_is_fresh(msg, t, c.preview_max_age_s):
            return np.zeros(n), False, 0.0
        extrapolation, decay_s = c.preview_extrapolation, c.preview_decay_s
        preview = preview_accel_mps2(msg, t, n, ts, extrapolation=extrapolation, decay_time_s=decay_s)
        lead = observation.leading_msg
        if c.use_leading_vehicle and lead is not None and message_is_fresh(lead, t, c.max_message_age_s):
            lead_preview = preview_accel_mps2(lead, t, n, ts, extrapolation=extrapolation, decay_time_s=decay_s)
            m = self._lead_shift
            if m < n:
                np.minimum(preview[m:], lead_preview[: n - m], out=preview[m:])
        return preview, True, max(t - msg.send_time_s, 0.0)

    def _radar_pred_accel_mps2(self, estimate: LeadEstimate) -> float:
        """The predecessor's braking the radar measures with confidence [m/s²]: from the
        Kalman filter of v + Ṙ (:class:`~cacc_mpc.controllers.lead_estimator.LeadEstimator`,
        the radar's noise, a new track on a new target; stepped in :meth:`_sense`), its
        estimate â_p where â_p + k σ_a < 0 with k = ``lead_accel_confidence_sigmas``, else 0
        (:meth:`~cacc_mpc.controllers.lead_estimator.LeadEstimate.confident_braking_mps2`);
        a held estimate is a prediction only (no reading).
        NaN before the track's second reading (one reading says nothing of an acceleration).
        Sets :attr:`_radar_accel_bound_mps2`, â_p + k σ_a: the radar is sure at k σ that the
        predecessor's acceleration is below it (the trust check's braking test)."""
        if estimate.n_updates < 2:
            self._radar_accel_bound_mps2 = math.nan
            return math.nan
        k = self.config.lead_accel_confidence_sigmas
        self._radar_accel_bound_mps2 = estimate.accel_mps2 + k * estimate.accel_std_mps2
        return estimate.confident_braking_mps2(k)

    def _dead_time_s(self, accel_max_mps2: float, brake_decel_mps2: float) -> float:
        """t_d of the braking rows' matrix (``MPCConfig.reaction_time_s``) [s]: the fixed part
        and half the ramp to the emergency limit; the message age is added per step on the
        rows' right-hand side (:meth:`~.condensed.CondensedQP.age_margin_m`)."""
        c = self.config
        ramp_s = c.brake_rise_time_s * (1.0 + max(accel_max_mps2, 0.0) / brake_decel_mps2)
        return c.reaction_time_s + 0.5 * ramp_s

    def _points(self, qp: CondensedQP, state: np.ndarray, dead_time_s: float) -> np.ndarray:
        """w̄_1 … w̄_N for this step: those in force while the previous plan, shifted by one
        sample, stays within ±β of them; else that shifted plan (the current w without one)."""
        plan = self._plan_points
        if plan is None:
            w0 = state[2] + (dead_time_s + self.brake_lag_s) * state[3]
            shifted = np.full(qp.horizon, w0)
        else:
            shifted = np.empty(qp.horizon)
            shifted[:-1], shifted[-1] = plan[1:], plan[-1]
        in_force = qp.linear_points_mps
        if dead_time_s == qp.dead_time_s and max_abs_difference(shifted, in_force) <= qp.speed_band_mps:
            return in_force
        return shifted

    def step(self, observation: Observation) -> Command:
        """One sample instant, in the stages of the module docstring: sense, preview, the
        braking ahead and the credit, emergency, QP data, solve, fallback and command, plan."""
        c = self.config
        limits = self._limits(observation.mu_estimate)
        a_lo, a_hi = limits.accel_min_mps2, limits.accel_max_mps2
        u_applied = self.previous_cmd_mps2 if self._started else clip(observation.accel_mps2, a_lo, a_hi)
        first_step, self._started = not self._started, True
        speed_cmd = c.speed_gain_1ps * (observation.set_speed_mps - observation.speed_mps)
        sensed = self._sense(observation)
        if sensed is None:  # no radar target (for longer than the hold): speed control under the target-loss ceiling
            return self._speed_step(observation, speed_cmd, u_applied, (a_lo, a_hi), limits.grip_min_mps2)
        update_start = time.perf_counter()
        ahead = self._predecessor_stage(observation, sensed, limits)
        credit = self._credit_in_force(observation, sensed, ahead, first_step)
        qp, solver, law = self._workspace(credit.use_connected)
        self.qp = qp
        stage = self._emergency_stage(observation, sensed, ahead, credit, limits, u_applied)
        data = self._step_data(observation, sensed, ahead, credit, stage, qp, limits)
        solve_start = time.perf_counter()
        outcome, plan_points = self._solve(qp, solver, data)
        solve_end = time.perf_counter()
        u, inputs, mode, status, slack, slacks = self._command(
            observation, sensed, ahead, stage, data, law, outcome, plan_points, speed_cmd, limits
        )
        planned = qp.predicted_accel_mps2(data.state, data.preview_mps2, inputs)
        plan = Plan(observation.time_s, c.sample_period_s, (observation.accel_mps2, *planned.tolist()))
        diagnostics = MPCDiagnostics(
            qp_update_time_s=solve_start - update_start,
            max_slack_m=slack,
            preview_accel_mps2=float(stage.preview[0]) if ahead.connected else math.nan,
            gap_slack_m=slacks[0],
            braking_slack_m=slacks[1],
            standstill_slack_mps=slacks[2],
            dead_time_s=stage.dead_time_s + ahead.message_age_s,
            jerk_relaxation_mps3=stage.relaxation_mps3,
            emergency=float(stage.emergency),
            lag_credit_m=credit.force_m,
            exposure_m=stage.exposure_m,
            credit_withdrawn=float(ahead.withdrawn),
            jerk_max_mps3=data.jerk_bounds_mps3[1],
        )
        return Command(u, mode, status, solve_end - solve_start, outcome.iterations, plan, diagnostics)

    def _limits(self, mu: float) -> _Limits:
        """The step's :class:`_Limits` for the grip estimate μ̂ (kept while μ̂ stays the same)."""
        cached = self._limits_of_mu
        if cached is not None and cached[0] == mu:
            return cached[1]
        c = self.config
        a_lo, a_hi = accel_limits_mps2(c, mu)
        limits = _Limits(a_lo, a_hi, emergency_accel_min_mps2(c, mu), -mu * GRAVITY_MPS2)
        self._limits_of_mu = (mu, limits)
        return limits

    def _sense(self, observation: Observation) -> _Sensed | None:
        """Stage *sense*: the radar's range and range rate through the radar hold (None: no
        target for longer than the hold); a measured target other than the last one is a new
        predecessor (:meth:`_new_predecessor`). The lead filter
        (:class:`~cacc_mpc.controllers.lead_estimator.LeadEstimator`) takes the reading v + Ṙ
        (a held step: a prediction only).

        With :data:`TRACK_NOISY_RANGE_RATE` and a noisy radar (range-rate noise σ > 0) the step
        reads the filter's v̂_p − v for Ṙ once the track has two readings (the stopping margin
        moves by v_p/b_p per m/s of the predecessor's speed, 2.8 m per m/s at 100 km/h and 1 g,
        so a single reading 3σ low can make the credited gap's margin negative); off by default,
        see the constant for the trade. An ideal radar's reading is the truth and is used as it
        is. A held step (a dropout) keeps the radar hold's estimate, whose Ṙ is the last
        reading's: the filter's own prediction through a dropout drifts with its noisy â_p
        (tried: at σ = 0.2 m/s with one dropout in five, commands down to −7.3 m/s² in steady
        following)."""
        hold = self._radar_hold
        radar = hold.update(observation)
        if radar is RADAR_MEASURED:
            self._new_predecessor(observation.target_id)
            v, rdot = observation.speed_mps, observation.range_rate_mps
            lead = self._lead_estimator.step(observation.time_s, observation.target_id, math.nan, v + rdot)
            if self._tracked_range_rate and lead.n_updates >= 2:
                rdot = lead.speed_mps - v
            return _Sensed(observation.range_m, rdot, False, lead)
        if radar is RADAR_HELD:
            lead = self._lead_estimator.step(observation.time_s, self._lead_estimator.target_id, math.nan, math.nan)
            return _Sensed(hold.range_m, hold.range_rate_mps, True, lead)
        return None

    def _predecessor_stage(self, observation: Observation, sensed: _Sensed, limits: _Limits) -> _Predecessor:
        """Stages *preview* and *credit*: the predecessor's previewed acceleration, whether its
        message is trusted, its braking b_p and the credit its newest message earns."""
        c = self.config
        v, rdot = observation.speed_mps, sensed.range_rate_mps
        preview, connected, message_age = self._preview(observation)
        trusted = connected and message_age <= c.max_message_age_s  # else a degraded link: radar decides
        pred_accel = self._radar_pred_accel_mps2(sensed.lead)
        # the predecessor's braking: the largest of μ̂ g, the ego's own limit, its declared one and
        # what it is doing (broadcast in a trusted message, or measured by the radar): a grip
        # under-estimated by μ̂ does not make a predecessor braking harder than μ̂ g look slower
        b_e = -limits.emergency_mps2
        msg = observation.preceding_msg
        doing = -msg.accel_mps2 if trusted and msg is not None else 0.0
        if math.isfinite(pred_accel):  # no more than the ego's authority: beyond it, a misreading
            doing = max(doing, min(-pred_accel, -c.emergency_accel_min_mps2))
        b_p = max(observation.mu_estimate * GRAVITY_MPS2, b_e, declared_brake_mps2(msg), doing)
        credit_now, credit_rows, _, withdrawn = self._credit(
            observation, preview, v + rdot, pred_accel, b_p, limits.accel_max_mps2
        )
        # a message the radar contradicts is not trusted for the emergency either: the radar
        # decides, as the paper's CACC takes the worse of the two (a leader hiding its stop at
        # 0.95 μ g on μ = 0.4 was hit while its message still said it cruised)
        trusted = trusted and not withdrawn
        age = message_age if c.message_age_margin else 0.0
        return _Predecessor(preview, connected, trusted, age, pred_accel, b_e, b_p, credit_now, credit_rows, withdrawn)

    def _credit_in_force(
        self, observation: Observation, sensed: _Sensed, ahead: _Predecessor, first_step: bool
    ) -> _CreditInForce:
        """The credit the rows use this step (it falls at most at ``credit_release_rate_mps``,
        withdrawn at once, never above the newest message's credit at age 0), the rows' credit
        and which QP (connected gap or radar-only) plans."""
        c = self.config
        v, r, rdot, b_p = observation.speed_mps, sensed.range_m, sensed.range_rate_mps, ahead.pred_brake_mps2
        if self._credit_in_force_m is None:  # the first step: a run starts in steady following (see reset)
            starting = first_step and self._credit_mode and self._hears_predecessor
            starting = starting and observation.preceding_msg is None
            starting = starting and abs(rdot) <= STEADY_START_MPS  # a target found later earns its credit
            # a car at its radar-only gap needs no credit to start from (it is not that close)
            radar_only_gap = c.equilibrium_gap_m(v, self.lag_s, predecessor_declares_lag=False)
            starting = starting and r < radar_only_gap - START_GAP_TOLERANCE_M
            self._start_assumes_credit = starting
            self._credit_in_force_m = (
                float(lag_credit_scalar_m(v + rdot, b_p, self.model_lag_s, b_p)) if starting else 0.0
            )
            self._cap_accel_lag = (0.0, self.model_lag_s) if starting else None
        # the credit in force falls at most at the release rate (withdrawn: at once), and never
        # above the newest message's credit at age 0: the predecessor's braking spends it at once
        # (a property test found a car arriving behind a braking one that collided otherwise)
        cap = 0.0
        if self._cap_accel_lag is not None:
            cap_accel, cap_lag = self._cap_accel_lag
            cap = float(lag_credit_scalar_m(v + rdot, max(cap_accel + b_p, 0.0), cap_lag, b_p))
        released = min(self._credit_in_force_m - c.credit_release_rate_mps * c.sample_period_s, cap)
        force = 0.0 if ahead.withdrawn else max(ahead.credit_now_m, released)
        self._credit_in_force_m = force
        bonus = force - ahead.credit_now_m
        if ahead.credit_rows_m is not None:
            rows_credit: np.ndarray | None = ahead.credit_rows_m + bonus
        else:
            rows_credit = np.full(c.horizon, bonus) if bonus > 0.0 else None
        # the connected gap while a message young enough for the preview credits a lag (an
        # older message's credit has shrunk with its age, and the rows hold the car back); a
        # switch of QP under bursty loss raised a follower's L∞ gain to 1.29 (measured)
        use_connected = ahead.credit_rows_m is not None if self._credit_mode else ahead.trusted
        if self._last_connected is None and self._start_assumes_credit:
            use_connected = True  # the first step of a run, in connected steady following (see reset)
        return _CreditInForce(force, bonus, rows_credit, use_connected)

    def _emergency_stage(
        self,
        observation: Observation,
        sensed: _Sensed,
        ahead: _Predecessor,
        credit: _CreditInForce,
        limits: _Limits,
        u_applied: float,
    ) -> _Emergency:
        """Stage *emergency*: the stopping margin now, the emergency flag, the jerk and input
        bounds of the first move and the preview an emergency plans on."""
        c, ts = self.config, self.config.sample_period_s
        v, a = observation.speed_mps, observation.accel_mps2
        r, rdot = sensed.range_m, sensed.range_rate_mps
        a_lo, a_hi, a_e = limits.accel_min_mps2, limits.accel_max_mps2, limits.emergency_mps2
        b_e, b_p, pred_accel, preview = (
            ahead.brake_decel_mps2,
            ahead.pred_brake_mps2,
            ahead.pred_accel_mps2,
            ahead.preview,
        )
        dead_time = self._dead_time_s(a_hi, b_e)
        margin = credit.force_m + stopping_margin_m(  # what the radar sees now: no message age in its dead time
            r,
            v,
            a,
            v + rdot,
            dead_time_s=dead_time,
            lag_s=self.brake_lag_s,
            decel_mps2=b_e,
            pred_decel_mps2=b_p,
            standstill_gap_m=c.standstill_gap_m,
        )
        exposure = max(0.0, credit.bonus_m - margin)  # the honest margin is margin − bonus: its shortfall
        # the braking ahead: the trusted preview's lowest sample, else what the radar measures now
        trusted = ahead.trusted
        preview_min = (
            float(np.minimum.reduce(preview))
            if trusted
            else (min(pred_accel, 0.0) if math.isfinite(pred_accel) else 0.0)
        )
        closing_decel = min(preview_min, 0.0) - (rdot * rdot if rdot < 0.0 else 0.0) / (
            2.0 * max(r - c.standstill_gap_m, 0.1)
        )
        threshold = min(c.emergency_decel_mps2, EMERGENCY_GRIP_SHARE * -a_lo)
        emergency = (
            preview_min < -threshold
            or margin < 0.0
            or closing_decel < -threshold
            or self.last_slack_m > EMERGENCY_SLACK_M
        )
        j_lo, j_hi = jerk_limits_mps3(c, a_lo, emergency, a_e)
        credited = ahead.credit_rows_m is not None and credit.use_connected
        if credited and u_applied < min(float(preview[0]), 0.0) - RELEASE_MARGIN_MPS2:
            # braking harder than the predecessor now does, whose braking a trusted message
            # shows: released as fast as the rows let it (the braking rows and the cost decide;
            # at the comfort jerk a −4 m/s² brake would stay on for 1.6 s more)
            j_hi = max(j_hi, -a_e / c.brake_rise_time_s)
        if emergency and not trusted:  # radar only, or a message sent before the braking may have begun
            if math.isfinite(pred_accel):
                self._emergency_pred_accel_mps2 = min(self._emergency_pred_accel_mps2, pred_accel)
            held_accel = max(self._emergency_pred_accel_mps2, -b_p)
            preview = radar_emergency_preview(c.horizon, v + rdot, held_accel, ts)
        else:
            self._emergency_pred_accel_mps2 = 0.0
            if emergency and credited:
                # the message is current and the rows bound the worst case: follow the
                # predecessor's actual braking (held while it lasts), release when it ends
                preview = stop_at_standstill(np.full(c.horizon, min(float(preview[0]), 0.0)), max(v + rdot, 0.0), ts)
            elif emergency:
                preview = emergency_preview(preview, v + rdot, ts)
        u_start, (lo, hi), relaxation = first_move_bounds(
            u_applied, (a_e if emergency else a_lo, a_hi), (j_lo, j_hi), ts, limits.grip_min_mps2
        )
        return _Emergency(emergency, margin, exposure, preview, dead_time, u_start, (lo, hi), (j_lo, j_hi), relaxation)

    def _step_data(
        self,
        observation: Observation,
        sensed: _Sensed,
        ahead: _Predecessor,
        credit: _CreditInForce,
        stage: _Emergency,
        qp: CondensedQP,
        limits: _Limits,
    ) -> StepData:
        """Stage *rows*: the QP's data of this step, the reference continuous across a switch
        between the connected and the radar-only QP (moved back at ``credit_release_rate_mps``)."""
        c = self.config
        v, b_e = observation.speed_mps, ahead.brake_decel_mps2
        reference_gap = c.standstill_gap_m + qp.reference_offset_m(b_e) + qp.time_gap_s * v
        if self._last_connected is not None and credit.use_connected != self._last_connected:
            old, _, _ = self._workspace(self._last_connected)  # the reference is continuous across the switch
            self._reference_shift_m += (
                c.standstill_gap_m + old.reference_offset_m(b_e) + old.time_gap_s * v - reference_gap
            )
        self._last_connected = credit.use_connected
        shift, step_m = self._reference_shift_m, c.credit_release_rate_mps * c.sample_period_s
        shift = max(shift - step_m, 0.0) if shift > 0.0 else min(shift + step_m, 0.0)
        self._reference_shift_m = shift
        state = np.array([sensed.range_m - reference_gap - shift, sensed.range_rate_mps, v, observation.accel_mps2])
        points = self._points(qp, state, stage.dead_time_s)
        return StepData(
            state=state,
            preview_mps2=stage.preview,
            previous_cmd_mps2=stage.u_start_mps2,
            accel_bounds_mps2=stage.accel_bounds_mps2,
            jerk_bounds_mps3=stage.jerk_bounds_mps3,
            linear_speed_mps=float(points[0]),
            brake_decel_mps2=b_e,
            linear_points_mps=points,
            pred_brake_decel_mps2=ahead.pred_brake_mps2,
            dead_time_s=stage.dead_time_s,
            message_age_s=ahead.message_age_s,
            pred_credit_m=credit.rows_credit_m,
            reference_shift_m=shift,
        )

    def _solve(self, qp: CondensedQP, solver: QPSolver, data: StepData) -> tuple[QPOutcome, np.ndarray | None]:
        """Stage *solve*: the QP of ``data`` and, when its plan leaves the braking rows'
        linearisation band, once more on the plan's own points (the secant may overstate)."""
        rebuilt = qp.update(data)
        self.n_matrix_builds += rebuilt
        outcome = solver.solve(qp, rebuilt)
        plan_points = None
        if all_finite(outcome.inputs):
            plan_points = qp.plan_points_mps(data.state, outcome.inputs)
            if max_abs_difference(plan_points, data.points(qp.horizon)) > qp.speed_band_mps:
                self.n_resolves += 1
                again = data._replace(linear_speed_mps=float(plan_points[0]), linear_points_mps=plan_points)
                self.n_matrix_builds += qp.update(again)
                outcome = solver.solve(qp, True)
                if all_finite(outcome.inputs):
                    plan_points = qp.plan_points_mps(data.state, outcome.inputs)
        self.n_solves += 1
        self.n_unconstrained += outcome.unconstrained
        return outcome, plan_points

    def _command(
        self,
        observation: Observation,
        sensed: _Sensed,
        ahead: _Predecessor,
        stage: _Emergency,
        data: StepData,
        law: LinearMPCLaw,
        outcome: QPOutcome,
        plan_points: np.ndarray | None,
        speed_cmd: float,
        limits: _Limits,
    ) -> tuple[float, np.ndarray, Mode, SolverStatus, float, tuple[float, float, float]]:
        """Stages *fallback* and *command*: the solution or the fallback, the speed law's
        command where it asks for less, the target-loss ceiling, full braking at the authority.
        (u, the inputs broadcast, mode, status, max slack, the three slacks)."""
        c, ts = self.config, self.config.sample_period_s
        lo, hi = stage.accel_bounds_mps2
        j_lo, j_hi = stage.jerk_bounds_mps3
        u_start, emergency = stage.u_start_mps2, stage.emergency
        mode = Mode.MPC if ahead.trusted and not sensed.held else Mode.SPACING_DEGRADED
        status = SolverStatus.OPTIMAL
        failed = self._solver_fault  # an injected failure (cacc_mpc.faults.SolverFault): inject_solver_fault
        if not failed and all_finite(outcome.inputs):
            self.last_inputs, self.last_slack_m = outcome.inputs, outcome.slack_m
            inputs = np.maximum(outcome.inputs, lo)  # clipped to [lo, hi] in a new array
            np.minimum(inputs, hi, out=inputs)
            if outcome.slack_m > EMERGENCY_SLACK_M:
                # no plan keeps the gap a stop needs: the stop itself, as fast as the jerk allows
                # (the penalty of the slack is finite, the stop's need is not)
                inputs[0] = min(inputs[0], clip(u_start + j_lo * ts, lo, hi))
            self._plan_age, self._plan_in_emergency = 0, emergency
            slack, slacks = outcome.slack_m, outcome.slacks
            self._plan_points = plan_points
        else:
            status = SolverStatus.FALLBACK
            self.n_fallbacks += 1
            # a failed solve says nothing, an injected fault's discarded solution included: its
            # slack must not flag the next step an emergency
            self.last_inputs, self.last_slack_m = None, math.nan
            bounds = (lo, hi, j_lo, j_hi)
            inputs = self._fallback_inputs(
                law, u_start, data.state, data.preview_mps2, stage.margin_m, emergency, bounds
            )
            slack, slacks = math.nan, FAILED_SLACKS
            self._plan_points = None
        u = float(inputs[0])
        if speed_cmd < u:
            u_speed = clip(clip(speed_cmd, u_start + j_lo * ts, u_start + j_hi * ts), lo, hi)
            if u_speed < u:
                u, mode = u_speed, Mode.SPEED
        ceiling = self._radar_hold.accel_ceiling_mps2  # 0 on V2V alone: it locates the predecessor, not its lane
        if u > ceiling:
            u = max(ceiling, u_start + j_lo * ts)
        self.previous_cmd_mps2 = u
        if emergency and u <= limits.emergency_mps2 + FULL_BRAKING_TOLERANCE_MPS2:
            # full braking as the model sees it (−μ̂ g, or the authority): the authority itself,
            # which the tyres limit (the plant, ABS); the next step's jerk rows start from a_e
            u = min(u, c.emergency_accel_min_mps2)
        inputs[0] = (
            u  # the broadcast plan starts with the command applied, in every mode (a new array in both branches)
        )
        if status is SolverStatus.OPTIMAL:
            self._plan_inputs = inputs
        return u, inputs, mode, status, slack, (float(slacks[0]), float(slacks[1]), float(slacks[2]))

    def _speed_step(
        self,
        observation: Observation,
        speed_cmd: float,
        u_applied: float,
        accel_bounds: tuple[float, float],
        grip_min: float,
    ) -> Command:
        """No radar target: the speed law under the hold's target-loss ceiling, jerk-limited,
        and the plan of that command held (through the model's lag)."""
        c, ts = self.config, self.config.sample_period_s
        j_lo, j_hi = jerk_limits_mps3(c, accel_bounds[0], False)
        u_start, (lo, hi), relaxation = first_move_bounds(u_applied, accel_bounds, (j_lo, j_hi), ts, grip_min)
        ceiling = self._radar_hold.accel_ceiling_mps2
        b_e, v = -emergency_accel_min_mps2(c, observation.mu_estimate), observation.speed_mps
        sight = math.inf
        if b_e > 0.0:  # (no grip at all: no stop to plan for)
            dead_time = self._dead_time_s(accel_bounds[1], b_e)
            sight = sight_speed_mps(self._sight_m, dead_time, self.brake_lag_s, b_e, c.standstill_gap_m)
        if sight < observation.set_speed_mps:  # the sight speed as the target (above it: the speed law's easing)
            speed_cmd = min(speed_cmd, c.speed_gain_1ps * (sight - v))
            if speed_cmd > 0.0:  # and an acceleration that keeps w = v + (t_d + τ) u at or below it
                speed_cmd = min(speed_cmd, max(sight - v, 0.0) / (dead_time + self.brake_lag_s))
        u = clip(clip(min(speed_cmd, ceiling), u_start + j_lo * ts, u_start + j_hi * ts), lo, hi)
        self.previous_cmd_mps2 = u
        self._plan_inputs = self._plan_points = None
        a = observation.accel_mps2
        decay = np.exp(-ts * np.arange(1, c.horizon + 1) / self.model_lag_s)
        plan = Plan(observation.time_s, ts, (a, *(u + (a - u) * decay).tolist()))
        nan = math.nan
        diagnostics = (nan, nan, nan, nan, nan, nan, nan, relaxation, 0.0, nan, nan, 0.0, j_hi)
        return Command(u, Mode.SPEED, plan=plan, diagnostics=diagnostics)

    def _fallback_inputs(
        self,
        law: LinearMPCLaw,
        u_prev: float,
        state: np.ndarray,
        preview: np.ndarray,
        margin_m: float,
        emergency: bool,
        bounds: tuple[float, float, float, float],
    ) -> np.ndarray:
        """Inputs when the solver failed (module docstring, step 5), within all bounds."""
        a_lo, a_hi, j_lo, j_hi = bounds
        ts = self.config.sample_period_s
        plan = self._plan_inputs if self._plan_age < MAX_FALLBACK_STEPS else None
        if margin_m < 0.0 or (emergency and not (plan is not None and self._plan_in_emergency)):
            # brake towards the grip limit at the emergency jerk bound
            self._plan_inputs = None
            first = clip(u_prev + j_lo * ts, a_lo, a_hi)
            return np.concatenate([[first], np.full(self.config.horizon - 1, a_lo)])
        if plan is not None:
            self._plan_age += 1
            inputs = np.concatenate([plan[1:], plan[-1:]])
            self._plan_inputs = inputs
        else:
            self._plan_inputs = None
            u = float(law.state_gain @ state + law.previous_cmd_gain * u_prev + law.preview_gain @ preview)
            inputs = np.full(self.config.horizon, u)
        first = clip(clip(float(inputs[0]), u_prev + j_lo * ts, u_prev + j_hi * ts), a_lo, a_hi)
        return np.concatenate([[first], np.clip(inputs[1:], a_lo, a_hi)])
