"""The MPC's results on the paper's runs, its validation out of sample, its linear analysis,
its speed and the smallest safe and string-stable time gap under 5G latency and loss, written
into ``docs/mpc.md``.

- :func:`braking_table`, :func:`oscillation_table`: the MPC at its default h = 0.6 s on
  the paper's braking (μ = 0.8, 0.5) and oscillation (T = 40 s, 20 s) runs, every follower;
- :func:`ensemble_runs` and :func:`safety_table` / :func:`string_table`: the MPC beside the
  CACC with Add-Ons and Ploeg over ``seeds`` seeds on the tuning set and the validation set
  (:mod:`cacc_mpc.studies.validation_runs`), summarised by
  :func:`cacc_mpc.studies.ensemble_table` (collision count with its Clopper–Pearson
  interval, min gap's minimum and 5th percentile, worst and mean string gains);
- :func:`effective_time_gap_table`: the time gap (gap − d_min)/v the MPC keeps in steady
  following at several speeds and road μ;
- :func:`comfort_spacing_table` and :func:`comfort_spacing_figure`: the 8th car's RMS
  acceleration against its RMS spacing error over a grid of the MPC's weights, with the
  CACC and Ploeg on the same axes;
- :func:`analysis_table`: peak |Γ| and the smallest string-stable h of the unconstrained
  MPC law against the V2V delay (:mod:`cacc_mpc.stability`);
- :func:`time_gap_study`: for each latency, packet loss and loss model (the paper's and
  Gilbert–Elliott bursts), the smallest time gap on a grid at which a controller passes
  :func:`passes` (no collision in both braking runs, every follower's L2 and L∞
  acceleration string gain ≤ 1 in both oscillations), by the one search of
  :func:`cacc_mpc.studies.smallest_passing_search`;
- :func:`write_report`: fills the shipped template ``mpc.md``; :func:`write` puts it into a
  folder (``cacc-mpc docs mpc``).

Every many-run part goes through :func:`cacc_mpc.studies.sweep` (its run cache, process
executor and progress): a re-run with the same cache folder computes nothing again. The
single-run tables (every follower's jerk and commands, the per-step solve times and the wall
time of a run) need whole results and call :func:`~cacc_mpc.simulation.simulate` directly;
the solver table replays recorded QP steps rather than simulating.
"""

from __future__ import annotations

import dataclasses
import math
import os
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import metrics, plotting, scenarios, stability
from ..channel import ChannelConfig
from ..constants import grip_accel_limits_mps2
from ..controllers import MPCConfig, SolverStatus, controller_config
from ..controllers.mpc.config import (
    build_qp,
    connected_config,
    connected_rows_gap_m,
    connected_time_gap_s,
    model_lag_max_of,
    planning_config,
)
from ..controllers.mpc.linear import SampledStringResponse
from ..controllers.settings import SpacingSettings
from ..leader import ConstantSpeed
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
from ..road import RoadFriction
from ..scenario import LeaderSpec, Scenario, VehicleSpec
from ..sensors import RadarConfig
from ..simulation import simulate
from ..studies import (
    TUNING_RUNS,
    VALIDATION_RUNS,
    NamedRun,
    clopper_pearson,
    ensemble_table,
    run_scenarios,
    smallest_passing_search,
)
from .markdown import fill, markdown_table, read_template, template_path, write_text

NAME = "mpc.md"
TEMPLATE = template_path(NAME)
"""The report's prose with ``${name}`` placeholders (package data of :mod:`cacc_mpc.reports`)."""
STUDY_CONTROLLERS = ("mpc", "cacc", "ploeg")
ENSEMBLE_TIME_GAP_S = 0.6
"""The time gap of every controller in the ensemble tables [s]: the MPC's and the paper's CACC's."""
DEFAULT_SEEDS = 20
"""Seeds of the ensemble tables: 0 collisions in 20 runs bound the collision probability by
0.168 at 95 % (Clopper–Pearson)."""
DEFAULT_OSCILLATION_SEEDS = 5
"""Seeds of the oscillation ensemble: a 300 s MPC oscillation of 8 or 20 cars costs 3–5 s of CPU,
so 20 seeds of its 18 runs × 3 laws would take about an hour on two cores; the MPC's string
gains over 20 seeds (more periods, 20 cars, a slower plant, a random leader) are in
``docs/mpc_connected.md`` (:mod:`cacc_mpc.reports.mpc_connected`)."""
LOSS_MODELS = ("delay", "gilbert_elliott")
"""The time-gap study's loss models: the paper's (a lost message arrives one broadcast period
late) and Gilbert–Elliott bursts (mean burst length ``ChannelConfig.burst_mean_length``)."""
CPU_ROUNDS = 3
"""Interleaved runs of the MPC and the CTG law whose best CPU times are compared."""
FIGURE = "figures/mpc_comfort_spacing.png"
"""The comfort–spacing figure, relative to the document's folder."""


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
    """Per follower: L2 and L∞ string gains in [130, 300] s, RMS acceleration, RMS spacing
    error and the time gap kept (the mean of (gap − d_min)/v) in [130, 210] s, for T = 40 s and
    20 s (and the results)."""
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
        kept_h = (result.gap_m[:, mask] - result.standstill_gap_m[:, None]) / result.speed_mps[:, mask]
        for car in range(1, result.n_vehicles):
            rows.append(
                {
                    "period_s": period,
                    "car": car,
                    "l2_gain": l2[car - 1],
                    "linf_gain": linf[car - 1],
                    "rms_accel_mps2": summary.loc[car, "rms_accel_mps2"],
                    "rms_spacing_error_m": float(np.sqrt(np.nanmean(error[car, mask] ** 2))),
                    "kept_h_s": float(np.mean(kept_h[car])),
                    "wall_time_s": wall,
                }
            )
    return pd.DataFrame(rows), results


def osqp_closed_loop(mu: float = 0.5) -> dict[str, float]:
    """The paper's braking at ``mu`` with ``solver="osqp"`` beside the default (DAQP): the
    largest difference of any follower's command over the whole run [m/s²] and OSQP's
    fallbacks (10 Hz samples)."""
    sc = scenarios.paper_braking(mu=mu, controller="mpc")
    osqp_run = simulate(dataclasses.replace(sc, followers=tuple(
        dataclasses.replace(f, controller=MPCConfig(solver="osqp")) for f in sc.followers
    )))  # fmt: skip
    default = simulate(sc)
    diff = np.abs(osqp_run.accel_cmd_mps2[1:] - default.accel_cmd_mps2[1:])
    fallbacks = int((osqp_run.solver_status[1:, ::10] == SolverStatus.FALLBACK).sum())
    return {"max_cmd_diff_mps2": float(np.nanmax(diff)), "fallbacks": fallbacks}


def solver_table(window_s: tuple[float, float] = (148.0, 160.0)) -> pd.DataFrame:
    """Every solver on the recorded solves of the wet braking in ``window_s`` (where the
    input, jerk and soft rows are active): failures, the largest |u_0 − u_0(DAQP)| and the
    median and p99 time of the solver call. CasADi (IPOPT) on 20 solves spread over the window."""
    from ..bench import record_steps
    from ..controllers.mpc.replay import replay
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


def radar_only_stops(degraded_time_gaps_s: Sequence[float | None] = (None, 1.2)) -> pd.DataFrame:
    """V2V switched off, the leader braking from 90 and 130 km/h to a standstill at μg for
    μ ∈ {0.3, 0.5, 0.8, 1.0} (seed 0): the smallest gap of any follower and whether one
    collided, for each radar-only time gap (``degraded_time_gap_s``; None: the default)."""
    rows = []
    for gap in degraded_time_gaps_s:
        config = MPCConfig(degraded_time_gap_s=gap)
        for mu in (0.3, 0.5, 0.8, 1.0):
            for speed in (90.0, 130.0):
                sc = scenarios.braking_to_standstill(
                    config, mu=mu, decel_fraction=1.0, initial_speed_kmh=speed, channel=ChannelConfig(enabled=False),
                    leader_lag_s=None,  # a lag-free leader: its braking steps to μg, the radar's hardest case
                )  # fmt: skip
                result = simulate(sc)
                rows.append(
                    {
                        "degraded_time_gap_s": "default" if gap is None else gap,
                        "mu": mu,
                        "speed_kmh": speed,
                        "collided": result.collided,
                        "min_gap_m": float(np.nanmin(result.gap_m[1:])),
                    }
                )
    return pd.DataFrame(rows)


NOISE_SPEED_KMH = 100.0
NOISE_DURATION_S = 150.0
NOISE_STEADY_FROM_S = 30.0
"""Steady following of the radar-noise table: the speed [km/h], the run [s] and the time from
which it is steady [s] (the run starts at the connected gap; without V2V the MPC first opens
it to its radar-only planning gap at the comfort rate)."""


def noisy_steady_following(controller: str, noise_std_mps: float, v2v: bool) -> Scenario:
    """4 cars behind a leader at a constant :data:`NOISE_SPEED_KMH` for
    :data:`NOISE_DURATION_S`, every follower's radar with range-rate noise ``noise_std_mps``,
    V2V on or off."""
    sc = scenarios.braking_to_standstill(
        controller,
        n_vehicles=4,
        initial_speed_kmh=NOISE_SPEED_KMH,
        radar=RadarConfig(range_rate_noise_std_mps=noise_std_mps),
        channel=ChannelConfig(enabled=v2v),
    )
    leader = dataclasses.replace(sc.leader, profile=ConstantSpeed(NOISE_SPEED_KMH / 3.6))
    return dataclasses.replace(sc, leader=leader, duration_s=NOISE_DURATION_S)


RMS_FLOOR_MPS2 = 1.0e-3
"""Below this RMS acceleration [m/s²] a follower in steady following is still: no ratio is
formed with it."""
NOISE_SEEDS = 5
"""Seeds of the radar-noise table (the radar's and the channel's draws)."""


def _noise_metrics(result: Result) -> dict[str, float]:
    """Of every follower: the longest time in an emergency [s] (0 for a law without the
    diagnostic), the lowest command and speed, and the largest RMS acceleration from
    :data:`NOISE_STEADY_FROM_S` on."""
    emergency = result.diagnostics.get("emergency")
    step_s = float(result.time_s[1] - result.time_s[0])
    steady = result.time_s >= NOISE_STEADY_FROM_S
    return {
        "emergency_s": 0.0 if emergency is None else float(np.nansum(emergency[1:], axis=1).max() * step_s),
        "min_cmd_mps2": float(np.nanmin(result.accel_cmd_mps2[1:])),
        "min_speed_mps": float(np.nanmin(result.speed_mps[1:])),
        "rms_accel_mps2": float(np.sqrt(np.nanmean(result.accel_mps2[1:, steady] ** 2, axis=1)).max()),
    }


def radar_noise_table(
    noise_stds_mps: Sequence[float] = (0.0, 0.1, 0.2, 0.3), seeds: int = NOISE_SEEDS, **sweep_options: Any
) -> pd.DataFrame:
    """Steady following (:func:`noisy_steady_following`) with the radar's range-rate noise σ,
    V2V on and off, the MPC beside the CACC with Add-Ons, seeds 0 … ``seeds`` − 1: the seeds
    in which an MPC follower was in an emergency, the longest such time, the MPC's lowest
    command and speed (over the seeds), and the largest RMS acceleration of any follower from
    :data:`NOISE_STEADY_FROM_S` on, both laws' mean over the seeds and the largest ratio of a
    seed. Without V2V the emergency test reads the predecessor's braking from the noisy radar,
    so this is where false emergencies show (an ordinary automotive radar: σ ≈ 0.2 m/s)."""
    cases = [(v2v, std, law) for v2v in (True, False) for std in noise_stds_mps for law in ("mpc", "cacc")]
    table = run_scenarios(
        [noisy_steady_following(law, std, v2v) for v2v, std, law in cases],
        seeds=range(seeds),
        metrics=["collided", _noise_metrics],
        **sweep_options,
    )
    table["v2v"] = [cases[k][0] for k in table["case"]]
    table["std"] = [cases[k][1] for k in table["case"]]
    table["law"] = [cases[k][2] for k in table["case"]]
    rows = []
    for v2v in (True, False):
        for std in noise_stds_mps:
            mpc = table[(table["v2v"] == v2v) & (table["std"] == std) & (table["law"] == "mpc")].sort_values("seed")
            cacc = table[(table["v2v"] == v2v) & (table["std"] == std) & (table["law"] == "cacc")].sort_values("seed")
            cacc_rms = cacc["rms_accel_mps2"].to_numpy(float)
            # a ratio of two RMS values of rounding noise (steady following without any noise) says nothing
            ratio = np.where(cacc_rms > RMS_FLOOR_MPS2, mpc["rms_accel_mps2"].to_numpy(float) / cacc_rms, math.nan)
            rows.append(
                {
                    "v2v": "on" if v2v else "off",
                    "range_rate_noise_mps": std,
                    "seeds_with_emergency": f"{int((mpc['emergency_s'] > 0).sum())} of {len(mpc)}",
                    "max_emergency_s": float(mpc["emergency_s"].max()),
                    "min_cmd_mps2": float(mpc["min_cmd_mps2"].min()),
                    "min_speed_mps": float(mpc["min_speed_mps"].min()),
                    "mpc_rms_accel_mps2": float(mpc["rms_accel_mps2"].mean()),
                    "cacc_rms_accel_mps2": float(cacc["rms_accel_mps2"].mean()),
                    "max_rms_ratio": float(np.max(ratio)) if np.isfinite(ratio).all() else math.nan,
                    "collided": bool(mpc["collided"].any() or cacc["collided"].any()),
                }
            )
    return pd.DataFrame(rows)


def cpu_time_ratio(rounds: int = 3) -> dict[str, float]:
    """CPU time of the 8-car T = 20 s oscillation with the MPC and with the CTG law
    (h = 1.2 s), the best of ``rounds`` interleaved runs each [s], and their ratio."""
    runs = {
        "mpc": scenarios.paper_oscillation(period_s=20.0, controller="mpc"),
        "ctg": scenarios.paper_oscillation(period_s=20.0, controller="ctg", time_gap_s=1.2),
    }
    simulate(scenarios.paper_oscillation(period_s=20.0, controller="mpc", duration_s=10.0))  # imports, caches
    best = dict.fromkeys(runs, math.inf)
    for _ in range(rounds):
        for name, scenario in runs.items():
            start = time.process_time()
            simulate(scenario)
            best[name] = min(best[name], time.process_time() - start)
    return {"mpc_cpu_s": best["mpc"], "ctg_cpu_s": best["ctg"], "ratio": best["mpc"] / best["ctg"]}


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


def study_channel(latency_s: float, loss: float, loss_model: str = "delay") -> ChannelConfig:
    """:func:`cacc_mpc.paper.channel_for` with ``loss_model`` (``"delay"``: the paper's,
    ``"gilbert_elliott"``: bursts of the channel's default mean length at the same loss rate)."""
    channel = channel_for(latency_s, loss)
    return channel if loss_model == channel.loss_model else dataclasses.replace(channel, loss_model=loss_model)


StudyKey = tuple[str, float, float, str]
"""(controller, latency_s, loss, loss_model) of one search."""


def _gain_metrics(result: Result) -> dict[str, float]:
    """Every follower's largest L2 and L∞ gain in the gain window, NaN kept (a NaN fails, as
    in :func:`passes`); NaN for a run that ends before the window does (a braking)."""
    if result.time_s[-1] < GAIN_WINDOW_S[1] - 1e-9:
        return {"l2_gain": math.nan, "linf_gain": math.nan}
    return {
        f"{norm}_gain": float(np.max(metrics.string_gain(result, norm=norm, window_s=GAIN_WINDOW_S)))
        for norm in ("l2", "linf")
    }


def passes_batch(points: Sequence[tuple[StudyKey, float]], **sweep_options: Any) -> list[tuple[bool, str]]:
    """:func:`passes` of every (search key, time gap) in ``points``, their runs in one sweep
    (``sweep_options``: executor, workers, cache_dir, progress); the same verdicts and reasons."""
    cases = []
    for (controller, latency, loss, model), h in points:
        config = controller_config(controller, time_gap_s=h)
        channel = study_channel(latency, loss, model)
        cases += [scenarios.paper_braking(mu=mu, controller=config, channel=channel) for mu in (0.8, 0.5)]
        cases += [scenarios.paper_oscillation(period_s=p, controller=config, channel=channel) for p in (40.0, 20.0)]
    runs = run_scenarios(cases, metrics=["collided", _gain_metrics], **sweep_options)
    verdicts = []
    for k in range(len(points)):
        why = ""
        for j, mu in enumerate((0.8, 0.5)):
            status = runs.loc[4 * k + j, "status"]
            if not why and status != "ok":
                why = f"collision at mu={mu}" if status == "collision" else "error"
        for j, period in enumerate((40.0, 20.0)):
            row = runs.loc[4 * k + 2 + j]
            if why:
                break
            if row["status"] != "ok":
                why = f"collision in the T={period:g} s oscillation" if row["status"] == "collision" else "error"
            for norm in ("l2", "linf"):
                if not why and not float(row[f"{norm}_gain"]) <= 1.0:
                    why = f"{norm} gain {float(row[f'{norm}_gain']):.4f} at T={period:g} s"
        verdicts.append((not why, why))
    return verdicts


def smallest_passing_time_gap(
    controller: str,
    latency_s: float,
    loss: float,
    grid_s: tuple[float, ...] = TIME_GAP_GRID_S,
    *,
    loss_model: str = "delay",
    **sweep_options: Any,
) -> dict[str, Any]:
    """Bisection on ``grid_s`` for the smallest h that :func:`passes` (assumes that a larger
    gap passes whenever a smaller one does; :func:`cacc_mpc.studies.smallest_passing_search`);
    inf when even the largest fails. ``sweep_options`` go to :func:`cacc_mpc.studies.sweep`
    (default: serial, no progress bar)."""
    options = {"executor": "serial", "progress": False, **sweep_options}
    key = (controller, latency_s, loss, loss_model)
    found = smallest_passing_search([key], grid_s, lambda pts: passes_batch(pts, **options))
    h, why = found[key]
    return {"controller": controller, "latency_s": latency_s, "loss": loss, "time_gap_s": h, "why": why}


def time_gap_study(
    controllers: Iterable[str] = STUDY_CONTROLLERS,
    latencies_s: Iterable[float] = LATENCIES_S,
    losses: Iterable[float] = LOSSES,
    workers: int = 2,
    progress: Callable[[str], None] | None = None,
    *,
    loss_models: Iterable[str] = ("delay",),
    grid_s: Sequence[float] = TIME_GAP_GRID_S,
    cache_dir: str | Path | None = None,
    executor: str = "processes",
) -> pd.DataFrame:
    """:func:`smallest_passing_time_gap` for every controller, latency, loss and loss model,
    all searches bisected together: each round's runs are one sweep on ``workers`` processes
    (cached in ``cache_dir``). Columns: controller, latency_s, loss, loss_model, time_gap_s,
    why (the failure just below it)."""
    keys = [(c, lat, loss, m) for m in loss_models for c in controllers for lat in latencies_s for loss in losses]
    say = progress or (lambda _m: None)
    rounds = [0]
    options = {"executor": executor, "workers": workers, "cache_dir": cache_dir, "progress": False}

    def evaluate(points: list[tuple[StudyKey, float]]) -> list[tuple[bool, str]]:
        rounds[0] += 1
        say(f"time-gap study, round {rounds[0]}: {len(points)} time gaps, {4 * len(points)} runs")
        return passes_batch(points, **options)

    found = smallest_passing_search(keys, grid_s, evaluate)
    rows = [
        {
            "controller": c,
            "latency_s": lat,
            "loss": loss,
            "loss_model": m,
            "time_gap_s": found[key][0],
            "why": found[key][1],
        }
        for key in keys
        for c, lat, loss, m in [key]
    ]
    return pd.DataFrame(rows)


def _study_column(controller: str, loss_model: str) -> str:
    return controller if loss_model == "delay" else f"{controller} bursts"


def study_markdown(study: pd.DataFrame) -> str:
    """Rows latency × loss, one column per controller and loss model (the paper's; "bursts":
    Gilbert–Elliott): the smallest passing h [s], and what failed one grid step below it."""
    study = study.copy()
    if "loss_model" not in study:  # a table cached before the loss model was a column
        study["loss_model"] = "delay"
    study["column"] = [_study_column(c, m) for c, m in zip(study["controller"], study["loss_model"], strict=True)]
    table = study.pivot_table(index=["latency_s", "loss"], columns="column", values="time_gap_s")
    reasons = study.pivot_table(index=["latency_s", "loss"], columns="column", values="why", aggfunc="first")
    for name in reasons.columns:
        table[f"{name}: fails below by"] = reasons[name]
    table = table.reset_index()
    table["latency_ms"] = (table.pop("latency_s") * 1e3).round().astype(int)
    table["loss_pct"] = (table.pop("loss") * 100).round().astype(int)
    names = [_study_column(c, m) for m in LOSS_MODELS for c in STUDY_CONTROLLERS]
    names = [n for n in names if n in table.columns]
    for name in names:  # inf: even the grid's largest h fails
        table[name] = [f"{h:g}" if math.isfinite(h) else "none on the grid" for h in table[name]]
    cols = ["latency_ms", "loss_pct", *names, *[f"{c}: fails below by" for c in names]]
    return markdown_table(table[cols])


# --- ensembles over seeds on the tuning and validation sets -----------------------------------

BRAKING_METRICS = ("collided", "min_gap_m", "min_gap_vehicle")
OSCILLATION_METRICS = ("collided", "min_gap_m", "min_gap_vehicle", "string_gain_l2_max", "string_gain_linf_max")


def ensemble_runs(
    runs: Mapping[str, NamedRun],
    controllers: Sequence[str] = STUDY_CONTROLLERS,
    seeds: int = DEFAULT_SEEDS,
    *,
    oscillation_seeds: int | None = None,
    time_gap_s: float = ENSEMBLE_TIME_GAP_S,
    scenario_fields: Mapping[str, Any] | None = None,
    window_s: tuple[float, float] | None = GAIN_WINDOW_S,
    **sweep_options: Any,
) -> pd.DataFrame:
    """Every named run × controller (at ``time_gap_s``) × seed 0 … ``seeds`` − 1 (an
    oscillation's: 0 … ``oscillation_seeds`` − 1, None: ``seeds``) through the
    sweep: one row per run with columns run, set ("tuning" or "validation"), kind,
    controller, seed and the metrics (a braking's over the whole run, an oscillation's in
    ``window_s``, the paper's gain window). ``scenario_fields`` go to every scenario (the
    tests shorten the runs with them)."""
    fields = dict(scenario_fields or {})
    frames = []
    for kind, names, window in (("braking", BRAKING_METRICS, None), ("oscillation", OSCILLATION_METRICS, window_s)):
        cases = [(n, r, c) for n, r in runs.items() if r.kind == kind for c in controllers]
        if not cases:
            continue
        built = [r.scenario(c, time_gap_s, **fields) for _, r, c in cases]
        n_seeds = seeds if kind == "braking" or oscillation_seeds is None else oscillation_seeds
        table = run_scenarios(built, seeds=range(n_seeds), metrics=list(names), window_s=window, **sweep_options)
        labels = pd.DataFrame(
            {
                "run": [n for n, _, _ in cases],
                "set": ["tuning" if n in TUNING_RUNS else "validation" for n, _, _ in cases],
                "kind": kind,
                "controller": [c for _, _, c in cases],
            }
        )
        frames.append(labels.iloc[table.pop("case").to_numpy()].reset_index(drop=True).join(table))
    return pd.concat(frames, ignore_index=True)


def _interval(row: pd.Series) -> str:
    runs = int(row["n_seeds"] - row["n_errors"])
    return f"{int(row['collisions'])}/{runs} [{row['collision_ci_low']:.3f}, {row['collision_ci_high']:.3f}]"


def safety_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Per braking run and controller over the seeds: collisions with the 95 % interval of
    their probability, min gap's minimum and 5th percentile, the worst follower."""
    stats = ensemble_table(runs[runs["kind"] == "braking"], by=["set", "run", "controller"])
    return pd.DataFrame(
        {
            "set": stats["set"],
            "run": stats["run"],
            "controller": stats["controller"],
            "collisions [95 % CI]": stats.apply(_interval, axis=1),
            "min_gap_min_m": stats["min_gap_min_m"],
            "min_gap_p5_m": stats["min_gap_p5_m"],
            "worst_follower": stats["worst_follower"],
        }
    )


def string_table(runs: pd.DataFrame) -> pd.DataFrame:
    """Per oscillation run and controller over the seeds: collisions, the largest L2 and L∞
    gain over every follower on the worst seed and their means over the seeds."""
    stats = ensemble_table(runs[runs["kind"] == "oscillation"], by=["set", "run", "controller"])
    return pd.DataFrame(
        {
            "set": stats["set"],
            "run": stats["run"],
            "controller": stats["controller"],
            "collisions": stats["collisions"],
            "l2_worst": stats["string_gain_l2_max_worst"],
            "l2_mean": stats["string_gain_l2_max_mean"],
            "linf_worst": stats["string_gain_linf_max_worst"],
            "linf_mean": stats["string_gain_linf_max_mean"],
        }
    )


# --- at equal braking authority ----------------------------------------------------------------

AUTHORITY_SEEDS = 5
"""Seeds of the equal-authority table (the first of the ensemble's)."""
AUTHORITY_CONTROLLERS = ("cacc", "ploeg")
"""The reference laws run again with their emergency brake at the MPC's authority."""


def equal_authority_runs(
    runs: Mapping[str, NamedRun],
    seeds: int = AUTHORITY_SEEDS,
    *,
    time_gap_s: float = ENSEMBLE_TIME_GAP_S,
    authority_mps2: float | None = None,
    **sweep_options: Any,
) -> pd.DataFrame:
    """Every braking run of ``runs`` with the reference laws of :data:`AUTHORITY_CONTROLLERS`
    at ``time_gap_s`` and their emergency brake (:mod:`cacc_mpc.controllers.aeb`) at
    ``authority_mps2`` (None: the MPC's ``emergency_accel_min_mps2``), seeds 0 … ``seeds``
    − 1: one row per run, controller (named ``"<law>+aeb"``) and seed, columns as
    :func:`ensemble_runs`."""
    authority = MPCConfig().emergency_accel_min_mps2 if authority_mps2 is None else authority_mps2
    cases = [(n, r, c) for n, r in runs.items() if r.kind == "braking" for c in AUTHORITY_CONTROLLERS]
    built = [
        r.scenario(controller_config(c, time_gap_s=time_gap_s).replace(emergency_accel_min_mps2=authority))
        for _, r, c in cases
    ]
    table = run_scenarios(built, seeds=range(seeds), metrics=list(BRAKING_METRICS), **sweep_options)
    labels = pd.DataFrame(
        {
            "run": [n for n, _, _ in cases],
            "set": ["tuning" if n in TUNING_RUNS else "validation" for n, _, _ in cases],
            "kind": "braking",
            "controller": [f"{c}+aeb" for _, _, c in cases],
        }
    )
    return labels.iloc[table.pop("case").to_numpy()].reset_index(drop=True).join(table)


def authority_table(ensemble: pd.DataFrame, aeb: pd.DataFrame, seeds: int = AUTHORITY_SEEDS) -> pd.DataFrame:
    """Per controller over the braking runs of both sets and seeds 0 … ``seeds`` − 1: its
    braking authority, the runs with a collision on some seed, the collided runs of all
    run × seed, and the smallest gap of any follower; the ensemble's controllers (the
    reference laws at the paper's −5 m/s²) beside ``aeb``'s (at the MPC's authority)."""
    mpc_authority = MPCConfig().emergency_accel_min_mps2
    brk = ensemble[(ensemble["kind"] == "braking") & (ensemble["seed"] < seeds)]
    both = pd.concat([brk, aeb[aeb["seed"] < seeds]], ignore_index=True)
    rows = []
    for name, group in both.groupby("controller", sort=False):
        law = str(name).removesuffix("+aeb")
        at_mpc_authority = name == "mpc" or str(name).endswith("+aeb")
        config = controller_config(law)
        own = config.accel_min_mps2 if isinstance(config, SpacingSettings) else math.nan
        authority = mpc_authority if at_mpc_authority else own
        hit = group.groupby("run")["collided"].any()
        rows.append(
            {
                "controller": name,
                "authority_mps2": authority,
                "runs_with_a_collision": f"{int(hit.sum())} of {len(hit)}",
                "collided_runs": f"{int(group['collided'].sum())} of {len(group)}",
                "min_gap_m": float(group["min_gap_m"].min()),
            }
        )
    return pd.DataFrame(rows)


# --- the effective time gap in steady following ------------------------------------------------

STEADY_SPEEDS_KMH = (50.0, 90.0, 130.0)
STEADY_MUS = (0.3, 0.5, 0.8, 1.0)
STEADY_DURATION_S = 120.0
STEADY_WINDOW_S = 20.0
"""The steady-following run [s] and its last stretch over which the time gap is averaged [s]."""


def steady_following(
    controller: str | Any = "mpc",
    time_gap_s: float | None = None,
    *,
    speed_kmh: float = 90.0,
    mu: float = 0.8,
    leader_lag_s: float | None = None,
) -> Scenario:
    """Two followers behind a leader at a constant ``speed_kmh`` on a road of friction ``mu``,
    started at their controller's equilibrium gap d_min + h·v, run :data:`STEADY_DURATION_S`:
    where a controller keeps a larger gap than its time gap asks for, it drifts back to it.
    ``leader_lag_s``: the lag the leader declares over V2V (a car: the followers' plant lag,
    0.5 s); None: a lag-free leader that declares none (no credit for follower 1)."""
    config = controller_config(controller, time_gap_s=time_gap_s)
    v = speed_kmh / 3.6
    gap = scenarios.equilibrium_gap_m(config, v)
    followers = tuple(VehicleSpec(config, gap, v, v + 10.0 / 3.6) for _ in range(2))
    return Scenario(
        "steady_following",
        LeaderSpec(ConstantSpeed(v), lag_s=leader_lag_s),
        followers,
        STEADY_DURATION_S,
        road=RoadFriction(mu=mu),
        description=f"steady following at {speed_kmh:g} km/h, mu={mu}",
    )


def _steady_gap(result: Result) -> dict[str, float]:
    """Each follower's (gap − d_min)/v and its gap − (d_min + h·v), averaged over the last
    :data:`STEADY_WINDOW_S` of the run: follower 1's, and the largest and smallest over the
    followers."""
    mask = result.time_s >= result.time_s[-1] - STEADY_WINDOW_S
    gap, v = result.gap_m[1:, mask], result.speed_mps[1:, mask]
    d_min = result.standstill_gap_m[1:, None]
    h = result.time_gap_s[1:, None]
    effective = np.mean((gap - d_min) / v, axis=1)
    offset = np.mean(gap - d_min - h * v, axis=1)
    return {
        "effective_time_gap_s": float(effective[0]),
        "spacing_offset_m": float(offset[0]),
        "largest_effective_time_gap_s": float(effective.max()),
        "smallest_effective_time_gap_s": float(effective.min()),
    }


STEADY_LEADERS: dict[str, float | None] = {"declared 0.5 s": 0.5, "lag-free": None}
"""The leaders of the steady-following table: a car declaring the plant's lag, and the paper's
lag-free imposed motion (which declares none)."""


def effective_time_gap_table(
    speeds_kmh: Sequence[float] = STEADY_SPEEDS_KMH,
    mus: Sequence[float] = STEADY_MUS,
    controller: str | Any = "mpc",
    leaders: Mapping[str, float | None] | None = None,
    **sweep_options: Any,
) -> pd.DataFrame:
    """The time gap (gap − d_min)/v [s] a controller keeps in :func:`steady_following` at each
    speed and μ behind each leader of ``leaders`` (label → declared lag; default
    :data:`STEADY_LEADERS`), its nominal h beside it: follower 1's, its offset over
    d_min + h·v [m], and the largest and smallest over both followers."""
    leaders = dict(STEADY_LEADERS if leaders is None else leaders)
    cases = [(name, v, mu) for name in leaders for v in speeds_kmh for mu in mus]
    table = run_scenarios(
        [steady_following(controller, speed_kmh=v, mu=mu, leader_lag_s=leaders[name]) for name, v, mu in cases],
        metrics=[_steady_gap],
        **sweep_options,
    )
    h = controller_config(controller).time_gap_s
    return pd.DataFrame(
        {
            "leader": [name for name, _, _ in cases],
            "speed_kmh": [v for _, v, _ in cases],
            "mu": [mu for _, _, mu in cases],
            "nominal_h_s": h,
            "effective_h_s": table["effective_time_gap_s"].to_numpy(float),
            "offset_m": table["spacing_offset_m"].to_numpy(float),
            "largest_effective_h_s": table["largest_effective_time_gap_s"].to_numpy(float),
            "smallest_effective_h_s": table["smallest_effective_time_gap_s"].to_numpy(float),
        }
    )


# --- comfort against spacing over the MPC's weights ---------------------------------------------

ACCEL_WEIGHTS = (1.0, 5.0, 20.0)
RELATIVE_SPEED_WEIGHTS = (1.0, 3.0, 10.0)
"""The weight grid of the comfort–spacing trade-off (the defaults 5 and 3 in it)."""


def _last_car(result: Result) -> dict[str, float]:
    """The last car's RMS acceleration, RMS spacing error about its mean, mean spacing error
    and the time gap it kept, the mean of (gap − d_min)/v, in the paper's window [130, 210] s."""
    mask = result.window_mask(PAPER_WINDOW_S)
    accel = result.accel_mps2[-1, mask]
    error = metrics.spacing_error_m(result)[-1, mask]
    d_min = np.nan_to_num(result.standstill_gap_m[-1], nan=0.0)
    kept = (result.gap_m[-1, mask] - d_min) / result.speed_mps[-1, mask]
    return {
        "rms_accel_mps2": float(np.sqrt(np.mean(accel**2))),
        "rms_spacing_error_m": float(np.std(error)),
        "mean_spacing_error_m": float(np.mean(error)),
        "kept_h_s": float(np.mean(kept)),
    }


def comfort_spacing_table(
    accel_weights: Sequence[float] = ACCEL_WEIGHTS,
    relative_speed_weights: Sequence[float] = RELATIVE_SPEED_WEIGHTS,
    periods_s: Sequence[float] = (20.0, 40.0),
    *,
    time_gap_s: float = ENSEMBLE_TIME_GAP_S,
    others: Sequence[str] = ("cacc", "ploeg"),
    scenario_fields: Mapping[str, Any] | None = None,
    **sweep_options: Any,
) -> pd.DataFrame:
    """The 8th car's comfort and spacing (:func:`_last_car`) in the paper's oscillations for
    the MPC on the grid ``accel_weights`` × ``relative_speed_weights`` and for ``others``, all
    at ``time_gap_s``: one row per controller, weights and period."""
    fields = dict(scenario_fields or {})
    base = MPCConfig(time_gap_s=time_gap_s)
    rows, cases = [], []
    for period in periods_s:
        for wa in accel_weights:
            for wv in relative_speed_weights:
                config = base.replace(accel_weight=wa, relative_speed_weight=wv)
                rows.append({"controller": "mpc", "period_s": period, "accel_weight": wa, "relative_speed_weight": wv})
                cases.append(scenarios.paper_oscillation(period, config, **fields))
        for name in others:
            rows.append(
                {"controller": name, "period_s": period, "accel_weight": math.nan, "relative_speed_weight": math.nan}
            )
            cases.append(scenarios.paper_oscillation(period, name, time_gap_s, **fields))
    table = run_scenarios(cases, metrics=[_last_car], **sweep_options)
    out = pd.DataFrame(rows)
    for col in ("rms_accel_mps2", "rms_spacing_error_m", "mean_spacing_error_m", "kept_h_s"):
        out[col] = table[col].to_numpy(float)
    out["default"] = (out["accel_weight"] == base.accel_weight) & (
        out["relative_speed_weight"] == base.relative_speed_weight
    )
    return out


def comfort_spacing_figure(table: pd.DataFrame, time_gap_s: float = ENSEMBLE_TIME_GAP_S) -> Any:
    """One panel per period: RMS acceleration of the 8th car against its RMS spacing error,
    the MPC's weight grid (circles, the default a filled star), the CACC (squares) and Ploeg
    (triangles) in their :func:`cacc_mpc.plotting.controller_style` colours, the paper's
    CACC RMS acceleration as a dashed line (*reference*)."""
    import matplotlib.pyplot as plt

    periods = sorted(table["period_s"].unique(), reverse=True)
    fig, axes = plt.subplots(1, len(periods), figsize=(5.2 * len(periods), 4.6), squeeze=False)
    markers = {"mpc": "o", "cacc": "s", "ploeg": "^"}
    for ax, period in zip(axes[0], periods, strict=True):
        sel = table[table["period_s"] == period]
        for controller in dict.fromkeys(sel["controller"]):
            rows = sel[sel["controller"] == controller]
            colour = plotting.controller_style(controller, time_gap_s)["color"]
            label = plotting.controller_label(controller, time_gap_s)
            plain = rows[~rows["default"]] if controller == "mpc" else rows
            ax.plot(plain["rms_spacing_error_m"], plain["rms_accel_mps2"], markers.get(controller, "D"), color=colour,
                    mfc="none" if controller == "mpc" else colour, ms=8, linestyle="",
                    label=f"{label} (weight grid)" if controller == "mpc" else label)  # fmt: skip
            if controller == "mpc":
                for r in rows.itertuples(index=False):
                    text = f"{r.accel_weight:g}/{r.relative_speed_weight:g}"
                    at = (r.rms_spacing_error_m, r.rms_accel_mps2)
                    ax.annotate(text, at, fontsize=7, xytext=(4, 3), textcoords="offset points")
                best = rows[rows["default"]]
                ax.plot(best["rms_spacing_error_m"], best["rms_accel_mps2"], "*", color=colour, ms=14, linestyle="",
                        markeredgecolor="black", label=f"{label} (default weights)")  # fmt: skip
        if period in PAPER_CACC_RMS_MPS2:
            ax.axhline(PAPER_CACC_RMS_MPS2[period], color="black", linestyle="--", linewidth=1.0,
                       label="paper's CACC RMS accel. (reference)")  # fmt: skip
        ax.set_xlabel("8th car: RMS spacing error about its mean [m]")
        ax.set_ylabel("8th car: RMS acceleration [m/s²]")
        ax.set_title(f"oscillation T = {period:g} s, h = {time_gap_s:g} s, window [130, 210] s", fontsize=10)
        ax.grid(True, alpha=0.3)
    handles, labels = axes[0][0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=3, fontsize=8,
               title="labels: MPC accel_weight / relative_speed_weight", title_fontsize=8)  # fmt: skip
    fig.tight_layout(rect=(0.0, 0.12, 1.0, 1.0))
    return fig


def _by_controller(table: pd.DataFrame, cells: Mapping[str, Callable[[pd.Series], str]]) -> pd.DataFrame:
    """One row per (set, run), for every controller a column per entry of ``cells``."""
    rows = []
    for (set_name, run), group in table.groupby(["set", "run"], sort=False):
        row: dict[str, Any] = {"set": set_name, "run": run}
        for _, r in group.iterrows():
            row.update({f"{r['controller']}: {name}": f(r) for name, f in cells.items()})
        rows.append(row)
    return pd.DataFrame(rows)


def _num(x: float, digits: int = 2) -> str:
    return f"{x:.{digits}f}" if math.isfinite(x) else "–"


def _safety_markdown(safety: pd.DataFrame) -> str:
    return markdown_table(
        _by_controller(
            safety,
            {
                "collisions [95 % CI]": lambda r: r["collisions [95 % CI]"],
                "min gap min / p5 [m]": lambda r: f"{_num(r['min_gap_min_m'])} / {_num(r['min_gap_p5_m'])}",
                "worst car": lambda r: str(int(r["worst_follower"])) if math.isfinite(r["worst_follower"]) else "–",
            },
        )
    )


def _string_markdown(string: pd.DataFrame) -> str:
    return markdown_table(
        _by_controller(
            string,
            {
                "L2 worst / mean": lambda r: f"{_num(r['l2_worst'], 4)} / {_num(r['l2_mean'], 4)}",
                "L∞ worst / mean": lambda r: f"{_num(r['linf_worst'], 4)} / {_num(r['linf_mean'], 4)}",
                "collisions": lambda r: str(int(r["collisions"])),
            },
        )
    )


def _study(csv: Path | None, say: Callable[[str], None], **options: Any) -> pd.DataFrame:
    """The time-gap study, read from ``csv`` when it holds every loss model, else computed
    (and written there)."""
    if csv is not None and csv.exists():
        study = pd.read_csv(csv)
        if "loss_model" in study and set(LOSS_MODELS) <= set(study["loss_model"]):
            return study
    study = time_gap_study(progress=say, loss_models=LOSS_MODELS, **options)
    if csv is not None:
        csv.parent.mkdir(parents=True, exist_ok=True)
        study.to_csv(csv, index=False)
    return study


def run_count(
    seeds: int = DEFAULT_SEEDS,
    controllers: Sequence[str] = STUDY_CONTROLLERS,
    oscillation_seeds: int = DEFAULT_OSCILLATION_SEEDS,
) -> dict[str, int]:
    """How many simulations each part of the report runs (the time-gap study's bisection:
    at most ⌈log₂(n + 1)⌉ + 1 rounds of 4 runs per search, n the grid's size)."""
    named = [*TUNING_RUNS.values(), *VALIDATION_RUNS.values()]
    brakings = sum(r.kind == "braking" for r in named)
    searches = len(STUDY_CONTROLLERS) * len(LATENCIES_S) * len(LOSSES) * len(LOSS_MODELS)
    rounds = math.ceil(math.log2(len(TIME_GAP_GRID_S) + 1)) + 1
    return {
        "ensemble": len(controllers) * (brakings * seeds + (len(named) - brakings) * oscillation_seeds),
        "comfort_spacing": 2 * (len(ACCEL_WEIGHTS) * len(RELATIVE_SPEED_WEIGHTS) + 2),
        "equal_authority": sum(r.kind == "braking" for r in (*TUNING_RUNS.values(), *VALIDATION_RUNS.values()))
        * len(AUTHORITY_CONTROLLERS)
        * AUTHORITY_SEEDS,
        "effective_time_gap": len(STEADY_LEADERS) * len(STEADY_SPEEDS_KMH) * len(STEADY_MUS),
        "time_gap_study_at_most": 4 * searches * rounds,
        "single_runs": 2 + 2 + 2,
        "radar_only_stops": 2 * 4 * 2,
        "radar_noise": 2 * 4 * 2 * NOISE_SEEDS,
        "cpu_time": 2 * CPU_ROUNDS + 1,
    }


def _design_values(config: MPCConfig, lag_s: float = 0.5) -> dict[str, str]:
    """The connected and the radar-only planning gaps, the planning standstill offsets, the
    dead time, the lag interval, the connected rows' gap at 80 km/h and the eigenvalues of the
    nominal closed loop of ``config``'s unconstrained law with a credited message (lag
    ``lag_s``, no preview)."""
    planned, connected = planning_config(config, lag_s), connected_config(config, lag_s)
    qp = build_qp(planned, lag_s)
    b_dry, b_wet = (
        grip_accel_limits_mps2(0.8, config.emergency_accel_min_mps2),
        grip_accel_limits_mps2(0.3, config.emergency_accel_min_mps2),
    )
    ramp_s = config.brake_rise_time_s * (1.0 + config.accel_max_mps2 / abs(config.emergency_accel_min_mps2))
    eigen = np.linalg.eigvals(SampledStringResponse(connected, lag_s, 0.0).closed_loop_matrix())
    eigen = eigen[np.argsort(-np.abs(eigen))]
    text = ", ".join(f"{z.real:.3f}{z.imag:+.3f}j" if abs(z.imag) > 5e-4 else f"{z.real:.3f}" for z in eigen)
    v80 = 80.0 / 3.6
    return {
        "planning_time_gap_s": f"{planned.time_gap_s:.2f}",
        "connected_time_gap_s": f"{connected_time_gap_s(config, lag_s):.2f}",
        "connected_floor_s": f"{connected_time_gap_s(config.replace(time_gap_s=1e-3), lag_s):.2f}",
        "connected_age_allowance_s": f"{config.connected_age_allowance_s:g}",
        "connected_rows_gap_80_m": f"{connected_rows_gap_m(config, v80, lag_s):.1f}",
        "policy_gap_80_m": f"{config.standstill_gap_m + config.time_gap_s * v80:.1f}",
        "lag_max_s": f"{model_lag_max_of(config, lag_s):.2f}",
        "credit_release_rate_mps": f"{config.credit_release_rate_mps:g}",
        "v2v_accel_tolerance_mps2": f"{config.v2v_accel_tolerance_mps2:g}",
        "confidence_sigmas": f"{config.lead_accel_confidence_sigmas:g}",
        "emergency_accel_min_mps2": f"{config.emergency_accel_min_mps2:g}",
        "planning_offset_08_m": f"{qp.reference_offset_m(-b_dry[0]):.2f}",
        "planning_offset_03_m": f"{qp.reference_offset_m(-b_wet[0]):.2f}",
        "dead_time_s": f"{config.reaction_time_s + 0.5 * ramp_s:.2f}",
        "eigenvalues": text,
        "eigen_max": f"{np.abs(eigen).max():.3f}",
    }


def write_report(
    doc_path: str | Path,
    *,
    study_csv: str | Path | None = None,
    progress: Callable[[str], None] | None = None,
    seeds: int = DEFAULT_SEEDS,
    oscillation_seeds: int = DEFAULT_OSCILLATION_SEEDS,
    workers: int = 2,
    cache_dir: str | Path | None = None,
    executor: str = "processes",
) -> Path:
    """Compute every table and the comfort–spacing figure (:data:`FIGURE`, beside
    ``doc_path``) and fill the template into ``doc_path``.

    ``study_csv``: where the time-gap study is cached (read if it exists, else computed and
    written); None computes it without caching. ``seeds``: seeds of the braking ensemble,
    ``oscillation_seeds`` of the oscillation ensemble.
    ``cache_dir``: the sweeps' run cache (:func:`cacc_mpc.studies.sweep`; None: no cache),
    ``workers`` and ``executor`` their processes.
    """
    say = progress or (lambda _m: None)
    sweep_options: dict[str, Any] = {
        "executor": executor,
        "workers": workers,
        "cache_dir": cache_dir,
        "progress": progress is not None,
    }
    counts = run_count(seeds, oscillation_seeds=oscillation_seeds)
    say(f"runs: {counts}")
    config = MPCConfig()
    say("braking runs")
    braking = braking_table(config)
    say("oscillation runs")
    oscillation, results = oscillation_table(config)
    say("linear analysis")
    analysis = analysis_table()
    say("solvers on recorded steps")
    solvers = solver_table()
    osqp_loop = osqp_closed_loop(0.5)
    degraded = degraded_table(config)
    radar_only = radar_only_stops()
    radar_noise = radar_noise_table(**sweep_options)
    say(f"ensembles: {counts['ensemble']} runs")
    ensemble = ensemble_runs(
        {**TUNING_RUNS, **VALIDATION_RUNS}, seeds=seeds, oscillation_seeds=oscillation_seeds, **sweep_options
    )
    safety, string = safety_table(ensemble), string_table(ensemble)
    say(f"equal authority: {counts['equal_authority']} runs")
    aeb = equal_authority_runs({**TUNING_RUNS, **VALIDATION_RUNS}, **sweep_options)
    authority = authority_table(ensemble, aeb)
    say("effective time gap")
    effective = effective_time_gap_table(**sweep_options)
    say("comfort against spacing")
    comfort = comfort_spacing_table(**sweep_options)
    figure = comfort_spacing_figure(comfort)
    figure_path = Path(doc_path).parent / FIGURE
    figure_path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(figure_path, dpi=120)
    import matplotlib.pyplot as plt

    plt.close(figure)
    csv = Path(study_csv) if study_csv is not None else None
    study = _study(csv, say, workers=workers, cache_dir=cache_dir, executor=executor)
    say("CPU time against the CTG law")
    cpu = cpu_time_ratio(CPU_ROUNDS)
    load_avg = os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan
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
        "osqp_loop_diff": f"{osqp_loop['max_cmd_diff_mps2']:.1e}",
        "osqp_loop_fallbacks": osqp_loop["fallbacks"],
        "degraded_table": markdown_table(degraded.round(2)),
        "radar_only_table": markdown_table(radar_only.round(2)),
        "radar_only_collisions": int(radar_only["collided"].sum()),
        "radar_only_runs": len(radar_only),
        "radar_only_below_dmin": int((radar_only["min_gap_m"] < config.standstill_gap_m).sum()),
        "radar_only_min_gap_m": f"{radar_only['min_gap_m'].min():.2f}",
        "radar_noise_table": markdown_table(radar_noise.round(3)),
        "noise_02_off_emergency_s": f"{_noise_row(radar_noise, 0.2, 'off')['max_emergency_s']:.1f}",
        "noise_02_off_seeds": _noise_row(radar_noise, 0.2, "off")["seeds_with_emergency"],
        "noise_02_off_ratio": f"{_noise_row(radar_noise, 0.2, 'off')['max_rms_ratio']:.2f}",
        "noise_02_on_emergency_s": f"{_noise_row(radar_noise, 0.2, 'on')['max_emergency_s']:.1f}",
        "noise_02_on_seeds": _noise_row(radar_noise, 0.2, "on")["seeds_with_emergency"],
        "noise_02_on_min_cmd": f"{_noise_row(radar_noise, 0.2, 'on')['min_cmd_mps2']:.2f}",
        "noise_02_on_ratio": f"{_noise_row(radar_noise, 0.2, 'on')['max_rms_ratio']:.2f}",
        "noise_seeds": NOISE_SEEDS,
        "noise_speed_mps": f"{NOISE_SPEED_KMH / 3.6:.1f}",
        "noise_speed_kmh": f"{NOISE_SPEED_KMH:g}",
        "noise_duration_s": f"{NOISE_DURATION_S:g}",
        "noise_steady_from_s": f"{NOISE_STEADY_FROM_S:g}",
        "standstill_gap_m": f"{config.standstill_gap_m:g}",
        "osqp_failed": int(solvers.loc[solvers["solver"].str.startswith("osqp"), "failed"].iloc[0]),
        "osqp_solves": int(solvers.loc[solvers["solver"].str.startswith("osqp"), "solves"].iloc[0]),
        "horizon": config.horizon,
        "time_gap_s": config.time_gap_s,
        **_design_values(config),
        "sample_hz": round(1.0 / config.sample_period_s),
        "solver": config.solver,
        "braking_min_gap_m": f"{braking['min_gap_m'].min():.2f}",
        "braking_worst_car": int(braking.loc[braking["min_gap_m"].idxmin(), "car"]),
        "braking_worst_mu": braking.loc[braking["min_gap_m"].idxmin(), "mu"],
        "any_collision": "a collision" if braking["collided"].any() else "no collision",
        "seeds": seeds,
        "oscillation_seeds": oscillation_seeds,
        "tuning_runs": ", ".join(f"`{n}`" for n in TUNING_RUNS),
        "validation_runs": ", ".join(f"`{n}`" for n in VALIDATION_RUNS),
        "n_validation": len(VALIDATION_RUNS),
        "safety_table": _safety_markdown(safety),
        "string_table": _string_markdown(string),
        "authority_table": markdown_table(authority.round(2)),
        "authority_seeds": AUTHORITY_SEEDS,
        "effective_table": markdown_table(_no_negative_zero(effective.round(3))),
        "comfort_table": markdown_table(
            comfort.drop(columns="default").round(
                {"rms_accel_mps2": 4, "rms_spacing_error_m": 3, "mean_spacing_error_m": 3, "kept_h_s": 3}
            )
        ),
        "figure": FIGURE,
        "burst_length": f"{study_channel(0.02, 0.1, 'gilbert_elliott').burst_mean_length:g}",
        "runs_total": sum(counts.values()),
        "ctg_ratio": f"{cpu['ratio']:.2f}",
        "mpc_cpu_s": f"{cpu['mpc_cpu_s']:.2f}",
        "ctg_cpu_s": f"{cpu['ctg_cpu_s']:.2f}",
        "cpu_rounds": CPU_ROUNDS,
        "load_avg": f"{load_avg:.1f}",
        "cpu_count": os.cpu_count(),
        "preview_max_age_s": f"{config.preview_max_age_s:g}",
        "max_message_age_s": f"{config.max_message_age_s:g}",
        "preview_decay_s": f"{config.preview_decay_s:g}",
        "ensemble_runs": counts["ensemble"],
    }
    values.update(_ensemble_values(safety, string, effective, comfort, seeds))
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


def _no_negative_zero(table: pd.DataFrame) -> pd.DataFrame:
    """``table`` with + 0.0 added to its numeric columns: a tiny negative rounded to −0 prints as 0."""
    numeric = table.select_dtypes("number").columns
    return table.assign(**{c: table[c] + 0.0 for c in numeric})


def _noise_row(table: pd.DataFrame, std_mps: float, v2v: str) -> pd.Series:
    """The row of :func:`radar_noise_table` at range-rate noise ``std_mps`` and V2V ``v2v``."""
    rows = table[(table["range_rate_noise_mps"] == std_mps) & (table["v2v"] == v2v)]
    if len(rows):
        return rows.iloc[0]
    missing = {"max_emergency_s": math.nan, "seeds_with_emergency": "n/a", "min_cmd_mps2": math.nan}
    return pd.Series({**missing, "max_rms_ratio": math.nan})


def _ensemble_values(
    safety: pd.DataFrame, string: pd.DataFrame, effective: pd.DataFrame, comfort: pd.DataFrame, seeds: int
) -> dict[str, Any]:
    """The numbers the prose around the ensemble tables quotes."""
    values: dict[str, Any] = {}
    for name in STUDY_CONTROLLERS:
        brk = safety[safety["controller"] == name]
        hits = brk[~brk["collisions [95 % CI]"].str.startswith("0/")]
        values[f"{name}_collision_runs"] = len(hits)
        values[f"{name}_braking_runs"] = len(brk)
        values[f"{name}_collision_list"] = ", ".join(f"`{r}`" for r in hits["run"]) or "none"
        osc = string[string["controller"] == name]
        values[f"{name}_l2_above_1"] = ", ".join(f"`{r}`" for r in osc.loc[osc["l2_worst"] > 1.0, "run"]) or "none"
        values[f"{name}_linf_above_1"] = ", ".join(f"`{r}`" for r in osc.loc[osc["linf_worst"] > 1.0, "run"]) or "none"
        values[f"{name}_l2_worst"] = _num(float(osc["l2_worst"].max()), 4)
        values[f"{name}_linf_worst"] = _num(float(osc["linf_worst"].max()), 4)

    radar = safety[(safety["controller"] == "mpc") & safety["run"].str.startswith("radar_only_")]
    values["mpc_radar_only_runs"] = len(radar)
    values["mpc_radar_only_collision_runs"] = int((~radar["collisions [95 % CI]"].str.startswith("0/")).sum())
    values["mpc_radar_only_min_gap_m"] = _num(float(radar["min_gap_min_m"].min())) if len(radar) else "n/a"
    values["ci_zero"] = f"{clopper_pearson(0, seeds)[1]:.3f}"
    lag_free = effective[effective["leader"] == "lag-free"]
    declared = effective[effective["leader"] != "lag-free"]
    values["effective_min"] = _num(float(lag_free["effective_h_s"].min()), 3)
    values["effective_max"] = _num(float(lag_free["effective_h_s"].max()), 3)
    values["effective_declared_min"] = _num(float(declared["smallest_effective_h_s"].min()), 3)
    values["effective_declared_max"] = _num(float(declared["largest_effective_h_s"].max()), 3)
    mpc = comfort[(comfort["controller"] == "mpc") & comfort["default"]].set_index("period_s")
    for period, tag in ((40.0, "40"), (20.0, "20")):
        if period in mpc.index:
            values[f"tradeoff_rms_{tag}"] = f"{mpc.loc[period, 'rms_accel_mps2']:.4f}"
            values[f"tradeoff_se_{tag}"] = f"{mpc.loc[period, 'rms_spacing_error_m']:.3f}"
            values[f"tradeoff_offset_{tag}"] = f"{mpc.loc[period, 'mean_spacing_error_m']:.3f}"
    return values


def write(
    out_dir: Path,
    progress: Callable[[str], None] | None = None,
    *,
    seeds: int = DEFAULT_SEEDS,
    oscillation_seeds: int = DEFAULT_OSCILLATION_SEEDS,
    workers: int = 2,
    cache_dir: str | Path | None = None,
) -> Path:
    """Write ``out_dir/mpc.md`` and ``out_dir/figures/mpc_comfort_spacing.png``.

    The time-gap study is read from (or cached into) ``out_dir/mpc_time_gap_study.csv``
    (delete it to search again); every sweep's runs are cached in ``cache_dir`` (default
    ``out_dir/.mpc_run_cache``), so a second call computes only the single-run tables.
    A run's cache key is its scenario (every config's fields) and the package version, not
    the controllers' code: after changing a controller, delete the cache folder and the CSV.
    ``seeds``: seeds of the ensemble tables (see :func:`run_count` for the number of runs).
    """
    out_dir = Path(out_dir)
    cache = out_dir / ".mpc_run_cache" if cache_dir is None else Path(cache_dir)
    return write_report(
        out_dir / NAME,
        study_csv=out_dir / "mpc_time_gap_study.csv",
        progress=progress,
        seeds=seeds,
        oscillation_seeds=oscillation_seeds,
        workers=workers,
        cache_dir=cache,
    )
