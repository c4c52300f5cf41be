"""The MPC's QP in sparse form (states, inputs and slack as variables) for OSQP.

Variables w = (x_1 … x_N, u_0 … u_{N−1}, ε), x_k = [e, Δv, v, a]. The dynamics are
equality rows x_{k+1} − A x_k − B u_k = E d_k (for k = 0 the known A x_0 moves to the right
side); the cost, the input, jerk, gap and braking rows are those of
:mod:`cacc_mpc.controllers.mpc.model`, written on the states instead of the condensed
inputs. OSQP is set up once (``setups`` counts it); per step only q, l and u are updated,
and when the braking rows' speed coefficient changes, only those entries of A (same sparsity,
so OSQP refactors its KKT matrix without a new symbolic analysis). Tolerances 1e-6 with
solution polishing, so the first input agrees with the exact active-set solution within
1e-4 m/s²; at most 4000 iterations (beyond that the controller falls back).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp

from .model import A_, DV_, E_, N_STATES, V_, QPOutcome

if TYPE_CHECKING:
    from .model import CondensedQP


class OsqpSolver:
    """One OSQP workspace for the sparse form of ``qp`` (same weights, model and rows)."""

    def __init__(self, qp: CondensedQP) -> None:
        self.qp = qp
        self.setups = 0
        n, nx = qp.horizon, N_STATES
        self._n_x = n * nx
        self._u0 = self._n_x  # index of u_0
        self._eps = self._n_x + n
        n_var = self._eps + 1
        w = qp.weights
        q_state = np.zeros(nx)
        q_state[E_], q_state[DV_], q_state[A_] = w.spacing_error, w.relative_speed, w.accel
        qbar = np.tile(q_state, n)
        qbar[(n - 1) * nx + E_] += w.terminal_spacing_error
        qbar[(n - 1) * nx + DV_] += w.terminal_relative_speed
        diff = sp.eye(n) - sp.eye(n, k=-1)
        jerk = (w.jerk / qp.step_s**2) * (diff.T @ diff)
        p = sp.block_diag([sp.diags(qbar), jerk, sp.csc_matrix([[w.slack_quadratic]])], format="csc")
        self._p = sp.triu(p, format="csc")
        # rows: dynamics (n·nx), inputs (n), slack (1), jerk (n), gap (n), braking (n), standstill (n)
        a, b = qp.a, qp.b
        dyn = sp.lil_matrix((n * nx, n_var))
        for k in range(n):
            dyn[k * nx : (k + 1) * nx, k * nx : (k + 1) * nx] = np.eye(nx)
            if k > 0:
                dyn[k * nx : (k + 1) * nx, (k - 1) * nx : k * nx] = -a
            dyn[k * nx : (k + 1) * nx, self._u0 + k] = -b.reshape(-1, 1)
        inputs = sp.hstack([sp.csc_matrix((n, self._n_x)), sp.eye(n), sp.csc_matrix((n, 1))])
        slack = sp.csc_matrix(([1.0], ([0], [self._eps])), shape=(1, n_var))
        jerk_rows = sp.hstack([sp.csc_matrix((n, self._n_x)), diff, sp.csc_matrix((n, 1))])
        gap = sp.lil_matrix((n, n_var))
        brake = sp.lil_matrix((n, n_var))
        standstill = sp.lil_matrix((n, n_var))
        for k in range(n):
            standstill[k, k * nx + V_] = 1.0
            standstill[k, self._eps] = 1.0
            gap[k, k * nx + E_] = 1.0
            gap[k, k * nx + V_] = qp.time_gap_s
            gap[k, self._eps] = 1.0
            brake[k, k * nx + E_] = 1.0
            brake[k, k * nx + V_] = 1.0  # placeholder, set by _brake_values (keeps the pattern)
            brake[k, self._eps] = 1.0
        self._a = sp.vstack([dyn, inputs, slack, jerk_rows, gap, brake, standstill], format="csc")
        self._a.sort_indices()
        first_brake = n * nx + n + 1 + 2 * n
        self._brake_row0 = first_brake
        cols = np.arange(n) * nx + V_
        rows = first_brake + np.arange(n)
        self._brake_idx = np.array(
            [
                self._a.indptr[c] + np.flatnonzero(self._a.indices[self._a.indptr[c] : self._a.indptr[c + 1]] == r)[0]
                for c, r in zip(cols, rows, strict=True)
            ]
        )
        self._m = self._a.shape[0]
        self._coef = np.nan
        self._solver: Any = None

    def _vectors(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, l and u of the current step (``qp.step``)."""
        qp = self.qp
        step = qp.step
        n, nx, ts = qp.horizon, N_STATES, qp.step_s
        state, preview, u_prev = step.state, step.preview_mps2, step.previous_cmd_mps2
        (a_lo, a_hi), (j_lo, j_hi) = step.accel_bounds_mps2, step.jerk_bounds_mps3
        q = np.zeros(self._eps + 1)
        q[self._u0] = -(qp.weights.jerk / ts**2) * u_prev
        q[self._eps] = qp.weights.slack_linear
        lo = np.empty(self._m)
        hi = np.empty(self._m)
        rhs = (qp.e[None, :] * preview[:, None]).reshape(-1)
        rhs[:nx] += qp.a @ state
        lo[: n * nx] = rhs
        hi[: n * nx] = rhs
        m = n * nx
        lo[m : m + n] = a_lo
        hi[m : m + n] = a_hi
        lo[m + n], hi[m + n] = 0.0, np.inf
        j = m + n + 1
        lo[j : j + n] = j_lo * ts
        hi[j : j + n] = j_hi * ts
        lo[j] += u_prev  # u_0 − u_{−1}
        hi[j] += u_prev
        lo[j + n : j + 2 * n] = 0.0
        hi[j + n : j + 2 * n] = np.inf
        lo[j + 2 * n : j + 3 * n] = qp.brake_rhs(step)
        lo[j + 3 * n :] = 0.0
        hi[j + 2 * n :] = np.inf
        return q, lo, hi

    def solve(self, qp: CondensedQP, matrices_changed: bool) -> QPOutcome:
        import osqp

        q, lo, hi = self._vectors()
        coef = qp.brake_coef_v
        if self._solver is None:
            self._a.data[self._brake_idx] = coef
            self._solver = osqp.OSQP()
            self._solver.setup(
                self._p,
                q,
                self._a,
                lo,
                hi,
                verbose=False,
                eps_abs=1e-6,
                eps_rel=1e-6,
                polishing=True,
                warm_starting=True,
                max_iter=4000,
            )
            self.setups += 1
            self._coef = coef
        else:
            if coef != self._coef:
                self._a.data[self._brake_idx] = coef
                self._solver.update(Ax=self._a.data[self._brake_idx], Ax_idx=self._brake_idx)
                self._coef = coef
            self._solver.update(q=q, l=lo, u=hi)
        res = self._solver.solve(raise_error=False)
        if res.info.status_val not in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE):
            return QPOutcome(None, np.nan, int(res.info.iter))
        n = qp.horizon
        return QPOutcome(res.x[self._u0 : self._u0 + n], float(res.x[self._eps]), int(res.info.iter))
