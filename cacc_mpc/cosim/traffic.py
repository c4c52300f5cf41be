"""SUMO's human drivers around the platoon: vehicle type and flows, written as route XML.

Human drivers follow SUMO's car-following model ``car_following`` (default ``"Krauss"``, the
safe-speed model of Krauß, "Microscopic modeling of traffic flow", DLR 1998, SUMO's default;
``"IDM"`` Treiber, Hennecke & Helbing, Phys. Rev. E 62, 2000) and change lanes with SUMO's
LC2013 model (Erdmann, "SUMO's lane-changing model", 2015), which is what cuts in front of
the platoon and merges from the ramp. Each entry of the network (``"main"``, ``"ramp"``,
``"ring"``: :attr:`~cacc_mpc.cosim.network.StraightRoad.entry_edges`) gets a Poisson flow of
``flows_veh_per_h[entry]`` vehicles an hour (SUMO's ``<flow period="exp(λ)">``), inserted at
the entry's start at the best speed SUMO allows there.

The type's defaults are SUMO's passenger car (length 5 m, minGap 2.5 m, accel 2.6 m/s²,
decel 4.5 m/s², τ 1 s, σ 0.5 driver imperfection; https://sumo.dlr.de/docs/Vehicle_Type_Parameter_Defaults.html)
with a speed factor normally distributed about 1 (σ 0.1, clipped to [0.2, 2]).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from ..errors import ConfigError, check_nonnegative, check_positive, check_range

CAR_FOLLOWING_MODELS = ("Krauss", "IDM", "EIDM", "KraussPS", "W99")
"""SUMO car-following models a human type may use (SUMO's names)."""


@dataclass(frozen=True)
class HumanTraffic:
    """SUMO-driven traffic: flows by network entry and the drivers' type (module docstring)."""

    flows_veh_per_h: Mapping[str, float] = field(default_factory=lambda: {"main": 1200.0})
    car_following: str = "Krauss"
    length_m: float = 5.0
    min_gap_m: float = 2.5
    accel_mps2: float = 2.6
    decel_mps2: float = 4.5
    tau_s: float = 1.0
    sigma: float = 0.5
    speed_factor_sd: float = 0.1

    def __post_init__(self) -> None:
        if not isinstance(self.flows_veh_per_h, Mapping) or not self.flows_veh_per_h:
            raise ConfigError(f"HumanTraffic.flows_veh_per_h must map entries to veh/h, got {self.flows_veh_per_h!r}")
        for entry, rate in self.flows_veh_per_h.items():
            check_nonnegative(f"HumanTraffic.flows_veh_per_h[{entry!r}]", rate)
        if self.car_following not in CAR_FOLLOWING_MODELS:
            raise ConfigError(
                f"HumanTraffic.car_following must be one of {list(CAR_FOLLOWING_MODELS)}, got {self.car_following!r}"
            )
        for name in ("length_m", "accel_mps2", "decel_mps2", "tau_s"):
            check_positive(f"HumanTraffic.{name}", getattr(self, name))
        check_nonnegative("HumanTraffic.min_gap_m", self.min_gap_m)
        check_range("HumanTraffic.sigma", self.sigma, 0.0, 1.0)
        check_range("HumanTraffic.speed_factor_sd", self.speed_factor_sd, 0.0, 0.5)


def traffic_xml(traffic: HumanTraffic, network: Any) -> list[str]:
    """The ``<vType>``, ``<route>`` and ``<flow>`` lines of ``traffic`` on ``network``."""
    entries = network.entry_edges
    unknown = sorted(set(traffic.flows_veh_per_h) - set(entries))
    if unknown:
        raise ConfigError(
            f"HumanTraffic.flows_veh_per_h has entries {unknown} that {type(network).__name__} does not have "
            f"(it has {sorted(entries)})"
        )
    t = traffic
    lines = [
        f'  <vType id="human" carFollowModel="{t.car_following}" length="{t.length_m!r}" minGap="{t.min_gap_m!r}" '
        f'accel="{t.accel_mps2!r}" decel="{t.decel_mps2!r}" tau="{t.tau_s!r}" sigma="{t.sigma!r}" '
        f'speedFactor="normc(1,{t.speed_factor_sd!r},0.2,2)" color="0.7,0.7,0.7"/>'
    ]
    for entry, rate in t.flows_veh_per_h.items():
        if rate <= 0.0:
            continue
        lines.append(f'  <route id="r_{entry}" edges="{" ".join(entries[entry])}"/>')
        lines.append(
            f'  <flow id="h_{entry}" type="human" route="r_{entry}" begin="0" end="1e9" '
            f'period="exp({rate / 3600.0!r})" departLane="best" departSpeed="max" departPos="base"/>'
        )
    return lines
