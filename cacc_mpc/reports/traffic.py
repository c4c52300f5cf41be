"""``docs/traffic.md``: the traffic scenarios of the lane model (:mod:`cacc_mpc.lane`) for
every compared law: a cut-out revealing a stopped car, a merge into the platoon, a car
joining at the tail, a member leaving from the middle, and a platoon with a human driver
(no V2V) in it.

Each law runs at its registered default (its own nominal time gap and braking floor, both
in the table, with the time gap each measured before the event): the table compares laws
as they are shipped, not at an equal gap or an equal braking authority, and says which is
which. 30 runs of 40–80 s, serial, about a minute: ``cacc-mpc docs traffic --out docs``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .. import metrics, scenarios
from ..controllers import controller_config
from ..result import Result
from ..scenario import Scenario
from ..simulation import simulate
from .markdown import markdown_rows, write_text

NAME = "traffic.md"
CONTROLLERS = ("acc", "cacc", "ploeg", "ctg", "mpc", "idm")
"""The laws, each at its registered default."""


@dataclass(frozen=True)
class Case:
    """A traffic scenario, its event and the vehicle the event is about."""

    name: str
    title: str
    build: Callable[[str], Scenario]
    event_s: float
    vehicle: int
    """The row whose target changes at the event (or, for the human driver, the car behind it)."""


CASES = (
    Case(
        "cut_out",
        "the car ahead (cruise control, no V2V) leaves the lane at 10 s and reveals a stopped car without V2V "
        "80 m ahead of the first follower, at 90 km/h",
        lambda c: scenarios.cut_out(c, revealed_gap_m=80.0, cut_out_time_s=10.0, n_vehicles=4),
        10.0,
        2,
    ),
    Case(
        "merge",
        "a car on cruise control, no V2V (vehicle 4), enters in the middle of the gap ahead of vehicle 2 at "
        "10 s, at the platoon's 90 km/h",
        lambda c: scenarios.merge(c, n_vehicles=5, merge_ahead_of=2, merge_time_s=10.0),
        10.0,
        2,
    ),
    Case(
        "join_tail",
        "a connected car of the same law at 100 km/h enters the lane 60 m behind the last car at 10 s",
        lambda c: scenarios.join_tail(c, n_vehicles=4, join_time_s=10.0, join_gap_m=60.0),
        10.0,
        3,
    ),
    Case(
        "leave_middle",
        "vehicle 2 leaves the lane at 10 s; vehicle 3's target becomes vehicle 1",
        lambda c: scenarios.leave_middle(c, n_vehicles=5, leaving_vehicle=2, leave_time_s=10.0),
        10.0,
        3,
    ),
    Case(
        "mixed_platoon",
        "law, human driver (IDM, no V2V), law, law; the leader brakes at 3 m/s² from 90 to 50 km/h at 20 s",
        lambda c: scenarios.mixed_platoon(c),
        20.0,
        3,
    ),
)


def braking_floor_mps2(controller: str) -> float:
    """The lowest command the law may give [m/s²]: its emergency limit where it has one (the
    MPC's, before the tyres limit it; a reference law's emergency brake when it is on), else
    ``accel_min_mps2``."""
    config: Any = controller_config(controller)
    emergency = getattr(config, "emergency_accel_min_mps2", None)
    return float(config.accel_min_mps2 if emergency is None else emergency)


def measure(case: Case, result: Result) -> dict[str, Any]:
    """The event vehicle's gap and time gap just before the event and its gap at it, its peak
    deceleration after it; every follower's worst gap, RSS margin and DRAC, named."""
    k = round(case.event_s / result.step_s)
    i = case.vehicle
    before_gap, speed = float(result.gap_m[i, k - 1]), float(result.speed_mps[i, k - 1])
    table = metrics.summarize(result)
    safety = metrics.worst_safety(metrics.safety_summary(result))
    accel = result.accel_mps2[i, k:]
    return {
        "collided": result.collided,
        "collisions": ", ".join(f"car {c.follower} into car {c.leader_index}" for c in result.collisions),
        "gap_before_m": before_gap,
        "time_gap_before_s": before_gap / speed if speed > 0 else math.nan,
        "gap_at_event_m": float(result.gap_m[i, k]),
        "peak_decel_mps2": float(-np.nanmin(accel)) if np.isfinite(accel).any() else math.nan,
        "min_gap": metrics.worst_follower(table, "min_gap_m"),
        "min_rss": safety["min_rss_margin_m"],
        "max_drac": safety["max_drac_mps2"],
    }


def _num(value: float, fmt: str) -> str:
    return "–" if math.isnan(value) else f"{value:{fmt}}"


def _named(pair: tuple[int, float], fmt: str) -> str:
    vehicle, value = pair
    return "–" if vehicle < 0 else f"{value:{fmt}} (car {vehicle})"


def results_table(measured: dict[tuple[str, str], dict[str, Any]]) -> str:
    """One row per (scenario, law)."""
    rows = []
    for (case, controller), m in measured.items():
        config: Any = controller_config(controller)
        rows.append(
            [
                f"`{case}`",
                controller,
                f"{config.time_gap_s:g}",
                _num(m["time_gap_before_s"], ".2f"),
                f"{braking_floor_mps2(controller):g}",
                f"{_num(m['gap_before_m'], '.1f')} → {_num(m['gap_at_event_m'], '.1f')}",
                _num(m["peak_decel_mps2"], ".2f"),
                _named(m["min_gap"], ".2f"),
                _named(m["min_rss"], ".1f"),
                _named(m["max_drac"], ".2f"),
                f"**yes**: {m['collisions']}" if m["collided"] else "no",
            ]
        )
    return markdown_rows(
        [
            "scenario",
            "law",
            "nominal h [s]",
            "measured gap/v before [s]",
            "braking floor [m/s²]",
            "event car's gap before → at the event [m] (– : not in the lane)",
            "its peak decel after [m/s²]",
            "min gap, worst car [m]",
            "min RSS margin [m]",
            "max DRAC [m/s²]",
            "collision",
        ],
        rows,
    )


def write(out_dir: Path, progress: Callable[[str], None] | None = None) -> Path:
    """Run every case for every law and write ``out_dir/traffic.md``."""
    measured: dict[tuple[str, str], dict[str, Any]] = {}
    for case in CASES:
        for controller in CONTROLLERS:
            if progress is not None:
                progress(f"{case.name} {controller}")
            measured[(case.name, controller)] = measure(case, simulate(case.build(controller)))
    collided = sorted({f"{c} ({law})" for (c, law), m in measured.items() if m["collided"]})
    safe = [law for law in CONTROLLERS if not any(m["collided"] for (_, l2), m in measured.items() if l2 == law)]
    cut = {law: m for (c, law), m in measured.items() if c == "cut_out"}
    text = DOC.format(
        cases="\n".join(f"- `{c.name}`: {c.title} (the event's car: vehicle {c.vehicle})." for c in CASES),
        controllers=", ".join(CONTROLLERS),
        results=results_table(measured),
        collided=", ".join(collided) if collided else "none",
        safe=", ".join(safe) if safe else "none",
        cut_decel=", ".join(f"{law} {m['peak_decel_mps2']:.2f}" for law, m in cut.items()),
        cut_need=25.0**2 / (2.0 * (80.0 - 2.0)),
        mpc_gap=f"{cut['mpc']['time_gap_before_s']:.2f}" if "mpc" in cut else "–",
        mpc_h=f"{controller_config('mpc').time_gap_s:g}",
    )
    return write_text(Path(out_dir) / NAME, text)


DOC = """# Traffic: cars that come and go

The lane model (`cacc_mpc.lane`) answers who is ahead of whom at each step: the radar's
target, the loop's gaps and collisions, `Observation.target_id`, the recorded `gap_m` and
which V2V message counts as the car ahead's all come from it. A vehicle enters or leaves
the lane at `VehicleSpec.in_lane_from_s` / `in_lane_until_s` (the leader's entry is
`LeaderSpec.visible_from_s`); `VehicleSpec.connected=False` is a car without V2V (a human
driver, an unequipped car), whose follower then hears nothing from the car it follows; the
topology (`ChannelConfig.topology`: `two_predecessors`, `predecessor`,
`predecessor_leader`) says who listens to whom. Written by `cacc-mpc docs traffic --out
docs` (`cacc_mpc/reports/traffic.py`).

```python
import cacc_mpc
from cacc_mpc import scenarios
r = cacc_mpc.simulate(scenarios.cut_out("mpc", revealed_gap_m=80.0))
r.gap_m[2], r.metadata["lane_segments"]   # vehicle 2's gap to its target; who was ahead of whom, when
```

## The scenarios

{cases}

The laws ({controllers}) run at their registered defaults: each its own nominal time gap
and its own braking floor (its `accel_min_mps2`, the MPC its emergency limit, which the
tyres then bound). So the rows compare the laws as shipped, **not at an equal gap nor at an
equal braking authority**: the measured gap/v before the event and the floor are in the
table for that reason (before the cut-out the MPC keeps {mpc_gap} s at a nominal
{mpc_h} s: it plans on the gap a stop needs, `docs/mpc.md`). Lag plant, the default 5G
channel, seed 0.

## Results

{results}

Min gap, RSS margin (Shalev-Shwartz et al. 2017, `docs/safety_oracles.md`) and DRAC are the
worst over every follower, the car named; the cars that are no law's (cruise control, the
human driver) are followers too.

- Collisions: {collided}. No collision in any scenario: {safe}.
- The cut-out reveals a stopped car 80 m ahead at 25 m/s: braking uniformly from that
  instant to stop 2 m behind it takes {cut_need:.2f} m/s². Peak deceleration of the first
  follower after the cut-out [m/s²]: {cut_decel}.
- String gains across a change of target are not computed: `metrics.string_gain` divides by
  the car ahead in the lane over the whole window and gives NaN where it changed
  (`Result.lane_predecessors`).
"""
