"""The MPC's problem written in CasADi's Opti language: the readable reference formulation.

The same model, cost and constraints as :mod:`cacc_mpc.controllers.mpc.model`, written
from their definitions (states as variables; the gap R = e + d_q + h v, d_q = d_min + the
reference offset; the braking row R − D̃_e(v, a) + v_p²/(2 b_p) ≥ d_min − ε_brake with the
stopping distance of :func:`~.model.stopping_distance_m` and its secant
w² ≤ 2 w̄_k w − w̄_k² + β², w = v + (t_d + τ) a; the terminal cost ξ_Nᵀ P ξ_N on
ξ_N = [e_N, Δv_N, a_N, u_{N−1}]; one slack per row class) rather than from the condensed
matrices, so that agreement between the two checks the condensing algebra. Built once per
controller; per step only the Opti parameters are set. Solved by IPOPT (interior point) by
default or by a CasADi conic plugin; slow (milliseconds per step), meant for checking.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from .condensed import BRAKE_SLACK, GAP_SLACK, N_SLACKS, STAND_SLACK, QPOutcome, outcome_from
from .model import A_, DV_, E_, N_STATES, V_

if TYPE_CHECKING:
    from .condensed import CondensedQP


class CasadiSolver:
    """An Opti problem with parameters for everything that changes from step to step."""

    def __init__(self, qp: CondensedQP, plugin: str) -> None:
        import casadi as ca

        self.qp = qp
        n = qp.horizon
        w = qp.weights
        conic = ca.has_conic(plugin) and not ca.has_nlpsol(plugin)
        opti = ca.Opti("conic") if conic else ca.Opti()
        x = opti.variable(N_STATES, n + 1)
        u = opti.variable(n)
        eps = opti.variable(N_SLACKS)
        p: dict[str, Any] = {
            "x0": opti.parameter(N_STATES),
            "d": opti.parameter(n),
            "u_prev": opti.parameter(),
            "a_lo": opti.parameter(),
            "a_hi": opti.parameter(),
            "j_lo": opti.parameter(),
            "j_hi": opti.parameter(),
            "w_bar": opti.parameter(n),  # the braking rows' linearisation points w̄_1 … w̄_N
            "b_e": opti.parameter(),
            "b_p": opti.parameter(),
            "t_d": opti.parameter(),
            "offset": opti.parameter(),  # d_q − d_min, plus the step's reference shift
            "v_pred": opti.parameter(n),
            "credit": opti.parameter(n),  # the connected credit C_k of the predecessor's lag
        }
        a_d, b_d, e_d = (ca.DM(m) for m in (qp.a, qp.b, qp.e))
        h, d_min, tau, beta = qp.time_gap_s, qp.standstill_gap_m, qp.brake_lag_s, qp.speed_band_mps
        t_d, b_e, b_p = p["t_d"], p["b_e"], p["b_p"]
        opti.subject_to(x[:, 0] == p["x0"])
        eps_gap, eps_brake, eps_stand = eps[GAP_SLACK], eps[BRAKE_SLACK], eps[STAND_SLACK]
        cost = w.slack_linear * (eps_gap + eps_brake) + 0.5 * w.slack_quadratic * (eps_gap**2 + eps_brake**2)
        cost += w.standstill_slack_linear * eps_stand + 0.5 * w.standstill_slack_quadratic * eps_stand**2
        for k in range(n):
            opti.subject_to(x[:, k + 1] == a_d @ x[:, k] + b_d * u[k] + e_d * p["d"][k])
            du = u[k] - (p["u_prev"] if k == 0 else u[k - 1])
            opti.subject_to(opti.bounded(p["j_lo"] * qp.step_s, du, p["j_hi"] * qp.step_s))
            opti.subject_to(opti.bounded(p["a_lo"], u[k], p["a_hi"]))
            e_next, dv_next, v_next, acc_next = x[E_, k + 1], x[DV_, k + 1], x[V_, k + 1], x[A_, k + 1]
            gap = e_next + p["offset"] + d_min + h * v_next
            opti.subject_to(gap >= d_min - eps_gap)
            opti.subject_to(v_next >= -eps_stand)  # the car stops, it never reverses
            # the ego's stopping distance: a held for t_d, then −b_e through the lag τ, w² by its secant
            w_next, w_bar = v_next + (t_d + tau) * acc_next, p["w_bar"][k]
            w_sq_bound = 2.0 * w_bar * w_next - w_bar**2 + beta**2
            stop = t_d * v_next + 0.5 * acc_next * t_d**2 + tau * w_next + w_sq_bound / (2.0 * b_e) + 0.5 * b_e * tau**2
            margin = gap - stop + p["v_pred"][k] ** 2 / (2.0 * b_p) + p["credit"][k]
            opti.subject_to(margin >= d_min - eps_brake)
            cost += 0.5 * w.jerk * (du / qp.step_s) ** 2
            if k < n - 1:  # the last stage is in the terminal cost
                cost += 0.5 * (w.spacing_error * e_next**2 + w.relative_speed * dv_next**2 + w.accel * acc_next**2)
        xi = ca.vertcat(x[E_, n], x[DV_, n], x[A_, n], u[n - 1])
        cost += 0.5 * ca.dot(xi, ca.DM(qp.terminal_weight) @ xi)
        opti.subject_to(eps >= 0)
        opti.minimize(cost)
        if conic:
            opts: dict[str, Any] = {"print_time": False}
            if plugin == "qpoases":
                opts["printLevel"] = "none"
            elif plugin == "osqp":
                opts["osqp"] = {"eps_abs": 1e-9, "eps_rel": 1e-9, "max_iter": 100000, "verbose": False}
            opti.solver(plugin, opts)
        else:
            opti.solver(plugin, {"print_time": False}, {"print_level": 0, "tol": 1e-10, "sb": "yes"})
        self._opti, self._u, self._eps, self._p = opti, u, eps, p

    def solve(self, qp: CondensedQP, matrices_changed: bool) -> QPOutcome:
        opti, p, step = self._opti, self._p, qp.step
        values: dict[str, Any] = {
            "x0": step.state,
            "d": step.preview_mps2,
            "u_prev": step.previous_cmd_mps2,
            "a_lo": step.accel_bounds_mps2[0],
            "a_hi": step.accel_bounds_mps2[1],
            "j_lo": step.jerk_bounds_mps3[0],
            "j_hi": step.jerk_bounds_mps3[1],
            # the braking rows' operating point in force (the step's, defaults filled by qp.update)
            "w_bar": qp.linear_points_mps,
            "b_e": qp.brake_decel_mps2,
            "b_p": qp.pred_brake_decel_mps2,
            "t_d": qp.dead_time_s,
            "offset": qp.reference_offset + step.reference_shift_m,
            "v_pred": step.pred_speed_mps(qp.step_s),
            "credit": np.zeros(qp.horizon) if step.pred_credit_m is None else step.pred_credit_m,
        }
        for name, value in values.items():
            opti.set_value(p[name], value)
        try:
            sol = opti.solve()
        except RuntimeError:
            return QPOutcome(None, np.nan, 0, False, (np.nan, np.nan, np.nan))
        iterations = int(sol.stats().get("iter_count", 0))
        z = np.concatenate([np.atleast_1d(sol.value(self._u)), np.atleast_1d(sol.value(self._eps))])
        return outcome_from(np.asarray(z, dtype=float), qp.horizon, iterations)
