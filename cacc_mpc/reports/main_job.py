"""The main job, ``cacc-mpc reproduce``: the paper's four runs with the MPC and the CTG law
beside the paper's controllers, the paper's figures and those it lacks, and one metrics table.

Runs (:data:`cacc_mpc.paper.PAPER_RUNS`): braking at μ = 0.8 and 0.5, oscillation T = 40 s
and 20 s, for the controllers of :data:`cacc_mpc.paper.CONTROLLERS` (ACC h = 1.1 s
and 0.6 s, both readings of the CACC with Add-Ons, Ploeg), the spacing → parabolic variants
in the brakings, and :data:`cacc_mpc.paper.COMPARED` (MPC h = 0.6 s, CTG h = 1.1 s),
all on the lag plant; the T = 40 s oscillation once more with the 8th car on the detailed
plant (the others on the lag plant) for the pedals, as the paper draws them.

:func:`metrics_table` has one row per controller and run: the safety figures over every
follower and the whole run (the worst follower named), the last car's comfort in the paper's
window, and the paper's published value where it has one.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import metrics, paper, plotting, scenarios
from ..constants import GRAVITY_MPS2, KMH_PER_MPS
from ..controllers.base import controller_config
from ..result import Result
from ..scenario import VEHICLE_LENGTH_M, Scenario
from ..studies import paper_runs
from ..studies.cache import load_step_times, step_times_file, store_step_times
from ..studies.paper_runs import Job, Run
from . import figure_cache, paper_reproduction
from .degraded_modes import command_floor_mps2
from .markdown import markdown_table

DETAILED_RUN = "oscillation_T40"
"""The run repeated with the last (8th) car on the detailed plant for the pedal figure, as the
paper's pedal figures show it (:data:`DETAILED_FIELDS`)."""
DETAILED_FIELDS: dict[str, Any] = {"last_plant": "detailed"}
"""The scenario fields of the detailed-plant runs: only the last car on the detailed plant
(:func:`cacc_mpc.scenarios.paper_oscillation`), the rest on the lag plant."""
DETAILED_PLANT = "lag, last car detailed"
"""The ``plant`` column of the detailed-plant rows of :func:`metrics_table`."""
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
        (DETAILED_RUN, *spec, {**scenario_fields, **DETAILED_FIELDS}) for spec in _main_controllers()
    ] if DETAILED_RUN in paper_runs.RUNS else []  # fmt: skip
    return lag, detailed


def run_main_job(
    progress: Callable[[str], None] | None = None,
    workers: int = 2,
    cache_dir: str | os.PathLike[str] | None = None,
    **scenario_fields: Any,
) -> MainJob:
    """Run every job of :func:`main_jobs` (in ``workers`` processes through the sweep's
    executors, see :func:`cacc_mpc.studies.paper_runs.run_jobs`); ``scenario_fields`` go to
    every scenario (``duration_s`` for a short check). With ``cache_dir`` the results are
    saved there and reused by a later call with the same code (the runs are
    :class:`~cacc_mpc.studies.paper_runs.StoredRun` runs, their results read when a table or
    figure needs them); None keeps them in memory."""
    lag, detailed = main_jobs(**scenario_fields)
    runs = paper_runs.run_jobs(lag + detailed, progress, workers, cache_dir=cache_dir, timed=timed_mpc_run)
    return MainJob(runs[: len(lag)], runs[len(lag) :])


def label(run: Run, result: Result | None = None) -> str:
    """The run's controller label with the nominal h and the gap the run kept,
    "mpc h=0.6 s (eff. 0.99 s)" (:func:`cacc_mpc.plotting.result_label`: gap/v in steady
    following, :func:`cacc_mpc.metrics.effective_time_gap_s`). ``result``: the run's result
    if taken already (a stored run's is otherwise read from its file again)."""
    return plotting.result_label(run.controller, run.time_gap_s, run.result if result is None else result)


def comfort_window_s(run_name: str) -> tuple[float, float]:
    """The paper's window of the run: [130, 210] s in the oscillations, the braking figure's
    window (5 s before the leader brakes to the end) in the brakings [s]."""
    return paper.PAPER_WINDOW_S if run_name.startswith("oscillation") else paper.BRAKING_WINDOW_S


def _clip_window(result: Any, window: tuple[float, float]) -> tuple[float, float]:
    """``window`` cut at the run's end; the run's second half if the window starts after it
    (a short check run)."""
    end = float(result.time_s[-1])
    return (window[0], min(window[1], end)) if window[0] < end else (end / 2, end)


def _span(window: tuple[float, float]) -> str:
    return f"{window[0]:g}–{window[1]:g}"


def _delta_pct(value: float, published: float) -> float:
    """(value / published − 1) · 100 [%]; NaN where either is missing."""
    return 100.0 * (value / published - 1.0) if math.isfinite(value) and math.isfinite(published) else math.nan


CAPACITY_SPEED_KMH = 80.0
"""The speed of the metrics table's lane capacity [km/h] (the paper's oscillations)."""


def _capacity_veh_h(result: Result) -> float:
    """Lane capacity 3600·v/(d₀ + h·v + L) [veh/h/lane] at :data:`CAPACITY_SPEED_KMH` with the
    h the run kept (:func:`cacc_mpc.metrics.kept_time_gap_s`) and its d₀; NaN without one."""
    kept = metrics.kept_time_gap_s(result)
    d0 = float(np.nan_to_num(result.standstill_gap_m[1], nan=0.0))
    if not math.isfinite(kept) or kept < 0.0:
        return math.nan
    return float(metrics.traffic_flow_capacity(CAPACITY_SPEED_KMH / KMH_PER_MPS, kept, d0))


def _leader_text(result: Result) -> str:
    """How the run's imposed leader drives: its profile exactly and no lag declared (the
    paper's; a follower that credits a declared lag gets none behind it), or through a lag it
    declares (``LeaderSpec.lag_s``, recorded as ``metadata["leader_lag_s"]``)."""
    lag = result.metadata.get("leader_lag_s")
    return "lag-free, declares none" if lag is None else f"lag {lag:g} s, declared"


def metrics_row(run: Run, plant: str = "lag") -> dict[str, object]:
    """One row of :func:`metrics_table` (``plant``: the plant the run's followers drive on)."""
    res = run.result
    whole = metrics.summarize(res)
    gap_car, gap = metrics.worst_follower(whole, "min_gap_m")
    ttc_car, ttc = metrics.worst_follower(whole, "max_ttc_inv_1ps", largest=True)
    oscillation = run.run.startswith("oscillation")
    window = _clip_window(res, comfort_window_s(run.run))
    steady = _clip_window(res, paper.STEADY_OSCILLATION_WINDOW_S) if oscillation else None
    published = paper.PAPER_RMS_LAST_CAR_MPS2.get((run.run, run.controller, run.time_gap_s), math.nan)
    row: dict[str, object] = {
        "run": run.run,
        "controller": run.controller,
        "time_gap_s": run.time_gap_s,
        "effective_time_gap_s": metrics.effective_time_gap_s(res),
        "braking_authority_mps2": command_floor_mps2(
            controller_config(res.controller_names[1]), res.mu_estimate[1:], res.step_s
        ),
        "capacity_veh_h_lane": _capacity_veh_h(res),
        "leader": _leader_text(res),
        "plant": plant,
        "outcome": paper_reproduction.collision_text(res) or "complete",
        "collisions": len(res.collisions),
        "min_gap_m": gap,
        "min_gap_car": gap_car,
        "max_ttc_inv_1ps": ttc,
        "max_ttc_inv_car": ttc_car,
        "comfort_window_s": _span(window),
        "rms_accel_last_mps2": math.nan,
        "rms_jerk_last_mps3": math.nan,
        "steady_window_s": _span(steady) if steady else "–",
        "rms_accel_last_steady_mps2": math.nan,
        "paper_rms_accel_last_mps2": published,
        "delta_window_pct": math.nan,
        "delta_steady_pct": math.nan,
    }
    if not res.collided:  # a run cut short has less time in the window: no comfort figures
        last = metrics.summarize(res, window_s=window).iloc[-1]
        row["rms_accel_last_mps2"] = float(last["rms_accel_mps2"])
        row["rms_jerk_last_mps3"] = float(last["rms_jerk_mps3"])
        row["delta_window_pct"] = _delta_pct(float(last["rms_accel_mps2"]), published)
        if steady is not None:
            held = float(metrics.summarize(res, window_s=steady)["rms_accel_mps2"].iloc[-1])
            row["rms_accel_last_steady_mps2"] = held
            row["delta_steady_pct"] = _delta_pct(held, published)
    return row


def metrics_table(runs: Sequence[Run], detailed: Sequence[Run] = ()) -> pd.DataFrame:
    """One row per (run, controller, time gap, plant): ``runs`` on the lag plant, then
    ``detailed`` (:data:`DETAILED_RUN` with the last car on the detailed plant, ``plant`` =
    :data:`DETAILED_PLANT`).

    ``effective_time_gap_s``: the gap the run kept beside the nominal ``time_gap_s``, the
    median of gap/v in steady following (:func:`cacc_mpc.metrics.effective_time_gap_s`);
    ``braking_authority_mps2``: the lowest command the law may give (its emergency authority
    where it has one, which the tyres then limit; :func:`~.degraded_modes.command_floor_mps2`);
    ``capacity_veh_h_lane``: the lane capacity at :data:`CAPACITY_SPEED_KMH` and the h the run
    kept, so that laws are compared at the gap and the brakes they really have; ``leader``: how
    the imposed leader drives (:func:`_leader_text`).
    Safety over every follower and the whole run: ``min_gap_m`` (smallest bumper gap),
    ``max_ttc_inv_1ps`` (largest closing TTC⁻¹), each with the car that has it
    (``*_car``, car 1 follows the leader), ``collisions`` and ``outcome`` (who hit whom,
    when, how fast). Comfort of the last car in the paper's window ``comfort_window_s``
    (:func:`comfort_window_s`): ``rms_accel_last_mps2``, ``rms_jerk_last_mps3``; in the
    oscillations also in the steady window ``steady_window_s``
    (:data:`cacc_mpc.paper.STEADY_OSCILLATION_WINDOW_S`, the oscillation settled over the whole
    string): ``rms_accel_last_steady_mps2`` (NaN in a run cut short by a collision).
    ``paper_rms_accel_last_mps2``: the paper's published value where it has one, and
    ``delta_window_pct`` / ``delta_steady_pct`` the deviation of each window's value from it [%].
    """
    rows = [metrics_row(r) for r in runs] + [metrics_row(r, DETAILED_PLANT) for r in detailed]
    return pd.DataFrame(rows)


def metrics_markdown(table: pd.DataFrame) -> str:
    """``metrics.md``: a heading, what the columns cover, the table (4 significant digits)."""
    spans = {name: comfort_window_s(name) for name in paper.PAPER_RUNS}
    windows = ", ".join(f"{name}: {a:g}–{b:g} s" for name, (a, b) in spans.items())
    steady = _span(paper.STEADY_OSCILLATION_WINDOW_S)
    lines = [
        "# Paper runs: safety and comfort per controller",
        "",
        "Safety over every follower and the whole run; `*_car` names the worst follower (car 1 follows the leader).",
        "`effective_time_gap_s` is the gap the run kept (median of gap/v in steady following) beside the nominal h;",
        "`braking_authority_mps2` the lowest command the law may give (the MPC's full braking: its",
        f"authority, which the tyres limit); `capacity_veh_h_lane` the lane capacity at {CAPACITY_SPEED_KMH:g} km/h",
        "and the h the run kept. `leader`: the paper's leader follows its profile exactly and declares no lag,",
        "so the MPC's car 1 gets no connected credit behind it (it keeps its radar-only gap).",
        f"RMS acceleration and jerk of the last car in the paper's window `comfort_window_s` ({windows}),",
        f"and in the oscillations in the steady window `steady_window_s` ({steady} s, after the paper's window).",
        "`paper_rms_accel_last_mps2` is the paper's published value (– where the paper has none);",
        "`delta_window_pct` and `delta_steady_pct` are each window's deviation from it [%]. `plant`: the",
        f"followers' plant (`{DETAILED_PLANT}`: the last car on the detailed plant, the others on the lag plant).",
        "A run cut short by a collision has no comfort figures.",
        "",
        markdown_table(table),
        "",
    ]
    return "\n".join(lines)


# --------------------------------------------------------------------------- figures


def _pick(runs: Sequence[Run], run_name: str) -> dict[str, Any]:
    chosen: dict[str, Any] = {}
    for r in runs:
        if _main_run(r, run_name):
            res = _figure_result(r)  # read once: the label and the figure both want it
            chosen[label(r, res)] = res
    return chosen


def _figure_result(run: Run) -> Any:
    """``run``'s result for the figures of :func:`_pick`, which draw recorded signals and plant
    signals only: a stored run's result is read from its file without the controllers'
    diagnostics (a third of an 8-car result), so a figure of 8 such runs stays well below
    the memory of all of them."""
    res = run.result
    if isinstance(run, paper_runs.StoredRun):  # a fresh copy read from the file: nothing else holds it
        res.diagnostics = {}
    return res


def _save(fig: Any, path: Path) -> Path:
    import gc

    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=110)
    plt.close(fig)
    gc.collect()  # a figure is a cycle of objects: free its copies of the signals before the next one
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
    """The last car's acceleration, speed and relative distance (its gap to the car ahead, the
    paper's third panel) over the paper's window, the leader beside the first two."""
    import matplotlib.pyplot as plt

    chosen = _pick(runs, run_name)
    first = next(iter(chosen.values()))
    window = _clip_window(first, paper.PAPER_WINDOW_S)
    fig, axes = plt.subplots(3, 1, figsize=(10, 11.5), sharex=True)
    plotting.plot_compare(chosen, "accel_mps2", -1, axes[0], window_s=window, leader=True)
    plotting.plot_compare(chosen, "speed_mps", -1, axes[1], window_s=window, scale=KMH_PER_MPS, leader=True)
    plotting.plot_compare(
        chosen, "gap_m", -1, axes[2], window_s=window, ylabel="relative distance to the car ahead [m]"
    )
    for ax in axes[:2]:
        ax.set_xlabel("")
    period = paper.PAPER_RUNS[run_name].period_s
    fig.suptitle(
        f"Oscillation of the leader, T = {period:g} s: car {first.n_vehicles - 1} (the last of "
        f"{first.n_vehicles}) and the leader, {window[0]:g}–{window[1]:g} s, lag plant",
        fontsize="medium",
    )
    plotting.legend_below(fig, axes, ncol=3)
    return fig


def pedal_figure(detailed: Sequence[Run]) -> Any:
    """Gas and brake pedal of the last car, the only one on the detailed plant, in the
    oscillation :data:`DETAILED_RUN` over the paper's window, one line per controller, as
    the paper's pedal figures show them (its acceleration beside them)."""
    import matplotlib.pyplot as plt

    chosen = _pick(detailed, DETAILED_RUN)
    first = next(iter(chosen.values()))
    window = _clip_window(first, paper.PAPER_WINDOW_S)
    fig, axes = plt.subplots(3, 1, figsize=(10, 11), sharex=True)
    plotting.plot_compare(chosen, "gas_pedal", -1, axes[0], window_s=window)
    plotting.plot_compare(chosen, "brake_pedal", -1, axes[1], window_s=window)
    plotting.plot_compare(chosen, "accel_mps2", -1, axes[2], window_s=window)
    for ax in axes[:2]:
        ax.set_xlabel("")
    last = first.n_vehicles - 1
    plants = first.metadata.get("plants", [])
    fig.suptitle(
        f"Pedals of car {last} (the last of {first.n_vehicles}) on the {plants[-1] if plants else 'detailed'} plant, "
        f"cars 1–{last - 1} on the {plants[1] if len(plants) > 2 else 'lag'} plant: oscillation of the leader, "
        f"T = {paper.PAPER_RUNS[DETAILED_RUN].period_s:g} s, {window[0]:g}–{window[1]:g} s",
        fontsize="medium",
    )
    plotting.legend_below(fig, axes, ncol=3)
    return fig


def kept_time_gaps(runs: Sequence[Run], measured_s: Sequence[float] | None = None) -> dict[tuple[str, float], float]:
    """(controller, nominal h) → the h it kept [s], the median over its runs of
    :func:`cacc_mpc.metrics.kept_time_gap_s` ((gap − d₀)/v in steady following).
    ``measured_s``: those values of ``runs``, in their order, taken already (by
    :func:`write_outputs`' one pass over the results), so that no result is read again."""
    kept: dict[tuple[str, float], list[float]] = {}
    for k, r in enumerate(runs):
        value = metrics.kept_time_gap_s(r.result) if measured_s is None else measured_s[k]
        if math.isfinite(value):
            kept.setdefault((r.controller, r.time_gap_s), []).append(value)
    return {key: float(pd.Series(values).median()) for key, values in kept.items()}


def tfc_figure(runs: Sequence[Run], kept_s: Sequence[float] | None = None) -> Any:
    """Traffic-flow capacity against speed of each main controller at the time gap it kept
    (:func:`kept_time_gaps`, not the nominal h: the MPC plans on a larger gap), the
    nominal time gaps thin grey for reference. ``kept_s`` as ``measured_s`` of :func:`kept_time_gaps`."""
    import matplotlib.pyplot as plt

    main = {(c[0], c[2]): c[1] for c in _main_controllers()}
    kept = {key: h for key, h in kept_time_gaps(runs, kept_s).items() if key in main}
    fig, ax = plt.subplots(figsize=(9, 7.5))
    speeds = np.linspace(0.0, 150.0, 301)
    for k, h in enumerate(sorted({h for _, h in main})):  # thin grey, each its own dots
        ax.plot(speeds, metrics.traffic_flow_capacity(speeds / KMH_PER_MPS, h), color="0.6", lw=0.8,
                ls=(0, (1, 2 + 2 * k)), label=f"nominal h = {h:g} s (reference)")  # fmt: skip
    labels = {f"{name} h={h:g} s: keeps {value:.2f} s": value for (name, h), value in kept.items()}
    styles = {text: plotting.controller_style(main[key], key[1]) for text, key in zip(labels, kept, strict=True)}
    plotting.plot_tfc(labels, ax, speeds_kmh=speeds, styles=styles)
    ax.legend(fontsize="small", loc="upper center", bbox_to_anchor=(0.5, -0.12), frameon=False)  # off the curves
    ax.set_title(
        "Traffic-flow capacity 3600·v / (d₀ + h·v + L) of one lane at the h each law kept (median of (gap − d₀)/v\n"
        f"in steady following over the paper runs), d₀ = 2 m, car length L = {VEHICLE_LENGTH_M:g} m",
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
        ax.set_title(f"T = {paper.PAPER_RUNS[name].period_s:g} s: every controller, lag plant", fontsize="medium")
        del chosen, first  # one oscillation's results at a time (each 8-car run is ~40 MB)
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
        chosen = {}
        for r in runs:
            if r.run == name and r.time_gap_s == 1.1 and r.controller in _RANGE_PLANE:
                res = r.result  # read once: the label and the figure both want it
                chosen[label(r, res)] = res
        plotting.plot_range_plane(chosen, 1, ax)
        ax.set_title(
            f"μ = {paper.PAPER_RUNS[name].mu:g}: {', '.join(_RANGE_PLANE)} h = 1.1 s, car 1", fontsize="medium"
        )
    fig.suptitle(
        "Commercial ACC h = 1.1 s, car 1: approach from 140 m and the leader's braking in the R–Ṙ plane",
        fontsize="medium",
    )
    plotting.legend_below(fig, axes, ncol=2)
    return fig


def timed_mpc_run(scenario: Scenario) -> tuple[Result, np.ndarray, str]:
    """``scenario`` run with its MPC followers' solver steps timed (:func:`cacc_mpc.bench.timed_run`):
    (result, per-step QP CPU time [s] of every MPC follower in the loop's order, the machine's
    load). The clock only reads ``time.thread_time_ns`` around ``qp.update`` and the solver
    calls: the result is the plain run's (:func:`mpc_cpu_step_times` checks it position for
    position where it repeats a run). What the main job's runs are made with, so that the
    solve-time figure need not simulate the MPC runs a second time."""
    from .. import bench

    result, steps = bench.timed_run(scenario)
    return result, np.array([s.cpu_ns for s in steps]) * 1e-9, bench.load_text()


def _step_times_file(run: Run) -> Path | None:
    """Where the step times of a stored run are kept (:func:`~cacc_mpc.studies.cache.step_times_file`);
    None for a run held in memory."""
    return step_times_file(run.path) if isinstance(run, paper_runs.StoredRun) else None


def mpc_cpu_step_times(runs: Sequence[Run]) -> tuple[dict[str, Any], str] | None:
    """Per MPC run of ``runs``: the per-step QP time (``qp.update`` and solver calls) on the
    thread's CPU clock [s], from the run simulated again here with the bench's clock on it
    (:func:`cacc_mpc.bench.timed_run`; the runs record only wall-clock solve times), and the
    machine's load (:func:`cacc_mpc.bench.load_text`) when they were measured. None when a run
    so repeated is not the run given (its positions differ), as for a run with fields the
    paper's scenario does not have.

    A stored run's measurement is kept beside its cached result (:func:`_step_times_file`,
    keyed as the result: the same scenario and the same code) and reused. The main job's runs
    (:func:`run_main_job`, with a cache) take it in the run itself, in the worker that
    simulates it (:func:`timed_mpc_run` as ``timed`` of
    :func:`cacc_mpc.studies.runner.simulate_to_files`); a run is simulated again here only when
    no measurement is kept. Repeating the four MPC runs cost about 40 s of CPU under cProfile
    (about 20 s without) in every ``cacc-mpc reproduce``, cached or not. The figure shows the
    times and the load of the measurement: the load at the last run measured here, or of the
    last measurement reused when none was.
    """
    from .. import bench
    from ..controllers import controller_config

    out: dict[str, Any] = {}
    loads: list[str] = []
    for r in runs:
        if r.controller != "mpc":
            continue
        where = _step_times_file(r)
        kept = load_step_times(where)
        if kept is not None:
            out[r.run], load = kept
            loads.append(load)
            continue
        result = r.result
        config = controller_config("mpc", time_gap_s=r.time_gap_s)
        scenario = paper_runs.paper_scenario(r.run, config, duration_s=float(result.time_s[-1]))
        again, out[r.run], load = timed_mpc_run(scenario)
        if again.position_m.shape != result.position_m.shape or not np.array_equal(again.position_m, result.position_m):
            return None
        loads.append(load)
        store_step_times(where, out[r.run], load)
    return out, (loads[-1] if loads else bench.load_text())


def solve_time_figure(runs: Sequence[Run], cpu: bool = True) -> Any:
    """The MPC's per-step times in each run against the budget, on the thread's CPU clock
    (``cpu``, :func:`mpc_cpu_step_times`: the per-step QP time) or the wall clock (the runs'
    recorded solve times; also where the runs cannot be repeated), with the machine's load
    (:func:`os.getloadavg`, when the times were measured) in the axis label and the clock in
    the title."""
    import matplotlib.pyplot as plt

    from .. import bench

    measured = mpc_cpu_step_times(runs) if cpu else None
    fig, ax = plt.subplots(figsize=(9, 5.5))
    if measured is not None:
        times, load = measured
        plotting.plot_step_times(
            times, ax, budget_s=SOLVE_TIME_BUDGET_S, clock="thread CPU time", what="QP time", load=load
        )
        clock = "thread CPU time (time.thread_time_ns) of qp.update and the solver calls"
    else:
        chosen = {r.run: r.result for r in runs if r.controller == "mpc"}  # read only on this path
        plotting.plot_solve_time(chosen, ax, budget_s=SOLVE_TIME_BUDGET_S, load=bench.load_text())
        clock = "wall-clock solve time as recorded"
    ax.legend(fontsize="small", loc="lower right")
    ax.set_title(f"MPC h = 0.6 s, every follower, each paper run\nclock: {clock}", fontsize="medium")
    fig.tight_layout()
    return fig


def save_figures(job: MainJob, out: Path, kept_s: Sequence[float] | None = None) -> list[Path]:
    """Write :data:`FIGURES` into ``out`` (those whose runs ``job`` has); returns the paths.
    ``kept_s``: the kept time gap of each of ``job.runs`` if known (:func:`tfc_figure`).
    Figures drawn before from the same cached results under the same code are copied
    (:mod:`cacc_mpc.reports.figure_cache`)."""
    key = figure_cache.figure_key([*job.runs, *job.detailed])
    kept = figure_cache.restore(key, out)
    if kept is not None:
        return kept
    paths = _draw_figures(job, out, kept_s)
    figure_cache.keep(key, paths)
    return paths


def _main_run(run: Run, run_name: str) -> bool:
    """Whether ``run`` is one of the figures' runs of ``run_name``: a main controller's."""
    return run.run == run_name and (run.controller, run.time_gap_s) in {(c[0], c[2]) for c in _main_controllers()}


def _picked(runs: Sequence[Run], run_name: str) -> bool:
    """Whether :func:`_pick` finds runs of ``run_name`` (without reading a result)."""
    return any(_main_run(r, run_name) for r in runs)


def _draw_figures(job: MainJob, out: Path, kept_s: Sequence[float] | None) -> list[Path]:
    """Draw the figures of :func:`save_figures` into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    present = [n for n in paper.PAPER_RUNS if _picked(job.runs, n)]
    brakings = [n for n in present if n.startswith("braking")]
    oscillations = [n for n in present if n.startswith("oscillation")]
    paths = [_save(braking_figure(job.runs, n), out / f"{n}.png") for n in brakings]
    paths += [_save(oscillation_figure(job.runs, n), out / f"{n}.png") for n in oscillations]
    if _picked(job.detailed, DETAILED_RUN):
        paths.append(_save(pedal_figure(job.detailed), out / "pedals_detailed.png"))
    paths.append(_save(tfc_figure(job.runs, kept_s), out / "tfc.png"))
    if oscillations:
        paths.append(_save(string_figure(job.runs, oscillations), out / "rms_along_string.png"))
    if any(r.run in brakings and r.time_gap_s == 1.1 and r.controller in _RANGE_PLANE for r in job.runs):
        paths.append(_save(range_plane_figure(job.runs, brakings), out / "acc_range_plane.png"))
    if any(r.controller == "mpc" for r in job.runs):
        paths.append(_save(solve_time_figure(job.runs), out / "mpc_solve_time.png"))
    return paths


def run_tables(runs: Sequence[Run]) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame]:
    """(:func:`~cacc_mpc.reports.paper_reproduction.reproduction_table`,
    :func:`~cacc_mpc.reports.paper_reproduction.follower_table`, :func:`metrics_table`) of
    ``runs``, the same tables in one pass: each result is taken once (read once from its file
    for a stored run) and dropped before the next."""
    return _one_pass(runs)[:3]


def _one_pass(runs: Sequence[Run]) -> tuple[pd.DataFrame, pd.DataFrame, pd.DataFrame, list[float]]:
    """:func:`run_tables` and the kept time gap of each run
    (:func:`cacc_mpc.metrics.kept_time_gap_s`, for :func:`tfc_figure`), every result read once."""
    reproduction, followers, rows, kept = [], [], [], []
    for run in runs:
        one = Run(run.run, run.controller, run.time_gap_s, run.result)
        reproduction.append(paper_reproduction.reproduction_row(one))
        followers += paper_reproduction.follower_rows(one)
        rows.append(metrics_row(one))
        kept.append(metrics.kept_time_gap_s(one.result))
    return pd.DataFrame(reproduction), pd.DataFrame(followers), pd.DataFrame(rows), kept


def write_outputs(job: MainJob, out: Path) -> tuple[pd.DataFrame, list[Path]]:
    """Write every file of :data:`OUTPUTS` into ``out``: the reproduction tables of all runs,
    ``metrics.csv``/``metrics.md`` (:func:`metrics_table`) and the figures. Returns the
    metrics table and the figure paths."""
    out.mkdir(parents=True, exist_ok=True)
    reproduction, followers, table, kept_s = _one_pass(job.runs)
    reproduction.to_csv(out / "reproduction.csv", index=False)
    followers.to_csv(out / "followers.csv", index=False)
    if job.detailed:
        table = pd.concat([table, metrics_table((), job.detailed)], ignore_index=True)
    table.to_csv(out / "metrics.csv", index=False)
    (out / "metrics.md").write_text(metrics_markdown(table), encoding="utf-8")
    return table, save_figures(job, out, kept_s)
