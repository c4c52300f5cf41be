"""The MPC's condensed quadratic program on the prediction model (:mod:`.model`): its
matrices, built once per run, and their per-step update and check (:class:`CondensedQP`).

**Cost** (½ of) Σ_{k=1}^{N−1} (q_e e_k² + q_v Δv_k² + q_a a_k²) + ξ_Nᵀ P ξ_N
+ Σ_{k=0}^{N−1} r_j ((u_k − u_{k−1})/T_s)² + Σ_c (w₁,c ε_c + ½ w₂,c ε_c²), u_{−1} the command
applied last, ξ_N = [e_N, Δv_N, a_N, u_{N−1}]. The terminal weight P (``terminal_cost="dare"``)
solves the discrete algebraic Riccati equation of the same stage cost on ξ with the jerk
Δu_k = u_k − u_{k−1} as input (v is left out: it enters neither the cost nor the dynamics
of e, Δv and a, and its unit eigenvalue is not detectable), so ξ_Nᵀ P ξ_N is the cost of
driving on beyond the horizon with the unconstrained optimal law behind a predecessor at
constant speed: the finite horizon then costs what the infinite one does wherever no row is
active (J. B. Rawlings, D. Q. Mayne, M. M. Diehl, *Model Predictive Control: Theory,
Computation, and Design*, 2nd ed., 2017, sec. 2.5). ``"diagonal"``: P = diag(q_e + p_e,
q_v + p_v, q_a, 0), the first iteration's extra weights.

**Constraints**, each soft class with a slack of its own (z = (U, ε_gap, ε_brake, ε_stand)):

- input: a_min(μ̂) ≤ u_k ≤ a_max(μ̂) (hard);
- jerk: j_min T_s ≤ u_k − u_{k−1} ≤ j_max T_s (hard; one pair per step, see
  :mod:`.config` for their law);
- gap: R_k = e_k + d_min + h v_k ≥ d_min − ε_gap [m];
- standstill: v_k ≥ −ε_stand [m/s], since the plant stops and never reverses (without it
  the linear model lets a reversing ego "open" the gap and eases the brake before the stop);
- braking distance, k = 1 … N (the last one the terminal safe-stop condition):
  :func:`~.model.stopping_distance_m` of the ego from x_k, braking at b_e after a dead time t_d,
  through its lag τ, stays d_min behind where the predecessor stops braking at b_p from its
  previewed speed v_p,k: R_k − D_e(v_k, a_k) + v_p,k²/(2 b_p) ≥ d_min − ε_brake [m].
  D_e holds w_k² (w = v + (t_d + τ) a); it is replaced by the secant
  w_k² ≤ 2 w̄_k w_k − w̄_k² + β² of row k's own linearisation point w̄_k, an upper bound
  for |w_k − w̄_k| ≤ β. The points follow the previous plan (its w_k, shifted by one sample)
  and are moved whenever that plan leaves a band, and the controller re-solves once with the
  plan's own points when its solution leaves them (:mod:`.controller`), so that the row never
  states a larger margin than the exact condition. The rows' matrix changes only then, and
  when μ̂ or the dead time changes.

**Why a feasible plan keeps the car safe** (the invariance argument). Row k says: from the
planned x_k the ego can still stop at least d_min behind the predecessor, whatever the
predecessor does from then on as long as it brakes no harder than b_p and the ego reacts
within t_d. The rows of k = 1 … N hold for the applied first input too, so after each step
the car is in that safe set; the last row puts the end of the plan there as well (the
terminal safe-stop condition), so the plan shifted by one sample and closed by braking at b_e
is again a plan every braking row accepts, and the controller's emergency fallback
(:mod:`.controller`) is exactly that braking. Nothing here holds if the predecessor brakes
harder than μ̂ g (a grip estimate below the road's), or the plant's lag or dead time exceed
the model's.

With the **connected credit** (:attr:`StepData.pred_credit_m`, :mod:`.connected`) the
predecessor's stop is its fastest one through its declared lag, and the ego's slowest stop
takes the upper end τ_e of its lag interval (``brake_lag_s``): the same argument holds for a
predecessor that keeps its declarations and a plant whose lag lies in [τ̂, τ_e].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple, Protocol, TypeGuard, cast

import numpy as np

from .model import A_, DV_, E_, N_STATES, V_, discrete_model, prediction_matrices, stopping_distance_m

INF = 1.0e30
"""An absent bound: DAQP and OSQP treat ±1e30 as infinite, so no clipping per step."""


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
    """w₁ of the gap and braking slacks [1/m]."""
    slack_quadratic: float
    """w₂ of the gap and braking slacks [1/m²]."""
    standstill_slack_linear: float = 1.0e3
    """w₁ of the standstill slack [s/m]."""
    standstill_slack_quadratic: float = 1.0e4
    """w₂ of the standstill slack [s²/m²]."""
    terminal_cost: str = "dare"
    """``"dare"`` (P of the Riccati equation) or ``"diagonal"`` (module docstring)."""


N_SLACKS = 3
GAP_SLACK, BRAKE_SLACK, STAND_SLACK = range(N_SLACKS)
"""Indices of ε_gap [m], ε_brake [m] and ε_stand [m/s] after the N inputs in z."""
_REDUCED = [E_, DV_, A_]
"""e, Δv and a: the states of the terminal cost (with u_{N−1})."""


def terminal_weight(a: np.ndarray, b: np.ndarray, weights: Weights, step_s: float) -> np.ndarray:
    """P on ξ = [e, Δv, a, u_{−1}] [SI²]: the Riccati solution (module docstring), or the
    diagonal extra weights.

    ξ⁺ = [[A_r, B_r], [0, 1]] ξ + [B_r; 1] Δu, stage cost ξᵀ Q ξ + r_j Δu²/T_s² with
    Q = diag(q_e, q_v, q_a, 0); P = Q + Āᵀ P Ā − Āᵀ P B̄ (R + B̄ᵀ P B̄)⁻¹ B̄ᵀ P Ā.
    """
    w = weights
    q = np.diag([w.spacing_error, w.relative_speed, w.accel, 0.0])
    if w.terminal_cost == "diagonal":
        return q + np.diag([w.terminal_spacing_error, w.terminal_relative_speed, 0.0, 0.0])
    r = _REDUCED
    a_aug = np.zeros((4, 4))
    a_aug[:3, :3], a_aug[:3, 3], a_aug[3, 3] = a[np.ix_(r, r)], b[r], 1.0
    b_aug = np.append(b[r], 1.0)[:, None]
    import scipy.linalg

    return scipy.linalg.solve_discrete_are(a_aug, b_aug, q, np.array([[w.jerk / step_s**2]]))


FEASIBILITY_TOL = 1e-9
"""A row counts as satisfied by the unconstrained minimiser when its residual is ≥ −this (m,
m/s² or m/s, per row). DAQP accepts primal violations up to its ``primal_tol`` (1e-6), so a
point accepted here is one that DAQP, started without active constraints, accepts too."""


class StepData(NamedTuple):
    """What one MPC step changes: the one object every formulation reads (by these names).

    The matrices of a :class:`CondensedQP` depend on the model, the weights, the horizon and
    the braking rows' operating point (w̄_k, b_e, b_p, t_d; rebuilt when it moves); everything
    else is here.
    """

    state: np.ndarray
    """x_0 = [e, Δv, v, a] now."""
    preview_mps2: np.ndarray
    """The predecessor's acceleration a_p,0 … a_p,N−1 at the N sample instants."""
    previous_cmd_mps2: float
    """u_{−1}, the command the jerk rows start from: the command applied last, moved only as
    far as needed for a first move within both the jerk and the input bounds."""
    accel_bounds_mps2: tuple[float, float]
    """(a_min, a_max): a_min ≤ u_k ≤ a_max."""
    jerk_bounds_mps3: tuple[float, float]
    """(j_min, j_max): j_min T_s ≤ u_k − u_{k−1} ≤ j_max T_s."""
    linear_speed_mps: float
    """w̄_1, the first braking row's linearisation point (all of them: ``linear_points_mps``)."""
    brake_decel_mps2: float
    """b_e, the ego's braking in the braking rows (its emergency limit on this road)."""
    linear_points_mps: np.ndarray | None = None
    """w̄_1 … w̄_N of the braking rows [m/s]; None: ``linear_speed_mps`` for every row."""
    pred_brake_decel_mps2: float | None = None
    """b_p, the predecessor's braking assumed in the braking rows; None: b_e."""
    dead_time_s: float | None = None
    """t_d of the braking rows' matrix [s]; None: the QP's ``reaction_time_s``."""
    message_age_s: float = 0.0
    """δ [s], the age of the V2V message the preview comes from: the braking rows' dead time
    is t_d + δ, its extra stopping distance bounded per row on the right-hand side
    (:meth:`CondensedQP.age_margin_m`), so the matrix does not change with it."""
    pred_credit_m: np.ndarray | None = None
    """C_k ≥ 0 [m], k = 1 … N: the distance the predecessor's fastest stop from row k covers
    beyond v_p,k²/(2 b_p) because its deceleration builds up through a declared lag (the
    connected credit, :func:`lag_credit_m`); added to braking row k's margin on its
    right-hand side (the matrix does not change with it). None: no credit (radar only)."""
    reference_shift_m: float = 0.0
    """s [m]: the state's e is measured from a reference s farther back than the QP's own
    (d_q + h v + s; the controller ramps a switch between two QPs' references), so the gap
    is e + s + d_q + h v: the gap and braking rows' bounds move by −s."""

    def pred_speed_mps(self, step_s: float) -> np.ndarray:
        """v_p,k = max(v + Δv + T_s Σ_{j≤k} a_p,j, 0), the predecessor's speed at x_{k+1}."""
        x = self.state
        return np.maximum(x[DV_] + x[V_] + step_s * np.cumsum(self.preview_mps2), 0.0)

    def points(self, horizon: int) -> np.ndarray:
        """w̄_1 … w̄_N (``linear_points_mps``, or ``linear_speed_mps`` repeated)."""
        if self.linear_points_mps is None:
            return np.full(horizon, self.linear_speed_mps)
        return self.linear_points_mps


class CondensedQP:
    """The inputs-and-slacks QP of one MPC, z = (u_0 … u_{N−1}, ε_gap, ε_brake, ε_stand):

    minimise ½ zᵀ H z + fᵀ z subject to lower ≤ (z; G z) ≤ upper, where the first N + 3
    entries of the bounds are simple bounds on z and G holds N jerk rows, N gap rows, N
    braking rows and N standstill rows. :meth:`update` takes one step's :class:`StepData`
    (``step``); :meth:`braking_rows` rebuilds the part of G that depends on the braking rows'
    operating point.

    **One affine map per step.** With p = (x_0, a_p,0 … a_p,N−1, u_{−1}, 1), f, the soft
    rows' lower bounds and the scaled predecessor speeds v_p,k/√(2 b_p) are one matrix product
    V p; the braking rows' lower bound adds −max(v_p,k, 0)²/(2 b_p), the one nonlinear term.
    ``linear``, ``lower`` and ``upper`` are filled from it when first read after an update.

    **The unconstrained minimiser.** H is block diagonal in (U, ε) and f_ε = w₁ > 0, so
    without constraints the minimiser is ε = 0, U* = −H_UU⁻¹ f_U = K p (``unconstrained_map``).
    If (U*, 0) satisfies every row it is the QP's solution (a convex QP's minimiser over a
    larger set that lies in the feasible set). :meth:`unconstrained_inputs` checks that with
    one product C p of the residuals of all rows at (U*, 0) (C = G K − V, bounds in the last
    column). The braking residual has the nonlinear term +max(v_p,k, 0)²/(2 b_p); C holds its
    tangent at v₀,k = max(w̄_k, 0), (2 v₀ v_p,k − v₀²)/(2 b_p), a lower bound of it for every
    v_p,k, so a step that passes with the tangent passes exactly; only where the tangent
    alone fails is the exact term computed.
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
        reference_margin_m: float | None = None,
        brake_lag_s: float | None = None,
    ) -> None:
        n = horizon
        self.brake_lag_s = lag_s if brake_lag_s is None else brake_lag_s
        """τ_e of the braking rows [s]: the ego's slowest stop takes the upper end of its lag
        interval (``MPCConfig.model_lag_max_s``); the prediction model keeps ``lag_s``."""
        self.reference_margin_m = reference_margin_m
        """None: e is measured from d_min + h v; a number: from the planning standstill gap
        d_q = d_min + ½ b_e τ² + β²/(2 b_e) + this (:meth:`reference_offset_m`)."""
        self.reference_offset = 0.0
        """d_q − d_min of the operating point in force [m]."""
        self.horizon = n
        self.step_s = step_s
        self.time_gap_s = time_gap_s
        self.lag_s = lag_s
        self.standstill_gap_m = standstill_gap_m
        self.reaction_time_s = reaction_time_s
        """t_d when a step names none (the fixed part of the dead time) [s]."""
        self.speed_band_mps = speed_band_mps
        self.weights = weights
        self.a, self.b, self.e = discrete_model(time_gap_s, lag_s, step_s)
        phi, gamma, psi = prediction_matrices(self.a, self.b, self.e, n)
        self.phi, self.gamma, self.psi = phi, gamma, psi
        w = weights
        q = np.zeros(N_STATES)
        q[E_], q[DV_], q[A_] = w.spacing_error, w.relative_speed, w.accel
        qbar = np.tile(q, n)
        qbar[(n - 1) * N_STATES :] = 0.0  # the last stage: in the terminal weight
        self.terminal_weight = terminal_weight(self.a, self.b, w, step_s)
        """P on ξ_N = [e_N, Δv_N, a_N, u_{N−1}] (module docstring)."""
        # ξ_N = Φ_s x_0 + Γ_s U + Ψ_s D
        last = [(n - 1) * N_STATES + i for i in _REDUCED]
        phi_s, gamma_s, psi_s = np.zeros((4, N_STATES)), np.zeros((4, n)), np.zeros((4, n))
        phi_s[:3], gamma_s[:3], psi_s[:3] = phi[last], gamma[last], psi[last]
        gamma_s[3, n - 1] = 1.0
        diff = np.eye(n) - np.eye(n, k=-1)  # (u_k − u_{k−1}), row 0 without u_{−1}
        jerk_weight = w.jerk / step_s**2
        gq = gamma.T * qbar  # Γᵀ Q̄
        gp = gamma_s.T @ self.terminal_weight
        self.n_vars = n + N_SLACKS
        h = np.zeros((self.n_vars, self.n_vars))
        h[:n, :n] = gq @ gamma + gp @ gamma_s + jerk_weight * diff.T @ diff
        h[n + GAP_SLACK, n + GAP_SLACK] = h[n + BRAKE_SLACK, n + BRAKE_SLACK] = w.slack_quadratic
        h[n + STAND_SLACK, n + STAND_SLACK] = w.standstill_slack_quadratic
        self.hessian = h
        # constraint rows
        rows_e = np.arange(n) * N_STATES + E_
        rows_v = np.arange(n) * N_STATES + V_
        rows_a = np.arange(n) * N_STATES + A_
        self._rows_e, self._rows_v = rows_e, rows_v
        self._phi_a, self._gamma_a = phi[rows_a], gamma[rows_a]
        self._phi_v, self._gamma_v = phi[rows_v], gamma[rows_v]
        self._phi_va = np.vstack([self._phi_v, self._phi_a])
        """[Φ_v; Φ_a]: v and a of the free response in one product (BLAS gives each row of a
        4-column product the bits of its own block's product, measured for N = 7 … 100)."""
        self._free_state: list[float] = []
        self._free_va = np.zeros(2 * n)
        """[Φ_v; Φ_a] x_0 for x_0 = ``_free_state`` [m/s, m/s²]: the plan points and the
        predicted accelerations of one step share it."""
        self.constraints = np.zeros((4 * n, self.n_vars))
        self.constraints[:n, :n] = diff
        self.constraints[n : 2 * n, :n] = gamma[rows_e] + time_gap_s * gamma[rows_v]
        self.constraints[n : 2 * n, n + GAP_SLACK] = 1.0
        self.constraints[2 * n : 3 * n, n + BRAKE_SLACK] = 1.0
        self.constraints[3 * n :, :n] = gamma[rows_v]
        self.constraints[3 * n :, n + STAND_SLACK] = 1.0
        # p = (x_0, a_p, u_{-1}, 1): its blocks
        self.p_state = slice(0, N_STATES)
        self.p_preview = slice(N_STATES, N_STATES + n)
        self.p_previous_cmd = N_STATES + n
        self._p = np.zeros(N_STATES + n + 2)
        self._p[-1] = 1.0
        size = self._p.size

        def in_p(state_rows: np.ndarray, preview_rows: np.ndarray) -> np.ndarray:
            out = np.zeros((state_rows.shape[0], size))
            out[:, self.p_state], out[:, self.p_preview] = state_rows, preview_rows
            return out

        # V: rows f_U (n), gap, braking and standstill lower bounds (3n), v_p/√(2b_p) (n)
        vec = np.zeros((5 * n, size))
        vec[:n] = in_p(gq @ phi + gp @ phi_s, gq @ psi + gp @ psi_s)
        vec[0, self.p_previous_cmd] = -jerk_weight
        vec[n : 2 * n] = -in_p(phi[rows_e] + time_gap_s * phi[rows_v], psi[rows_e] + time_gap_s * psi[rows_v])
        vec[3 * n : 4 * n] = -in_p(phi[rows_v], psi[rows_v])
        self._vec_map = vec
        self._pred_speed = np.zeros((n, size))  # v_p,k = v + Δv + T Σ_{j≤k} a_p,j
        self._pred_speed[:, DV_] = self._pred_speed[:, V_] = 1.0
        self._pred_speed[:, self.p_preview] = step_s * np.tril(np.ones((n, n)))
        import scipy.linalg

        self.unconstrained_map = -scipy.linalg.cho_solve(scipy.linalg.cho_factor(h[:n, :n]), vec[:n])
        """K with U* = K p: the minimiser without constraints (its first row is the linear law)."""
        k_map = self.unconstrained_map
        # the braking rows' parts, combined per row by braking_rows: G_b = Γ_e + c_v Γ_v + c_a Γ_a
        self._brake_parts = tuple(
            (gamma[rows], gamma[rows] @ k_map, -in_p(phi[rows], psi[rows])) for rows in (rows_e, rows_v, rows_a)
        )
        # C: U* = K p (n rows), then the residuals at (U*, 0) of the gap, the standstill and the
        # braking rows with the tangent of its v_p² term (n rows each; 4n rows in all, so that
        # BLAS computes every row, K's included, as it did in the earlier 8n-row C). The input
        # and jerk rows need no rows of C: they are U* itself and its differences.
        check = np.zeros((4 * n, size))
        check[:n] = k_map
        check[n : 2 * n] = self.constraints[n : 2 * n, :n] @ k_map - vec[n : 2 * n]
        check[2 * n : 3 * n] = self.constraints[3 * n :, :n] @ k_map - vec[3 * n : 4 * n]
        self._check_map = check
        self._brake_check = np.zeros((n, size))
        # one buffer (lower | linear | v_p/√(2b_p)) whose varying part (the soft rows' lower
        # bounds, f_U, f_ε, the scaled speeds) is contiguous: the fill is one product into it
        m = self.n_vars
        buf = np.full(m + 4 * n + m + n, -INF)
        self._lower, self._linear = buf[: m + 4 * n], buf[m + 4 * n : 2 * m + 4 * n]
        self._fill_out, self._speeds = buf[m + n :], buf[2 * m + 4 * n :]
        self._brake_lower = self._lower[m + 2 * n : m + 3 * n]
        self._fill_map = np.zeros((3 * n + m + n, size))
        self._fill_map[: 3 * n] = vec[n : 4 * n]
        self._fill_map[3 * n : 4 * n] = vec[:n]
        slack_linear = (w.slack_linear, w.slack_linear, w.standstill_slack_linear)
        self._fill_map[4 * n : 4 * n + N_SLACKS, -1] = slack_linear
        self._linear[n:] = slack_linear
        self._upper = np.full(m + 4 * n, INF)
        self._lower[n:m] = 0.0  # ε ≥ 0
        self._accel: tuple[float, float] | None = None
        self._jerk: tuple[float, float] | None = None
        self._jerk_step = (-INF, INF)
        self._stale = False
        self._age_margin: np.ndarray | None = None
        """:meth:`age_margin_m` minus the connected credit of the current step (what the
        braking rows' lower bounds move by) [m], None without either."""
        self._gap_shift = 0.0
        """s of the current step (:attr:`StepData.reference_shift_m`) [m]."""
        self._zeros = np.zeros(n)
        self.linear_points_mps = np.full(n, np.nan)
        """w̄_1 … w̄_N of the braking rows in force."""
        self.brake_decel_mps2 = np.nan
        self.pred_brake_decel_mps2 = np.nan
        self.dead_time_s = np.nan
        self.brake_coef_v = np.full(n, np.nan)
        """c_v,k of braking row k: e_k + c_v,k v_k + c_a,k a_k + ε_brake ≥ rhs_k."""
        self.brake_coef_a = np.full(n, np.nan)
        self.brake_const_m = np.full(n, np.nan)
        """The state-independent part of rhs_k but the predecessor's −v_p,k²/(2 b_p) [m]."""
        self.step = StepData(np.zeros(N_STATES), np.zeros(n), 0.0, (-INF, INF), (-INF, INF), np.nan, np.nan)
        """The data of the current step (:meth:`update`)."""

    def reference_offset_m(self, brake_decel_mps2: float) -> float:
        """d_q − d_min [m] for b_e: the spacing error's reference lies this far behind
        d_min + h v (0 without a ``reference_margin_m``), so that the braking rows are slack at
        the reference in steady following (the secant's β²/(2 b_e) and the lag's ½ b_e τ²)."""
        if self.reference_margin_m is None:
            return 0.0
        b, beta = brake_decel_mps2, self.speed_band_mps
        return 0.5 * b * self.brake_lag_s * self.brake_lag_s + beta * beta / (2.0 * b) + self.reference_margin_m

    @property
    def linear_speed_mps(self) -> float:
        """w̄_1, the first braking row's linearisation point (the earlier single v̄)."""
        return float(self.linear_points_mps[0])

    # -- matrices that depend on the operating point -------------------------------------------
    def needs_braking_rows(self, speed_mps: float, brake_decel_mps2: float) -> bool:
        """True when ``speed_mps`` left the band around w̄_1 or b_e changed."""
        return not (
            abs(speed_mps - self.linear_speed_mps) <= self.speed_band_mps and brake_decel_mps2 == self.brake_decel_mps2
        )

    def braking_rows(
        self,
        speed_mps: float | np.ndarray,
        brake_decel_mps2: float,
        pred_brake_decel_mps2: float | None = None,
        dead_time_s: float | None = None,
    ) -> None:
        """Rebuild the braking rows of G for the linearisation points w̄_k = ``speed_mps`` (one
        per row, or one for all), b_e, b_p (None: b_e) and t_d (None: ``reaction_time_s``).

        Row k (state x_{k+1}), from R − D_e + v_p²/(2 b_p) ≥ d_min with the secant of w²
        (:func:`stopping_distance_m`), s_k = τ + w̄_k/b_e:
        e + (h − t_d − s_k) v − (½ t_d² + (t_d + τ) s_k) a + ε ≥ −v_p,k²/(2 b_p)
        + ½ b_e τ² + (β² − w̄_k²)/(2 b_e) − (the same row's state and preview terms).
        """
        n = self.horizon
        b_e = brake_decel_mps2
        b_p = b_e if pred_brake_decel_mps2 is None else pred_brake_decel_mps2
        t_d = self.reaction_time_s if dead_time_s is None else dead_time_s
        points = np.broadcast_to(np.asarray(speed_mps, dtype=float), (n,)).copy()
        tau, beta = self.brake_lag_s, self.speed_band_mps
        s = tau + points / b_e
        coef_v = self.time_gap_s - t_d - s
        coef_a = -(0.5 * t_d * t_d + (t_d + tau) * s)
        const = 0.5 * b_e * tau * tau + (beta * beta - points * points) / (2.0 * b_e)
        (g_e, gk_e, v_e), (g_v, gk_v, v_v), (g_a, gk_a, v_a) = self._brake_parts
        cv, ca = coef_v[:, None], coef_a[:, None]
        g_brake = g_e + cv * g_v + ca * g_a
        self.constraints[2 * n : 3 * n, :n] = g_brake
        offset = self.reference_offset_m(b_e)  # R − d_min = e + offset + h v
        self.reference_offset = offset
        self._vec_map[n : 2 * n, -1] = -offset
        self._fill_map[:n, -1] = -offset
        self._check_map[n : 2 * n, -1] = offset
        brake = self._vec_map[2 * n : 3 * n]
        np.add(v_e, cv * v_v + ca * v_a, out=brake)
        brake[:, -1] = const - offset
        self._vec_map[4 * n :] = self._pred_speed / math.sqrt(2.0 * b_p)
        self._fill_map[n : 2 * n] = brake
        self._fill_map[-n:] = self._vec_map[4 * n :]
        # residual without its max(v_p,k, 0)²/(2b_p); in C with that term's tangent at v₀,k
        self._brake_check = gk_e + cv * gk_v + ca * gk_a - brake
        v0 = np.maximum(points, 0.0)[:, None]
        tangent = self._check_map[3 * n :]
        np.add(self._brake_check, (v0 / b_p) * self._pred_speed, out=tangent)
        tangent[:, -1] -= (v0 * v0)[:, 0] / (2.0 * b_p)
        self.linear_points_mps = points
        self.brake_decel_mps2, self.pred_brake_decel_mps2, self.dead_time_s = b_e, b_p, t_d
        self.brake_coef_v, self.brake_coef_a, self.brake_const_m = coef_v, coef_a, const
        self._stale = True

    # -- per-step data -----------------------------------------------------------------------
    def update(self, step: StepData) -> bool:
        """Make ``step`` the current step (the braking rows rebuilt if its operating point is
        not the one in force); True when the constraint matrix changed."""
        state, preview, u_prev, accel, jerk, _, decel, points, pred_decel, dead_time, age, credit, ref_shift = step
        points = step.points(self.horizon)
        pred_decel = decel if pred_decel is None else pred_decel
        dead_time = self.reaction_time_s if dead_time is None else dead_time
        rebuilt = (
            decel != self.brake_decel_mps2
            or pred_decel != self.pred_brake_decel_mps2
            or dead_time != self.dead_time_s
            or (points is not self.linear_points_mps and not np.array_equal(points, self.linear_points_mps))
        )
        if rebuilt:
            self.braking_rows(points, decel, pred_decel, dead_time)
        if accel != self._accel or jerk != self._jerk:  # they change only with μ̂ and emergencies
            self._set_bounds(accel, jerk)
        p = self._p
        p[:N_STATES] = state
        p[N_STATES:-2] = preview
        p[-2] = u_prev
        shift = self.age_margin_m(age, accel[1]) if age > 0.0 else None
        if credit is not None:
            shift = -credit if shift is None else shift - credit
        if ref_shift != 0.0:
            shift = np.full(self.horizon, -ref_shift) if shift is None else shift - ref_shift
        self._age_margin = shift
        self._gap_shift = ref_shift
        self.step = step
        self._stale = True
        return rebuilt

    def age_margin_m(self, age_s: float, accel_max_mps2: float) -> np.ndarray:
        """The extra stopping distance of a dead time longer by δ = ``age_s``, bounded per
        braking row for |w_k − w̄_k| ≤ β and a_k ≤ a_max [m].

        ∂D/∂t_d = w (1 + a/b) (:func:`stopping_distance_m`), and w grows with t_d by a, so
        D(t_d + δ) − D(t_d) ≤ δ (w̄_k + β + δ a_max)(1 + a_max/b_e) (a_max ≥ 0): exact to
        first order in steady following up to the factor (1 + a_max/b_e), about 1.2.
        """
        a_max = max(accel_max_mps2, 0.0)
        w_top = np.maximum(self.linear_points_mps + self.speed_band_mps, 0.0) + age_s * a_max
        return age_s * w_top * (1.0 + a_max / self.brake_decel_mps2)

    def _set_bounds(self, accel: tuple[float, float], jerk: tuple[float, float]) -> None:
        n, m, ts = self.horizon, self.n_vars, self.step_s
        self._accel, self._jerk = accel, jerk
        self._jerk_step = (jerk[0] * ts, jerk[1] * ts)
        self._lower[:n], self._upper[:n] = accel
        self._lower[m + 1 : m + n] = jerk[0] * ts
        self._upper[m + 1 : m + n] = jerk[1] * ts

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
                self.linear_points_mps,
                self.pred_brake_decel_mps2,
                self.dead_time_s,
                self.step.message_age_s,
                self.step.pred_credit_m,
                self.step.reference_shift_m,
            )
        )

    def _fill(self) -> None:
        """f and the bounds of the current step from V p (class docstring)."""
        np.dot(self._fill_map, self._p, out=self._fill_out)
        speeds, brake = self._speeds, self._brake_lower  # v_p,k/√(2b_p); braking rows' bounds
        np.maximum(speeds, self._zeros, out=speeds)
        np.multiply(speeds, speeds, out=speeds)
        np.subtract(brake, speeds, out=brake)
        u_prev, (jerk_lo, jerk_hi), m = self._p[-2], self._jerk_step, self.n_vars
        if self._age_margin is not None:
            np.add(brake, self._age_margin, out=brake)
        if self._gap_shift != 0.0:
            gap_lower = self._lower[m + self.horizon : m + 2 * self.horizon]
            np.subtract(gap_lower, self._gap_shift, out=gap_lower)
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
        """f of the current step (N + 3)."""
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
        :data:`FEASIBILITY_TOL` (then it is the QP's solution), else None.

        One product C p gives U* = K p and the residuals of the gap, standstill and braking
        rows (the braking rows with the tangent of their v_p² term); the input rows are
        a_min ≤ min U*, max U* ≤ a_max, the jerk rows j_min T_s ≤ u*_k − u*_{k−1} ≤ j_max T_s
        with u*_{−1} = u_{−1}. Only where the tangent alone fails is the exact term
        max(v_p,k, 0)²/(2 b_p) computed, v_p,k = v + Δv + T_s Σ_{j≤k} a_p,j a cumulative sum."""
        n, p = self.horizon, self._p
        extended = np.empty(4 * n + 1)  # (u_{−1}, C p): the jerk rows difference it
        extended[0] = p[-2]
        r = extended[1:]
        np.dot(self._check_map, p, out=r)
        inputs, brake = r[:n], r[3 * n :]
        age = self._age_margin
        if age is not None:
            brake -= age
        if self._gap_shift != 0.0:
            gap = r[n : 2 * n]
            gap += self._gap_shift
        jerk = np.subtract(inputs, extended[:n])  # u*_k − u*_{k−1}
        tol = -FEASIBILITY_TOL
        # the limits in force: set by the update before every check
        (accel_lo, accel_hi), (jerk_lo, jerk_hi) = cast("tuple[float, float]", self._accel), self._jerk_step
        lowest, highest = np.minimum.reduce, np.maximum.reduce  # ndarray.min and .max without their wrapper
        if not (
            lowest(inputs) - accel_lo >= tol
            and accel_hi - highest(inputs) >= tol
            and lowest(jerk) - jerk_lo >= tol
            and jerk_hi - highest(jerk) >= tol
        ):
            return None
        if lowest(r[n:]) >= tol:  # the gap, standstill and braking rows (tangent) at once
            return inputs
        if lowest(r[n : 3 * n]) < tol:
            return None
        state = p[self.p_state]  # the braking rows with their exact v_p² term
        speeds = state[DV_] + state[V_] + self.step_s * np.cumsum(p[self.p_preview])
        np.maximum(speeds, 0.0, out=speeds)
        exact = self._brake_check @ p + speeds * speeds / (2.0 * self.pred_brake_decel_mps2)
        if (exact if age is None else exact - age).min() < tol:
            return None
        return inputs

    def unconstrained_first_input_gains(self) -> tuple[np.ndarray, float, np.ndarray]:
        """(K_x, K_u, K_d) of u_0* = K_x x_0 + K_u u_{−1} + K_d·preview (the linear law)."""
        first = self.unconstrained_map[0]
        return first[self.p_state].copy(), float(first[self.p_previous_cmd]), first[self.p_preview].copy()

    # -- the current step's data, for formulations that do not use the condensed rows ---------
    def brake_rhs(self, step: StepData) -> np.ndarray:
        """rhs_k of braking row k without the state terms [m]: −v_p,k²/(2 b_p) + ½ b_e τ²
        + (β² − w̄_k²)/(2 b_e) − (d_q − d_min) (the reference offset, :meth:`reference_offset_m`)
        + the message age's margin, for the operating point in force."""
        speeds = step.pred_speed_mps(self.step_s)
        rhs = self.brake_const_m - self.reference_offset - speeds * speeds / (2.0 * self.pred_brake_decel_mps2)
        if step.message_age_s > 0.0:
            rhs = rhs + self.age_margin_m(step.message_age_s, step.accel_bounds_mps2[1])
        if step.pred_credit_m is not None:
            rhs = rhs - step.pred_credit_m
        return rhs - step.reference_shift_m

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

    def _free_response(self, state: np.ndarray) -> np.ndarray:
        """[Φ_v x_0; Φ_a x_0], the speeds and accelerations without inputs, computed once for
        the x_0 of the last call (compared by value: four floats)."""
        key = state.tolist()
        if key != self._free_state:
            np.dot(self._phi_va, state, out=self._free_va)
            self._free_state = key
        return self._free_va

    def predicted_accel_mps2(self, state: np.ndarray, preview_mps2: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """a_1 … a_N = Φ_a x_0 + Γ_a U for the inputs U (the acceleration does not depend on
        the preview)."""
        accel = self._gamma_a @ inputs
        accel += self._free_response(state)[self.horizon :]
        return accel

    def braking_margins_m(self, state: np.ndarray, preview_mps2: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """The exact braking condition R_k − D_e(v_k, a_k) + v_p,k²/(2 b_p) − d_min of the
        plan U at x_1 … x_N [m] (no secant, dead time t_d + δ), for the operating point and
        the message age of the current step."""
        x = self.phi @ state + self.gamma @ inputs + self.psi @ preview_mps2
        x = x.reshape(self.horizon, N_STATES)
        v, a = x[:, V_], x[:, A_]
        vp = np.maximum(state[DV_] + state[V_] + self.step_s * np.cumsum(preview_mps2), 0.0)
        gap_minus_dmin = x[:, E_] + self.reference_offset + self.step.reference_shift_m + self.time_gap_s * v
        dead_time = self.dead_time_s + self.step.message_age_s
        stop = stopping_distance_m(v, a, dead_time, self.brake_lag_s, self.brake_decel_mps2)
        credit = 0.0 if self.step.pred_credit_m is None else self.step.pred_credit_m
        return gap_minus_dmin - stop + vp * vp / (2.0 * self.pred_brake_decel_mps2) + credit

    def plan_points_mps(self, state: np.ndarray, inputs: np.ndarray) -> np.ndarray:
        """w_1 … w_N = v_k + (t_d + τ) a_k = (Φ_v x_0 + Γ_v U) + (t_d + τ)(Φ_a x_0 + Γ_a U) of
        the plan U (the braking rows' variable) [m/s]."""
        free, n = self._free_response(state), self.horizon
        points = self._gamma_v @ inputs
        points += free[:n]
        accel = self._gamma_a @ inputs
        accel += free[n:]
        accel *= self.dead_time_s + self.brake_lag_s
        points += accel
        return points


class QPOutcome(NamedTuple):
    """What solving the QP gives, whichever formulation solved it (:mod:`.solvers`)."""

    inputs: np.ndarray | None
    """u_0 … u_{N−1} [m/s²], None when the solve failed."""
    slack_m: float
    """The larger of ε_gap and ε_brake [m]."""
    iterations: int
    unconstrained: bool = False
    """True when the unconstrained minimiser satisfied every row and was returned without a
    solver call (``iterations`` 0, slacks 0; :meth:`CondensedQP.unconstrained_inputs`)."""
    slacks: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """(ε_gap [m], ε_brake [m], ε_stand [m/s]); NaN when the solve failed."""


def outcome_from(z: np.ndarray, horizon: int, iterations: int) -> QPOutcome:
    """The :class:`QPOutcome` of a solution z = (U, ε_gap, ε_brake, ε_stand)."""
    gap, brake, stand = (float(z[horizon + i]) for i in range(N_SLACKS))
    return QPOutcome(z[:horizon], max(gap, brake), iterations, False, (gap, brake, stand))


FAILED_SLACKS = (math.nan, math.nan, math.nan)


def max_abs_difference(a: np.ndarray, b: np.ndarray) -> float:
    """max_k |a_k − b_k| (NaN if either holds a NaN), in three NumPy calls on one temporary."""
    difference = np.subtract(a, b)
    return float(np.maximum.reduce(np.abs(difference, out=difference)))


def all_finite(values: np.ndarray | None) -> TypeGuard[np.ndarray]:
    """``values`` is not None and holds no inf or NaN: its sum is finite (an inf or a NaN
    makes it inf or NaN), else (an overflowing sum) every entry is checked."""
    if values is None:
        return False
    return math.isfinite(np.add.reduce(values)) or bool(np.isfinite(values).all())


class QPSolver(Protocol):
    """One formulation of the QP, built once per controller and called once per step with the
    :class:`CondensedQP` updated with that step's :class:`StepData` (``qp.step``);
    ``matrices_changed``: the constraint matrix changed since the previous call."""

    def solve(self, qp: CondensedQP, matrices_changed: bool) -> QPOutcome: ...
