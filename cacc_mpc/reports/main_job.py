"""The main job, ``cacc-mpc reproduce``: the paper's four runs with the MPC and the CTG law
beside the paper's controllers, the paper's figures and those it lacks, and one metrics table.

Runs (:data:`cacc_mpc.paper.PAPER_RUNS`): braking at μ = 0.8 and 0.5, oscillation T = 40 s
and 20 s, for the controllers of :data:`cacc_mpc.paper.CONTROLLERS` (ACC h = 1.1 s
and 0.6 s, both readings of the CACC with Add-Ons, Ploeg), the spacing → parabolic variants
in the brakings, and :data:`cacc_mpc.paper.COMPARED` (MPC h = 0.6 s, CTG h = 1.1 s),
all on the lag plant; the dry braking once more on the detailed plant for the pedals.

:func:`metrics_table` has one row per controller and run: the safety figures over every
follower and the whole run (the worst follower named), the last car's comfort in the paper's
window, and the paper's published value where it has one.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from .. import metrics, paper, plotting, scenarios
from ..constants import GRAVITY_MPS2, KMH_PER_MPS
from ..scenario import VEHICLE_LENGTH_M
from ..studies import paper_runs
from ..studies.paper_runs import Job, Run
from . import paper_reproduction
from .markdown import markdown_table

DETAILED_RUN = "braking_mu0.8"
"""The run repeated on the detailed plant for the pedal figure (it brakes hard)."""
SOLVE_TIME_BUDGET_S = 0.1
"""The MPC's sample period [s]: a step must be solved within it."""
FIGURES = (
    "braking_mu0.8.png",
    "braking_mu0.5.png",
    "oscillation_T40.png",
    "oscillation_T20.png",
    "pedals_detailed.png",
    "tfc.png",
    "rms_along_string.png",
    "acc_range_plane.png",
    "mpc_solve_time.png",
)
"""The figures :func:`save_figures` writes, one PNG each."""
TABLES = ("reproduction.csv", "followers.csv", "metrics.csv", "metrics.md")
"""The tables the main job writes (``cacc-mpc reproduce`` moves them into ``--out`` after the figures)."""
OUTPUTS = (*TABLES, *FIGURES)
"""Every file the main job writes into its output folder."""


@dataclass(frozen=True)
class MainJob:
    """The runs of the main job: ``runs`` on the lag plant, ``detailed`` on the detailed plant."""

    runs: list[Run]
    detailed: list[Run]


def _main_controllers() -> tuple[tuple[str, str, float, dict[str, Any]], ...]:
    return paper.CONTROLLERS + paper.COMPARED


def main_jobs(**scenario_fields: Any) -> tuple[list[Job], list[Job]]:
    """(jobs on the lag plant, jobs on the detailed plant) of the main job: every run of
    :data:`cacc_mpc.studies.paper_runs.RUNS` with its controllers and :data:`~cacc_mpc.paper.COMPARED`;
    :data:`DETAILED_RUN` (if among them) with the main controllers on the detailed plant, whose
    pedals the lag plant does not have. ``scenario_fields`` go to every scenario."""
    lag = paper_runs.comparison_jobs(paper.COMPARED, **scenario_fields)
    detailed = [
        (DETAILED_RUN, *spec, {**scenario_fields, "plant": "detailed"}) for spec in _main_controllers()
    ] if DETAILED_RUN in paper_runs.RUNS else []  # fmt: skip
    return lag, detailed


def run_main_job(progress: Callable[[str], None] | None = None, workers: int = 2, **scenario_fields: Any) -> MainJob:
    """Run every job of :func:`main_jobs` (in ``workers`` processes through the sweep's
    executors, see :func:`cacc_mpc.studies.paper_runs.run_jobs`); ``scenario_fields`` go to
    every scenario (``duration_s`` for a short check)."""
    lag, detailed = main_jobs(**scenario_fields)
    runs = paper_runs.run_jobs(lag + detailed, progress, workers)
    return MainJob(runs[: len(lag)], runs[len(lag) :])


def label(run: Run) -> str:
    """The run's controller label, as :data:`cacc_mpc.plotting.CONTROLLER_STYLES` keys it."""
    return plotting.controller_label(run.controller, run.time_gap_s)


def comfort_window_s(run_name: str) -> tuple[float, float]:
    """The paper's window of the run: [130, 210] s in the oscillations, the braking figure's
    window (5 s before the leader brakes to the end) in the brakings [s]."""
    return paper.PAPER_WINDOW_S if run_name.startswith("oscillation") else paper.BRAKING_WINDOW_S


def _clip_window(result: Any, window: tuple[float, float]) -> tuple[float, float]:
    """``window`` cut at the run's end; the run's second half if the window starts after it
    (a short check run)."""
    end = float(result.time_s[-1])
    return (window[0], min(window[1], end)) if window[0] < end else (end / 2, end)


def metrics_row(run: Run) -> dict[str, object]:
    """One row of :func:`metrics_table`."""
    res = run.result
    whole = metrics.summarize(res)
    gap_car, gap = metrics.worst_follower(whole, "min_gap_m")
    ttc_car, ttc = metrics.worst_follower(whole, "max_ttc_inv_1ps", largest=True)
    row: dict[str, object] = {
        "run": run.run,
        "controller": run.controller,
        "time_gap_s": run.time_gap_s,
        "outcome": paper_reproduction.collision_text(res) or "complete",
        "collisions": len(res.collisions),
        "min_gap_m": gap,
        "min_gap_car": gap_car,
        "max_ttc_inv_1ps": ttc,
        "max_ttc_inv_car": ttc_car,
        "rms_accel_last_mps2": math.nan,
        "rms_jerk_last_mps3": math.nan,
        "paper_rms_accel_last_mps2": paper.PAPER_RMS_LAST_CAR_MPS2.get(
            (run.run, run.controller, run.time_gap_s), math.nan
        ),
    }
    if not res.collided:  # a run cut short has less time in the window: no comfort figures
        last = metrics.summarize(res, window_s=_clip_window(res, comfort_window_s(run.run))).iloc[-1]
        row["rms_accel_last_mps2"] = float(last["rms_accel_mps2"])
        row["rms_jerk_last_mps3"] = float(last["rms_jerk_mps3"])
    return row


def metrics_table(runs: Sequence[Run]) -> pd.DataFrame:
    """One row per (run, controller, time gap).

    Safety over every follower and the whole run: ``min_gap_m`` (smallest bumper gap),
    ``max_ttc_inv_1ps`` (largest closing TTC⁻¹), each with the car that has it
    (``*_car``, car 1 follows the leader), ``collisions`` and ``outcome`` (who hit whom,
    when, how fast). Comfort of the last car in :func:`comfort_window_s`:
    ``rms_accel_last_mps2``, ``rms_jerk_last_mps3`` (NaN in a run cut short by a collision).
    ``paper_rms_accel_last_mps2``: the paper's published value where it has one.
    """
    return pd.DataFrame([metrics_row(r) for r in runs])


def metrics_markdown(table: pd.DataFrame) -> str:
    """``metrics.md``: a heading, what the columns cover, the table (4 significant digits)."""
    spans = {name: comfort_window_s(name) for name in paper.PAPER_RUNS}
    windows = ", ".join(f"{name}: {a:g}–{b:g} s" for name, (a, b) in spans.items())
    lines = [
        "# Paper runs: safety and comfort per controller",
        "",
        "Safety over every follower and the whole run; `*_car` names the worst follower (car 1 follows the leader).",
        f"RMS acceleration and jerk of the last car in the paper's window ({windows}).",
        "`paper_rms_accel_last_mps2` is the paper's published value; – where the paper has none.",
        "A run cut short by a collision has no comfort figures.",
        "",
        markdown_table(table),
        "",
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------- figures


def _pick(runs: Sequence[Run], run_name: str) -> dict[str, Any]:
    main = {(c[0], c[2]) for c in _main_controllers()}
    return {label(r): r.result for r in runs if r.run == run_name and (r.controller, r.time_gap_s) in main}


def _save(fig: Any, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def braking_figure(runs: Sequence[Run], run_name: str) -> Any:
    """The Ego's (car 2's) acceleration, speed, gap, spacing error and TTC⁻¹ in a braking run,
    the leader and the grip limit −μg drawn, one line per controller."""
    import matplotlib.pyplot as plt

    chosen = _pick(runs, run_name)
    first = next(iter(chosen.values()))
    window = _clip_window(first, paper.BRAKING_WINDOW_S)
    mu = paper.PAPER_RUNS[run_name].mu
    fig, axes = plt.subplots(3, 2, figsize=(12, 11), sharex=True)
    panels = (
        ("accel_mps2", 1.0, True),
        ("speed_mps", KMH_PER_MPS, True),
        ("gap_m", 1.0, False),
        ("spacing_error_m", 1.0, False),
        ("ttc_inv_1ps", 1.0, False),
    )
    for ax, (signal, scale, leader) in zip(axes.flat, panels, strict=False):
        plotting.plot_compare(chosen, signal, 2, ax, window_s=window, scale=scale, leader=leader)
    grip = f"{mu * GRAVITY_MPS2:.2f}"
    axes[0, 0].axhline(
        -mu * GRAVITY_MPS2, color="black", lw=0.8, ls=(0, (4, 4)), label=f"grip limit −μg = −{grip} m/s²"
    )
    axes[1, 1].tick_params(labelbottom=True)
    for ax in (axes[0, 0], axes[0, 1], axes[1, 0]):
        ax.set_xlabel("")
    plotting.legend_below(fig, axes.flat[:5], target=axes[2, 1])
    hits = "; ".join(f"{k}: {paper_reproduction.collision_text(res)}" for k, res in chosen.items() if res.collided)
    fig.suptitle(
        f"Hard braking of the leader at {scenarios.BRAKING_START_S:g} s, μ = {mu:g}: car 2 (Ego), lag plant"
        + (f"\n× = the run stops at a collision ({hits})" if hits else ""),
        fontsize="medium",
    )
    fig.tight_layout()
    return fig


def oscillation_figure(runs: Sequence[Run], run_name: str) -> Any:
    """The last car's acceleration and speed over the paper's window, the leader beside it."""
    import matplotlib.pyplot as plt

    chosen = _pick(runs, run_name)
    first = next(iter(chosen.values()))
    window = _clip_window(first, paper.PAPER_WINDOW_S)
    fig, axes = plt.subplots(2, 1, figsize=(10, 8.5), sharex=True)
    plotting.plot_compare(chosen, "accel_mps2", -1, axes[0], window_s=window, leader=True)
    plotting.plot_compare(chosen, "speed_mps", -1, axes[1], window_s=window, scale=KMH_PER_MPS, leader=True)
    axes[0].set_xlabel("")
    period = paper.PAPER_RUNS[run_name].period_s
    fig.suptitle(
        f"Oscillation of the leader, T = {period:g} s: car {first.n_vehicles - 1} (the last of "
        f"{first.n_vehicles}) and the leader, {window[0]:g}–{window[1]:g} s",
        fontsize="medium",
    )
    plotting.legend_below(fig, axes, ncol=3)
    return fig


def pedal_figure(detailed: Sequence[Run]) -> Any:
    """Gas and brake pedal of the last car in the dry braking on the detailed plant."""
    import matplotlib.pyplot as plt

    chosen = _pick(detailed, DETAILED_RUN)
    first = next(iter(chosen.values()))
    window = _clip_window(first, paper.BRAKING_WINDOW_S)
    fig, axes = plt.subplots(2, 1, figsize=(10, 8), sharex=True)
    plotting.plot_compare(chosen, "gas_pedal", -1, axes[0], window_s=window)
    plotting.plot_compare(chosen, "brake_pedal", -1, axes[1], window_s=window)
    axes[0].set_xlabel("")
    fig.suptitle(
        f"Pedals of car {first.n_vehicles - 1} (Ego) on the detailed plant, hard braking of the leader at "
        f"{scenarios.BRAKING_START_S:g} s, μ = {paper.PAPER_RUNS[DETAILED_RUN].mu:g}",
        fontsize="medium",
    )
    plotting.legend_below(fig, axes, ncol=3)
    return fig


def tfc_figure(runs: Sequence[Run]) -> Any:
    """Traffic-flow capacity against speed for each time gap of the runs, the controllers named."""
    import matplotlib.pyplot as plt

    by_gap: dict[float, list[str]] = {}
    for _, _, h, _ in _main_controllers():
        by_gap.setdefault(h, [])
    for r in runs:
        if r.time_gap_s in by_gap and r.controller not in by_gap[r.time_gap_s]:
            by_gap[r.time_gap_s].append(r.controller)
    fig, ax = plt.subplots(figsize=(9, 5.5))
    labels = {f"h = {h:g} s: " + ", ".join(names): h for h, names in sorted(by_gap.items())}
    plotting.plot_tfc({"\n   ".join(textwrap.wrap(k, 60)): h for k, h in labels.items()}, ax)
    ax.legend(fontsize="small", loc="upper left")
    ax.set_title(
        f"Traffic-flow capacity 3600·v / (d₀ + h·v + L) of one lane, d₀ = 2 m, car length L = {VEHICLE_LENGTH_M:g} m",
        fontsize="medium",
    )
    fig.tight_layout()
    return fig


def string_figure(runs: Sequence[Run], names: Sequence[str] = ("oscillation_T40", "oscillation_T20")) -> Any:
    """RMS acceleration of every car in the paper's window, the oscillations ``names`` side by side."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(names), figsize=(12, 5.5), sharey=True, squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        chosen = _pick(runs, name)
        first = next(iter(chosen.values()))
        plotting.plot_along_string(chosen, ax, window_s=_clip_window(first, paper.PAPER_WINDOW_S))
        ax.set_title(f"T = {paper.PAPER_RUNS[name].period_s:g} s", fontsize="medium")
    for ax in axes[0, 1:]:
        ax.set_ylabel("")
    fig.suptitle(
        f"RMS acceleration along the string, {paper.PAPER_WINDOW_S[0]:g}–{paper.PAPER_WINDOW_S[1]:g} s "
        "(rising = the oscillation grows towards the tail)",
        fontsize="medium",
    )
    plotting.legend_below(fig, axes, ncol=3)
    return fig


_RANGE_PLANE = ("acc", "acc_spacing_to_parabolic")
"""The controllers (at h = 1.1 s) of the range-rate / range figure."""


def range_plane_figure(runs: Sequence[Run], names: Sequence[str] = ("braking_mu0.8", "braking_mu0.5")) -> Any:
    """The ACC's (h = 1.1 s) approach and braking in the range-rate / range plane, car 1,
    with the spacing → parabolic variant, in the brakings ``names``."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(names), figsize=(13, 6), squeeze=False)
    for ax, name in zip(axes[0], names, strict=True):
        chosen = {
            label(r): r.result for r in runs if r.run == name and r.time_gap_s == 1.1 and r.controller in _RANGE_PLANE
        }
        plotting.plot_range_plane(chosen, 1, ax)
        ax.set_title(f"μ = {paper.PAPER_RUNS[name].mu:g}", fontsize="medium")
    fig.suptitle(
        "Commercial ACC h = 1.1 s, car 1: approach from 140 m and the leader's braking in the R–Ṙ plane",
        fontsize="medium",
    )
    plotting.legend_below(fig, axes, ncol=2)
    return fig


def mpc_cpu_step_times(runs: Sequence[Run]) -> dict[str, Any] | None:
    """Per MPC run of ``runs``: the per-step QP time (``qp.update`` and solver calls) on the
    thread's CPU clock [s], from the run simulated again here with the bench's clock on it
    (:func:`cacc_mpc.bench.timed_run`; the runs record only wall-clock solve times). None when
    a run so repeated is not the run given (its positions differ), as for a run with fields
    the paper's scenario does not have."""
    import numpy as np

    from .. import bench
    from ..controllers import controller_config

    out: dict[str, Any] = {}
    for r in runs:
        if r.controller != "mpc":
            continue
        config = controller_config("mpc", time_gap_s=r.time_gap_s)
        scenario = paper_runs.paper_scenario(r.run, config, duration_s=float(r.result.time_s[-1]))
        again, steps = bench.timed_run(scenario)
        if again.position_m.shape != r.result.position_m.shape or not np.array_equal(
            again.position_m, r.result.position_m
        ):
            return None
        out[r.run] = np.array([s.cpu_ns for s in steps]) * 1e-9
    return out


def solve_time_figure(runs: Sequence[Run], cpu: bool = True) -> Any:
    """The MPC's per-step times in each run against the budget, on the thread's CPU clock
    (``cpu``, :func:`mpc_cpu_step_times`: the per-step QP time) or the wall clock (the runs'
    recorded solve times; also where the runs cannot be repeated), with the machine's load
    (:func:`os.getloadavg`) in the axis label and the clock in the title."""
    import matplotlib.pyplot as plt

    from .. import bench

    chosen = {r.run: r.result for r in runs if r.controller == "mpc"}
    times = mpc_cpu_step_times(runs) if cpu else None
    fig, ax = plt.subplots(figsize=(9, 5.5))
    load = bench.load_text()
    if times is not None:
        plotting.plot_step_times(
            times, ax, budget_s=SOLVE_TIME_BUDGET_S, clock="thread CPU time", what="QP time", load=load
        )
        clock = "thread CPU time (time.thread_time_ns) of qp.update and the solver calls"
    else:
        plotting.plot_solve_time(chosen, ax, budget_s=SOLVE_TIME_BUDGET_S, load=load)
        clock = "wall-clock solve time as recorded"
    ax.legend(fontsize="small", loc="lower right")
    ax.set_title(f"MPC h = 0.6 s, every follower, each paper run\nclock: {clock}", fontsize="medium")
    fig.tight_layout()
    return fig


def save_figures(job: MainJob, out: Path) -> list[Path]:
    """Write :data:`FIGURES` into ``out`` (those whose runs ``job`` has); returns the paths."""
    out.mkdir(parents=True, exist_ok=True)
    present = [n for n in paper.PAPER_RUNS if _pick(job.runs, n)]
    brakings = [n for n in present if n.startswith("braking")]
    oscillations = [n for n in present if n.startswith("oscillation")]
    paths = [_save(braking_figure(job.runs, n), out / f"{n}.png") for n in brakings]
    paths += [_save(oscillation_figure(job.runs, n), out / f"{n}.png") for n in oscillations]
    if _pick(job.detailed, DETAILED_RUN):
        paths.append(_save(pedal_figure(job.detailed), out / "pedals_detailed.png"))
    paths.append(_save(tfc_figure(job.runs), out / "tfc.png"))
    if oscillations:
        paths.append(_save(string_figure(job.runs, oscillations), out / "rms_along_string.png"))
    if any(r.run in brakings and r.time_gap_s == 1.1 and r.controller in _RANGE_PLANE for r in job.runs):
        paths.append(_save(range_plane_figure(job.runs, brakings), out / "acc_range_plane.png"))
    if any(r.controller == "mpc" for r in job.runs):
        paths.append(_save(solve_time_figure(job.runs), out / "mpc_solve_time.png"))
    return paths


def write_outputs(job: MainJob, out: Path) -> tuple[pd.DataFrame, list[Path]]:
    """Write every file of :data:`OUTPUTS` into ``out``: the reproduction tables of all runs,
    ``metrics.csv``/``metrics.md`` (:func:`metrics_table`) and the figures. Returns the
    metrics table and the figure paths."""
    out.mkdir(parents=True, exist_ok=True)
    paper_reproduction.reproduction_table(job.runs).to_csv(out / "reproduction.csv", index=False)
    paper_reproduction.follower_table(job.runs).to_csv(out / "followers.csv", index=False)
    table = metrics_table(job.runs)
    table.to_csv(out / "metrics.csv", index=False)
    (out / "metrics.md").write_text(metrics_markdown(table), encoding="utf-8")
    return table, save_figures(job, out)
