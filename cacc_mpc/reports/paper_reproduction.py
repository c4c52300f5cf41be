"""``docs/paper_reproduction.md``: the paper's four runs for its reference controllers beside
its published values, and the tables and figures of those runs.

The runs are :mod:`cacc_mpc.studies.paper_runs` (the paper's named runs and controllers of
:mod:`cacc_mpc.paper`, simulated through the sweep's executors); this module measures them:

- :func:`reproduction_table`: one row per run (the last car's comfort figures, which the
  paper reports, and the *worst* follower's safety figures with the car that has them);
- :func:`follower_table`: one row per run and follower;
- :func:`write_report`: fills the shipped template ``paper_reproduction.md`` with those tables
  and with values computed here (:func:`report_values`). The prose lives in the template;
  every number in it is a placeholder, and the qualitative statements the prose makes are
  checked against the runs (:class:`~cacc_mpc.reports.markdown.ReportClaimError` if one fails);
- :func:`write`: what ``cacc-mpc docs paper_reproduction`` runs. ``cacc-mpc reproduce --doc``
  writes the same document after the main job (which adds the MPC and the CTG law, left out
  of this report).

A run cut short by a collision has no figures (NaN): its metrics would cover less time
than those of the complete runs. Its ``outcome`` says who hit whom, when and how fast.
The published values are quoted for comparison only: no controller here is tuned
towards them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .. import metrics, paper, scenarios
from ..channel import ChannelConfig
from ..constants import GRAVITY_MPS2
from ..controllers import Mode, controller_config
from ..controllers.acc import CommercialACCConfig
from ..controllers.cacc import CACCAddOnsConfig, braking_distance_m, friction_scale, modified_time_gap_s
from ..errors import ConfigError
from ..plants import LagPlantConfig
from ..result import Result
from ..scenario import VEHICLE_LENGTH_M
from ..simulation import simulate
from ..studies import paper_runs
from ..studies.paper_runs import Run
from .markdown import Claims, fill, markdown_table, placeholders, read_template_file, template_path, write_text

NAME = "paper_reproduction.md"
TEMPLATE = NAME
"""The shipped template this document fills."""

REPORT_TEMPLATE = template_path("paper_reproduction.md")
"""The report's prose with ``${name}`` placeholders (package data of :mod:`cacc_mpc.reports`)."""


# --------------------------------------------------------------------------- tables


def _is_oscillation(run: Run) -> bool:
    return run.run.startswith("oscillation")


def _window(run: Run) -> tuple[float, float]:
    return scenarios.OSCILLATION_WINDOW_S if _is_oscillation(run) else paper.BRAKING_WINDOW_S


def collision_text(result: Result) -> str:
    """ "car 1 hits car 0 at 154.11 s at 4.07 m/s" for each collision ("; "-joined), "" if none."""
    table = metrics.collision_table(result)
    return "; ".join(
        f"car {int(c.follower)} hits car {int(c.leader_index)} at {c.time_s:.2f} s at {c.impact_speed_mps:.2f} m/s"
        for c in table.itertuples()
    )


def reaction_time_s(result: Result, car: int, threshold_mps2: float = paper.REACTION_THRESHOLD_MPS2) -> float:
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
        "paper_rms_accel_last_mps2": paper.PAPER_RMS_LAST_CAR_MPS2.get(
            (run.run, run.controller, run.time_gap_s), math.nan
        ),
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
        gains = metrics.string_gain(res, window_s=paper.GAIN_WINDOW_S if oscillation else paper.BRAKING_WINDOW_S)
        mask = res.window_mask(window)
        gap_car, gap = metrics.worst_follower(table, "min_gap_m")
        decel_car, decel = metrics.worst_follower(table, "max_decel_mps2", largest=True)
        error_car, error = metrics.worst_follower(table, "min_spacing_error_m")
        steady = metrics.summarize(res, window_s=paper.STEADY_OSCILLATION_WINDOW_S) if oscillation else None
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
    return pd.DataFrame([_row(r) for r in (paper_runs.run_all() if runs is None else runs)])


def follower_table(runs: list[Run]) -> pd.DataFrame:
    """One row per (run, controller, time gap, follower car): safety and comfort of each car.

    Columns ``car, min_gap_m, max_decel_mps2, min_spacing_error_m, brake_reaction_s`` (braking
    runs), ``rms_accel_mps2, string_gain_l2, outcome``; windows as in
    :func:`reproduction_table`. In a run cut short by a collision the figures are NaN and the
    outcome names the collision.
    """
    return pd.DataFrame([row for run in runs for row in follower_rows(run)])


def reproduction_row(run: Run) -> dict[str, object]:
    """The row of ``run`` in :func:`reproduction_table`."""
    return _row(run)


def follower_rows(run: Run) -> list[dict[str, object]]:
    """The rows of ``run`` in :func:`follower_table`, one per follower car (its result read once)."""
    rows = []
    res = run.result
    collided = {c.follower: c for c in res.collisions}
    table = None if res.collided else metrics.summarize(res, window_s=_window(run))
    gains = None
    if not res.collided:
        gains = metrics.string_gain(
            res, window_s=paper.GAIN_WINDOW_S if _is_oscillation(run) else paper.BRAKING_WINDOW_S
        )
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
    return rows


def _pick(table: pd.DataFrame, run: str, controller: str, column: str, time_gap_s: float | None = None) -> Any:
    rows = table[(table["run"] == run) & (table["controller"] == controller)]
    if time_gap_s is not None:
        rows = rows[rows["time_gap_s"] == time_gap_s]
    if len(rows) != 1:
        raise KeyError(f"no unique row for {run}, {controller}, h={time_gap_s}")
    return rows[column].iloc[0]


def stability_table(lag_s: float = 0.5, delays_s: tuple[float, ...] = (0.0, 0.02, 0.1)) -> pd.DataFrame:
    """Minimum string-stable time gap [s] of the linear laws at ``lag_s`` and each delay."""
    from ..stability import min_stable_time_gap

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


def gain_check_table(
    cases: Iterable[tuple[str, float, float]] = paper.GAIN_CHECK_CASES, lag_s: float = 0.5
) -> pd.DataFrame:
    """Analytic |Γ(jω)| against :func:`simulated_string_gain` for each (controller, h, T)."""
    from ..stability import frequency_response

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
    from ..stability import frequency_response

    omega = np.geomspace(1e-3, 1e2, 50001)
    gain = np.abs(frequency_response(controller_config(controller, time_gap_s=time_gap_s), lag_s, 0.0, omega))
    above = np.flatnonzero(gain > 1.0 + 1e-9)
    if not above.size:
        return math.nan, math.nan
    return float(omega[above[0]]), float(omega[above[-1]])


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
    (8-car CTG oscillations at h = :data:`paper.CTG_BAND_TIME_GAP_S`, T = 40 and 20 s) and
    ``car_leader`` (:func:`reproduction_table` of the same runs with the leader a car:
    its profile through the plant lag ``lag_s``, declared over V2V)."""
    say = progress or (lambda line: None)
    say("report: minimum string-stable time gaps")
    stab = stability_table(lag_s)
    say(f"report: analytic against simulated |Γ(jω)| ({len(paper.GAIN_CHECK_CASES)} short runs)")
    check = gain_check_table(lag_s=lag_s)
    say(f"report: CTG at h = {paper.CTG_BAND_TIME_GAP_S:g} s, T = 40 and 20 s")
    ctg_runs = {T: simulate(scenarios.paper_oscillation(T, "ctg", paper.CTG_BAND_TIME_GAP_S)) for T in (40.0, 20.0)}
    say(f"report: the paper's runs with the leader a car (lag {lag_s:g} s, declared)")
    car_leader = reproduction_table(paper_runs.run_all(leader_lag_s=lag_s))
    return {"stability": stab, "gain_check": check, "ctg_runs": ctg_runs, "car_leader": car_leader}


class _Facts:
    """What the report's sections read: the tables, the runs, and the values and claims so far."""

    def __init__(self, table: pd.DataFrame, followers: pd.DataFrame, runs: list[Run], extras: dict[str, Any]):
        self.table, self.followers, self.runs, self.extras = table, followers, runs, extras
        self.values: dict[str, str] = {}
        self.claims = Claims()

    def row(self, run: str, controller: str, column: str, time_gap_s: float) -> Any:
        return _pick(self.table, run, controller, column, time_gap_s)

    def car(self, run: str, controller: str, time_gap_s: float, car: int, column: str) -> Any:
        f = self.followers
        rows = f[(f["run"] == run) & (f["controller"] == controller) & (f["time_gap_s"] == time_gap_s)]
        return rows[rows["car"] == car][column].iloc[0]

    def result(self, run: str, controller: str, time_gap_s: float) -> Result:
        return _find(self.runs, run, controller, time_gap_s).result

    def claim(self, holds: bool, statement: str) -> None:
        self.claims.claim(holds, statement)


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
        reaction_threshold=f"{paper.REACTION_THRESHOLD_MPS2:g}",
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
    from ..stability import DEFAULT_TIME_GAP_BOUNDS_S, peak_string_gain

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
    lo, hi = amplifying_band_rps("ctg", paper.CTG_BAND_TIME_GAP_S, lag_s)
    gains = {T: metrics.string_gain(res, window_s=paper.GAIN_WINDOW_S) for T, res in f.extras["ctg_runs"].items()}
    w20, w40 = 2 * math.pi / 20, 2 * math.pi / 40
    f.values.update(
        ctg_h_s=f"{paper.CTG_BAND_TIME_GAP_S:g}",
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
        published = paper.PAPER_RMS_LAST_CAR_MPS2[(run, "acc", 1.1)]
        leader = metrics.summarize(f.result(run, "acc", 1.1), window_s=paper.STEADY_OSCILLATION_WINDOW_S)
        v[f"acc_steady_T{T}"], v[f"acc_window_T{T}"] = _f(steady), _f(window)
        v[f"paper_acc_T{T}"] = f"{published:.3f}"
        v[f"paper_cacc_T{T}"] = f"{paper.PAPER_RMS_LAST_CAR_MPS2[(run, 'cacc', 0.6)]:.3f}"
        v[f"leader_rms_T{T}"] = f"{float(leader.loc[0, 'rms_accel_mps2']):.4f}"
        v[f"cacc_window_T{T}"] = _f(float(f.row(run, "cacc", "rms_accel_last_mps2", 0.6)))
        f.claim(abs(steady / published - 1) < 0.05, f"the ACC's steady RMS is within 5 % of the paper's at T = {T} s")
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
        mask = res.window_mask(paper.GAIN_WINDOW_S)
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
    age = res.msg_age_s[1:, res.window_mask(paper.GAIN_WINDOW_S)]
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
    window = default_wet.window_mask(paper.BRAKING_WINDOW_S)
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
        for _, c, h, _ in paper.CONTROLLERS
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


CAR_LEADER_COLUMNS = {
    "rms_accel_last_mps2": "rms_accel_last",
    "max_string_gain_l2": "max_gain_l2",
    "min_gap_worst_m": "min_gap_worst",
    "max_decel_worst_mps2": "max_decel_worst",
}
"""The figures the car-leader comparison shows: column of :func:`reproduction_table` → its short name."""


def car_leader_table(paper_leader: pd.DataFrame, car_leader: pd.DataFrame) -> pd.DataFrame:
    """The figures of :data:`CAR_LEADER_COLUMNS` of every (run, controller, h) with the paper's
    lag-free leader (``…_paper``) and with the leader a car (``…_car``), and each run's outcome."""
    key = ["run", "controller", "time_gap_s"]
    cols = [*key, "outcome", *CAR_LEADER_COLUMNS]
    merged = paper_leader[cols].merge(car_leader[cols], on=key, suffixes=("_paper", "_car"), validate="one_to_one")
    order = [*key]
    for col, short in CAR_LEADER_COLUMNS.items():
        merged = merged.rename(columns={f"{col}_paper": f"{short}_paper", f"{col}_car": f"{short}_car"})
        order += [f"{short}_paper", f"{short}_car"]
    return merged[[*order, "outcome_paper", "outcome_car"]]


def _car_leader(f: _Facts) -> None:
    table = car_leader_table(f.table, f.extras["car_leader"])
    osc = table[table["run"].str.startswith("oscillation")]
    brk = table[table["run"].str.startswith("braking")]
    f.values["car_leader_oscillation_table"] = markdown_table(
        osc[["run", "controller", "time_gap_s", "rms_accel_last_paper", "rms_accel_last_car",
             "max_gain_l2_paper", "max_gain_l2_car"]]
    )  # fmt: skip
    f.values["car_leader_braking_table"] = markdown_table(
        brk[["run", "controller", "time_gap_s", "min_gap_worst_paper", "min_gap_worst_car", "max_decel_worst_paper",
             "max_decel_worst_car", "outcome_paper", "outcome_car"]]
    )  # fmt: skip
    change = (osc["rms_accel_last_car"] / osc["rms_accel_last_paper"] - 1.0).abs()
    worst = osc.loc[change.idxmax()]
    f.values["car_leader_rms_change_pct"] = _f(100.0 * float(change.max()), 2)
    f.values["car_leader_rms_change_row"] = f"{worst['controller']}, h = {worst['time_gap_s']:g} s, {worst['run']}"
    gap_shift = brk["min_gap_worst_car"] - brk["min_gap_worst_paper"]
    f.values["car_leader_gap_shift_min_m"] = _f(float(np.nanmin(gap_shift)), 2)
    f.values["car_leader_gap_shift_max_m"] = _f(float(np.nanmax(gap_shift)), 2)
    collided = {side: int((brk[f"outcome_{side}"] != "complete").sum()) for side in ("paper", "car")}
    f.values["car_leader_collisions_paper"] = str(collided["paper"])
    f.values["car_leader_collisions_car"] = str(collided["car"])
    f.values["car_leader_braking_runs"] = str(len(brk))
    car = f.extras["car_leader"]
    ploeg = car[(car["run"] == "oscillation_T20") & (car["controller"] == "ploeg")].iloc[0]
    f.values["car_leader_ploeg_gain_max"] = _f(float(ploeg["max_string_gain_l2"]), 3)
    f.values["car_leader_ploeg_gain_car"] = str(int(ploeg["max_string_gain_car"]))
    f.claim(float(ploeg["max_string_gain_l2"]) < 1.0, "Ploeg is string stable for every car behind the car leader")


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
    _car_leader(facts)
    facts.claims.check()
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
    shipped ``paper_reproduction.md`` (:data:`REPORT_TEMPLATE`) unless
    ``template_path`` is given.
    """
    template_path = REPORT_TEMPLATE if template_path is None else Path(template_path)
    if not template_path.exists():
        raise ConfigError(
            f"report template not found: {template_path} (the shipped one is {REPORT_TEMPLATE}; pass an existing file)"
        )
    template = read_template_file(template_path)
    check_template(template_path)
    # the report is about the paper's controllers: the main job's MPC and CTG rows stay out
    runs = (
        paper_runs.run_all(progress)
        if runs is None
        else [r for r in runs if paper.is_reference(r.controller, r.time_gap_s)]
    )
    table = table[[paper.is_reference(c, h) for c, h in zip(table["controller"], table["time_gap_s"], strict=True)]]
    extras = report_extras(LagPlantConfig().lag_s, progress) if extras is None else extras
    values = report_values(table, follower_table(runs), runs, extras)
    return write_text(path, fill(template, values, str(template_path)))


def template_placeholders(template_path: Path = REPORT_TEMPLATE) -> set[str]:
    """The ``${name}`` placeholders of a report template."""
    return placeholders(read_template_file(Path(template_path)), str(template_path))


def check_template(template_path: Path) -> set[str]:
    """The placeholders of the report template ``template_path``, checked before any run.

    Raises :class:`ConfigError` if the file cannot be read as UTF-8 or is not a regular file
    of at most :data:`~cacc_mpc.reports.markdown.MAX_TEMPLATE_BYTES` (a FIFO, ``/dev/zero``:
    :func:`~cacc_mpc.reports.markdown.read_template_file`), if a ``$`` starts no
    valid placeholder (write ``$$`` for a dollar sign, as :class:`string.Template` wants),
    or if a placeholder is not one :func:`report_values` fills. The names it fills are
    those of the shipped template :data:`REPORT_TEMPLATE` (the report is tested against
    it); where that file is absent (an installed package) only the syntax is checked and an
    unknown name is found when the report is written.
    """
    template_path = Path(template_path)
    text = read_template_file(template_path)
    names = placeholders(text, str(template_path))
    if REPORT_TEMPLATE.is_file() and template_path.resolve() != REPORT_TEMPLATE:
        unknown = sorted(names - template_placeholders(REPORT_TEMPLATE))
        if unknown:
            raise ConfigError(
                f"the report template {str(template_path)!r} uses placeholders the report does not fill: "
                f"{', '.join(unknown)} (the names are those of the shipped {REPORT_TEMPLATE})"
            )
    return names


def write(
    out_dir: Path, progress: Callable[[str], None] | None = None, workers: int = 1, cache_dir: Path | None = None
) -> Path:
    """Run the paper's runs for the reference controllers (on ``workers`` processes) and write
    ``out_dir/paper_reproduction.md``; ``cache_dir``: reuse the results cached there by an
    earlier ``reproduce`` or ``docs`` of the same code (:func:`cacc_mpc.studies.paper_runs.run_jobs`)."""
    check_template(REPORT_TEMPLATE)  # before the runs
    runs = paper_runs.run_all(progress, workers=workers, cache_dir=cache_dir)
    table = reproduction_table(runs)
    return write_report(table, Path(out_dir) / NAME, runs, progress=progress)
