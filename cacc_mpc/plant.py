"""The first-order lag plant (kept here for scripts written against earlier releases; the
plants live in :mod:`cacc_mpc.plants`)."""

from .plants.lag import LagPlant, LagPlantBank, LagPlantConfig

__all__ = ["LagPlant", "LagPlantBank", "LagPlantConfig"]
