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

import math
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


FEASIBILITY_TOL = 1e-9
"""A row counts as satisfied by the unconstrained minimiser when its residual is ≥ −this (m,
m/s² or m/s, per row). DAQP accepts primal violations up to its ``primal_tol`` (1e-6), so a
point accepted here is one that DAQP, started without active constraints, accepts too."""


class StepData(NamedTuple):
    """What one MPC step changes: the one object every formulation reads (by these names).

    The matrices of a :class:`CondensedQP` depend on the model, the weights, the horizon and
    the braking rows' operating point (v̄, b, rebuilt rarely); everything else is here.
    """

    state: np.ndarray
    """x_0 = [e, Δv, v, a] now."""
    preview_mps2: np.ndarray
    """The predecessor's acceleration a_p,0 … a_p,N−1 at the N sample instants."""
    previous_cmd_mps2: float
    """u_{−1}, the command applied last (already within the input bounds)."""
    accel_bounds_mps2: tuple[float, float]
    """(a_min(μ̂), a_max(μ̂)): a_min ≤ u_k ≤ a_max."""
    jerk_bounds_mps3: tuple[float, float]
    """(j_min, j_max): j_min T_s ≤ u_k − u_{k−1} ≤ j_max T_s."""
    linear_speed_mps: float
    """v̄, the linearisation speed of the braking rows in force at this step."""
    brake_decel_mps2: float
    """b = |a_min(μ̂)|, the deceleration of the braking rows."""

    def pred_speed_mps(self, step_s: float) -> np.ndarray:
        """v_p,k = max(v + Δv + T_s Σ_{j≤k} a_p,j, 0), the predecessor's speed at x_{k+1}."""
        x = self.state
        return np.maximum(x[DV_] + x[V_] + step_s * np.cumsum(self.preview_mps2), 0.0)


class CondensedQP:
    """The inputs-and-slack QP of one MPC, z = (u_0 … u_{N−1}, ε):

    minimise ½ zᵀ H z + fᵀ z subject to lower ≤ (z; G z) ≤ upper, where the first N + 1
    entries of the bounds are simple bounds on z and G holds N jerk rows, N gap rows, N
    braking rows and N standstill rows. :meth:`update` takes one step's :class:`StepData`
    (``step``); ``braking_rows`` rebuilds the part of G that depends on the linearisation
    speed and μ̂.

    **One affine map per step.** With p = (x_0, a_p,0 … a_p,N−1, u_{−1}, 1), f, the soft
    rows' lower bounds and the scaled predecessor speeds v_p,k/√(2b) are one matrix product
    V p; the braking rows' lower bound adds −max(v_p,k, 0)²/(2b), the one nonlinear term.
    ``linear``, ``lower`` and ``upper`` are filled from it when first read after an update.

    **The unconstrained minimiser.** H is block diagonal in (U, ε) and f_ε = w₁ > 0, so
    without constraints the minimiser is ε = 0, U* = −H_UU⁻¹ f_U = K p (``unconstrained_map``).
    If (U*, 0) satisfies every row it is the QP's solution (a convex QP's minimiser over a
    larger set that lies in the feasible set). :meth:`unconstrained_inputs` checks that with
    one product C p of the residuals of all rows at (U*, 0) (C = G K − V, bounds in the last
    column). The braking residual has the nonlinear term +max(v_p,k, 0)²/(2b); C holds its
    tangent at v₀ = max(v̄, 0) instead, (2 v₀ v_p,k − v₀²)/(2b), a lower bound of it for every
    v_p,k (the difference is (v_p,k − v₀)²/(2b) ≥ 0, or −(2 v₀ v_p,k − v₀²)/(2b) ≥ 0 where
    v_p,k < 0), so a step that passes with the tangent passes exactly; only where the
    tangent alone fails is the exact term computed.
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
        # constraint rows
        rows_e = np.arange(n) * N_STATES + E_
        rows_v = np.arange(n) * N_STATES + V_
        self._rows_e, self._rows_v = rows_e, rows_v
        rows_a = np.arange(n) * N_STATES + A_
        self._phi_a, self._gamma_a = phi[rows_a], gamma[rows_a]
        self.constraints = np.zeros((4 * n, n + 1))
        self.constraints[:n, :n] = diff
        self.constraints[n : 2 * n, :n] = gamma[rows_e] + time_gap_s * gamma[rows_v]
        self.constraints[n : 2 * n, n] = 1.0
        self.constraints[2 * n :, n] = 1.0
        self.constraints[3 * n :, :n] = gamma[rows_v]
        # p = (x_0, a_p, u_{-1}, 1): its blocks
        self.p_state = slice(0, N_STATES)
        self.p_preview = slice(N_STATES, N_STATES + n)
        self.p_previous_cmd = N_STATES + n
        self._p = np.zeros(N_STATES + n + 2)
        self._p[-1] = 1.0
        # V: rows f_U (n), gap, braking and standstill lower bounds (3n), v_p/√(2b) (n)
        vec = np.zeros((5 * n, self._p.size))
        vec[:n, self.p_state], vec[:n, self.p_preview] = gq @ phi, gq @ psi
        vec[0, self.p_previous_cmd] = -jerk_weight
        vec[n : 2 * n, self.p_state] = -(phi[rows_e] + time_gap_s * phi[rows_v])
        vec[n : 2 * n, self.p_preview] = -(psi[rows_e] + time_gap_s * psi[rows_v])
        vec[3 * n : 4 * n, self.p_state], vec[3 * n : 4 * n, self.p_preview] = -phi[rows_v], -psi[rows_v]
        self._vec_map = vec
        self._pred_speed = np.zeros((n, self._p.size))  # v_p,k = v + Δv + T Σ_{j≤k} a_p,j
        self._pred_speed[:, DV_] = self._pred_speed[:, V_] = 1.0
        self._pred_speed[:, self.p_preview] = step_s * np.tril(np.ones((n, n)))
        self.unconstrained_map = -scipy.linalg.cho_solve(scipy.linalg.cho_factor(h[:n, :n]), vec[:n])
        """K with U* = K p: the minimiser without constraints (its first row is the linear law)."""
        k_map = self.unconstrained_map
        jerk_map = diff @ k_map
        jerk_map[0, self.p_previous_cmd] -= 1.0  # u_0 − u_{−1}
        # C: U* (n), then the residuals at (U*, 0) of: u ≥ a_min, u ≤ a_max, jerk ≥ j_min T,
        # jerk ≤ j_max T, gap, standstill, braking with the tangent of its v_p² term (n rows each)
        check = np.zeros((8 * n, self._p.size))
        check[:n], check[n : 2 * n], check[2 * n : 3 * n] = k_map, k_map, -k_map
        check[3 * n : 4 * n], check[4 * n : 5 * n] = jerk_map, -jerk_map
        check[5 * n : 6 * n] = self.constraints[n : 2 * n, :n] @ k_map - vec[n : 2 * n]
        check[6 * n : 7 * n] = self.constraints[3 * n :, :n] @ k_map - vec[3 * n : 4 * n]
        self._check_map = check
        self._brake_check = np.zeros((n, self._p.size))
        # one buffer (lower | linear | v_p/√(2b)) whose varying part (the soft rows' lower
        # bounds, f_U, f_ε, the scaled speeds) is contiguous: the fill is one product into it
        m = n + 1
        buf = np.full(7 * n + 2, -INF)
        self._lower, self._linear = buf[: 5 * n + 1], buf[5 * n + 1 : 6 * n + 2]
        self._fill_out, self._speeds = buf[m + n :], buf[6 * n + 2 :]
        self._brake_lower = self._lower[m + 2 * n : m + 3 * n]
        self._fill_map = np.zeros((5 * n + 1, self._p.size))
        self._fill_map[: 3 * n] = vec[n : 4 * n]
        self._fill_map[3 * n : 4 * n] = vec[:n]
        self._fill_map[4 * n, -1] = w.slack_linear
        self._linear[n] = w.slack_linear
        self._upper = np.full(n + 1 + 4 * n, INF)
        self._lower[n] = 0.0  # ε ≥ 0
        self._accel: tuple[float, float] | None = None
        self._jerk: tuple[float, float] | None = None
        self._jerk_step = (-INF, INF)
        self._stale = False
        self._zeros = np.zeros(n)
        self.linear_speed_mps = np.nan
        self.brake_decel_mps2 = np.nan
        self.brake_coef_v = np.nan
        self.step = StepData(np.zeros(N_STATES), np.zeros(n), 0.0, (-INF, INF), (-INF, INF), np.nan, np.nan)
        """The data of the current step (:meth:`update`)."""

    # -- matrices that depend on the operating point -------------------------------------------
    def needs_braking_rows(self, speed_mps: float, brake_decel_mps2: float) -> bool:
        """True when ``speed_mps`` left the band around v̄ or b changed."""
        return not (
            abs(speed_mps - self.linear_speed_mps) <= self.speed_band_mps and brake_decel_mps2 == self.brake_decel_mps2
        )

    def braking_rows(self, speed_mps: float, brake_decel_mps2: float) -> None:
        """Rebuild the braking rows of G for v̄ = ``speed_mps`` and b = ``brake_decel_mps2``.

        Row k (state x_{k+1}): e + (h − t_r − v̄/b)·v + ε ≥ −(v_p,k² + v̄² − β²)/(2b)
        − (the same row's terms of the state and the preview, moved to the right).
        """
        n = self.horizon
        coef_v = self.time_gap_s - self.reaction_time_s - speed_mps / brake_decel_mps2
        re, rv = self._rows_e, self._rows_v
        self.brake_coef_v = coef_v
        g_brake = self.gamma[re] + coef_v * self.gamma[rv]
        self.constraints[2 * n : 3 * n, :n] = g_brake
        beta = self.speed_band_mps
        vec = self._vec_map
        brake = vec[2 * n : 3 * n]
        brake[:, self.p_state] = -(self.phi[re] + coef_v * self.phi[rv])
        brake[:, self.p_preview] = -(self.psi[re] + coef_v * self.psi[rv])
        brake[:, -1] = -(speed_mps * speed_mps - beta * beta) / (2.0 * brake_decel_mps2)
        vec[4 * n :] = self._pred_speed / math.sqrt(2.0 * brake_decel_mps2)
        self._fill_map[n : 2 * n] = brake
        self._fill_map[4 * n + 1 :] = vec[4 * n :]
        # residual without its max(v_p,k, 0)²/(2b); in C with that term's tangent at v₀ = v̄
        self._brake_check = g_brake @ self.unconstrained_map - brake
        v0 = max(speed_mps, 0.0)
        tangent = self._check_map[7 * n :]
        tangent[:] = self._brake_check + (v0 / brake_decel_mps2) * self._pred_speed
        tangent[:, -1] -= v0 * v0 / (2.0 * brake_decel_mps2)
        self.linear_speed_mps = speed_mps
        self.brake_decel_mps2 = brake_decel_mps2
        self._stale = True

    # -- per-step data -----------------------------------------------------------------------
    def update(self, step: StepData) -> bool:
        """Make ``step`` the current step (the braking rows rebuilt if its v̄ or b is not the
        one in force); True when the constraint matrix changed."""
        state, preview, u_prev, accel, jerk, v_bar, decel = step
        rebuilt = v_bar != self.linear_speed_mps or decel != self.brake_decel_mps2
        if rebuilt:
            self.braking_rows(v_bar, decel)
        if accel != self._accel or jerk != self._jerk:  # they change only with μ̂ and emergencies
            self._set_bounds(accel, jerk)
        p = self._p
        p[:N_STATES] = state
        p[N_STATES:-2] = preview
        p[-2] = u_prev
        self.step = step
        self._stale = True
        return rebuilt

    def _set_bounds(self, accel: tuple[float, float], jerk: tuple[float, float]) -> None:
        n, m, ts = self.horizon, self.horizon + 1, self.step_s
        self._accel, self._jerk = accel, jerk
        self._jerk_step = (jerk[0] * ts, jerk[1] * ts)
        self._lower[:n], self._upper[:n] = accel
        self._lower[m + 1 : m + n] = jerk[0] * ts
        self._upper[m + 1 : m + n] = jerk[1] * ts
        const = self._check_map[:, -1]
        const[n : 2 * n], const[2 * n : 3 * n] = -accel[0], accel[1]
        const[3 * n : 4 * n], const[4 * n : 5 * n] = -jerk[0] * ts, jerk[1] * ts

    def vectors(
        self,
        state: np.ndarray,
        preview_mps2: np.ndarray,
        previous_cmd_mps2: float,
        accel_bounds_mps2: tuple[float, float],
        jerk_bounds_mps3: tuple[float, float],
    ) -> None:
        """:meth:`update` with the braking rows in force (the earlier call of one step)."""
        self.update(
            StepData(
                state,
                preview_mps2,
                previous_cmd_mps2,
                accel_bounds_mps2,
                jerk_bounds_mps3,
                self.linear_speed_mps,
                self.brake_decel_mps2,
            )
        )

    def _fill(self) -> None:
        """f and the bounds of the current step from V p (class docstring)."""
        np.dot(self._fill_map, self._p, out=self._fill_out)
        speeds, brake = self._speeds, self._brake_lower  # v_p,k/√(2b); braking rows' bounds
        np.maximum(speeds, self._zeros, out=speeds)
        np.multiply(speeds, speeds, out=speeds)
        np.subtract(brake, speeds, out=brake)
        u_prev, (jerk_lo, jerk_hi), m = self._p[-2], self._jerk_step, self.horizon + 1
        self._lower[m] = jerk_lo + u_prev  # u_0 − u_{−1} within the jerk bounds
        self._upper[m] = jerk_hi + u_prev
        self._stale = False

    def filled_vectors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(``linear``, ``lower``, ``upper``) of the current step, filled if not yet."""
        if self._stale:
            self._fill()
        return self._linear, self._lower, self._upper

    @property
    def linear(self) -> np.ndarray:
        """f of the current step (N + 1)."""
        if self._stale:
            self._fill()
        return self._linear

    @property
    def lower(self) -> np.ndarray:
        """Lower bounds of (z; G z) of the current step; ±1e30 where absent."""
        if self._stale:
            self._fill()
        return self._lower

    @property
    def upper(self) -> np.ndarray:
        """Upper bounds of (z; G z) of the current step; ±1e30 where absent."""
        if self._stale:
            self._fill()
        return self._upper

    def unconstrained_inputs(self) -> np.ndarray | None:
        """U* of the current step if (U*, ε = 0) satisfies every row within
        :data:`FEASIBILITY_TOL` (then it is the QP's solution), else None."""
        n = self.horizon
        r = self._check_map @ self._p
        tol = -FEASIBILITY_TOL
        if r[n:].min() >= tol:
            return r[:n]
        if r[n : 7 * n].min() < tol:
            return None
        speeds = self._vec_map[4 * n :] @ self._p  # the braking rows with their exact v_p² term
        np.maximum(speeds, 0.0, out=speeds)
        if (self._brake_check @ self._p + speeds * speeds).min() < tol:
            return None
        return r[:n]

    def unconstrained_first_input_gains(self) -> tuple[np.ndarray, float, np.ndarray]:
        """(K_x, K_u, K_d) of u_0* = K_x x_0 + K_u u_{−1} + K_d·preview (the linear law)."""
        first = self.unconstrained_map[0]
        return first[self.p_state].copy(), float(first[self.p_previous_cmd]), first[self.p_preview].copy()

    # -- the current step's data, for formulations that do not use the condensed rows ---------
    def brake_rhs(self, step: StepData) -> np.ndarray:
        """−(v_p,k² + v̄² − β²)/(2b) of braking row k [m] (without the state terms)."""
        speeds = step.pred_speed_mps(self.step_s)
        beta = self.speed_band_mps
        v_bar = step.linear_speed_mps
        return -(speeds * speeds + v_bar * v_bar - beta * beta) / (2.0 * step.brake_decel_mps2)

    @property
    def brake_rhs_m(self) -> np.ndarray:
        """:meth:`brake_rhs` of the current step."""
        return self.brake_rhs(self.step)

    @property
    def step_state(self) -> np.ndarray:
        """``step.state`` (the earlier name)."""
        return self.step.state

    @property
    def step_preview(self) -> np.ndarray:
        """``step.preview_mps2`` (the earlier name)."""
        return self.step.preview_mps2

    @property
    def step_previous_cmd(self) -> float:
        """``step.previous_cmd_mps2`` (the earlier name)."""
        return self.step.previous_cmd_mps2

    def predicted_accel_mps2(self, state: np.ndarray, preview_mps2: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """a_1 … a_N for the inputs U (the acceleration does not depend on the preview)."""
        return self._phi_a @ state + self._gamma_a @ inputs


class QPOutcome(NamedTuple):
    """What solving the QP gives, whichever formulation solved it (:mod:`.solvers`)."""

    inputs: np.ndarray | None
    """u_0 … u_{N−1} [m/s²], None when the solve failed."""
    slack_m: float
    iterations: int
    unconstrained: bool = False
    """True when the unconstrained minimiser satisfied every row and was returned without a
    solver call (``iterations`` 0, slack 0; :meth:`CondensedQP.unconstrained_inputs`)."""


class QPSolver(Protocol):
    """One formulation of the QP, built once per controller and called once per step with the
    :class:`CondensedQP` updated with that step's :class:`StepData` (``qp.step``);
    ``matrices_changed``: the constraint matrix changed since the previous call."""

    def solve(self, qp: CondensedQP, matrices_changed: bool) -> QPOutcome: ...
