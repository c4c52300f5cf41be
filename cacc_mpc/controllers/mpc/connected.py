"""Connected safety: what a predecessor's V2V declarations let the ego's braking rows credit.

Each broadcast declares the sender's braking limit b_p on this road (the hardest deceleration
it may command) and the lag τ_p through which its deceleration builds up
(:class:`~cacc_mpc.channel.V2VMessage`). The braking rows (:mod:`.condensed`) compare the
predecessor's **fastest possible stop** with the ego's **slowest** one.

**The predecessor's fastest stop.** A first-order lag ȧ = (u − a)/τ_p with commands u ≥ −b_p
gives, by comparison with the solution for u ≡ −b_p,

    a(t) + b_p ≥ (a_0 + b_p) e^{−t/τ_p}                                                     (1)

for every t after a time at which a = a_0. A message sent δ ago with acceleration a_msg
therefore bounds the predecessor's acceleration now, whatever it has done since:
a_now + b_p ≥ c := max(a_msg + b_p, 0) e^{−δ/τ_p} (:func:`credit_rate_mps2`). The credit
shrinks continuously with the message's age, to nothing for an old message. From the
speed v_p the radar measures now, (1) gives v_p(t) ≥ v_p + c τ (1 − e^{−t/τ}) − b_p t
≥ (v_p + c τ − b_p t) − c τ e^{−t/τ}; integrating that bound up to T* = (v_p + c τ)/b_p (the
true speed is ≥ 0 and ≥ the bound) gives the stopping distance

    D_p ≥ (v_p + c τ)²/(2 b_p) − c τ² (1 − e^{−T*/τ}) ≥ (v_p + c τ)²/(2 b_p) − c τ²,

and, since a lag only adds distance, D_p ≥ v_p²/(2 b_p) as well. The **credit** is the
excess over the lag-free stop the rows used before, C = max(c τ v_p/b_p + c² τ²/(2 b_p)
− c τ², 0) (:func:`lag_credit_m`); with c = b_p it is v_p τ − ½ b_p τ², the distance a lag
τ delays a stop by, less ½ b_p τ² of the bound's slack.

**The ego's slowest stop** is :func:`~.model.stopping_distance_m`: its present acceleration
kept for the dead time t_d (one control sample, half the ramp to the emergency limit, and,
with ``message_age_margin``, the message's age), then −b_e through the largest lag of its lag
interval τ_e = ``model_lag_max_s``.

**Why the stopping points suffice, and when they do not.** Let h(t) = v_e(t) − v_p(t), both
cars in their worst case, R(t) = R_0 − ∫h. The rows credit a lag τ_c = min(τ_p, τ_e) (a smaller
lag is a faster stop, so crediting less than declared is safe) and assume b_p ≥ b_e (the
controller takes b_p = max(μ̂ g, |a_e|, the declared limit, the braking it is seen doing)). While both move,
h′ = a_e − a_p. During the dead time a_e is constant and a_p decreases, so h′ increases.
After it, a_e − a_p = (b_p − b_e) + e^{−t/τ_c} φ(t) with
φ(t) = (a_e(t_d) + b_e) e^{t_d/τ_e} e^{t (1/τ_c − 1/τ_e)} − (a_0 + b_p), non-decreasing since
τ_c ≤ τ_e: where φ < 0, e^{−t/τ_c} φ is a product of a decreasing positive and an increasing
negative factor whose magnitude falls, so h′ still increases; where φ ≥ 0, h′ ≥ b_p − b_e ≥ 0.
So h′ changes sign at most once, from − to +: h falls, then rises. Hence

- if h(0) ≤ 0 (the ego no faster than the predecessor now), R rises, then falls once: its
  smallest value is R_0 or the final gap R_0 + D_p − D_e;
- if h(0) > 0 and h stays ≥ 0, R falls until the ego stops: the final gap is the smallest;
- if h(0) > 0 and h turns negative (the ego closing while braking harder than the
  predecessor now), the first meeting of the speeds is a minimum of its own, before either
  car stops.

The gap rows (R_k ≥ d_min at every sample) cover R_0; the braking rows the final gap. The
third case is the one the stopping points miss: :func:`worst_case_min_gap_m` integrates both
worst cases and returns the smallest gap at any instant (the tests compare it with the
rows), and the controller's emergency test keeps its closing term
min(a_p, 0) − Ṙ²/(2 (R − d_min)) (:mod:`.controller`) for exactly that case. This is the
argument of the RSS longitudinal distance (S. Shalev-Shwartz, S. Shammah, A. Shashua, "On a
formal model of safe and scalable self-driving cars", arXiv:1708.06374, 2017), which
assumes the rear car brakes no harder and reacts no faster, extended by the declared lags.

**Trust** (:func:`message_disagrees`): the credit rests on the message; the radar checks it
as the paper's CACC takes the worse of radar and V2V. A message whose speed, carried to now
with its acceleration, disagrees with the radar's v + Ṙ by more than the radar's noise plus
what the predecessor could have changed since sending, or a braking the radar measures
harder than the declared lag allows since the message, or a message reporting a braking
beyond its own declared limit, withdraws the credit at once.
"""

from __future__ import annotations

import math

import numpy as np

from ...channel import V2VMessage

WORST_CASE_STEP_S = 1.0e-3
"""Integration step of :func:`worst_case_min_gap_m` [s] (the exact solutions of both lags
per step, the positions by the trapezoidal rule: ~1 mm of error at 130 km/h)."""


def declared_lag_s(msg: V2VMessage | None) -> float:
    """τ_p the message declares [s]; 0 (no credit) without a message or a declaration."""
    if msg is None:
        return 0.0
    lag = msg.decel_lag_s
    return float(lag) if math.isfinite(lag) and lag > 0.0 else 0.0


def declared_brake_mps2(msg: V2VMessage | None) -> float:
    """|b_p| the message declares [m/s²]; 0 without one (the receiver's μ̂ g then bounds it)."""
    if msg is None:
        return 0.0
    limit = msg.brake_limit_mps2
    return -float(limit) if math.isfinite(limit) and limit < 0.0 else 0.0


def credit_rate_mps2(msg_accel_mps2: float, age_s: float, lag_s: float, pred_brake_mps2: float) -> float:
    """c = max(a_msg + b_p, 0)·e^{−δ/τ} [m/s²]: how far above −b_p the predecessor's
    acceleration must still be now, δ after a message reporting a_msg (bound (1) of the
    module docstring); 0 without a lag."""
    if lag_s <= 0.0:
        return 0.0
    return max(msg_accel_mps2 + pred_brake_mps2, 0.0) * math.exp(-max(age_s, 0.0) / lag_s)


def lag_credit_m(
    pred_speed_mps: np.ndarray | float, rate_mps2: np.ndarray | float, lag_s: float, pred_brake_mps2: float
) -> np.ndarray | float:
    """C = max(c τ v_p/b_p + c² τ²/(2 b_p) − c τ², 0) [m]: the lower bound of the distance the
    predecessor's fastest stop covers beyond v_p²/(2 b_p) (module docstring), for its speed
    v_p ≥ 0 and c of :func:`credit_rate_mps2`."""
    c, tau, b = rate_mps2, lag_s, pred_brake_mps2
    vp = np.maximum(pred_speed_mps, 0.0)
    return np.maximum(c * tau * vp / b + (c * tau) ** 2 / (2.0 * b) - c * tau * tau, 0.0)


def lag_credit_scalar_m(pred_speed_mps: float, rate_mps2: float, lag_s: float, pred_brake_mps2: float) -> float:
    """:func:`lag_credit_m` of one speed and one rate in float arithmetic [m]: the same
    operations in the same order, C = max((c τ) v_p/b_p + (c τ)²/(2 b_p) − (c τ) τ, 0) with
    v_p = max(v_p, 0) (a NaN stays NaN, as in NumPy), without NumPy's per-call cost. (c τ)²
    is Python's ``** 2`` (the C library's pow), as :func:`lag_credit_m` computes it for a
    float rate: pow and c τ·c τ differ in the last bit now and then."""
    c_tau, b = rate_mps2 * lag_s, pred_brake_mps2
    vp = max(pred_speed_mps, 0.0)
    return max(c_tau * vp / b + c_tau**2 / (2.0 * b) - c_tau * lag_s, 0.0)


def lag_credit_rows_m(
    pred_speeds_mps: np.ndarray, rates_mps2: np.ndarray, lag_s: float, pred_brake_mps2: float
) -> np.ndarray:
    """:func:`lag_credit_m` of arrays of speeds v_p,k ≥ 0 (already clipped at 0) and rates
    c_k, in fewer NumPy calls: the same operations in the same order,
    C_k = max(((c τ) v_p/b_p + (c τ)²/(2 b_p)) − (c τ) τ, 0) with c τ computed once, in
    place (``rates_mps2`` is left as it was)."""
    c_tau = rates_mps2 * lag_s
    credit = c_tau * pred_speeds_mps
    credit /= pred_brake_mps2
    square = np.multiply(c_tau, c_tau)
    square /= 2.0 * pred_brake_mps2
    credit += square
    c_tau *= lag_s
    credit -= c_tau
    return np.maximum(credit, 0.0, out=credit)


def message_disagrees(
    msg: V2VMessage,
    time_s: float,
    radar_pred_speed_mps: float,
    radar_pred_accel_mps2: float,
    *,
    pred_brake_mps2: float,
    lag_s: float,
    accel_max_mps2: float,
    speed_tolerance_mps: float,
    accel_tolerance_mps2: float,
) -> str:
    """Why the radar contradicts ``msg`` ("" when it does not): the reason withdraws the credit.

    - **speed**: |v_msg + a_msg δ − (v + Ṙ)| > tolerance + (b_p + a_max)·(δ − τ(1 − e^{−δ/τ}))
      (δ = the message's age: how far the speed may have moved from the extrapolation through
      a lag τ = ``lag_s`` since, at most b_p + a_max of change of the acceleration; δ²/2 for
      τ = 0);
    - **braking**: the radar's bound of the predecessor's acceleration (the controller passes
      its filter's â_p + k σ_a, what the radar is sure the predecessor brakes at least; NaN:
      none) below
      −b_p + (a_msg + b_p) e^{−δ/τ} − ``accel_tolerance_mps2`` (harder than the declared lag
      allows since the message);
    - **limit**: the message reports a braking beyond its own declared limit.
    """
    age = max(time_s - msg.send_time_s, 0.0)
    spread = age - lag_s * (1.0 - math.exp(-age / lag_s)) if lag_s > 0.0 else 0.5 * age * age
    expected = msg.speed_mps + msg.accel_mps2 * age
    if abs(expected - radar_pred_speed_mps) > speed_tolerance_mps + (pred_brake_mps2 + accel_max_mps2) * spread:
        return "speed"
    floor = -pred_brake_mps2 + credit_rate_mps2(msg.accel_mps2, age, lag_s, pred_brake_mps2)
    if math.isfinite(radar_pred_accel_mps2) and radar_pred_accel_mps2 < floor - accel_tolerance_mps2:
        return "braking"
    declared = declared_brake_mps2(msg)
    if declared > 0.0 and msg.accel_mps2 < -declared - 1e-9:
        return "limit"
    return ""


def worst_case_min_gap_m(
    gap_m: float,
    speed_mps: float,
    accel_mps2: float,
    pred_speed_mps: float,
    pred_accel_mps2: float,
    *,
    dead_time_s: float,
    lag_s: float,
    decel_mps2: float,
    pred_lag_s: float,
    pred_decel_mps2: float,
    step_s: float = WORST_CASE_STEP_S,
) -> float:
    """The smallest gap [m] at any instant while both cars do their worst (module docstring):
    the predecessor commands −b_p from now through its lag τ_p (0: a step), the ego keeps
    its acceleration for t_d, then commands −b_e through its lag τ_e. Neither reverses. The
    reference the braking rows are checked against (exact lag solutions per step)."""
    r, ve, ae, vp, ap = gap_m, speed_mps, accel_mps2, max(pred_speed_mps, 0.0), pred_accel_mps2
    dead_steps, k = round(dead_time_s / step_s), 0
    decay_p = math.exp(-step_s / pred_lag_s) if pred_lag_s > 0.0 else 0.0
    decay_e = math.exp(-step_s / lag_s) if lag_s > 0.0 else 0.0
    smallest = r
    while ve > 0.0 or vp > 0.0:
        ap_next = -pred_decel_mps2 + (ap + pred_decel_mps2) * decay_p if vp > 0.0 else 0.0
        ae_next = ae if k < dead_steps else -decel_mps2 + (ae + decel_mps2) * decay_e
        vp_next = max(vp + 0.5 * (ap + ap_next) * step_s, 0.0) if vp > 0.0 else 0.0
        ve_next = max(ve + 0.5 * (ae + ae_next) * step_s, 0.0) if ve > 0.0 else 0.0
        r += 0.5 * ((vp - ve) + (vp_next - ve_next)) * step_s
        smallest = min(smallest, r)
        ap, ae, vp, ve, k = ap_next, ae_next, vp_next, ve_next, k + 1
        if k * step_s > 600.0:  # a car that never stops (b ≤ 0): a guard
            break
    return smallest
