"""``docs/maneuvers.md``: every registered law through the regression manoeuvres of
:mod:`cacc_mpc.maneuvers`, its measures and the verdict of each pass criterion.

The runs are :func:`cacc_mpc.maneuvers.run_suite` (serial: about 20 s on one core for the
eight registered laws); :func:`document` turns the records into the page, filling the
template ``templates/maneuvers.md`` after the claims of its prose have been checked
(:class:`~cacc_mpc.reports.markdown.Claims`). ``cacc-mpc docs maneuvers --out docs``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from .. import maneuvers as mv
from ..controllers import controller_config
from ..controllers.base import spacing_policy
from ..controllers.ctg import ctg_accel_mps2
from ..controllers.idm import IDMConfig
from ..plants import LagPlantConfig
from ..road import MU_DRY
from ..scenarios import equilibrium_gap_m
from .markdown import Claims, fill, markdown_rows, read_template, write_text

NAME = "maneuvers.md"


def _f(value: float, digits: int = 2) -> str:
    return f"{value:.{digits}f}" if math.isfinite(value) else "–"


def _listing(names: Sequence[str]) -> str:
    return ", ".join(f"`{n}`" for n in names) if names else "none"


def maneuver_table(maneuvers: Sequence[mv.Maneuver] = mv.MANEUVERS) -> str:
    """One row per manoeuvre: name, what happens, its criteria, run length, final state."""
    rows = []
    for m in maneuvers:
        config = controller_config("ctg")
        if "rejected_before_run" in m.criteria:
            length, final = "not run", "–"
        else:
            length = f"{m.build(config).duration_s:.1f}"
            final = "stopped" if m.final_lead_speed_mps == 0.0 else f"{m.final_lead_speed_mps:g} m/s"
        rows.append([f"`{m.name}`", m.title, ", ".join(m.criteria), length, final])
    return markdown_rows(["manoeuvre", "what happens", "criteria", "run [s]", "lead at the end"], rows)


def verdict(record: mv.ManeuverRecord) -> str:
    """ "pass", or "**FAIL**" with the criteria that failed."""
    return "pass" if record.passed else "**FAIL** " + ", ".join(record.failed_criteria)


def summary_table(records: Sequence[mv.ManeuverRecord]) -> str:
    """Manoeuvre × law, each cell the verdict."""
    laws = list(dict.fromkeys(r.controller for r in records))
    by = {(r.maneuver, r.controller): r for r in records}
    names = list(dict.fromkeys(r.maneuver for r in records))
    rows = [[f"`{n}`", *(verdict(by[(n, c)]) for c in laws)] for n in names]
    return markdown_rows(["manoeuvre", *laws], rows)


def numbers_table(records: Sequence[mv.ManeuverRecord]) -> str:
    """One row per run (law, manoeuvre) with the measures."""
    rows = [
        [
            f"`{r.maneuver}`",
            r.controller,
            _f(r.min_gap_m),
            _f(r.steady_gap_m),
            _f(r.policy_gap_m),
            _f(r.steady_gap_error_pct, 1),
            _f(r.jerk_p95_mps3),
            _f(r.peak_decel_mps2),
            _f(r.collision_time_s),
            _f(r.drive_off_delay_s),
            verdict(r),
        ]
        for r in records
        if "rejected_before_run" not in r.criteria
    ]
    header = [
        "manoeuvre",
        "law",
        "min gap [m]",
        "steady gap [m]",
        "policy gap [m]",
        "steady gap error [%]",
        "jerk p95 [m/s³]",
        "peak decel [m/s²]",
        "collision at [s]",
        "drive-off after [s]",
        "verdict",
    ]
    return markdown_rows(header, rows)


def _lowest_command_mps2(name: str) -> float:
    """The deepest deceleration a law's config reaches on a dry road [m/s²]: its emergency
    authority where it has one, within what the tyres give (the MPC commands
    emergency_accel_min_mps2 and gets max(that, −μg)), else accel_min_mps2."""
    config: Any = controller_config(name)
    floor = float(config.accel_min_mps2)
    emergency = getattr(config, "emergency_accel_min_mps2", None)
    if emergency is not None:
        floor = min(floor, max(float(emergency), -mv.ROAD_LIMIT_DECEL_MPS2))
    return floor


def document(records: Sequence[mv.ManeuverRecord], skipped: Sequence[str] = ()) -> str:
    """The page, from the suite's records (the claims of the prose checked first)."""
    by = {(r.maneuver, r.controller): r for r in records}
    laws = list(dict.fromkeys(r.controller for r in records))
    run_records = [r for r in records if "rejected_before_run" not in r.criteria]
    claims = Claims()

    all_pass = [c for c in laws if all(by[(m.name, c)].passed for m in mv.MANEUVERS if (m.name, c) in by)]
    road = "lead_brakes_road_limit"
    collided = [c for c in laws if not by[(road, c)].criteria["no_collision"]]
    floor_above_road = [c for c in laws if _lowest_command_mps2(c) > -mv.ROAD_LIMIT_DECEL_MPS2 + 1e-9]
    claims.claim(
        collided == floor_above_road,
        "exactly the laws whose command floor lies above −μg collide behind the road-limit braking",
    )
    floors = {_lowest_command_mps2(c) for c in collided}
    claims.claim(len(floors) == 1, "the laws that collide behind the road-limit braking share one command floor")
    floor_mps2 = -min(floors) if floors else math.nan
    lead_stop_m = mv.stopping_distance_m(20.0, mv.ROAD_LIMIT_DECEL_MPS2)
    ego_stop_m = mv.stopping_distance_m(20.0, floor_mps2)
    lag_s = LagPlantConfig().lag_s
    lag_stop_m = mv.lag_stopping_distance_m(20.0, floor_mps2, lag_s)
    approach = [m.name for m in mv.MANEUVERS if m.name.startswith("approach_stopped")]

    far = sorted({c for c in laws for n in approach if by[(n, c)].steady_gap_error_pct > 100 * mv.STEADY_GAP_TOLERANCE})
    near = sorted(
        {c for c in laws for n in approach if by[(n, c)].steady_gap_error_pct < -100 * mv.STEADY_GAP_TOLERANCE}
    )
    claims.claim(
        all(by[(n, c)].peak_decel_mps2 > -0.98 * _lowest_command_mps2(c) for c in far for n in approach),
        "the laws that end an approach too far back all brake at 98 % of their floor or more on the way",
    )
    claims.claim(
        all("PARABOLIC" in by[(n, c)].modes for c in laws if c.startswith("acc") for n in (*approach, "cut_in_50m")),
        "the ACC enters its parabolic manoeuvre in the approaches and the 50 m cut-in",
    )
    lag_gap_m = lag_stop_m - lead_stop_m
    # a human driver's model brakes after its reaction time and only as its interaction term
    # grows: not a law that commands its floor at once, so the gap arithmetic is not its reason
    delayed = [c for c in collided if isinstance(controller_config(c), IDMConfig)]
    short = [c for c in collided if c not in delayed and controller_config(c).time_gap_s < 1.0]
    long = [c for c in collided if c not in short and c not in delayed]
    delayed_gap = {c: equilibrium_gap_m(controller_config(c), 20.0, 25.0) for c in delayed}
    claims.claim(
        all(gap > lag_gap_m for gap in delayed_gap.values()),
        "the human-driver models that collide follow farther back than an instant floor command needs",
    )
    claims.claim(
        all(equilibrium_gap_m(controller_config(c), 20.0) < 0.75 * lag_gap_m for c in short),
        "the colliding laws at h < 1 s follow at less than 3/4 of the gap an instant floor command needs",
    )
    claims.claim(
        all(0.0 < equilibrium_gap_m(controller_config(c), 20.0) - lag_gap_m < 1.0 for c in long),
        "the colliding laws at h ≥ 1 s follow less than 1 m beyond the gap an instant floor command needs",
    )
    uniform_25 = mv.matching_decel_mps2(25.0, 120.0, 2.0)
    uniform_20 = mv.matching_decel_mps2(20.0, 90.0, 2.0)
    ctg: Any = controller_config("ctg")
    ctg_first = ctg_accel_mps2(120.0, -25.0, 25.0, ctg.time_gap_s, ctg.gain_lambda_1ps, ctg.standstill_gap_m)
    claims.claim(ctg_first < ctg.accel_min_mps2, "the CTG law's first command at 120 m lies below its floor")
    ploeg: Any = controller_config("ploeg")
    ploeg_error_m = 120.0 - (ploeg.standstill_gap_m + ploeg.time_gap_s * 25.0)
    ploeg_first = ploeg.gain_kp_1ps2 * ploeg_error_m + ploeg.gain_kd_1ps * -25.0
    claims.claim(
        "ploeg" not in laws or (ploeg_first > 0.0 and "ploeg" in near),
        "Ploeg's PD term is positive at 120 m and the law stops closer than the policy gap",
    )

    cut = "cut_in_50m"
    acc_cut = by[(cut, "acc")] if (cut, "acc") in by else None
    cut_need = mv.matching_decel_mps2(5.0, 50.0, acc_cut.policy_gap_m) if acc_cut else math.nan
    claims.claim(
        acc_cut is None or acc_cut.peak_decel_mps2 > 4.0 * cut_need,
        "the ACC brakes at more than four times the matching deceleration after the 50 m cut-in",
    )

    standstill = {c: spacing_policy(controller_config(c))[1] for c in laws}
    below_d0 = sorted(
        f"{r.controller} in `{r.maneuver}` ({r.steady_gap_m:.2f} m)"
        for r in run_records
        if r.steady_gap_m < standstill[r.controller] - 0.05 and math.isfinite(r.steady_gap_m)
    )
    mpc_road = by.get((road, "mpc"))
    if mpc_road is not None:
        claims.claim(
            standstill["mpc"] < mpc_road.steady_gap_m < mpc_road.policy_gap_m,
            "after the road-limit stop the MPC stands between d_min and its planning standstill gap",
        )
    rejected = [r for r in records if "rejected_before_run" in r.criteria]
    claims.claim(all(r.passed for r in rejected), "every law's invalid set speed is rejected before the run")
    messages = sorted({r.error for r in rejected})

    values = {
        "controllers": _listing(laws),
        "skipped": _listing(skipped),
        "maneuver_table": maneuver_table(),
        "criteria": "\n".join(f"- `{k}`: {v}." for k, v in mv.CRITERIA.items()),
        "tolerance_pct": f"{100 * mv.STEADY_GAP_TOLERANCE:g}",
        "settle_s": f"{mv.SETTLE_S:g}",
        "settle_window_s": f"{mv.SETTLE_WINDOW_S:g}",
        "summary": summary_table(records),
        "numbers": numbers_table(records),
        "all_pass": _listing(all_pass),
        "collided": _listing(collided),
        "mu": f"{MU_DRY:g}",
        "road_decel": f"{mv.ROAD_LIMIT_DECEL_MPS2:.3f}",
        "floor": f"{floor_mps2:g}",
        "lead_stop_m": f"{lead_stop_m:.1f}",
        "ego_stop_m": f"{ego_stop_m:.1f}",
        "stop_difference_m": f"{ego_stop_m - lead_stop_m:.1f}",
        "short": _listing(short),
        "long": _listing(long),
        "long_gaps": ", ".join(
            sorted(
                {
                    f"{equilibrium_gap_m(controller_config(c), 20.0):.1f} m (h = {controller_config(c).time_gap_s:g} s)"
                    for c in long
                }
            )
        ),
        "delayed": _listing(delayed) if delayed else "no human-driver model",
        "delayed_gaps": ", ".join(f"{gap:.1f} m" for gap in delayed_gap.values()) or "–",
        "delayed_reaction": ", ".join(f"{_reaction_s(c):g} s" for c in delayed) or "–",
        "lag_s": f"{lag_s:g}",
        "lag_stop_m": f"{lag_stop_m:.1f}",
        "lag_gap_m": f"{lag_gap_m:.1f}",
        "ctg_first": f"{ctg_first:.1f}",
        "ploeg_error": f"{ploeg_error_m:.1f}",
        "ploeg_first": f"{ploeg_first:.1f}",
        "far": _listing(far),
        "near": _listing(near),
        "uniform_25": f"{uniform_25:.2f}",
        "uniform_20": f"{uniform_20:.2f}",
        "cut_need": _f(cut_need),
        "acc_cut_decel": _f(acc_cut.peak_decel_mps2) if acc_cut else "–",
        "below_d0": "; ".join(below_d0) if below_d0 else "none",
        "mpc_road_gap": _f(mpc_road.steady_gap_m) if mpc_road else "–",
        "mpc_policy_gap": _f(mpc_road.policy_gap_m) if mpc_road else "–",
        "messages": "; ".join(f"“{m}”" for m in messages) or "none",
    }
    return fill(read_template(NAME), values, NAME, claims=claims)


def _reaction_s(controller: str) -> float:
    """The reaction time [s] of a human-driver model."""
    config = controller_config(controller)
    return config.reaction_time_s if isinstance(config, IDMConfig) else 0.0


def write(out_dir: Path, progress: Callable[[str], None] | None = None) -> Path:
    """Run the suite and write ``out_dir/maneuvers.md``."""
    controllers = mv.suite_controllers()
    if progress is not None:
        progress(f"{len(controllers)} laws × {len(mv.MANEUVERS)} manoeuvres")
    records = mv.run_suite(controllers)
    return write_text(Path(out_dir) / NAME, document(records, mv.skipped_controllers()))
