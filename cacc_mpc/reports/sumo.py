"""``docs/sumo.md``: the SUMO co-simulation measured: exactness against our harness, the
cross-checks against Plexe's and SUMO's own models on Plexe's scenarios, and the cost.

    cacc-mpc docs sumo --out docs

About two minutes on two cores (needs the ``sumo`` extra): 9 exactness runs, 12 reference
runs in SUMO and 6 of our harness, and 3 timed runs of the 8-car paper oscillation (300 s);
then the mixed-traffic study (:mod:`cacc_mpc.reports.sumo_study`), 6 to 11 minutes more.
"""

from __future__ import annotations

import math
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..controllers import available_controllers
from ..cosim import HumanTraffic, StraightRoad, cosimulate
from ..cosim.backend import SUMO_VERSION
from ..cosim.crosscheck import PLEXE_KINDS, Comparison, compare, exactness
from ..cosim.reference import REFERENCE_MODELS
from ..scenarios import paper_oscillation
from ..simulation import simulate
from . import sumo_study
from .markdown import markdown_rows, write_text

NAME = "sumo.md"
SPEED_FLOW_VEH_H = 1500.0
"""SUMO traffic of the timed run with traffic: 1500 veh/h into a three-lane road."""


def speed() -> dict[str, float]:
    """CPU seconds of the 8-car CACC paper oscillation (300 s): our harness, the co-simulation
    alone on a one-lane road, and with SUMO traffic (:data:`SPEED_FLOW_VEH_H`, three lanes)."""
    scenario = paper_oscillation(controller="cacc", n_vehicles=8)
    out: dict[str, float] = {}
    start = time.process_time()
    simulate(scenario)
    out["harness_s"] = time.process_time() - start
    start = time.process_time()
    alone = cosimulate(scenario, fcd=False)
    out["cosim_s"] = time.process_time() - start
    out["cosim_sumo_s"] = alone.sumo_cpu_s
    start = time.process_time()
    busy = cosimulate(scenario, StraightRoad(n_lanes=3), traffic=HumanTraffic({"main": SPEED_FLOW_VEH_H}), fcd=False)
    out["traffic_s"] = time.process_time() - start
    out["traffic_sumo_s"] = busy.sumo_cpu_s
    out["traffic_targets"] = float(len(busy.foreign_targets))
    return out


def _number(value: float) -> str:
    return f"{value:.4f}" if math.isfinite(value) else "–"


REPORTED_TOUCH = (6, 7)
"""Cars 7 and 8 (0-based followers 6, 7): the touch at standstill reported for Plexe's Ploeg
in a −6 m/s² stop from 100 km/h with ideal 10 Hz beacons."""
SPEED_TARGET = 1.5
"""The co-simulation's cost with SUMO traffic around, over our own harness's, that we aim for."""


def _gaps(values: tuple[float, ...]) -> str:
    return " ".join(f"{v:.2f}" for v in values) if values else "–"


def _hits(hits: tuple[tuple[int, int], ...]) -> str:
    return ", ".join(f"{a + 1}–{b + 1}" for a, b in hits) if hits else "none"


def crosscheck_rows(rows: list[Comparison]) -> str:
    body = []
    for c in rows:
        diff = "–" if math.isnan(c.ours_peak_gain) else f"{100 * c.gain_difference:+.2f} %"
        body.append([
            c.kind, c.model, _number(c.reference_peak_gain), _number(c.ours_peak_gain), diff,
            _gaps(c.reference_min_gap_m), _gaps(c.ours_min_gap_m),
            "–" if math.isnan(c.max_min_gap_difference_m) else f"{c.max_min_gap_difference_m:.2f}",
            _hits(c.reference_collisions), _hits(c.ours_collisions) if c.ours_min_gap_m else "–",
        ])  # fmt: skip
    header = [
        "scenario", "reference", "peak gain (ref)", "peak gain (ours)", "gain diff", "min gap per car, ref [m]",
        "min gap per car, ours [m]", "max min-gap diff [m]", "touching cars (ref)", "touching cars (ours)",
    ]  # fmt: skip
    return markdown_rows(header, body)


def write(out_dir: Path, progress: Callable[[str], None] | None = None) -> Path:
    """Measure everything and write ``out_dir/sumo.md``."""
    say = progress or (lambda line: None)
    exact = []
    for name in available_controllers():
        say(f"exactness {name}")
        exact.append((name, exactness(name)))
    rows = []
    for kind in PLEXE_KINDS:
        for model in REFERENCE_MODELS:
            say(f"cross-check {kind} {model}")
            rows.append(compare(kind, model))
    say("cross-check braking6 plexe_ploeg, the leader through Plexe's engine")
    engine = compare("braking6", "plexe_ploeg", leader_through_engine=True)
    say("timing the 8-car paper oscillation")
    t = speed()
    mixed = sumo_study.section(Path(out_dir), say)
    by = {(c.kind, c.model): c for c in rows}
    touch = by[("braking6", "plexe_ploeg")]
    sine = by[("sinusoidal", "plexe_ploeg")]
    hard = by[("braking", "plexe_ploeg")]
    cacc_stop = by[("braking6", "sumo_cacc")]
    reproduced = REPORTED_TOUCH in touch.reference_collisions or REPORTED_TOUCH in engine.reference_collisions
    ratio = t["traffic_s"] / t["harness_s"]
    text = DOC.format(
        touch_verdict="reproduced" if reproduced else "not reproduced",
        ours_touch="ours stops without a touch"
        if not touch.ours_collisions
        else f"ours touches ({_hits(touch.ours_collisions)})",
        hard_ref=_hits(hard.reference_collisions),
        hard_ours=_hits(hard.ours_collisions),
        cacc_hits=_hits(cacc_stop.reference_collisions),
        cacc_gap=min(cacc_stop.reference_min_gap_m, default=math.nan),
        target_verdict=(
            "met"
            if ratio <= SPEED_TARGET
            else "not met: SUMO's share grows with the number of its own vehicles (the road is as long as "
            "the platoon's 300 s at 80 km/h, and SUMO moves every car on it), and each of our cars costs three "
            "libsumo calls a step (place, speed, leader) besides SUMO's own step"
        ),
        target=SPEED_TARGET,
        version=SUMO_VERSION,
        exact=markdown_rows(["controller", "max |gap SUMO − gap harness| [m]"], [[n, f"{d:.1e}"] for n, d in exact]),
        worst=max(d for _, d in exact),
        crosscheck=crosscheck_rows(rows),
        touch_ref=_hits(touch.reference_collisions),
        touch_ref_gaps=_gaps(touch.reference_min_gap_m),
        touch_ours=_hits(touch.ours_collisions),
        engine_hits=_hits(engine.reference_collisions),
        engine_gaps=_gaps(engine.reference_min_gap_m),
        touch_ours_gap=touch.ours_min_gap_m[0],
        sine_gain=f"{100 * sine.gain_difference:+.2f} %",
        sine_gap=sine.max_min_gap_difference_m,
        sine_car=int(np.argmax(np.abs(np.subtract(sine.ours_min_gap_m, sine.reference_min_gap_m)))) + 2,
        harness=t["harness_s"],
        cosim=t["cosim_s"],
        cosim_sumo=t["cosim_sumo_s"],
        cosim_ratio=t["cosim_s"] / t["harness_s"],
        traffic=t["traffic_s"],
        traffic_sumo=t["traffic_sumo_s"],
        traffic_ratio=t["traffic_s"] / t["harness_s"],
        flow=SPEED_FLOW_VEH_H,
        machine=f"{platform.processor() or platform.machine()}, Python {platform.python_version()}",
        load=os.getloadavg()[0] if hasattr(os, "getloadavg") else math.nan,
        study=mixed,
    )
    return write_text(Path(out_dir) / NAME, text)


DOC = """# SUMO co-simulation

Written by `cacc-mpc docs sumo --out docs` (module `cacc_mpc.reports.sumo`), SUMO {version}.
The platoon's vehicles are driven by our controllers, plants, sensors and V2V channel inside
a SUMO network (`cacc_mpc.cosim.cosimulate`); SUMO drives everyone else and answers, every
10 ms step, who is ahead of each of our cars and at what gap. Install with
`pip install "cacc-mpc[sumo]"`; run with `cacc-mpc cosim SCENARIO --out DIR`.

## Exactness on our own ground

A one-lane SUMO road holding only our vehicles, the leader braking at 3 m/s² from 50 km/h
to 5 m/s (`cosim.crosscheck.exactness_scenario`, 4 cars, 6 s): the gap SUMO reports
(`vehicle.getLeader` plus the follower's minGap, which getLeader subtracts) against the gap
of `simulate` on the same scenario, every follower and step. Largest: {worst:.1e} m (target
1e-6 m): our positions reach SUMO exactly (`moveToXY`), and the rest is SUMO's lane
position arithmetic.

{exact}

## Cross-checks against Plexe's and SUMO's models

Plexe's standard scenarios (`cosim.crosscheck`): 8 cars of 4 m at 100 km/h, engine lag
0.5 s, ideal 10 Hz beacons; `sinusoidal` (the leader at 100 ± 10 km/h, 0.2 Hz),
`braking` (−8 m/s² to a stop) and `braking6` (−6 m/s² to a stop). The references run inside
SUMO (`cosim.reference`): Plexe's Ploeg (h 0.5 s, kp 0.2, kd 0.7), Plexe's PATH CACC
(C1 0.5, ξ 1, ωn 0.2 rad/s, 5 m spacing: Plexe's example settings), SUMO's CACC and ACC at
their defaults (τ 1 s). "Ours" is our Ploeg with Plexe's settings on our lag plant; our
other laws have no counterpart of those models' settings, so those rows show the
reference alone. Peak gain: the largest L2 string gain of the acceleration over the run.

{crosscheck}

What agrees and what does not:

- `sinusoidal`, Ploeg: the peak string gain differs by {sine_gain} (target 2 %), the
  per-car minimum gaps by up to {sine_gap:.2f} m (target 0.1 m; the largest at car
  {sine_car}). That difference is not explained here. The two differ in how they integrate
  (Plexe: Ploeg's u̇ and its engine lag by forward Euler, a_{{k+1}} = a_k + Δt/(τ + Δt)(u − a_k);
  ours exactly) and in when the leader's beacon is stamped; neither has been isolated.
- `braking6`, Ploeg (the touch at standstill reported for cars 7 and 8): {touch_verdict}.
  With the leader's −6 m/s² imposed as a step on its motion, Plexe's Ploeg in SUMO stops
  with touching cars {touch_ref} (min gaps {touch_ref_gaps} m); {ours_touch} (first follower
  {touch_ours_gap:.2f} m). With the leader braking through Plexe's engine lag as in
  Plexe's examples (`leader_through_engine`), touching cars: {engine_hits} (min gaps
  {engine_gaps} m).
- `braking`: at −8 m/s², touching cars with Plexe's Ploeg: {hard_ref}; with ours: {hard_ours}
  (a run of ours stops at its first collision, so its string gain over the whole run is
  undefined, –).
- SUMO's CACC and ACC apply their acceleration with no lag at a 1 s time gap: their gains
  show what SUMO's default models do on the same leader, not a law of ours. In `braking6`
  SUMO's CACC has touching cars: {cacc_hits} (smallest gap {cacc_gap:.2f} m); SUMO's ACC at
  its default gains stops with the touching cars of the table (the reference run lets SUMO keep overlaps,
  `--collision.action none`), the kind of ACC/CACC collision SUMO's users report
  (eclipse-sumo/sumo issues #4839, #11653).
- A "–" for ours: no law of ours with that model's settings, or (a gain) a run of ours
  that stopped at a collision.

## Cost

8-car paper oscillation with the paper's CACC, 300 s at 10 ms, CPU time on {machine}
(one measurement each, load average {load:.1f} when written: a shared machine slows both sides):
our harness {harness:.2f} s; co-simulated on a one-lane road {cosim:.2f} s ({cosim_ratio:.2f}×,
of which {cosim_sumo:.2f} s in SUMO calls); with SUMO traffic of {flow:.0f} veh/h on a
three-lane road {traffic:.2f} s ({traffic_ratio:.2f}×, {traffic_sumo:.2f} s in SUMO). The
target of {target:g}× with traffic is {target_verdict}.

{study}"""
