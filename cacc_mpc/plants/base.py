"""The plant interface: what the simulation needs of a vehicle model, and nothing more.

A plant is described by a frozen config (one per vehicle, picklable, validated when it is
built) whose class builds a vectorised *bank* for every vehicle of that class in a run:

- ``PlantConfig.name`` — the registered name (``plant="lag"``, ``plant="detailed"``);
- ``PlantConfig.lag_s`` — the first-order lag τ [s] a model-based controller may assume for
  this vehicle (:class:`~cacc_mpc.controllers.ControllerContext`); for a plant that is not a
  lag it is the identified equivalent (:func:`cacc_mpc.plants.identify_lag`);
- ``PlantConfig.recorded_signals`` — the extra per-step signals the plant reports (pedals,
  gear), recorded in :attr:`cacc_mpc.result.Result.plant_signals` without the loop knowing
  their names;
- ``PlantConfig.build_bank(configs, step_s, speed_mps, accel_mps2)`` — the bank.

A bank advances the states of its vehicles in place by one plant step under the held
desired accelerations and the road friction under each vehicle, and returns the recorded
signals of that step (one array per name of ``recorded_signals``).
"""

from __future__ import annotations

import abc
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Protocol, TypeVar

import numpy as np

from ..errors import ConfigError, ConfigTypeError
from ..registry import Registry
from ..validation import Settings

P = TypeVar("P", bound="PlantConfig")


class PlantBank(Protocol):
    """Many vehicles of one plant class, integrated together."""

    def step(
        self,
        position_m: np.ndarray,
        speed_mps: np.ndarray,
        accel_mps2: np.ndarray,
        accel_cmd_mps2: np.ndarray,
        mu: np.ndarray,
    ) -> tuple[np.ndarray, ...]:
        """Advance one plant step in place; return the recorded signals over that step."""
        ...


@dataclass(frozen=True)
class PlantConfig(Settings, abc.ABC):
    """Base of the frozen plant settings; subclasses add their fields, their ``constraints``
    table (:mod:`cacc_mpc.validation`, checked when a config is built) and a bank."""

    name: ClassVar[str] = ""
    recorded_signals: ClassVar[tuple[str, ...]] = ()

    @property
    @abc.abstractmethod
    def lag_s(self) -> float:
        """First-order lag τ [s] a controller's model may assume for this plant."""

    @classmethod
    @abc.abstractmethod
    def build_bank(
        cls,
        configs: Sequence[PlantConfig],
        step_s: float,
        speed_mps: np.ndarray,
        accel_mps2: np.ndarray,
    ) -> PlantBank:
        """The bank of ``configs`` (all of this class) at plant step ``step_s`` [s], starting
        at ``speed_mps`` and ``accel_mps2`` (one entry per config)."""


PLANTS: Registry[PlantConfig] = Registry("plant")
"""The registered plant configs by name."""


def configs_of(config_cls: type[P], configs: Sequence[PlantConfig]) -> list[P]:
    """``configs`` as a list of ``config_cls``, for a bank's constructor: the loop groups the
    vehicles by plant class, so a config of another class is a :class:`ConfigTypeError`."""
    typed: list[P] = []
    for config in configs:
        if not isinstance(config, config_cls):
            raise ConfigTypeError(f"{config_cls.__name__}.build_bank got a {type(config).__name__}")
        typed.append(config)
    return typed


def register_plant(config_cls: type[P]) -> type[P]:
    """Class decorator: make ``config_cls`` available under ``config_cls.name`` (a name taken
    by another class is a :class:`ConfigError`)."""
    PLANTS.register(config_cls)
    return config_cls


def available_plants() -> list[str]:
    """Names accepted by :func:`plant_config` and the scenario factories' ``plant=``."""
    return PLANTS.names()


def plant_config(plant: str | PlantConfig, **overrides: Any) -> PlantConfig:
    """The config of the plant registered as ``plant`` (or ``plant`` itself, a config) with
    ``overrides`` applied."""
    if isinstance(plant, PlantConfig):
        return plant.replace(**overrides) if overrides else plant
    if not isinstance(plant, str):
        raise ConfigTypeError(f"plant must be one of {available_plants()} or a PlantConfig, got {plant!r}")
    if plant not in PLANTS:
        raise ConfigError(f"plant must be one of {available_plants()} or a PlantConfig, got {plant!r}")
    return PLANTS.create(plant, **overrides)


class PlantGroups:
    """The banks of one run: followers grouped by plant class, in a fixed order.

    ``step`` advances the followers' state arrays (row j is follower j + 1) in place and
    returns the recorded signals of the step by name, each an array over the followers (NaN
    for followers whose plant does not report that name).
    """

    def __init__(self, configs: Sequence[PlantConfig], step_s: float, speed_mps: np.ndarray, accel_mps2: np.ndarray):
        classes: list[type[PlantConfig]] = []
        for c in configs:
            if type(c) not in classes:
                classes.append(type(c))
        self.signal_names: tuple[str, ...] = tuple(dict.fromkeys(s for cls in classes for s in cls.recorded_signals))
        self._n = len(configs)
        self._groups: list[tuple[np.ndarray | None, PlantBank, tuple[str, ...]]] = []
        for cls in classes:
            idx = np.array([j for j, c in enumerate(configs) if type(c) is cls])
            bank = cls.build_bank([configs[j] for j in idx], step_s, speed_mps[idx], accel_mps2[idx])
            self._groups.append((None if len(classes) == 1 else idx, bank, cls.recorded_signals))
        self._signals = {name: np.full(self._n, np.nan) for name in self.signal_names}
        single = self._groups[0][1] if len(self._groups) == 1 and not self.signal_names else None
        self._single: PlantBank | None = single

    def step(
        self,
        position_m: np.ndarray,
        speed_mps: np.ndarray,
        accel_mps2: np.ndarray,
        accel_cmd_mps2: np.ndarray,
        mu: np.ndarray,
    ) -> dict[str, np.ndarray]:
        """Advance every follower one plant step in place; the step's recorded signals."""
        if self._single is not None:  # the common case: one plant class that records nothing
            self._single.step(position_m, speed_mps, accel_mps2, accel_cmd_mps2, mu)
            return self._signals
        for idx, bank, names in self._groups:
            if idx is None:  # one plant class: the arrays are passed as they are (views)
                values = bank.step(position_m, speed_mps, accel_mps2, accel_cmd_mps2, mu)
                for name, value in zip(names, values, strict=True):
                    self._signals[name][:] = value
                continue
            x, v, a = position_m[idx], speed_mps[idx], accel_mps2[idx]
            values = bank.step(x, v, a, accel_cmd_mps2[idx], mu[idx])
            position_m[idx], speed_mps[idx], accel_mps2[idx] = x, v, a
            for name, value in zip(names, values, strict=True):
                self._signals[name][idx] = value
        return self._signals
