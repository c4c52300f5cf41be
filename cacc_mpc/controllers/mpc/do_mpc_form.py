"""The MPC's problem in do-mpc (Fiedler et al., "do-mpc: Towards FAIR nonlinear and robust
model predictive control", Control Engineering Practice 2023), for the solve-time comparison.

The same discrete model (states e, Δv, v, a and the previous command; input a_des; the
previewed predecessor acceleration as a time-varying parameter), the same cost and rows as
:class:`~.condensed.CondensedQP`: the stage cost on x_1 … x_{N−1} (do-mpc's stage k weighs x_k;
x_0's term is a constant), the terminal cost ξ_Nᵀ P ξ_N on ξ_N = [e_N, Δv_N, a_N, u_{N−1}]
(u_{N−1} is the state ``u_prev`` at N), the input and jerk bounds on time-varying parameters
(μ̂ and the emergency flag change them), and the gap, braking and standstill rows on the
state each stage leads to (do-mpc's stage k constrains x_k, ours x_{k+1}; written on
A x_k + B u_k + E a_p,k, the rows hold for x_1 … x_N, the terminal safe-stop row included).

**Slacks.** do-mpc's own soft constraints carry a linear penalty only, one slack per stage
(or one per constraint over the horizon, counted N times). Our three slacks, each with a
linear and a quadratic weight and one value over the horizon, are written as extra inputs
ε_k held equal over the horizon (ε_k = ε_{k−1} for k ≥ 1, through the state ``eps_prev``)
with the slacks' cost divided by N per stage: the same QP. Solved by IPOPT through
``make_step``, warm started from its previous solution, as a do-mpc user would.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, Any

import numpy as np

from .condensed import BRAKE_SLACK, GAP_SLACK, N_SLACKS, STAND_SLACK, QPOutcome, outcome_from
from .model import A_, DV_, E_, N_STATES, V_

if TYPE_CHECKING:
    from .condensed import CondensedQP


_TVP_NAMES = ("a_p", "a_lo", "a_hi", "j_lo", "j_hi", "coef_v", "coef_a", "brake_rhs", "gap_rhs", "hold")
"""Time-varying parameters per stage: preview, input and jerk bounds, braking row
e + c_v v + c_a a + ε_brake ≥ rhs, the gap row's −(d_q − d_min), 1 where ε_k = ε_{k−1}."""


class DoMpcSolver:
    """A do-mpc controller for the problem of ``qp`` (horizon, model, weights, rows)."""

    def __init__(self, qp: CondensedQP) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # do-mpc warns about its optional features at import
            import casadi as ca
            import do_mpc

        self.qp = qp
        n, w, ts = qp.horizon, qp.weights, qp.step_s
        model = do_mpc.model.Model("discrete")
        model.set_variable("_x", "x", shape=(N_STATES, 1))
        model.set_variable("_x", "u_prev")
        model.set_variable("_x", "eps_prev", shape=(N_SLACKS, 1))
        model.set_variable("_u", "u")
        model.set_variable("_u", "eps", shape=(N_SLACKS, 1))
        for name in _TVP_NAMES:
            model.set_variable("_tvp", name)

        def next_state() -> Any:
            return ca.DM(qp.a) @ model.x["x"] + ca.DM(qp.b) * model.u["u"] + ca.DM(qp.e) * model.tvp["a_p"]

        model.set_rhs("x", next_state())
        model.set_rhs("u_prev", model.u["u"])
        model.set_rhs("eps_prev", model.u["eps"])
        model.setup()
        # expressions on the model's variables as set up (do-mpc's structures, not the symbols above)
        x, u_prev, eps_prev = model.x["x"], model.x["u_prev"], model.x["eps_prev"]
        u, eps = model.u["u"], model.u["eps"]
        tvp = {name: model.tvp[name] for name in _TVP_NAMES}
        x_next = next_state()
        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = n
        mpc.settings.t_step = ts
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-10}
        stage = 0.5 * (w.spacing_error * x[E_] ** 2 + w.relative_speed * x[DV_] ** 2 + w.accel * x[A_] ** 2)
        jerk = 0.5 * w.jerk * ((u - u_prev) / ts) ** 2
        linear = (w.slack_linear, w.slack_linear, w.standstill_slack_linear)
        quadratic = (w.slack_quadratic, w.slack_quadratic, w.standstill_slack_quadratic)
        slack_cost = sum(linear[i] * eps[i] + 0.5 * quadratic[i] * eps[i] ** 2 for i in range(N_SLACKS)) / n
        xi = ca.vertcat(x[E_], x[DV_], x[A_], u_prev)
        terminal = 0.5 * ca.dot(xi, ca.DM(qp.terminal_weight) @ xi)
        mpc.set_objective(lterm=stage + jerk + slack_cost, mterm=terminal)
        mpc.set_rterm(u=0.0)  # the jerk is in the stage cost, from the state u_prev (u_{−1} at stage 0)
        mpc.set_nl_cons("u_low", tvp["a_lo"] - u, ub=0.0)
        mpc.set_nl_cons("u_high", u - tvp["a_hi"], ub=0.0)
        mpc.set_nl_cons("jerk_low", tvp["j_lo"] * ts - (u - u_prev), ub=0.0)
        mpc.set_nl_cons("jerk_high", (u - u_prev) - tvp["j_hi"] * ts, ub=0.0)
        e_n, v_n, a_n = x_next[E_], x_next[V_], x_next[A_]
        gap = e_n + qp.time_gap_s * v_n + eps[GAP_SLACK]
        mpc.set_nl_cons("gap", tvp["gap_rhs"] - gap, ub=0.0)
        brake = e_n + tvp["coef_v"] * v_n + tvp["coef_a"] * a_n + eps[BRAKE_SLACK]
        mpc.set_nl_cons("braking", tvp["brake_rhs"] - brake, ub=0.0)
        mpc.set_nl_cons("standstill", -(v_n + eps[STAND_SLACK]), ub=0.0)
        mpc.set_nl_cons("eps_hold_low", tvp["hold"] * (eps - eps_prev), ub=0.0)
        mpc.set_nl_cons("eps_hold_high", tvp["hold"] * (eps_prev - eps), ub=0.0)
        mpc.bounds["lower", "_u", "eps"] = np.zeros((N_SLACKS, 1))
        self._template = mpc.get_tvp_template()
        mpc.set_tvp_fun(lambda _t: self._template)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)  # casadi on do-mpc's own validity check
            mpc.setup()
        self._mpc = mpc
        self._started = False

    def _fill_tvp(self, qp: CondensedQP) -> None:
        step = qp.step
        n = qp.horizon
        (lo, hi), (j_lo, j_hi) = step.accel_bounds_mps2, step.jerk_bounds_mps3
        brake_rhs = qp.brake_rhs(step)
        template = self._template
        for k in range(n + 1):  # stage N is the terminal one: its values enter no row
            i = min(k, n - 1)
            values: tuple[Any, ...] = (
                step.preview_mps2[i],
                lo,
                hi,
                j_lo,
                j_hi,
                qp.brake_coef_v[i],
                qp.brake_coef_a[i],
                brake_rhs[i],
                -qp.reference_offset - step.reference_shift_m,
                1.0 if k >= 1 else 0.0,
            )
            for name, value in zip(_TVP_NAMES, values, strict=True):
                template["_tvp", k, name] = value

    def solve(self, qp: CondensedQP, matrices_changed: bool) -> QPOutcome:
        self._fill_tvp(qp)
        step = qp.step
        x0 = np.concatenate([step.state, [step.previous_cmd_mps2], np.zeros(N_SLACKS)]).reshape(-1, 1)
        mpc = self._mpc
        if not self._started:
            mpc.x0 = x0
            mpc.set_initial_guess()
            self._started = True
        failed = QPOutcome(None, np.nan, 0, False, (np.nan, np.nan, np.nan))
        try:
            mpc.make_step(x0)
        except RuntimeError:
            return failed
        stats = mpc.solver_stats
        iterations = int(stats.get("iter_count", 0))
        if not stats.get("success", False):
            return failed._replace(iterations=iterations)
        plan = np.array([np.asarray(mpc.opt_x_num_unscaled["_u", k, 0]).reshape(-1) for k in range(qp.horizon)])
        z = np.concatenate([plan[:, 0], plan[0, 1:]])  # u_0 … u_{N−1}, then the slacks (equal at every stage)
        return outcome_from(z, qp.horizon, iterations)
