"""The MPC's prediction model and its quadratic program, built once per run.

**Model** (constant-time-gap spacing, first-order lower level), state
x = [e, Δv, v, a]ᵀ, input u = a_des, disturbance d = a_p (the predecessor's acceleration):

.. math::
    \\dot e = \\Delta v - h\\,a, \\qquad \\dot{\\Delta v} = a_p - a, \\qquad
    \\dot v = a, \\qquad \\dot a = \\frac{u - a}{\\tau}

e = R − (d_min + h v) is the spacing error, Δv = v_p − v the relative speed (radar Ṙ),
τ the nominal lag from ``ControllerContext.lag_s``. u and d are held over each sample
period T_s (zero-order hold); the discretisation x_{k+1} = A x_k + B u_k + E d_k is exact
(matrix exponential of the augmented system). Over the horizon N the predictions are
affine in the inputs U = (u_0 … u_{N−1}) (condensed form): X = Φ x_0 + Γ U + Ψ D.

**Cost** (½ of) Σ_{k=1}^{N} (q_e e_k² + q_v Δv_k² + q_a a_k²) + p_e e_N² + p_v Δv_N²
+ Σ_{k=0}^{N−1} r_j ((u_k − u_{k−1})/T_s)² + w₁ ε + ½ w₂ ε², u_{−1} the command applied last.

**Constraints**, with one slack ε ≥ 0 [m] shared by the two soft ones:

- input: a_min(μ̂) ≤ u_k ≤ a_max(μ̂) (hard);
- jerk: j_min T_s ≤ u_k − u_{k−1} ≤ j_max T_s (hard; one pair per step, see
  :mod:`.config` for their law);
- gap: R_k = e_k + d_min + h v_k ≥ d_min − ε (soft);
- standstill (soft): v_k ≥ −ε, since the plant stops and never reverses (without it the
  linear model lets a reversing ego "open" the gap and eases the brake before the stop);
- braking distance (soft): if the predecessor brakes at b from step k on and the ego follows
  after a reaction time t_r at b too, the ego stops behind it:
  R_k − t_r v_k − (v_k² − v_{p,k}²)/(2b) ≥ d_min − ε, b = |a_min(μ̂)|. The predecessor's
  speed v_{p,k} = v_p + T_s Σ_{j<k} a_{p,j} is known from the preview; the ego's v_k² is
  replaced by its secant bound v_k² ≤ 2 v̄ v_k − v̄² + β² valid for |v_k − v̄| ≤ β, so the
  linear row is conservative for the horizon steps whose predicted speed stays within ±β of
  the linearisation speed v̄ and optimistic by ((v_k − v̄)² − β²)/(2b) for those beyond (in
  a hard braking the later steps of the horizon are). The matrix is rebuilt (v̄ := current
  speed) when the current speed leaves the band or μ̂ changes; otherwise only vectors change
  from step to step.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np
import scipy.linalg

INF = 1.0e30
"""An absent bound: DAQP and OSQP treat ±1e30 as infinite, so no clipping per step."""
N_STATES = 4
E_, DV_, V_, A_ = range(N_STATES)
"""Indices of e, Δv, v, a in the state."""


def continuous_model(time_gap_s: float, lag_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A_c, B_c, E_c) of the model in the module docstring."""
    a = np.zeros((N_STATES, N_STATES))
    a[E_, DV_], a[E_, A_] = 1.0, -time_gap_s
    a[DV_, A_] = -1.0
    a[V_, A_] = 1.0
    a[A_, A_] = -1.0 / lag_s
    b = np.zeros(N_STATES)
    b[A_] = 1.0 / lag_s
    e = np.zeros(N_STATES)
    e[DV_] = 1.0
    return a, b, e


def discrete_model(time_gap_s: float, lag_s: float, step_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretisation (A, B, E) over ``step_s``."""
    ac, bc, ec = continuous_model(time_gap_s, lag_s)
    aug = np.zeros((N_STATES + 2, N_STATES + 2))
    aug[:N_STATES, :N_STATES] = ac
    aug[:N_STATES, N_STATES] = bc
    aug[:N_STATES, N_STATES + 1] = ec
    m = scipy.linalg.expm(aug * step_s)
    return m[:N_STATES, :N_STATES], m[:N_STATES, N_STATES], m[:N_STATES, N_STATES + 1]


def prediction_matrices(
    a: np.ndarray, b: np.ndarray, e: np.ndarray, horizon: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(Φ, Γ, Ψ) with the stacked states X = (x_1 … x_N) = Φ x_0 + Γ U + Ψ D."""
    n = N_STATES
    phi = np.zeros((horizon * n, n))
    impulses_b = np.zeros((horizon, n))  # A^k B
    impulses_e = np.zeros((horizon, n))  # A^k E
    power = np.eye(n)
    for k in range(horizon):
        impulses_b[k], impulses_e[k] = power @ b, power @ e
        power = a @ power
        phi[k * n : (k + 1) * n] = power  # A^{k+1}
    # block Toeplitz: rows of x_{k+1}, column j holds A^{k−j} B for j ≤ k
    lag = np.arange(horizon)[:, None] - np.arange(horizon)[None, :]
    causal = lag >= 0
    gamma = np.where(causal[:, None, :], impulses_b[np.clip(lag, 0, None)].transpose(0, 2, 1), 0.0)
    psi = np.where(causal[:, None, :], impulses_e[np.clip(lag, 0, None)].transpose(0, 2, 1), 0.0)
    return phi, gamma.reshape(horizon * n, horizon), psi.reshape(horizon * n, horizon)


@dataclass(frozen=True)
class Weights:
    """Cost weights (see :class:`~cacc_mpc.controllers.mpc.config.MPCConfig` for their reasons)."""

    spacing_error: float
    relative_speed: float
    accel: float
    jerk: float
    terminal_spacing_error: float
    terminal_relative_speed: float
    slack_linear: float
    slack_quadratic: float


class CondensedQP:
    """The inputs-and-slack QP of one MPC, z = (u_0 … u_{N−1}, ε):

    minimise ½ zᵀ H z + fᵀ z subject to lower ≤ (z; G z) ≤ upper, where the first N + 1
    entries of the bounds are simple bounds on z and G holds N jerk rows, N gap rows, N
    braking rows and N standstill rows. ``vectors`` fills f and the bounds for one step from the measured state,
    the preview and the limits; ``braking_rows`` rebuilds the part of G that depends on the
    linearisation speed and μ̂.
    """

    def __init__(
        self,
        *,
        time_gap_s: float,
        lag_s: float,
        step_s: float,
        horizon: int,
        weights: Weights,
        standstill_gap_m: float,
        reaction_time_s: float,
        speed_band_mps: float,
    ) -> None:
        n = horizon
        self.horizon = n
        self.step_s = step_s
        self.time_gap_s = time_gap_s
        self.standstill_gap_m = standstill_gap_m
        self.reaction_time_s = reaction_time_s
        self.speed_band_mps = speed_band_mps
        self.weights = weights
        self.a, self.b, self.e = discrete_model(time_gap_s, lag_s, step_s)
        phi, gamma, psi = prediction_matrices(self.a, self.b, self.e, n)
        self.phi, self.gamma, self.psi = phi, gamma, psi
        w = weights
        q = np.zeros(N_STATES)
        q[E_], q[DV_], q[A_] = w.spacing_error, w.relative_speed, w.accel
        qbar = np.tile(q, n)
        qbar[(n - 1) * N_STATES + E_] += w.terminal_spacing_error
        qbar[(n - 1) * N_STATES + DV_] += w.terminal_relative_speed
        diff = np.eye(n) - np.eye(n, k=-1)  # (u_k − u_{k−1}), row 0 without u_{−1}
        jerk_weight = w.jerk / step_s**2
        gq = gamma.T * qbar  # Γᵀ Q̄
        self.n_vars = n + 1
        h = np.zeros((n + 1, n + 1))
        h[:n, :n] = gq @ gamma + jerk_weight * diff.T @ diff
        h[n, n] = w.slack_quadratic
        self.hessian = h
        self._f_x = gq @ phi
        self._f_d = gq @ psi
        self._f_uprev = np.zeros(n)
        self._f_uprev[0] = -jerk_weight
        self._f_uprev0 = -jerk_weight
        # constraint rows
        rows_e = np.arange(n) * N_STATES + E_
        rows_v = np.arange(n) * N_STATES + V_
        self._rows_e, self._rows_v = rows_e, rows_v
        rows_a = np.arange(n) * N_STATES + A_
        self._phi_a, self._gamma_a = phi[rows_a], gamma[rows_a]
        gap_sel = (phi[rows_e] + time_gap_s * phi[rows_v], gamma[rows_e] + time_gap_s * gamma[rows_v])
        self._gap_x, gap_u = gap_sel
        self._gap_d = psi[rows_e] + time_gap_s * psi[rows_v]
        self.constraints = np.zeros((4 * n, n + 1))
        self.constraints[:n, :n] = diff
        self.constraints[n : 2 * n, :n] = gap_u
        self.constraints[n : 2 * n, n] = 1.0
        self.constraints[2 * n :, n] = 1.0
        self.constraints[3 * n :, :n] = gamma[rows_v]
        self.upper = np.full(n + 1 + 4 * n, INF)
        self.lower = np.full(n + 1 + 4 * n, -INF)
        self._bounds: tuple[tuple[float, float], tuple[float, float]] | None = None
        self.lower[n] = 0.0  # ε ≥ 0
        self.linear = np.zeros(n + 1)
        self.linear[n] = w.slack_linear
        self.linear_speed_mps = np.nan
        self.brake_decel_mps2 = np.nan
        self.brake_coef_v = np.nan
        # the data of the current step, for formulations that do not use the condensed rows
        self.step_state = np.zeros(N_STATES)
        self.step_preview = np.zeros(n)
        self.step_previous_cmd = 0.0
        self.brake_rhs_m = np.zeros(n)

    # -- matrices that depend on the operating point -------------------------------------------
    def needs_braking_rows(self, speed_mps: float, brake_decel_mps2: float) -> bool:
        """True when ``speed_mps`` left the band around v̄ or b changed."""
        return not (
            abs(speed_mps - self.linear_speed_mps) <= self.speed_band_mps and brake_decel_mps2 == self.brake_decel_mps2
        )

    def braking_rows(self, speed_mps: float, brake_decel_mps2: float) -> None:
        """Rebuild the braking rows of G for v̄ = ``speed_mps`` and b = ``brake_decel_mps2``.

        Row k (state x_{k+1}): e + (h − t_r − v̄/b)·v + ε ≥ rhs (see :meth:`vectors`).
        """
        n = self.horizon
        coef_v = self.time_gap_s - self.reaction_time_s - speed_mps / brake_decel_mps2
        re, rv = self._rows_e, self._rows_v
        self.brake_coef_v = coef_v
        self.constraints[2 * n : 3 * n, :n] = self.gamma[re] + coef_v * self.gamma[rv]
        self._brake_x = self.phi[re] + coef_v * self.phi[rv]
        self._brake_d = self.psi[re] + coef_v * self.psi[rv]
        # f, gap rows and braking rows from the state and the preview in one product each
        # one product each for f, the gap, braking and standstill rows and the predecessor's
        # speeds v + Δv + T·Σ a_p (rows 4n … 5n)
        pred_x = np.zeros((n, N_STATES))
        pred_x[:, DV_] = pred_x[:, V_] = 1.0
        pred_d = self.step_s * np.tril(np.ones((n, n)))
        self._stack_x = np.vstack([self._f_x, -self._gap_x, -self._brake_x, -self.phi[rv], pred_x])
        self._stack_d = np.vstack([self._f_d, -self._gap_d, -self._brake_d, -self.psi[rv], pred_d])
        beta = self.speed_band_mps
        self._brake_rhs_const = speed_mps * speed_mps - beta * beta
        self._brake_rhs_scale = -1.0 / (2.0 * brake_decel_mps2)
        self.linear_speed_mps = speed_mps
        self.brake_decel_mps2 = brake_decel_mps2

    # -- per-step vectors --------------------------------------------------------------------
    def vectors(
        self,
        state: np.ndarray,
        preview_mps2: np.ndarray,
        previous_cmd_mps2: float,
        accel_bounds_mps2: tuple[float, float],
        jerk_bounds_mps3: tuple[float, float],
    ) -> None:
        """Fill ``linear``, ``lower`` and ``upper`` for one step (in place).

        ``state`` = [e, Δv, v, a] now, ``preview_mps2`` the predecessor's acceleration at the
        N sample instants, ``previous_cmd_mps2`` u_{−1} (already within the input bounds).
        """
        n = self.horizon
        self.step_state = state
        self.step_preview = preview_mps2
        self.step_previous_cmd = previous_cmd_mps2
        stacked = self._stack_x @ state + self._stack_d @ preview_mps2
        linear, lower, upper = self.linear, self.lower, self.upper
        linear[:n] = stacked[:n]
        linear[0] += self._f_uprev0 * previous_cmd_mps2
        m = n + 1
        bounds = (accel_bounds_mps2, jerk_bounds_mps3)
        if bounds != self._bounds:  # input and jerk bounds change only with μ̂ and emergencies
            self._bounds = bounds
            lower[:n], upper[:n] = accel_bounds_mps2
            lower[m + 1 : m + n] = jerk_bounds_mps3[0] * self.step_s
            upper[m + 1 : m + n] = jerk_bounds_mps3[1] * self.step_s
        lower[m] = jerk_bounds_mps3[0] * self.step_s + previous_cmd_mps2
        upper[m] = jerk_bounds_mps3[1] * self.step_s + previous_cmd_mps2
        lower[m + n : m + 2 * n] = stacked[n : 2 * n]
        speed_pred = stacked[4 * n :]  # v_p,k = v + Δv + T Σ a_p, floored at 0
        np.maximum(speed_pred, 0.0, out=speed_pred)
        self.brake_rhs_m = (speed_pred * speed_pred + self._brake_rhs_const) * self._brake_rhs_scale
        lower[m + 2 * n : m + 3 * n] = self.brake_rhs_m + stacked[2 * n : 3 * n]
        lower[m + 3 * n :] = stacked[3 * n : 4 * n]

    def predicted_accel_mps2(self, state: np.ndarray, preview_mps2: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """a_1 … a_N for the inputs U (the acceleration does not depend on the preview)."""
        return self._phi_a @ state + self._gamma_a @ inputs


class QPOutcome(NamedTuple):
    """What solving the QP gives, whichever formulation solved it (:mod:`.solvers`)."""

    inputs: np.ndarray | None
    """u_0 … u_{N−1} [m/s²], None when the solve failed."""
    slack_m: float
    iterations: int


class QPSolver(Protocol):
    """One formulation of the QP, built once per controller and called once per step with the
    :class:`CondensedQP` whose vectors were filled for that step."""

    def solve(self, qp: CondensedQP, matrices_changed: bool) -> QPOutcome: ...
