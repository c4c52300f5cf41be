"""The paper's four runs for the reference controllers, next to the paper's table.

Runs "approach and hard braking" at μ = 0.8 and 0.5 and "Oscillatory 1/2" (T = 40 s, 20 s)
for the commercial ACC at h = 1.1 s and 0.6 s, the CACC with Add-Ons at h = 0.6 s and the
Ploeg CACC at h = 0.6 s, all on the lag plant (τ = 0.5 s) with the default 5G channel, and
collects the figures of :func:`reproduction_table`. The published values are quoted for
comparison only: no controller here is tuned towards them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import pandas as pd

from . import metrics, scenarios
from .result import Result
from .simulation import simulate

PAPER_RMS_LAST_CAR_MPS2 = {
    ("oscillation_T40", "acc", 1.1): 0.121,
    ("oscillation_T40", "cacc", 0.6): 0.101,
    ("oscillation_T20", "acc", 1.1): 0.248,
    ("oscillation_T20", "cacc", 0.6): 0.170,
}
"""RMS acceleration of the 8th car in [130, 210] s, paper tables RMS_oscill1 and its T = 20 s twin."""

CONTROLLERS = (("acc", 1.1), ("acc", 0.6), ("cacc", 0.6), ("ploeg", 0.6))
"""(controller, time gap [s]) pairs of the comparison."""

RUNS = {
    "braking_mu0.8": lambda c, h: scenarios.paper_braking(0.8, c, h),
    "braking_mu0.5": lambda c, h: scenarios.paper_braking(0.5, c, h),
    "oscillation_T40": lambda c, h: scenarios.paper_oscillation(40.0, c, h),
    "oscillation_T20": lambda c, h: scenarios.paper_oscillation(20.0, c, h),
}

BRAKING_WINDOW_S = (scenarios.BRAKING_START_S - 5.0, 200.0)
"""Window of the braking figures: from just before the leader brakes to the end [s]."""


@dataclass(frozen=True)
class Run:
    """One run of the comparison and its result."""

    run: str
    controller: str
    time_gap_s: float
    result: Result


def run_all() -> list[Run]:
    """Simulate every (run, controller, time gap) of the comparison."""
    runs = []
    for run_name, make in RUNS.items():
        for controller, h in CONTROLLERS:
            runs.append(Run(run_name, controller, h, simulate(make(controller, h))))
    return runs


def _row(run: Run) -> dict[str, object]:
    res = run.result
    oscillation = run.run.startswith("oscillation")
    window = scenarios.OSCILLATION_WINDOW_S if oscillation else BRAKING_WINDOW_S
    table = metrics.summarize(res, window_s=window)
    last = table.iloc[-1]
    gain_window = (scenarios.OSCILLATION_WINDOW_S[0], 300.0) if oscillation else BRAKING_WINDOW_S
    gains = metrics.string_gain(res, window_s=gain_window)
    paper = PAPER_RMS_LAST_CAR_MPS2.get((run.run, run.controller, run.time_gap_s), math.nan)
    return {
        "run": run.run,
        "controller": run.controller,
        "time_gap_s": run.time_gap_s,
        "rms_accel_last_mps2": float(last["rms_accel_mps2"]),
        "paper_rms_accel_last_mps2": paper,
        "rms_jerk_last_mps3": float(last["rms_jerk_mps3"]),
        "min_gap_last_m": float(last["min_gap_m"]),
        "max_decel_last_mps2": float(last["max_decel_mps2"]),
        "min_spacing_error_last_m": float(last["min_spacing_error_m"]),
        "max_string_gain_l2": float(max(gains)),
        "string_gain_last_l2": float(gains[-1]),
        "collided": bool(res.collided),
        "wall_time_s": res.wall_time_s,
    }


def reproduction_table(runs: list[Run] | None = None) -> pd.DataFrame:
    """One row per (run, controller, time gap): the last car's figures and the string gains.

    Windows: [130, 210] s for the RMS in the oscillations (the paper's), [130, 300] s for
    their string gains; [145, 200] s for the braking runs. ``paper_rms_accel_last_mps2`` is
    the published value where the paper gives one.
    """
    return pd.DataFrame([_row(r) for r in (run_all() if runs is None else runs)])


def save_figures(runs: list[Run], out: Path) -> list[Path]:
    """Acceleration of the last car of every run, one PNG per run; returns the paths."""
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for run_name in RUNS:
        fig, axes = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
        for r in (r for r in runs if r.run == run_name):
            res = r.result
            label = f"{r.controller} h={r.time_gap_s} s"
            axes[0].plot(res.time_s, res.accel_mps2[-1], lw=1.0, label=label)
            axes[1].plot(res.time_s, res.gap_m[-1], lw=1.0, label=label)
        window = scenarios.OSCILLATION_WINDOW_S if run_name.startswith("oscillation") else BRAKING_WINDOW_S
        axes[0].set_xlim(*window)
        axes[0].set_ylabel("last car acceleration [m/s²]")
        axes[1].set_ylabel("last car gap [m]")
        axes[1].set_xlabel("time [s]")
        axes[0].legend(fontsize="small")
        for ax in axes:
            ax.grid(True, alpha=0.3)
        fig.suptitle(run_name)
        fig.tight_layout()
        path = out / f"{run_name}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def markdown_table(table: pd.DataFrame) -> str:
    """The table as GitHub Markdown with 3 significant digits."""
    cols = list(table.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, row in table.iterrows():
        cells = []
        for c in cols:
            v = row[c]
            cells.append(
                f"{v:.3g}" if isinstance(v, float) and math.isfinite(v) else ("–" if isinstance(v, float) else str(v))
            )
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)
