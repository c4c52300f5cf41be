"""Longitudinal controllers: one config dataclass and one ``step`` verb each.

Registered names: ``"ctg"`` (Ioannou & Chien CTG law), ``"ploeg"`` (Ploeg 2011 CACC),
``"acc"`` (the paper's commercial ACC), ``"cacc"`` (the paper's CACC with Add-Ons).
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
    "Mode",
    "Observation",
    "PloegCACC",
    "PloegConfig",
    "SolverStatus",
    "available_controllers",
    "controller_config",
    "register",
]
