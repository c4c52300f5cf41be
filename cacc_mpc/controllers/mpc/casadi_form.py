"""The MPC's problem written in CasADi's Opti language: the readable reference formulation.

The same model, cost and constraints as :mod:`cacc_mpc.controllers.mpc.model`, written
from their definitions (states as variables, the gap R = e + d_min + h v, the braking row
R − t_r v − (2 v̄ v − v̄² + β²)/(2b) + v_p²/(2b) ≥ d_min − ε) rather than from the condensed
matrices, so that agreement between the two checks the condensing algebra. Built once per
controller; per step only the Opti parameters are set. Solved by IPOPT (interior point) by
default or by a CasADi conic plugin; slow (milliseconds per step), meant for checking.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from .model import A_, DV_, E_, N_STATES, V_, QPOutcome

if TYPE_CHECKING:
    from .model import CondensedQP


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
        eps = opti.variable()
        p: dict[str, Any] = {
            "x0": opti.parameter(N_STATES),
            "d": opti.parameter(n),
            "u_prev": opti.parameter(),
            "a_lo": opti.parameter(),
            "a_hi": opti.parameter(),
            "j_lo": opti.parameter(),
            "j_hi": opti.parameter(),
            "vbar": opti.parameter(),
            "b": opti.parameter(),
            "v_pred": opti.parameter(n),
        }
        a_d, b_d, e_d = (ca.DM(m) for m in (qp.a, qp.b, qp.e))
        h, d_min, t_r, beta = qp.time_gap_s, qp.standstill_gap_m, qp.reaction_time_s, qp.speed_band_mps
        opti.subject_to(x[:, 0] == p["x0"])
        cost = w.slack_linear * eps + 0.5 * w.slack_quadratic * eps**2
        for k in range(n):
            opti.subject_to(x[:, k + 1] == a_d @ x[:, k] + b_d * u[k] + e_d * p["d"][k])
            du = u[k] - (p["u_prev"] if k == 0 else u[k - 1])
            opti.subject_to(opti.bounded(p["j_lo"] * qp.step_s, du, p["j_hi"] * qp.step_s))
            opti.subject_to(opti.bounded(p["a_lo"], u[k], p["a_hi"]))
            e_next, dv_next, v_next, acc_next = x[E_, k + 1], x[DV_, k + 1], x[V_, k + 1], x[A_, k + 1]
            gap = e_next + d_min + h * v_next
            opti.subject_to(gap >= d_min - eps)
            opti.subject_to(v_next >= -eps)  # the car stops, it never reverses
            v_sq_bound = 2.0 * p["vbar"] * v_next - p["vbar"] ** 2 + beta**2
            opti.subject_to(gap - t_r * v_next - (v_sq_bound - p["v_pred"][k] ** 2) / (2.0 * p["b"]) >= d_min - eps)
            terminal = k == n - 1
            cost += 0.5 * (
                (w.spacing_error + (w.terminal_spacing_error if terminal else 0.0)) * e_next**2
                + (w.relative_speed + (w.terminal_relative_speed if terminal else 0.0)) * dv_next**2
                + w.accel * acc_next**2
                + w.jerk * (du / qp.step_s) ** 2
            )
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
        opti.set_value(p["x0"], step.state)
        opti.set_value(p["d"], step.preview_mps2)
        opti.set_value(p["u_prev"], step.previous_cmd_mps2)
        opti.set_value(p["a_lo"], step.accel_bounds_mps2[0])
        opti.set_value(p["a_hi"], step.accel_bounds_mps2[1])
        opti.set_value(p["j_lo"], step.jerk_bounds_mps3[0])
        opti.set_value(p["j_hi"], step.jerk_bounds_mps3[1])
        opti.set_value(p["vbar"], step.linear_speed_mps)
        opti.set_value(p["b"], step.brake_decel_mps2)
        opti.set_value(p["v_pred"], step.pred_speed_mps(qp.step_s))
        try:
            sol = opti.solve()
        except RuntimeError:
            return QPOutcome(None, np.nan, 0)
        stats = sol.stats()
        return QPOutcome(
            np.atleast_1d(np.asarray(sol.value(self._u), dtype=float)),
            float(sol.value(self._eps)),
            int(stats.get("iter_count", 0)),
        )
