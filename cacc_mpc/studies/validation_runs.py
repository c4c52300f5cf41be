"""The MPC's tuning set and validation set: named runs that build their scenario.

The defaults of :class:`~cacc_mpc.controllers.MPCConfig` (its weights, the 3 s preview decay
and the 0.2 s rise time of the emergency jerk bound) were chosen on :data:`TUNING_RUNS`, the
paper's four runs (:data:`cacc_mpc.paper.PAPER_RUNS`): the hard braking at μ = 0.8 and 0.5
and the oscillations of T = 40 s and 20 s. A claim made on the runs a controller was tuned on
is in-sample; :data:`VALIDATION_RUNS` are runs none of those choices looked at:

- the oscillation at periods 10, 30 and 60 s (8 cars), and a 20-car platoon at T = 20, 40 s;
- the leader braking to a standstill (:func:`cacc_mpc.scenarios.braking_to_standstill`) at
  0.5·μg, 0.9·μg and μg for μ ∈ {0.3, 0.5, 0.8, 1.0}, from 90 and 130 km/h;
- cut-ins 15, 10 and 7 m ahead of the first follower; stop and go; the wet patch;
- model mismatch: the lag plant's τ at 0.3, 0.4, 0.6, 0.7 and 0.8 s while the MPC plans with
  τ̂ = 0.5 s (``MPCConfig(model_lag_s=0.5)``), in the T = 20 s and 40 s oscillations;
- the detailed plant (engine map, gearbox, brake actuator, tyre slip) in the T = 20 s
  oscillation and the μ = 0.8 braking: a vehicle that no controller's model describes;
- radar only (V2V switched off for every car, each law in its degraded mode): the leader
  braking to a standstill at μg for μ ∈ {0.3, 0.5, 0.8, 1.0} from 90 and 130 km/h, the cut-in
  10 m ahead, stop and go and the wet patch. The MPC's preview of a radar-only emergency
  (:func:`cacc_mpc.controllers.mpc.controller.radar_emergency_preview`) was designed after its
  seed-0 runs of the standstill brakings collided; the other three were not looked at.

Each entry is a :class:`NamedRun`, small frozen data (picklable, cheap to build); its
:meth:`NamedRun.scenario` takes a controller and a time gap like every factory, so an entry's
bound method is a factory for :func:`cacc_mpc.studies.sweep`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .. import paper, scenarios
from ..channel import ChannelConfig
from ..controllers.base import ControllerConfig, controller_config
from ..controllers.mpc import MPCConfig
from ..errors import ConfigError
from ..plants import LagPlantConfig
from ..scenario import Scenario

__all__ = ["KINDS", "MODEL_LAG_S", "TUNING_RUNS", "VALIDATION_RUNS", "NamedRun"]

KINDS = ("braking", "oscillation")
"""What a run is judged on: ``"braking"`` its safety (collisions, the smallest gap),
``"oscillation"`` its string stability (the acceleration gains in the paper's gain window)."""
MODEL_LAG_S = 0.5
"""τ̂ [s] the MPC plans with in the model-mismatch runs: the paper's nominal lag."""


@dataclass(frozen=True)
class NamedRun:
    """One run of a set: the factory of :data:`cacc_mpc.scenarios.SCENARIOS` named ``factory``
    called with ``params``, judged as ``kind`` (:data:`KINDS`). ``plant_lag_s`` replaces the
    lag plant's τ of every follower; ``model_lag_s`` is set on an MPC controller's
    ``model_lag_s`` (other laws have no prediction model to mismatch)."""

    name: str
    factory: str
    kind: str
    params: tuple[tuple[str, Any], ...] = ()
    plant_lag_s: float | None = None
    model_lag_s: float | None = None

    def __post_init__(self) -> None:
        if self.factory not in scenarios.SCENARIOS:
            raise ConfigError(f"NamedRun.factory must be one of {sorted(scenarios.SCENARIOS)}, got {self.factory!r}")
        if self.kind not in KINDS:
            raise ConfigError(f"NamedRun.kind must be one of {KINDS}, got {self.kind!r}")

    def scenario(
        self, controller: str | ControllerConfig = "mpc", time_gap_s: float | None = None, **scenario_fields: Any
    ) -> Scenario:
        """The run's scenario with ``controller`` at ``time_gap_s`` (None: its default).

        The leader is lag-free (``leader_lag_s=None``) unless ``scenario_fields`` say
        otherwise: the sets were defined behind the paper's imposed leader, whose braking
        steps (the hardest case for the radar and for a follower without a credit)."""
        config = controller_config(controller, time_gap_s=time_gap_s)
        if self.model_lag_s is not None and isinstance(config, MPCConfig):
            config = config.replace(model_lag_s=self.model_lag_s)
        kwargs: dict[str, Any] = dict(self.params)
        if self.plant_lag_s is not None:
            kwargs["plant"] = LagPlantConfig(lag_s=self.plant_lag_s)
        scenario_fields.setdefault("leader_lag_s", None)
        return scenarios.SCENARIOS[self.factory](controller=config, **kwargs, **scenario_fields)

    def param(self, name: str, default: Any = None) -> Any:
        """The value of parameter ``name`` of the entry (``default`` when it is not set)."""
        return dict(self.params).get(name, default)


def _tuning() -> dict[str, NamedRun]:
    runs = {}
    for name, run in paper.PAPER_RUNS.items():
        if run.kind == "braking":
            runs[name] = NamedRun(name, "paper_braking", "braking", (("mu", run.mu),))
        else:
            runs[name] = NamedRun(name, "paper_oscillation", "oscillation", (("period_s", run.period_s),))
    return runs


def _validation() -> dict[str, NamedRun]:
    runs: list[NamedRun] = []
    for period in (10.0, 30.0, 60.0):
        runs.append(NamedRun(f"oscillation_T{period:g}", "paper_oscillation", "oscillation", (("period_s", period),)))
    for period in (20.0, 40.0):
        params: tuple[tuple[str, Any], ...] = (("period_s", period), ("n_vehicles", 20))
        runs.append(NamedRun(f"platoon20_T{period:g}", "paper_oscillation", "oscillation", params))
    for speed in (90.0, 130.0):
        for mu in (0.3, 0.5, 0.8, 1.0):
            for fraction in (0.5, 0.9, 1.0):
                params = (("initial_speed_kmh", speed), ("mu", mu), ("decel_fraction", fraction))
                name = f"standstill_{speed:g}kmh_mu{mu:g}_{fraction:g}g"
                runs.append(NamedRun(name, "braking_to_standstill", "braking", params))
    for gap in (15.0, 10.0, 7.0):
        runs.append(NamedRun(f"cut_in_{gap:g}m", "cut_in", "braking", (("cut_in_gap_m", gap),)))
    runs.append(NamedRun("stop_and_go", "stop_and_go", "braking"))
    runs.append(NamedRun("wet_patch", "wet_patch", "braking"))
    for period in (20.0, 40.0):
        for lag in (0.3, 0.4, 0.6, 0.7, 0.8):
            runs.append(
                NamedRun(
                    f"mismatch_lag{lag:g}_T{period:g}",
                    "paper_oscillation",
                    "oscillation",
                    (("period_s", period),),
                    plant_lag_s=lag,
                    model_lag_s=MODEL_LAG_S,
                )
            )
    runs.append(
        NamedRun("detailed_T20", "paper_oscillation", "oscillation", (("period_s", 20.0), ("plant", "detailed")))
    )
    runs.append(NamedRun("detailed_braking_mu0.8", "paper_braking", "braking", (("mu", 0.8), ("plant", "detailed"))))
    radar_only: tuple[tuple[str, Any], ...] = (("channel", ChannelConfig(enabled=False)),)
    for speed in (90.0, 130.0):
        for mu in (0.3, 0.5, 0.8, 1.0):
            params = (("initial_speed_kmh", speed), ("mu", mu), ("decel_fraction", 1.0), *radar_only)
            runs.append(
                NamedRun(f"radar_only_standstill_{speed:g}kmh_mu{mu:g}", "braking_to_standstill", "braking", params)
            )
    runs.append(NamedRun("radar_only_cut_in_10m", "cut_in", "braking", (("cut_in_gap_m", 10.0), *radar_only)))
    runs.append(NamedRun("radar_only_stop_and_go", "stop_and_go", "braking", radar_only))
    runs.append(NamedRun("radar_only_wet_patch", "wet_patch", "braking", radar_only))
    return {r.name: r for r in runs}


TUNING_RUNS: dict[str, NamedRun] = _tuning()
"""The runs the MPC's defaults were chosen on: the paper's four (:data:`cacc_mpc.paper.PAPER_RUNS`)."""
VALIDATION_RUNS: dict[str, NamedRun] = _validation()
"""Runs the defaults were not chosen on (see the module docstring), by name."""
