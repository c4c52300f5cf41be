"""Plexe's standard platooning scenarios, run by our harness and by the SUMO/Plexe reference
models (:mod:`cacc_mpc.cosim.reference`), and what is compared.

The scenarios of Plexe's examples (Segata et al., "Plexe: a platooning extension for Veins",
IEEE VNC 2014; the sinusoidal and braking scenarios of its ``platoon`` example): 8 cars of
4 m, 100 km/h, engine lag τ = 0.5 s, 10 Hz beacons (here ideal: in phase, no latency, no
loss), the followers starting at the law's equilibrium gap:

- ``sinusoidal`` — the leader's speed 100 + 10·sin(2π·0.2 Hz·(t − 5 s)) km/h from t = 5 s;
- ``braking`` — the leader brakes at 8 m/s² to a stop at t = 5 s;
- ``braking6`` — at 6 m/s² to a stop (where Plexe's Ploeg lets the last cars touch).

Our laws with Plexe's settings: Ploeg (h 0.5 s, k_p 0.2, k_d 0.7, standstill 2 m) on our
lag plant (τ = 0.5 s, exact discretisation), acceleration bounds Plexe's vehicle type's
(−9 … 2.5 m/s²). Measured per run: the peak string gain (the largest ratio of successive
cars' L2 norms of the acceleration over the run, :func:`cacc_mpc.metrics.string_gain`), each
car's minimum gap and the collisions (gap ≤ 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..channel import ChannelConfig
from ..constants import kmh_to_mps
from ..controllers import controller_config
from ..errors import ConfigError
from ..leader import ConstantSpeed, PiecewiseSpeed, SineSpeed, SpeedChange
from ..metrics import string_gain
from ..plants import LagPlantConfig
from ..result import Result
from ..road import RoadFriction
from ..scenario import LeaderSpec, Scenario, VehicleSpec
from ..simulation import simulate
from .reference import REFERENCE_MODELS, run_reference

PLEXE_SPEED_MPS = kmh_to_mps(100.0)
PLEXE_LENGTH_M = 4.0
PLEXE_CARS = 8
PLEXE_KINDS = ("sinusoidal", "braking", "braking6")
IDEAL_BEACONS = ChannelConfig(
    broadcast_period_s=0.1, random_phase=False, latency_mean_s=0.0, latency_std_s=0.0, latency_min_s=0.0,
    latency_max_s=0.0, loss_probability=0.0, topology="predecessor_leader",
)  # fmt: skip
"""10 Hz beacons, in phase, no latency, no loss: Plexe's ideal channel."""
OURS_FOR = {"plexe_ploeg": "ploeg"}
"""Our law that a reference model is compared with."""
EQUILIBRIUM_GAP_M = {
    "plexe_ploeg": lambda v: 2.0 + 0.5 * v,
    "plexe_path": lambda v: 5.0,
    "sumo_cacc": lambda v: 2.0 + 1.0 * v,
    "sumo_acc": lambda v: 2.0 + 1.0 * v,
}


def plexe_leader(kind: str) -> tuple[LeaderSpec, float]:
    """The leader of Plexe scenario ``kind`` and the run's duration [s]."""
    v = PLEXE_SPEED_MPS
    if kind == "sinusoidal":
        return LeaderSpec(SineSpeed(v, kmh_to_mps(10.0), 5.0, 5.0), length_m=PLEXE_LENGTH_M), 45.0
    if kind == "braking":
        return LeaderSpec(PiecewiseSpeed(v, (SpeedChange(5.0, 0.0, 8.0),)), length_m=PLEXE_LENGTH_M), 20.0
    if kind == "braking6":
        return LeaderSpec(PiecewiseSpeed(v, (SpeedChange(5.0, 0.0, 6.0),)), length_m=PLEXE_LENGTH_M), 20.0
    if kind == "constant":
        return LeaderSpec(ConstantSpeed(v), length_m=PLEXE_LENGTH_M), 10.0
    raise ConfigError(f"Plexe scenario must be one of {list(PLEXE_KINDS)}, got {kind!r}")


def plexe_scenario(kind: str, model: str = "plexe_ploeg", n_cars: int = PLEXE_CARS) -> Scenario:
    """Plexe scenario ``kind`` (module docstring) with our counterpart of ``model`` as every
    follower's law (our Ploeg for ``plexe_ploeg``; the reference run replaces it)."""
    if model not in REFERENCE_MODELS:
        raise ConfigError(f"reference model must be one of {sorted(REFERENCE_MODELS)}, got {model!r}")
    leader, duration = plexe_leader(kind)
    v = PLEXE_SPEED_MPS
    law = controller_config(
        "ploeg", time_gap_s=0.5, gain_kp_1ps2=0.2, gain_kd_1ps=0.7, standstill_gap_m=2.0,
        accel_min_mps2=-9.0, accel_max_mps2=2.5, cap_at_set_speed=False,
    )  # fmt: skip
    plant = LagPlantConfig(lag_s=0.5, accel_max_mps2=2.5, accel_min_mps2=-9.0)
    gap = EQUILIBRIUM_GAP_M[model](v)
    followers = tuple(
        VehicleSpec(law, gap, v, kmh_to_mps(130.0), plant=plant, length_m=PLEXE_LENGTH_M) for _ in range(n_cars - 1)
    )
    return Scenario(
        name=f"plexe_{kind}", leader=leader, followers=followers, duration_s=duration, channel=IDEAL_BEACONS,
        road=RoadFriction(mu=1.0),
        description=f"Plexe's {kind} scenario, {n_cars} cars at 100 km/h",
    )  # fmt: skip


@dataclass(frozen=True)
class Comparison:
    """One scenario, one reference model, and our law where there is one."""

    kind: str
    model: str
    reference_peak_gain: float
    reference_min_gap_m: tuple[float, ...]
    reference_collisions: tuple[tuple[int, int], ...]
    ours_peak_gain: float = math.nan
    ours_min_gap_m: tuple[float, ...] = ()
    ours_collisions: tuple[tuple[int, int], ...] = ()

    @property
    def gain_difference(self) -> float:
        """(ours − reference)/reference of the peak string gain."""
        return (self.ours_peak_gain - self.reference_peak_gain) / self.reference_peak_gain

    @property
    def max_min_gap_difference_m(self) -> float:
        if not self.ours_min_gap_m:
            return math.nan
        return float(np.max(np.abs(np.subtract(self.ours_min_gap_m, self.reference_min_gap_m))))


def _measures(result: Result) -> tuple[float, tuple[float, ...], tuple[tuple[int, int], ...]]:
    gains = string_gain(result)
    peak = float(np.nanmax(gains)) if np.isfinite(gains).any() else math.nan
    min_gaps = tuple(float(np.nanmin(result.gap_m[i])) for i in range(1, result.n_vehicles))
    hits = tuple(sorted({(c.leader_index, c.follower) for c in result.collisions}))
    return peak, min_gaps, hits


def compare(kind: str, model: str, n_cars: int = PLEXE_CARS, leader_through_engine: bool = False) -> Comparison:
    """Run Plexe scenario ``kind`` with reference ``model`` in SUMO and, where we have its
    law (:data:`OURS_FOR`), with ours in our harness (``leader_through_engine``: the
    reference's leader as in Plexe's examples, :func:`~cacc_mpc.cosim.reference.run_reference`;
    ours keeps the imposed leader)."""
    scenario = plexe_scenario(kind, model, n_cars)
    ref = _measures(run_reference(scenario, model, leader_through_engine=leader_through_engine))
    if model not in OURS_FOR:
        return Comparison(kind, model, *ref)
    ours = _measures(simulate(scenario))
    return Comparison(kind, model, *ref, *ours)


def exactness_scenario(controller: str, duration_s: float = 6.0, n_vehicles: int = 4) -> Scenario:
    """The exactness check's run: :func:`~cacc_mpc.scenarios.stop_and_go`'s platoon (steady
    following at 50 km/h, ``controller``'s equilibrium gap) with the leader braking at
    3 m/s² to 5 m/s from t = 0.5 s, so that every gap changes by metres within the run."""
    from dataclasses import replace

    from ..scenarios import stop_and_go

    base = stop_and_go(controller=controller, n_vehicles=n_vehicles)
    leader = LeaderSpec(PiecewiseSpeed(kmh_to_mps(50.0), (SpeedChange(0.5, 5.0, 3.0),)))
    return replace(base, leader=leader, duration_s=duration_s)


def exactness(controller: str) -> float:
    """Largest |gap SUMO reported − gap of :func:`~cacc_mpc.simulation.simulate`| [m] over
    every follower and step of :func:`exactness_scenario` on a one-lane straight road."""
    from .loop import cosimulate

    scenario = exactness_scenario(controller)
    ours = simulate(scenario)
    co = cosimulate(scenario, fcd=False)
    return float(np.nanmax(np.abs(co.sumo_gap_m[1:] - ours.gap_m[1:])))
