"""``docs/degraded_modes.md``: what every controller does when its radar or its V2V link
fails, and the fault runs that show it, computed here.

The behaviour table is written from the configs' defaults (hold times, gaps, rates); the
results table runs every controller through the paper's braking (μ 0.8 and 0.5), the
stop-and-go and the wet patch, each with ideal sensors and with every fault, at the
scenarios' full lengths. About two minutes on two cores: ``cacc-mpc docs degraded_modes``.

The runs go through :func:`cacc_mpc.studies.sweep` (executors, progress, run cache): the
fault table over (controller, case, fault) of :func:`fault_run`, the windows over (window,
controller) of :func:`window_run`, both measured by :func:`fault_measures`; a case, a fault
and a window are names of the tables below, so a grid row says which run it is.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from .. import scenarios
from ..channel import ChannelConfig
from ..controllers import controller_config
from ..controllers.degraded import RESUME_JERK_MPS3, V2V_TRACK_MARGIN_M
from ..errors import SimulationError
from ..faults import RadarDropout, V2VOutage
from ..result import Collision, Result
from ..scenario import Scenario
from ..sensors import RadarConfig
from ..simulation import simulate
from ..studies import sweep
from .markdown import markdown_rows, write_text

NAME = "degraded_modes.md"


def _config(name: str, **fields: Any) -> Any:
    """The registered config of ``name``, typed loosely: the tables read each law's own fields."""
    return controller_config(name, **fields)


CONTROLLERS = ("acc", "cacc", "ploeg", "ctg", "mpc")
SCENARIOS = {
    "braking μ=0.8": lambda c, **kw: scenarios.paper_braking(0.8, c, **kw),
    "braking μ=0.5": lambda c, **kw: scenarios.paper_braking(0.5, c, **kw),
    "stop-and-go": lambda c, **kw: scenarios.stop_and_go(c, **kw),
    "wet patch": lambda c, **kw: scenarios.wet_patch(c, **kw),
}
LATENCY_500MS = ChannelConfig(latency_mean_s=0.5, latency_min_s=0.5, latency_max_s=0.5, latency_std_s=0.0)
FAULTS: dict[str, dict[str, Any]] = {
    "none": {},
    "V2V off": {"channel": ChannelConfig(enabled=False)},
    "latency 500 ms": {"channel": LATENCY_500MS},
    "radar dropout 0.1 %": {"radar": RadarConfig(dropout_probability=0.001)},
    "radar dropout 1 %": {"radar": RadarConfig(dropout_probability=0.01)},
}
WINDOWS: dict[str, tuple[str, dict[str, Any]]] = {
    "V2V outage from 148 s, every link": (
        "braking μ=0.8",
        {"faults": tuple(V2VOutage(sender, 148.0, 200.0) for sender in range(2))},
    ),
    "V2V outage from 148 s, every link (μ=0.5)": (
        "braking μ=0.5",
        {"faults": tuple(V2VOutage(sender, 148.0, 200.0) for sender in range(2))},
    ),
    "car 1 radar blind 25–46 s (braking to a stop)": ("stop-and-go", {"faults": (RadarDropout(1, 25.0, 46.0),)}),
    "car 1 radar blind 35–55 s (at standstill)": ("stop-and-go", {"faults": (RadarDropout(1, 35.0, 55.0),)}),
}


def fault_run(controller: str = "acc", case: str = "braking μ=0.8", fault: str = "none") -> Scenario:
    """The run of the fault table: ``controller`` in the scenario ``case`` (a key of
    :data:`SCENARIOS`) with the fault ``fault`` (a key of :data:`FAULTS`)."""
    return SCENARIOS[case](controller, **FAULTS[fault])


def window_run(controller: str = "acc", window: str | None = None) -> Scenario:
    """The run of the fault-window table: ``controller`` under the fault window ``window``
    (a key of :data:`WINDOWS`; None: the first)."""
    case, fields = WINDOWS[next(iter(WINDOWS)) if window is None else window]
    return SCENARIOS[case](controller, **fields)


def command_floor_mps2(config: Any, mu_estimate: np.ndarray, step_s: float) -> np.ndarray | float:
    """The lowest command ``config`` allows [m/s²]: ``accel_min_mps2``, or for a law with an
    emergency authority its ``emergency_accel_min_mps2`` whatever μ̂: the MPC's full braking in
    an emergency and a reference law's emergency brake (:mod:`cacc_mpc.controllers.aeb`) command
    that authority and let the tyres limit it. ``mu_estimate`` (vehicle × step) and ``step_s``
    are kept for callers of the earlier floor max(authority, −μ̂ g); they no longer change it."""
    del mu_estimate, step_s
    authority = getattr(config, "emergency_accel_min_mps2", None)
    return float(config.accel_min_mps2 if authority is None else authority)


def fault_measures(result: Result) -> dict[str, Any]:
    """Smallest gap over every follower, the first collision (car, its predecessor, time; 0,
    0 and NaN without one), the largest command behind a stopped car (gap < 10 m, car ahead
    < 0.01 m/s) and whether every command was finite and within the config's limits
    (:func:`command_floor_mps2` below)."""
    config = _config(result.controller_names[1])
    ran = np.isfinite(result.speed_mps[1])
    cmd = result.accel_cmd_mps2[1:, ran]
    floor = command_floor_mps2(config, result.mu_estimate[1:, ran], float(result.time_s[1] - result.time_s[0]))
    within = bool(
        np.isfinite(cmd).all() and (cmd >= floor - 1e-12).all() and (cmd <= config.accel_max_mps2 + 1e-12).all()
    )
    behind_stopped = (result.speed_mps[:-1] < 0.01) & (result.gap_m[1:] < 10.0)
    cmd_stopped = result.accel_cmd_mps2[1:][behind_stopped]
    first = result.collisions[0] if result.collisions else None
    return {
        "min_gap_m": float(np.nanmin(result.gap_m[1:])),
        "collision_car": first.follower if first else 0,
        "collision_leader": first.leader_index if first else 0,
        "collision_time_s": first.time_s if first else float("nan"),
        "max_cmd_behind_stopped_mps2": float(cmd_stopped.max()) if cmd_stopped.size else float("nan"),
        "within_limits": within,
    }


def _measured(row: dict[str, Any]) -> dict[str, Any]:
    """A sweep row as the tables read it: the collision as a :class:`Collision` or None."""
    collided = int(row["collision_car"]) > 0
    return {
        "min_gap_m": row["min_gap_m"],
        "collision": Collision(row["collision_time_s"], int(row["collision_car"]), int(row["collision_leader"]))
        if collided
        else None,
        "max_cmd_behind_stopped_mps2": row["max_cmd_behind_stopped_mps2"],
        "within_limits": bool(row["within_limits"]),
    }


def measure(job: tuple[str, str, dict[str, Any]]) -> dict[str, Any]:
    """One run (controller, scenario name, its fields) measured as the tables read it."""
    controller, scenario, kwargs = job
    return _measured(fault_measures(simulate(SCENARIOS[scenario](controller, **kwargs))))


def _sweep(factory: Callable[..., Scenario], grid: dict[str, list[str]], **options: Any) -> list[dict[str, Any]]:
    table = sweep(factory, grid, metrics=fault_measures, **options)
    failed = table[table["status"] == "error"]
    if not failed.empty:
        raise SimulationError("degraded-mode runs failed: " + "; ".join(str(e) for e in failed["error"]))
    return [_measured(row) for row in table.to_dict("records")]


def cell(m: dict[str, Any]) -> str:
    if m["collision"] is not None:
        c = m["collision"]
        return f"**collision** (car {c.follower}, {c.time_s:.1f} s)"
    return f"{m['min_gap_m']:.2f}"


def behaviour_table() -> str:
    acc, cacc, ploeg, ctg, mpc = (_config(c) for c in CONTROLLERS)

    def lost(config: Any) -> str:
        return (
            f"speed control with the acceleration capped at 0 m/s² for {config.target_lost_coast_s:g} s, then "
            f"the cap rises at {RESUME_JERK_MPS3:g} m/s³; at standstill it stays 0 (no drive-off without a target)"
        )

    def held(config: Any) -> str:
        return (
            f"for {config.radar_hold_s:g} s after the last valid sample: R̂ = R₀ + Ṙ₀ (t − t₀), Ṙ̂ = Ṙ₀, the "
            "held target; the law runs on it"
        )

    def held_v2v(config: Any) -> str:
        return (
            f"for {config.radar_hold_s:g} s: R̂, Ṙ̂ from the predecessor's fresh message (dead-reckoned), else "
            f"R₀ + Ṙ₀ (t − t₀); after that fresh messages keep the track while R̂ ≤ R₀ + {V2V_TRACK_MARGIN_M:g} m, "
            "braking only (command ≤ 0)"
        )

    rows = [
        [
            "ACC",
            "radar dropout (R = NaN)",
            held(acc),
            "next valid sample: the law as printed",
            "SPACING_DEGRADED for a following mode (LINEAR, PARABOLIC, SPACING) on held data; NONE",
        ],
        ["ACC", "target still lost after the hold", lost(acc), "next valid sample", "SPEED; NONE"],
        [
            "CACC",
            "radar dropout",
            held_v2v(cacc),
            "next valid sample",
            "SPACING_DEGRADED for a following mode on held data; NONE",
        ],
        ["CACC", "target still lost after the hold and V2V", lost(cacc), "next valid sample", "SPEED; NONE"],
        [
            "CACC",
            f"no fresh message (Preceding or Leading) for {cacc.max_message_age_s:g} s "
            "(before the first message: after following that long)",
            f"Add-Ons off (Ṙ_mod = Ṙ, no d_brak/h_mod): the commercial ACC, its gap moving from "
            f"{cacc.time_gap_s:g} s to {cacc.degraded_time_gap_s:g} s at "
            f"{cacc.time_gap_rate_s_per_s:g} s/s (RH, switching line, d_set, τ_v = h(t)); grip limits stay",
            f"messages fresh for {cacc.v2v_recovery_s:g} s: Add-Ons on, gap back to h at the same rate",
            "SPACING_DEGRADED instead of SPACING (other ACC modes as they are); NONE",
        ],
        [
            "Ploeg",
            "radar dropout",
            held_v2v(ploeg),
            "next valid sample",
            "SPACING_DEGRADED; NONE",
        ],
        ["Ploeg", "target still lost after the hold and V2V", lost(ploeg), "next valid sample", "SPEED; NONE"],
        [
            "Ploeg",
            f"no message yet (first {ploeg.max_message_age_s:g} s of following)",
            "eq. (8) without feed-forward at h",
            "first fresh message",
            "SPACING_DEGRADED; NONE",
        ],
        [
            "Ploeg",
            f"newest message older than {ploeg.max_message_age_s:g} s",
            f"CTG law (λ = {ploeg.degraded_gain_lambda_1ps:g} 1/s) at a gap moving from "
            f"{ploeg.time_gap_s:g} s to {ploeg.degraded_time_gap_s:g} s at "
            f"{ploeg.time_gap_rate_s_per_s:g} s/s, entered with a decaying offset "
            "(continuous command)",
            f"messages fresh for {ploeg.v2v_recovery_s:g} s: eq. (8) from the last command, "
            "gap back to h at the same rate",
            "SPACING_DEGRADED; NONE",
        ],
        ["CTG", "radar dropout", held(ctg), "next valid sample", "SPACING_DEGRADED; NONE"],
        ["CTG", "target still lost after the hold", lost(ctg), "next valid sample", "SPEED; NONE"],
        [
            "MPC",
            "radar dropout",
            f"R̂, Ṙ̂ dead-reckoned (Ṙ from the predecessor's fresh V2V speed, else Ṙ₀ corrected by the "
            f"ego's speed change; R integrated) for {mpc.radar_hold_s:g} s after the last valid sample; "
            "then, with a fresh V2V message placing the predecessor no farther than the radar last saw "
            "it, its dead-reckoned position, commands capped at 0 m/s² (brake only)",
            "next valid sample",
            "SPACING_DEGRADED; OPTIMAL",
        ],
        [
            "MPC",
            "target still lost after the hold (no V2V track)",
            "speed control u = k(v_set − v), jerk-limited, under the closed-form laws' ceiling (0 m/s² "
            f"for 2 s, then rising at {RESUME_JERK_MPS3:g} m/s³; 0 at standstill)",
            "next valid sample",
            "SPEED; NONE",
        ],
        [
            "MPC",
            f"no fresh message (older than {mpc.max_message_age_s:g} s)",
            "constant-speed predecessor (preview a_p = 0), gap max(h, degraded_time_gap_s) "
            f"(default {mpc.degraded_time_gap_s}: h)",
            "first fresh message",
            "SPACING_DEGRADED; OPTIMAL",
        ],
        [
            "MPC",
            "solver failure or non-finite solution (also an injected SolverFault)",
            "in an emergency or with a negative braking-distance margin: brake towards a_min(μ̂) at the "
            "emergency jerk bound, unless a plan made in the emergency (at most 1 s old) is at hand; "
            "otherwise the previous plan shifted (up to 1 s), then the unconstrained linear law; "
            "clipped to the input and jerk bounds",
            "next successful solve",
            "as the step's mode; FALLBACK",
        ],
        [
            "MPC",
            f"emergency: preview below −min({mpc.emergency_decel_mps2:g} m/s², half the grip limit), braking "
            "margin < 0, closing needs more than that, or the last solve needed slack",
            f"the lower jerk bound widens to reach the grip limit within {mpc.brake_rise_time_s:g} s; a braking "
            "predecessor is previewed braking on until it stops",
            "when none holds",
            "MPC or SPACING_DEGRADED; OPTIMAL",
        ],
    ]
    return markdown_rows(["controller", "trigger", "fallback", "recovery", "mode; solver_status"], rows)


def parameter_table() -> str:
    fields = (
        "radar_hold_s",
        "target_lost_coast_s",
        "max_message_age_s",
        "v2v_recovery_s",
        "degraded_time_gap_s",
        "time_gap_rate_s_per_s",
        "degraded_gain_lambda_1ps",
    )
    rows = []
    for name in CONTROLLERS:
        config = _config(name)
        values = [f"{getattr(config, f)}" if hasattr(config, f) else "—" for f in fields]
        rows.append([name, f"{config.time_gap_s:g}", *values])
    return markdown_rows(["controller", "time_gap_s", *fields], rows)


def ploeg_pd_peak_gain(time_gap_s: float = 0.7, lag_s: float = 0.5) -> float:
    """sup |Γ(jω)| of eq. (8) without feed-forward, Γ = (k_p + k_d s)/((hs + 1)(s²(τs + 1) + k_d s + k_p))."""
    config = _config("ploeg")
    kp, kd = config.gain_kp_1ps2, config.gain_kd_1ps
    s = 1j * np.geomspace(1e-3, 1e2, 20001)
    gamma = (kp + kd * s) / ((time_gap_s * s + 1) * (s * s * (lag_s * s + 1) + kd * s + kp))
    return float(np.abs(gamma).max())


def outage_smoothness(controller: str) -> tuple[float, float]:
    """(largest |du/dt| [m/s³], deepest command [m/s²]) of car 1 when it hears nothing from
    5 s to 15 s in steady following at 80 km/h."""
    sc = scenarios.paper_oscillation(
        controller=controller, n_vehicles=3, duration_s=30.0, faults=(V2VOutage(0, 5.0, 15.0, receiver=1),)
    )
    u = simulate(sc).accel_cmd_mps2[1]
    return float(np.abs(np.diff(u)).max() / 0.01), float(u.min())


def ramp_rate_sweep(rates: tuple[float, ...] = (0.05, 0.1, 0.2)) -> dict[float, float]:
    """Smallest gap of the CACC in the paper braking (μ 0.8) with every link lost from 148 s."""
    faults = tuple(V2VOutage(sender, 148.0, 200.0) for sender in range(2))
    out = {}
    for rate in rates:
        config = _config("cacc", time_gap_rate_s_per_s=rate)
        out[rate] = float(np.nanmin(simulate(scenarios.paper_braking(0.8, config, faults=faults)).gap_m[1:]))
    return out


def cacc_stop_and_go_deficit_m() -> float:
    """How far car 1 of the CACC without V2V is inside the ACC's 1.1 s gap when the leader
    starts braking (20 s) in the stop-and-go."""
    result = simulate(scenarios.stop_and_go("cacc", channel=ChannelConfig(enabled=False), duration_s=20.0))
    return float(2.0 + 1.1 * result.speed_mps[1, -1] - result.gap_m[1, -1])


def write(
    out_dir: Path,
    progress: Callable[[str], None] | None = None,
    workers: int = 2,
    executor: str = "processes",
    cache_dir: str | os.PathLike[str] | None = None,
) -> Path:
    """Run the fault runs (:func:`cacc_mpc.studies.sweep` with ``executor``, ``workers`` and
    the run cache ``cache_dir``) and write ``out_dir/degraded_modes.md``."""
    jobs = [(c, s, f) for c in CONTROLLERS for s in SCENARIOS for f in FAULTS]
    windows = [(c, w) for w in WINDOWS for c in CONTROLLERS]
    if progress is not None:
        progress(f"{len(jobs) + len(windows)} runs")
    options = {"executor": executor, "workers": workers, "cache_dir": cache_dir, "progress": progress is not None}
    grid = {"controller": list(CONTROLLERS), "case": list(SCENARIOS), "fault": list(FAULTS)}
    results = _sweep(fault_run, grid, **options)  # the grid's order is that of ``jobs``
    window_results = _sweep(window_run, {"window": list(WINDOWS), "controller": list(CONTROLLERS)}, **options)
    by_key = dict(zip(jobs, results, strict=True))
    by_window = dict(zip(windows, window_results, strict=True))

    rows = []
    for c in CONTROLLERS:
        for f in FAULTS:
            ms = [by_key[(c, s, f)] for s in SCENARIOS]
            stopped = by_key[(c, "stop-and-go", f)]["max_cmd_behind_stopped_mps2"]
            rows.append(
                [c, f, *(cell(m) for m in ms), f"{stopped:.2f}", "yes" if all(m["within_limits"] for m in ms) else "NO"]
            )
    results_table = markdown_rows(
        [
            "controller",
            "fault",
            *(f"{s}: min gap [m]" for s in SCENARIOS),
            "stop-and-go: max a_cmd behind a stopped car [m/s²]",
            "commands finite, within limits",
        ],
        rows,
    )
    window_rows = [[w, *(cell(by_window[(c, w)]) for c in CONTROLLERS)] for w in WINDOWS]
    windows_table = markdown_rows(["fault window", *(f"{c}: min gap [m]" for c in CONTROLLERS)], window_rows)

    collided = sorted({c for (c, _, f), m in by_key.items() if m["collision"] is not None and f != "none"})
    window_collided = sorted({f"{c} in “{w}”" for (c, w), m in by_window.items() if m["collision"] is not None})
    (cacc_jerk, cacc_min), (ploeg_jerk, ploeg_min) = outage_smoothness("cacc"), outage_smoothness("ploeg")
    sweep = ramp_rate_sweep()
    cacc = _config("cacc")
    text = DOC.format(
        window_collided="; ".join(window_collided) if window_collided else "none",
        ploeg_pd_peak=ploeg_pd_peak_gain(),
        cacc_jerk=cacc_jerk,
        cacc_min=cacc_min,
        ploeg_jerk=ploeg_jerk,
        ploeg_min=ploeg_min,
        sweep=", ".join(f"{gap:.1f} m at {rate:g} s/s" for rate, gap in sweep.items()),
        cacc_deficit=cacc_stop_and_go_deficit_m(),
        ramp_s=(cacc.degraded_time_gap_s - cacc.time_gap_s) / cacc.time_gap_rate_s_per_s,
        cacc_h=cacc.time_gap_s,
        cacc_degraded_h=cacc.degraded_time_gap_s,
        age_s=cacc.max_message_age_s,
        age_ms=1000.0 * cacc.max_message_age_s,
        age_broadcasts=round(cacc.max_message_age_s / ChannelConfig().broadcast_period_s, 6),
        broadcast_hz=round(1.0 / ChannelConfig().broadcast_period_s, 6),
        hold_s=cacc.radar_hold_s,
        hold_error_m=5.0 * cacc.radar_hold_s**2 / 2.0,
        rate=cacc.time_gap_rate_s_per_s,
        rate_speed=round(cacc.time_gap_rate_s_per_s * 25.0, 6),
        recovery_s=cacc.v2v_recovery_s,
        behaviour=behaviour_table(),
        parameters=parameter_table(),
        results=results_table,
        windows=windows_table,
        collided=", ".join(collided) if collided else "none",
        cacc_sg_off=by_key[("cacc", "stop-and-go", "V2V off")]["min_gap_m"],
        pushy=", ".join(
            f"{c}, {f}: {m['max_cmd_behind_stopped_mps2']:.2f} m/s²"
            for (c, sc, f), m in by_key.items()
            if sc == "stop-and-go" and m["max_cmd_behind_stopped_mps2"] > 0.1
        )
        or "none",
    )
    return write_text(Path(out_dir) / NAME, text)


DOC = """# Degraded modes

What each controller does when its radar loses the target or its V2V link fails, and what
it records. Written by `cacc-mpc docs degraded_modes --out docs` from the code (do not edit by hand);
the shared pieces are in `cacc_mpc/controllers/degraded.py`, the laws' docstrings give the
equations and their sources, `tests/test_degraded_modes.py` checks every row.

A radar dropout reads as "no target" (R = NaN). A V2V message counts as missing when it is
older than the controller's `max_message_age_s` ({age_s:g} s, {age_broadcasts:g} missed {broadcast_hz:g} Hz
broadcasts). With ideal sensors and a working channel none of the degraded modes acts: the
paper's ACC and CACC and Ploeg's law give the same commands, bit for bit, as without them
(`tests/test_reproduction.py`, `tests/test_acc.py`, `tests/test_cacc.py`).

## Behaviour

{behaviour}

Why these choices (ours unless a source is named):

- **Radar hold.** A tracking radar coasts a track through a few missed detections; so do
  the laws, on the held range, for {hold_s:g} s (as the MPC's `radar_hold_s`). Within {hold_s:g} s a
  predecessor braking unseen at 5 m/s² is off the held estimate by 5·{hold_s:g}²/2 = {hold_error_m:.1f} m.
- **No speed control into a car that was just there.** Without the ceiling one 10 ms
  dropout at standstill made Ploeg command +2 m/s² into the stopped car, and the CACC and
  the ACC accelerated too (the CACC collided in stop-and-go with 1 % dropouts).
- **V2V carries the track only for braking.** V2V locates the predecessor but cannot
  confirm that it is still in the lane; on V2V alone the car may brake for it, never
  accelerate, and the track ends once V2V places the predecessor farther than the radar last
  saw it (it moved away).
- **Ploeg without V2V: CTG, not the PD.** Eq. (8) without the feed-forward is string
  unstable up to h ≈ 3 s at τ = 0.5 s (|Γ| peaks at {ploeg_pd_peak:.2f} for h = 0.7 s) and
  collided in the stop-and-go, the wet patch and both braking runs. The CTG law is string stable iff
  h ≥ 2τ (Rajamani 2012, §7.5), hence 1.1 s, the paper's ACC gap.
- **The CACC without V2V: the ACC at 1.1 s.** Its Winner law with τ_v = h is the CTG law
  with λ = h/γ, string stable iff h ≥ 2τ; at the CACC's 0.6 s it is not.
- **Rate-limited gap, {rate:g} s/s.** The desired distance moves at {rate:g}·v ({rate_speed:g} m/s at 25 m/s):
  with car 1 deaf from 5 s to 15 s at 80 km/h the command changes at most at
  {cacc_jerk:.2f} m/s³ (CACC) and {ploeg_jerk:.2f} m/s³ (Ploeg), its lowest value is
  {cacc_min:.2f} and {ploeg_min:.2f} m/s², in and out of the degraded mode. A faster ramp
  opens the gap sooner (the Winner gains keep the nominal τ_v, so a growing gap never softens
  a braking); the CACC's smallest gap in the paper braking (μ = 0.8) with every link lost
  from 148 s: {sweep}.
- **Recovery after {recovery_s:g} s of fresh messages**, so that a channel at the age limit ({age_ms:g} ms
  latency: fresh only at the instant of arrival) does not toggle the law.

## Settings

{parameters}

## Fault runs

Smallest bumper gap over every follower (the paper's braking 200 s, stop-and-go and wet
patch 120 s, seed 0), or the first collision; the largest command while the car ahead
stands and the gap is below 10 m; whether every command was finite and within the
config's limits. "latency 500 ms" is a fixed latency of 0.5 s on every message.

{results}

Deterministic fault windows (`cacc_mpc.faults`), smallest gap over every follower:

{windows}

## Findings

- Collisions in the fault table: {collided}. In the fault windows: {window_collided}.
- A radar-only law (ACC, CTG) whose radar is blind for longer than the hold while it brakes
  behind a braking car (car 1 blind from 25 s, the leader braking to a stop until 26.9 s)
  has no measurement of the car ahead; coasting (no acceleration, no braking) is what it
  can do without one, and it collides. Holding the last deceleration would save this run
  but brake for nothing after every lane change of a braking target; an ACC is a driver
  assistance (ISO 15622): here the driver has to brake. With V2V, the CACC and Ploeg keep
  braking for the predecessor and stop behind it.
- The CACC's followers come to {cacc_sg_off:.2f} m in the stop-and-go without V2V (no
  collision): the run starts at the CACC's {cacc_h:g} s gap, the gap reaches {cacc_degraded_h:g} s {ramp_s:g} s after
  the loss, but the Winner law's position gain 1/γ = 0.05 s⁻² closes the 7 m to the ACC's desired distance
  only slowly: when the leader starts braking at 20 s car 1 is still {cacc_deficit:.1f} m
  inside it.
- Commands above 0.1 m/s² while the car ahead stands and the gap is below 10 m
  (stop-and-go): {pushy}.
- With a 500 ms latency an MPC whose 10 Hz samples fall on the arrivals of its
  predecessor's broadcasts sees every message at exactly its age limit and counts it as
  fresh (`Mode.MPC`); the 100 Hz laws see a message fresh for one sample per broadcast and
  stay degraded.
"""
