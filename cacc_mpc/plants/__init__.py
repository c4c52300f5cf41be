"""Vehicle plants behind one interface (:mod:`cacc_mpc.plants.base`).

Registered names: ``"lag"`` (first-order lag from desired to actual acceleration, the
paper's lower-level model) and ``"detailed"`` (a 2012 VW New Beetle class car: engine map,
6-speed automatic, brake actuator, tyre slip, with a lower-level controller that turns a_des
into gas and brake pedals). ``available_plants()`` lists them; ``plant_config(name)`` builds one.
"""

from .base import PlantBank, PlantConfig, PlantGroups, available_plants, plant_config, register_plant
from .detailed import DetailedPlantBank, DetailedPlantConfig
from .identification import LagFit, StepResponse, identify_lag, step_response
from .lag import LagPlant, LagPlantBank, LagPlantConfig

__all__ = [
    "DetailedPlantBank",
    "DetailedPlantConfig",
    "LagFit",
    "LagPlant",
    "LagPlantBank",
    "LagPlantConfig",
    "PlantBank",
    "PlantConfig",
    "PlantGroups",
    "StepResponse",
    "available_plants",
    "identify_lag",
    "plant_config",
    "register_plant",
    "step_response",
]
