"""Longitudinal controllers: one config dataclass and one ``step`` verb each.

Registered names: ``"ctg"`` (Ioannou & Chien CTG law), ``"ploeg"`` (Ploeg 2011 CACC),
``"acc"`` (the paper's commercial ACC), ``"cacc"`` (the paper's CACC with Add-Ons),
``"mpc"`` (model predictive CACC).
"""

from .acc import CommercialACC, CommercialACCConfig
from .base import (
    Command,
    Controller,
    ControllerConfig,
    ControllerContext,
    Mode,
    Observation,
    SolverStatus,
    available_controllers,
    controller_config,
    register,
)
from .cacc import CACCAddOns, CACCAddOnsConfig
from .ctg import CTGConfig, CTGController
from .mpc import MPCConfig, MPCController
from .ploeg import PloegCACC, PloegConfig

__all__ = [
    "CACCAddOns",
    "CACCAddOnsConfig",
    "CTGConfig",
    "CTGController",
    "Command",
    "CommercialACC",
    "CommercialACCConfig",
    "Controller",
    "ControllerConfig",
    "ControllerContext",
    "MPCConfig",
    "MPCController",
    "Mode",
    "Observation",
    "PloegCACC",
    "PloegConfig",
    "SolverStatus",
    "available_controllers",
    "controller_config",
    "register",
]
