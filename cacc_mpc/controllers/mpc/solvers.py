"""QP solvers of the MPC behind one small interface, chosen by name.

Every solver is built once per controller (per vehicle and run) and then called once per
step with the :class:`~cacc_mpc.controllers.mpc.condensed.CondensedQP` updated with that step's
:class:`~cacc_mpc.controllers.mpc.condensed.StepData` (``qp.step``, read by name);
``matrices_changed`` says that the constraint matrix was rebuilt (μ̂ changed or the speed
left the linearisation band). Each returns a :class:`QPOutcome`: the N planned inputs (None
when the solver failed), the slack, the iteration count.

- ``"daqp"``: first the unconstrained check (:class:`UnconstrainedCheck`): the prefactored
  unconstrained minimiser U* = K p is returned when it satisfies every row (it is then the
  QP's solution; ``iterations`` 0, ``QPOutcome.unconstrained``); otherwise the condensed QP
  in a :class:`daqp.Model` workspace (D. Arnström, A. Bemporad, D. Axehill, "A dual
  active-set solver for embedded quadratic programming using recursive LDLᵀ updates", IEEE
  TAC 2022): set up at the first solve, then only f and the bounds are updated, and the
  working set of the previous solve is the start of the next (warm start; a step that skips
  DAQP leaves its working set as it was, a valid start); the constraint matrix is passed
  again only when it changed since DAQP's previous call (a change on a skipped step is kept
  for the next call). :class:`DaqpSolver` alone always calls DAQP.
- ``"osqp"``: the sparse form (:mod:`.sparse`) in one OSQP workspace (Stellato et al.,
  "OSQP: an operator splitting solver for quadratic programs", Math. Prog. Comp. 2020).
- any other name installed in qpsolvers (``qpsolvers.available_solvers``): the condensed QP
  handed to ``qpsolvers.solve_problem`` each step (no workspace reuse; the matrices are
  converted each call, as a user of qpsolvers would write it).
- ``backend="casadi"``: :mod:`.casadi_form`.

The interface every formulation implements (:class:`~.condensed.QPSolver`, returning a
:class:`~.condensed.QPOutcome`; both re-exported here) lives in :mod:`.condensed`, below the
formulations, and this module, which picks one by name (:func:`make_solver`), above them, so
the dependency runs one way.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from ...errors import ConfigError
from .condensed import INF, QPOutcome, QPSolver, outcome_from

if TYPE_CHECKING:
    from .condensed import CondensedQP

DAQP_INF = INF
"""DAQP (and OSQP) treat bounds beyond ±1e30 as absent; the QP stores absent bounds so."""


def installed_qpsolvers() -> list[str]:
    """Names of the qpsolvers backends installed here."""
    import qpsolvers

    return list(qpsolvers.available_solvers)


def check_solver_name(field: str, solver: str, backend: str, casadi_solver: str) -> None:
    """ConfigError unless ``solver`` (or ``casadi_solver`` for the CasADi backend) exists here."""
    if backend == "casadi":
        import casadi

        if not (casadi.has_nlpsol(casadi_solver) or casadi.has_conic(casadi_solver)):
            raise ConfigError(f"casadi_solver {casadi_solver!r} is not a CasADi plugin installed here")
        return
    if not isinstance(solver, str):
        raise ConfigError(f"{field} must be a solver name, got {solver!r}")
    known = ["daqp", "osqp", *installed_qpsolvers()]
    if solver not in known:
        raise ConfigError(
            f"{field}={solver!r} is not installed; installed: {sorted(set(known))} "
            "(more backends: pip install 'cacc-mpc[solvers]')"
        )


class DaqpSolver:
    """The condensed QP in one DAQP workspace, warm started from the last working set."""

    def __init__(self) -> None:
        import daqp

        self._model = daqp.Model()
        self._ready = False

    def solve(self, qp: CondensedQP, matrices_changed: bool) -> QPOutcome:
        linear, lower, upper = qp.filled_vectors()  # absent bounds are stored as ±1e30 already
        if not self._ready:
            sense = np.zeros(upper.size, dtype=np.int32)
            flag, _ = self._model.setup(qp.hessian, linear, qp.constraints, upper, lower, sense)
            if flag < 0:
                return QPOutcome(None, np.nan, 0)
            self._ready = True
        elif matrices_changed:
            self._model.update(f=linear, A=qp.constraints, bupper=upper, blower=lower)
        else:
            self._model.update(f=linear, bupper=upper, blower=lower)
        z, _, flag, info = self._model.solve()
        if flag <= 0:
            return QPOutcome(None, np.nan, int(info["iterations"]))
        return outcome_from(z, qp.horizon, int(info["iterations"]))


class UnconstrainedCheck:
    """The unconstrained minimiser when it satisfies every row, else ``inner``'s solution.

    Exact: the minimiser (U*, ε = 0) without constraints, if feasible, is the QP's unique
    solution (H ≻ 0), checked within :data:`~.condensed.FEASIBILITY_TOL`
    (:meth:`~.condensed.CondensedQP.unconstrained_inputs`). ``skipped`` counts the steps that
    needed no solver call.
    """

    def __init__(self, inner: QPSolver) -> None:
        self.inner = inner
        self.skipped = 0
        self._matrix_pending = False
        """The constraint matrix changed on a skipped step: tell ``inner`` at its next call."""

    def solve(self, qp: CondensedQP, matrices_changed: bool) -> QPOutcome:
        inputs = qp.unconstrained_inputs()
        if inputs is not None:
            self.skipped += 1
            self._matrix_pending = self._matrix_pending or matrices_changed
            return QPOutcome(inputs, 0.0, 0, True, (0.0, 0.0, 0.0))
        changed = matrices_changed or self._matrix_pending
        self._matrix_pending = False
        return self.inner.solve(qp, changed)


SOLVER_OPTIONS: dict[str, dict[str, float]] = {
    "clarabel": {"tol_gap_abs": 1e-10, "tol_gap_rel": 1e-10, "tol_feas": 1e-10, "time_limit": 1.0},
    "proxqp": {"eps_abs": 1e-9, "eps_rel": 0.0},
    "piqp": {"eps_abs": 1e-9, "eps_rel": 1e-10},
    "highs": {"time_limit": 1.0},
}
"""Options passed to the backends: tolerances for the iterative ones so that their first
input agrees with an exact active-set solution within 1e-4 m/s² (their defaults stop
earlier), and a time limit of 1 s where the backend has one (HiGHS was seen to hang on an
emergency-stop QP without it)."""


class QpsolversSolver:
    """The condensed QP through ``qpsolvers.solve_problem`` (one-sided rows G z ≤ h)."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.options: dict[str, Any] = SOLVER_OPTIONS.get(name, {})

    def solve(self, qp: CondensedQP, matrices_changed: bool) -> QPOutcome:
        import qpsolvers

        n = qp.n_vars
        rows_u, rows_l = qp.upper[n:], qp.lower[n:]
        fin_u, fin_l = rows_u < DAQP_INF, rows_l > -DAQP_INF
        g = np.vstack([qp.constraints[fin_u], -qp.constraints[fin_l]])
        h = np.concatenate([rows_u[fin_u], -rows_l[fin_l]])
        hessian = qp.hessian
        if self.name not in qpsolvers.dense_solvers:  # a sparse-only backend: hand it CSC matrices
            import scipy.sparse

            hessian, g = scipy.sparse.csc_matrix(hessian), scipy.sparse.csc_matrix(g)
        ub = np.where(qp.upper[:n] < DAQP_INF, qp.upper[:n], np.inf)
        problem = qpsolvers.Problem(hessian, qp.linear, g, h, lb=qp.lower[:n], ub=ub)
        solution = qpsolvers.solve_problem(problem, solver=self.name, **self.options)
        if not solution.found or solution.x is None:
            return QPOutcome(None, np.nan, 0)
        return outcome_from(solution.x, qp.horizon, 0)


def make_solver(solver: str, backend: str, casadi_solver: str, qp: CondensedQP) -> QPSolver:
    """The solver object for one controller."""
    if backend == "casadi":
        from .casadi_form import CasadiSolver

        return CasadiSolver(qp, casadi_solver)
    if solver == "daqp":
        return UnconstrainedCheck(DaqpSolver())
    if solver == "osqp":
        from .sparse import OsqpSolver

        return OsqpSolver(qp)
    return QpsolversSolver(solver)
