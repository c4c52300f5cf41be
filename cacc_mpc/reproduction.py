"""The paper's runs for the reference controllers, and the report that sets them beside the paper.

Runs "approach and hard braking" at μ = 0.8 and 0.5 and "Oscillatory 1/2" (T = 40 s, 20 s)
for the commercial ACC at h = 1.1 s and 0.6 s, both readings of the CACC with Add-Ons and
the Ploeg CACC at h = 0.6 s, and in the braking runs also the spacing → parabolic handover
variants, all on the lag plant (τ = 0.5 s) with the default 5G channel.

- :func:`reproduction_table`: one row per run (the last car's comfort figures, which the
  paper reports, and the *worst* follower's safety figures with the car that has them);
- :func:`follower_table`: one row per run and follower;
- :func:`write_report`: fills the template ``docs/templates/paper_reproduction.md`` with
  those tables and with values computed here (:func:`report_values`). The prose lives in
  the template; every number in it is a placeholder, and the qualitative statements the
  prose makes are checked against the runs (:class:`ReportClaimError` if one fails).

A run cut short by a collision has no figures (NaN): its metrics would cover less time
than those of the complete runs. Its ``outcome`` says who hit whom, when and how fast.
The published values are quoted for comparison only: no controller here is tuned
towards them.
"""

from __future__ import annotations

import math
import string
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from . import metrics, paper, scenarios
from .channel import ChannelConfig
from .constants import GRAVITY_MPS2
from .controllers import Mode, controller_config
from .controllers.acc import CommercialACCConfig
from .controllers.cacc import CACCAddOnsConfig, braking_distance_m, friction_scale, modified_time_gap_s
from .errors import CaccError, ConfigError
from .plants import LagPlantConfig
from .result import Result
from .scenario import VEHICLE_LENGTH_M
from .simulation import simulate

PAPER_RMS_LAST_CAR_MPS2 = {
    **{(f"oscillation_T{T:g}", "acc", 1.1): v for T, v in paper.PAPER_ACC_RMS_MPS2.items()},
    **{(f"oscillation_T{T:g}", "cacc", 0.6): v for T, v in paper.PAPER_CACC_RMS_MPS2.items()},
}
"""RMS acceleration of the 8th car in [130, 210] s, paper tables RMS_oscill1 and its T = 20 s twin."""

CONTROLLERS: tuple[tuple[str, str, float, dict[str, Any]], ...] = (
    ("acc", "acc", 1.1, {}),
    ("acc", "acc", 0.6, {}),
    ("cacc", "cacc", 0.6, {}),
    ("cacc_h_mod_gains", "cacc_h_mod_gains", 0.6, {}),
    ("ploeg", "ploeg", 0.6, {}),
)
"""(label, registered controller, time gap [s], other config fields) of every run. ``cacc`` is
the CACC with h_mod in the desired distance only, ``cacc_h_mod_gains`` the reading with h_mod
also in the Winner gains (:mod:`cacc_mpc.controllers.cacc`)."""

BRAKING_VARIANTS: tuple[tuple[str, str, float, dict[str, Any]], ...] = (
    ("acc_spacing_to_parabolic", "acc_spacing_to_parabolic", 1.1, {}),
    ("acc_spacing_to_parabolic", "acc_spacing_to_parabolic", 0.6, {}),
    ("cacc_spacing_to_parabolic", "cacc_spacing_to_parabolic", 0.6, {}),
)
"""Run in the braking runs only: spacing control hands over to the parabolic manoeuvre when
R − R_line < −30 m (:mod:`cacc_mpc.controllers.acc`). The oscillations never come near that
tolerance (the report measures how near), so there they equal ``acc`` and ``cacc``."""

COMPARED: tuple[tuple[str, str, float, dict[str, Any]], ...] = (
    ("mpc", "mpc", 0.6, {}),
    ("ctg", "ctg", 1.1, {}),
)
"""The laws the main job (``cacc-mpc reproduce``) runs beside :data:`CONTROLLERS`: the MPC at
the CACC's h = 0.6 s and the CTG law at the ACC's h = 1.1 s. The paper has neither, so the
report (:func:`write_report`) leaves them out."""


def paper_scenario(run_name: str, controller: Any, time_gap_s: float | None = None, **fields: Any) -> Any:
    """The scenario of the paper's run ``run_name`` (:data:`cacc_mpc.paper.PAPER_RUNS`) for
    ``controller``; ``fields`` as the scenario factories take them (``duration_s``, ``plant``)."""
    if run_name not in paper.PAPER_RUNS:
        raise ConfigError(f"run must be one of {', '.join(paper.PAPER_RUNS)}, got {run_name!r}")
    spec = paper.PAPER_RUNS[run_name]
    if spec.period_s is None:  # a braking run
        return scenarios.paper_braking(spec.mu, controller, time_gap_s, **fields)
    return scenarios.paper_oscillation(spec.period_s, controller, time_gap_s, **fields)


RUNS = {name: (lambda c, h, _name=name: paper_scenario(_name, c, h)) for name in paper.PAPER_RUNS}
"""run name → (controller config, time gap) → scenario, for each of the paper's runs."""

BRAKING_WINDOW_S = (scenarios.BRAKING_START_S - 5.0, 200.0)
"""Window of the braking figures: from just before the leader brakes to the end [s]."""
STEADY_OSCILLATION_WINDOW_S = (210.0, 290.0)
"""An 80 s window of the oscillation in steady state (the last car's transient is over)."""
GAIN_WINDOW_S = (scenarios.OSCILLATION_WINDOW_S[0], 300.0)
"""Window of the string gains of the oscillation runs [s]: from the leader's first swing to the end."""
REACTION_THRESHOLD_MPS2 = 1.0
"""A car has reacted to the leader's braking once it decelerates beyond this [m/s²]."""

GAIN_CHECK_CASES: tuple[tuple[str, float, float], ...] = (
    ("ctg", 0.8, 40.0),
    ("ctg", 0.8, 20.0),
    ("ctg", 1.2, 10.0),
    ("acc", 0.6, 10.0),
    ("acc", 1.1, 20.0),
)
"""(controller, time gap [s], period [s]) of the analytic-against-simulated |Γ(jω)| check."""
CTG_BAND_TIME_GAP_S = 0.8
"""Time gap [s] of the CTG law whose amplifying band the report shows (below 2τ = 1 s)."""

REPORT_TEMPLATE = Path(__file__).resolve().parent.parent / "docs" / "templates" / "paper_reproduction.md"
"""The report's prose with ``${name}`` placeholders (in a source checkout)."""


class ReportClaimError(CaccError, RuntimeError):
    """A qualitative statement of the report's template does not hold for the runs."""


@dataclass(frozen=True)
class Run:
    """One run of the comparison and its result."""

    run: str
    controller: str
    time_gap_s: float
    result: Result


def controllers_for(
    run_name: str, extra: tuple[tuple[str, str, float, dict[str, Any]], ...] = ()
) -> tuple[tuple[str, str, float, dict[str, Any]], ...]:
    """The (label, controller, time gap, fields) run in ``run_name``, then ``extra``."""
    return CONTROLLERS + (BRAKING_VARIANTS if run_name.startswith("braking") else ()) + tuple(extra)


Job = tuple[str, str, str, float, dict[str, Any], dict[str, Any]]
"""(run name, label, registered controller, time gap [s], config fields, scenario fields)."""


def _simulate_job(job: Job) -> Run:
    run_name, label, name, h, config_fields, scenario_fields = job
    config = controller_config(name, time_gap_s=h, **config_fields)
    return Run(run_name, label, h, simulate(paper_scenario(run_name, config, None, **scenario_fields)))


def run_jobs(jobs: list[Job], progress: Callable[[str], None] | None = None, workers: int = 1) -> list[Run]:
    """Simulate ``jobs`` and return their runs in the same order.

    ``workers`` > 1 runs them in as many processes (the runs are deterministic: the results
    are the same). ``progress``, if given, is called with one line per run ("[3/26]
    braking_mu0.8 cacc h=0.6 s"), before it starts when serial and when it ends with processes.
    """
    say = progress or (lambda line: None)
    if workers <= 1:
        runs = []
        for i, job in enumerate(jobs, start=1):
            say(f"[{i}/{len(jobs)}] {job[0]} {job[1]} h={job[3]} s")
            runs.append(_simulate_job(job))
        return runs
    from concurrent.futures import ProcessPoolExecutor, as_completed

    done: dict[int, Run] = {}
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(_simulate_job, job): k for k, job in enumerate(jobs)}
        for n, future in enumerate(as_completed(futures), start=1):
            k = futures[future]
            done[k] = future.result()
            say(f"[{n}/{len(jobs)}] done {jobs[k][0]} {jobs[k][1]} h={jobs[k][3]} s")
    return [done[k] for k in range(len(jobs))]


def comparison_jobs(
    extra: tuple[tuple[str, str, float, dict[str, Any]], ...] = (),
    run_names: Iterable[str] | None = None,
    **scenario_fields: Any,
) -> list[Job]:
    """The jobs of :func:`run_all`: every run of ``run_names`` (all of :data:`RUNS` if None)
    with :func:`controllers_for` it and ``extra``, each scenario with ``scenario_fields``."""
    names = list(RUNS if run_names is None else run_names)
    return [(r, *spec, dict(scenario_fields)) for r in names for spec in controllers_for(r, extra)]


def run_all(
    progress: Callable[[str], None] | None = None,
    *,
    extra: tuple[tuple[str, str, float, dict[str, Any]], ...] = (),
    run_names: Iterable[str] | None = None,
    workers: int = 1,
    **scenario_fields: Any,
) -> list[Run]:
    """Simulate every (run, controller, time gap) of the comparison, in that order.

    ``extra``: further (label, controller, h, fields) run in every run (e.g. :data:`COMPARED`);
    ``run_names``: a subset of :data:`RUNS`; ``scenario_fields`` go to every scenario (e.g.
    ``plant="detailed"``, ``duration_s`` for a short check); ``progress`` and ``workers`` as
    in :func:`run_jobs`.
    """
    return run_jobs(comparison_jobs(extra, run_names, **scenario_fields), progress, workers)


def is_reference(controller: str, time_gap_s: float) -> bool:
    """A (label, time gap) of the paper's controllers (:data:`CONTROLLERS`, :data:`BRAKING_VARIANTS`)."""
    return any((controller, time_gap_s) == (c[0], c[2]) for c in CONTROLLERS + BRAKING_VARIANTS)


# --------------------------------------------------------------------------- tables


def _is_oscillation(run: Run) -> bool:
    return run.run.startswith("oscillation")


def _window(run: Run) -> tuple[float, float]:
    return scenarios.OSCILLATION_WINDOW_S if _is_oscillation(run) else BRAKING_WINDOW_S


def collision_text(result: Result) -> str:
    """ "car 1 hits car 0 at 154.11 s at 4.07 m/s" for each collision ("; "-joined), "" if none."""
    table = metrics.collision_table(result)
    return "; ".join(
        f"car {int(c.follower)} hits car {int(c.leader_index)} at {c.time_s:.2f} s at {c.impact_speed_mps:.2f} m/s"
        for c in table.itertuples()
    )


def reaction_time_s(result: Result, car: int, threshold_mps2: float = REACTION_THRESHOLD_MPS2) -> float:
    """Time from the leader's braking until ``car`` first decelerates beyond ``threshold_mps2`` [s]."""
    after = result.time_s >= scenarios.BRAKING_START_S
    braking = np.flatnonzero(after & (result.accel_mps2[car] < -threshold_mps2))
    return float(result.time_s[braking[0]] - scenarios.BRAKING_START_S) if braking.size else math.nan


def line_deviation_m(result: Result) -> np.ndarray:
    """R − R_line [m] of each vehicle (vehicle × step) from the ACC's recorded switching line;
    all NaN for controllers that do not record ``switching_line_range_m``."""
    if "switching_line_range_m" not in result.diagnostics:
        return np.full(result.gap_m.shape, math.nan)
    return result.gap_m - result["switching_line_range_m"]


def _nanmin(x: np.ndarray) -> float:
    x = x[np.isfinite(x)]
    return float(x.min()) if x.size else math.nan


def _row(run: Run) -> dict[str, object]:
    res = run.result
    oscillation = _is_oscillation(run)
    window = _window(run)
    row: dict[str, object] = {
        "run": run.run,
        "controller": run.controller,
        "time_gap_s": run.time_gap_s,
        "complete": not res.collided,
        "outcome": collision_text(res) or "complete",
        "paper_rms_accel_last_mps2": PAPER_RMS_LAST_CAR_MPS2.get((run.run, run.controller, run.time_gap_s), math.nan),
    }
    figures = [
        "rms_accel_last_mps2",
        "rms_accel_last_steady_mps2",
        "rms_jerk_last_mps3",
        "min_gap_worst_m",
        "min_gap_worst_car",
        "max_decel_worst_mps2",
        "max_decel_worst_car",
        "min_spacing_error_worst_m",
        "min_spacing_error_worst_car",
        "min_gap_last_m",
        "max_decel_last_mps2",
        "min_spacing_error_last_m",
        "min_accel_cmd_first_mps2",
        "min_line_deviation_first_m",
        "brake_reaction_last_s",
        "max_string_gain_l2",
        "max_string_gain_car",
        "string_gain_last_l2",
    ]
    if res.collided:
        row.update(dict.fromkeys(figures, math.nan))
    else:
        table = metrics.summarize(res, window_s=window)
        last = table.iloc[-1]
        gains = metrics.string_gain(res, window_s=GAIN_WINDOW_S if oscillation else BRAKING_WINDOW_S)
        mask = res.window_mask(window)
        gap_car, gap = metrics.worst_follower(table, "min_gap_m")
        decel_car, decel = metrics.worst_follower(table, "max_decel_mps2", largest=True)
        error_car, error = metrics.worst_follower(table, "min_spacing_error_m")
        steady = metrics.summarize(res, window_s=STEADY_OSCILLATION_WINDOW_S) if oscillation else None
        row.update(
            {
                "rms_accel_last_mps2": float(last["rms_accel_mps2"]),
                "rms_accel_last_steady_mps2": float(steady["rms_accel_mps2"].iloc[-1])
                if steady is not None
                else math.nan,
                "rms_jerk_last_mps3": float(last["rms_jerk_mps3"]),
                "min_gap_worst_m": gap,
                "min_gap_worst_car": gap_car,
                "max_decel_worst_mps2": decel,
                "max_decel_worst_car": decel_car,
                "min_spacing_error_worst_m": error,
                "min_spacing_error_worst_car": error_car,
                "min_gap_last_m": float(last["min_gap_m"]),
                "max_decel_last_mps2": float(last["max_decel_mps2"]),
                "min_spacing_error_last_m": float(last["min_spacing_error_m"]),
                "min_accel_cmd_first_mps2": _nanmin(res.accel_cmd_mps2[1, mask]),
                "min_line_deviation_first_m": _nanmin(line_deviation_m(res)[1, mask]),
                "brake_reaction_last_s": math.nan if oscillation else reaction_time_s(res, res.n_vehicles - 1),
                "max_string_gain_l2": float(np.nanmax(gains)),
                "max_string_gain_car": int(np.nanargmax(gains)) + 1,
                "string_gain_last_l2": float(gains[-1]),
            }
        )
    row["wall_time_s"] = res.wall_time_s
    return row


def reproduction_table(runs: list[Run] | None = None) -> pd.DataFrame:
    """One row per (run, controller, time gap).

    The last car's RMS acceleration (the paper's figure; ``paper_rms_accel_last_mps2`` is the
    published value where the paper gives one; ``..._steady`` in [210, 290] s) and jerk; the
    worst follower's minimum gap, largest deceleration and minimum spacing error with the
    car (``*_worst_car``, car 1 follows the leader); the last car's too (``*_last``); the
    first follower's minimum command and minimum R − R_line; the last car's brake reaction;
    the L2 string gains (largest, with its car, and the last car's). Windows: [130, 210] s
    for the oscillations' RMS, [130, 300] s for their string gains, [145, 200] s for the
    braking runs. ``outcome`` is "complete" or the collision; a collided run has no figures.
    """
    return pd.DataFrame([_row(r) for r in (run_all() if runs is None else runs)])


def follower_table(runs: list[Run]) -> pd.DataFrame:
    """One row per (run, controller, time gap, follower car): safety and comfort of each car.

    Columns ``car, min_gap_m, max_decel_mps2, min_spacing_error_m, brake_reaction_s`` (braking
    runs), ``rms_accel_mps2, string_gain_l2, outcome``; windows as in
    :func:`reproduction_table`. In a run cut short by a collision the figures are NaN and the
    outcome names the collision.
    """
    rows = []
    for run in runs:
        res = run.result
        collided = {c.follower: c for c in res.collisions}
        table = None if res.collided else metrics.summarize(res, window_s=_window(run))
        gains = None
        if not res.collided:
            gains = metrics.string_gain(res, window_s=GAIN_WINDOW_S if _is_oscillation(run) else BRAKING_WINDOW_S)
        for car in range(1, res.n_vehicles):
            row: dict[str, object] = {
                "run": run.run,
                "controller": run.controller,
                "time_gap_s": run.time_gap_s,
                "car": car,
            }
            if table is None or gains is None:
                row.update(
                    dict.fromkeys(
                        (
                            "min_gap_m",
                            "max_decel_mps2",
                            "min_spacing_error_m",
                            "brake_reaction_s",
                            "rms_accel_mps2",
                            "string_gain_l2",
                        ),
                        math.nan,
                    )
                )
                if car in collided:
                    c = collided[car]
                    speed = metrics.impact_speed_mps(res, c)
                    row["outcome"] = f"hits car {c.leader_index} at {c.time_s:.2f} s at {speed:.2f} m/s"
                else:
                    row["outcome"] = f"run stopped at {res.collisions[0].time_s:.2f} s"
            else:
                row.update(
                    {
                        "min_gap_m": float(table.loc[car, "min_gap_m"]),
                        "max_decel_mps2": float(table.loc[car, "max_decel_mps2"]),
                        "min_spacing_error_m": float(table.loc[car, "min_spacing_error_m"]),
                        "brake_reaction_s": math.nan if _is_oscillation(run) else reaction_time_s(res, car),
                        "rms_accel_mps2": float(table.loc[car, "rms_accel_mps2"]),
                        "string_gain_l2": float(gains[car - 1]),
                        "outcome": "complete",
                    }
                )
            rows.append(row)
    return pd.DataFrame(rows)


def markdown_rows(header: list[str], rows: list[list[object]]) -> str:
    """A GitHub Markdown table of ``rows`` under ``header``, each cell as ``str`` gives it."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(x) for x in row) + " |" for row in rows]
    return "\n".join(lines)


def markdown_table(table: pd.DataFrame) -> str:
    """The table as GitHub Markdown: floats with 4 significant digits, NaN as "–"."""
    cols = list(table.columns)

    def cell(v: object) -> str:
        if isinstance(v, float | np.floating):
            return f"{v:.4g}" if math.isfinite(v) else "–"
        return str(v)

    return markdown_rows(cols, [[cell(row[c]) for c in cols] for _, row in table.iterrows()])


def _pick(table: pd.DataFrame, run: str, controller: str, column: str, time_gap_s: float | None = None) -> Any:
    rows = table[(table["run"] == run) & (table["controller"] == controller)]
    if time_gap_s is not None:
        rows = rows[rows["time_gap_s"] == time_gap_s]
    if len(rows) != 1:
        raise KeyError(f"no unique row for {run}, {controller}, h={time_gap_s}")
    return rows[column].iloc[0]


def stability_table(lag_s: float = 0.5, delays_s: tuple[float, ...] = (0.0, 0.02, 0.1)) -> pd.DataFrame:
    """Minimum string-stable time gap [s] of the linear laws at ``lag_s`` and each delay."""
    from .stability import min_stable_time_gap

    rows = []
    for name in ("ctg", "acc", "ploeg"):
        row: dict[str, object] = {"law": {"acc": "acc (Winner spacing law)"}.get(name, name)}
        for theta in delays_s:
            row[f"min_h_s_theta_{round(theta * 1000)}ms"] = min_stable_time_gap(name, lag_s, theta)
        rows.append(row)
    return pd.DataFrame(rows)


def simulated_string_gain(controller: str, time_gap_s: float, period_s: float) -> tuple[float, Result]:
    """Amplitude ratio of the acceleration of cars 3 and 2 at the leader's frequency [–].

    A 4-car :func:`~cacc_mpc.scenarios.paper_oscillation` run of 12 periods after the start
    at 130 s; the first 5 periods are left to the transient, the ratio is taken over the
    remaining whole periods (:func:`metrics.harmonic_amplitude`). Cars 2 and 3 both follow a
    lag-plant car, as the analytic Γ assumes. Returns the ratio and the run.
    """
    sc = scenarios.paper_oscillation(
        period_s=period_s, controller=controller, time_gap_s=time_gap_s, n_vehicles=4, duration_s=130.0 + 12 * period_s
    )
    result = simulate(sc)
    omega = 2.0 * math.pi / period_s
    keep = result.time_s >= 130.0 + 5 * period_s
    t = result.time_s[keep][:-1]
    ratio = abs(metrics.harmonic_amplitude(result.accel_mps2[3, keep][:-1], t, omega)) / abs(
        metrics.harmonic_amplitude(result.accel_mps2[2, keep][:-1], t, omega)
    )
    return ratio, result


def gain_check_table(cases: Iterable[tuple[str, float, float]] = GAIN_CHECK_CASES, lag_s: float = 0.5) -> pd.DataFrame:
    """Analytic |Γ(jω)| against :func:`simulated_string_gain` for each (controller, h, T)."""
    from .stability import frequency_response

    rows = []
    for controller, h, period in cases:
        measured, _ = simulated_string_gain(controller, h, period)
        omega = 2.0 * math.pi / period
        config = controller_config(controller, time_gap_s=h)
        analytic = float(abs(frequency_response(config, lag_s, 0.0, np.array([omega]))[0]))
        rows.append(
            {
                "controller": controller,
                "time_gap_s": h,
                "period_s": period,
                "omega_rps": omega,
                "analytic_gain": analytic,
                "simulated_gain": measured,
                "deviation_pct": 100.0 * (measured / analytic - 1.0),
            }
        )
    return pd.DataFrame(rows)


def amplifying_band_rps(controller: str, time_gap_s: float, lag_s: float = 0.5) -> tuple[float, float]:
    """(ω_low, ω_high) [rad/s] where |Γ(jω)| > 1, on a log grid of 0.02 % spacing (NaN if none)."""
    from .stability import frequency_response

    omega = np.geomspace(1e-3, 1e2, 50001)
    gain = np.abs(frequency_response(controller_config(controller, time_gap_s=time_gap_s), lag_s, 0.0, omega))
    above = np.flatnonzero(gain > 1.0 + 1e-9)
    if not above.size:
        return math.nan, math.nan
    return float(omega[above[0]]), float(omega[above[-1]])


# --------------------------------------------------------------------------- figures

_STYLES: dict[tuple[str, float], tuple[str, str]] = {
    ("acc", 1.1): ("C0", "-"),
    ("acc", 0.6): ("C1", "-"),
    ("cacc", 0.6): ("C2", "-"),
    ("cacc_h_mod_gains", 0.6): ("C3", "-"),
    ("ploeg", 0.6): ("C4", "-"),
    ("acc_spacing_to_parabolic", 1.1): ("C0", "--"),
    ("acc_spacing_to_parabolic", 0.6): ("C1", "--"),
    ("cacc_spacing_to_parabolic", 0.6): ("C2", "--"),
}
SAME_TRACE_FRACTION = 0.05
"""Runs whose plotted accelerations differ everywhere by less than this fraction of the
largest |a| in the plot share one line (narrower than the line width at the figure's scale)."""


def _groups(runs: list[Run], car: int, keep: np.ndarray) -> list[tuple[list[Run], float]]:
    """Runs grouped by coinciding traces of ``car``, each with the largest difference in it [m/s²]."""
    peak = max(float(np.nanmax(np.abs(r.result.accel_mps2[car, keep]))) for r in runs)
    groups: list[list[Run]] = []
    for r in runs:
        for members in groups:
            diff = float(np.nanmax(np.abs(members[0].result.accel_mps2[car, keep] - r.result.accel_mps2[car, keep])))
            if r.result.collided == members[0].result.collided and diff < SAME_TRACE_FRACTION * peak:
                members.append(r)
                break
        else:
            groups.append([r])
    out = []
    for members in groups:
        ref = members[0].result.accel_mps2[car, keep]
        spread = max(float(np.nanmax(np.abs(m.result.accel_mps2[car, keep] - ref))) for m in members)
        out.append((members, spread))
    return out


def _label(members: list[Run], spread: float) -> str:
    names = ", ".join(f"{m.controller} h={m.time_gap_s} s" for m in members)
    if len(members) > 1:
        names += f" (one line: they differ by at most {spread:.3f} m/s²)"
    hits = collision_text(members[0].result)
    return names + (f" — {hits}" if hits else "")


def _style(run: Run) -> tuple[str, str]:
    return _STYLES.get((run.controller, run.time_gap_s), ("C7", ":"))


def save_figures(runs: list[Run], out: Path) -> list[Path]:
    """One PNG per run name: acceleration and gap of the cars that matter, each run's window.

    Oscillations: the last car (the paper's figure), with controllers whose traces coincide
    drawn as one line (the legend says so). Braking: both followers. The legend sits below
    the axes; a cross marks a collision. Returns the paths.
    """
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for run_name in RUNS:
        chosen = [r for r in runs if r.run == run_name]
        if not chosen:
            continue
        oscillation = run_name.startswith("oscillation")
        window = scenarios.OSCILLATION_WINDOW_S if oscillation else BRAKING_WINDOW_S
        n = chosen[0].result.n_vehicles
        cars = [n - 1] if oscillation else list(range(1, n))
        fig, axes = plt.subplots(2, len(cars), figsize=(9 * len(cars) ** 0.5 + 3, 7), sharex=True, squeeze=False)
        handles, labels = [], []
        for col, car in enumerate(cars):
            res0 = chosen[0].result
            keep = (res0.time_s >= window[0]) & (res0.time_s <= window[1])
            groups = _groups(chosen, car, keep) if oscillation else [([r], 0.0) for r in chosen]
            for members, spread in groups:
                res = members[0].result
                color, ls = _style(members[0])
                (line,) = axes[0, col].plot(res.time_s[keep], res.accel_mps2[car, keep], color=color, ls=ls, lw=1.0)
                axes[1, col].plot(res.time_s[keep], res.gap_m[car, keep], color=color, ls=ls, lw=1.0)
                for c in (c for c in res.collisions if c.follower == car):
                    axes[1, col].plot([c.time_s], [0.0], "x", color=color, ms=10, mew=2)
                if col == 0:
                    handles.append(line)
                    labels.append(_label(members, spread))
            role = f"car {car}, the last" if oscillation else {1: "car 1 (Preceding)", 2: "car 2 (Ego)"}.get(car)
            axes[0, col].set_title(role or f"car {car}", fontsize="medium")
            axes[0, col].set_ylabel("acceleration [m/s²]")
            axes[1, col].set_ylabel("gap to the car ahead [m]")
            axes[1, col].set_xlabel("time [s]")
            for ax in axes[:, col]:
                ax.grid(True, alpha=0.3)
        if oscillation:
            period = run_name.removeprefix("oscillation_T")
            title = (
                f"Oscillation of the leader, T = {period} s: the last car of {n} "
                f"(growth along the string shows here), window {window[0]:g}–{window[1]:g} s"
            )
        else:
            mu = run_name.removeprefix("braking_mu")
            title = (
                f"Hard braking of the leader at {scenarios.BRAKING_START_S:g} s, μ = {mu}: both followers; "
                "dashed = spacing → parabolic handover, × = collision"
            )
        fig.suptitle(title, fontsize="medium")
        fig.legend(handles, labels, loc="lower center", ncol=2, fontsize="small", frameon=False)
        rows_of_legend = math.ceil(len(labels) / 2)
        fig.tight_layout(rect=(0.0, 0.035 * rows_of_legend + 0.02, 1.0, 1.0))
        path = out / f"{run_name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


# --------------------------------------------------------------------------- report


def _find(runs: list[Run], run: str, controller: str, time_gap_s: float) -> Run:
    for r in runs:
        if (r.run, r.controller, r.time_gap_s) == (run, controller, time_gap_s):
            return r
    raise KeyError(f"no run {run}, {controller}, h={time_gap_s}")


def _f(value: float, digits: int = 3) -> str:
    return f"{value:.{digits}f}" if math.isfinite(value) else "–"


def _stability_markdown(table: pd.DataFrame, floor_s: float) -> str:
    shown = table.copy()
    for col in shown.columns[1:]:
        shown[col] = [f"≤ {floor_s:g}" if v <= floor_s else f"{v:.4g}" for v in shown[col]]
    return markdown_table(shown)


def report_extras(lag_s: float = 0.5, progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """The runs and tables the report needs besides the comparison: ``stability``
    (:func:`stability_table`), ``gain_check`` (:func:`gain_check_table`) and ``ctg_runs``
    (8-car CTG oscillations at h = :data:`CTG_BAND_TIME_GAP_S`, T = 40 and 20 s)."""
    say = progress or (lambda line: None)
    say("report: minimum string-stable time gaps")
    stab = stability_table(lag_s)
    say(f"report: analytic against simulated |Γ(jω)| ({len(GAIN_CHECK_CASES)} short runs)")
    check = gain_check_table(lag_s=lag_s)
    say(f"report: CTG at h = {CTG_BAND_TIME_GAP_S:g} s, T = 40 and 20 s")
    ctg_runs = {T: simulate(scenarios.paper_oscillation(T, "ctg", CTG_BAND_TIME_GAP_S)) for T in (40.0, 20.0)}
    return {"stability": stab, "gain_check": check, "ctg_runs": ctg_runs}


class _Facts:
    """What the report's sections read: the tables, the runs, and the values and claims so far."""

    def __init__(self, table: pd.DataFrame, followers: pd.DataFrame, runs: list[Run], extras: dict[str, Any]):
        self.table, self.followers, self.runs, self.extras = table, followers, runs, extras
        self.values: dict[str, str] = {}
        self.failed: list[str] = []

    def row(self, run: str, controller: str, column: str, time_gap_s: float) -> Any:
        return _pick(self.table, run, controller, column, time_gap_s)

    def car(self, run: str, controller: str, time_gap_s: float, car: int, column: str) -> Any:
        f = self.followers
        rows = f[(f["run"] == run) & (f["controller"] == controller) & (f["time_gap_s"] == time_gap_s)]
        return rows[rows["car"] == car][column].iloc[0]

    def result(self, run: str, controller: str, time_gap_s: float) -> Result:
        return _find(self.runs, run, controller, time_gap_s).result

    def claim(self, holds: bool, statement: str) -> None:
        if not holds:
            self.failed.append(statement)


def _outcome(result: Result) -> str:
    return collision_text(result) or "no collision"


def _settings(f: _Facts) -> None:
    channel, plant = ChannelConfig(), LagPlantConfig()
    first = f.runs[0].result
    tol = CommercialACCConfig().tol_linear_parabolic_m
    f.values.update(
        lag_s=f"{plant.lag_s:g}",
        two_tau_s=f"{2 * plant.lag_s:g}",
        rate_hz=f"{1.0 / first.step_s:.0f}",
        latency_mean_ms=f"{1000 * channel.latency_mean_s:g}",
        latency_std_ms=f"{1000 * channel.latency_std_s:g}",
        latency_min_ms=f"{1000 * channel.latency_min_s:g}",
        latency_max_ms=f"{1000 * channel.latency_max_s:g}",
        loss_pct=f"{100 * channel.loss_probability:g}",
        broadcast_hz=f"{1.0 / channel.broadcast_period_s:g}",
        broadcast_hold_ms=f"{1000 * channel.broadcast_period_s / 2:g}",
        seed=str(first.metadata.get("seed", "")),
        osc_cars=str(f.result("oscillation_T40", "acc", 1.1).n_vehicles),
        tol_parabolic_m=f"{tol:g}",
        reaction_threshold=f"{REACTION_THRESHOLD_MPS2:g}",
    )
    devs = [_nanmin(line_deviation_m(r.result)[1:]) for r in f.runs if _is_oscillation(r)]
    closest = min(d for d in devs if math.isfinite(d))
    f.values["osc_min_line_deviation_m"] = _f(closest, 1)
    f.claim(closest > tol, "the oscillations stay above the handover tolerance")


def _tables(f: _Facts) -> None:
    t, fol = f.table, f.followers
    osc = t[t["run"].str.startswith("oscillation")]
    brk = t[t["run"].str.startswith("braking")]
    brk_cars = fol[fol["run"].str.startswith("braking")]
    key = ["run", "controller", "time_gap_s"]
    f.values["oscillation_table"] = markdown_table(
        osc[
            [
                *key,
                "rms_accel_last_mps2",
                "paper_rms_accel_last_mps2",
                "rms_accel_last_steady_mps2",
                "rms_jerk_last_mps3",
                "min_gap_worst_m",
                "min_gap_worst_car",
                "max_string_gain_l2",
                "max_string_gain_car",
                "string_gain_last_l2",
            ]
        ]
    )
    f.values["braking_followers_table"] = markdown_table(
        brk_cars[[*key, "car", "min_gap_m", "max_decel_mps2", "min_spacing_error_m", "brake_reaction_s", "outcome"]]
    )
    f.values["braking_table"] = markdown_table(
        brk[
            [
                *key,
                "rms_accel_last_mps2",
                "rms_jerk_last_mps3",
                "max_string_gain_l2",
                "min_line_deviation_first_m",
                "min_accel_cmd_first_mps2",
                "outcome",
            ]
        ]
    )


def _stability(f: _Facts, lag_s: float) -> None:
    from .stability import DEFAULT_TIME_GAP_BOUNDS_S, peak_string_gain

    floor = DEFAULT_TIME_GAP_BOUNDS_S[0]
    stab, check = f.extras["stability"], f.extras["gain_check"]
    peak11 = peak_string_gain(controller_config("acc", time_gap_s=1.1), lag_s, 0.0)
    peak06 = peak_string_gain(controller_config("acc", time_gap_s=0.6), lag_s, 0.0)
    ploeg = stab[stab["law"] == "ploeg"]
    speed = 25.0  # 90 km/h, the braking run's cruise
    tfc11 = float(metrics.traffic_flow_capacity(speed, 1.1))
    tfc06 = float(metrics.traffic_flow_capacity(speed, 0.6))
    f.values.update(
        stability_table=_stability_markdown(stab, floor),
        h_floor_s=f"{floor:g}",
        gain_check_table=markdown_table(check),
        gain_check_max_dev_pct=f"{float(np.abs(check['deviation_pct']).max()):.2f}",
        gain_check_cases=str(len(check)),
        peak_winner_11=f"{peak11:.4f}",
        peak_winner_06=f"{peak06:.4f}",
        peak_winner_11_short=f"{peak11:.3f}",
        peak_winner_06_short=f"{peak06:.3f}",
        ploeg_min_h_20ms=f"{float(ploeg['min_h_s_theta_20ms'].iloc[0]):.3f}",
        ploeg_min_h_100ms=f"{float(ploeg['min_h_s_theta_100ms'].iloc[0]):.3f}",
        tfc_speed_kmh=f"{3.6 * speed:g}",
        car_length_m=f"{VEHICLE_LENGTH_M:g}",
        tfc_11=f"{tfc11:.0f}",
        tfc_06=f"{tfc06:.0f}",
        tfc_gain_pct=f"{100 * (tfc06 / tfc11 - 1):.0f}",
    )
    f.claim(peak11 <= 1.0 + 1e-6 < peak06, "the Winner law is string stable at h = 1.1 s and not at 0.6 s")
    # the CTG band
    lo, hi = amplifying_band_rps("ctg", CTG_BAND_TIME_GAP_S, lag_s)
    gains = {T: metrics.string_gain(res, window_s=GAIN_WINDOW_S) for T, res in f.extras["ctg_runs"].items()}
    w20, w40 = 2 * math.pi / 20, 2 * math.pi / 40
    f.values.update(
        ctg_h_s=f"{CTG_BAND_TIME_GAP_S:g}",
        ctg_lambda=f"{getattr(controller_config('ctg'), 'gain_lambda_1ps', math.nan):g}",
        band_lo=f"{lo:.2f}",
        band_hi=f"{hi:.2f}",
        omega_T20=f"{w20:.3f}",
        omega_T40=f"{w40:.3f}",
        ctg20_gain_min=f"{float(gains[20.0].min()):.4f}",
        ctg20_gain_max=f"{float(gains[20.0].max()):.4f}",
        ctg40_gain_max=f"{float(gains[40.0].max()):.4f}",
    )
    f.claim(lo < w20 < hi and not lo < w40 < hi, "T = 20 s lies inside the CTG band, T = 40 s outside")
    f.claim(float(gains[20.0].min()) > 1.0 > float(gains[40.0].max()), "CTG gains > 1 at T = 20 s, < 1 at 40 s")


def _oscillation_findings(f: _Facts) -> None:
    v = f.values
    periods = (40, 20)
    for T in periods:
        run = f"oscillation_T{T}"
        steady = float(f.row(run, "acc", "rms_accel_last_steady_mps2", 1.1))
        window = float(f.row(run, "acc", "rms_accel_last_mps2", 1.1))
        paper = PAPER_RMS_LAST_CAR_MPS2[(run, "acc", 1.1)]
        leader = metrics.summarize(f.result(run, "acc", 1.1), window_s=STEADY_OSCILLATION_WINDOW_S)
        v[f"acc_steady_T{T}"], v[f"acc_window_T{T}"] = _f(steady), _f(window)
        v[f"paper_acc_T{T}"] = f"{paper:.3f}"
        v[f"paper_cacc_T{T}"] = f"{PAPER_RMS_LAST_CAR_MPS2[(run, 'cacc', 0.6)]:.3f}"
        v[f"leader_rms_T{T}"] = f"{float(leader.loc[0, 'rms_accel_mps2']):.4f}"
        v[f"cacc_window_T{T}"] = _f(float(f.row(run, "cacc", "rms_accel_last_mps2", 0.6)))
        f.claim(abs(steady / paper - 1) < 0.05, f"the ACC's steady RMS is within 5 % of the paper's at T = {T} s")
        f.claim(window < steady, f"the paper's window gives less than the steady one at T = {T} s")
    v["paper_vs_leader_pct"] = (
        f"{100 * max(abs(float(v[f'paper_acc_T{T}']) / float(v[f'leader_rms_T{T}']) - 1) for T in periods):.0f}"
    )
    cacc = {T: float(f.row(f"oscillation_T{T}", "cacc", "rms_accel_last_mps2", 0.6)) for T in periods}
    acc06 = {T: float(f.row(f"oscillation_T{T}", "acc", "rms_accel_last_mps2", 0.6)) for T in periods}
    v["acc06_window_T20"] = _f(acc06[20])
    v["cacc_vs_acc06_pct"] = f"{100 * max(abs(cacc[T] / acc06[T] - 1) for T in periods):.2f}"
    # what the Add-Ons computed (the CACC's diagnostics)
    rmod_dev, ttc_peaks, dbrak_ratio, hmod_excess = 0.0, [], -math.inf, -math.inf
    h = CACCAddOnsConfig().time_gap_s
    for T in periods:
        res = f.result(f"oscillation_T{T}", "cacc", 0.6)
        mask = res.window_mask(GAIN_WINDOW_S)
        rdot, rmod = res.range_rate_mps[1:, mask], res["range_rate_mod_mps"][1:, mask]
        moving = np.abs(rdot) > 0.01
        rmod_dev = max(rmod_dev, float(np.nanmax(np.abs(rmod[moving] / rdot[moving] - 1.0))))
        ttc_peaks += [float(np.nanmax(row)) for row in res["ttc_inv_lead_1ps"][2:, mask]]
        ratio = res["braking_distance_m"][1:, mask] / res["desired_range_m"][1:, mask]
        dbrak_ratio = max(dbrak_ratio, float(np.nanmax(ratio)))
        hmod_excess = max(hmod_excess, float(np.nanmax(res["time_gap_mod_s"][1:, mask] - h)))
    ttc_lim_inv = 1.0 / CACCAddOnsConfig().ttc_lim_s
    gain20 = float(f.row("oscillation_T20", "cacc", "max_string_gain_l2", 0.6))
    v.update(
        rmod_dev_pct=f"{100 * rmod_dev:.1f}",
        ttc_peak_min=f"{min(ttc_peaks):.3f}",
        ttc_peak_max=f"{max(ttc_peaks):.3f}",
        ttc_lim_inv=f"{ttc_lim_inv:.3f}",
        dbrak_ratio_pct=f"{100 * dbrak_ratio:.0f}",
        cacc_gain_T20=_f(gain20),
    )
    f.claim(rmod_dev < 0.1, "Ṙ_mod stays within 10 % of Ṙ in the oscillations")
    f.claim(max(ttc_peaks) < ttc_lim_inv, "TTC⁻¹_E,L stays below TTC⁻¹_lim in the oscillations")
    f.claim(dbrak_ratio < 1.0 and hmod_excess <= 0.0, "d_brak < RH and h_mod = h in the oscillations")
    f.claim(gain20 > 1.0, "the CACC's measured string gain exceeds 1 at T = 20 s")
    # Ploeg
    rest = [float(f.car(f"oscillation_T{T}", "ploeg", 0.6, c, "string_gain_l2")) for T in periods for c in range(2, 8)]
    first = float(f.car("oscillation_T20", "ploeg", 0.6, 1, "string_gain_l2"))
    res = f.result("oscillation_T20", "ploeg", 0.6)
    age = res.msg_age_s[1:, res.window_mask(GAIN_WINDOW_S)]
    v.update(
        ploeg_gain_rest_max=f"{max(rest):.3f}",
        ploeg_gain_first=f"{first:.3f}",
        ploeg_age_ms=f"{1000 * float(np.nanmean(age)):.0f}",
    )
    f.claim(max(rest) < 1.0 < first, "Ploeg: gains < 1 behind the first follower, > 1 for the first")


def _braking_findings(f: _Facts) -> None:
    v = f.values
    dry, wet = "braking_mu0.8", "braking_mu0.5"
    # the two readings of h_mod
    mu = 0.5
    grip = mu * GRAVITY_MPS2
    a_min = max(CACCAddOnsConfig().accel_min_mps2, -grip)
    h_mod = modified_time_gap_s(0.6, braking_distance_m(25.0, -5.0, a_min, friction_scale(mu), 0.2), 2.0, 25.0)
    gains_wet, default_wet = f.result(wet, "cacc_h_mod_gains", 0.6), f.result(wet, "cacc", 0.6)
    window = default_wet.window_mask(BRAKING_WINDOW_S)
    worst_errors = [
        float(f.row(run, c, "min_spacing_error_worst_m", 0.6))
        for run in (dry, wet)
        for c in ("cacc", "cacc_h_mod_gains")
        if bool(f.row(run, c, "complete", 0.6))
    ]
    v.update(
        grip_limit_wet=f"{grip:.3f}",
        hmod_ref_s=f"{h_mod:.2f}",
        hmod_damping_factor=f"{h_mod / 0.6:.1f}",
        gains_wet_outcome=_outcome(gains_wet),
        default_wet_outcome=_outcome(default_wet),
        gains_wet_cmd_min=_f(_nanmin(gains_wet.accel_cmd_mps2[1, window])),
        default_wet_cmd_min=_f(_nanmin(default_wet.accel_cmd_mps2[1, window])),
        default_wet_gaps=" and ".join(f"{float(f.car(wet, 'cacc', 0.6, c, 'min_gap_m')):.2f} m" for c in (1, 2)),
        cacc_worst_spacing_error=_f(max(worst_errors), 2),
    )
    f.claim(gains_wet.collided and not default_wet.collided, "in the wet braking only h_mod in the gains collides")
    f.claim(max(worst_errors) < 0.0, "neither CACC reading keeps a positive spacing error")
    # every follower
    for c, h, key in (("cacc", 0.6, "cacc"), ("acc", 0.6, "acc06"), ("ploeg", 0.6, "ploeg"), ("acc", 1.1, "acc11")):
        for car in (1, 2):
            v[f"{key}_dry_gap_{car}"] = _f(float(f.car(dry, c, h, car, "min_gap_m")), 2)
    brk = f.table[f.table["run"].str.startswith("braking") & f.table["complete"].astype(bool)]
    v["n_first_worst"] = str(int((brk["min_gap_worst_car"] == 1).sum()))
    v["n_braking_complete"] = str(len(brk))
    # the spacing → parabolic handover
    tol = CommercialACCConfig().tol_linear_parabolic_m
    devs = [
        float(f.row(run, c, "min_line_deviation_first_m", h))
        for run in (dry, wet)
        for _, c, h, _ in CONTROLLERS
        if c != "ploeg" and bool(f.row(run, c, "complete", h))
    ]
    handover = f.result(dry, "acc_spacing_to_parabolic", 1.1)
    entry = np.flatnonzero((handover.time_s >= scenarios.BRAKING_START_S) & (handover.mode[1] == Mode.PARABOLIC))
    v.update(
        default_dev_min=_f(min(devs), 0),
        default_dev_max=_f(max(devs), 0),
        acc11_dev=_f(float(f.row(dry, "acc", "min_line_deviation_first_m", 1.1)), 0),
        handover_entry_s=_f(float(handover.time_s[entry[0]] - scenarios.BRAKING_START_S), 2) if entry.size else "–",
    )
    f.claim(max(devs) < tol, "every default run goes beyond the handover tolerance")
    f.claim(entry.size > 0, "the handover enters the parabola in the dry braking")
    for key, c, h in (("acc11", "acc", 1.1), ("acc06", "acc", 0.6), ("cacc", "cacc", 0.6)):
        variant = f"{c}_spacing_to_parabolic"
        for mu_key, run in (("dry", dry), ("wet", wet)):
            v[f"{key}_{mu_key}_gap"] = _f(float(f.row(run, c, "min_gap_worst_m", h)), 2)
            v[f"{key}_{mu_key}_gap_s2p"] = _f(float(f.row(run, variant, "min_gap_worst_m", h)), 2)
    v["acc11_dry_decel"] = _f(float(f.row(dry, "acc", "max_decel_worst_mps2", 1.1)), 2)
    v["acc11_dry_decel_s2p"] = _f(float(f.row(dry, "acc_spacing_to_parabolic", "max_decel_worst_mps2", 1.1)), 2)
    # the commercial ACC on the wet road
    same = np.array_equal(f.result(dry, "acc", 1.1).accel_mps2, f.result(wet, "acc", 1.1).accel_mps2, equal_nan=True)
    acc11_wet = float(f.row(wet, "acc", "max_decel_worst_mps2", 1.1))
    v["acc06_wet_decel"] = _f(float(f.row(wet, "acc", "max_decel_worst_mps2", 0.6)), 2)
    v["acc11_wet_decel_worst"] = _f(acc11_wet, 2)
    f.claim(
        bool(same) and acc11_wet < grip, "the ACC at h = 1.1 s stays below the wet grip, same run at μ = 0.8 and 0.5"
    )
    # brake reactions of the Ego
    for key, c, h in (("acc06", "acc", 0.6), ("cacc", "cacc", 0.6), ("ploeg", "ploeg", 0.6), ("acc11", "acc", 1.1)):
        v[f"react_{key}"] = _f(float(f.car(dry, c, h, 2, "brake_reaction_s")), 2)


def report_values(
    table: pd.DataFrame,
    followers: pd.DataFrame,
    runs: list[Run],
    extras: dict[str, Any] | None = None,
) -> dict[str, str]:
    """Every placeholder of the report template, computed from the runs and the code's settings.

    ``extras`` as returned by :func:`report_extras` (computed here if None). Raises
    :class:`ReportClaimError` if a statement of the template's prose does not hold.
    """
    lag_s = LagPlantConfig().lag_s
    facts = _Facts(table, followers, runs, report_extras(lag_s) if extras is None else extras)
    _settings(facts)
    _tables(facts)
    _stability(facts, lag_s)
    _oscillation_findings(facts)
    _braking_findings(facts)
    if facts.failed:
        raise ReportClaimError("the report's prose no longer holds: " + "; ".join(facts.failed))
    return facts.values


def write_report(
    table: pd.DataFrame,
    path: Path,
    runs: list[Run] | None = None,
    *,
    template_path: Path | None = None,
    extras: dict[str, Any] | None = None,
    progress: Callable[[str], None] | None = None,
) -> Path:
    """Write the Markdown report: the template filled with :func:`report_values`.

    ``runs`` are the runs behind ``table`` (run again if None); ``extras`` as from
    :func:`report_extras` (computed if None, with ``progress`` lines). The template is
    ``docs/templates/paper_reproduction.md`` of the source checkout unless
    ``template_path`` is given.
    """
    template_path = REPORT_TEMPLATE if template_path is None else Path(template_path)
    if not template_path.is_file():
        raise ConfigError(
            f"report template not found: {template_path} (it lives in docs/templates/ of a source checkout; "
            "pass its path)"
        )
    template = string.Template(template_path.read_text(encoding="utf-8"))
    check_template(template_path)
    # the report is about the paper's controllers: the main job's MPC and CTG rows stay out
    runs = run_all(progress) if runs is None else [r for r in runs if is_reference(r.controller, r.time_gap_s)]
    table = table[[is_reference(c, h) for c, h in zip(table["controller"], table["time_gap_s"], strict=True)]]
    extras = report_extras(LagPlantConfig().lag_s, progress) if extras is None else extras
    values = report_values(table, follower_table(runs), runs, extras)
    try:
        text = template.substitute(values)
    except KeyError as err:
        raise ConfigError(f"the report template {template_path} uses an unknown placeholder {err}") from None
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text, encoding="utf-8")
    return path


def template_placeholders(template_path: Path = REPORT_TEMPLATE) -> set[str]:
    """The ``${name}`` placeholders of a report template."""
    template = string.Template(Path(template_path).read_text(encoding="utf-8"))
    return {m.group("braced") or m.group("named") for m in template.pattern.finditer(template.template)} - {None}


def check_template(template_path: Path) -> set[str]:
    """The placeholders of the report template ``template_path``, checked before any run.

    Raises :class:`ConfigError` if the file cannot be read as UTF-8, if a ``$`` starts no
    valid placeholder (write ``$$`` for a dollar sign, as :class:`string.Template` wants),
    or if a placeholder is not one :func:`report_values` fills. The names it fills are
    those of the shipped template :data:`REPORT_TEMPLATE` (the report is tested against
    it); where that file is absent (an installed package) only the syntax is checked and an
    unknown name is found when the report is written.
    """
    template_path = Path(template_path)
    try:
        text = template_path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as err:
        raise ConfigError(f"the report template {str(template_path)!r} cannot be read: {err}") from None
    template = string.Template(text)
    names = set()
    for match in template.pattern.finditer(text):
        if match.group("invalid") is not None:
            line = text.count("\n", 0, match.start()) + 1
            snippet = text[match.start() : match.start() + 12].split("\n")[0]
            raise ConfigError(
                f"the report template {str(template_path)!r} has an invalid placeholder {snippet!r} on line {line} "
                "(placeholders are ${name}; write $$ for a dollar sign)"
            )
        names.add(match.group("braced") or match.group("named"))
    names.discard(None)
    if REPORT_TEMPLATE.is_file() and template_path.resolve() != REPORT_TEMPLATE:
        unknown = sorted(names - template_placeholders(REPORT_TEMPLATE))
        if unknown:
            raise ConfigError(
                f"the report template {str(template_path)!r} uses placeholders the report does not fill: "
                f"{', '.join(unknown)} (the names are those of {REPORT_TEMPLATE.name} in docs/templates/)"
            )
    return names
