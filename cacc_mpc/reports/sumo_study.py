"""The mixed-traffic section of ``docs/sumo.md``: :mod:`cacc_mpc.cosim.study` run through
:func:`cacc_mpc.studies.sweep` at :data:`SEEDS` seeds, its tables and figures, every number
computed here (:func:`section`, called by :mod:`cacc_mpc.reports.sumo`).

Cost: 1 + 4·4 settings (0 % is one scenario for every law) × :data:`SEEDS` runs of 60 s,
3–4 CPU-seconds each, on :data:`WORKERS` processes: 6.4 to 11.3 minutes measured on two
cores shared with other work (the page states its own).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from ..controllers import controller_config
from ..cosim import study
from ..cosim.loop import OUR_DECEL_MPS2
from ..cosim.study import SPACE_TIME_PERIOD_S
from ..cosim.study_figures import space_time_figure, study_figure
from ..safety import DEFAULT_RSS
from .markdown import markdown_rows

SEEDS = 5
"""Seeds per rate and law (0 … 4)."""
WORKERS = 2
FIGURES = ("figures/sumo_study.png", "figures/sumo_space_time.png")
"""The section's figures, relative to the document's folder."""
FIGURE_RUN = (50.0, "cacc", 0)
"""(rate [%], law, seed) of the space–time figure."""


def _fmt(value: float, digits: int = 0) -> str:
    return f"{value:.{digits}f}" if math.isfinite(value) else "–"


def _interval(row: Any, column: str, digits: int = 0) -> str:
    mean, half = row[column], row[f"{column}_ci"]
    return f"{_fmt(mean, digits)} ± {_fmt(half, digits)}" if math.isfinite(mean) else "–"


HEADER = (
    "rate [%]", "law", "runs", "stream lane flow [veh/h]", "kept time gap h [s]", "road throughput [veh/h]",
    "min TTC [s]",
    "min RSS margin [m]", "runs with a collision [95 % CI of p]", "cut-ins", "wave amplification",
)  # fmt: skip
"""The columns of the section's table."""


def _cells(r: Any) -> list[str]:
    collided = f"{int(r['runs_with_collision'])} [{r['collision_p_low']:.2f}, {r['collision_p_high']:.2f}]"
    return [
        f"{r['rate_pct']:g}", r["law"], str(int(r["runs"] - r["errors"])),
        _interval(r, "stream_flow_veh_h"), _interval(r, "kept_time_gap_s", 2), _interval(r, "road_throughput_veh_h"),
        _fmt(r["min_ttc_s"], 2), _fmt(r["min_rss_margin_m"], 1), collided,
        _interval(r, "cut_ins", 1), _interval(r, "wave_amplification", 2),
    ]  # fmt: skip


def summary_rows(summary: Any) -> str:
    """The per rate and law table of the section."""
    return markdown_rows(list(HEADER), [_cells(r) for _, r in summary.iterrows()])


def braking_authority_mps2(law: str) -> float:
    """The lowest acceleration [m/s²] ``law``'s default config may command: its emergency
    authority where it has one set (the MPC's ``emergency_accel_min_mps2``), else its
    ``accel_min_mps2`` (the others' emergency brake is off by default)."""
    config = controller_config(law)
    emergency = getattr(config, "emergency_accel_min_mps2", None)
    return float(emergency if emergency is not None else getattr(config, "accel_min_mps2", math.nan))


def authority_line(laws: Any = study.LAWS) -> str:
    """The braking authority of each law, from its config, grouped by value."""
    groups: dict[float, list[str]] = {}
    for law in laws:
        groups.setdefault(braking_authority_mps2(law), []).append(law)
    parts = [f"{', '.join(names)} {value:g} m/s²" for value, names in sorted(groups.items())]
    return (
        "Braking authority (the lowest command each law may give, from its default config: the MPC's "
        "emergency authority `emergency_accel_min_mps2`, the others' `accel_min_mps2`, their emergency brake "
        f"off by default): {'; '.join(parts)}."
    )


def headline(summary: Any, table: Any) -> str:
    """The section's findings in words, from the numbers."""
    full = summary[summary["rate_pct"] == summary["rate_pct"].max()]
    human = summary[summary["law"] == "human"]
    lines = []
    if not full.empty:
        ranked = full.sort_values("stream_flow_veh_h", ascending=False)
        flows = ", ".join(
            f"{r['law']} {_fmt(r['stream_flow_veh_h'])} (kept h {_fmt(r['kept_time_gap_s'], 2)} s, "
            f"given {controller_config(r['law']).time_gap_s:g} s)"
            for _, r in ranked.iterrows()
        )
        lines.append(
            f"The stream's lane flow at {ranked.iloc[0]['rate_pct']:g} % [veh/h], highest first, with the time "
            f"gap h each law kept before the braking ({study.GAP_WINDOW_S[0]:g}–{study.GAP_WINDOW_S[1]:g} s, the "
            f"median over the equipped cars of (gap − d₀)/v): {flows}"
            + (f"; all human (0 %): {_fmt(human.iloc[0]['stream_flow_veh_h'])}." if not human.empty else ".")
            + " The flows come at these different gaps, not at one gap for every law."
        )
    lines.append(authority_line())
    collided = table[(table.get("collisions_ours", 0) > 0) | (table.get("collisions_sumo", 0) > 0)]
    if collided.empty:
        lines.append(f"No run collided (ours or SUMO's), in {int(summary['runs'].sum())} runs.")
    else:
        where = sorted({f"{r.rate_pct:g} % {r.law} (seed {r.seed})" for r in collided.itertuples()})
        lines.append(f"Runs with a collision ({len(where)}): {', '.join(where)}.")
    low = summary.loc[summary["min_ttc_s"].idxmin()]
    whose = []
    for column, who in (("min_ttc_equipped_s", "our cars'"), ("min_ttc_human_s", "SUMO's drivers'")):
        runs = table[np.isfinite(table[column].to_numpy(dtype=float))] if column in table else table.iloc[:0]
        if len(runs):
            r = runs.loc[runs[column].idxmin()]
            law = "human" if r["rate_pct"] == 0.0 else r["law"]
            whose.append(f"{who} {_fmt(r[column], 2)} s ({r['rate_pct']:g} % {law}, seed {r['seed']})")
    lines.append(
        f"The smallest TTC of any stream car over all runs: {_fmt(low['min_ttc_s'], 2)} s "
        f"({low['rate_pct']:g} % {low['law']}); the smallest of " + ", of ".join(whose) + "."
    )
    amp = summary.loc[summary["wave_amplification"].idxmax()]
    lines.append(
        f"The braking wave grows most along the stream at {amp['rate_pct']:g} % {amp['law']} "
        f"(last car's speed drop {_fmt(amp['wave_amplification'], 2)} ± "
        f"{_fmt(amp['wave_amplification_ci'], 2)}× the lead car's)"
        + (f"; the all-human stream: {_fmt(human.iloc[0]['wave_amplification'], 2)}×." if not human.empty else ".")
    )
    steady = summary[(summary["runs"] > 1) & (summary["stream_flow_veh_h_ci"] == 0.0) & (summary["rate_pct"] == 100.0)]
    if not steady.empty:
        settings = ", ".join(f"{r['rate_pct']:g} % {r['law']}" for _, r in steady.iterrows())
        lines.append(
            f"The stream's lane flow is the same in every seed at {settings} (± 0): there the stream holds no "
            "SUMO driver, and the seed (SUMO's traffic around it, our channel's draws) did not move its "
            "crossings of the line."
        )
    margins = summary["min_rss_margin_m"].to_numpy(dtype=float)
    if margins.size and (margins < 0).all():
        lines.append(
            "Every setting's smallest RSS margin is negative (largest of them "
            f"{_fmt(float(margins.max()), 1)} m): RSS's worst case (the front car braking at "
            f"{DEFAULT_RSS.brake_max_mps2:g} m/s², ρ = {DEFAULT_RSS.response_time_s:g} s) asks for more than "
            f"any law's gap or SUMO's drivers' at {3.6 * study.STREAM_SPEED_MPS:.0f} km/h."
        )
    errors = int(summary["errors"].sum())
    if errors:
        lines.append(f"{errors} run(s) raised (an error row each, left out of every statistic).")
    return "\n".join(f"- {line}" for line in lines)


def krauss_gap_m(speed_mps: float, leader_decel_mps2: float) -> float:
    """The gap [m] behind a leader that may brake at ``leader_decel_mps2`` at which Krauss's
    safe speed lets one of :data:`~cacc_mpc.cosim.study.STUDY_TRAFFIC`'s drivers (τ, its
    decel b) keep ``speed_mps``: minGap + v·τ + v²/(2b) − v²/(2 b_leader) (Krauß 1998,
    the safe speed's steady state; SUMO's ``MSCFModel_Krauss``)."""
    t = study.STUDY_TRAFFIC
    v = speed_mps
    return t.min_gap_m + v * t.tau_s + v * v / (2.0 * t.decel_mps2) - v * v / (2.0 * leader_decel_mps2)


def section(out_dir: Path, progress: Callable[[str], None] | None = None) -> str:
    """Run the study, write its figures under ``out_dir`` and return the section's Markdown."""
    say = progress or (lambda line: None)
    say(f"mixed-traffic study: {len(study.RATES_PCT)} rates × {len(study.LAWS)} laws × {SEEDS} seeds")
    started = time.perf_counter()
    table = study.run_study(study.RATES_PCT, study.LAWS, SEEDS, workers=WORKERS, progress=False)
    wall_s = time.perf_counter() - started
    summary = study.summarize(table)
    figures = Path(out_dir) / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    study_figure(summary, Path(out_dir) / FIGURES[0])
    rate, law, seed = FIGURE_RUN
    say("mixed-traffic study: the space–time run")
    traced = study.figure_run(rate, law, seed)
    space_time_figure(traced, Path(out_dir) / FIGURES[1], f"{rate:g} % {law}, seed {seed}: the platoon's lane")
    drops = [traced.metadata["mixed_traffic"][f"speed_drop_{i}_mps"] for i in range(study.STREAM_CARS + 1)]
    return SECTION.format(
        s=study,
        headline=headline(summary, table),
        table=summary_rows(summary),
        seeds=SEEDS,
        seeds_last=SEEDS - 1,
        runs=table.attrs.get("computed", len(table)),
        rows=len(table),
        wall_min=wall_s / 60.0,
        workers=WORKERS,
        speed_kmh=3.6 * study.STREAM_SPEED_MPS,
        unseen_gap=krauss_gap_m(study.STREAM_SPEED_MPS, OUR_DECEL_MPS2),
        our_decel=OUR_DECEL_MPS2,
        sample_s=SPACE_TIME_PERIOD_S,
        brake_to_kmh=3.6 * study.BRAKE_TO_MPS,
        drop=study.STUDY_ROAD.merge_at_m + study.STUDY_ROAD.merge_length_m,
        figure=f"{rate:g} % {law}, seed {seed}",
        fig_drops=" ".join(f"{d:.1f}" for d in drops),
        study_png=FIGURES[0],
        space_png=FIGURES[1],
    )


SECTION = """## Mixed traffic: our cars among SUMO's drivers

Module `cacc_mpc.cosim.study`, run by `cacc-mpc cosim-study --out DIR` or
`cosim.study.run_study(...)` through `studies.sweep` (`sweep(run=MixedTrafficRun())`).
A three-lane motorway with an on-ramp joining at {s.STUDY_ROAD.merge_at_m:.0f} m (acceleration lane to
{drop:.0f} m); SUMO's human drivers (Krauss, LC2013 lane changes) enter the main road at
{s.MAIN_FLOW_VEH_H:.0f} veh/h and the ramp at {s.RAMP_FLOW_VEH_H:.0f} veh/h. In the rightmost lane, a lead car at
{speed_kmh:.0f} km/h and a stream of {s.STREAM_CARS} followers, of which round(p·{s.STREAM_CARS}/100) are our
cars running the law, spread evenly, the rest SUMO's drivers (an equipped car behind a
human has radar only: a human sends no V2V); the stream's humans keep their lane, everyone
else changes lanes as SUMO's model says (the cut-ins). 0 % is the all-human stream, one
scenario for every law. One more car of ours (radar ACC) {s.TRAILER_GAP_M:.0f} m behind the
stream closes the platoon (the harness needs a follower of ours at 0 %) and is counted
nowhere. At {s.BRAKE_AT_S:.0f} s the lead car brakes at {s.BRAKE_MPS2:g} m/s² to {brake_to_kmh:.0f}
km/h, holds {s.HOLD_S:g} s and accelerates back at {s.RECOVER_MPS2:g} m/s². SUMO's drivers see our cars
brake as they do (`apparentDecel`, their own {s.STUDY_TRAFFIC.decel_mps2:g} m/s²: else
Krauss's safe speed, which assumes the car ahead may brake at its full decel, keeps
{unseen_gap:.0f} m at {speed_kmh:.0f} km/h behind a car of ours, whose SUMO type brakes at
{our_decel:g} m/s²). SUMO's `--seed` is drawn from the run's
seed (stream `SUMO_SEED` of `cacc_mpc.streams`).

Measures (`cosim.study` docstring): the stream's lane flow (vehicles entering the rightmost
lane at the end of the acceleration lane between the lead car and the last stream car, per
hour of that interval: the capacity the law gives the lane); the road throughput (all lanes,
from {s.THROUGHPUT_FROM_S:.0f} s to the end: the road had filled by then; a {s.DURATION_S:.0f} s run leaves
a short window, so it is a noisy, demand-bound number); collisions, ours and SUMO's
(`simulation.getCollisions`); the smallest TTC and RSS margin of any stream follower, humans
included, to whatever is ahead; cut-ins (cars not of the stream ever directly ahead of a
stream car); the wave amplification, the last stream car's speed drop over the lead car's;
the time gap our equipped cars kept from {s.GAP_WINDOW_S[0]:.0f} s to the braking (`kept_time_gap_s`: the
median over them, trailer and lead car left out, of each one's median (gap − d₀)/v over its
steady-following samples, `metrics.kept_time_gap_s`; to whatever SUMO says is ahead, a
human driver included; `effective_time_gap_s`, gap/v, is in the CSV).

{seeds} seeds (0 … {seeds_last}) per rate and law, {s.DURATION_S:.0f} s runs: {rows} rows,
{runs} runs computed on {workers} processes in {wall_min:.1f} min when this page was
written. Means with their 95 % Student interval over the seeds; min TTC and RSS margin are
the smallest over the seeds; collisions with the exact Clopper–Pearson interval.

{headline}

{table}

![the measures against the penetration rate]({study_png})

Space–time diagram of one run ({figure}): every vehicle
of the rightmost lane every {sample_s:g} s, coloured by speed; the lead car's braking at
{s.BRAKE_AT_S:.0f} s runs back through the stream. Speed drops of the stream's cars, lead car
first [m/s]: {fig_drops}.

![space-time diagram]({space_png})

What is worse than hoped, or not measured: the road throughput is bound by the demand
({s.MAIN_FLOW_VEH_H:.0f} + {s.RAMP_FLOW_VEH_H:.0f} veh/h) and counted over a short window, so its intervals are
wide; the TTC and RSS columns mix SUMO's drivers and ours (the CSV of `cosim-study` has
`min_ttc_equipped_s` and `min_ttc_human_s` apart); the stream is one stream of {s.STREAM_CARS}
cars in one lane, the other lanes carry humans only; the MPC, the CACC and Ploeg's law
behind a human run on their radar-only fallbacks, so their V2V advantage shows only
between neighbouring equipped cars.
"""
