"""Plexe's and SUMO's own platooning models inside SUMO, as reference controllers.

The followers are SUMO vehicles driven by a car-following model of SUMO; the leader is ours,
imposed exactly (as in :mod:`cacc_mpc.cosim.loop`). Models (:data:`REFERENCE_MODELS`):

- ``plexe_ploeg`` — Plexe's Ploeg CACC (SUMO's ``carFollowModel="CC"``, active controller 4;
  Segata et al., "Plexe: a platooning extension for Veins", IEEE VNC 2014): in SUMO's code
  u̇ = (−u + k_p(d − (2 m + h v)) + k_d(v_{i−1} − v − h a) + u_{i−1})/h, integrated by Euler
  with the step, with d and v_{i−1} from SUMO's radar and u_{i−1} from the beacons; Plexe's
  defaults h = 0.5 s, k_p = 0.2 s⁻², k_d = 0.7 s⁻¹ (Ploeg et al., "Design and experimental
  evaluation of cooperative adaptive cruise control", ITSC 2011).
- ``plexe_path`` — Plexe's PATH CACC (active controller 2; Rajamani, "Vehicle Dynamics and
  Control", 2012, eq. 7.39): u = α₁u_{i−1} + α₂u₀ + α₃ė + α₄(v − v₀) + α₅ε with
  α₁ = 1 − C₁, α₂ = C₁, α₃ = −(2ξ − C₁(ξ + √(ξ² − 1)))ω_n, α₄ = −C₁(ξ + √(ξ² − 1))ω_n,
  α₅ = −ω_n², ε = d − 5 m (constant spacing); Plexe's example settings C₁ = 0.5, ξ = 1,
  ω_n = 0.2 rad/s.
- ``sumo_cacc`` — SUMO's CACC (``carFollowModel="CACC"``; Milanés & Shladover, "Modeling
  cooperative and autonomous adaptive cruise control dynamic responses using experimental
  data", Transp. Res. C 48, 2014; Xiao, Wang & van Arem, TRR 2623, 2017) with SUMO's default
  gains and time gap (vType τ = 1 s); it reads the leader's state from SUMO every step
  (ideal V2V, no beacons) and applies its acceleration with no engine lag.
- ``sumo_acc`` — SUMO's ACC (``carFollowModel="ACC"``, the same authors), defaults.

Plexe's vehicles carry the first-order engine lag of Plexe (``cctau``, a_{k+1} = a_k +
Δt/(τ + Δt)·(u − a_k): the Euler-forward discretisation of τȧ + a = u, which lags a little
less than the exact one) and receive 10 Hz beacons (``beacon_period_s``) of the vehicle ahead
and the leader (``carFollowModel.ccpsa`` / ``cclsa``), as Plexe's applications send them.
"""

from __future__ import annotations

import contextlib
import dataclasses
import math
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, SimulationError, check_nonnegative, check_positive
from ..leader import leader_trajectory
from ..result import Collision, Result
from ..scenario import Scenario, initial_positions_m
from ..simulation import simulate
from .backend import close, first_line, load_libsumo, start
from .network import StraightRoad, build_network

CRUISE_SPEED_MPS = 50.0
"""Plexe's cruise-control set speed ``ccds`` of the followers [m/s] (180 km/h: SUMO caps a CC
vehicle's speed at it, so it must lie above every speed of a run)."""


@dataclass(frozen=True)
class ReferenceModel:
    """A SUMO car-following model with its settings (module docstring)."""

    name: str
    car_following: str
    active_controller: int | None
    """Plexe's ``ccac`` (4 Ploeg, 2 PATH CACC); None for SUMO's own models."""
    parameters: tuple[tuple[str, str], ...] = ()
    """Plexe's ``carFollowModel.*`` parameters set on each follower."""
    min_gap_m: float = 0.0
    description: str = ""


REFERENCE_MODELS: dict[str, ReferenceModel] = {
    m.name: m
    for m in (
        ReferenceModel(
            "plexe_ploeg", "CC", 4, (("ccph", "0.5"), ("ccpkp", "0.2"), ("ccpkd", "0.7")),
            description="Plexe's Ploeg CACC, h 0.5 s, kp 0.2, kd 0.7, standstill 2 m",
        ),
        ReferenceModel(
            "plexe_path", "CC", 2, (("ccc1", "0.5"), ("ccxi", "1"), ("ccon", "0.2"), ("ccsp", "5")),
            description="Plexe's PATH CACC, C1 0.5, xi 1, omega_n 0.2 rad/s, spacing 5 m",
        ),
        ReferenceModel("sumo_cacc", "CACC", None, min_gap_m=2.0, description="SUMO's CACC, default gains, tau 1 s"),
        ReferenceModel("sumo_acc", "ACC", None, min_gap_m=2.0, description="SUMO's ACC, default gains, tau 1 s"),
    )
}  # fmt: skip
"""The reference models by name."""


def reference_model(name: str | ReferenceModel) -> ReferenceModel:
    if isinstance(name, ReferenceModel):
        return name
    if name not in REFERENCE_MODELS:
        raise ConfigError(f"reference model must be one of {sorted(REFERENCE_MODELS)}, got {name!r}")
    return REFERENCE_MODELS[name]


def _routes(scenario: Scenario, model: ReferenceModel, offset_m: float, engine_lag_s: float) -> str:
    x0 = initial_positions_m(scenario)
    lead = scenario.leader
    v_lead = float(leader_trajectory(lead.profile, lead.initial_position_m, np.zeros(1))[1][0])
    lines = ["<routes>"]
    cf = model.car_following
    extra = f' lanesCount="1" tauEngine="{engine_lag_s!r}"' if cf == "CC" else ""
    lines.append(
        f'  <vType id="leader" length="{lead.length_m!r}" minGap="{model.min_gap_m!r}" maxSpeed="100" accel="10" '
        f'decel="12" emergencyDecel="12" sigma="0" carFollowModel="{cf}"{extra} speedFactor="1"/>'
    )
    for i, f in enumerate(scenario.followers, start=1):
        lines.append(
            f'  <vType id="f{i}" length="{f.length_m!r}" minGap="{model.min_gap_m!r}" maxSpeed="100" accel="2.5" '
            f'decel="9" emergencyDecel="9" sigma="0" carFollowModel="{cf}"{extra} speedFactor="1"/>'
        )
    lines.append('  <route id="road" edges="main"/>')
    speeds = [v_lead] + [float(f.initial_speed_mps) for f in scenario.followers]
    for i, (x, v) in enumerate(zip(x0, speeds, strict=True)):
        vid, vtype = ("p0", "leader") if i == 0 else (f"p{i}", f"f{i}")
        lines.append(
            f'  <vehicle id="{vid}" type="{vtype}" route="road" depart="0" departLane="0" '
            f'departPos="{x + offset_m!r}" departSpeed="{v!r}" insertionChecks="none"/>'
        )
    lines.append("</routes>")
    return "\n".join(lines) + "\n"


def run_reference(
    scenario: Scenario,
    model: str | ReferenceModel,
    *,
    engine_lag_s: float = 0.5,
    beacon_period_s: float = 0.1,
    workdir: str | Path | None = None,
    leader_through_engine: bool = False,
) -> Result:
    """``scenario``'s platoon with SUMO model ``model`` as every follower's controller; a
    :class:`~cacc_mpc.result.Result` of the SUMO vehicles' states (gaps from SUMO, the
    commands NaN) with ``controller_names`` the model's name; a gap ≤ 0 is a collision
    (recorded, the run goes on: SUMO's models do not stop at a touch).

    ``leader_through_engine``: the leader is a Plexe vehicle too, commanded the scenario
    leader's acceleration as a fixed acceleration (``ccfa``) through Plexe's engine lag, as
    Plexe's examples drive their leader (its motion is then the lagged response, not the
    scenario's imposed one; only with the Plexe models)."""
    m = reference_model(model)
    check_positive("run_reference(engine_lag_s)", engine_lag_s)
    check_positive("run_reference(beacon_period_s)", beacon_period_s)
    dt = scenario.step_s
    beacon_every = round(beacon_period_s / dt)
    if beacon_every < 1 or abs(beacon_every * dt - beacon_period_s) > 1e-9:
        raise ConfigError(
            f"run_reference(beacon_period_s) must be a whole number of steps of {dt} s, got {beacon_period_s}"
        )
    template = simulate(dataclasses.replace(scenario, duration_s=scenario.step_s * 2))  # the shapes' template
    libsumo = load_libsumo()
    n = len(scenario.followers) + 1
    x0 = initial_positions_m(scenario)
    offset = float(math.ceil(200.0 - min(x0) + 10.0))
    times = np.arange(scenario.n_steps) * dt
    lead = scenario.leader
    lx, lv, la = leader_trajectory(lead.profile, lead.initial_position_m, times)
    check_nonnegative("leader speed", float(lv.min()))
    folder = Path(tempfile.mkdtemp(prefix="cacc_ref_")) if workdir is None else Path(workdir)
    folder.mkdir(parents=True, exist_ok=True)
    road = StraightRoad(length_m=float(math.ceil(lx.max() + offset + 300.0)))
    net = build_network(road, folder)
    routes = folder / "routes.rou.xml"
    if leader_through_engine and m.active_controller is None:
        raise ConfigError(f"run_reference(leader_through_engine=True) needs a Plexe model, got {m.name!r}")
    routes.write_text(_routes(scenario, m, offset, engine_lag_s))
    start(libsumo, [
        "--net-file", str(net), "--route-files", str(routes), "--step-length", repr(dt),
        "--step-method.ballistic", "true", "--no-step-log", "true", "--no-warnings", "true",
        "--collision.action", "none",
    ])  # fmt: skip
    ids = [f"p{i}" for i in range(n)]
    x = np.full((n, scenario.n_steps), math.nan)
    v, a, gap = x.copy(), x.copy(), x.copy()
    y_lane = road.platoon_path().start_xy_m[1]
    veh = libsumo.vehicle
    pending = False
    try:
        libsumo.simulationStep()
        missing = [i for i, vid in enumerate(ids) if vid not in set(veh.getIDList())]
        if missing:
            raise SimulationError(f"SUMO did not insert vehicle(s) {missing} of the reference platoon")
        if leader_through_engine:
            veh.setParameter("p0", "carFollowModel.cctau", repr(engine_lag_s))
            veh.setParameter("p0", "carFollowModel.ccds", repr(CRUISE_SPEED_MPS))
            veh.setParameter("p0", "carFollowModel.ccac", "1")
            veh.setParameter("p0", "carFollowModel.ccfa", f"1:{float(la[0])!r}")
        else:
            veh.setSpeedMode("p0", 0)
            veh.setPreviousSpeed("p0", float(lv[0]), float(la[0]))
        for vid in ids[1:]:
            if m.active_controller is not None:
                veh.setParameter(vid, "carFollowModel.cctau", repr(engine_lag_s))
                # the cruise speed caps SUMO's speed (speed factor ccds / limit): above any run's
                veh.setParameter(vid, "carFollowModel.ccds", repr(CRUISE_SPEED_MPS))
                for key, value in m.parameters:
                    veh.setParameter(vid, f"carFollowModel.{key}", value)
                veh.setParameter(vid, "carFollowModel.ccac", str(m.active_controller))
        for k in range(scenario.n_steps):
            if k > 0:
                if leader_through_engine:
                    veh.setParameter("p0", "carFollowModel.ccfa", f"1:{float(la[k - 1])!r}")
                else:
                    pending = True
                    veh.moveToXY("p0", "", -1, float(lx[k]) + offset, y_lane, 90.0, 1)
                if m.active_controller is not None and k % beacon_every == 0:
                    _beacons(veh, ids, k * dt, float(v[0, k - 1]), float(a[0, k - 1]))
                libsumo.simulationStep()
                pending = False
                if not leader_through_engine:
                    veh.setPreviousSpeed("p0", float(lv[k]), float(la[k]))
            for i, vid in enumerate(ids):
                x[i, k] = veh.getLanePosition(vid) - offset
                v[i, k] = veh.getSpeed(vid)
                a[i, k] = veh.getAcceleration(vid)
                if i:
                    found = veh.getLeader(vid, 1000.0)
                    gap[i, k] = found[1] + m.min_gap_m if found and found[0] else math.inf
    except SimulationError:
        raise
    except Exception as err:
        raise SimulationError(f"SUMO failed in the {m.name} reference run: {first_line(err)}") from None
    finally:
        if pending:
            with contextlib.suppress(Exception):
                libsumo.simulationStep()
        close(libsumo)
    if not leader_through_engine:
        x[0], v[0], a[0] = lx, lv, la
    collisions = []
    for i in range(1, n):
        hit = np.flatnonzero(gap[i] <= 0.0)
        if hit.size:
            collisions.append(Collision(float(times[hit[0]]), i, i - 1))
    nan = np.full((n, scenario.n_steps), math.nan)
    rate = np.vstack([np.full(scenario.n_steps, math.nan), v[:-1] - v[1:]])
    return dataclasses.replace(
        template,
        scenario_name=scenario.name,
        time_s=times,
        position_m=x,
        speed_mps=v,
        accel_mps2=a,
        accel_cmd_mps2=nan,
        gap_m=gap,
        range_rate_mps=rate,
        ttc_inv_1ps=-rate / gap,
        mode=np.zeros((n, scenario.n_steps), dtype=np.int8),
        msg_age_s=nan.copy(),
        solve_time_s=nan.copy(),
        solver_status=np.zeros((n, scenario.n_steps), dtype=np.int8),
        iterations=np.zeros((n, scenario.n_steps), dtype=np.int32),
        mu=nan.copy(),
        mu_estimate=nan.copy(),
        diagnostics={},
        plant_signals={},
        controller_names=("imposed", *(m.name,) * (n - 1)),
        collisions=tuple(collisions),
        metadata={**template.metadata, "reference_model": m.name, "engine_lag_s": engine_lag_s,
                  "beacon_period_s": beacon_period_s},
    )  # fmt: skip


def _beacons(veh: Any, ids: list[str], time_s: float, lead_v: float, lead_a: float) -> None:
    """Each follower hears the vehicle ahead and the leader (speed:accel:x:y:time:u:vx:vy:angle,
    Plexe's ``ccpsa``/``cclsa`` order; the leader's u is its imposed acceleration)."""
    lead = f"{lead_v!r}:{lead_a!r}:0:0:{time_s!r}:{lead_a!r}:0:0:0"
    for i in range(1, len(ids)):
        if i == 1:
            front = lead
        else:
            s = veh.getParameter(ids[i - 1], "carFollowModel.ccsa").split(":")
            # ccsa: speed:accel:u:x:y:time:vx:vy:angle
            front = f"{s[0]}:{s[1]}:{s[3]}:{s[4]}:{time_s!r}:{s[2]}:0:0:0"
        veh.setParameter(ids[i], "carFollowModel.ccpsa", front)
        veh.setParameter(ids[i], "carFollowModel.cclsa", lead)
