"""The MPC's problem in do-mpc (Fiedler et al., "do-mpc: Towards FAIR nonlinear and robust
model predictive control", Control Engineering Practice 2023), for the solve-time comparison.

The same discrete model (states e, Δv, v, a and the previous command; input a_des; the
previewed predecessor acceleration as a time-varying parameter), the same stage and terminal
cost, the input and jerk bounds as constraints on time-varying parameters (μ̂ and the
emergency flag change them), and the gap, braking-distance and standstill rows as do-mpc soft
constraints. do-mpc gives every soft constraint its own slack with a linear penalty (here
1e3, our linear weight) instead of our one shared slack with linear and quadratic penalty, so
its first input can differ when a soft row is active; the benchmark table reports that
difference. Solved by IPOPT through ``make_step``, as a do-mpc user would.
"""

from __future__ import annotations

import warnings
from typing import TYPE_CHECKING, Any

import numpy as np

from .model import DV_, E_, N_STATES, V_, QPOutcome

if TYPE_CHECKING:
    from .model import CondensedQP


_TVP_NAMES = ("a_p", "a_lo", "a_hi", "j_lo", "j_hi", "brake_coef", "brake_rhs")
"""Time-varying parameters per stage: preview, input and jerk bounds, braking row."""


class DoMpcSolver:
    """A do-mpc controller for the problem of ``qp`` (horizon, model, weights, rows)."""

    def __init__(self, qp: CondensedQP) -> None:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # do-mpc warns about its optional features at import
            import do_mpc

        self.qp = qp
        n, w, ts = qp.horizon, qp.weights, qp.step_s
        model = do_mpc.model.Model("discrete")
        x = model.set_variable("_x", "x", shape=(N_STATES, 1))
        u_prev = model.set_variable("_x", "u_prev")
        u = model.set_variable("_u", "u")
        tvp = {name: model.set_variable("_tvp", name) for name in _TVP_NAMES}
        model.set_rhs("x", qp.a @ x + qp.b.reshape(-1, 1) * u + qp.e.reshape(-1, 1) * tvp["a_p"])
        model.set_rhs("u_prev", u)
        model.setup()
        mpc = do_mpc.controller.MPC(model)
        mpc.settings.n_horizon = n
        mpc.settings.t_step = ts
        mpc.settings.store_full_solution = False
        mpc.settings.nlpsol_opts = {"ipopt.print_level": 0, "print_time": 0, "ipopt.sb": "yes", "ipopt.tol": 1e-10}
        stage = 0.5 * (w.spacing_error * x[E_] ** 2 + w.relative_speed * x[DV_] ** 2 + w.accel * x[3] ** 2)
        terminal = stage + 0.5 * (w.terminal_spacing_error * x[E_] ** 2 + w.terminal_relative_speed * x[DV_] ** 2)
        jerk = 0.5 * w.jerk * ((u - u_prev) / ts) ** 2
        mpc.set_objective(lterm=stage + jerk, mterm=terminal)
        mpc.set_nl_cons("u_low", tvp["a_lo"] - u, ub=0.0)
        mpc.set_nl_cons("u_high", u - tvp["a_hi"], ub=0.0)
        mpc.set_nl_cons("jerk_low", tvp["j_lo"] * ts - (u - u_prev), ub=0.0)
        mpc.set_nl_cons("jerk_high", (u - u_prev) - tvp["j_hi"] * ts, ub=0.0)
        h = qp.time_gap_s
        penalty = w.slack_linear
        mpc.set_nl_cons("gap", -(x[E_] + h * x[V_]), ub=0.0, soft_constraint=True, penalty_term_cons=penalty)
        brake = x[E_] + tvp["brake_coef"] * x[V_] - tvp["brake_rhs"]
        mpc.set_nl_cons("braking", -brake, ub=0.0, soft_constraint=True, penalty_term_cons=penalty)
        mpc.set_nl_cons("standstill", -x[V_], ub=0.0, soft_constraint=True, penalty_term_cons=penalty)
        self._template = mpc.get_tvp_template()
        self._values: dict[str, Any] = {}
        mpc.set_tvp_fun(lambda _t: self._template)
        mpc.setup()
        self._mpc = mpc
        self._started = False

    def _fill_tvp(self, qp: CondensedQP) -> None:
        step = qp.step
        n = qp.horizon
        (lo, hi), (j_lo, j_hi) = step.accel_bounds_mps2, step.jerk_bounds_mps3
        brake_rhs = qp.brake_rhs(step)
        template = self._template
        for k in range(n + 1):
            # stage k of do-mpc constrains x_k; our braking row k constrains x_{k+1}
            rhs = brake_rhs[k - 1] if k >= 1 else -1e9
            values = (step.preview_mps2[min(k, n - 1)], lo, hi, j_lo, j_hi, qp.brake_coef_v, rhs)
            for name, value in zip(_TVP_NAMES, values, strict=True):
                template["_tvp", k, name] = value

    def solve(self, qp: CondensedQP, matrices_changed: bool) -> QPOutcome:
        self._fill_tvp(qp)
        x0 = np.concatenate([qp.step.state, [qp.step.previous_cmd_mps2]]).reshape(-1, 1)
        mpc = self._mpc
        if not self._started:
            mpc.x0 = x0
            mpc.set_initial_guess()
            self._started = True
        try:
            u0 = mpc.make_step(x0)
        except RuntimeError:
            return QPOutcome(None, np.nan, 0)
        stats = mpc.solver_stats
        if not stats.get("success", False):
            return QPOutcome(None, np.nan, int(stats.get("iter_count", 0)))
        return QPOutcome(
            np.atleast_1d(np.asarray(u0, dtype=float).reshape(-1)), np.nan, int(stats.get("iter_count", 0))
        )
