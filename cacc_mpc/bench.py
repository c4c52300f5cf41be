"""Solve-time table of the MPC against what a user would write instead (``cacc-mpc bench``).

Every row solves the same recorded QPs of real runs (:func:`record_steps`, replayed as
:mod:`cacc_mpc.controllers.mpc.replay` does):
the wet and dry paper braking from 140 s on and the T = 20 s oscillation from 130 s on (three
cars, two MPC followers), so that input, jerk and soft rows are active in part of the steps.
Per step each row is timed from the step's data to the first input (the data copied just
before, untimed, as a controller computes them fresh each step; the bare rows' vectors too):

- ``mpc daqp`` / ``mpc osqp`` / ``mpc <backend>``: this toolbox's path with the solver
  called at every step — the step's data in (matrix rebuild when needed), the vector update
  (one affine map of the state, the preview and u₋₁ for f and the bounds), solve in the
  reused workspace, first input;
- ``checked daqp``: the controller's default path: the step's data in, the unconstrained
  minimiser checked against every row (one product), DAQP only where that violates a row
  (:class:`~cacc_mpc.controllers.mpc.solvers.UnconstrainedCheck`);
- ``bare daqp`` / ``bare osqp``: the solver's own update + solve on vectors prepared
  beforehand (what our path wraps);
- ``naive qpsolvers``: the QP matrices rebuilt every step and one ``qpsolvers.solve_qp``
  call (DAQP behind it), no workspace;
- ``casadi ipopt``: the CasADi formulation, ``do-mpc``: ``make_step`` of the same problem
  in do-mpc (both on an evenly spread subset of the steps);
- ``floor``: the unconstrained, prefactored law u₀ = K_x x + K_u u₋₁ + K_d·preview.

Columns: median, p90, p99, max per step [µs], median on steps with an active constraint and
without, iterations, active share, the largest |u₀ − u₀(exact)| against the run's DAQP
solution, ratios to the fastest row and to the floor, and the budget: p99 as a share of
the 0.1 s sample period and of a 1 ms real-time slice. :func:`speed_ratios` gives the two
ratios of our path (``cacc-mpc bench`` prints them): ``mpc daqp`` over ``bare daqp`` (what
the vector update and the wrapper add to the bare solver call) and ``checked daqp`` over
``floor`` (the median step against the unconstrained law), medians over the same steps.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, fields, replace
from functools import partial
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pandas as pd

from . import scenarios
from .controllers.base import Command, Controller, ControllerConfig, ControllerContext, Observation
from .controllers.mpc import MPCConfig
from .controllers.mpc.controller import MPCController, build_qp
from .controllers.mpc.linear import linear_law
from .controllers.mpc.replay import (
    StepRecord,
    config_with_time_gap,
    prepare_step,
    replay,
    workspaces,
)
from .controllers.mpc.solvers import DAQP_INF, DaqpSolver, QPSolver, installed_qpsolvers
from .errors import ConfigError
from .scenario import Scenario
from .simulation import simulate

SAMPLE_PERIOD_S = 0.1
REAL_TIME_SLICE_S = 1e-3
LAG_S = 0.5
DEFAULT_HORIZONS = (50,)
SLOW_ROW_STEPS = 100
"""Steps (evenly spread) that the rows without a workspace solve (IPOPT, do-mpc, naive)."""


_SLACK_SIGNALS = ("gap_slack_m", "braking_slack_m", "standstill_slack_mps")
"""The controller's diagnostics of ε_gap, ε_brake, ε_stand."""


class _RecordingController(MPCController):
    log: ClassVar[list[StepRecord]] = []

    def __init__(self, config: MPCConfig, context: ControllerContext) -> None:
        super().__init__(config, context)
        self.vehicle = context.vehicle_index

    def step(self, observation: Observation) -> Command:
        command = super().step(observation)
        qp = self.qp
        if qp is not None and command.solve_time_s == command.solve_time_s:  # a QP was solved
            names = self.config.diagnostic_signals
            values = dict(zip(names, command.diagnostic_values(names), strict=True))
            gap, brake, stand = (float(values[name]) for name in _SLACK_SIGNALS)
            step = qp.step
            _RecordingController.log.append(
                StepRecord(
                    observation.time_s,
                    self.vehicle,
                    step.state.copy(),
                    step.preview_mps2.copy(),
                    step.previous_cmd_mps2,
                    step.accel_bounds_mps2,
                    step.jerk_bounds_mps3,
                    step.linear_speed_mps,
                    step.brake_decel_mps2,
                    float(self.last_inputs[0]) if self.last_inputs is not None else float("nan"),
                    self.last_slack_m,
                    qp.step_s,
                    qp.time_gap_s,
                    step.points(qp.horizon).copy(),
                    step.pred_brake_decel_mps2,
                    step.dead_time_s,
                    (gap, brake, stand),
                    qp.lag_s,
                    None if step.pred_credit_m is None else step.pred_credit_m.copy(),
                    step.reference_shift_m,
                    qp.reference_margin_m is not None,
                    step.message_age_s,
                )
            )
        return command


@dataclass(frozen=True)
class _RecordingConfig(MPCConfig):
    def build(self, context: ControllerContext) -> MPCController:
        return _RecordingController(self, context)


def record_steps(scenario: Scenario) -> list[StepRecord]:
    """Run ``scenario`` (its MPC followers recorded) and return every QP solve, in time order.

    Followers whose controller is not an :class:`MPCConfig` run unchanged and are not recorded.
    """
    followers = tuple(
        replace(f, controller=_RecordingConfig(**_fields(f.controller))) if isinstance(f.controller, MPCConfig) else f
        for f in scenario.followers
    )
    _RecordingController.log = []
    simulate(replace(scenario, followers=followers))
    records, _RecordingController.log = _RecordingController.log, []
    return records


def _fields(config: MPCConfig) -> dict[str, Any]:
    return {f.name: getattr(config, f.name) for f in fields(config)}


def recorded_steps(horizon: int) -> list[StepRecord]:
    """The recorded MPC solves the table replays, for horizon N (time order per vehicle)."""
    config = MPCConfig(horizon=horizon)
    runs = [
        (scenarios.paper_braking(mu=0.8, controller=config, duration_s=170.0), 140.0),
        (scenarios.paper_braking(mu=0.5, controller=config, duration_s=170.0), 140.0),
        (scenarios.paper_oscillation(period_s=20.0, controller=config, n_vehicles=3, duration_s=200.0), 130.0),
    ]
    out: list[StepRecord] = []
    for k, (scenario, start) in enumerate(runs):
        # vehicles of different runs are different workspaces
        out += [r._replace(vehicle=r.vehicle + 10 * k) for r in record_steps(scenario) if r.time_s >= start]
    return [r for r in out if np.isfinite(r.first_input_mps2)]


@dataclass
class RowTimes:
    seconds: np.ndarray
    first_input_mps2: np.ndarray
    iterations: np.ndarray
    records: list[StepRecord]


def time_ours(records: list[StepRecord], config: MPCConfig, make: Callable[[Any], QPSolver] | None = None) -> RowTimes:
    """Our path: vector update, solve in the reused workspace, first input (one replay)."""
    out = replay(records, config, LAG_S, make)
    return RowTimes(out.update_time_s + out.solve_time_s, out.first_input_mps2, out.iterations, records)


def _daqp_every_step(qp: Any) -> QPSolver:
    """DAQP at every step, without the unconstrained check."""
    return DaqpSolver()


def time_bare_daqp(records: list[StepRecord], config: MPCConfig) -> RowTimes:
    """DAQP's own ``update`` + ``solve`` on vectors prepared beforehand (untimed)."""
    import daqp

    n = len(records)
    secs, first, iters = np.zeros(n), np.full(n, np.nan), np.zeros(n, dtype=int)
    spaces = workspaces(records, config, lambda qp: daqp.Model(), LAG_S)
    ready: set[Any] = set()
    for k, rec in enumerate(records):
        key = (rec.vehicle, rec.time_gap_s)
        qp, model = spaces[key]
        rebuilt = prepare_step(qp, rec)
        f, upper, lower = qp.linear.copy(), qp.upper.copy(), qp.lower.copy()
        a = qp.constraints.copy() if rebuilt else None
        t0 = time.perf_counter()
        if key not in ready:
            model.setup(qp.hessian, f, qp.constraints, upper, lower, np.zeros(upper.size, dtype=np.int32))
            ready.add(key)
        elif a is not None:
            model.update(f=f, A=a, bupper=upper, blower=lower)
        else:
            model.update(f=f, bupper=upper, blower=lower)
        z, _, flag, info = model.solve()
        u0 = float(z[0]) if flag > 0 else np.nan
        secs[k] = time.perf_counter() - t0
        first[k], iters[k] = u0, int(info["iterations"])
    return RowTimes(secs, first, iters, records)


def time_bare_osqp(records: list[StepRecord], config: MPCConfig) -> RowTimes:
    """OSQP's own ``update`` + ``solve`` on the sparse form's vectors prepared beforehand."""
    from .controllers.mpc.sparse import OsqpSolver

    n = len(records)
    secs, first, iters = np.zeros(n), np.full(n, np.nan), np.zeros(n, dtype=int)
    spaces = workspaces(records, config, OsqpSolver, LAG_S)
    for k, rec in enumerate(records):
        qp, wrapper = spaces[(rec.vehicle, rec.time_gap_s)]
        rebuilt = prepare_step(qp, rec)
        if wrapper._solver is None or rebuilt:  # setup and matrix updates are not the bare loop
            outcome = wrapper.solve(qp, rebuilt)
            secs[k] = np.nan
            first[k] = float(outcome.inputs[0]) if outcome.inputs is not None else np.nan
            continue
        q, lo, hi = wrapper._vectors()
        prob = wrapper._solver
        t0 = time.perf_counter()
        prob.update(q=q, l=lo, u=hi)
        res = prob.solve(raise_error=False)
        u0 = float(res.x[wrapper._u0])
        secs[k] = time.perf_counter() - t0
        first[k], iters[k] = (u0 if res.info.status_val in (1, 2) else np.nan), int(res.info.iter)
    keep = np.isfinite(secs)
    return RowTimes(secs[keep], first[keep], iters[keep], [r for r, ok in zip(records, keep, strict=True) if ok])


def time_naive_qpsolvers(records: list[StepRecord], config: MPCConfig, solver: str = "daqp") -> RowTimes:
    """Every step: the QP matrices built again, one ``qpsolvers.solve_qp`` call."""
    import qpsolvers

    n = len(records)
    secs, first = np.zeros(n), np.full(n, np.nan)
    for k, rec in enumerate(records):
        t0 = time.perf_counter()
        qp = build_qp(config_with_time_gap(config, rec.time_gap_s), LAG_S)
        prepare_step(qp, rec)
        m = qp.n_vars
        rows_u, rows_l = qp.upper[m:], qp.lower[m:]
        fu, fl = rows_u < DAQP_INF, rows_l > -DAQP_INF
        g = np.vstack([qp.constraints[fu], -qp.constraints[fl]])
        h = np.concatenate([rows_u[fu], -rows_l[fl]])
        ub = np.where(qp.upper[:m] < DAQP_INF, qp.upper[:m], np.inf)
        z = qpsolvers.solve_qp(qp.hessian, qp.linear, g, h, lb=qp.lower[:m], ub=ub, solver=solver)
        secs[k] = time.perf_counter() - t0
        first[k] = float(z[0]) if z is not None else np.nan
    return RowTimes(secs, first, np.zeros(n, dtype=int), records)


def time_floor(records: list[StepRecord], config: MPCConfig) -> RowTimes:
    """The unconstrained law with its gains computed once (the first input of no active row)."""
    law = linear_law(config, LAG_S)
    kx, ku, kd = law.state_gain, law.previous_cmd_gain, law.preview_gain
    n = len(records)
    secs, first = np.zeros(n), np.zeros(n)
    for k, rec in enumerate(records):
        state, u_prev, preview = rec.state.copy(), rec.previous_cmd_mps2, rec.preview_mps2.copy()  # as in replay
        t0 = time.perf_counter()
        first[k] = float(kx @ state + ku * u_prev + kd @ preview)
        secs[k] = time.perf_counter() - t0
    return RowTimes(secs, first, np.zeros(n, dtype=int), records)


def _spread(records: list[StepRecord], count: int) -> list[StepRecord]:
    if len(records) <= count:
        return records
    return [records[i] for i in np.linspace(0, len(records) - 1, count).round().astype(int)]


@dataclass(frozen=True)
class Row:
    """One row of the table: a name, its timing function and how many steps it solves."""

    name: str
    timing: Callable[[list[StepRecord]], RowTimes]
    max_steps: int | None = None
    """None: every recorded step; else an evenly spread subset (rows without a workspace)."""

    def run(self, records: list[StepRecord]) -> RowTimes:
        return self.timing(records if self.max_steps is None else _spread(records, self.max_steps))


def rows_for(horizon: int, solvers: Iterable[str] | None = None, slow_steps: int = SLOW_ROW_STEPS) -> list[Row]:
    """The rows of the table for horizon N, restricted to ``solvers`` names if given."""
    cfg = MPCConfig(horizon=horizon)
    rows = [
        Row("mpc daqp", partial(time_ours, config=cfg, make=_daqp_every_step)),
        Row("checked daqp", partial(time_ours, config=cfg)),
        Row("bare daqp", partial(time_bare_daqp, config=cfg)),
        Row("mpc osqp", partial(time_ours, config=MPCConfig(horizon=horizon, solver="osqp"))),
        Row("bare osqp", partial(time_bare_osqp, config=cfg)),
    ]
    for name in installed_qpsolvers():
        if name not in ("daqp", "osqp"):
            backend_cfg = MPCConfig(horizon=horizon, solver=name)
            rows.append(Row(f"mpc {name}", partial(time_ours, config=backend_cfg), 3 * slow_steps))
    rows.append(Row("naive qpsolvers", partial(time_naive_qpsolvers, config=cfg), slow_steps))
    casadi_cfg = MPCConfig(horizon=horizon, backend="casadi")
    rows.append(Row("casadi ipopt", partial(time_ours, config=casadi_cfg), slow_steps))
    if _has_do_mpc():
        from .controllers.mpc.do_mpc_form import DoMpcSolver

        rows.append(Row("do-mpc", partial(time_ours, config=cfg, make=DoMpcSolver), slow_steps))
    rows.append(Row("floor", partial(time_floor, config=cfg)))
    if solvers is not None:
        wanted = set(check_solvers(solvers, rows))
        rows = [row for row in rows if row.name in wanted or row.name.split()[-1] in wanted or row.name == "floor"]
    return rows


def solver_names(rows: Iterable[Row] | None = None) -> list[str]:
    """The names ``--solver`` (and ``rows_for(solvers=...)``) accepts: each row's name and its
    last word (``daqp`` picks ``mpc daqp`` and ``bare daqp``); the ``floor`` row is always in
    the table."""
    rows = rows_for(DEFAULT_HORIZONS[0]) if rows is None else rows
    names = [row.name for row in rows]
    return list(dict.fromkeys([*(n.split()[-1] for n in names), *names]))


def check_solvers(solvers: Iterable[str], rows: Iterable[Row] | None = None) -> list[str]:
    """``solvers`` as a list if every name picks a row, else a :class:`ConfigError` listing the
    installed ones (an unknown name would give a table of the ``floor`` row alone)."""
    solvers = [solvers] if isinstance(solvers, str) else list(solvers)
    known = solver_names(rows)
    unknown = [name for name in solvers if name not in known]
    if unknown or not solvers:
        raise ConfigError(
            f"--solver {' '.join(map(repr, unknown)) or '(none)'} is not installed or not a row; "
            f"the installed ones: {', '.join(known)}"
        )
    return solvers


def _has_do_mpc() -> bool:
    import importlib.util

    return importlib.util.find_spec("do_mpc") is not None


def summarize(name: str, horizon: int, times: RowTimes) -> dict[str, Any]:
    """One table row from the per-step times of a row."""
    us = times.seconds * 1e6
    active = np.array([r.active() for r in times.records], dtype=bool)
    exact = np.array([r.first_input_mps2 for r in times.records])
    err = np.abs(times.first_input_mps2 - exact)
    return {
        "horizon": horizon,
        "row": name,
        "steps": len(us),
        "median_us": float(np.median(us)),
        "p90_us": float(np.percentile(us, 90)),
        "p99_us": float(np.percentile(us, 99)),
        "max_us": float(np.max(us)),
        "median_active_us": float(np.median(us[active])) if active.any() else np.nan,
        "median_inactive_us": float(np.median(us[~active])) if (~active).any() else np.nan,
        "iterations_median": float(np.median(times.iterations)),
        "active_share": float(active.mean()),
        "failed": int(np.isnan(times.first_input_mps2).sum()),
        "max_first_input_error_mps2": float(np.nanmax(err[~active] if name == "floor" else err)),
        "within_1e-4": bool(np.nanmax(err) < 1e-4) if name != "floor" else None,
        "p99_share_of_period": float(np.percentile(us, 99) * 1e-6 / SAMPLE_PERIOD_S),
        "p99_per_1ms_slice": float(np.percentile(us, 99) * 1e-6 / REAL_TIME_SLICE_S),
    }


def bench_table(
    horizons: Iterable[int] = DEFAULT_HORIZONS,
    solvers: Iterable[str] | None = None,
    progress: Callable[[str], None] | None = None,
) -> pd.DataFrame:
    """The solve-time table (module docstring), one block of rows per horizon."""
    say = progress or (lambda _m: None)
    out = []
    for horizon in horizons:
        say(f"N = {horizon}: recording the runs")
        records = recorded_steps(horizon)
        for row in rows_for(horizon, solvers):
            say(f"N = {horizon}: {row.name}")
            out.append(summarize(row.name, horizon, row.run(records)))
    table = pd.DataFrame(out)
    for _, block in table.groupby("horizon"):
        fastest = block.loc[block["row"] != "floor", "median_us"].min()
        floor = block.loc[block["row"] == "floor", "median_us"]
        table.loc[block.index, "ratio_to_fastest"] = block["median_us"] / fastest
        table.loc[block.index, "ratio_to_floor"] = block["median_us"] / (floor.iloc[0] if len(floor) else np.nan)
    return table


SPEED_RATIOS = {
    "update_over_bare_daqp": ("mpc daqp", "bare daqp"),
    "step_over_floor": ("checked daqp", "floor"),
}
"""The two ratios of medians :func:`speed_ratios` gives: (numerator row, denominator row)."""


def speed_ratios(table: pd.DataFrame) -> pd.DataFrame:
    """Per horizon, the ratios of :data:`SPEED_RATIOS` (median over median; NaN where a row
    is missing): our vector update + DAQP against the bare DAQP call, and the median step of
    the default path (unconstrained check, DAQP where needed) against the floor."""
    out = []
    for horizon, block in table.groupby("horizon"):
        median = dict(zip(block["row"], block["median_us"], strict=True))
        row: dict[str, Any] = {"horizon": horizon}
        for name, (num, den) in SPEED_RATIOS.items():
            row[name] = median.get(num, np.nan) / median.get(den, np.nan)
        out.append(row)
    return pd.DataFrame(out)


def ratio_text(table: pd.DataFrame) -> str:
    """The ratios of :func:`speed_ratios` as lines for the printed table."""
    lines = []
    for row in speed_ratios(table).itertuples(index=False):
        lines.append(
            f"N = {row.horizon}: vector update + DAQP / bare DAQP call (median) = {row.update_over_bare_daqp:.2f}; "
            f"median step (unconstrained check, DAQP where needed) / floor = {row.step_over_floor:.2f}"
        )
    return "\n".join(["Speed ratios", "", *(f"- {line}" for line in lines)])


@dataclass(frozen=True)
class TimedConfig(ControllerConfig):
    """Any controller config whose controllers record the wall time of each ``step`` call
    into ``sink`` (seconds); everything else is the inner config's, but for the diagnostics
    (dropped, outside the timing: the timed run records none)."""

    name = "timed"
    inner: ControllerConfig | None = None
    sink: list[float] = field(default_factory=list)

    def __post_init__(self) -> None:
        if not isinstance(self.inner, ControllerConfig):
            raise ConfigError(f"TimedConfig.inner must be a ControllerConfig, got {self.inner!r}")
        object.__setattr__(self, "time_gap_s", self.inner.time_gap_s)
        object.__setattr__(self, "sample_period_s", self.inner.sample_period_s)

    def build(self, context: ControllerContext) -> Controller:
        if not isinstance(self.inner, ControllerConfig):
            raise ConfigError(f"TimedConfig.inner must be a ControllerConfig, got {self.inner!r}")
        inner = self.inner.build(context)
        sink = self.sink

        class _Timed:
            sample_period_s = inner.sample_period_s

            def reset(self) -> None:
                inner.reset()

            def step(self, observation: Observation) -> Command:
                t0 = time.perf_counter()
                command = inner.step(observation)
                sink.append(time.perf_counter() - t0)
                # a timing wrapper declares no diagnostics, so the inner controller's are dropped
                # (after the clock stopped) to keep the controller contract
                return command._replace(diagnostics=()) if command.diagnostics else command

        return _Timed()


def controller_step_times(scenario: Scenario) -> tuple[np.ndarray, float]:
    """(per-call step times of every follower's controller [s], whole-run wall time [s])."""
    sink: list[float] = []
    followers = tuple(replace(f, controller=TimedConfig(inner=f.controller, sink=sink)) for f in scenario.followers)
    start = time.perf_counter()
    simulate(replace(scenario, followers=followers))
    return np.asarray(sink), time.perf_counter() - start


def controller_table(controllers: Iterable[str] = ("ctg", "acc", "cacc", "ploeg", "mpc")) -> pd.DataFrame:
    """Step time of each controller (every call, all followers) and whole-run wall time in the
    8-car, 300 s paper oscillation (T = 20 s) and the 200 s paper braking (μ = 0.5)."""
    rows = []
    for name in controllers:
        for run, scenario in (
            ("oscillation T=20 s", scenarios.paper_oscillation(period_s=20.0, controller=name)),
            ("braking mu=0.5", scenarios.paper_braking(mu=0.5, controller=name)),
        ):
            steps, wall = controller_step_times(scenario)
            us = steps * 1e6
            rows.append(
                {
                    "controller": name,
                    "run": run,
                    "calls": len(us),
                    "step_median_us": float(np.median(us)),
                    "step_p99_us": float(np.percentile(us, 99)),
                    "wall_s": wall,
                }
            )
    return pd.DataFrame(rows)


def machine_description() -> str:
    """Processor, core count, Python and the solver versions, for the table's caption."""
    import contextlib
    import os
    import platform
    from importlib.metadata import version

    cpu = platform.processor() or platform.machine()
    with contextlib.suppress(OSError, StopIteration), open("/proc/cpuinfo", encoding="utf-8") as info:
        cpu = next(line.split(":", 1)[1].strip() for line in info if line.startswith("model name"))

    versions = ", ".join(
        f"{p} {version(p)}" for p in ("daqp", "osqp", "qpsolvers", "casadi", "do-mpc") if _installed(p)
    )
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}, {versions}"


def _installed(distribution: str) -> bool:
    from importlib.metadata import PackageNotFoundError, version

    try:
        version(distribution)
    except PackageNotFoundError:
        return False
    return True


def json_text(table: pd.DataFrame) -> str:
    """The table as the text of a JSON list of rows (NaN as null)."""
    return json.dumps(json.loads(table.to_json(orient="records")), indent=1)


def write_json(table: pd.DataFrame, path: str | Path) -> Path:
    """The table as a JSON list of rows (NaN as null), :func:`json_text`."""
    path = Path(path)
    path.write_text(json_text(table), encoding="utf-8")
    return path
