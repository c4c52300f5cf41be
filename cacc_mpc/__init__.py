"""cacc_mpc: connected adaptive cruise control on one shared plant and scenario harness.

Data flows one way: scenario → :func:`simulate` (plant, sensors, channel, controllers) →
:class:`Result` → :mod:`cacc_mpc.metrics`, plots, studies.
"""

from . import controllers, metrics, scenarios
from ._version import __version__ as __version__
from .channel import ChannelConfig, LinkChannel, V2VMessage
from .errors import CaccError, ConfigError, ConfigTypeError, SimulationError
from .plants import LagPlant, LagPlantConfig
from .result import Result
from .road import FrictionPatch, RoadFriction
from .scenario import LeaderSpec, Scenario, VehicleSpec
from .sensors import GripEstimatorConfig, RadarConfig
from .simulation import simulate

__all__ = [
    "CaccError",
    "ChannelConfig",
    "ConfigError",
    "ConfigTypeError",
    "FrictionPatch",
    "GripEstimatorConfig",
    "LagPlant",
    "LagPlantConfig",
    "LeaderSpec",
    "LinkChannel",
    "RadarConfig",
    "Result",
    "RoadFriction",
    "Scenario",
    "SimulationError",
    "V2VMessage",
    "VehicleSpec",
    "controllers",
    "metrics",
    "scenarios",
    "simulate",
]
