"""The MPC step: measure, preview, update the QP vectors, solve, fall back, plan.

At each sample instant t (every ``sample_period_s``):

1. **limits** from the grip estimate μ̂: a_min = max(−5, −μ̂ g), a_max = min(2, μ̂ g); the
   previous command u_{−1} is clipped into them (after a drop of μ̂ the jerk bound is
   relative to the clipped value); jerk bounds from μ̂ and the emergency flag
   (:class:`~cacc_mpc.controllers.mpc.config.MPCConfig`).
2. **state** x_0 = [e, Δv, v, a] from the radar (R, Ṙ) and the INS (v, a); without a radar
   target the MPC has nothing to follow and a speed controller u = k(v_set − v) runs
   (``Mode.SPEED``, jerk-limited). Dropouts go through the radar hold the other laws use
   (:class:`~cacc_mpc.controllers.degraded.RadarHold`, with ``hold_predecessor_speed``: the
   MPC brakes within the hold and plans on Δv, so the predecessor's speed is held, not Ṙ):
   bridged for ``radar_hold_s`` after the last valid sample by an estimate
   (``Mode.SPACING_DEGRADED``); after that a fresh V2V message keeps the track (its
   dead-reckoned position, while no farther than the radar last saw it), to brake for only:
   the command is capped at 0 m/s². Without one, a target that was there a moment ago is not
   accelerated into: the command has the hold's target-loss ceiling (0 m/s² for 2 s, then
   rising at 2.5 m/s³; 0 at standstill).
3. **preview** of the predecessor's acceleration over the horizon from its newest V2V
   message (its plan, or its acceleration extrapolated; :mod:`..prediction`); with a fresh
   message from the vehicle two ahead and ``use_leading_vehicle``, the sample-wise minimum
   of the two (the leading car's shifted by the predecessor's lag), so that a braking two
   cars ahead is anticipated and never cancels one of the predecessor's. No fresh message:
   a constant-speed predecessor (a_p = 0) and the larger time gap
   max(h, ``degraded_time_gap_s``) (a QP of its own), recorded as ``Mode.SPACING_DEGRADED``.
   In an emergency (``MPCConfig.emergency_decel_mps2``, or half the grip limit where that is
   lower) a braking predecessor is assumed to keep its current deceleration until it stops
   wherever the preview would relax it sooner (:func:`emergency_preview`): the decaying
   extrapolation suits string stability, not a full stop on a slippery road.
4. **QP**: the step's :class:`~.model.StepData` (state, preview, u_{−1}, input and jerk
   bounds, the braking rows' v̄ and b: v̄ is the current speed when the speed left the
   linearisation band or μ̂ changed, which rebuilds the braking rows) into the QP, then
   solve: with DAQP the unconstrained minimiser first, DAQP (warm started) only when that
   violates a row (:mod:`.solvers`; such a step reports 0 iterations and
   ``SolverStatus.OPTIMAL``, it is the QP's exact solution).
5. **command** u_0, or the speed controller's if that asks for less (a far target: no
   faster than the set speed). **Fallback** when the solver fails (``SolverStatus.FALLBACK``),
   whatever the solver returned:

   - *brake* towards the grip limit a_min(μ̂) at the emergency jerk bound,
     u = max(a_min, u_{−1} + j_min T_s), planning a_min over the horizon, while the
     braking-distance margin is negative, and in an emergency (the flag of step 3: a
     predecessor braking beyond the threshold, a closing that needs more than it, a
     negative margin, or a previous solve that needed slack) unless a plan made in an
     emergency is at hand. That is the braking the braking-distance row assumes the ego can
     do (b = |a_min(μ̂)|): a predecessor braking at no more than the ego's own limit cannot
     be hit from a margin ≥ 0, and the exact solution cannot brake harder. A plan made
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

   Always clipped to the input and jerk bounds (a_min(μ̂) ≥ −μ̂ g).
6. **plan**: the predicted acceleration a_0 … a_N, stamped with t, broadcast by the loop.

Diagnostics: ``qp_update_time_s`` (the step's data into the QP and matrix rebuilds; f and
the bounds are filled within the solve, when DAQP needs them), ``max_slack_m`` (ε),
``preview_accel_mps2`` (the previewed predecessor acceleration now).
"""

from __future__ import annotations

import math
import time

import numpy as np

from ...constants import grip_accel_limits_mps2
from ..base import Command, ControllerContext, Mode, Observation, SolverStatus, clip
from ..degraded import RADAR_HELD, RADAR_MEASURED, TARGET_LOST_COAST_S, RadarHold
from ..prediction import Plan, message_is_fresh, preview_accel_mps2, stop_at_standstill
from .config import MPCConfig, build_qp
from .config import weights_of as weights_of  # re-exported: it moved to the config with build_qp
from .linear import LinearMPCLaw, linear_law
from .model import CondensedQP, StepData
from .solvers import QPSolver, make_solver

EMERGENCY_SLACK_M = 0.01
EMERGENCY_GRIP_SHARE = 0.5
"""On a slippery road an emergency starts at this share of the grip limit |a_min(μ̂)| when
that is below ``emergency_decel_mps2`` (at μ = 0.2 full braking is 1.96 m/s²: an absolute
2 m/s² would never see it)."""
"""A previous solve that needed more slack than this [m] marks an emergency (wider jerk)."""
MAX_FALLBACK_STEPS = 10
"""A previous plan older than this many samples is not reused as a fallback (1 s at 10 Hz)."""


def accel_limits_mps2(config: MPCConfig, mu: float) -> tuple[float, float]:
    """[max(a_min, −μ̂ g), min(a_max, μ̂ g)] [m/s²]."""
    return grip_accel_limits_mps2(mu, config.accel_min_mps2, config.accel_max_mps2)


def jerk_limits_mps3(config: MPCConfig, accel_min_mps2: float, emergency: bool) -> tuple[float, float]:
    """(j_min, j_max) [m/s³]: ±j_c, the lower one −max(j_c, |a_min(μ̂)|/t_rise) in an emergency."""
    j_c = config.jerk_comfort_mps3
    if emergency:
        return -max(j_c, abs(accel_min_mps2) / config.brake_rise_time_s), j_c
    return -j_c, j_c


def braking_margin_m(
    gap_m: float, speed_mps: float, pred_speed_mps: float, decel_mps2: float, config: MPCConfig
) -> float:
    """R − t_r v − (v² − v_p²)/(2b) − d_min [m]: < 0 when a road-limit stop of the
    predecessor now would bring the ego closer than d_min."""
    v, vp = speed_mps, max(pred_speed_mps, 0.0)
    return gap_m - config.reaction_time_s * v - (v * v - vp * vp) / (2.0 * decel_mps2) - config.standstill_gap_m


def emergency_preview(preview_mps2: np.ndarray, pred_speed_mps: float, step_s: float) -> np.ndarray:
    """The preview in an emergency: a braking predecessor keeps braking (its current
    deceleration held until it stops) wherever the preview would relax it sooner; a
    predecessor that is not braking keeps its preview."""
    now = float(preview_mps2[0])
    if now >= 0.0:
        return preview_mps2
    return stop_at_standstill(np.minimum(preview_mps2, now), max(pred_speed_mps, 0.0), step_s)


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
        degraded_gap = max(config.time_gap_s, config.degraded_time_gap_s or config.time_gap_s)
        radar_only = config.replace(time_gap_s=degraded_gap)
        if not isinstance(radar_only, MPCConfig):  # replace keeps the class; for the type checker
            raise TypeError(type(radar_only).__name__)
        self._configs: dict[bool, MPCConfig] = {True: config, False: radar_only}
        """The MPC with V2V (True) and without (False, radar only at the larger gap)."""
        self._lead_shift = max(0, round(context.lag_s / config.sample_period_s))
        self.reset()

    def reset(self) -> None:
        """Forget the previous command, the plan, the solver workspace and the counters."""
        self._workspaces: dict[float, tuple[CondensedQP, QPSolver, LinearMPCLaw]] = {}
        self.qp: CondensedQP | None = None
        """The QP of the last solve (with or without V2V); built at the first."""
        self.previous_cmd_mps2 = 0.0
        self._plan_inputs: np.ndarray | None = None
        self._plan_age = 0
        self._plan_in_emergency = False
        """The plan was made in an emergency (knowing the braking ahead)."""
        self.n_solves = 0
        self.n_unconstrained = 0
        """Solves answered by the unconstrained minimiser, without a solver call."""
        self.n_fallbacks = 0
        self.n_matrix_builds = 0
        self._started = False
        self.last_inputs: np.ndarray | None = None
        """The solver's inputs of the last solve (None after a failure or an injected fault), for replays."""
        self.last_slack_m = math.nan
        c = self.config
        self._radar_hold = RadarHold(
            c.radar_hold_s, TARGET_LOST_COAST_S, c.max_message_age_s, hold_predecessor_speed=True
        )
        """Radar hold, V2V track and target-loss ceiling (:mod:`cacc_mpc.controllers.degraded`)."""

    def _workspace(self, connected: bool) -> tuple[CondensedQP, QPSolver, LinearMPCLaw]:
        """QP, solver and linear law for the connected or the radar-only gap, built on first use."""
        c = self._configs[connected]
        if c.time_gap_s not in self._workspaces:
            qp = build_qp(c, self.lag_s)
            self._workspaces[c.time_gap_s] = (
                qp,
                make_solver(c.solver, c.backend, c.casadi_solver, qp),
                linear_law(c, self.lag_s),
            )
        return self._workspaces[c.time_gap_s]

    def _preview(self, observation: Observation) -> tuple[np.ndarray, bool]:
        c = self.config
        n, ts, t = c.horizon, c.sample_period_s, observation.time_s
        msg = observation.preceding_msg
        if msg is None or not message_is_fresh(msg, t, c.max_message_age_s):
            return np.zeros(n), False
        extrapolation, decay_s = c.preview_extrapolation, c.preview_decay_s
        preview = preview_accel_mps2(msg, t, n, ts, extrapolation=extrapolation, decay_time_s=decay_s)
        lead = observation.leading_msg
        if c.use_leading_vehicle and lead is not None and message_is_fresh(lead, t, c.max_message_age_s):
            lead_preview = preview_accel_mps2(lead, t, n, ts, extrapolation=extrapolation, decay_time_s=decay_s)
            m = self._lead_shift
            if m < n:
                np.minimum(preview[m:], lead_preview[: n - m], out=preview[m:])
        return preview, True

    def step(self, observation: Observation) -> Command:
        c = self.config
        ts = c.sample_period_s
        mu = observation.mu_estimate
        a_lo, a_hi = accel_limits_mps2(c, mu)
        u_prev = self.previous_cmd_mps2 if self._started else clip(observation.accel_mps2, a_lo, a_hi)
        u_prev = clip(u_prev, a_lo, a_hi)
        self._started = True
        v, a = observation.speed_mps, observation.accel_mps2
        speed_cmd = c.speed_gain_1ps * (observation.set_speed_mps - v)
        hold = self._radar_hold
        radar = hold.update(observation)
        if radar is RADAR_MEASURED:
            r, rdot, radar_held = observation.range_m, observation.range_rate_mps, False
        elif radar is RADAR_HELD:
            r, rdot, radar_held = hold.range_m, hold.range_rate_mps, True
        else:  # no radar target (for longer than the hold): speed control under the target-loss ceiling
            j_lo, j_hi = jerk_limits_mps3(c, a_lo, False)
            ceiling = hold.accel_ceiling_mps2
            u = clip(clip(min(speed_cmd, ceiling), u_prev + j_lo * ts, u_prev + j_hi * ts), a_lo, a_hi)
            self.previous_cmd_mps2 = u
            self._plan_inputs = None
            return Command(u, Mode.SPEED, diagnostics=(math.nan, math.nan, math.nan))
        update_start = time.perf_counter()
        preview, connected = self._preview(observation)
        decel = -a_lo
        margin = braking_margin_m(r, v, v + rdot, decel, c)
        closing_decel = min(float(preview[0]), 0.0) - (rdot * rdot if rdot < 0.0 else 0.0) / (
            2.0 * max(r - c.standstill_gap_m, 0.1)
        )
        threshold = min(c.emergency_decel_mps2, EMERGENCY_GRIP_SHARE * decel)
        emergency = (
            preview[0] < -threshold
            or margin < 0.0
            or closing_decel < -threshold
            or self.last_slack_m > EMERGENCY_SLACK_M
        )
        j_lo, j_hi = jerk_limits_mps3(c, a_lo, emergency)
        if emergency:
            preview = emergency_preview(preview, v + rdot, ts)
        qp, solver, law = self._workspace(connected)
        self.qp = qp
        linear_speed = v if qp.needs_braking_rows(v, decel) else qp.linear_speed_mps
        state = np.array([r - c.standstill_gap_m - qp.time_gap_s * v, rdot, v, a])
        rebuilt = qp.update(StepData(state, preview, u_prev, (a_lo, a_hi), (j_lo, j_hi), linear_speed, decel))
        self.n_matrix_builds += rebuilt
        solve_start = time.perf_counter()
        outcome = solver.solve(qp, rebuilt)
        solve_end = time.perf_counter()
        self.n_solves += 1
        self.n_unconstrained += outcome.unconstrained
        mode = Mode.MPC if connected and not radar_held else Mode.SPACING_DEGRADED
        status = SolverStatus.OPTIMAL
        # an injected failure (cacc_mpc.faults.SolverFault): inject_solver_fault, or the flag of earlier releases
        failed = self._solver_fault or observation.solver_fault
        if outcome.inputs is not None and not failed and np.all(np.isfinite(outcome.inputs)):
            self.last_inputs, self.last_slack_m = outcome.inputs, outcome.slack_m
            inputs = np.clip(outcome.inputs, a_lo, a_hi)
            self._plan_inputs, self._plan_age, self._plan_in_emergency = inputs, 0, emergency
            slack = outcome.slack_m
        else:
            status = SolverStatus.FALLBACK
            self.n_fallbacks += 1
            # a failed solve says nothing, an injected fault's discarded solution included: its
            # slack must not flag the next step an emergency
            self.last_inputs, self.last_slack_m = None, math.nan
            inputs = self._fallback_inputs(law, u_prev, state, preview, margin, emergency, (a_lo, a_hi, j_lo, j_hi))
            slack = math.nan
        u = float(inputs[0])
        if speed_cmd < u:
            u_speed = clip(clip(speed_cmd, u_prev + j_lo * ts, u_prev + j_hi * ts), a_lo, a_hi)
            if u_speed < u:
                u, mode = u_speed, Mode.SPEED
        ceiling = hold.accel_ceiling_mps2  # 0 on V2V alone: it locates the predecessor, not its lane
        if u > ceiling:
            u = max(ceiling, u_prev + j_lo * ts)
        self.previous_cmd_mps2 = u
        planned = qp.predicted_accel_mps2(state, preview, inputs)
        plan = Plan(observation.time_s, ts, (a, *planned.tolist()))
        update_time = solve_start - update_start
        return Command(
            u,
            mode,
            status,
            solve_end - solve_start,
            outcome.iterations,
            plan,
            (update_time, slack, float(preview[0]) if connected else math.nan),
        )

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
