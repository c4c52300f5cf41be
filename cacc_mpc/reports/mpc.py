"""The MPC's results on the paper's runs, its linear analysis, its speed and the smallest safe
and string-stable time gap under 5G latency and loss, written into ``docs/mpc.md``.

- :func:`braking_table`, :func:`oscillation_table`: the MPC at its default h = 0.6 s on
  the paper's braking (μ = 0.8, 0.5) and oscillation (T = 40 s, 20 s) runs, every follower;
- :func:`analysis_table`: peak |Γ| and the smallest string-stable h of the unconstrained
  MPC law against the V2V delay (:mod:`cacc_mpc.stability`);
- :func:`time_gap_study`: for each latency and packet loss, the smallest time gap on a grid
  at which a controller passes :func:`passes` (no collision in both braking runs, every
  follower's L2 and L∞ acceleration string gain ≤ 1 in both oscillations);
- :func:`write_report`: fills the shipped template ``mpc.md``; :func:`write` puts it into a
  folder (``cacc-mpc docs mpc``).

Its runs do not go through :func:`cacc_mpc.studies.sweep`: the time-gap search is a
bisection (each run decided by the one before, not a grid), the oscillation table needs the
whole results (per-step solve times, the spacing error of every car) and times the runs, and
the solver table replays recorded QP steps rather than simulating. The search keeps its own
process pool; its table is cached as a CSV beside the document.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import metrics, scenarios, stability
from ..channel import ChannelConfig
from ..constants import GRAVITY_MPS2 as GRAVITY_MPS2  # re-exported by mpc_report
from ..constants import grip_accel_limits_mps2
from ..controllers import MPCConfig, controller_config
from ..paper import (
    GAIN_WINDOW_S,
    LATENCIES_S,
    LOSSES,
    PAPER_CACC_RMS_MPS2,
    PAPER_WINDOW_S,
    TIME_GAP_GRID_S,
    channel_for,
)
from ..result import Result
from ..simulation import simulate
from .markdown import fill, markdown_table, read_template, template_path, write_text

NAME = "mpc.md"
TEMPLATE = template_path(NAME)
"""The report's prose with ``${name}`` placeholders (package data of :mod:`cacc_mpc.reports`)."""
STUDY_CONTROLLERS = ("mpc", "cacc", "ploeg")


def _jerk_mps3(result: Result, period_s: float) -> np.ndarray:
    step = round(period_s / result.step_s)
    cmd = result.accel_cmd_mps2[1:, ::step]
    return np.diff(cmd, axis=1) / period_s


def braking_table(config: MPCConfig | None = None) -> pd.DataFrame:
    """Every follower of the paper's braking at μ = 0.8 and 0.5 with the MPC."""
    config = MPCConfig() if config is None else config
    rows = []
    for mu in (0.8, 0.5):
        result = simulate(scenarios.paper_braking(mu=mu, controller=config))
        summary = metrics.summarize(result).set_index("vehicle")
        jerk = _jerk_mps3(result, config.sample_period_s)
        lo, _ = grip_accel_limits_mps2(mu, config.accel_min_mps2, config.accel_max_mps2)
        for car in range(1, result.n_vehicles):
            cmd = result.accel_cmd_mps2[car, :: round(config.sample_period_s / result.step_s)]
            rows.append(
                {
                    "mu": mu,
                    "car": car,
                    "collided": bool(summary.loc[car, "collided"]),
                    "min_gap_m": summary.loc[car, "min_gap_m"],
                    "max_decel_mps2": summary.loc[car, "max_decel_mps2"],
                    "min_spacing_error_m": summary.loc[car, "min_spacing_error_m"],
                    "min_cmd_mps2": float(np.nanmin(cmd)),
                    "grip_limit_mps2": lo,
                    "min_jerk_mps3": float(np.nanmin(jerk[car - 1])),
                    "max_jerk_mps3": float(np.nanmax(jerk[car - 1])),
                }
            )
    return pd.DataFrame(rows)


def oscillation_table(config: MPCConfig | None = None) -> tuple[pd.DataFrame, dict[float, Result]]:
    """Per follower: L2 and L∞ string gains in [130, 300] s, RMS acceleration and RMS spacing
    error in [130, 210] s, for T = 40 s and 20 s (and the results)."""
    config = MPCConfig() if config is None else config
    rows, results = [], {}
    for period in (40.0, 20.0):
        start = time.perf_counter()
        result = simulate(scenarios.paper_oscillation(period_s=period, controller=config))
        wall = time.perf_counter() - start
        results[period] = result
        l2 = metrics.string_gain(result, window_s=GAIN_WINDOW_S)
        linf = metrics.string_gain(result, norm="linf", window_s=GAIN_WINDOW_S)
        summary = metrics.summarize(result, window_s=PAPER_WINDOW_S).set_index("vehicle")
        mask = result.window_mask(PAPER_WINDOW_S)
        error = metrics.spacing_error_m(result)
        for car in range(1, result.n_vehicles):
            rows.append(
                {
                    "period_s": period,
                    "car": car,
                    "l2_gain": l2[car - 1],
                    "linf_gain": linf[car - 1],
                    "rms_accel_mps2": summary.loc[car, "rms_accel_mps2"],
                    "rms_spacing_error_m": float(np.sqrt(np.nanmean(error[car, mask] ** 2))),
                    "wall_time_s": wall,
                }
            )
    return pd.DataFrame(rows), results


def solver_table(window_s: tuple[float, float] = (148.0, 160.0)) -> pd.DataFrame:
    """Every solver on the recorded solves of the wet braking in ``window_s`` (where the
    input, jerk and soft rows are active): failures, the largest |u_0 − u_0(DAQP)| and the
    median and p99 time of the solver call. CasADi (IPOPT) on 20 solves spread over the window."""
    from ..controllers.mpc.replay import record_steps, replay
    from ..controllers.mpc.solvers import installed_qpsolvers

    records = [
        r
        for r in record_steps(scenarios.paper_braking(mu=0.5, controller="mpc", duration_s=window_s[1]))
        if window_s[0] <= r.time_s <= window_s[1]
    ]
    reference = np.array([r.first_input_mps2 for r in records])
    cases: list[tuple[str, MPCConfig, int]] = [("daqp (condensed, workspace)", MPCConfig(), len(records))]
    cases.append(("osqp (sparse, workspace)", MPCConfig(solver="osqp"), len(records)))
    cases += [
        (f"qpsolvers {n} (condensed)", MPCConfig(solver=n), len(records))
        for n in installed_qpsolvers()
        if n not in ("daqp", "osqp")
    ]
    cases.append(("casadi ipopt", MPCConfig(backend="casadi"), 20))
    rows = []
    for label, config, count in cases:
        pick = np.linspace(0, len(records) - 1, count).round().astype(int) if count < len(records) else np.arange(count)
        subset = [records[i] for i in pick]
        out = replay(subset, config)
        diff = np.abs(out.first_input_mps2 - reference[pick])
        rows.append(
            {
                "solver": label,
                "solves": count,
                "active": sum(r.active() for r in subset),
                "failed": int(np.isnan(diff).sum()),
                "max_abs_diff_mps2": float(np.nanmax(diff)),
                "median_us": float(np.median(out.solve_time_s) * 1e6),
                "p99_us": float(np.percentile(out.solve_time_s, 99) * 1e6),
            }
        )
    return pd.DataFrame(rows)


def degraded_table(config: MPCConfig | None = None) -> pd.DataFrame:
    """The paper's braking with V2V switched off (radar only, ``Mode.SPACING_DEGRADED``)."""
    config = MPCConfig() if config is None else config
    rows = []
    for mu in (0.8, 0.5):
        result = simulate(scenarios.paper_braking(mu=mu, controller=config, channel=ChannelConfig(enabled=False)))
        gaps = np.nanmin(result.gap_m[1:], axis=1)
        rows.append({"mu": mu, "collided": result.collided, **{f"min_gap_car{i + 1}_m": g for i, g in enumerate(gaps)}})
    return pd.DataFrame(rows)


def analysis_table(delays_s: Iterable[float] = (0.0, 0.02, 0.05, 0.1, 0.2, 0.4), lag_s: float = 0.5) -> pd.DataFrame:
    """Peak |Γ| at h = 0.6 s and the smallest string-stable h of the linear MPC law, with the
    default decaying extrapolation of the broadcast acceleration and with it held over the
    horizon; Ploeg's smallest string-stable h beside them."""
    decay, hold = MPCConfig(), MPCConfig(preview_extrapolation="hold")
    bounds = (0.05, 3.0)
    rows = []
    for delay in delays_s:
        rows.append(
            {
                "delay_s": delay,
                "peak_gain_decay": stability.peak_string_gain(decay, lag_s, delay),
                "min_stable_h_decay_s": stability.min_stable_time_gap(decay, lag_s, delay, time_gap_bounds_s=bounds),
                "peak_gain_hold": stability.peak_string_gain(hold, lag_s, delay),
                "min_stable_h_hold_s": stability.min_stable_time_gap(hold, lag_s, delay, time_gap_bounds_s=bounds),
                "ploeg_min_stable_h_s": stability.min_stable_time_gap("ploeg", lag_s, delay),
            }
        )
    return pd.DataFrame(rows)


def passes(controller: str, time_gap_s: float, channel: ChannelConfig) -> tuple[bool, str]:
    """(ok, why not): no collision in the braking at μ = 0.8 and 0.5, and every follower's
    L2 and L∞ acceleration gain ≤ 1 in [130, 300] s of both oscillations."""
    config = controller_config(controller, time_gap_s=time_gap_s)
    for mu in (0.8, 0.5):
        result = simulate(scenarios.paper_braking(mu=mu, controller=config, channel=channel))
        if result.collided:
            return False, f"collision at mu={mu}"
    for period in (40.0, 20.0):
        result = simulate(scenarios.paper_oscillation(period_s=period, controller=config, channel=channel))
        if result.collided:
            return False, f"collision in the T={period:g} s oscillation"
        for norm in ("l2", "linf"):
            gain = float(np.max(metrics.string_gain(result, norm=norm, window_s=GAIN_WINDOW_S)))
            if not gain <= 1.0:
                return False, f"{norm} gain {gain:.4f} at T={period:g} s"
    return True, ""


def smallest_passing_time_gap(
    controller: str, latency_s: float, loss: float, grid_s: tuple[float, ...] = TIME_GAP_GRID_S
) -> dict[str, Any]:
    """Bisection on ``grid_s`` for the smallest h that :func:`passes` (assumes that a larger
    gap passes whenever a smaller one does); inf when even the largest fails."""
    channel = channel_for(latency_s, loss)
    lo, hi = -1, len(grid_s) - 1  # grid_s[lo] fails (virtual), grid_s[hi] to be checked
    ok, why = passes(controller, grid_s[hi], channel)
    if not ok:
        return {"controller": controller, "latency_s": latency_s, "loss": loss, "time_gap_s": math.inf, "why": why}
    reason_below = "below the grid"
    while hi - lo > 1:
        mid = (lo + hi) // 2
        ok, why = passes(controller, grid_s[mid], channel)
        if ok:
            hi = mid
        else:
            lo, reason_below = mid, why
    return {
        "controller": controller,
        "latency_s": latency_s,
        "loss": loss,
        "time_gap_s": grid_s[hi],
        "why": reason_below,
    }


def _study_job(args: tuple[str, float, float]) -> dict[str, Any]:
    return smallest_passing_time_gap(*args)


def time_gap_study(
    controllers: Iterable[str] = STUDY_CONTROLLERS,
    latencies_s: Iterable[float] = LATENCIES_S,
    losses: Iterable[float] = LOSSES,
    workers: int = 2,
    progress: Callable[[str], None] | None = None,
) -> pd.DataFrame:
    """:func:`smallest_passing_time_gap` for every controller, latency and loss, on
    ``workers`` processes. Columns: controller, latency_s, loss, time_gap_s, why (the
    failure just below it)."""
    jobs = [(c, lat, loss) for c in controllers for lat in latencies_s for loss in losses]
    rows = []
    with ProcessPoolExecutor(max_workers=workers) as pool:
        for k, row in enumerate(pool.map(_study_job, jobs), start=1):
            rows.append(row)
            if progress is not None:
                progress(
                    f"time-gap study {k}/{len(jobs)}: {row['controller']} {row['latency_s'] * 1e3:g} ms "
                    f"{row['loss'] * 100:g} % -> {row['time_gap_s']}"
                )
    return pd.DataFrame(rows)


def study_markdown(study: pd.DataFrame) -> str:
    """Rows latency × loss, one column per controller: the smallest passing h [s], and what
    failed one grid step below it."""
    table = study.pivot_table(index=["latency_s", "loss"], columns="controller", values="time_gap_s")
    reasons = study.pivot_table(index=["latency_s", "loss"], columns="controller", values="why", aggfunc="first")
    for name in reasons.columns:
        table[f"{name}: fails below by"] = reasons[name]
    table = table.reset_index()
    table["latency_ms"] = (table.pop("latency_s") * 1e3).round().astype(int)
    table["loss_pct"] = (table.pop("loss") * 100).round().astype(int)
    names = [c for c in STUDY_CONTROLLERS if c in table.columns]
    cols = ["latency_ms", "loss_pct", *names, *[f"{c}: fails below by" for c in names]]
    return markdown_table(table[cols])


def write_report(
    doc_path: str | Path,
    *,
    study_csv: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
) -> Path:
    """Compute every table and fill the template into ``doc_path``.

    ``study_csv``: where the time-gap study is cached (read if it exists, else computed and
    written); None computes it without caching.
    """
    say = progress or (lambda _m: None)
    config = MPCConfig()
    say("braking runs")
    braking = braking_table(config)
    say("oscillation runs")
    oscillation, results = oscillation_table(config)
    say("linear analysis")
    analysis = analysis_table()
    say("solvers on recorded steps")
    solvers = solver_table()
    degraded = degraded_table(config)
    csv = Path(study_csv) if study_csv is not None else None
    if csv is not None and csv.exists():
        study = pd.read_csv(csv)
    else:
        study = time_gap_study(progress=say)
        if csv is not None:
            study.to_csv(csv, index=False)
    solve_us, setup_us = {}, {}
    for period, r in results.items():
        per_car = [row[np.isfinite(row)] * 1e6 for row in r.solve_time_s[1:]]
        setup_us[period] = max(float(row[0]) for row in per_car)  # the first solve sets up the workspace
        solve_us[period] = np.concatenate([row[1:] for row in per_car])
    values: dict[str, Any] = {
        "braking_table": markdown_table(braking.round(3)),
        "oscillation_table": markdown_table(oscillation.drop(columns="wall_time_s").round(4)),
        "analysis_table": markdown_table(analysis.round(4)),
        "study_table": study_markdown(study),
        "study_rows": len(study),
        "linf40_binding": int(study["why"].astype(str).str.match(r"linf gain .* at T=40 s").sum()),
        "solver_table": markdown_table(solvers.round(6)),
        "degraded_table": markdown_table(degraded.round(2)),
        "osqp_failed": int(solvers.loc[solvers["solver"].str.startswith("osqp"), "failed"].iloc[0]),
        "osqp_solves": int(solvers.loc[solvers["solver"].str.startswith("osqp"), "solves"].iloc[0]),
        "horizon": config.horizon,
        "time_gap_s": config.time_gap_s,
        "sample_hz": round(1.0 / config.sample_period_s),
        "solver": config.solver,
        "braking_min_gap_m": f"{braking['min_gap_m'].min():.2f}",
        "braking_worst_car": int(braking.loc[braking["min_gap_m"].idxmin(), "car"]),
        "braking_worst_mu": braking.loc[braking["min_gap_m"].idxmin(), "mu"],
        "any_collision": "a collision" if braking["collided"].any() else "no collision",
    }
    for period, tag in ((40.0, "40"), (20.0, "20")):
        rows = oscillation[oscillation["period_s"] == period]
        last = rows.iloc[-1]
        values[f"rms8_{tag}"] = f"{last['rms_accel_mps2']:.4f}"
        values[f"paper_{tag}"] = PAPER_CACC_RMS_MPS2[period]
        values[f"below_paper_pct_{tag}"] = f"{100 * (1 - last['rms_accel_mps2'] / PAPER_CACC_RMS_MPS2[period]):.1f}"
        values[f"se8_{tag}"] = f"{last['rms_spacing_error_m']:.3f}"
        values[f"max_l2_{tag}"] = f"{rows['l2_gain'].max():.4f}"
        values[f"max_linf_{tag}"] = f"{rows['linf_gain'].max():.4f}"
        values[f"wall_{tag}"] = f"{last['wall_time_s']:.1f}"
        values[f"solve_median_us_{tag}"] = f"{np.median(solve_us[period]):.1f}"
        values[f"solve_p99_us_{tag}"] = f"{np.percentile(solve_us[period], 99):.1f}"
        values[f"solve_max_us_{tag}"] = f"{np.max(solve_us[period]):.0f}"
        values[f"setup_max_us_{tag}"] = f"{setup_us[period]:.0f}"
    return write_text(Path(doc_path), fill(read_template(NAME), values, NAME))


def write(out_dir: Path, progress: Callable[[str], None] | None = None) -> Path:
    """Write ``out_dir/mpc.md``; the time-gap study is read from (or cached into)
    ``out_dir/mpc_time_gap_study.csv``: delete that file to search again (about 15 minutes on
    two cores)."""
    out_dir = Path(out_dir)
    return write_report(out_dir / NAME, study_csv=out_dir / "mpc_time_gap_study.csv", progress=progress)
