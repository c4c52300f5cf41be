"""Built-in parameter studies, each a :func:`~cacc_mpc.studies.sweep` with its figure.

- :func:`min_stable_time_gap_vs_latency`: the smallest passing time gap in simulation (from
  the 2nd follower) against the mean V2V latency for the CACC with Add-Ons, Ploeg's CACC and
  the MPC, on a grid of h in the paper's oscillation (no collision and the acceleration
  string gains of followers 2 … n ≤ 1), with the analytic minimum string-stable time gap
  (‖Γ‖∞ ≤ 1, :func:`cacc_mpc.stability.min_stable_time_gap`) of the linear laws drawn over
  it; the three names are defined in :mod:`cacc_mpc.stability`;
- :func:`braking_vs_mu_and_h`: min gap and max deceleration of the paper's hard braking
  against road μ and h, one heatmap per controller and metric;
- :func:`tradeoff`: comfort (RMS acceleration in the paper's oscillation) against safety
  (max TTC⁻¹ in the paper's braking), coloured by the traffic-flow capacity of the time gap,
  one marker per controller.

The channel of a latency is :func:`cacc_mpc.paper.channel_for` (std and minimum a
quarter of the mean, maximum three times it, the paper's loss model), the same as the MPC
report's time-gap study, whose grid and windows are reused here. Every study takes its grid,
its durations and the sweep's executor, cache and progress options; the defaults are a
modest study (minutes on two cores), the tests use two or three values and short runs.
"""

from __future__ import annotations

import contextlib
import functools
import math
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .. import paper, scenarios, stability
from ..errors import CaccError, ConfigError, check_file_stem
from ..scenario import Scenario
from . import plots
from .runner import sweep
from .scheduler import DEFAULT_CONNECT_TIMEOUT_S
from .search import smallest_passing as smallest_passing  # the grid rule, kept under its old home
from .search import smallest_passing_search

if TYPE_CHECKING:
    import pandas as pd  # imported where a table is made: listing the studies (`cacc-mpc --help`) need not pay it

DEFAULT_LATENCIES_S = paper.LATENCIES_S
"""20, 50, 100 and 200 ms: the MPC report's latencies."""
DEFAULT_TIME_GAPS_S = tuple(h for h in paper.TIME_GAP_GRID_S if h <= 1.6)
"""0.2 … 1.6 s in 0.1 s: the MPC report's grid up to 1.6 s."""
STABILITY_CONTROLLERS = ("cacc", "ploeg", "mpc")
COMPARED_CONTROLLERS = ("acc", "cacc", "ploeg", "mpc")


@dataclass
class StudyResult:
    """What a built-in study returns.

    ``runs`` is the sweep table (one row per run), ``summary`` the study's answer (one row per
    controller and setting), ``figure`` its matplotlib figure and ``files`` what was written
    when ``out_dir`` was given.
    """

    name: str
    runs: pd.DataFrame
    summary: pd.DataFrame
    figure: Any
    files: list[Path] = field(default_factory=list)


def oscillation_at_latency(
    latency_s: float = 0.02,
    loss: float = 0.01,
    period_s: float = 20.0,
    controller: Any = "cacc",
    time_gap_s: float | None = None,
    n_vehicles: int = 8,
    **scenario_fields: Any,
) -> Scenario:
    """:func:`cacc_mpc.scenarios.paper_oscillation` over the channel of mean latency
    ``latency_s`` [s] and loss probability ``loss`` (:func:`cacc_mpc.paper.channel_for`):
    a factory whose latency and loss are grid names."""
    return scenarios.paper_oscillation(
        period_s=period_s,
        controller=controller,
        time_gap_s=time_gap_s,
        n_vehicles=n_vehicles,
        channel=paper.channel_for(latency_s, loss),
        **scenario_fields,
    )


def _window(duration_s: float, window_s: tuple[float, float]) -> tuple[float, float] | None:
    """``window_s`` cut at the end of the run; None (the whole run) when the run ends before
    the window starts."""
    if duration_s <= window_s[0]:
        return None
    return (window_s[0], min(window_s[1], duration_s))


def _duration(factory: Callable[..., Scenario], duration_s: float | None) -> float:
    return float(factory().duration_s) if duration_s is None else float(duration_s)


def _with(factory: Callable[..., Scenario], **fixed: Any) -> Callable[..., Scenario]:
    fixed = {k: v for k, v in fixed.items() if v is not None}
    return functools.partial(factory, **fixed) if fixed else factory


@contextlib.contextmanager
def _one_executor(executor: str, address: Any, workers: int | None) -> Iterator[Any]:
    """For studies made of several sweeps: one Dask LocalCluster for all of them."""
    if executor != "dask" or address is not None:
        yield address
        return
    from .runner import _workers
    from .scheduler import dask_client

    client, close = dask_client(None, _workers(workers), DEFAULT_CONNECT_TIMEOUT_S)
    try:
        yield client
    finally:
        close()


def _sweep_options(options: dict[str, Any]) -> dict[str, Any]:
    allowed = {"seeds", "executor", "address", "cache_dir", "progress", "workers", "connect_timeout_s"}
    unknown = sorted(set(options) - allowed)
    if unknown:
        raise ConfigError(f"unknown option(s) {unknown}; a study passes on {sorted(allowed)} to sweep()")
    return options


def _check_out_dir(out_dir: str | os.PathLike[str] | None) -> None:
    """Refuse ``out_dir=""`` before the runs: ``Path("")`` is the current folder, which an
    empty value does not mean to name (pass ``"."`` for it)."""
    if isinstance(out_dir, str) and not out_dir:
        raise ConfigError('out_dir is empty (""), which would be the current folder; give a folder, "." or None')


def _save(result: StudyResult, out_dir: str | os.PathLike[str] | None, stem: str | None = None) -> StudyResult:
    if out_dir is None:
        return result
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = check_file_stem("study name", stem or result.name)
    runs, summary, png = out / f"{stem}_runs.csv", out / f"{stem}.csv", out / f"{stem}.png"
    result.runs.to_csv(runs, index=False)
    result.summary.to_csv(summary, index=False)
    result.figure.savefig(png, dpi=120)
    result.files = [runs, summary, png]
    return result


# --- smallest passing time gap against latency ---------------------------------------


def min_stable_time_gap_vs_latency(
    latencies_s: Sequence[float] = DEFAULT_LATENCIES_S,
    controllers: Sequence[str] = STABILITY_CONTROLLERS,
    time_gaps_s: Sequence[float] = DEFAULT_TIME_GAPS_S,
    *,
    period_s: float = 20.0,
    loss: float = 0.01,
    n_vehicles: int = 8,
    duration_s: float | None = None,
    norms: Sequence[str] = ("l2",),
    include_first_follower: bool = False,
    analytic_points: int = 9,
    out_dir: str | os.PathLike[str] | None = None,
    **sweep_options: Any,
) -> StudyResult:
    """The smallest time gap h [s] at which each controller is string stable, against the
    mean V2V latency [s], simulated and analytic.

    Every (controller, latency, h) of the grid runs :func:`oscillation_at_latency`; a run
    *passes* when no follower collides and every follower's acceleration string gain in the
    paper's gain window [130, 300] s (cut at the run's end) is ≤ 1 in each of ``norms``
    (``"l2"``, the energy gain whose bound is ‖Γ‖∞ ≤ 1; add ``"linf"`` for the peak gain,
    as the MPC report's test does), for every seed. The simulated answer is the smallest h of
    the grid from which every larger h passes (:func:`smallest_passing`; inf when the
    largest fails). The gains are those of followers 2 … n unless
    ``include_first_follower``: the first follower drives behind the imposed leader, which
    has no lag (its broadcast command is not filtered by τ), so its gain is not the Γ of a
    string of identical vehicles that the analytic curve describes (``docs/paper_reproduction.md``
    measures Ploeg's CACC this way: 1.05 for the first follower, ≤ 0.996 behind it).

    The analytic boundary is :func:`cacc_mpc.stability.min_stable_time_gap` of each linear
    law (the CACC's Winner spacing law without its Add-Ons, Ploeg's law, the unconstrained
    MPC), with the plant's lag and the V2V delay θ = the mean latency, on ``analytic_points``
    latencies over the studied range (plus the studied ones). The simulation's messages are
    also up to one broadcast period old when used, so its θ is larger than the mean latency.

    Columns of ``summary``: controller, latency_s, min_stable_time_gap_s (simulated),
    analytic_min_time_gap_s.
    """
    import pandas as pd

    options = _sweep_options(sweep_options)
    _check_out_dir(out_dir)
    for norm in norms:
        if norm not in ("l2", "linf"):
            raise ConfigError(f"norms must hold 'l2' and/or 'linf', got {norm!r}")
    factory = _with(oscillation_at_latency, period_s=period_s, loss=loss, n_vehicles=n_vehicles, duration_s=duration_s)
    window = _window(_duration(factory, duration_s), paper.GAIN_WINDOW_S)
    time_gaps = sorted(float(h) for h in time_gaps_s)
    grid: dict[str, list[Any]] = {
        "controller": list(controllers),
        "latency_s": list(latencies_s),
        "time_gap_s": list(time_gaps),
    }
    suffix = "" if include_first_follower else "_from_car2"
    gain_names = [f"string_gain_{n}_max{suffix}" for n in norms]
    runs = sweep(
        factory, grid, metrics=["collided", *gain_names, "rms_accel_mps2", "min_gap_m"], window_s=window, **options
    )
    gains_ok = np.ones(len(runs), dtype=bool)
    for name in gain_names:
        gains_ok &= pd.to_numeric(runs[name], errors="coerce").to_numpy(float) <= 1.0
    runs["passes"] = runs["status"].eq("ok").to_numpy() & gains_ok

    lag_s = float(getattr(factory().followers[0].plant, "lag_s", 0.5))  # the lag plant's τ
    passed = runs.groupby(["controller", "latency_s", "time_gap_s"])["passes"].all()  # every seed
    keys = [(c, lat) for c in controllers for lat in latencies_s]
    found = smallest_passing_search(  # the grid is swept already: the exact rule, no bisection
        keys, time_gaps, lambda points: [(bool(passed[(c, lat, h)]), "") for (c, lat), h in points], bisect=False
    )
    rows = [
        {
            "controller": controller,
            "latency_s": latency,
            "min_stable_time_gap_s": found[(controller, latency)][0],
            "analytic_min_time_gap_s": _analytic(controller, lag_s, latency),
        }
        for controller, latency in keys
    ]
    summary = pd.DataFrame(rows)
    analytic = _analytic_curve(controllers, lag_s, latencies_s, analytic_points)
    from ..plotting import loss_label

    loss_text = loss_label(paper.channel_for(min(latencies_s), loss))
    figure = _stability_figure(summary, analytic, time_gaps, norms, period_s, include_first_follower, loss_text)
    return _save(StudyResult("min_stable_time_gap_vs_latency", runs, summary, figure), out_dir)


def _analytic(controller: str, lag_s: float, delay_s: float) -> float:
    try:
        return float(stability.min_stable_time_gap(controller, lag_s, delay_s))
    except CaccError:  # a law without a linear string transfer function
        return math.nan


def _analytic_curve(
    controllers: Sequence[str], lag_s: float, latencies_s: Sequence[float], points: int
) -> pd.DataFrame:
    import pandas as pd

    lo, hi = min(latencies_s), max(latencies_s)
    delays = sorted({*np.linspace(lo, hi, max(points, 2)).round(6).tolist(), *latencies_s}) if points else []
    rows = [
        {"controller": c, "delay_s": d, "analytic_min_time_gap_s": _analytic(c, lag_s, d)}
        for c in controllers
        for d in delays
    ]
    return pd.DataFrame(rows, columns=["controller", "delay_s", "analytic_min_time_gap_s"])


def _stability_figure(
    summary: pd.DataFrame,
    analytic: pd.DataFrame,
    grid_s: Sequence[float],
    norms: Sequence[str],
    period_s: float,
    include_first_follower: bool,
    loss_text: str = "",
) -> Any:
    import matplotlib.pyplot as plt

    from ..plotting import controller_style

    fig, ax = plt.subplots(figsize=(7.0, 5.6))
    top = max(grid_s)
    which = "every follower" if include_first_follower else "from the 2nd follower"
    for controller in summary["controller"].unique():
        style = controller_style(controller)  # one colour, marker and line style per controller
        colour, marker = style["color"], style["marker"]
        sim = summary[summary["controller"] == controller]
        finite = sim[np.isfinite(sim["min_stable_time_gap_s"])]
        above = sim[~np.isfinite(sim["min_stable_time_gap_s"])]
        ax.plot(
            finite["latency_s"] * 1e3,
            finite["min_stable_time_gap_s"],
            ls="none",
            marker=marker,
            ms=7,
            color=colour,
            label=f"{controller} simulated",
        )
        if not above.empty:  # open markers at the top of the grid: no grid value passes
            ax.plot(above["latency_s"] * 1e3, [top] * len(above), ls="none", marker=marker, mfc="none", color=colour,
                    ms=10, mew=1.5)  # fmt: skip
        curve = analytic[analytic["controller"] == controller]
        if curve["analytic_min_time_gap_s"].notna().any():
            ax.plot(
                curve["delay_s"] * 1e3,
                curve["analytic_min_time_gap_s"],
                ls=style["linestyle"],
                lw=1.5,
                color=colour,
                marker=marker,  # small and open: the line, not a simulated point
                mfc="none",
                ms=4,
                markevery=0.12,
                label=f"{controller} analytic",
            )
    ax.set_xlabel("mean V2V latency [ms] (analytic: delay θ)")
    ax.set_ylabel("time gap h [s]")
    gains = " and ".join(n.upper().replace("LINF", "L∞") for n in norms)
    behind = "" if include_first_follower else " behind car 1"
    ax.set_title(
        f"paper oscillation T = {period_s:g} s: no collision, {gains} gains{behind} ≤ 1\n"
        + (f"V2V {loss_text}\n" if loss_text else "")
        + "(open marker at the top: no time gap of the grid passes)",
        fontsize=10,
    )
    ax.grid(True, alpha=0.3)
    ax.legend(
        fontsize=8,
        ncol=3,
        loc="upper center",
        bbox_to_anchor=(0.5, -0.16),
        title=f"simulated (markers): smallest passing time gap in simulation ({which})\n"
        "analytic (lines): analytic minimum string-stable time gap",
        title_fontsize=8,
    )
    fig.tight_layout()
    return fig


# --- braking against mu and h ----------------------------------------------------------------


def braking_vs_mu_and_h(
    mus: Sequence[float] = (0.5, 0.6, 0.7, 0.8, 1.0),
    time_gaps_s: Sequence[float] = (0.4, 0.6, 0.8, 1.1, 1.4),
    controllers: Sequence[str] = COMPARED_CONTROLLERS,
    *,
    duration_s: float | None = None,
    out_dir: str | os.PathLike[str] | None = None,
    **sweep_options: Any,
) -> StudyResult:
    """Min gap [m] and max deceleration [m/s²] of the worst follower in
    :func:`cacc_mpc.scenarios.paper_braking` against road μ and the time gap h [s].

    ``summary``: mean over seeds per controller, μ and h of ``min_gap_m``,
    ``max_decel_mps2`` and ``collided`` (share of runs). Figure: one heatmap per controller
    (rows) and metric (columns), h across and μ up, × where a run collided.
    """
    import pandas as pd

    options = _sweep_options(sweep_options)
    _check_out_dir(out_dir)
    factory = _with(scenarios.paper_braking, duration_s=duration_s)
    grid: dict[str, list[Any]] = {"controller": list(controllers), "mu": list(mus), "time_gap_s": list(time_gaps_s)}
    runs = sweep(factory, grid, metrics=["collided", "min_gap_m", "max_decel_mps2", "min_ttc_s"], **options)
    numeric = runs[["controller", "mu", "time_gap_s"]].copy()
    for col in ("min_gap_m", "max_decel_mps2"):
        numeric[col] = pd.to_numeric(runs[col], errors="coerce")
    numeric["collided"] = runs["status"].eq("collision").astype(float)
    summary = numeric.groupby(["controller", "mu", "time_gap_s"], sort=False).mean().reset_index()

    import matplotlib.pyplot as plt

    metrics = ("min_gap_m", "max_decel_mps2")
    fig, axes = plt.subplots(len(controllers), len(metrics), figsize=(10.0, 3.2 * len(controllers)), squeeze=False)
    for i, controller in enumerate(controllers):
        sel = runs[runs["controller"] == controller]
        for j, metric in enumerate(metrics):
            plots.heatmap(sel, "time_gap_s", "mu", metric, ax=axes[i, j], title=f"{controller}: {metric}")
            axes[i, j].set_xlabel("time gap h [s]")  # the grid names with their units
            axes[i, j].set_ylabel("road friction μ [–]")
    hits = bool(runs["status"].eq("collision").any()) if "status" in runs.columns else False
    fig.suptitle("paper braking: worst follower, mean over seeds" + (" (× collision)" if hits else ""))
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 0.97))
    return _save(StudyResult("braking_vs_mu_and_h", runs, summary, fig), out_dir)


# --- comfort, safety and capacity -------------------------------------------------------------


def tradeoff(
    controllers: Sequence[str] = COMPARED_CONTROLLERS,
    time_gaps_s: Sequence[float] = (0.4, 0.6, 0.8, 1.1, 1.5),
    *,
    mu: float = 0.8,
    period_s: float = 20.0,
    n_vehicles: int = 8,
    duration_s: float | None = None,
    out_dir: str | os.PathLike[str] | None = None,
    **sweep_options: Any,
) -> StudyResult:
    """Comfort, safety and capacity of each controller and time gap h [s].

    Comfort: the largest follower RMS acceleration [m/s²] in the paper's oscillation
    (period ``period_s``, window [130, 210] s cut at the run's end, the whole run when it
    ends before 130 s). Safety: the worst follower's max TTC⁻¹ [1/s] (and min TTC, min gap)
    in the paper's braking at μ = ``mu``. Capacity: TFC = 3600·v/(h·v + d_min + L)
    [vehicles/lane/h] at the oscillation's mean leader speed (80 km/h) with the controller's
    d_min and the car length (:func:`cacc_mpc.metrics.traffic_flow_capacity`).

    ``runs`` holds both sweeps (column ``scenario``), ``summary`` one row per controller and
    h. Figure: RMS acceleration against max TTC⁻¹, colour TFC, one marker per controller.
    """
    import pandas as pd

    options = _sweep_options(sweep_options)
    _check_out_dir(out_dir)
    osc = _with(scenarios.paper_oscillation, period_s=period_s, n_vehicles=n_vehicles, duration_s=duration_s)
    brk = _with(scenarios.paper_braking, mu=mu, duration_s=duration_s)
    grid: dict[str, list[Any]] = {"controller": list(controllers), "time_gap_s": list(time_gaps_s)}
    window = _window(_duration(osc, duration_s), scenarios.OSCILLATION_WINDOW_S)
    with _one_executor(options.get("executor", "processes"), options.get("address"), options.get("workers")) as addr:
        opts = {**options, "address": addr}
        comfort = sweep(osc, grid, metrics=["rms_accel_mps2", "tfc_vph", "collided"], window_s=window, **opts)
        safety = sweep(brk, grid, metrics=["max_ttc_inv_1ps", "min_ttc_s", "min_gap_m", "collided"], **opts)
    runs = pd.concat(
        [comfort.assign(scenario="paper_oscillation"), safety.assign(scenario="paper_braking")], ignore_index=True
    )
    runs.attrs = {k: comfort.attrs.get(k, 0) + safety.attrs.get(k, 0) for k in ("computed", "cached")}
    keys = ["controller", "time_gap_s"]

    def mean(frame: pd.DataFrame, cols: Sequence[str]) -> pd.DataFrame:
        out = frame[keys].copy()
        for c in cols:
            out[c] = pd.to_numeric(frame[c], errors="coerce").replace([np.inf], np.nan)
        out["collided"] = frame["status"].eq("collision").astype(float)
        return out.groupby(keys, sort=False).mean().reset_index()

    summary = mean(comfort, ["rms_accel_mps2", "tfc_vph"]).rename(columns={"collided": "collided_oscillation"})
    summary = summary.merge(
        mean(safety, ["max_ttc_inv_1ps", "min_ttc_s", "min_gap_m"]).rename(columns={"collided": "collided_braking"}),
        on=keys,
    )
    figure = _tradeoff_figure(summary, mu, period_s)
    return _save(StudyResult("tradeoff", runs, summary, figure), out_dir)


def _tradeoff_figure(summary: pd.DataFrame, mu: float, period_s: float) -> Any:
    import matplotlib.pyplot as plt
    from matplotlib.lines import Line2D

    from ..plotting import controller_style

    fig, ax = plt.subplots(figsize=(7.2, 4.8))
    tfc = summary["tfc_vph"].to_numpy(float)
    finite = tfc[np.isfinite(tfc)]
    vmin, vmax = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 1.0)
    scatter = None
    handles = []
    labels: list[tuple[str, float, float]] = []
    for controller in summary["controller"].unique():
        style = controller_style(controller)  # marker and line style tell the controllers apart
        sel = summary[summary["controller"] == controller].sort_values("time_gap_s")
        hit = (sel["collided_braking"] > 0) | (sel["collided_oscillation"] > 0)
        # a thin line in the controller's colour and style joins its time gaps in order of h
        ax.plot(sel["max_ttc_inv_1ps"], sel["rms_accel_mps2"], color=style["color"], ls=style["linestyle"], lw=0.9,
                zorder=1)  # fmt: skip
        scatter = ax.scatter(
            sel["max_ttc_inv_1ps"],
            sel["rms_accel_mps2"],
            c=sel["tfc_vph"],
            cmap="plasma",
            vmin=vmin,
            vmax=vmax if vmax > vmin else vmin + 1.0,
            marker=style["marker"],
            s=70,
            edgecolors=["red" if h else "black" for h in hit],
            linewidths=[2.0 if h else 0.6 for h in hit],
            zorder=2,
        )
        labels += [(f"{r.time_gap_s:g}", r.max_ttc_inv_1ps, r.rms_accel_mps2) for r in sel.itertuples(index=False)]
        handles.append(Line2D([], [], marker=style["marker"], mfc="grey", mec="black", ms=7, color=style["color"],
                              ls=style["linestyle"], lw=0.9, label=controller))  # fmt: skip
    if scatter is not None:
        fig.colorbar(scatter, ax=ax, label="traffic-flow capacity [veh/h/lane]")
    ax.set_xlabel(f"max TTC⁻¹ of the worst follower, paper braking μ = {mu:g} [1/s] (right: less safe)")
    ax.set_ylabel(f"largest follower RMS accel., oscillation T = {period_s:g} s [m/s²]")
    ax.set_title("comfort / safety / capacity (labels: h [s]; red edge: a collision)")
    ax.grid(True, alpha=0.3)
    ax.legend(handles=handles, fontsize=8, title="controller (its h joined in order)", title_fontsize=8)
    fig.tight_layout()
    place_labels(ax, labels)
    return fig


_LABEL_OFFSETS_PT = (
    (4, 3),
    (4, -10),
    (-12, 3),
    (-12, -10),
    (6, 11),
    (-16, 11),
    (6, -18),
    (-16, -18),
    (14, -4),
    (-22, -4),
)
"""Offsets [points] tried in turn for a point's label by :func:`place_labels`."""


def place_labels(ax: Any, labels: Sequence[tuple[str, float, float]], fontsize: float = 7) -> list[Any]:
    """Annotate each (text, x, y) beside its point at the first offset of
    :data:`_LABEL_OFFSETS_PT` where it overlaps no label placed before it, nor the axes'
    legend (the last offset tried if none is free): labels of points that lie close together
    do not print over one another."""
    renderer = ax.figure.canvas.get_renderer()
    legend = ax.get_legend()
    taken = [legend.get_window_extent(renderer)] if legend is not None else []
    placed = []
    for text, x, y in labels:
        if not (np.isfinite(x) and np.isfinite(y)):
            continue
        for dx, dy in _LABEL_OFFSETS_PT:
            note = ax.annotate(text, (x, y), fontsize=fontsize, xytext=(dx, dy), textcoords="offset points")
            box = note.get_window_extent(renderer)
            if not any(box.overlaps(other) for other in taken):
                break
            note.remove()
        else:
            note = ax.annotate(text, (x, y), fontsize=fontsize, xytext=_LABEL_OFFSETS_PT[0], textcoords="offset points")
            box = note.get_window_extent(renderer)
        taken.append(box)
        placed.append(note)
    return placed


STUDIES: dict[str, Callable[..., StudyResult]] = {
    "min_stable_time_gap_vs_latency": min_stable_time_gap_vs_latency,
    "braking_vs_mu_and_h": braking_vs_mu_and_h,
    "tradeoff": tradeoff,
}
"""The built-in studies by name (the CLI's ``study NAME``)."""

QUICK: dict[str, dict[str, Any]] = {
    "min_stable_time_gap_vs_latency": {
        "latencies_s": (0.02, 0.1),
        "controllers": ("ploeg",),
        "time_gaps_s": (0.4, 0.8, 1.2),
        "n_vehicles": 3,
        "duration_s": 170.0,
        "analytic_points": 3,
    },
    "braking_vs_mu_and_h": {"mus": (0.5, 0.8), "time_gaps_s": (0.6, 1.1), "controllers": ("acc",), "duration_s": 170.0},
    "tradeoff": {"controllers": ("acc", "ploeg"), "time_gaps_s": (0.6, 1.1), "n_vehicles": 3, "duration_s": 170.0},
}
"""Tiny grids with short runs (seconds): the CLI's ``study NAME --quick``."""
