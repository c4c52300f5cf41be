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
        lag = LAG_S if rec.model_lag_s is None else rec.model_lag_s  # as replay.workspaces builds it
        qp = build_qp(config_with_time_gap(config, rec.time_gap_s), lag, reference_offset=rec.reference_offset)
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


# --- what runs do: per-step QP time in the run, the same steps replayed on a cold cache ---

CLOCKS = {
    "cpu": "CPU time of the thread (time.thread_time_ns)",
    "wall": "wall time (time.perf_counter_ns)",
}
"""The two clocks every per-step time of the in-run and cold-cache rows is read on."""
COLD_WORKSPACES = 7
"""MPC followers of the paper's 8-car oscillation: the workspaces a run interleaves per step."""


def load_text() -> str:
    """The machine's load for a timing's caption: ``os.getloadavg`` (1, 5, 15 min) and cores."""
    import os

    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} / {five:.2f} / {fifteen:.2f} (1 / 5 / 15 min) on {os.cpu_count()} cores"


class StepClock:
    """Per-step time of the QP's calls on both clocks of :data:`CLOCKS` [ns].

    :meth:`wrap_update` and :class:`TimedSolver` add the time of every ``qp.update`` and
    solver call to the open step; :meth:`close` ends it. A step's time is the sum over its
    calls: the data in, the solve, and on a re-solve the second update and solve (the
    controller's bookkeeping between the calls is outside both clocks, in the run as in the
    replay, so the two measure the same code).
    """

    def __init__(self) -> None:
        self.cpu_ns = 0
        self.wall_ns = 0
        self.updates: list[Any] = []
        """The :class:`~cacc_mpc.controllers.mpc.condensed.StepData` of each update of the open step."""
        self.outcomes: list[Any] = []
        """The solver's outcome of each solve of the open step."""

    def wrap_update(self, qp: Any) -> None:
        """Time ``qp.update`` (an instance attribute over the method) and keep its data."""
        inner = qp.update

        def update(step: Any) -> bool:
            c0, w0 = time.thread_time_ns(), time.perf_counter_ns()
            rebuilt = inner(step)
            w1, c1 = time.perf_counter_ns(), time.thread_time_ns()
            self.cpu_ns += c1 - c0
            self.wall_ns += w1 - w0
            self.updates.append(step)
            return bool(rebuilt)

        qp.update = update

    def close(self) -> tuple[int, int, list[Any], list[Any]]:
        """(CPU ns, wall ns, updates, outcomes) of the open step; opens the next."""
        out = (self.cpu_ns, self.wall_ns, self.updates, self.outcomes)
        self.cpu_ns = self.wall_ns = 0
        self.updates, self.outcomes = [], []
        return out


class TimedSolver:
    """A solver whose ``solve`` calls :class:`StepClock` times (everything else is ``inner``'s)."""

    def __init__(self, inner: Any, clock: StepClock) -> None:
        self.inner = inner
        self.clock = clock

    def solve(self, qp: Any, matrices_changed: bool) -> Any:
        clock = self.clock
        c0, w0 = time.thread_time_ns(), time.perf_counter_ns()
        outcome = self.inner.solve(qp, matrices_changed)
        w1, c1 = time.perf_counter_ns(), time.thread_time_ns()
        clock.cpu_ns += c1 - c0
        clock.wall_ns += w1 - w0
        clock.outcomes.append(outcome)
        return outcome

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)


@dataclass
class RunStep:
    """One QP step of a run as the timed controller saw it."""

    time_s: float
    vehicle: int
    data: Any
    """The step's first :class:`~cacc_mpc.controllers.mpc.condensed.StepData` (before a re-solve)."""
    config: MPCConfig
    """The QP's config (the controller's planning config for the gap in use)."""
    lag_s: float
    """The lag the controller built its QP with."""
    first_input_mps2: float
    """u_0 of the step's last solve (NaN on a failure)."""
    solves: int
    """Solver calls of the step (2: re-solved on the plan's own linearisation points)."""
    unconstrained: bool
    """The last solve was the unconstrained minimiser (no solver call)."""
    cpu_ns: int
    wall_ns: int
    record: StepRecord
    """The step as :func:`summarize` reads it (active rows, the run's first input)."""


class _TimedController(MPCController):
    """The MPC with :class:`StepClock` on its QP's updates and solves (the run is unchanged)."""

    sink: ClassVar[list[RunStep]] = []

    def __init__(self, config: MPCConfig, context: ControllerContext) -> None:
        self.clock = StepClock()
        super().__init__(config, context)
        self.vehicle = context.vehicle_index

    def _workspace(self, connected: bool) -> Any:
        qp, solver, law = super()._workspace(connected)
        if not isinstance(solver, TimedSolver):
            self.clock.wrap_update(qp)
            solver = TimedSolver(solver, self.clock)
            key = next(k for k, v in self._workspaces.items() if v[0] is qp)
            self._workspaces[key] = (qp, solver, law)
        return qp, solver, law

    def step(self, observation: Observation) -> Command:
        command = super().step(observation)
        cpu, wall, updates, outcomes = self.clock.close()
        qp = self.qp
        if not outcomes or qp is None:  # no QP this step (speed mode)
            return command
        first = updates[0]
        data = first._replace(
            state=first.state.copy(),
            preview_mps2=first.preview_mps2.copy(),
            linear_points_mps=None if first.linear_points_mps is None else first.linear_points_mps.copy(),
        )
        last = outcomes[-1]
        u0 = float(last.inputs[0]) if last.inputs is not None else float("nan")
        slacks = tuple(last.slacks) if last.inputs is not None else (np.nan, np.nan, np.nan)
        record = StepRecord(
            observation.time_s, self.vehicle, data.state, data.preview_mps2, data.previous_cmd_mps2,
            data.accel_bounds_mps2, data.jerk_bounds_mps3, data.linear_speed_mps, data.brake_decel_mps2,
            u0, float(last.slack_m), qp.step_s, qp.time_gap_s, data.linear_points_mps,
            data.pred_brake_decel_mps2, data.dead_time_s, slacks, qp.lag_s,
        )  # fmt: skip
        config = next(c for c in self._configs.values() if c.time_gap_s == qp.time_gap_s)
        _TimedController.sink.append(
            RunStep(
                observation.time_s,
                self.vehicle,
                data,
                config,
                self.lag_s,
                u0,
                len(outcomes),
                bool(last.unconstrained),
                cpu,
                wall,
                record,
            )
        )
        return command


@dataclass(frozen=True)
class _TimedMPCConfig(MPCConfig):
    def build(self, context: ControllerContext) -> MPCController:
        return _TimedController(self, context)


def timed_run(scenario: Scenario) -> tuple[Any, list[RunStep]]:
    """Run ``scenario`` with every MPC follower timed (:class:`StepClock`); (result, steps in
    the run's order: per sample instant the followers in order, as the loop calls them)."""
    followers = tuple(
        replace(f, controller=_TimedMPCConfig(**_fields(f.controller))) if isinstance(f.controller, MPCConfig) else f
        for f in scenario.followers
    )
    _TimedController.sink = []
    result = simulate(replace(scenario, followers=followers))
    steps, _TimedController.sink = _TimedController.sink, []
    return result, steps


@dataclass
class ReplayTimes:
    """Per-step times of a replay of :class:`RunStep` s (both clocks) and what each step did."""

    cpu_s: np.ndarray
    wall_s: np.ndarray
    first_input_mps2: np.ndarray
    solves: np.ndarray
    unconstrained: np.ndarray
    workspaces_visited: list[tuple[int, float]]
    """The workspace (vehicle, h) of each step, in the order the replay visited them."""
    update_data: list[Any] = field(default_factory=list)
    """Every StepData given to ``qp.update``, in order (for checks of what a row loads)."""

    def row_times(self, steps: list[RunStep], clock: str = "cpu") -> RowTimes:
        seconds = self.cpu_s if clock == "cpu" else self.wall_s
        return RowTimes(seconds, self.first_input_mps2, self.solves, [s.record for s in steps])


def replay_run_steps(
    steps: list[RunStep], make: Callable[[Any], Any] | None = None, *, resolve: bool = True, evict_bytes: int = 0
) -> ReplayTimes:
    """Solve ``steps`` in their order, each vehicle on its own fresh QP and solver workspace
    built as the run's controller built it (with 7 MPC followers: 7 workspaces interleaved,
    each step's data cold in the cache as in the run), as the controller does: update, solve,
    and where the plan's own speeds leave the braking rows' band ±β, update on them and solve
    again (a re-solve, counted; ``resolve=False``: never). ``make(qp)`` the solver (default:
    the run's, DAQP behind the unconstrained check). Timed by :class:`StepClock`.
    ``evict_bytes`` > 0: before each step (untimed) a buffer of that size is written once, as
    the loop's other work between two MPC steps displaces the caches."""
    from .controllers.mpc.config import build_qp as build
    from .controllers.mpc.solvers import make_solver

    clock = StepClock()
    spaces: dict[tuple[int, float], tuple[Any, TimedSolver]] = {}
    for s in steps:
        key = (s.vehicle, s.config.time_gap_s)
        if key not in spaces:
            c = s.config
            qp = build(c, s.lag_s)
            clock.wrap_update(qp)
            solver = make(qp) if make is not None else make_solver(c.solver, c.backend, c.casadi_solver, qp)
            spaces[key] = (qp, TimedSolver(solver, clock))
    n = len(steps)
    cpu, wall, first = np.zeros(n), np.zeros(n), np.full(n, np.nan)
    solves, unconstrained = np.zeros(n, dtype=int), np.zeros(n, dtype=bool)
    visited: list[tuple[int, float]] = []
    data_log: list[Any] = []
    clock.close()
    scratch = np.zeros(max(evict_bytes // 8, 1))
    for k, s in enumerate(steps):
        if evict_bytes:
            scratch += 1.0
        key = (s.vehicle, s.config.time_gap_s)
        qp, solver = spaces[key]
        visited.append(key)
        data = _fresh(s.data)
        outcome = solver.solve(qp, qp.update(data))
        if resolve and outcome.inputs is not None and np.isfinite(outcome.inputs).all():
            plan = qp.plan_points_mps(data.state, outcome.inputs)
            points = data.linear_points_mps
            if points is not None and np.abs(plan - points).max() > qp.speed_band_mps:
                qp.update(data._replace(linear_speed_mps=float(plan[0]), linear_points_mps=plan))
                outcome = solver.solve(qp, True)
        cpu_ns, wall_ns, updates, outcomes = clock.close()
        data_log += updates
        cpu[k], wall[k] = cpu_ns * 1e-9, wall_ns * 1e-9
        solves[k], unconstrained[k] = len(outcomes), bool(outcome.unconstrained)
        if outcome.inputs is not None:
            first[k] = float(outcome.inputs[0])
    return ReplayTimes(cpu, wall, first, solves, unconstrained, visited, data_log)


def _fresh(data: Any) -> Any:
    """``data`` on new copies of its arrays, as a controller computes them each step."""
    points = data.linear_points_mps
    return data._replace(
        state=data.state.copy(),
        preview_mps2=data.preview_mps2.copy(),
        linear_points_mps=None if points is None else points.copy(),
    )


class LoadedFloor:
    """The unconstrained law u₀ = K_x x + K_u u₋₁ + K_d·preview of a QP (gains computed once)
    as a solver: replayed with :func:`replay_run_steps` (``resolve=False``) the floor gets
    the step's data through ``qp.update`` as the checked path does, then three products."""

    def __init__(self, qp: Any) -> None:
        from .controllers.mpc.linear import law_of

        law = law_of(qp)
        self.kx, self.ku, self.kd = law.state_gain, law.previous_cmd_gain, law.preview_gain

    def solve(self, qp: Any, matrices_changed: bool) -> Any:
        from .controllers.mpc.condensed import QPOutcome

        step = qp.step
        u0 = float(self.kx @ step.state + self.ku * step.previous_cmd_mps2 + self.kd @ step.preview_mps2)
        return QPOutcome(np.array([u0]), 0.0, 0, True)


def shortcut_share(result: Any) -> float:
    """Share of a run's QP steps the unconstrained minimiser answered, from what the run
    recorded: a QP step has a finite solve time; the shortcut reports ``SolverStatus.OPTIMAL``
    with 0 iterations (:class:`~cacc_mpc.controllers.mpc.solvers.UnconstrainedCheck`). Over
    every follower and instant of the run (NaN without a QP step)."""
    from .controllers.base import SolverStatus

    times = np.asarray(result.solve_time_s)[1:]
    status = np.asarray(result.solver_status)[1:]
    iterations = np.asarray(result.iterations)[1:]
    qp = np.isfinite(times)
    if not qp.any():
        return float("nan")
    shortcut = qp & (status == int(SolverStatus.OPTIMAL)) & (iterations == 0)
    return float(shortcut.sum() / qp.sum())


def clock_overhead_ns(samples: int = 2000) -> tuple[float, float]:
    """Median (CPU, wall) [ns] that :class:`StepClock` reads around an empty call: the part of
    every per-step time that is the clocks themselves (reading the thread's CPU clock is a
    system call)."""
    clock = StepClock()

    class _Empty:
        def solve(self, qp: Any, matrices_changed: bool) -> None:
            return None

    solver = TimedSolver(_Empty(), clock)
    cpu, wall = np.zeros(samples), np.zeros(samples)
    for k in range(samples):
        solver.solve(None, False)
        cpu[k], wall[k], _, _ = clock.close()
    return float(np.median(cpu)), float(np.median(wall))


IN_RUN_EMERGENCY_STOP = "emergency stop"


def emergency_stop(controller: Any = "mpc", time_gap_s: float | None = 0.6) -> Scenario:
    """20 s towards a stopped car from 30 m/s at 130 m on a wet road (μ = 0.5): an emergency
    stop the MPC's braking rows and jerk bounds shape from its first steps."""
    from .controllers import controller_config
    from .leader import ConstantSpeed
    from .road import RoadFriction
    from .scenario import LeaderSpec, VehicleSpec

    config = controller_config(controller, time_gap_s=time_gap_s) if isinstance(controller, str) else controller
    return Scenario(
        name="emergency_stop",
        leader=LeaderSpec(ConstantSpeed(0.0), initial_position_m=200.0),
        followers=(VehicleSpec(config, 130.0, 30.0, 30.0),),
        duration_s=20.0,
        road=RoadFriction(mu=0.5),
    )


def paper_mpc_runs(config: Any = None, duration_s: float | None = None) -> dict[str, Scenario]:
    """The MPC runs of the main job (``cacc-mpc reproduce``: the paper's four runs with the MPC
    at h = 0.6 s, :data:`cacc_mpc.paper.COMPARED`) and the emergency stop, by name; ``config``
    another MPC config for all of them, ``duration_s`` shorter runs (the paper's: None)."""
    from . import paper
    from .controllers import controller_config

    _label, name, h, extra = next(spec for spec in paper.COMPARED if spec[1] == "mpc")
    config = controller_config(name, time_gap_s=h, **extra) if config is None else config
    fields: dict[str, Any] = {} if duration_s is None else {"duration_s": duration_s}
    out: dict[str, Scenario] = {}
    for run, spec in paper.PAPER_RUNS.items():
        if spec.period_s is None:
            out[run] = scenarios.paper_braking(spec.mu, config, **fields)
        else:
            out[run] = scenarios.paper_oscillation(spec.period_s, config, **fields)
    out[IN_RUN_EMERGENCY_STOP] = emergency_stop(config)
    return out


def _us(seconds: np.ndarray) -> np.ndarray:
    return np.asarray(seconds, dtype=float) * 1e6


def in_run_table(
    runs: dict[str, Scenario] | None = None, progress: Callable[[str], None] | None = None
) -> pd.DataFrame:
    """Per run (:func:`paper_mpc_runs`): the MPC's per-step QP time in the run (its
    ``qp.update`` and solver calls, :class:`StepClock`) on both clocks beside the same steps
    replayed cold (:func:`replay_run_steps`: fresh workspaces, interleaved as the run has
    them), the re-solves, the floor given the same data (:class:`LoadedFloor`) and the
    unconstrained-shortcut share of the whole run from its recorded statuses."""
    say = progress or (lambda _m: None)
    rows = []
    for name, scenario in (paper_mpc_runs() if runs is None else runs).items():
        say(f"in-run timing: {name}")
        result, steps = timed_run(scenario)
        rows.append(_in_run_row(name, result, steps))
    return pd.DataFrame(rows)


def _in_run_row(name: str, result: Any, steps: list[RunStep]) -> dict[str, Any]:
    cpu = np.array([s.cpu_ns for s in steps]) * 1e-3
    wall = np.array([s.wall_ns for s in steps]) * 1e-3
    solves = np.array([s.solves for s in steps])
    cold = replay_run_steps(steps)
    floor = replay_run_steps(steps, LoadedFloor, resolve=False)
    exact = np.array([s.first_input_mps2 for s in steps])
    cold_cpu = float(np.median(_us(cold.cpu_s)))
    return {
        "run": name,
        "horizon": steps[0].config.horizon if steps else np.nan,
        "workspaces": len({(s.vehicle, s.config.time_gap_s) for s in steps}),
        "steps": len(steps),
        "resolves": int((solves > 1).sum()),
        "resolve_share": float((solves > 1).mean()),
        "shortcut_share": shortcut_share(result),
        "in_run_cpu_median_us": float(np.median(cpu)),
        "in_run_cpu_p99_us": float(np.percentile(cpu, 99)),
        "in_run_wall_median_us": float(np.median(wall)),
        "in_run_wall_p99_us": float(np.percentile(wall, 99)),
        "in_run_resolve_cpu_median_us": float(np.median(cpu[solves > 1])) if (solves > 1).any() else np.nan,
        "cold_cpu_median_us": cold_cpu,
        "cold_wall_median_us": float(np.median(_us(cold.wall_s))),
        "cold_resolves": int((cold.solves > 1).sum()),
        "in_run_over_cold_cpu": float(np.median(cpu)) / cold_cpu,
        "floor_cpu_median_us": float(np.median(_us(floor.cpu_s))),
        "cold_over_floor_cpu": cold_cpu / float(np.median(_us(floor.cpu_s))),
        "max_first_input_error_mps2": float(np.nanmax(np.abs(cold.first_input_mps2 - exact))) if steps else np.nan,
    }


EVICT_BYTES = 4 << 20
"""Buffer [bytes] the ``evicted`` cold row writes before each step (untimed): several times
a core's L2, as the loop's own work between two MPC steps of a vehicle (the other six MPC
steps, ten 10 ms steps of the plants, sensors, channel and recorder of eight cars) displaces
the caches the replay alone would keep."""
COLD_ROWS = ("cold checked daqp", "cold checked daqp, evicted", "cold mpc daqp", "cold loaded floor")
"""The cold-cache rows: the default path (also with :data:`EVICT_BYTES` written between
steps), DAQP at every step, the floor given the same data."""
COLD_HORIZONS = (10, 20, 50, 100, 200)


def cold_records(horizon: int, duration_s: float | None = None) -> list[RunStep]:
    """The timed steps of the paper's 8-car T = 20 s oscillation with the MPC at horizon N
    (7 MPC followers: 7 workspaces interleaved, every step of the run)."""
    from .controllers import controller_config

    config = controller_config("mpc", time_gap_s=0.6, horizon=horizon)
    fields: dict[str, Any] = {} if duration_s is None else {"duration_s": duration_s}
    return timed_run(scenarios.paper_oscillation(20.0, config, **fields))[1]


def cold_rows(steps: list[RunStep], horizon: int) -> list[dict[str, Any]]:
    """The rows of :data:`COLD_ROWS` on ``steps`` (both clocks; :func:`summarize` on the CPU
    clock, the wall medians and the re-solves beside)."""
    from .controllers.mpc.solvers import DaqpSolver

    makers: dict[str, tuple[Callable[[Any], Any] | None, bool, int]] = {
        "cold checked daqp": (None, True, 0),
        "cold checked daqp, evicted": (None, True, EVICT_BYTES),
        "cold mpc daqp": (lambda qp: DaqpSolver(), True, 0),
        "cold loaded floor": (LoadedFloor, False, 0),
    }
    out = []
    for name, (make, resolve, evict) in makers.items():
        times = replay_run_steps(steps, make, resolve=resolve, evict_bytes=evict)
        row = summarize("floor" if name.endswith("floor") else name, horizon, times.row_times(steps))
        row["row"] = name
        resolved = times.solves > 1
        row.update(
            {
                "clock": "cpu",
                "workspaces": len(set(times.workspaces_visited)),
                "evicted_bytes": evict,
                "wall_median_us": float(np.median(_us(times.wall_s))),
                "resolves": int(resolved.sum()),
                "resolve_median_us": float(np.median(_us(times.cpu_s[resolved]))) if resolved.any() else np.nan,
                "shortcut_share": float(times.unconstrained.mean()) if make is None else np.nan,
            }
        )
        out.append(row)
    return out


def cold_table(
    horizons: Iterable[int] = COLD_HORIZONS,
    progress: Callable[[str], None] | None = None,
    duration_s: float | None = None,
) -> pd.DataFrame:
    """:func:`cold_rows` per horizon, with the in-run median of the same steps (CPU clock)."""
    say = progress or (lambda _m: None)
    out = []
    for horizon in horizons:
        say(f"N = {horizon}: the timed 8-car oscillation (cold-cache rows)")
        steps = cold_records(horizon, duration_s)
        in_run = float(np.median([s.cpu_ns for s in steps])) * 1e-3
        for row in cold_rows(steps, horizon):
            row["in_run_cpu_median_us"] = in_run
            out.append(row)
    return pd.DataFrame(out)


def growth_exponent(horizons: Iterable[float], medians: Iterable[float]) -> float:
    """p of t ≈ c N^p: the least-squares slope of log t against log N."""
    x, y = np.log(np.asarray(list(horizons), dtype=float)), np.log(np.asarray(list(medians), dtype=float))
    keep = np.isfinite(x) & np.isfinite(y)
    if keep.sum() < 2:
        return float("nan")
    return float(np.polyfit(x[keep], y[keep], 1)[0])


def growth_table(table: pd.DataFrame, column: str = "median_us", min_horizon: int = 0) -> pd.DataFrame:
    """Per row name of ``table``: the growth exponent of ``column`` over its horizons ≥
    ``min_horizon`` (:func:`growth_exponent`) and the horizons it is fitted on."""
    rows = []
    for name, block in table[table["horizon"] >= min_horizon].groupby("row", sort=False):
        rows.append(
            {
                "row": name,
                "horizons": ", ".join(str(int(h)) for h in block["horizon"]),
                "growth_exponent": growth_exponent(block["horizon"], block[column]),
            }
        )
    return pd.DataFrame(rows)


IMPORT_COMMANDS = {
    "python (nothing imported)": "pass",
    "import cacc_mpc": "import cacc_mpc",
    "cacc-mpc --help": (
        "import runpy, sys; sys.argv = ['cacc-mpc', '--help']; runpy.run_module('cacc_mpc', run_name='__main__')"
    ),
}
"""What :func:`import_costs` runs, each in its own interpreter (``sys.executable -c``);
``cacc-mpc --help`` as ``python -m cacc_mpc --help`` does it."""

_PEAK_RSS = (
    "\nimport sys\nwith open('/proc/self/status') as f:\n"
    "    sys.stderr.write('VmHWM ' + next(l for l in f if l.startswith('VmHWM')).split()[1] + '\\n')"
)
"""Appended to each child: its peak resident set (VmHWM, kB; ``ru_maxrss`` of a child counts
the parent's pages it was forked with)."""


def import_cost(code: str) -> dict[str, float]:
    """CPU time (user + system of the child, :func:`os.wait4`) [s], peak RSS [MB] and wall
    time [s] of one interpreter ``sys.executable -c code``."""
    import os
    import subprocess
    import sys

    body = f"try:\n    {code}\nexcept SystemExit:\n    pass{_PEAK_RSS}"
    start = time.perf_counter()
    child = subprocess.Popen([sys.executable, "-c", body], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    if child.stderr is None:  # cannot happen with stderr=PIPE; a clear error rather than an assert
        raise RuntimeError("import_cost: the child's stderr pipe is missing")
    err = child.stderr.read().decode()
    _, status, usage = os.wait4(child.pid, 0)
    child.returncode = os.waitstatus_to_exitcode(status)
    wall = time.perf_counter() - start
    peak = [line.split()[1] for line in err.splitlines() if line.startswith("VmHWM ")]
    if child.returncode != 0 or not peak:
        raise RuntimeError(f"{sys.executable} -c {code!r} exited with {child.returncode}: {err[-500:]}")
    return {"cpu_s": usage.ru_utime + usage.ru_stime, "peak_rss_mb": int(peak[-1]) / 1024.0, "wall_s": wall}


def import_costs(repeats: int = 3) -> pd.DataFrame:
    """:func:`import_cost` of each of :data:`IMPORT_COMMANDS`, medians of ``repeats`` children
    run interleaved (the whole interpreter: subtract the first row for the import alone)."""
    samples: dict[str, list[dict[str, float]]] = {name: [] for name in IMPORT_COMMANDS}
    for _ in range(repeats):
        for name, args in IMPORT_COMMANDS.items():
            samples[name].append(import_cost(args))
    rows = []
    for name, runs in samples.items():
        row: dict[str, Any] = {"command": name, "runs": len(runs)}
        for key in ("cpu_s", "peak_rss_mb", "wall_s"):
            row[f"{key}_median"] = float(np.median([r[key] for r in runs]))
        rows.append(row)
    return pd.DataFrame(rows)
