"""The MPC's QP in sparse form (states, inputs and slacks as variables) for OSQP.

Variables w = (x_1 … x_N, u_0 … u_{N−1}, ε_gap, ε_brake, ε_stand), x_k = [e, Δv, v, a]. The
dynamics are equality rows x_{k+1} − A x_k − B u_k = E d_k (for k = 0 the known A x_0 moves
to the right side); the cost and the input, jerk, gap, braking and standstill rows are those
of :mod:`cacc_mpc.controllers.mpc.model`, written on the states instead of the condensed
inputs:

- cost ½ Σ_{k=1}^{N−1} x_kᵀ Q x_k + ½ ξ_Nᵀ P ξ_N + ½ r_j Σ_k ((u_k − u_{k−1})/T_s)²
  + Σ_c (w₁,c ε_c + ½ w₂,c ε_c²), ξ_N = [e_N, Δv_N, a_N, u_{N−1}]: P couples x_N with the
  last input, so it sits in the Hessian on those four columns (upper triangle for OSQP);
- gap e_k + h v_k + ε_gap ≥ −(d_q − d_min); braking e_k + c_v,k v_k + c_a,k a_k + ε_brake
  ≥ rhs_k (:func:`braking_rhs_m`); standstill v_k + ε_stand ≥ 0; ε ≥ 0.

OSQP is set up once (``setups`` counts it); per step q, l and u are updated, and when the
braking rows' coefficients change only those entries of A (the pattern holds e, v and a of
every braking row, so OSQP refactors its KKT matrix without a new symbolic analysis).

**Accuracy.** OSQP is a first-order method: its iterate meets ``eps_abs``/``eps_rel`` on the
(Ruiz-scaled) residuals, not the active set, while the first input must agree with the exact
active-set solution (DAQP) within 1e-4 m/s². Polishing (Stellato et al., "OSQP: an operator
splitting solver for quadratic programs", Math. Prog. Comp. 2020) solves the
equality-constrained QP of the active set the iterate indicates; when it succeeds the result
is that solution to rounding. So each solve runs to 1e-5 and polishes; only where polishing
does not succeed (a wrong or degenerate active-set guess) it goes on from its last iterate to
:data:`TIGHT_TOL`. Every solve starts from the previous solution, primal and dual
(``warm_start``): the controller re-solves the same step after moving the braking rows'
points, and successive steps differ little. Adaptive ρ is iteration-based (OSQP's default
``adaptive_rho=1``, every 50 iterations), so that a replay and its iteration counts are
deterministic, unlike the time-based rule. The slacks enter scaled by :data:`SLACK_SCALE`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp

from .condensed import BRAKE_SLACK, GAP_SLACK, N_SLACKS, STAND_SLACK, QPOutcome, outcome_from
from .model import A_, DV_, E_, N_STATES, V_

if TYPE_CHECKING:
    from .condensed import CondensedQP, StepData

OSQP_SETTINGS: dict[str, Any] = {
    "eps_abs": 1e-5,
    "eps_rel": 1e-5,
    "eps_prim_inf": 1e-9,
    "eps_dual_inf": 1e-9,
    "max_iter": 20000,
    "polishing": True,
    "adaptive_rho": 1,
    "adaptive_rho_interval": 50,
    "warm_starting": True,
    "verbose": False,
}
"""OSQP's settings for the MPC's first pass (module docstring); ``max_iter`` per pass. The QP is
feasible by construction (soft rows with slacks; the hard input and jerk rows made consistent
by the controller's first-move rule), so the infeasibility tolerances are tight: a
certificate at OSQP's default 1e-4 would end a slow solve as "infeasible" that is not."""
TIGHT_TOL = 1e-7
"""eps_abs and eps_rel of the second pass, when polishing did not succeed on the first."""
SLACK_SCALE = 10.0
"""s of the slacks (OSQP's variable is ε/s). OSQP's Ruiz equilibration starts from the columns
as given; with s = 10 the steps on which one slack is shared by many active braking rows at
once (low μ) reach the iteration limit less often than with s = 1, the paper's runs alike
(measured; the numbers are in the docs)."""
POLISH_SUCCESS = 1
"""OSQP's ``info.status_polish`` of a successful polish (0: not performed, −1: unsuccessful)."""


def braking_rhs_m(qp: CondensedQP, step: StepData) -> np.ndarray:
    """rhs_k of braking row k, e_k + c_v,k v_k + c_a,k a_k + ε_brake ≥ rhs_k, for the operating
    point in force [m] (:meth:`~.condensed.CondensedQP.brake_rhs`: ½ b_e τ² + (β² − w̄_k²)/(2 b_e)
    − v_p,k²/(2 b_p) − (d_q − d_min), plus the message age's margin)."""
    return qp.brake_rhs(step)


def _entry_positions(a: sp.csc_matrix, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Positions in ``a.data`` of the entries (rows[i], cols[i]) (they must be in the pattern)."""
    out = np.empty(rows.size, dtype=np.int64)
    for i, (r, c) in enumerate(zip(rows, cols, strict=True)):
        start, end = a.indptr[c], a.indptr[c + 1]
        out[i] = start + np.flatnonzero(a.indices[start:end] == r)[0]
    return out


class OsqpSolver:
    """One OSQP workspace for the sparse form of ``qp`` (same weights, model and rows)."""

    def __init__(self, qp: CondensedQP) -> None:
        self.qp = qp
        self.setups = 0
        n, nx = qp.horizon, N_STATES
        self._n_x = n * nx
        self._u0 = self._n_x  # index of u_0
        self._eps = self._n_x + n  # index of ε_gap; ε_brake, ε_stand follow
        n_var = self._eps + N_SLACKS
        self._n_var = n_var
        w = qp.weights
        scale = np.ones(n_var)
        scale[self._eps :] = SLACK_SCALE
        self._scale = scale
        # cost: stage weights on x_1 … x_{N−1}, P on (e_N, Δv_N, a_N, u_{N−1}), jerk, slacks
        q_state = np.zeros(nx)
        q_state[E_], q_state[DV_], q_state[A_] = w.spacing_error, w.relative_speed, w.accel
        qbar = np.tile(q_state, n)
        qbar[(n - 1) * nx :] = 0.0
        hess = np.diag(np.concatenate([qbar, np.zeros(n + N_SLACKS)]))  # small: built dense, stored sparse
        diff = sp.eye(n) - sp.eye(n, k=-1)
        u = slice(self._u0, self._u0 + n)
        hess[u, u] += (w.jerk / qp.step_s**2) * (diff.T @ diff).toarray()
        ix = [(n - 1) * nx + E_, (n - 1) * nx + DV_, (n - 1) * nx + A_, self._u0 + n - 1]
        hess[np.ix_(ix, ix)] += qp.terminal_weight
        slack_quadratic = (w.slack_quadratic, w.slack_quadratic, w.standstill_slack_quadratic)
        hess[self._eps :, self._eps :] += np.diag(slack_quadratic)
        self._p = sp.triu(sp.csc_matrix(scale[:, None] * hess * scale[None, :]), format="csc")
        self._slack_linear = np.array([w.slack_linear, w.slack_linear, w.standstill_slack_linear])
        # rows: dynamics (n·nx), inputs (n), slacks (3), jerk (n), gap (n), braking (n), standstill (n)
        a, b = qp.a, qp.b
        dyn = sp.lil_matrix((n * nx, n_var))
        for k in range(n):
            dyn[k * nx : (k + 1) * nx, k * nx : (k + 1) * nx] = np.eye(nx)
            if k > 0:
                dyn[k * nx : (k + 1) * nx, (k - 1) * nx : k * nx] = -a
            dyn[k * nx : (k + 1) * nx, self._u0 + k] = -b.reshape(-1, 1)
        inputs = sp.hstack([sp.csc_matrix((n, self._n_x)), sp.eye(n), sp.csc_matrix((n, N_SLACKS))])
        slacks = sp.hstack([sp.csc_matrix((N_SLACKS, self._n_x + n)), sp.eye(N_SLACKS)])
        jerk_rows = sp.hstack([sp.csc_matrix((n, self._n_x)), diff, sp.csc_matrix((n, N_SLACKS))])
        gap = sp.lil_matrix((n, n_var))
        brake = sp.lil_matrix((n, n_var))
        standstill = sp.lil_matrix((n, n_var))
        for k in range(n):
            gap[k, k * nx + E_], gap[k, k * nx + V_], gap[k, self._eps + GAP_SLACK] = 1.0, qp.time_gap_s, 1.0
            # v and a: placeholders (kept in the pattern), their values set from the QP's coefficients
            brake[k, k * nx + E_], brake[k, k * nx + V_], brake[k, k * nx + A_] = 1.0, 1.0, 1.0
            brake[k, self._eps + BRAKE_SLACK] = 1.0
            standstill[k, k * nx + V_], standstill[k, self._eps + STAND_SLACK] = 1.0, 1.0
        self._a = (sp.vstack([dyn, inputs, slacks, jerk_rows, gap, brake, standstill]) @ sp.diags(scale)).tocsc()
        self._a.sort_indices()
        self._m = self._a.shape[0]
        self._rows = {
            "inputs": n * nx,
            "slacks": n * nx + n,
            "jerk": n * nx + n + N_SLACKS,
            "gap": n * nx + 2 * n + N_SLACKS,
            "brake": n * nx + 3 * n + N_SLACKS,
            "standstill": n * nx + 4 * n + N_SLACKS,
        }
        brake_rows = self._rows["brake"] + np.arange(n)
        self._brake_v = _entry_positions(self._a, brake_rows, np.arange(n) * nx + V_)
        self._brake_a = _entry_positions(self._a, brake_rows, np.arange(n) * nx + A_)
        self._coef_v = np.full(n, np.nan)
        self._coef_a = np.full(n, np.nan)
        self._solver: Any = None
        self.last_polished = False
        """The last solution is the polished one (the exact solution of its active set)."""
        self._previous: tuple[np.ndarray, np.ndarray] | None = None
        """(w, y) of the last successful solve, the next one's start."""

    def _vectors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, l and u of the current step (``qp.step``)."""
        qp = self.qp
        step = qp.step
        n, nx, ts = qp.horizon, N_STATES, qp.step_s
        state, preview, u_prev = step.state, step.preview_mps2, step.previous_cmd_mps2
        (a_lo, a_hi), (j_lo, j_hi) = step.accel_bounds_mps2, step.jerk_bounds_mps3
        q = np.zeros(self._n_var)
        q[self._u0] = -(qp.weights.jerk / ts**2) * u_prev
        q[self._eps :] = self._slack_linear
        q *= self._scale
        lo = np.empty(self._m)
        hi = np.full(self._m, np.inf)
        rhs = (qp.e[None, :] * preview[:, None]).reshape(-1)
        rhs[:nx] += qp.a @ state
        lo[: n * nx] = rhs
        hi[: n * nx] = rhs
        r = self._rows
        lo[r["inputs"] : r["slacks"]] = a_lo
        hi[r["inputs"] : r["slacks"]] = a_hi
        lo[r["slacks"] : r["jerk"]] = 0.0
        j = r["jerk"]
        lo[j : j + n] = j_lo * ts
        hi[j : j + n] = j_hi * ts
        lo[j] += u_prev  # u_0 − u_{−1}
        hi[j] += u_prev
        lo[r["gap"] : r["brake"]] = -qp.reference_offset - step.reference_shift_m
        lo[r["brake"] : r["standstill"]] = braking_rhs_m(qp, step)
        lo[r["standstill"] :] = 0.0
        return q, lo, hi

    def _set_brake_coefficients(self) -> bool:
        """Put the QP's braking-row coefficients into A's values; True when they changed."""
        qp = self.qp
        if np.array_equal(qp.brake_coef_v, self._coef_v) and np.array_equal(qp.brake_coef_a, self._coef_a):
            return False
        self._coef_v, self._coef_a = qp.brake_coef_v.copy(), qp.brake_coef_a.copy()
        self._a.data[self._brake_v] = self._coef_v
        self._a.data[self._brake_a] = self._coef_a
        return True

    def solve(self, qp: CondensedQP, matrices_changed: bool) -> QPOutcome:
        import osqp

        q, lo, hi = self._vectors()
        if self._solver is None:
            self._set_brake_coefficients()
            self._solver = osqp.OSQP()
            self._solver.setup(self._p, q, self._a, lo, hi, **OSQP_SETTINGS)
            self.setups += 1
        else:
            if self._set_brake_coefficients():
                idx = np.concatenate([self._brake_v, self._brake_a])
                self._solver.update(Ax=self._a.data[idx], Ax_idx=idx)
            self._solver.update(q=q, l=lo, u=hi)
        if self._previous is not None:
            self._solver.warm_start(x=self._previous[0], y=self._previous[1])
        res = self._solver.solve(raise_error=False)
        iterations = int(res.info.iter)
        if res.info.status_polish != POLISH_SUCCESS:  # not the active-set solution yet: on to the tight tolerances
            self._solver.update_settings(eps_abs=TIGHT_TOL, eps_rel=TIGHT_TOL)
            res = self._solver.solve(raise_error=False)  # from the last iterate (warm_starting)
            iterations += int(res.info.iter)
            self._solver.update_settings(eps_abs=OSQP_SETTINGS["eps_abs"], eps_rel=OSQP_SETTINGS["eps_rel"])
        self.last_polished = res.info.status_polish == POLISH_SUCCESS
        if res.info.status_val not in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE):
            self._previous = None
            return QPOutcome(None, np.nan, iterations, False, (np.nan, np.nan, np.nan))
        self._previous = (res.x.copy(), res.y.copy())
        z = res.x[self._u0 :] * self._scale[self._u0 :]  # (U, ε_gap, ε_brake, ε_stand)
        return outcome_from(z, qp.horizon, iterations)
