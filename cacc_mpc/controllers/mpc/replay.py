"""Recorded MPC steps of real runs, replayed through any solver (solver agreement, benchmarks).

A :class:`StepRecord` holds, for one QP solve of one vehicle, everything the QP of that step
was built from; :func:`cacc_mpc.bench.record_steps` (in the bench layer, since it runs a
scenario) records them. :func:`replay` feeds such records to a freshly built QP and a solver
of choice, in their order, so warm starts see the same sequence as in the run, and returns
the first inputs.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from .condensed import CondensedQP, StepData
from .config import MPCConfig
from .controller import build_qp
from .solvers import QPSolver, make_solver


class StepRecord(NamedTuple):
    """The data of one QP solve of one vehicle."""

    time_s: float
    vehicle: int
    state: np.ndarray
    """x_0 = [e, Δv, v, a]."""
    preview_mps2: np.ndarray
    previous_cmd_mps2: float
    accel_bounds_mps2: tuple[float, float]
    jerk_bounds_mps3: tuple[float, float]
    linear_speed_mps: float
    """w̄_1 of the braking rows in force at this step (all of them: ``linear_points_mps``)."""
    brake_decel_mps2: float
    first_input_mps2: float
    """u_0 the run's solver returned (NaN on a fallback)."""
    slack_m: float
    step_s: float
    time_gap_s: float
    """h of the QP used (the radar-only gap when no fresh message was held)."""
    linear_points_mps: np.ndarray | None = None
    """w̄_1 … w̄_N of the braking rows in force (None: ``linear_speed_mps`` for every row)."""
    pred_brake_decel_mps2: float | None = None
    """b_p of the braking rows (None: ``brake_decel_mps2``)."""
    dead_time_s: float | None = None
    """t_d of the braking rows [s] (None: the QP's ``reaction_time_s``)."""
    slacks: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """(ε_gap [m], ε_brake [m], ε_stand [m/s]) of the run's solution (NaN on a fallback)."""
    model_lag_s: float | None = None
    """τ̂ of the QP used [s] (None: the ``lag_s`` the replay is given)."""
    pred_credit_m: np.ndarray | None = None
    """The connected credit C_k of the braking rows [m] (None: none)."""
    reference_shift_m: float = 0.0
    """The step's reference shift s [m] (:attr:`~.condensed.StepData.reference_shift_m`)."""
    reference_offset: bool | None = None
    """Whether the QP measured e from the planning standstill gap d_q (None: the config's
    ``keep_safe_gap``; the connected QP measures it from d_min)."""
    message_age_s: float = 0.0
    """δ of the braking rows' dead time [s] (with ``message_age_margin``)."""

    def step_data(self, fresh: bool = False) -> StepData:
        """The :class:`~.condensed.StepData` the run's QP had at this step (``fresh``: on copies
        of the state and the preview, newly made as a controller makes them each step)."""
        return StepData(
            self.state.copy() if fresh else self.state,
            self.preview_mps2.copy() if fresh else self.preview_mps2,
            self.previous_cmd_mps2,
            self.accel_bounds_mps2,
            self.jerk_bounds_mps3,
            self.linear_speed_mps,
            self.brake_decel_mps2,
            None if self.linear_points_mps is None else self.linear_points_mps.copy(),
            self.pred_brake_decel_mps2,
            self.dead_time_s,
            self.message_age_s,
            None if self.pred_credit_m is None else self.pred_credit_m.copy(),
            self.reference_shift_m,
        )

    def active(self, tol: float = 1e-6) -> bool:
        """True when an input or jerk bound holds u_0, or a slack is positive."""
        u, (lo, hi), (jlo, jhi) = self.first_input_mps2, self.accel_bounds_mps2, self.jerk_bounds_mps3
        du = u - self.previous_cmd_mps2
        at_input = min(abs(u - lo), abs(u - hi)) < tol
        at_jerk = min(abs(du - jlo * self.step_s), abs(du - jhi * self.step_s)) < tol
        return bool(at_input or at_jerk or self.slack_m > tol or self.slacks[2] > tol)


class ReplayResult(NamedTuple):
    first_input_mps2: np.ndarray
    """u_0 per record (NaN where the solver failed)."""
    update_time_s: np.ndarray
    """Time of ``qp.update`` per record: the step's data in, the braking rows rebuilt where
    the run rebuilt them."""
    solve_time_s: np.ndarray
    """Time of the solver call per record, including the fill of f and the bounds (done when
    a solver first reads them; the unconstrained check does not) and reading the first input."""
    iterations: np.ndarray


def prepare_step(qp: CondensedQP, record: StepRecord | StepData) -> bool:
    """Put ``record``'s step into ``qp`` (braking rows rebuilt if the run had other ones in
    force); True when the constraint matrix changed."""
    return qp.update(record if isinstance(record, StepData) else record.step_data())


def workspaces(
    records: list[StepRecord], config: MPCConfig, make: Callable[[CondensedQP], Any], lag_s: float = 0.5
) -> dict[tuple[int, float], tuple[CondensedQP, Any]]:
    """One (QP, ``make(qp)``) per vehicle and time gap of ``records``, as the run had them (its
    model lag where the records carry it, else ``lag_s``)."""
    spaces: dict[tuple[int, float], tuple[CondensedQP, Any]] = {}
    for rec in records:
        key = (rec.vehicle, rec.time_gap_s)
        if key not in spaces:
            lag = lag_s if rec.model_lag_s is None else rec.model_lag_s  # a config's own model_lag_s wins in build_qp
            qp = build_qp(config_with_time_gap(config, rec.time_gap_s), lag, reference_offset=rec.reference_offset)
            spaces[key] = (qp, make(qp))
    return spaces


def config_with_time_gap(config: MPCConfig, time_gap_s: float) -> MPCConfig:
    """``config`` with the time gap of a recorded step (the radar-only gap where it had one)."""
    out = config.replace(time_gap_s=time_gap_s)
    if not isinstance(out, MPCConfig):
        raise TypeError(f"{type(config).__name__}.replace returned a {type(out).__name__}, not an MPCConfig")
    return out


def replay(
    records: list[StepRecord],
    config: MPCConfig,
    lag_s: float = 0.5,
    make: Callable[[CondensedQP], QPSolver] | None = None,
) -> ReplayResult:
    """Solve every record with ``config``'s solver (or ``make(qp)``), each vehicle on its own
    QP and solver workspace (as in the run), in the records' order."""
    make = make or (lambda qp: make_solver(config.solver, config.backend, config.casadi_solver, qp))
    spaces = workspaces(records, config, make, lag_s)
    n = len(records)
    first, t_upd, t_sol, iters = np.full(n, np.nan), np.zeros(n), np.zeros(n), np.zeros(n, dtype=int)
    for k, rec in enumerate(records):
        qp, solver = spaces[(rec.vehicle, rec.time_gap_s)]
        step = rec.step_data(fresh=True)  # as the controller has it: just computed, in cache
        t0 = time.perf_counter()
        rebuilt = qp.update(step)
        t1 = time.perf_counter()
        outcome = solver.solve(qp, rebuilt)
        if outcome.inputs is not None:
            first[k] = float(outcome.inputs[0])
        t2 = time.perf_counter()
        t_upd[k], t_sol[k], iters[k] = t1 - t0, t2 - t1, outcome.iterations
    return ReplayResult(first, t_upd, t_sol, iters)
